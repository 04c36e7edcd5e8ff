"""The CI writers of ``furprt check`` (furprt.reports.ci): failing images, JUnit XML, step summary."""
import os
import stat
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from furprt.errors import InputError
from furprt.imaging import LUMINANCE
from furprt.io import read_exr
from furprt.reports.ci import append_step_summary, safe_name, write_failure_images, write_junit, z_map


def _row(metric, value, bound, ok, floor=1e-3, baseline=None):
    higher = metric.endswith(("psnr", "z_pass"))          # a lower bound: margin = value - bound
    margin = round(value - bound if higher else bound - value, 12)
    return {"metric": metric, "value": value, "bound": bound, "baseline": baseline,
            "margin": margin, "ok": ok, "noise_floor": floor, "display": f"{value:.3g} vs {bound:.3g}"}


def _images(h=6, w=5, seed=0, test_var=True):
    rng = np.random.default_rng(seed)
    ref = rng.uniform(0.1, 0.9, (h, w, 3))
    return {"test": ref + rng.normal(0, 0.05, (h, w, 3)), "reference": ref,
            "ref_var": rng.uniform(1e-4, 1e-3, (h, w, 3)),
            "test_var": rng.uniform(1e-4, 1e-3, (h, w, 3)) if test_var else None,
            "mask": rng.random((h, w)) > 0.3}


def _results():
    return [
        {"check": "plane-paper", "scene": "plane-121", "status": "ok", "reason": None,
         "rows": [_row("direct_rmse", 0.01, 0.02, True), _row("direct_z_pass", 0.9, 0.5, True)],
         "images": None, "meta": {"time_s": 1.5}},
        {"check": "bunny <&> \"q\"\x1b", "scene": "bunny-1000", "status": "failed", "reason": None,
         "rows": [_row("direct_rmse", 0.031, 0.02, False), _row("direct_psnr", 31.0, 30.0, True, None),
                  _row("full_flip", 0.2, 0.1, False, None, 0.09)],
         "images": _images(), "meta": {"time_s": 2.0, "gt_spp": 64}},
        {"check": "sphere|x", "scene": "sphere", "status": "skipped",
         "reason": "data file 'kerner-parking-lot' is not present (FURPRT_DATA=/x) <offline>", "rows": [],
         "images": None, "meta": {}},
    ]


def test_z_map_matches_its_formula_and_handles_zero_variance():
    im = _images()
    z = z_map(im)
    w = np.asarray(LUMINANCE)
    dy = (im["test"] - im["reference"]) @ w
    var = im["ref_var"] @ (w * w) + im["test_var"] @ (w * w)
    assert np.allclose(z[im["mask"]], (dy / np.sqrt(var))[im["mask"]], rtol=1e-12)
    assert np.all(z[~im["mask"]] == 0)
    # without a test variance only the reference's counts
    z1 = z_map(dict(im, test_var=None))
    assert np.allclose(z1[im["mask"]], (dy / np.sqrt(im["ref_var"] @ (w * w)))[im["mask"]])
    # zero variance: equal -> 0, different -> signed infinity (never NaN)
    zero = {"test": np.array([[[1, 1, 1], [2, 2, 2], [0, 0, 0]]], float), "reference": np.ones((1, 3, 3)),
            "ref_var": np.zeros((1, 3, 3)), "test_var": None, "mask": np.ones((1, 3), bool)}
    assert z_map(zero).tolist() == [[0.0, np.inf, -np.inf]]
    with pytest.raises(InputError, match=r"check 'z_map': reference has shape \(2, 2, 3\)"):
        z_map(dict(im, reference=np.zeros((2, 2, 3))))


def test_failure_images_exr_png_metadata_names_and_modes(tmp_path):
    r = _results()[1]
    old = os.umask(0o022)
    try:
        files = write_failure_images(tmp_path / "out", r)
    finally:
        os.umask(old)
    stem = safe_name(r["check"])
    assert stem == "bunny_q" and "/" not in stem
    names = sorted(p.name for p in files)
    assert names == sorted(f"{stem}-{k}.{e}" for k in ("test", "reference", "difference", "z") for e in ("exr", "png"))
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == names     # no temporary files left
    for p in files:
        assert stat.S_IMODE(p.stat().st_mode) == 0o644, p
    im = r["images"]
    t, h = read_exr(tmp_path / "out" / f"{stem}-test.exr")
    assert np.allclose(t, im["test"], atol=1e-6) and h["furprt.gt_spp"] == "64"
    assert h["furprt.check"] == r["check"] and h["furprt.scene"] == "bunny-1000" and h["furprt.status"] == "failed"
    ref, _ = read_exr(tmp_path / "out" / f"{stem}-reference.exr")
    assert np.allclose(ref, im["reference"], atol=1e-6)
    d, _ = read_exr(tmp_path / "out" / f"{stem}-difference.exr", allow_negative=True)
    assert np.allclose(d, im["test"] - im["reference"], atol=1e-6) and (d < 0).any()
    z, hz = read_exr(tmp_path / "out" / f"{stem}-z.exr", allow_negative=True)
    assert np.allclose(z[..., 0], z_map(im), atol=1e-5) and "sqrt(var_ref_Y + var_test_Y)" in hz["furprt.quantity"]
    from matplotlib.image import imread
    for k in ("test", "reference", "difference", "z"):
        p = tmp_path / "out" / f"{stem}-{k}.png"
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and imread(p).shape[:2] == (6, 5)
    assert write_failure_images(tmp_path / "none", _results()[0]) == []          # no images, nothing written
    with pytest.raises(InputError, match="images lack 'ref_var'"):
        write_failure_images(tmp_path / "bad", dict(r, images={"test": im["test"], "reference": im["reference"]}))
    assert not (tmp_path / "bad").exists() or not any((tmp_path / "bad").iterdir())


