"""The HTML report in a real headless browser (Debian's Chromium through Playwright)."""
import os
import shutil
from pathlib import Path

import pytest


CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    from furprt.reports.run import run_study
    from furprt.reports.html import write_report
    from furprt.reports.stability import run_stability
    from furprt.reports.study import Study
    out = tmp_path_factory.mktemp("study")
    # a user-named scene: its name must come out escaped
    from furprt.model.spec import scene_file
    src = scene_file("sphere").read_text().replace('name = "sphere"', 'name = "pl<b>ane & \'x\'"')
    scene = out / "pl<b>ane.toml"
    scene.write_text(src)
    st = Study([str(scene)], out=out, subsets="1,4,7,10,13,16;all", poly_orders="0-3", sh_bands="2",
               samples="16", gt_spp=16, resolution=[16, 16], progress=False)
    # the browser tests need the budget and stability sections to exist, not their figures: a budget of 2
    # replicates without the SH ladder, and two stability cases at the study's size and spp (their ground
    # truth is then the study's, from the cache: "alpha" rendered 6 of its own)
    run_study(st, progress=False, budget_resolution=[6, 6], budget_options={"replicates": 2, "sh_ladder": False})
    run_stability(str(scene), out / "stability", gt_spp=16, resolution=[16, 16], progress=False,
                  only=("few_samples", "poly_overfit"))
    return write_report(out, out / "report")


SHOTS = Path(os.environ.get("FURPRT_SHOTS", "/tmp/furprt-shots"))


@pytest.fixture(scope="module")
def check_report(report):
    """A check's output beside the study (its scene, size and ground truth, so the ground truth is the
    cached one): two identical checks with a baseline of 3 seeds, "b" regressed (the method's image x0.85),
    "a" as run; and its report."""
    from furprt.reports import check as C
    from furprt.reports.check_results import write_check_results
    from furprt.reports.html import write_report
    from furprt.reports.metrics import Image
    folder = report.parent.parent
    scene = next(folder.glob("*.toml"))
    p = folder / "checks" / "t.toml"
    p.parent.mkdir()
    p.write_text("".join(f'[[check]]\nname = "{n}"\nscene = {str(scene)!r}\nset = {{ "camera.resolution" = [16, 16] }}\n'
                         'gt_spp = 16\nconfig = { subset = "all", poly_order = 0, sh_bands = 2, samples = 16 }\n'
                         'metrics = ["direct_rmse"]\n' for n in ("a", "b")))
    memo = {}
    res = C.run_checks(p, memo=memo)
    C.write_baseline(p.with_name("t.baseline.json"), res,
                     replicas=[C.run_checks(p, seed=k, gt_seed=0, refuse_stale=False) for k in (1, 2)])
    ok = C.run_checks(p, memo=memo)
    bad = C.run_checks(p, memo=memo, perturb=lambda im: Image(im.mean * 0.85, im.var * 0.85 ** 2,
                                                               im.var_lum * 0.85 ** 2, im.coverage, im.dof))
    out = folder / "checks" / "out"
    write_check_results(out, [ok[0], bad[1]], thresholds=p, baseline=p.with_name("t.baseline.json"))
    return write_report(out, out / "report")


def decode_payload(path):
    """A viewer payload (img/<name>.js) back as arrays: the inverse of images.encode_payload."""
    import base64
    import json
    import zlib
    import numpy as np
    text = Path(path).read_text()
    doc = json.loads(text[text.index(", ") + 2:text.rindex(");")])
    n = doc["w"] * doc["h"]
    raw = np.frombuffer(zlib.decompress(base64.b64decode(doc["half"])), np.uint8)
    m = raw.size // 2
    halves = ((raw[:m].astype(np.uint16) << 8) | raw[m:]).view(np.float16)
    out = {c: halves[k * n:(k + 1) * n].reshape(doc["h"], doc["w"]) for k, c in enumerate(doc["channels"])}
    if "bytes" in doc:
        b = np.frombuffer(zlib.decompress(base64.b64decode(doc["bytes"])), np.uint8)
        out.update({c: b[k * n:(k + 1) * n].reshape(doc["h"], doc["w"]) for k, c in enumerate(doc["bytes_channels"])})
    return out


