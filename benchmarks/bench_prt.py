"""Benchmark of the method: precompute (the paper's cases), the ray-cast bound, relighting.

Prints a table and writes ``benchmarks/results/prt.{json,md}``. Usage:
    python benchmarks/bench_prt.py [--quick]
Cold = first call in this process (kernel compilation, unless Dr.Jit's on-disk kernel cache
already holds it, and for traced tau the fur's cell complex, built once per geometry:
``cells_s``, built here without the disk cache); warm = median of repeated calls. A new view's
cold cost is also measured in fresh processes (``fresh_process_view``): with nothing cached (an
empty Dr.Jit kernel cache and cell cache: a user's first run), with the kernels cached but not
the cell complex, and with both cached (every later run on that geometry). Paper figures (Table 2): plane 2.3 h
without the polynomial, 70 s with it; bunny 13.5 h; data 3 MB / 788 KB / 11.5 MB.

Traced tau goes through the one fur marcher (furprt.method.march): analytic cell steps
(``walk_steps``, ``locate_candidates``) and Embree queries (``crossing_queries``: envelope and
fur mesh, where the shells fold). ``queries`` = skin visibility rays + crossing queries: the
rays the case actually casts; ``ray_bound_s`` = queries / the ray_test throughput measured
right before and after the case's warm calls (their mean; both recorded). The
old wavefront loop cast one fur-mesh query per crossing plus one (``old_queries``); the
alternative ``march_embree`` (the same queries in one symbolic loop, no cell walk) is timed on
the bunny's all-layer case for comparison (``alternatives``).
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


def closest_hit_throughput(scene, n=1 << 21, reps=2, seed=1):
    """Closest-hit queries per second of random rays from points near the surface (Mitsuba scene)."""
    import numpy as np
    from furprt.jit import dr, mi
    bb = scene.bbox()
    lo, hi = np.array(bb.min), np.array(bb.max)
    rng = np.random.default_rng(seed)
    o = (lo + (hi - lo) * rng.random((n, 3))).astype(np.float32)
    d = rng.normal(size=(n, 3)).astype(np.float32); d /= np.linalg.norm(d, axis=1, keepdims=True)
    ray = mi.Ray3f(mi.Point3f(o.T), mi.Vector3f(d.T))
    dr.eval(ray)
    ts = []
    for _ in range(reps + 1):
        t = time.perf_counter(); p = scene.ray_intersect_preliminary(ray, coherent=False); dr.eval(p.t); dr.sync_thread()
        ts.append(time.perf_counter() - t)
    return n / statistics.median(ts[1:])


def _timed_precompute(sc, g, subset, order, samples, tau):
    """(seconds, transfer) of one precompute, the marcher's counters (transfer.STATS) reset first."""
    from furprt.method import transfer as T
    from furprt.method.precompute import precompute
    T.STATS.update(visibility_rays=0, crossing_rays=0, walk_steps=0, locate_candidates=0, truncated=0)
    t = time.perf_counter()
    td = precompute(sc, geometry=g, subset=subset, poly_order=order, samples=samples, bands=4, tau=tau)
    return time.perf_counter() - t, td


_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
from furprt.model.geometry import build_geometry
from furprt.method.march import fur_cells
from furprt.method.relight import View
from furprt.model.spec import load_scene
sc = load_scene(sys.argv[1], {"fur.fins": True, "camera.resolution": [int(sys.argv[2])] * 2})
g = build_geometry(sc)
t_load = time.perf_counter() - t0
t = time.perf_counter(); View(sc, g, pixel_samples=1); cold = time.perf_counter() - t
t = time.perf_counter(); View(sc, g, pixel_samples=1); warm = time.perf_counter() - t
print(json.dumps({"import_and_load_s": t_load, "view_cold_s": cold, "view_warm_s": warm,
                  "cells": fur_cells(g).analysis}))
