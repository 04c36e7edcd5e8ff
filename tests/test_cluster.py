"""Studies and ground truths on Dask (issue 19): a LocalCluster of 2 worker processes on 127.0.0.1,
and a deployment made with Dask's own commands (``dask scheduler``, ``dask worker``).

Agreement here is exact: a row measured on the cluster has the same keys and the same metric
values, to the last bit, as the row measured in-process (only timings, time stamps and the folder
differ), and a ground truth merged from pass tasks has the bits of the unsplit render. The
smallest change these comparisons see is one unit in the last place of one value; each has its
negative controls (one ulp up, one ulp down, and a zero-mean swap between two rows or passes).
"""
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

pytest.importorskip("distributed")

STUDY = dict(subsets="1,4,7,10,13,16;all", poly_orders="1,3", sh_bands=[2], samples=[16], gt_spp=8,
             resolution=[16, 16], modes=["direct"], metrics=["rmse", "ssim"], seed_replicates=2, progress=False)
CLI_STUDY = ["sphere", "--subsets", "1,4,7,10,13,16;all", "--poly-orders", "1,3", "--sh-bands", "2", "--samples", "16",
             "--gt-spp", "8", "--resolution", "16x16", "--modes", "direct", "--metrics", "rmse,ssim",
             "--seed-replicates", "2", "--no-speed", "--no-budget", "--quiet"]


def _differences(a, b):
    from furprt.reports.cluster import row_differences
    return row_differences(a, b)


@pytest.fixture(scope="module")
def client():
    from furprt.reports.cluster import connect
    c = connect("local:2", timeout=60)
    yield c
    c.close()


@pytest.fixture(scope="module")
def in_process(tmp_path_factory):
    from furprt.reports.study import Study
    return Study(["sphere"], out=tmp_path_factory.mktemp("inproc"), **STUDY).run()


def test_rows_on_local_cluster_equal_in_process(client, in_process, tmp_path):
    from furprt.reports.study import Study
    st = Study(["sphere"], out=tmp_path / "cl", client=client, **STUDY)
    rows = st.run()
    assert len(rows) == 4 and {r["status"] for r in rows} == {"ok"}
    assert _differences(in_process, rows) == []
    info = st.last_run["cluster"]
    assert info["workers"] == 2 and info["tasks"]["config"]["n"] == 4 and info["tasks"]["config"]["result_bytes"] > 0
    assert 1 <= info["states_built"] <= 2          # one (scene, alpha) state: built at most once per worker
    # the folder holds what an in-process run writes: ground-truth images, relit images, no extra row
    assert len((tmp_path / "cl" / "results.jsonl").read_text().splitlines()) == 4
    assert sorted(p.name for p in (tmp_path / "cl").rglob("*.npz")) != []
    # a rerun measures nothing again (its rows are in the folder)
    again = Study(["sphere"], out=tmp_path / "cl", client=client, **STUDY)
    assert len(again.run()) == 4 and again.last_run["to_measure"] == 0
    assert len((tmp_path / "cl" / "results.jsonl").read_text().splitlines()) == 4


def test_row_comparison_sees_one_ulp_and_a_swap(in_process):
    """Negative controls of the comparison above: one ulp up, one down, a zero-mean swap all fail."""
    import copy
    assert _differences(in_process, copy.deepcopy(in_process)) == []
    for direction in (np.inf, -np.inf):
        b = copy.deepcopy(in_process)
        b[1]["direct_rmse"] = float(np.nextafter(b[1]["direct_rmse"], direction))
        assert [d[1] for d in _differences(in_process, b)] == ["direct_rmse"]
    b = copy.deepcopy(in_process)
    b[0]["direct_ssim"], b[2]["direct_ssim"] = b[2]["direct_ssim"], b[0]["direct_ssim"]
    assert b[0]["direct_ssim"] != in_process[0]["direct_ssim"]
    assert len(_differences(in_process, b)) == 2


def _gt_arrays(gt):
    return [gt.mean, gt.variance, gt.variance_lum, gt.coverage]