def read_exr_half(path):
    import OpenEXR
    with OpenEXR.File(str(path)) as f:
        ch = {k: v.pixels for k, v in f.channels().items()}
    if "RGB" in ch:
        rgb = ch.pop("RGB")
        ch.update(R=rgb[..., 0], G=rgb[..., 1], B=rgb[..., 2])
    return ch


def viewer_index(report):
    import json
    import re
    html = report.read_text()
    return json.loads(re.search(r'<script type="application/json" id="viewer-data">(.*?)</script>', html, re.S)
                      .group(1).replace("<\\/", "</"))


def test_report_flip_is_flip_evaluators_map(report):
    """The FLIP channel of each configuration's payload is flip-evaluator's map (8-bit) with the
    exposure range from the reference's object pixels; its mask is the rows' object mask."""
    import json
    import numpy as np
    from furprt.reports import layout
    from furprt.reports.metrics import flip_exposure, flip_map, object_mask
    folder = report.parent.parent
    rows = {r["key"]: r for r in json.loads((folder / "results.json").read_text())}
    idx = viewer_index(report)["index"]
    assert set(idx) == {k for k, r in rows.items() if r["status"] == "ok"}
    for key in list(idx)[:3]:
        p = decode_payload(report.parent / "img" / f"{key}.js")
        t = layout.load_image(layout.config_image(folder, key))
        g = layout.load_image(layout.gt_image(folder, rows[key]["gt_hash"], "direct"))
        m = object_mask(t, g)
        fm = flip_map(t.mean, g.mean, flip_exposure(g.mean[m]))
        assert p["flip"].shape == fm.shape == (16, 16)
        assert np.abs(p["flip"] / 255 - fm).max() <= 0.5 / 255 + 1e-6
        assert (p["mask"] == m).all()


def test_payload_is_the_exr(report):
    """The browser's half floats are the EXR's, bit for bit, and both are the study's image in half
    precision (the smallest change seen: one half-float ulp of any channel)."""
    import numpy as np
    from furprt.reports import layout
    idx = viewer_index(report)["index"]
    folder = report.parent.parent
    key = next(iter(idx))
    for name in (idx[key]["test"], idx[key]["ref"]):
        p, e = decode_payload(report.parent / "img" / f"{name}.js"), read_exr_half(report.parent / "img" / f"{name}.exr")
        for c in ("R", "G", "B", "Y.se"):
            assert e[c].dtype == np.float16 and (p[c].view(np.uint16) == e[c].view(np.uint16)).all(), c
    t = layout.load_image(layout.config_image(folder, key))
    e = read_exr_half(report.parent / "img" / f"{key}.exr")
    assert (e["G"] == t.mean[..., 1].astype(np.float16)).all()
    assert (e["Y.se"] == np.sqrt(t.variance_lum).astype(np.float16)).all()
    bad = e["G"].copy()
    bad.view(np.uint16)[3, 3] += 1                       # negative control: one ulp is seen
    assert not (bad == t.mean[..., 1].astype(np.float16)).all()


def test_report_is_self_contained_and_escaped(report):
    html = report.read_text()
    assert "pl<b>ane" not in html and "pl&lt;b&gt;ane &amp; &#x27;x&#x27;" in html
    import re
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html)
    for f in ("report.js", "report.css", "viewer.js"):
        assert (report.parent / f).is_file()
    for key, e in viewer_index(report)["index"].items():
        for name in (e["test"], e["ref"]):
            assert (report.parent / "img" / f"{name}.exr").is_file() and (report.parent / "img" / f"{name}.js").is_file()


