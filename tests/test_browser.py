"""The HTML report in a real headless browser (Debian's Chromium through Playwright)."""
import os
import shutil

import pytest

from conftest import ROOT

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
    run_study(st, progress=False, budget_resolution=[6, 6])
    run_stability(str(scene), out / "stability", gt_spp=16, resolution=[12, 12], progress=False,
                  only=("alpha", "poly_overfit"))
    return write_report(out, out / "report")


def test_report_flip_png_is_flip_evaluators_map(report):
    """The FLIP map in the report has the image's shape and is flip-evaluator's map over the object,
    with the exposure range computed from the reference's object pixels."""
    import base64
    import io
    import json
    import re
    import numpy as np
    from matplotlib.image import imread
    from furprt.imaging import false_colour
    from furprt.reports import layout
    from furprt.reports.metrics import flip_exposure, flip_map, object_mask
    html = report.read_text()
    key = re.search(r'<div class="compare" data-key="([0-9a-f]+)"', html).group(1)
    src = re.search(r'data-key="%s".*?<img class="flip" alt="FLIP" data-h="(\d+)" data-w="(\d+)" '
                    r'src="data:image/png;base64,([^"]+)"' % key, html, re.S)
    png = imread(io.BytesIO(base64.b64decode(src.group(3))))[..., :3]
    folder = report.parent.parent
    row = next(r for r in json.loads((folder / "results.json").read_text()) if r["key"] == key)
    t = layout.load_image(layout.config_image(folder, key))
    g = layout.load_image(layout.gt_image(folder, row["gt_hash"], "direct"))
    fm = flip_map(t.mean, g.mean, flip_exposure(g.mean[object_mask(t, g)]))
    assert png.shape == fm.shape + (3,) == (16, 16, 3) and (int(src.group(1)), int(src.group(2))) == fm.shape
    assert np.abs(png - false_colour(fm, 1.0)).max() <= 1.5 / 255


def test_report_is_self_contained_and_escaped(report):
    html = report.read_text()
    assert "pl<b>ane" not in html and "pl&lt;b&gt;ane &amp; &#x27;x&#x27;" in html
    import re
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html)
    for f in ("report.js", "report.css"):
        assert (report.parent / f).is_file()


@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="Debian's chromium is not installed")
def test_report_in_headless_chromium(report, tmp_path):
    from playwright.sync_api import sync_playwright
    errors, requests = [], []
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                              args=["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                                    "--disable-background-networking", "--disable-component-update", "--disable-sync"])
        page = b.new_page(viewport={"width": 1300, "height": 2000})
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("request", lambda r: requests.append(r.url))
        page.goto(report.resolve().as_uri())
        page.wait_for_function("document.body.dataset.ready === '1'", timeout=20000)
        # charts rendered: inline SVGs with drawn paths and a non-zero size
        n_svg = page.evaluate("document.querySelectorAll('.chart svg').length")
        sizes = page.evaluate("Array.from(document.querySelectorAll('.chart svg')).map(s => s.getBoundingClientRect().width * s.querySelectorAll('path').length)")
        assert n_svg >= 4 and all(s > 0 for s in sizes)
        # the A/B toggle changes the image shown
        cv = page.locator(".compare canvas[data-img=ab]").first
        before = cv.evaluate("c => c.toDataURL()")
        assert page.locator(".compare").first.get_attribute("data-showing") == "gt"
        page.keyboard.press("t")
        after = cv.evaluate("c => c.toDataURL()")
        assert page.locator(".compare").first.get_attribute("data-showing") == "prt"
        assert before != after
        # exposure changes the pixels
        page.evaluate("const s = document.getElementById('exposure'); s.value = 2; s.dispatchEvent(new Event('input'))")
        assert cv.evaluate("c => c.toDataURL()") != after
        # the table sorts
        page.locator("#configs th").nth(2).click()
        assert page.locator("#configs th").nth(2).get_attribute("data-order") == "asc"
        # stability heat map present
        assert page.locator("table.heat").count() >= 2
        shot = tmp_path / "report.png"
        page.screenshot(path=str(shot), full_page=True)
        b.close()
    assert shot.stat().st_size > 10000
    assert not errors, errors
    assert all(u.startswith(("file:", "data:")) for u in requests), [u for u in requests if not u.startswith(("file:", "data:"))]