def test_groundtruth_split_into_pass_tasks_equals_unsplit(client, tmp_path, monkeypatch):
    from furprt.groundtruth.render import MomentAccumulator, merge_passes, pass_seed, render_moments
    from furprt.groundtruth.scene import build_mitsuba_scene
    from furprt.model.spec import load_scene
    from furprt.reports.cluster import groundtruths_on
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cache"))          # nothing cached: every pass is a task
    sc = load_scene("sphere", {"camera.resolution": [16, 16], "groundtruth.passes": 4})
    one = render_moments(sc, "direct", 8, 3)                                # one process, 4 passes of 2 spp
    [gt] = groundtruths_on(client, [{"scene": sc, "mode": "direct", "spp": 8, "seed": 3}])
    assert not gt.cache_hit and gt.meta["spp"] == 8 and len(gt.meta["pass_times_s"]) == 4
    for a, b in zip(_gt_arrays(one), _gt_arrays(gt)):
        assert a.dtype == np.float32 and np.array_equal(a, b.reshape(a.shape))
    # negative controls, at the pass level: one pass's moments 1e-6 brighter, 1e-6 darker (a quarter of
    # that in the mean: 4 float32 ulps near 1), and a zero-mean error (one pass on another seed: other
    # noise, the same expectation) each change the merged image
    mscene, _ = build_mitsuba_scene(sc, "direct", 2)
    acc = MomentAccumulator(mscene)
    parts = []
    for i in range(4):
        p, dt = acc.render_pass(2, pass_seed(3, i))
        parts.append({"index": i, "n": 2, "parts": p, "time_s": dt})
    assert np.array_equal(merge_passes(parts).mean, one.mean)               # the passes of this process too
    for f in (1 + 1e-6, 1 - 1e-6):
        scaled = dict(parts[2], parts={k: v * f for k, v in parts[2]["parts"].items()})
        assert not np.array_equal(merge_passes(parts[:2] + [scaled] + parts[3:]).mean, one.mean)
    other = dict(parts[2], parts=acc.render_pass(2, pass_seed(3, 2) + 1)[0])
    assert not np.array_equal(merge_passes(parts[:2] + [other] + parts[3:]).mean, one.mean)
    assert not np.array_equal(merge_passes(parts[:3]).variance, one.variance)   # a pass left out


