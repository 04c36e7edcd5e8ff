import json
import os
import signal
import subprocess
import sys
import time

import pytest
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


@pytest.mark.skipif(not os.environ.get("FURPRT_DEMO_STUDY"),
                    reason="set FURPRT_DEMO_STUDY to a `furprt demo` output folder (the default study at its default "
                           "size: 144 configurations at 128x128); it takes an hour to make")
def test_default_study_report_meets_size_budget(tmp_path):
    """Issue 20's budget, measured: index.html < 2 MB and the report folder < 20 MB for the default
    study at its default size, every ok configuration's images included."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_report_size import FOLDER_BUDGET, INDEX_BUDGET, measure
    m = measure(Path(os.environ["FURPRT_DEMO_STUDY"]), tmp_path / "report")
    assert m["ok_rows"] >= 100 and m["resolution"] == ["128x128"], m
    assert m["img_js_bytes"] > 0 and m["img_exr_bytes"] > 0
    assert m["index_html_bytes"] < INDEX_BUDGET and m["folder_bytes"] < FOLDER_BUDGET, m


def test_picks_paper_configuration_is_the_papers_or_absent():
    """The paper's configuration is the row with the paper's subset, order, samples and the scene's SH
    bands; a study without it says which value is missing (negative controls: each value off by one
    step is not picked)."""
    from furprt.reports.picks import paper_pick, paper_target, report_picks
    t = {"s": paper_target("sphere", {"sh_bands": 6, "samples": 256})}
    base = dict(scene="s", subset="1,4,7,10,13,16", poly_order=3, transfer_at="vertices", sh_bands=6, samples=256,
                key="p", direct_rmse=0.2)
    assert paper_pick([base], t).row is base
    for k, v in (("subset", "1,16"), ("poly_order", 2), ("sh_bands", 2), ("samples", 64), ("transfer_at", "points")):
        p = paper_pick([dict(base, **{k: v})], t)
        assert p.row is None and k in p.why, (k, p.why)
    assert paper_target("plane", {"sh_bands": 4, "samples": 64})["samples"] == 200
    assert paper_target("bunny", None) == {"subset": "1,4,7,10,13,16", "poly_order": 3, "transfer_at": "vertices",
                                           "samples": 800}
    rows = [dict(base, key="a", direct_rmse=0.1), dict(base, key="b", direct_rmse=0.3, sh_bands=2)]
    labels = [(p.label, p.row and p.row["key"]) for p in report_picks(rows, t)]
    assert labels == [("best", "a"), ("paper's configuration", "a"), ("worst", "b")]


def test_speed_warnings_flag_overhead_and_extrapolation():
    """A curve whose time falls as spp rises, an extrapolated speedup and one at most 2 t0 are each
    warned about; a clean curve is not (negative control)."""
    from furprt.reports.html.sections import overhead_dominated, speed_warnings
    clean = {"curve": [{"spp": 1, "time_s": 1.0}, {"spp": 2, "time_s": 2.0}], "time_model": {"t0": 0.1},
             "rows": {"k": {"new_view": {"speedup": 3.0, "extrapolated": False, "pt_time_s": 1.5}}}}
    assert speed_warnings(clean) == []
    falls = dict(clean, curve=[{"spp": 1, "time_s": 1.0}, {"spp": 2, "time_s": 0.9}])
    assert "falls as its spp rises (1 to 2 spp)" in speed_warnings(falls)[0]
    ex = dict(clean, rows={"k": {"new_view": {"speedup": 3.0, "extrapolated": True, "pt_time_s": 1.5}}})
    assert "1 of 1 speedups are extrapolated" in speed_warnings(ex)[0]
    oh = dict(clean, rows={"k": {"new_view": {"speedup": 3.0, "extrapolated": False, "pt_time_s": 0.2}}})
    assert "overhead" in speed_warnings(oh)[0]
    assert overhead_dominated(clean, 0.2) and not overhead_dominated(clean, 0.21)


def test_config_table_headings_say_raw_or_corrected_and_units():
    """The "All configurations" headings are distinct (no two `direct_rmse`), every error metric says raw
    or corrected, and every measured column names its unit."""
    from furprt.reports.html.sections import CONFIG_COLUMNS
    heads = [h for _, h in CONFIG_COLUMNS]
    assert len(set(heads)) == len(heads)
    params = {"scene_name", "subset", "poly_order", "sh_bands", "samples", "tau", "transfer_at"}
    for col, h in CONFIG_COLUMNS:
        if col in params:
            continue
        assert "(" in h and h.endswith(")"), (col, h)
        if col.startswith(("direct_", "full_")) and not col.endswith(("_se", "_sd", "_pixels", "_floor",
                                                                      "_significance", "_variance")):
            assert "raw" in h or "corrected" in h, (col, h)