"""


def fresh_process_view(name, res):
    """A new view in fresh processes: nothing cached, kernels cached, kernels and cells cached."""
    import json
    import os
    import subprocess
    import sys
    import tempfile
    from furprt.cache import cache_root
    out = []
    with tempfile.TemporaryDirectory(prefix="bench-prt-") as tmp:
        kern = os.path.join(tmp, "drjit")                 # Dr.Jit's kernel cache (DRJIT_CACHE_DIR): empty at first
        for d in ("cache1", "cache2", "drjit"):
            os.makedirs(os.path.join(tmp, d))
        env = dict(os.environ, DRJIT_CACHE_DIR=kern, FURPRT_OFFLINE="1")
        if not env.get("FURPRT_DATA"):
            env["FURPRT_DATA"] = str(cache_root() / "data")     # the data files this process already has
        cases = (("nothing cached (empty kernel and cell caches)", dict(env, FURPRT_CACHE=os.path.join(tmp, "cache1"))),
                 ("kernels cached, cell cache empty", dict(env, FURPRT_CACHE=os.path.join(tmp, "cache2"))),
                 ("kernels and cells cached", dict(env, FURPRT_CACHE=os.path.join(tmp, "cache2"))))
        for label, e in cases:
            t = time.perf_counter()
            try:
                r = subprocess.run([sys.executable, "-c", _CHILD, name, str(res)], env=e, capture_output=True,
                                   text=True, timeout=900)
                if r.returncode:
                    raise RuntimeError(f"exit {r.returncode}: {r.stderr[-1500:]}")
                d = json.loads(r.stdout.strip().splitlines()[-1])
            except (subprocess.TimeoutExpired, RuntimeError, ValueError, IndexError) as err:
                out.append({"case": label, "error": f"{type(err).__name__}: {err}"})
                print(name, out[-1], flush=True)
                continue
            d.update(case=label, process_s=time.perf_counter() - t, cells_cached=d.pop("cells")["cached"],
                     **{"cold/warm": d["view_cold_s"] / d["view_warm_s"]})
            out.append(d)
            print(name, d, flush=True)
    return out


LOAD0 = None
OLD_QUERIES = {("bunny-1000", "all"): 129811277 - 12620800, ("bunny-1000", "1,4,7,10,13,16"): 48439982 - 4732800,
               ("plane-121", "all"): 3153922 - 387200, ("plane-121", "1,4,7,10,13,16"): 1181847 - 145200}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--frame-res", type=int, default=512)
    args = ap.parse_args()
    from furprt.model.geometry import build_geometry
    from furprt.model.lighting import Lighting
    from furprt.method.compress import is_polynomial
    from furprt.method.precompute import precompute
    from furprt.method.relight import View
    from furprt.model.spec import load_scene
    reps = 2 if args.quick else 5
    global LOAD0
    import os
    LOAD0 = os.getloadavg()
    rows = []
    import numpy as np
    from furprt.jit import dr, mi
    from furprt.method import transfer as T
    from furprt.method.march import build_cells, fur_cells, kept_cells, march_embree, use_cells
    alternatives = []
    thr_hits = {}
    for name, samples in (("plane-121", 200), ("bunny-1000", 800)):
        sc = load_scene(name)
        g = build_geometry(sc)
        thr = ray_test_throughput(g)
        if name == "bunny-1000":
            thr_hits = {"skin_closest_hit_per_s": round(closest_hit_throughput(g.skin_scene())),
                        "fur_closest_hit_per_s": round(closest_hit_throughput(g.fur_scene()))}
        for tau in ("planar", "traced"):
            for subset, order in (("all", -1), ("1,4,7,10,13,16", 3)):
                t = time.perf_counter()
                cells_s = 0.0
                if tau == "traced" and kept_cells(g) is None:
                    fur_cells(g, cache=False)
                    cells_s = time.perf_counter() - t
                td = precompute(sc, geometry=g, subset=subset, poly_order=order, samples=samples, bands=4, tau=tau)
                cold = time.perf_counter() - t
                ws = []
                # the machine's speed drifts: ray_test measured right before and after the warm calls
                thr_before = ray_test_throughput(g, reps=2)
                for _ in range(reps if tau == "planar" else 2):
                    dt, td = _timed_precompute(sc, g, subset, order, samples, tau)
                    ws.append(dt)
                thr_after = ray_test_throughput(g, reps=2)
                thr_row = 0.5 * (thr_before + thr_after)
                warm = statistics.median(ws)
                rays = td.meta["rays"]
                queries = T.STATS["visibility_rays"] + T.STATS["crossing_rays"]
                paper = PAPER[name]
                rows.append({"scene": name, "vertices": td.meta["n_vertices"], "tau": tau,
                             "layers": "all 16" if subset == "all" else "6 (1,4,..,16)",
                             "poly_order": order, "samples": samples, "cold_s": cold, "cells_s": cells_s,
                             "warm_s": warm, "cold/warm": cold / warm, "vis_rays": rays,
                             "crossing_queries": T.STATS["crossing_rays"], "walk_steps": T.STATS["walk_steps"],
                             "locate_candidates": T.STATS["locate_candidates"], "truncated": T.STATS["truncated"],
                             "unsafe_walked": fur_cells(g).n_walk_unsafe if tau == "traced" else 0,
                             "queries": queries, "old_queries": OLD_QUERIES[(name, subset)] + rays if tau == "traced" else rays,
                             "ray_bound_s": queries / thr_row, "warm/bound": warm * thr_row / queries,
                             "ray_test_M_per_s (before, after)": f"{thr_before / 1e6:.1f}, {thr_after / 1e6:.1f}",
                             "bytes": td.nbytes,
                             "paper_s": paper.get("precompute_s_poly" if is_polynomial(order) else "precompute_s_no_poly",
                                                  float("nan")),
                             "paper_bytes": paper.get("bytes_poly" if is_polynomial(order) else "bytes_no_poly",
                                                      float("nan"))})
                print(rows[-1], flush=True)
        if name == "bunny-1000":
            # the alternative: the same crossings by Embree queries in one symbolic loop (no cell walk)
            from furprt.method.transfer import sample_directions, RAY_EPS
            V, N = g.base.V, g.base.N
            K = g.K
            sk, nn, hh = np.tile(V, (K, 1)), np.tile(N, (K, 1)), np.repeat(g.heights, len(V))
            S = samples
            lane = dr.arange(mi.UInt32, len(hh) * S); pt = lane // S
            sp = dr.gather(mi.Point3f, mi.Point3f(sk.T.astype(np.float32)), pt)
            npt = dr.gather(mi.Vector3f, mi.Vector3f(nn.T.astype(np.float32)), pt)
            hp = dr.gather(mi.Float, mi.Float(hh.astype(np.float32)), pt)
            w = sample_directions(pt, lane - pt * S, S, 0, npt)
            o = sp + hp * npt + w * (RAY_EPS * g.d)
            vis = ~g.skin_scene().ray_test(mi.Ray3f(o, w), coherent=False)
            dr.eval(o, w, vis)
            t = time.perf_counter(); _, q = march_embree(g, o, w, None, vis); dr.sync_thread(); a_cold = time.perf_counter() - t
            t = time.perf_counter(); _, q = march_embree(g, o, w, None, vis); dr.sync_thread(); a_warm = time.perf_counter() - t
            alternatives.append({"scene": name, "layers": "all 16", "method": "march_embree (one symbolic loop of "
                                 "fur-mesh queries)", "tau_s_cold": a_cold, "tau_s_warm": a_warm, "queries": q,
                                 "ray_bound_s": q / thr, "warm/bound": a_warm * thr / q})
            print(alternatives[-1], flush=True)
            del o, w, vis, sp, npt, hp, lane, pt
            # the marcher before unsafe cells were walked (every unsafe cell by Embree queries), timed
            # alternately with the current one (the machine's speed drifts within a run)
            keep_cells = kept_cells(g)
            prev_cells = build_cells(g, cache=False, max_intruders=0)
            for subset, order in (("all", -1), ("1,4,7,10,13,16", 3)):
                ts = {"current": [], "previous": []}
                q = {}
                for _ in range(2):
                    for which, cells in (("current", keep_cells), ("previous", prev_cells)):
                        use_cells(g, cells)
                        dt, _ = _timed_precompute(sc, g, subset, order, samples, "traced")
                        ts[which].append(dt)
                        q[which] = (T.STATS["crossing_rays"], T.STATS["walk_steps"])
                cur, prev = statistics.median(ts["current"]), statistics.median(ts["previous"])
                alternatives.append({"scene": name, "layers": subset, "method": "the previous marcher (every unsafe "
                                     "cell by Embree queries, max_intruders = 0), timed alternately with the current",
                                     "tau_s_warm": prev, "current_s_warm": cur, "previous/current": prev / cur,
                                     "crossing_queries": q["previous"][0], "walk_steps": q["previous"][1],
                                     "current_crossing_queries": q["current"][0], "current_walk_steps": q["current"][1]})
                print(alternatives[-1], flush=True)
            use_cells(g, keep_cells)
    # relighting, fixed view, fins on (the precompute cases' memory handed back first)
    import gc
    del g, td, sc
    gc.collect()
    dr.flush_malloc_cache()
    frame = []
    for name in ("bunny-1000", "plane-121"):
        sc = load_scene(name, {"fur.fins": True, "camera.resolution": [args.frame_res, args.frame_res]})
        g = build_geometry(sc)
        td = precompute(sc, geometry=g, samples=200, bands=4, tau="planar")
        # the cell complex timed on its own (built, no disk cache); fresh processes below show the rest
        t = time.perf_counter(); fur_cells(g, cache=False); t_cells = time.perf_counter() - t
        t = time.perf_counter(); view = View(sc, g, pixel_samples=1); t_view_cold = time.perf_counter() - t
        t = time.perf_counter(); view = View(sc, g, pixel_samples=1); t_view = time.perf_counter() - t
        t = time.perf_counter(); bk = view.bake(td.layers(), alpha=sc.fur.alpha); t_bake = time.perf_counter() - t
        L = Lighting.from_scene(sc).sh(4)
        from furprt.model.sh import rotate_coeffs
        t = time.perf_counter(); bk.relight(L); cold = time.perf_counter() - t
        ts = []
        for i in range(50):
            Li = rotate_coeffs(L, 7.0 * i)
            t = time.perf_counter(); bk.relight(Li); ts.append(time.perf_counter() - t)
        frame.append({"scene": name, "resolution": f"{args.frame_res}x{args.frame_res}", "layers": sc.fur.layers,
                      "fins": True, "crossings": view.n_fur_records, "cells_s": t_cells,
                      "view_setup_cold_s": t_view_cold,
                      "view_setup_s": t_view, "bake_s": t_bake, "view_plus_bake_s": t_view + t_bake,
                      "march_queries": view.march_stats["envelope_queries"] + view.march_stats["fur_queries"],
                      "march_walk_steps": view.march_stats["walk_steps"], "truncated": view.march_stats["truncated"],
                      "frame_cold_ms": cold * 1e3, "frame_warm_ms_median": statistics.median(ts) * 1e3,
                      "frame_warm_ms_max": max(ts) * 1e3})
        print(frame[-1], flush=True)
    fresh = fresh_process_view("bunny-1000", args.frame_res)
    print()
    print(table(rows))
    print()
    print(table(frame))
    import os
    record("prt", rows, {"relight": frame, "fresh_process_view": fresh, "alternatives": alternatives, "ray_test_throughput_rays_per_s": round(thr),
                         **thr_hits, "load_before": LOAD0, "load_after": os.getloadavg(),
                         "note": "queries = skin visibility rays + the marcher's Embree queries (envelope, fur mesh); "
                                 "ray_bound_s = queries / ray_test throughput; walk steps are analytic (no BVH); "
                                 "old_queries: what the old wavefront loop cast (one fur query per crossing + 1)"})


if __name__ == "__main__":
    main()
