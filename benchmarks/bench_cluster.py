"""Benchmark of studies on Dask: one study in-process and on ``local:2`` in the same run, each task
kind's time and bytes, and the worked plan of a large study computed from them.

Prints a table and writes ``benchmarks/results/cluster.{json,md}``; the JSON's ``plan_md`` is the
README's block ``<!-- figures:cluster -->`` (inserted by ``studies/readme_figures.py``). Usage:
    python benchmarks/bench_cluster.py [--quick]

What is measured, each run with an empty furprt cache of its own (Dr.Jit's on-disk kernel cache is
shared, as a user's is):

* the same study (the sphere, its configurations, both ground truths) in this process and on a
  LocalCluster of 2 worker processes (spawned, 1 task thread each, Dr.Jit threads = cores / 2),
  whole wall time each, the cluster's start (``connect_s``) apart; the two runs' rows are compared
  (keys and every metric value, bit for bit);
* per task kind on the cluster: tasks, compute seconds, setup seconds (Mitsuba scenes, scene
  states), result bytes (pickled), and the bytes sent once (the study, with each configuration task; each state's ground truths, once);
* in-process at two resolutions: the mean time of a configuration (``wall_s`` of its row) and the
  ground truth's samples per second, to extrapolate per pixel to the plan's 512x512.
"""
from __future__ import annotations

import argparse
import json
import statistics
import os
import shutil
import tempfile
import time

from _common import RESULTS, record, table

#: The large study of the README's plan.
PLAN = {"configurations": 5000, "scenes": 4, "maps": 3, "resolution": 512, "nodes": 50, "gt_spp": 1024,
        "modes": 2, "client_link_gbit_s": 1.0}


def _study_kw(res: int, quick: bool) -> dict:
    return dict(subsets="1,4,7,10,13,16;1,16;all", poly_orders="1,3", sh_bands=[2] if quick else [2, 4],
                samples=[32 if quick else 64], gt_spp=16 if quick else 64, resolution=[res, res], progress=False)


def _run(res: int, quick: bool, client=None) -> dict:
    """One study with a fresh furprt cache; returns its rows, wall time and ground-truth render time."""
    from furprt.groundtruth.render import render_groundtruth
    from furprt.reports.study import Study
    cache = tempfile.mkdtemp(prefix="furprt-bench-cache-")
    os.environ["FURPRT_CACHE"] = cache
    out = tempfile.mkdtemp(prefix="furprt-bench-study-")
    st = Study(["sphere"], out=out, client=client, **_study_kw(res, quick))
    t0 = time.perf_counter()
    rows = st.run()
    wall = time.perf_counter() - t0
    cfg = st.configs()[0]
    scene = cfg.scene_for(st.base_scene("sphere"))
    gts = [render_groundtruth(scene, m, st.gt_spp) for m in st.modes]          # cache hits: their recorded times
    assert all(g.cache_hit for g in gts)
    shutil.rmtree(out, ignore_errors=True)
    shutil.rmtree(cache, ignore_errors=True)
    return {"rows": rows, "wall_s": wall, "gt_render_s": sum(g.meta["render_time_s"] for g in gts),
            "gt_samples": sum(g.spp for g in gts) * res * res, "cluster": st.last_run.get("cluster"),
            "config_s": statistics.median(r["wall_s"] for r in rows), "gt_passes": sum(len(g.meta["pass_times_s"])
                                                                                        for g in gts)}


def _same(a, b) -> bool:
    from furprt.reports.cluster import row_differences
    return row_differences(a, b) == []