def _browser(p):
    return p.chromium.launch(executable_path=CHROMIUM, headless=True,
                             args=["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                                   "--disable-background-networking", "--disable-component-update", "--disable-sync"])


def _expected(report, key, x, y):
    """What the readout must say at pixel (x, y) of configuration ``key``, from the EXR files."""
    import math
    idx = viewer_index(report)["index"][key]
    t = read_exr_half(report.parent / "img" / f"{idx['test']}.exr")
    r = read_exr_half(report.parent / "img" / f"{idx['ref']}.exr")
    lum = lambda e: 0.2126 * float(e["R"][y, x]) + 0.7152 * float(e["G"][y, x]) + 0.0722 * float(e["B"][y, x])
    yt, yr, st, sr = lum(t), lum(r), float(t["Y.se"][y, x]), float(r["Y.se"][y, x])
    d, sd = yt - yr, math.hypot(st, sr)
    return {"test": (yt, st), "ref": (yr, sr), "diff": (d, sd), "rel": (d / yr, sd / abs(yr)), "z": (d / sd, 1.0)}


def _hover(page, x, y, W):
    """Move the mouse to the centre of pixel (x, y) of the A/B panel (zoom 1); the readout's values."""
    vp = page.locator('[data-panel="ab"] .viewport')
    vp.scroll_into_view_if_needed()
    bb = vp.bounding_box()
    size = bb["width"] - 2                                   # the viewport's 1 px border on each side
    page.mouse.move(bb["x"] + 1 + (x + 0.5) * size / W, bb["y"] + 1 + (y + 0.5) * size / W)
    assert page.locator("#readout").get_attribute("data-x") == str(x)
    assert page.locator("#readout").get_attribute("data-y") == str(y)
    return {k: (float(page.locator(f"#ro-{k}").get_attribute("data-v")),
                float(page.locator(f"#ro-{k}").get_attribute("data-se"))) for k in ("test", "ref", "diff", "rel", "z")}


def _close(a, b, rtol=1e-9):
    return all(abs(u - v) <= rtol * max(abs(u), abs(v), 1e-300) for u, v in zip(a, b))


@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="Debian's chromium is not installed")
def test_report_in_headless_chromium(report):
    """Each interaction of the viewer in Chromium at 1280 px, a screenshot of each state in SHOTS."""
    from playwright.sync_api import sync_playwright
    SHOTS.mkdir(parents=True, exist_ok=True)
    errors, requests = [], []
    data = viewer_index(report)
    keys = list(data["index"])
    with sync_playwright() as p:
        b = _browser(p)
        page = b.new_page(viewport={"width": 1280, "height": 1400})
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("request", lambda r: requests.append(r.url))
        page.goto(report.resolve().as_uri())
        page.wait_for_function("document.body.dataset.ready === '1' && document.getElementById('viewer').dataset.ready === '1'",
                               timeout=20000)
        # charts rendered: inline SVGs with drawn paths and a non-zero size
        sizes = page.evaluate("Array.from(document.querySelectorAll('.chart svg')).map(s => s.getBoundingClientRect().width * s.querySelectorAll('path').length)")
        assert len(sizes) >= 4 and all(s > 0 for s in sizes)
        # no horizontal overflow at 1280 px
        assert page.evaluate("document.documentElement.scrollWidth") <= 1280
        page.screenshot(path=str(SHOTS / "report-top.png"))
        first = page.locator("#viewer").get_attribute("data-key")
        assert first == data["first"]
        # the readout equals the EXR's values at that pixel (and not its neighbour's: the smallest
        # change it sees is one pixel's step)
        got = _hover(page, 8, 7, 16)
        want = _expected(report, first, 8, 7)
        assert all(_close(got[k], want[k]) for k in want), (got, want)
        near = _expected(report, first, 9, 7)
        assert not _close(got["test"], near["test"]) or not _close(got["ref"], near["ref"])
        page.locator("#viewer").screenshot(path=str(SHOTS / "viewer-readout.png"))
        # colour bars: drawn from the shared scale, identical whichever configuration is shown
        bars = lambda: page.evaluate("Array.from(document.querySelectorAll('#viewer canvas.cbar')).map(c => c.toDataURL())"
                                     " .concat(Array.from(document.querySelectorAll('#viewer .cbar-labels')).map(d => d.textContent))")
        bars0 = bars()
        # a row click loads that configuration's images
        other = next(k for k in keys if k != first)
        maps0 = page.evaluate("document.querySelector('[data-panel=signed] canvas.img').toDataURL()")
        page.locator(f'#configs tr[data-key="{other}"]').first.click()
        page.wait_for_function(f"document.getElementById('viewer').dataset.key === '{other}' && "
                               "document.getElementById('viewer').dataset.ready === '1'")
        got = _hover(page, 8, 7, 16)
        want = _expected(report, other, 8, 7)
        assert all(_close(got[k], want[k]) for k in want)
        assert page.evaluate("document.querySelector('[data-panel=signed] canvas.img').toDataURL()") != maps0
        assert bars() == bars0 and len(bars0) == 8
        page.locator("#viewer").screenshot(path=str(SHOTS / "viewer-row-click.png"))
        # the A/B toggle, exposure, tone map and split each change the picture
        ab = lambda: page.evaluate("document.querySelector('[data-panel=ab] canvas.img').toDataURL()")
        a0 = ab()
        assert page.locator("#viewer").get_attribute("data-showing") == "ref"
        page.keyboard.press("t")
        assert page.locator("#viewer").get_attribute("data-showing") == "test" and ab() != a0
        seen = {ab()}
        page.evaluate("const s = document.getElementById('v-exposure'); s.value = 2; s.dispatchEvent(new Event('input'))")
        seen.add(ab())
        for tm in ("reinhard", "false"):
            page.select_option("#v-tonemap", tm)
            seen.add(ab())
            page.locator("#viewer").screenshot(path=str(SHOTS / f"viewer-{tm}.png"))
        page.select_option("#v-tonemap", "clip")
        page.select_option("#v-mode", "split")
        seen.add(ab())
        page.locator("#viewer").screenshot(path=str(SHOTS / "viewer-split.png"))
        assert len(seen) == 5
        # zoom about the cursor: the pixel under the cursor stays under it, in every panel together
        vp = page.locator('[data-panel="ab"] .viewport').bounding_box()
        page.mouse.move(vp["x"] + 1 + 8.5 * (vp["width"] - 2) / 16, vp["y"] + 1 + 7.5 * (vp["width"] - 2) / 16)
        page.mouse.wheel(0, -100)
        assert page.locator("#readout").get_attribute("data-x") == "8"
        tr = page.evaluate("Array.from(document.querySelectorAll('#viewer .zoomable')).map(z => z.style.transform)")
        assert len(set(tr)) == 1 and "scale(1.25)" in tr[0]
        page.locator("#viewer").screenshot(path=str(SHOTS / "viewer-zoom.png"))
        # the table sorts
        page.locator("#configs th").nth(2).click()
        assert page.locator("#configs th").nth(2).get_attribute("data-order") == "asc"
        # stability heat map present
        assert page.locator("table.heat").count() >= 2
        # a slice selector redraws the Pareto charts: the slice's points shown, the front recomputed on them
        import json
        from furprt.reports.pareto import pareto_front
        from furprt.reports.results import certified_rmse
        ok = [r for r in json.loads((report.parent.parent / "results.json").read_text()) if r["status"] == "ok"]
        chart = page.locator('.chart.pareto[data-cost="bytes"]')
        state = lambda: chart.evaluate("c => Array.from(c.querySelectorAll('g.pt:not(.hidden)'))"
                                       ".map(g => [g.dataset.key, g.classList.contains('front')])")
        everything = state()
        assert len(everything) == len(ok)
        # ... and the error-vs-order chart: every point and line of the slice, each point named by its tooltip
        poly = page.locator('.chart:has(g[id^="pt-poly_order-"])')
        pts = lambda: poly.evaluate("c => Array.from(c.querySelectorAll('g.pt:not(.hidden)')).map(g => g.dataset.key)")
        lines = lambda: poly.evaluate("c => Array.from(c.querySelectorAll('g.series:not(.hidden)')).map(g => g.dataset.subset)")
        assert sorted(pts()) == sorted(r["key"] for r in ok) and set(lines()) == {r["subset"] for r in ok}
        legend = lambda: poly.evaluate("c => Array.from(new Set(Array.from(c.querySelectorAll("
                                       "'g.legend-entry:not(.hidden)')).map(g => g.dataset.who)))")
        assert sorted(legend()) == sorted({f"subset {r['subset']}" for r in ok})     # every series named
        page.select_option('select[data-slice="subset"]', "all")
        assert legend() == ["subset all"]                  # the legend names only the series the slice shows
        shown = state()
        sl = [r for r in ok if r["subset"] == "all"]
        assert sorted(k for k, _ in shown) == sorted(r["key"] for r in sl) and 0 < len(sl) < len(ok)
        front = pareto_front([(float(r["bytes"]), certified_rmse(r), i) for i, r in enumerate(sl)])
        assert {k for k, f in shown if f} == {sl[p[2]]["key"] for p in front}
        title = chart.locator(f'g.pt[data-key="{sl[0]["key"]}"] title').text_content()
        assert f"subset all, order {sl[0]['poly_order']}" in title
        assert sorted(pts()) == sorted(r["key"] for r in sl) and set(lines()) == {"all"}
        tip = poly.locator(f'g.pt[data-key="{sl[0]["key"]}"] title').text_content()
        assert (f"subset all, order {sl[0]['poly_order']}, {sl[0]['sh_bands']} bands, {sl[0]['samples']} samples, "
                f"tau {sl[0]['tau']}, alpha {sl[0]['alpha']}") in tip
        # a click on a point of the order chart opens its images
        pick = sl[-1]["key"]
        poly.locator(f'g.pt[data-key="{pick}"]').dispatch_event("click")
        page.wait_for_function(f"document.getElementById('viewer').dataset.key === '{pick}' && "
                               "document.getElementById('viewer').dataset.ready === '1'")
        poly.scroll_into_view_if_needed()
        poly.screenshot(path=str(SHOTS / "order-chart-slice.png"))
        chart.scroll_into_view_if_needed()
        page.locator("#slices").screenshot(path=str(SHOTS / "slices.png"))
        chart.screenshot(path=str(SHOTS / "pareto-bytes-slice.png"))
        page.screenshot(path=str(SHOTS / "report-full.png"), full_page=True)
        b.close()
    assert not errors, errors
    assert all(u.startswith(("file:", "data:", "blob:")) for u in requests), \
        [u for u in requests if not u.startswith(("file:", "data:", "blob:"))]


def _edited_copy(folder, dst, edits):
    """A copy of a results folder whose rows get ``edits`` (key -> {column: value})."""
    import json
    shutil.copytree(folder, dst, ignore=shutil.ignore_patterns("report*", "stability"))
    lines = (dst / "results.jsonl").read_text().splitlines()
    out = []
    for ln in lines:
        r = json.loads(ln)
        r.update(edits.get(r["key"], {}))
        out.append(json.dumps(r, sort_keys=True))
    (dst / "results.jsonl").write_text("\n".join(out) + "\n")
    return dst


def test_regression_view_orders_by_regression(report, tmp_path):
    """--baseline: a configuration made 10 SE worse in this run than in the baseline comes first and is
    flagged; one made 10 SE better comes last, flagged as better; an unchanged one is neither (z = 0).
    Negative control: the same folder against itself shows no regression at all."""
    import json
    from furprt.reports.html import build_report
    folder = report.parent.parent
    rows = [r for r in json.loads((folder / "results.json").read_text()) if r["status"] == "ok"]
    worse, better = rows[0], rows[1]
    from furprt.reports.results import total_se
    se = lambda r: total_se(r, "direct_rmse")
    # the baseline had the 'worse' row 10 SE lower, and the 'better' row 10 SE higher
    old = _edited_copy(folder, tmp_path / "old", {
        worse["key"]: {"direct_rmse": worse["direct_rmse"] - 10 * se(worse)},
        better["key"]: {"direct_rmse": better["direct_rmse"] + 10 * se(better)}})
    res = build_report(folder, tmp_path / "rep", baseline=old)
    assert res["warnings"] == []
    from playwright.sync_api import sync_playwright
    errors = []
    with sync_playwright() as p:
        b = _browser(p)
        page = b.new_page(viewport={"width": 1280, "height": 1400})
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(res["report"].resolve().as_uri())
        page.wait_for_function("document.getElementById('viewer').dataset.ready === '1'", timeout=20000)
        keys = page.evaluate("Array.from(document.querySelectorAll('#regressions tbody tr')).map(t => t.dataset.key)")
        worst = page.evaluate("Array.from(document.querySelectorAll('#regressions tbody tr')).map(t => +t.dataset.worst)")
        assert keys[0] == worse["key"] and keys[-1] == better["key"] and len(keys) == len(rows)
        # z = 10 SE / sqrt(SE^2 + SE^2): both runs' noise counted
        z10 = 10 / 2 ** 0.5
        assert worst == sorted(worst, reverse=True) and abs(worst[0] - z10) < 0.01 * z10
        rmse_z = page.evaluate("Array.from(document.querySelectorAll('#regressions tbody tr')).map(t => +t.cells[2].dataset.v)")
        assert abs(rmse_z[-1] + z10) < 0.01 * z10 and all(z == 0 for z in rmse_z[1:-1])
        first = page.locator("#regressions tbody tr").first
        assert first.locator("td").nth(1).inner_text() == "1" and "fail" in first.locator("td").nth(2).get_attribute("class")
        assert "pass" in page.locator("#regressions tbody tr").last.locator("td").nth(2).get_attribute("class")
        mid = page.locator("#regressions tbody tr").nth(1)
        assert mid.locator("td").nth(1).inner_text() == "0"
        # a click shows this run's and the baseline's images side by side
        first.click()
        page.wait_for_function(f"document.getElementById('viewer').dataset.key === '{worse['key']}' && "
                               "document.getElementById('viewer').dataset.ready === '1'")
        assert page.locator('[data-panel="base"] canvas.img').count() == 1
        assert page.evaluate("document.querySelector('[data-panel=base] canvas.img').width") == 16
        assert page.evaluate("document.documentElement.scrollWidth") <= 1280
        SHOTS.mkdir(parents=True, exist_ok=True)
        page.locator("#regressions").screenshot(path=str(SHOTS / "regressions.png"))
        page.screenshot(path=str(SHOTS / "regressions-page.png"), full_page=False)
        b.close()
    assert not errors, errors
    same = build_report(folder, tmp_path / "same", baseline=folder)
    html = same["report"].read_text()
    assert 'class="fail"' not in html[html.index('id="regressions"'):html.index("</table>", html.index('id="regressions"'))]


def test_report_bad_inputs(report, tmp_path, capsys):
    """Each bad input of issue 20: the report is written with a warning naming what is missing or not
    comparable (CLI exit 0), or, with nothing to report, exit 2 naming the folder. The CLI's ``main`` runs
    in this process (its exit code, stdout and stderr as a child's would be; a child per case cost ~7 s)."""
    import json
    from types import SimpleNamespace
    from furprt.cli import main
    folder = report.parent.parent
    rows = [r for r in json.loads((folder / "results.json").read_text()) if r["status"] == "ok"]

    def cli(*args):
        capsys.readouterr()
        try:
            rc = main(["report", *map(str, args), "--json"])
        except SystemExit as e:                      # argparse's own exits
            rc = e.code
        out = capsys.readouterr()
        return SimpleNamespace(returncode=rc, stdout=out.out, stderr=out.err)
    # a missing image file
    miss = _edited_copy(folder, tmp_path / "miss", {})
    (miss / "images" / f"{rows[0]['key']}.npz").unlink()
    r = cli(miss, "-o", tmp_path / "r1")
    assert r.returncode == 0, r.stderr
    assert rows[0]["key"] in r.stderr and "missing image" in r.stderr
    assert rows[0]["key"] in json.loads(r.stdout)["warnings"][0] and (tmp_path / "r1" / "index.html").is_file()
    # rows from another furprt version and image size
    mixed = _edited_copy(folder, tmp_path / "mixed", {rows[1]["key"]: {"versions": json.dumps({"furprt": "0.0.1"}),
                                                                       "resolution": "8x8"}})
    r = cli(mixed, "-o", tmp_path / "r2")
    assert r.returncode == 0 and "2 furprt versions" in r.stderr and "2 image sizes" in r.stderr, r.stderr
    # a baseline of other scenes
    other = _edited_copy(folder, tmp_path / "other", {k["key"]: {"scene_name": "bunny"} for k in rows})
    r = cli(folder, "-o", tmp_path / "r3", "--baseline", other)
    assert r.returncode == 0 and "none of these scenes" in r.stderr, r.stderr
    # a folder with no rows: nothing to report
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "results.jsonl").write_text("")
    r = cli(empty, "-o", tmp_path / "r4")
    assert r.returncode == 2 and str(empty) in r.stderr and "no successful" in r.stderr, r.stderr
    assert not (tmp_path / "r4" / "index.html").exists()