def test_failed_task_is_recorded_and_listed_by_report(client, in_process, tmp_path):
    from furprt.reports.cluster import inject_faults
    from furprt.reports.study import Study
    bad = sorted(r["key"] for r in in_process)[0]
    client.run(inject_faults, [bad])
    try:
        st = Study(["sphere"], out=tmp_path / "f", client=client, **STUDY)
        rows = st.run()
    finally:
        client.run(inject_faults, [])
    by = {r["key"]: r for r in rows}
    assert len(rows) == 4 and by[bad]["status"].startswith("failed: RuntimeError: fault injected")
    assert sorted(r["status"] for k, r in by.items() if k != bad) == ["ok"] * 3
    assert st.last_run["failed"] == 1 and st.last_run["ok"] == 3
    r = subprocess.run([sys.executable, "-m", "furprt.cli", "report", str(tmp_path / "f"), "--json"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert [x["key"] for x in j["failed"]] == [bad] and "fault injected" in j["failed"][0]["error"]
    assert "Failed configurations (1)" in Path(j["report"]).read_text()


def test_version_check_refuses_other_versions():
    from furprt.errors import EnvironmentProblem
    from furprt.reports.cluster import _worker_versions, check_versions

    class Fake:
        def __init__(self, v):
            self.v = v

        def run(self, fn):
            return {"tcp://10.0.0.2:4000": self.v}
    mine = _worker_versions()
    assert check_versions(Fake(dict(mine))) == mine                # the same versions pass
    with pytest.raises(EnvironmentProblem, match=r"tcp://10\.0\.0\.2:4000: furprt 0\.0\.1") as e:
        check_versions(Fake(dict(mine, furprt="0.0.1")))
    assert f"furprt {mine['furprt']}" in str(e.value)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_address_exit_3_within_timeout(tmp_path):
    port = _free_port()
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "furprt.cli", "study", *CLI_STUDY, "-o", str(tmp_path / "u"),
                        "--cluster", f"tcp://127.0.0.1:{port}", "--cluster-timeout", "2"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 3, r.stderr
    assert f"tcp://127.0.0.1:{port}" in r.stderr and "no Dask scheduler answered within 2 s" in r.stderr
    assert time.monotonic() - t0 < 60
    assert not (tmp_path / "u" / "results.jsonl").exists()


def test_lock_refuses_a_second_client_and_not_a_dead_ones(tmp_path):
    from furprt.errors import InputError
    from furprt.reports.cluster import lock_path, study_lock
    from furprt.reports.study import Study
    d = tmp_path / "lk"
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from furprt.reports.cluster import study_lock; "
                               "cm = study_lock(sys.argv[1]); cm.__enter__(); print('held', flush=True); time.sleep(120)",
                               str(d)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert holder.stdout.readline().strip() == "held"
        st = Study(["sphere"], out=d, **STUDY)
        with pytest.raises(InputError, match=rf"in use by another furprt run \(pid {holder.pid} on "):
            st.run()
        r = subprocess.run([sys.executable, "-m", "furprt.cli", "study", *CLI_STUDY, "-o", str(d)],
                           capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 2 and f"pid {holder.pid}" in r.stderr
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert json.loads(lock_path(d).read_text())["pid"] == holder.pid     # the dead client's file is still there
    with study_lock(d):                                                      # and blocks nothing
        assert json.loads(lock_path(d).read_text())["pid"] == os.getpid()
    assert not lock_path(d).exists()                                      # a finished run leaves none
    assert not (d / "results.jsonl").exists()


def test_dask_scheduler_and_workers_run_a_study(in_process, tmp_path):
    """A deployment made with Dask's own commands: `dask scheduler` and two `dask worker` processes; the
    first client is killed (SIGKILL) after its first row, and the same command rerun resumes."""
    dask = Path(sys.executable).parent / "dask"
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen([str(dask), "worker", addr, "--nworkers", "1", "--nthreads", "1",
                                           "--no-dashboard", "--host", "127.0.0.1"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        cmd = [sys.executable, "-m", "furprt.cli", "study", *CLI_STUDY, "-o", str(tmp_path / "d"),
               "--cluster", addr, "--cluster-timeout", "120", "--json"]
        first = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        jl = tmp_path / "d" / "results.jsonl"
        t0 = time.time()
        while not (jl.exists() and jl.read_bytes().count(b"\n") >= 1):
            assert first.poll() is None and time.time() - t0 < 300, "the first client wrote no row"
            time.sleep(0.01)
        first.send_signal(signal.SIGKILL)
        first.wait()
        n_before = jl.read_bytes().count(b"\n")
        assert 0 < n_before < 4                       # killed mid-study
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=400)
        assert r.returncode == 0, r.stderr
        j = json.loads(r.stdout)
        assert j["ok"] == 4 and j["measured_now"] == 4 - n_before
        doc = json.loads((tmp_path / "d" / "study.json").read_text())
        assert doc["history"][-1]["cluster"]["address"] == addr
        assert doc["history"][-1]["cluster"]["workers"] >= 1 and doc["history"][0]["finished"] is None
        rows = [json.loads(x) for x in (tmp_path / "d" / "results.jsonl").read_text().splitlines()]
        assert _differences(in_process, rows) == []
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


def test_worker_killed_mid_study_loses_and_duplicates_nothing(client, in_process, tmp_path):
    """Last of the module: it kills one of the fixture cluster's workers (its nanny starts another)."""
    from furprt.reports.study import Study
    pids = client.run(os.getpid)
    killed = []

    def kill_one(row):
        if not killed:
            victim = sorted(pids.values())[0]
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)
    st = Study(["sphere"], out=tmp_path / "k", client=client, **STUDY)
    rows = st.run(callback=kill_one)
    assert killed
    lines = [json.loads(x) for x in (tmp_path / "k" / "results.jsonl").read_text().splitlines()]
    keys = [x["key"] for x in lines]
    assert len(keys) == len(set(keys)) == 4 and {x["status"] for x in lines} == {"ok"}
    assert _differences(in_process, rows) == []
