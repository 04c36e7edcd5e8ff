"""CI thresholds detect regressions: relative to a stored baseline, never inside the noise."""
import json
from pathlib import Path

import numpy as np
import pytest

from furprt.reports import check as C

TOML = """
[[check]]
name = "sphere-small"
scene = "sphere"
set = {{ "camera.resolution" = [24, 24] }}
gt_spp = 128
config = {{ subset = "1,4,7,10,13,16", poly_order = 3, sh_bands = 4, samples = 32, tau = "traced" }}
metrics = ["direct_rmse"]
margin = {margin}
"""


@pytest.fixture()
def thresholds(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text(TOML.format(margin=0.10))
    return p


def _inject(monkeypatch, factor):
    """A regression in the method: every relit image scaled by ``factor``."""
    from furprt.method import estimate
    orig = estimate.BakedSet.relight_stats

    def scaled(self, light, colours=None):
        m, v, vl = orig(self, light, colours)
        return m * factor, None if v is None else v * factor ** 2, None if vl is None else vl * factor ** 2
    monkeypatch.setattr(estimate.BakedSet, "relight_stats", scaled)


def test_baseline_then_regression_fails_and_new_seed_passes(thresholds, tmp_path, monkeypatch):
    base = tmp_path / "t.baseline.json"
    res = C.run_checks(thresholds)                     # no baseline yet: a baseline bound cannot pass
    assert res[0]["status"] == "failed" and "no baseline" in res[0]["rows"][0]["note"]
    reps = [C.run_checks(thresholds, seed=k, gt_seed=0, refuse_stale=False) for k in (1, 2, 3, 4)]
    C.write_baseline(base, res, replicas=reps)
    doc = json.loads(base.read_text())
    prov = doc["checks"]["sphere-small"]["provenance"]
    assert prov["gt_spp"] == 128 and "commit" in prov and "versions" in prov and prov["scene_hash"]
    assert doc["checks"]["sphere-small"]["image"]["seed_offsets"] == [0, 1, 2, 3, 4]
    ok = C.run_checks(thresholds)
    assert ok[0]["status"] == "ok", ok[0]["rows"]
    row = ok[0]["rows"][0]
    assert row["bound"] > row["baseline"] and row["margin_used"] >= 0.10
    # noise alone (every seed changed) stays inside the bound
    seeded = C.run_checks(thresholds, seed=11)
    assert seeded[0]["status"] == "ok", seeded[0]["rows"]
    assert seeded[0]["rows"][0]["value"] != row["value"]
    # a 5 % error in the method is caught, of either sign: the brighter one by the distance to the
    # ground truth too, the darker one (the method is biased bright) by the baseline image alone
    for f in (1.05, 0.95):
        _inject(monkeypatch, f)
        bad = C.run_checks(thresholds)
        assert bad[0]["status"] == "failed", (f, bad[0]["rows"])
        change = [x for x in bad[0]["rows"] if x["metric"] == "image_change"][0]
        assert not change["ok"] and np.sign(change["value"]) == np.sign(f - 1)
        monkeypatch.undo()
    im = bad[0]["images"]
    assert im["test"].shape == im["reference"].shape == (24, 24, 3) and im["mask"].any()


def test_margin_cannot_go_below_the_noise(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text(TOML.format(margin=0.0))
    res = C.run_checks(p)
    C.write_baseline(tmp_path / "t.baseline.json", res)
    again = C.run_checks(p, seed=5)
    row = again[0]["rows"][0]
    assert row["margin_used"] > 0 and "noise-limited" in row["note"]
    assert row["ok"], row
    # a baseline of one seed holds no baseline image: its comparison fails and says so
    img = [x for x in again[0]["rows"] if x["metric"] == "image_change"][0]
    assert not img["ok"] and "no baseline image" in img["note"] and again[0]["status"] == "failed"


def test_missing_data_is_skipped_with_the_reason(tmp_path, monkeypatch):
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("FURPRT_DATA", str(empty))
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cache"))
    p = tmp_path / "t.toml"
    p.write_text(TOML.format(margin=0.1).replace('scene = "sphere"', 'scene = "plane-121"'))
    res = C.run_checks(p)
    assert res[0]["status"] == "skipped" and "kerner-parking-lot" in res[0]["reason"]


@pytest.mark.parametrize("body, msg", [
    ('[[check]]\nscene = "sphere"\nconfig = {}\nmetrics = ["direct_bogus"]\n', "direct_bogus"),
    ('[[check]]\nscene = "sphere"\nconfig = {}\nmetrics = ["direct_ssim"]\n', "use 'bounds' for ssim"),
    ('[[check]]\nscene = "sphere"\nconfig = { nope = 1 }\nbounds = { direct_rmse = 1 }\n', "unknown config keys"),
    ('[[check]]\nscene = "sphere"\nconfig = {}\n', "give 'metrics'"),
    ('[[check]]\nscene = "sphere"\nconfig = {}\nmetrics = ["direct_rmse"]\nmargin = -1\n', "margin"),
])
def test_bad_thresholds_name_the_problem(tmp_path, body, msg):
    from furprt.errors import SpecError
    p = tmp_path / "t.toml"
    p.write_text(body)
    with pytest.raises(SpecError, match=msg):
        C.load_thresholds(p)


def test_cli_failing_check_writes_junit_images_and_exits_1(tmp_path):
    import subprocess
    import sys
    import xml.etree.ElementTree as ET
    from conftest import ROOT
    p = tmp_path / "t.toml"
    p.write_text('[[check]]\nname = "tiny"\nscene = "sphere"\nset = { "camera.resolution" = [12, 12] }\ngt_spp = 16\n'
                 'config = { subset = "1,16", poly_order = 0, sh_bands = 2, samples = 8 }\n'
                 'bounds = { direct_rmse = 1e-9, direct_ssim = 0.0 }\n')
    cli = [sys.executable, "-m", "furprt.cli", "check", "--thresholds", str(p), "--quiet"]
    r = subprocess.run(cli + ["--junit", str(tmp_path / "j.xml"), "--out", str(tmp_path / "img"), "--json"],
                       capture_output=True, text=True, cwd=ROOT, env=dict(__import__("os").environ,
                                                                           GITHUB_STEP_SUMMARY=str(tmp_path / "s.md")))
    assert r.returncode == 1, r.stderr
    j = json.loads(r.stdout)
    assert not j["ok"] and j["checks"][0]["status"] == "failed"
    case = ET.parse(tmp_path / "j.xml").getroot().find(".//testcase")
    fail = case.find("failure")
    assert fail is not None and "direct_rmse" in fail.get("message", "") + (fail.text or "")
    names = sorted(x.name for x in (tmp_path / "img").iterdir())
    assert any(n.endswith(".exr") for n in names) and any(n.endswith(".png") for n in names)
    assert any("z" in n for n in names) and any("difference" in n or "diff" in n for n in names)
    assert "direct_rmse" in (tmp_path / "s.md").read_text()
    # the results folder and its report, which the failure names (the link a CI failure follows)
    assert Path(j["written"]["report"]) == tmp_path / "img" / "report" / "index.html" and Path(j["written"]["report"]).is_file()
    assert json.loads((tmp_path / "img" / "check.json").read_text())["checks"][0]["status"] == "failed"
    rep = j["written"]["report"]                            # ... and so do the JUnit file and the step summary
    assert ET.parse(tmp_path / "j.xml").getroot().find(".//properties/property[@name='report']").get("value") == rep
    assert f"the check's report: {rep}" in fail.text and f"`{rep}`" in (tmp_path / "s.md").read_text()
    # the same thresholds with reachable bounds pass
    p.write_text(p.read_text().replace("direct_rmse = 1e-9", "direct_rmse = 1.0"))
    r = subprocess.run(cli + ["--out", str(tmp_path / "img2")], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"the check's report: {tmp_path / 'img2' / 'report' / 'index.html'}" in r.stdout and "FAILED" not in r.stdout


def test_tune_warns_when_a_bound_is_below_the_noise_floor(tmp_path):
    import subprocess
    import sys
    from conftest import ROOT
    args = [sys.executable, "-m", "furprt.cli", "tune", "sphere", "--subsets", "1,16", "--poly-orders", "1",
            "--sh-bands", "2", "--samples", "8", "--gt-spp", "8", "--resolution", "10x10", "-o", str(tmp_path / "t"),
            "--quiet", "--json", "--metrics", "rmse", "--groups", "2"]
    r = subprocess.run(args + ["--max", "rmse=1e-6"], capture_output=True, text=True, cwd=ROOT)
    j = json.loads(r.stdout)
    assert r.returncode == 1 and not j["found"]
    w = " ".join(j["warnings"])
    assert "below what the noise resolves at 8 spp" in w and "--gt-spp" in w
    need = int(w.split("--gt-spp ")[1].split(")")[0])
    assert need > 8 * 100
    r = subprocess.run(args + ["--max", "rmse=1.0"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and json.loads(r.stdout)["warnings"] == []


def _result(check, mse, se_sq=1e-8):
    mv = {"value": mse ** 0.5, "corrected": mse ** 0.5, "se": None, "se_sq": se_sq, "best": mse ** 0.5,
          "mse_corrected": mse, "noise_floor": 0.0, "display": "x", "at_floor": False}
    return {"check": check, "status": "ok", "measured": {"direct_rmse": mv}, "meta": {}, "rows": []}


def test_baseline_stores_the_spread_over_seeds_and_the_bound_stays_outside_it(tmp_path):
    """The method's own sampling (redrawn by a new seed, frozen by a fixed one) is in no image
    variance; the spread over the baseline's seeds is, and a bound never sits inside it."""
    path = tmp_path / "b.json"
    mses = [1.0e-5, 1.3e-5, 0.8e-5, 1.2e-5]
    C.write_baseline(path, [_result("c", mses[0])], replicas=[[_result("c", m)] for m in mses[1:]])
    doc = json.loads(path.read_text())["checks"]["c"]
    base = doc["values"]["direct_rmse"]
    assert doc["provenance"]["seeds"] == 4 and base["seed_values"] == mses
    assert base["seed_sd"] == pytest.approx(np.std(mses, ddof=1))
    row = C._bound_row("direct_rmse", _result("c", 1.0e-5)["measured"]["direct_rmse"], base, 0.10)
    assert row["bound"] ** 2 == pytest.approx(1e-5 + C.NOISE_SIGMAS * 2 ** 0.5 * np.std(mses, ddof=1))
    assert "spread over seeds" in row["note"] and "noise-limited" in row["note"]
    # a replica inside the spread passes; without the spread (SE only) the same value would fail
    assert C._bound_row("direct_rmse", _result("c", 1.3e-5)["measured"]["direct_rmse"], base, 0.10)["ok"]
    no_spread = {k: v for k, v in base.items() if k not in ("seed_sd", "seed_values")}
    assert not C._bound_row("direct_rmse", _result("c", 1.3e-5)["measured"]["direct_rmse"], no_spread, 0.10)["ok"]


# ---------------------------------------------------------------------------- a check's output reports (issue 20)

TWO = """
[[check]]
name = "{a}"
scene = "sphere"
set = {{ "camera.resolution" = [16, 16] }}
gt_spp = 16
config = {{ subset = "1,16", poly_order = 0, sh_bands = 2, samples = 8 }}
metrics = ["direct_rmse"]
"""


def _scaled(f):
    from furprt.reports.metrics import Image
    return lambda im: Image(im.mean * f, None if im.var is None else im.var * f * f,
                            None if im.var_lum is None else im.var_lum * f * f, im.coverage, im.dof)


@pytest.fixture(scope="module")
def two_checks(tmp_path_factory):
    """Two identical 16x16 checks ("a", "b") with a baseline of 3 seeds; their results as run (ok) and with
    the method's image x0.85 (failed), from one render each."""
    d = tmp_path_factory.mktemp("checks")
    p = d / "t.toml"
    p.write_text(TWO.format(a="a") + TWO.format(a="b"))
    memo = {}
    res = C.run_checks(p, memo=memo)
    C.write_baseline(d / "t.baseline.json", res,
                     replicas=[C.run_checks(p, seed=k, gt_seed=0, refuse_stale=False) for k in (1, 2)])
    ok = C.run_checks(p, memo=memo)
    bad = C.run_checks(p, memo=memo, perturb=_scaled(0.85))
    return {"dir": d, "thresholds": p, "ok": ok, "bad": bad}


def _exr(path):
    import OpenEXR
    with OpenEXR.File(str(path)) as f:
        ch = {k: np.asarray(v.pixels) for k, v in f.channels().items()}
    if "RGB" in ch:
        rgb = ch.pop("RGB")
        ch.update(R=rgb[..., 0], G=rgb[..., 1], B=rgb[..., 2])
    return ch


def test_check_output_is_a_results_folder_that_reports(two_checks, tmp_path):
    """check.json holds every check's verdicts, bounds, detection limits, ratio with CI, z statistics and
    distances; the images are half-float EXRs whose z map is the check's (its mean is the check's mean z)
    and whose Y.se make the viewer's z equal it; the report sorts by the largest regression first (the
    regressed check first, whichever it is: both orders tried) and a row of each check loads its images."""
    from furprt.reports.check_results import write_check_results
    from furprt.reports.html import build_report
    ok, bad = two_checks["ok"], two_checks["bad"]
    assert [r["status"] for r in ok] == ["ok", "ok"] and [r["status"] for r in bad] == ["failed", "failed"]
    for first, results in (("b", [ok[0], bad[1]]), ("a", [bad[0], ok[1]])):
        out = tmp_path / first
        write_check_results(out, results, thresholds=two_checks["thresholds"])
        doc = json.loads((out / "check.json").read_text())
        e = {x["check"]: x for x in doc["checks"]}[first]
        assert e["status"] == "failed" and not doc["ok"] and e["regression"] > 1
        cmp = e["baseline_image"]
        assert cmp["ratio"] == pytest.approx(0.85, abs=0.03) and cmp["ratio_ci"][1] < 1 and cmp["detection_limit"] > 0
        assert {x["metric"] for x in e["rows"]} >= {"direct_rmse", "image_change", "image_mean_z", "image_z_pass",
                                                    "direct_bias"}
        chk = {x["metric"]: x for x in e["rows"]}["direct_rmse"]
        assert chk["bound"] > 0 and chk["value"] > 0
        # the images: half floats; z map = the check's z
        t, b, z = (_exr(out / e["images"][k]) for k in ("test", "baseline", "z"))
        assert t["R"].dtype == np.float16 and t["R"].shape == (16, 16)
        m = z["mask"] > 0.5
        assert float(z["Y"][m].astype(np.float64).mean()) == pytest.approx(cmp["mean_z"], rel=2e-3, abs=2e-3)
        lum = lambda c: 0.2126 * c["R"].astype(float) + 0.7152 * c["G"].astype(float) + 0.0722 * c["B"].astype(float)
        zv = (lum(t) - lum(b))[m] / np.hypot(t["Y.se"].astype(float), b["Y.se"].astype(float))[m]
        assert np.allclose(zv, z["Y"][m].astype(float), rtol=5e-3, atol=5e-3)
        assert not np.allclose(zv, 0.9 * z["Y"][m].astype(float), rtol=5e-3, atol=5e-3)   # a 10 % error is seen
        rep = build_report(out, out / "report")
        assert rep["warnings"] == []
        html = rep["report"].read_text()
        keys = [k for k in ("a", "b") if f'<tr data-key="{k}"' in html]
        order = sorted(keys, key=lambda k: html.index(f'<tr data-key="{k}"'))
        assert order[0] == first and len(order) == 2, order
        for k in ("a", "b"):
            ent = {x["check"]: x for x in doc["checks"]}[k]
            for kind in ("test", "baseline", "gt"):
                stem = Path(ent["images"][kind]).stem
                assert (out / "report" / "img" / f"{stem}.js").is_file() and (out / "report" / "img" / f"{stem}.exr").is_file()


def test_check_cli_out_writes_the_report_and_a_missing_image_is_a_warning(two_checks, tmp_path, capsys):
    """`furprt check --out DIR` writes check.json, the images and DIR/report/index.html (printed); with an
    image file removed, `furprt report DIR` still reports (exit 0), the warning naming the file."""
    from furprt.cli import main
    out = tmp_path / "out"
    base = two_checks["dir"] / "t.baseline.json"
    rc = main(["check", "--thresholds", str(two_checks["thresholds"]), "--baseline", str(base), "--out", str(out),
               "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0 and (out / "check.json").is_file() and (out / "report" / "index.html").is_file()
    assert str(out / "report" / "index.html") in text
    doc = json.loads((out / "check.json").read_text())
    assert [e["status"] for e in doc["checks"]] == ["ok", "ok"] and doc["ok"]
    gone = out / doc["checks"][0]["images"]["gt"]
    gone.unlink()
    capsys.readouterr()
    assert main(["report", str(out), "-o", str(tmp_path / "rep"), "--json"]) == 0
    cap = capsys.readouterr()
    warnings = json.loads(cap.out)["warnings"]
    assert len(warnings) == 1 and str(gone) in warnings[0] and "missing image" in warnings[0]
    assert str(gone) in cap.err
    html = (tmp_path / "rep" / "index.html").read_text()
    assert 'data-status="ok"' in html and html.count("<tr data-key=") == 1     # the other check still viewable
    # a damaged check.json: nothing to report, exit 2 naming the file
    (out / "check.json").write_text("{not json")
    assert main(["report", str(out), "-o", str(tmp_path / "rep2")]) == 2
    assert str(out / "check.json") in capsys.readouterr().err and not (tmp_path / "rep2" / "index.html").exists()
