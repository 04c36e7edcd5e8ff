import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

from furprt.errors import ParameterError
from furprt.reports import metrics as M


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "furprt.cli", *args], capture_output=True, text=True, cwd=ROOT, **kw)


def test_metric_registry_and_noise_floor():
    with pytest.raises(ParameterError, match="valid metrics: rmse, relmse, psnr, ssim, flip, delta_e_2000, z_pass"):
        M.metric("mse2")
    rng = np.random.default_rng(3)
    ref = rng.random((32, 32, 3)) + 0.2
    var = np.full_like(ref, 0.01 ** 2)
    noise_only = ref + rng.normal(size=ref.shape) * 0.01
    r = M.compute(noise_only, ref, var)
    assert abs(r["rmse"]["value"] / r["rmse"]["noise_floor"] - 1) < 0.1
    assert r["rmse"]["corrected"] < 0.3 * r["rmse"]["value"]
    assert r["z_pass"]["value"] > 0.98
    biased = ref + 0.05
    r = M.compute(biased, ref, var)
    assert abs(r["rmse"]["corrected"] - 0.05) < 2e-3 and r["z_pass"]["value"] < 0.01
    assert r["psnr"]["value"] < r["psnr"]["noise_floor"] and r["ssim"]["value"] <= 1
    assert r["delta_e_2000"]["value"] > r["delta_e_2000"]["noise_floor"] and 0 < r["flip"]["value"] < 1
    with pytest.raises(ParameterError, match="shapes differ"):
        M.compute(ref[:2], ref, var)


STUDY = ["plane-121", "--set", "lighting.kind=constant", "--subsets", "1,4,7,10,13,16;all", "--poly-orders", "0-6", "--sh-bands", "2",
         "--samples", "256", "--gt-spp", "16", "--resolution", "16x16", "--no-speed", "--no-budget", "--quiet"]


def test_study_survives_kill_and_resumes(tmp_path):
    out = tmp_path / "st"
    env = dict(os.environ)
    p = subprocess.Popen([sys.executable, "-m", "furprt.cli", "study", *STUDY, "-o", str(out)], cwd=ROOT, env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    jl = out / "results.jsonl"
    t0 = time.time()
    while time.time() - t0 < 240:
        if jl.exists() and jl.read_bytes().count(b"\n") >= 1:
            break
        assert p.poll() is None, f"the study exited ({p.returncode}) before writing its first row"
        time.sleep(0.005)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    n_before = len(jl.read_text().splitlines())
    assert 0 < n_before < 14
    with open(jl, "ab") as fh:           # simulate a row torn by the kill
        fh.write(b'{"key": "torn", "subs')
    r = _cli("study", *STUDY, "-o", str(out), "--json")
    assert r.returncode == 0, r.stderr
    rows = [json.loads(l) for l in jl.read_text().splitlines()]
    keys = [x["key"] for x in rows]
    assert len(keys) == len(set(keys)) == 14 and "torn" not in keys
    ok = [x for x in rows if x["status"] == "ok"]
    invalid = [x for x in rows if x["status"].startswith("invalid")]
    assert len(ok) == 13 and len(invalid) == 1 and "poly_order = 6 needs at least 7" in invalid[0]["status"]
    for x in ok:
        for k in ("direct_rmse", "full_rmse", "direct_flip_floor", "precompute_s", "relight_ms", "bytes", "scene_hash",
                  "versions", "gt_seed", "machine"):
            assert k in x
    assert (out / "results.csv").read_text().count("\n") == 15
    # a rerun adds nothing
    r = _cli("study", *STUDY, "-o", str(out))
    assert len(jl.read_text().splitlines()) == 14


def test_check_passes_and_fails_when_tightened(tmp_path):
    t = tmp_path / "t.toml"
    base = """[[check]]
name = "tiny"
scene = "plane-121"
set = { "camera.resolution" = [12, 12], "lighting.kind" = "sunsky", "lighting.scale" = 0.05 }
gt_spp = 16
config = { subset = "1,4,7,10,13,16", poly_order = 3, sh_bands = 2, samples = 16, tau = "planar" }
bounds = { direct_rmse = %s, direct_psnr = %s }
"""
    t.write_text(base % ("1.0", "0.0"))
    r = _cli("check", "--thresholds", str(t), "--json", "--quiet")
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    v = j["checks"][0]["value"]
    assert j["ok"] and j["failed_images"] is None
    t.write_text(base % (repr(v * 0.5), "0.0"))
    r = _cli("check", "--thresholds", str(t), "--quiet")
    assert r.returncode == 1 and "EXCEEDED" in r.stdout
    d = Path(r.stdout.strip().splitlines()[-1].split(": ", 1)[1])
    assert (d / "tiny-prt.exr").is_file() and (d / "tiny-gt.exr").is_file() and (d / "tiny-error.exr").is_file()
    t.write_text(base % ("1.0", "1000.0"))
    assert _cli("check", "--thresholds", str(t), "--quiet").returncode == 1
    t.write_text(base.replace("direct_rmse", "direct_bogus") % ("1.0", "0.0"))
    r = _cli("check", "--thresholds", str(t))
    assert r.returncode == 2 and "direct_bogus" in r.stderr


def test_tune_finds_cheapest_or_says_none(tmp_path):
    args = ["tune", "plane-121", "--set", "lighting.kind=constant", "--subsets", "1,16;all", "--poly-orders", "0-2", "--sh-bands", "1,2",
            "--samples", "16", "--gt-spp", "16", "--resolution", "12x12", "-o", str(tmp_path / "tune"), "--quiet"]
    r = _cli(*args, "--max", "rmse=1.0", "--json")
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert j["found"] and j["configuration"]["bytes"] == min(
        x["bytes"] for x in json.loads((tmp_path / "tune" / "results.json").read_text()) if x["status"] == "ok")
    r = _cli(*args, "--max", "rmse=1e-9")
    assert r.returncode == 1 and "no configuration" in r.stdout
