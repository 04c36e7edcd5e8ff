"""Benchmark of the method: precompute (the paper's cases), the ray-cast bound, relighting.

Prints a table and writes ``benchmarks/results/prt.{json,md}``. Usage:
    python benchmarks/bench_prt.py [--quick]
Cold = first call in this process (kernel compilation, unless Dr.Jit's on-disk kernel cache
already holds it); warm = median of repeated calls. Paper figures (Table 2): plane 2.3 h
without the polynomial, 70 s with it; bunny 13.5 h; data 3 MB / 788 KB / 11.5 MB.
"""
from __future__ import annotations

import argparse
import statistics
import time

from _common import record, table

PAPER = {"plane-121": {"precompute_s_no_poly": 2.3 * 3600, "precompute_s_poly": 70.0, "bytes_no_poly": 3e6,
                       "bytes_poly": 788e3},
         "bunny-1000": {"precompute_s_poly": 13.5 * 3600, "bytes_poly": 11.5e6}}


def ray_test_throughput(g, n=1 << 22, reps=3):
    import numpy as np
    from furprt.jit import dr, mi
    sc = g.skin_scene()
    rng = np.random.default_rng(0)
    o = rng.normal(size=(n, 3)).astype(np.float32) * 0.5
    d = rng.normal(size=(n, 3)).astype(np.float32); d /= np.linalg.norm(d, axis=1, keepdims=True)
    ray = mi.Ray3f(mi.Point3f(o.T), mi.Vector3f(d.T))
    dr.eval(ray)
    ts = []
    for _ in range(reps + 1):
        t = time.perf_counter(); hit = sc.ray_test(ray); dr.eval(hit); dr.sync_thread(); ts.append(time.perf_counter() - t)
    return n / statistics.median(ts[1:])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--frame-res", type=int, default=512)
    args = ap.parse_args()
    from furprt.model.geometry import build_geometry
    from furprt.model.lighting import Lighting
    from furprt.method.precompute import precompute
    from furprt.method.relight import View
    from furprt.model.spec import load_scene
    reps = 2 if args.quick else 5
    rows = []
    for name, samples in (("plane-121", 200), ("bunny-1000", 800)):
        sc = load_scene(name)
        g = build_geometry(sc)
        thr = ray_test_throughput(g)
        for tau in ("planar", "traced"):
            for subset, order in (("all", -1), ("1,4,7,10,13,16", 3)):
                t = time.perf_counter()
                td = precompute(sc, geometry=g, subset=subset, poly_order=order, samples=samples, bands=4, tau=tau)
                cold = time.perf_counter() - t
                from furprt.method.transfer import STATS
                ws = []
                for _ in range(reps if tau == "planar" else 1):
                    STATS.update(visibility_rays=0, crossing_rays=0)
                    t = time.perf_counter()
                    td = precompute(sc, geometry=g, subset=subset, poly_order=order, samples=samples, bands=4, tau=tau)
                    ws.append(time.perf_counter() - t)
                warm = statistics.median(ws)
                rays = td.meta["rays"]
                all_rays = STATS["visibility_rays"] + STATS["crossing_rays"]
                bound = rays / thr
                bound_all = all_rays / thr
                paper = PAPER[name]
                rows.append({"scene": name, "vertices": td.meta["n_vertices"], "tau": tau,
                             "layers": "all 16" if subset == "all" else "6 (1,4,..,16)",
                             "poly_order": order, "samples": samples, "cold_s": cold, "warm_s": warm,
                             "vis_rays": rays, "ray_bound_s": bound, "warm/bound": warm / bound,
                             "all_rays": all_rays, "warm/all_ray_bound": warm / bound_all,
                             "bytes": td.nbytes,
                             "paper_s": paper.get("precompute_s_no_poly" if order < 0 else "precompute_s_poly", float("nan")),
                             "paper_bytes": paper.get("bytes_no_poly" if order < 0 else "bytes_poly", float("nan"))})
                print(rows[-1], flush=True)
    # relighting, fixed view, fins on
    frame = []
    for name in ("bunny-1000", "plane-121"):
        sc = load_scene(name, {"fur.fins": True, "camera.resolution": [args.frame_res, args.frame_res]})
        g = build_geometry(sc)
        td = precompute(sc, geometry=g, samples=200, bands=4, tau="planar")
        t = time.perf_counter(); view = View(sc, g, pixel_samples=1); t_view = time.perf_counter() - t
        t = time.perf_counter(); bk = view.bake(td.layers()); t_bake = time.perf_counter() - t
        L = Lighting.from_scene(sc).sh(4)
        from furprt.model.sh import rotate_coeffs
        t = time.perf_counter(); bk.relight(L); cold = time.perf_counter() - t
        ts = []
        for i in range(50):
            Li = rotate_coeffs(L, 7.0 * i)
            t = time.perf_counter(); bk.relight(Li); ts.append(time.perf_counter() - t)
        frame.append({"scene": name, "resolution": f"{args.frame_res}x{args.frame_res}", "layers": sc.fur.layers,
                      "fins": True, "crossings": view.n_fur_records, "view_setup_s": t_view, "bake_s": t_bake,
                      "frame_cold_ms": cold * 1e3, "frame_warm_ms_median": statistics.median(ts) * 1e3,
                      "frame_warm_ms_max": max(ts) * 1e3})
        print(frame[-1], flush=True)
    print()
    print(table(rows))
    print()
    print(table(frame))
    record("prt", rows, {"relight": frame, "ray_test_throughput_rays_per_s": round(thr),
                         "note": "ray bound = visibility rays of the case / measured skin ray_test throughput; "
                                 "traced tau also casts one ray per fur crossing: all_rays counts them, "
                                 "warm/all_ray_bound compares with the time those rays alone take at ray_test speed"})


if __name__ == "__main__":
    main()
