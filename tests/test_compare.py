"""`furprt compare` and furprt.reports.compare: known differences, noise-only differences, refusals."""
import json
import math

import numpy as np
import pytest

from furprt.cli import main
from furprt.errors import InputError
from furprt.io import read_exr, write_exr
from furprt.reports.compare import compare_images

H, W = 24, 32


def _scene(seed=0):
    """A true image with a black border (4 rows) and noise of known variance for A and B."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(0.2, 1.0, (H, W, 3))
    t[:4] = 0
    var = np.where(t > 0, 1e-4, 0.0)
    return rng, t, var


def _noisy(rng, x, var):
    return x + rng.normal(size=x.shape) * np.sqrt(var)


def test_known_scale_ratio_in_its_interval_and_rmse_by_hand():
    rng, t, var = _scene()
    a, b = _noisy(rng, t, var), _noisy(rng, 1.02 * t, var)
    c = compare_images(a, b, var, var)
    m = np.any(a != 0, -1) | np.any(b != 0, -1)
    assert c.pixels == int(m.sum()) == (H - 4) * W and c.mask_source == "non-zero pixels of either image"
    assert math.isclose(c.metrics["rmse"].value, math.sqrt(np.mean((b[m] - a[m]) ** 2)), rel_tol=1e-12)
    lo, hi = c.ratio["ci"]
    assert lo < 1.02 < hi and not lo < 1.0 < hi                       # contains the truth, excludes "no change"
    assert math.isclose(c.ratio["value"], np.sum(b[m] @ [0.2126, 0.7152, 0.0722]) / np.sum(a[m] @ [0.2126, 0.7152, 0.0722]))
    r = c.metrics["rmse"]
    true_rms = math.sqrt(np.mean((0.02 * t[m]) ** 2))
    assert not r.at_floor and abs(r.corrected - true_rms) < 4 * r.se   # the noise removed, the 2 % left
    assert c.noise == "known" and c.z is not None and np.all(c.z[~m] == 0)
    assert "mean ratio B/A" in c.text() and "95% CI" in c.text()


def test_noise_only_difference_is_at_the_floor_and_a_real_one_is_not():
    rng, t, var = _scene(1)
    zero = np.zeros_like(var)
    c = compare_images(t, _noisy(rng, t, var), zero, var)            # A noise-free, B = A + noise of var
    for k in ("rmse", "relmse", "psnr"):
        assert c.metrics[k].at_floor, (k, c.metrics[k])
    assert "at the noise floor" in c.text()
    assert abs(c.metrics["z_pass"].value - 0.9973) < 0.01
    lo, hi = c.ratio["ci"]
    assert lo < 1.0 < hi
    # negative control: 3 % brighter with the same noise is detected
    d = compare_images(t, _noisy(rng, 1.03 * t, var), zero, var)
    assert not d.metrics["rmse"].at_floor and d.metrics["rmse"].significance > 10 and d.ratio["ci"][0] > 1.0


def test_identical_images_and_unknown_noise():
    rng, t, var = _scene(2)
    c = compare_images(t, t.copy())
    assert c.metrics["rmse"].value == 0 and c.ratio["value"] == 1.0 and c.ratio["ci"] is None
    assert c.noise == "unknown" and c.z is None and "z_pass" not in c.metrics
    e = c.summary()["metrics"]["rmse"]
    assert e["corrected"] is None and e["noise_floor"] is None and "noise unknown" in c.text()
    k = compare_images(t, t.copy(), var, var)
    assert k.metrics["rmse"].value == 0 and k.metrics["rmse"].at_floor and np.all(k.z == 0)
    one = compare_images(t, t + 0.01, None, var)
    assert one.noise == "B only" and "A taken as noise-free" in one.text()
    with pytest.raises(InputError, match=r"image shapes differ: A .* \(24, 32, 3\), B .* \(10, 32, 3\)"):
        compare_images(t, t[:10])


def test_mask_and_coverage_choose_the_pixels():
    from furprt.reports.metrics import Image
    rng, t, var = _scene(3)
    mask = np.zeros((H, W)); mask[10:14, 5:9] = 1
    c = compare_images(t, 1.1 * t, mask=mask)
    assert c.pixels == 16 and c.mask_source == "given"
    assert math.isclose(c.metrics["rmse"].value, math.sqrt(np.mean((0.1 * t[10:14, 5:9]) ** 2)))
    cov = np.zeros((H, W)); cov[:, :3] = 0.5
    d = compare_images(Image(t, coverage=cov), Image(1.1 * t, coverage=cov))
    assert d.pixels == 3 * H and d.mask_source == "coverage"


def _files(tmp_path, scale=1.02, b_shape=None):
    rng, t, var = _scene(4)
    a, b = _noisy(rng, t, var), _noisy(rng, scale * t, var)
    if b_shape is not None:
        b = b[:b_shape]
    p = {k: tmp_path / f"{k}.exr" for k in ("a", "b", "va", "vb")}
    for k, x in zip(p, (a, b, var, var)):
        write_exr(p[k], x.astype(np.float32))
    return p, read_exr(p["a"])[0], read_exr(p["b"])[0]


def test_cli_json_html_and_exr(tmp_path, capsys):
    import base64
    import re
    p, a, b = _files(tmp_path)
    out = tmp_path / "view"
    rc = main(["compare", str(p["a"]), str(p["b"]), "--var-a", str(p["va"]), "--var-b", str(p["vb"]),
               "-o", str(out), "--json"])
    assert rc == 0
    j = json.loads(capsys.readouterr().out)
    lo, hi = j["mean_ratio_b_over_a"]["ci"]
    assert lo < 1.02 < hi and j["noise"] == "known" and j["pixels"] == (H - 4) * W
    m = np.any(a != 0, -1) | np.any(b != 0, -1)
    assert math.isclose(j["metrics"]["rmse"]["value"], math.sqrt(np.mean((b[m].astype(float) - a[m]) ** 2)), rel_tol=1e-9)
    assert j["metrics"]["rmse"]["at_floor"] is False and j["metrics"]["rmse"]["se"] > 0
    diff, _ = read_exr(out / "difference.exr", allow_negative=True)
    assert np.allclose(diff, b.astype(np.float64) - a, atol=1e-6)
    import OpenEXR
    with OpenEXR.File(str(out / "z.exr"), separate_channels=True) as f:
        z, zm = (np.asarray(f.channels()[k].pixels) for k in ("Y", "mask"))
    assert np.array_equal(zm.astype(bool), m) and np.all(z[~m] == 0) and np.std(z[m]) > 0.5
    html = (out / "index.html").read_text()
    data = json.loads(re.search(r'<script type="application/json" id="image-data">(.*?)</script>', html, re.S).group(1))
    img = data["cmp"]["gt"]
    a_back = np.frombuffer(base64.b64decode(img["data"]), np.float32).reshape(img["h"], img["w"], 3)
    assert np.array_equal(a_back, a) and (img["h"], img["w"]) == (H, W)
    b_back = np.frombuffer(base64.b64decode(data["cmp"]["prt"]["data"]), np.float32).reshape(H, W, 3)
    assert np.array_equal(b_back, b)
    assert html.count("data:image/png;base64,") >= 4                  # difference, z map, two colour bars
    assert 'src="report.js"' in html and (out / "report.js").is_file() and (out / "report.css").is_file()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html)
    assert json.loads((out / "compare.json").read_text())["pixels"] == j["pixels"]
    # human output: the same numbers
    assert main(["compare", str(p["a"]), str(p["b"]), "--var-a", str(p["va"]), "--var-b", str(p["vb"])]) == 0
    text = capsys.readouterr().out
    assert "rmse" in text and f"{j['metrics']['rmse']['value']:.4g}" in text and "95% CI" in text
    # without variances: raw only, said so, no z map written
    out2 = tmp_path / "raw"
    assert main(["compare", str(p["a"]), str(p["b"]), "-o", str(out2), "--json"]) == 0
    j2 = json.loads(capsys.readouterr().out)
    assert j2["noise"] == "unknown" and "noise unknown" in j2["noise_note"] and "z_pass" not in j2["metrics"]
    assert (out2 / "index.html").is_file() and not (out2 / "z.exr").exists()


def test_cli_refusals(tmp_path, capsys):
    p, a, b = _files(tmp_path, b_shape=10)
    out = tmp_path / "never"
    rc = main(["compare", str(p["a"]), str(p["b"]), "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "(24, 32, 3)" in err and "(10, 32, 3)" in err and not out.exists()
    damaged = tmp_path / "damaged.exr"
    damaged.write_bytes(p["a"].read_bytes()[:300])
    rc = main(["compare", str(p["a"]), str(damaged), "--json"])
    cap = capsys.readouterr()
    assert rc == 2 and str(damaged) in json.loads(cap.out)["error"] and "Traceback" not in cap.err
    mask = tmp_path / "mask.exr"
    write_exr(mask, np.ones((5, 5), np.float32))
    rc = main(["compare", str(p["a"]), str(p["a"]), "--mask", str(mask)])
    assert rc == 2 and str(mask) in capsys.readouterr().err
    rc = main(["compare", str(p["a"]), str(tmp_path / "missing.exr")])
    assert rc == 2 and "missing.exr: file not found" in capsys.readouterr().err


def test_cli_every_damaged_exr_exits_2(bad_inputs, tmp_path, capsys):
    p, _, _ = _files(tmp_path)
    files = sorted(f for f in bad_inputs.iterdir() if not f.name.endswith(".rst"))
    for f in files:
        rc = main(["compare", str(p["a"]), str(f)])
        err = capsys.readouterr().err
        assert rc == 2 and str(f) in err, (f.name, rc, err[-300:])


@pytest.mark.skipif(not __import__("os").path.exists("/usr/bin/chromium"), reason="Debian's chromium is not installed")
def test_compare_page_in_headless_chromium(tmp_path):
    """The page works offline: A/B toggle (with the files' names), exposure; no request leaves file:."""
    from playwright.sync_api import sync_playwright
    from furprt.reports.compare import write_comparison
    rng, t, var = _scene(5)
    c = compare_images(_noisy(rng, t, var), _noisy(rng, 1.1 * t, var), var, var, names=("ref<1>.exr", "test.exr"))
    out = tmp_path / "view"
    write_comparison(c, out)
    errors, requests = [], []
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path="/usr/bin/chromium", headless=True,
                              args=["--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
                                    "--disable-component-update", "--disable-sync"])
        page = b.new_page(viewport={"width": 1300, "height": 900})
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("request", lambda r: requests.append(r.url))
        page.goto((out / "index.html").resolve().as_uri())
        page.wait_for_function("document.body.dataset.ready === '1'", timeout=20000)
        cv = page.locator(".compare canvas[data-img=ab]").first
        before = cv.evaluate("c => c.toDataURL()")
        assert page.locator(".ab-label").text_content() == "A: ref<1>.exr"
        page.keyboard.press("t")
        assert page.locator(".ab-label").text_content() == "B: test.exr" and cv.evaluate("c => c.toDataURL()") != before
        after = cv.evaluate("c => c.toDataURL()")
        page.evaluate("const s = document.getElementById('exposure'); s.value = 2; s.dispatchEvent(new Event('input'))")
        assert cv.evaluate("c => c.toDataURL()") != after
        page.screenshot(path=str(tmp_path / "compare.png"), full_page=True)
        b.close()
    assert not errors, errors
    assert all(u.startswith(("file:", "data:")) for u in requests)
    import shutil
    shutil.copy(tmp_path / "compare.png", "/tmp/cmp_compare.png")