def plan(m: dict, p: dict = PLAN) -> tuple[dict, str]:
    """The plan's figures from the measurements ``m`` and the Markdown block of the README."""
    px = p["resolution"] ** 2
    r1, r2 = m["fit_resolutions"]
    c1, c2 = m["config_s_at"]
    b = (c2 - c1) / (r2 * r2 - r1 * r1)          # seconds per pixel of a configuration (2-point fit)
    a = c1 - b * r1 * r1
    if b <= 0:
        raise ValueError(f"the configuration cost did not grow with pixels ({c1:.3g} s at {r1}x{r1}, {c2:.3g} s at "
                         f"{r2}x{r2}): no plan can be extrapolated from this run (measure larger sizes)")
    cfg_s = a + b * px
    (t1, s1, n1), (t2, s2, n2) = m["gt_fit"]      # (render s, samples, passes) at the two sizes
    gb = (t2 - t1) / (s2 - s1)                   # seconds per sample, and per pass (fixed)
    ga = max((t1 - gb * s1) / n1, 0.0)
    rate = 1.0 / gb
    gts = p["scenes"] * p["maps"] * p["modes"]
    passes = gts * m["passes_per_gt"]
    gt_node_s = gts * px * p["gt_spp"] * gb + passes * ga
    cfg_node_s = p["configurations"] * cfg_s
    scale = px / m["cluster_pixels"]
    cfg_bytes = m["config_result_bytes"] - m["config_image_bytes"] + m["config_image_bytes"] * scale
    pass_bytes = m["gt_pass_result_bytes"] * scale
    gt_send = m["gt_send_bytes_per_state"] * scale
    states = p["scenes"] * p["maps"]
    to_client = p["configurations"] * cfg_bytes + passes * pass_bytes
    to_workers = states * gt_send * p["nodes"]
    link = p["client_link_gbit_s"] * 1e9 / 8
    wall = (gt_node_s + cfg_node_s) / p["nodes"] + states * m["state_s"]
    f = dict(config_s=cfg_s, config_fit_a_s=a, config_fit_b_s_per_px=b, gt_node_h=gt_node_s / 3600,
             config_node_h=cfg_node_s / 3600, passes=passes, config_result_MB=cfg_bytes / 1e6,
             pass_result_MB=pass_bytes / 1e6, to_client_GB=to_client / 1e9, to_workers_GB=to_workers / 1e9,
             network_s=(to_client + to_workers) / link, wall_h=wall / 3600, one_node_h=(gt_node_s + cfg_node_s) / 3600)
    W = p["resolution"]
    md = [f"Plan for {p['configurations']:,} configurations over {p['scenes']} scenes x {p['maps']} environment maps at "
          f"{W}x{W} on {p['nodes']} nodes (each node taken as this benchmark's machine: "
          f"{m['machine_cores']} cores), computed by `benchmarks/bench_cluster.py` from its measured costs:",
          "",
          "| what | how it is grouped | per task (measured, scaled per pixel to "
          f"{W}x{W}) | total |", "|---|---|---|---|",
          f"| ground truths | {gts} ({p['scenes']}x{p['maps']} states x {p['modes']} modes) at {p['gt_spp']} spp, "
          f"{m['passes_per_gt']} pass tasks each ({passes} tasks) | {rate / 1e6:.3g} M samples/s per node + "
          f"{ga:.3g} s per pass (fit at {r1}x{r1} and {r2}x{r2}); result {f['pass_result_MB']:.3g} MB | "
          f"{f['gt_node_h']:.3g} node-hours |",
          f"| configurations | one task each; a node keeps the last {m.get('state_slots', 2)} (scene, map) states it "
          f"built and reuses them (Dask does not pin a state to a node: at most nodes x states builds) | "
          f"{cfg_s:.3g} s ({a:.3g} s + {b * 1e6:.3g} us/pixel: the median row, fit at {r1}x{r1} and {r2}x{r2}); "
          f"result {f['config_result_MB']:.3g} MB | {f['config_node_h']:.3g} node-hours |",
          f"| scene states | built on a node at its first task of a state ({states} states) | {m['state_s']:.3g} s measured at "
          f"{m['cluster_resolution']}x{m['cluster_resolution']} | - |",
          "",
          f"* **Network**: {f['to_client_GB']:.3g} GB to the client (rows, relit images, pass moments) and "
          f"{f['to_workers_GB']:.3g} GB from it (each state's ground truths to every node), "
          f"{f['network_s'] / 60:.3g} min at {p['client_link_gbit_s']:g} Gbit/s.",
          "* **Cache**: on the client only (it merges the passes and writes every entry and row); nodes keep "
          "scratch caches of their own, so no shared file system is needed; a rerun reads the client's cache "
          "and the folder and submits only what is missing.",
          f"* **Expected wall time**: {f['wall_h']:.3g} h on {p['nodes']} nodes "
          f"(one node: {f['one_node_h']:.3g} h), if the tasks spread evenly; it assumes the "
          f"costs grow linearly in pixels (and samples) from the two measured sizes, on a machine loaded as "
          f"this one was (load average {m['load'][0]:.3g} at the start).",
          f"* Measured in the same run on {m['machine_cores']} cores: the study ({m['configurations']} configurations, "
          f"{m['cluster_resolution']}x{m['cluster_resolution']}) in-process {m['inprocess_s']:.3g} s (the process's "
          f"first run, compiling kernels: {m['inprocess_first_run_s']:.3g} s), on local:2 {m['cluster_s']:.3g} s "
          f"(+ {m['connect_s']:.3g} s to start the cluster); rows identical: {m['rows_identical']}; load average "
          f"{m['load'][0]:.3g} at the start, {m['load_after_cluster'][0]:.3g} after the cluster's run."]
    return f, "\n".join(md)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="16x16 and 96x96 (not 32x32 and 128x128), fewer configurations and spp")
    ap.add_argument("--replan", action="store_true",
                    help="rewrite the plan of benchmarks/results/cluster.json from its recorded measurements (no run)")
    a = ap.parse_args(argv)
    if a.replan:
        from furprt.io import atomic_write_json
        p = RESULTS / "cluster.json"
        doc = json.loads(p.read_text())
        doc["plan_figures"], doc["plan_md"] = plan(doc["measured"], doc.get("plan", PLAN))
        atomic_write_json(p, doc)
        print(doc["plan_md"])
        return
    res = [16, 96] if a.quick else [32, 128]
    load = list(os.getloadavg())
    first = _run(res[0], a.quick)       # the first run of this process: kernel compilation (the on-disk cache fills)
    from furprt.reports.cluster import connect
    t0 = time.perf_counter()
    client = connect("local:2", timeout=120)
    connect_s = time.perf_counter() - t0
    try:
        cl = _run(res[0], a.quick, client)
        from furprt.reports.cluster import worker_info
        workers = list(client.run(worker_info).values())      # after the study: as its tasks left them
    finally:
        client.close()
    info = cl["cluster"]
    t = info["tasks"]
    rows = []
    for kind in ("gt_pass", "config"):
        k = t[kind]
        rows.append({"task": kind, "n": k["n"], "mean_s": k["time_s"] / max(k["n"], 1),
                     "setup_s": k["setup_s"], "mean_result_bytes": k["result_bytes"] / max(k["n"], 1),
                     "failed": k["failed"]})
    rows.append({"task": "sent with each config task: study", "n": 1, "mean_s": float("nan"), "setup_s": float("nan"),
                 "mean_result_bytes": info["sent_bytes"]["study"], "failed": 0})
    rows.append({"task": "sent once per state: ground truths", "n": 1, "mean_s": float("nan"),
                 "setup_s": float("nan"), "mean_result_bytes": info["sent_bytes"]["groundtruths"], "failed": 0})
    load_mid = list(os.getloadavg())
    inproc = _run(res[0], a.quick)      # in-process again, after the cluster's run: both with the kernel cache warm
    fit = [inproc, _run(res[1], a.quick)]
    from furprt.provenance import machine
    m = {"gt_fit": [(f["gt_render_s"], f["gt_samples"], f["gt_passes"]) for f in fit], "load": load,
         "load_after_cluster": load_mid, "config_image_bytes": t["config"].get("image_bytes", 0) / t["config"]["n"],"fit_resolutions": res, "config_s_at": [f["config_s"] for f in fit],
         "passes_per_gt": t["gt_pass"]["n"] // 2, "cluster_pixels": res[0] ** 2, "cluster_resolution": res[0],
         "config_result_bytes": t["config"]["result_bytes"] / t["config"]["n"],
         "gt_pass_result_bytes": t["gt_pass"]["result_bytes"] / t["gt_pass"]["n"],
         "gt_send_bytes_per_state": info["sent_bytes"]["groundtruths"],
         "state_s": t["config"]["setup_s"] / info["workers"], "machine_cores": machine()["cores"],
         "inprocess_s": inproc["wall_s"], "cluster_s": cl["wall_s"], "connect_s": connect_s,
         "inprocess_first_run_s": first["wall_s"],
         "rows_identical": _same(inproc["rows"], cl["rows"]), "configurations": len(inproc["rows"])}
    try:
        figures, md = plan(m)
    except ValueError as e:          # recorded as measured: no plan from this run
        figures, md = {}, f"No plan: {e}."
    print(table(rows))
    print(md)
    record("cluster", rows, {"study": json.dumps(_study_kw(res[0], a.quick)), "measured": m, "plan": PLAN,
                             "plan_figures": figures, "plan_md": md, "load_before": load,
                             "load_after": list(os.getloadavg()),
                             "workers": workers,
                             "workers_note": "LocalCluster: 2 spawned worker processes, 1 task thread each, "
                                             "FURPRT_JIT_THREADS = cores // 2; the variant set in every task"})


if __name__ == "__main__":
    main()