def test_stability_folder_reports_on_its_own(report, tmp_path):
    """`furprt report STUDY/stability` (a stability study alone): its cases' rows and heat maps."""
    from furprt.reports.html import build_report
    res = build_report(report.parent.parent / "stability", tmp_path / "stab")
    html = res["report"].read_text()
    assert html.count("<table class='heat'>") >= 2 and 'id="configs"' in html
    assert (tmp_path / "stab" / "img").is_dir() and any((tmp_path / "stab" / "img").glob("*.exr"))


@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="Debian's chromium is not installed")
def test_check_report_orders_by_regression_and_a_row_loads_its_images(check_report):
    """A check's output in Chromium: the regressed check ("b", x0.85) is the first row, failed; a click on
    each row loads that check's images (its name in the viewer, the readout at a pixel equal to that check's
    EXRs: this run against the baseline image, and z equal to the check's z map); the ground truth is shown
    beside them. Negative control: the readout differs from the other check's EXRs at that pixel."""
    import json
    from playwright.sync_api import sync_playwright
    out = check_report.parent.parent
    doc = {e["check"]: e for e in json.loads((out / "check.json").read_text())["checks"]}
    errors = []
    with sync_playwright() as p:
        b = _browser(p)
        page = b.new_page(viewport={"width": 1280, "height": 1400})
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(check_report.resolve().as_uri())
        page.wait_for_function("document.getElementById('viewer').dataset.ready === '1'", timeout=20000)
        rows = page.evaluate("Array.from(document.querySelectorAll('#checks tbody tr')).map(t => "
                             "[t.dataset.key, +t.dataset.regression, t.dataset.status])")
        assert [r[0] for r in rows] == ["b", "a"] and rows[0][2] == "failed" and rows[1][2] == "ok"
        assert rows[0][1] > 1 >= rows[1][1] and rows[0][1] == pytest.approx(doc["b"]["regression"], rel=1e-5)
        assert "fail" in page.locator("#checks tbody tr").first.locator("td").nth(2).get_attribute("class")
        SHOTS.mkdir(parents=True, exist_ok=True)
        for k in ("a", "b"):
            page.locator(f'#checks tr[data-key="{k}"]').click()
            page.wait_for_function(f"document.getElementById('viewer').dataset.key === '{k}' && "
                                   "document.getElementById('viewer').dataset.ready === '1'")
            got = _hover(page, 8, 7, 16)
            want = _expected(check_report, k, 8, 7)
            assert all(_close(got[q], want[q]) for q in want), (k, got, want)
            other = _expected(check_report, "a" if k == "b" else "b", 8, 7)
            assert not _close(got["test"], other["test"])
            z = read_exr_half(out / doc[k]["images"]["z"])["Y"][7, 8]
            # the viewer's z is from half floats: within their rounding (2^-11 relative, each luminance and SE)
            tol = 2 ** -10 * (abs(want["test"][0]) + abs(want["ref"][0])) / want["diff"][1] + 2 ** -9 * abs(float(z))
            assert abs(got["z"][0] - float(z)) <= tol, (got["z"], z, tol)
            assert page.evaluate("document.querySelector('[data-panel=base] canvas.img').width") == 16
            assert "baseline image" in page.locator("#v-ab-label").inner_text() or \
                "this run" in page.locator("#v-ab-label").inner_text()
        assert page.evaluate("document.documentElement.scrollWidth") <= 1280
        page.locator("#checks tr[data-key=b]").click()
        page.wait_for_function("document.getElementById('viewer').dataset.key === 'b'")
        page.evaluate("window.scrollTo(0, 0)")
        page.screenshot(path=str(SHOTS / "check-report.png"), full_page=False)
        b.close()
    assert not errors, errors
