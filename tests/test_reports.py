import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from conftest import ROOT



def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "furprt.cli", *args], capture_output=True, text=True, cwd=ROOT, **kw)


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