def test_junit_xml_parses_back_with_failures_and_skips(tmp_path):
    res = _results()
    p = write_junit(tmp_path / "sub" / "junit.xml", res)
    root = ET.parse(p).getroot()
    suite = root.find("testsuite")
    assert suite.get("name") == "furprt check"
    assert (suite.get("tests"), suite.get("failures"), suite.get("skipped"), suite.get("errors")) == ("3", "1", "1", "0")
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == ["plane-paper", "bunny <&> \"q\"\ufffd", "sphere|x"]
    assert cases[0].find("failure") is None and cases[0].find("skipped") is None and cases[0].get("time") == "1.500"
    msg = cases[1].find("failure").get("message")
    assert "direct_rmse = 0.031 (bound 0.02, margin -0.011)" in msg and "full_flip = 0.2 (bound 0.1, margin -0.1)" in msg
    assert "direct_psnr" not in msg                                 # only failing metrics
    assert "direct_psnr: value 31" in cases[1].find("system-out").text
    assert cases[2].find("skipped").get("message") == res[2]["reason"]
    assert b"&lt;&amp;&gt;" in p.read_bytes()                      # escaped, not raw
    with pytest.raises(InputError, match="status 'broken'"):
        write_junit(tmp_path / "x.xml", [dict(res[0], status="broken")])
    assert not (tmp_path / "x.xml").exists()


def test_step_summary_appends_and_keeps_existing(tmp_path, monkeypatch):
    res = _results()
    monkeypatch.delenv("GITHUB_STEP_SUMMARY", raising=False)
    assert append_step_summary(res) is None                         # nothing set: nothing written
    p = tmp_path / "summary.md"
    p.write_text("## earlier step\nkept line\n")
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(p))
    assert append_step_summary(res) == p
    append_step_summary(res[:1])
    text = p.read_text()
    assert text.startswith("## earlier step\nkept line\n") and text.count("### furprt check") == 2
    lines = text.splitlines()
    header = "| check | metric | value | bound | margin | noise floor | result |"
    assert lines.count(header) == 2
    assert "| bunny <&> \"q\" | direct_rmse | 0.031 | 0.02 | -0.011 | 0.001 | **EXCEEDED** |" in lines
    assert "| plane-paper | direct_z_pass | 0.9 | 0.5 | 0.4 | 0.001 | ok |" in lines
    assert "| bunny <&> \"q\" | full_flip | 0.2 | 0.1 | -0.1 | - | **EXCEEDED** |" in lines
    skipped = [ln for ln in lines if ln.startswith("| sphere\\|x |")]
    assert len(skipped) == 1 and "skipped: data file" in skipped[0]
    assert "3 checks: 1 ok, 1 failed, 1 skipped" in text
    q = tmp_path / "explicit.md"
    assert append_step_summary(res, q) == q and "| plane-paper | direct_rmse |" in q.read_text()


def test_junit_shows_the_baseline_image_rows_and_the_detection_limit(tmp_path):
    img = dict(_row("image_change", -0.02, 0.008, False), kind="image", note="signed mean ratio - 1 to the baseline")
    bias = dict(_row("direct_bias", 0.031, float("nan"), True), kind="info", note="signed bias to the ground truth")
    r = {"check": "sphere", "scene": "sphere", "status": "failed", "reason": None, "rows": [img, bias],
         "images": None, "meta": {}, "baseline_image": {"detection_limit": 0.008, "dof": 9}}
    case = ET.parse(write_junit(tmp_path / "j.xml", [r])).getroot().find(".//testcase")
    assert "image_change = -0.02 (bound 0.008" in case.find("failure").get("message")
    assert "direct_bias" not in case.find("failure").get("message")          # shown, never a failure
    out = case.find("system-out").text
    assert "detection limit: 0.008" in out and "9 dof" in out and "direct_bias: value 0.031" in out and "shown" in out
