"""Cost of one bounce pass against the direct precompute (issue 21 item 1), and what bounds it.

Per scene: the median wall-clock and process-CPU seconds (all threads; less disturbed by other
jobs on a shared machine than the wall clock) of ``precompute(scene, samples=S)`` at N = 0 and
N = 1 (warm: kernels compiled beforehand; N as the scene's ``prt.bounces``, as a scene file or a
study sets it), their ratios, the CPU ratio of N = 1 asked for by ``precompute(scene, bounces=1)``
on the scene at N = 0 instead (``arg_cpu_ratio``: that call first makes and re-validates the scene
with ``prt.bounces`` = 1, whose wall-clock time is ``revalidate_ms``), and for traced tau the fur marcher on the
same rays of the precompute (its points, directions and vertex start cells) without and with
per-crossing records (as the bounce pass asks for them: uint32 indices, only the crossings of
optical depth > 0, ``dense_only``): the bounce operator needs the records pass, the direct
transfer does not.
Cold (``--cold``): the first call of each in a fresh process (geometry built beforehand, not
timed; Dr.Jit's on-disk kernel cache as earlier runs left it), one call each.

    python benchmarks/bench_bounce_cost.py --scenes plane-121,sphere
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

from _common import record, table


def _timed_together(fns, reps: int, min_time: float) -> list:
    """:func:`_timed` of each of ``fns``, the calls alternated (one of each per round, so a change of
    the machine's load falls on all alike), for at least ``reps`` rounds and ``min_time`` seconds
    (at most 200 rounds): the plane's passes take milliseconds."""
    rounds, t0 = [], time.perf_counter()
    while len(rounds) < 200 and (len(rounds) < reps or time.perf_counter() - t0 < min_time):
        rounds.append([_timed(f, 1) for f in fns])
    return [tuple(statistics.median(r[i][k] for r in rounds) for k in range(3)) for i in range(len(fns))]


def _timed(fn, reps: int) -> tuple[float, float, float]:
    """(median wall s, median process CPU s, median system CPU s) of ``reps`` calls of ``fn`` (the
    system part: mostly page faults of fresh memory, which the shared VM makes costly)."""
    w, c, k = [], [], []
    for _ in range(reps):
        t, p, o = time.perf_counter(), time.process_time(), os.times()
        fn()
        w.append(time.perf_counter() - t)
        c.append(time.process_time() - p)
        k.append(os.times().system - o.system)
    return statistics.median(w), statistics.median(c), statistics.median(k)


def _march_split(s, g, S: int, reps: int) -> dict:
    """CPU seconds of the marcher on the precompute's rays without and with records (traced tau)."""
    import numpy as np
    from furprt.jit import dr, mi
    from furprt.method.compress import take_layers
    from furprt.method.march import march
    from furprt.method.compress import subset_layers
    from furprt.method.transfer import _grid_vertices, _sample_rays
    layers = subset_layers(s.prt.subset, g.K)
    V = g.base.n_vertices
    skin = np.tile(g.base.V, (len(layers), 1)).astype(np.float32)
    nrm = np.tile(g.base.N, (len(layers), 1)).astype(np.float32)
    h = np.repeat(take_layers(g.heights, layers, g.K), V).astype(np.float32)
    gv, gl = _grid_vertices(g, skin, h, nrm)
    pt, _, _, _, w, o = _sample_rays(g, mi.Point3f(skin.T), mi.Float(h), mi.Vector3f(nrm.T), S, seed=0,
                                     index_offset=0, origin=None)
    pis = g.skin_scene().ray_intersect_preliminary(mi.Ray3f(o, w), coherent=False)
    tmax = dr.select(pis.is_valid(), pis.t, dr.inf)
    vx, ly = dr.gather(mi.UInt32, mi.UInt32(gv), pt), dr.gather(mi.UInt32, mi.UInt32(gl), pt)
    dr.eval(o, w, tmax, vx, ly)
    plain = lambda: np.asarray(march(g, o, w, tmax, vertex=vx, layer=ly).tau)
    rec = lambda: march(g, o, w, tmax, vertex=vx, layer=ly, records=True, index_dtype=np.uint32,
                        dense_only=True).records.lane
    plain(), rec()
    out = {"rays": dr.width(o), "crossings": int(dr.sum(march(g, o, w, tmax, vertex=vx, layer=ly).count)[0]),
           "recorded": int(len(rec()))}                     # (all crossings; those of od > 0, recorded)
    out["march_cpu_s"] = round(_timed(plain, reps)[1], 3)
    out["march_records_cpu_s"] = round(_timed(rec, reps)[1], 3)
    return out


def _cold(name: str, S: int, nb: int) -> tuple[float, float]:
    """(wall s, process CPU s) of the first ``precompute(bounces=nb)`` in a fresh process."""
    code = ("import json, time; from furprt.method.precompute import precompute; "
            "from furprt.model.geometry import build_geometry; from furprt.model.spec import load_scene; "
            f"s = load_scene({name!r}); g = build_geometry(s); t, p = time.perf_counter(), time.process_time(); "
            f"precompute(s, geometry=g, samples={S}, bounces={nb}); "
            "print(json.dumps([time.perf_counter() - t, time.process_time() - p]))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    return tuple(json.loads(out.strip().splitlines()[-1]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", default="plane-121,sphere")
    ap.add_argument("--samples", type=int, default=None,
                    help="transfer directions per point (default: each scene's own prt.samples)")
    ap.add_argument("--reps", type=int, default=3, help="the fewest rounds of the warm calls (default 3)")
    ap.add_argument("--min-time", type=float, default=2.0,
                    help="warm rounds go on until this many seconds have passed (default 2; at most 200 rounds)")
    ap.add_argument("--cold", action=argparse.BooleanOptionalAction, default=True,
                    help="also time the first call of each in a fresh process (default on)")
    args = ap.parse_args()
    from furprt.method.precompute import precompute
    from furprt.model.geometry import build_geometry
    from furprt.model.spec import load_scene
    rows = []
    load0 = os.getloadavg()[0]
    for name in args.scenes.split(","):
        s = load_scene(name)
        s1 = s.with_overrides({"prt.bounces": 1})
        g = build_geometry(s)
        S = args.samples or s.prt.samples                # the scene's own directions unless given
        precompute(s1, geometry=g, samples=S)                     # warm: kernels compiled
        t0, t1, ta = _timed_together([lambda: precompute(s, geometry=g, samples=S),
                                      lambda: precompute(s1, geometry=g, samples=S),
                                      lambda: precompute(s, geometry=g, samples=S, bounces=1)],
                                     args.reps, args.min_time)
        row = {"scene": name, "tau": s.prt.tau, "samples": S, "direct_wall_s": round(t0[0], 4), "bounce1_wall_s": round(t1[0], 4),
               "wall_ratio": round(t1[0] / t0[0], 2), "direct_cpu_s": round(t0[1], 4),
               "bounce1_cpu_s": round(t1[1], 4), "cpu_ratio": round(t1[1] / t0[1], 2),
               "direct_sys_s": round(t0[2], 3), "bounce1_sys_s": round(t1[2], 3),
               "user_ratio": round((t1[1] - t1[2]) / max(t0[1] - t0[2], 1e-9), 2),
               "arg_cpu_ratio": round(ta[1] / t0[1], 2),
               "revalidate_ms": round(1e3 * _timed_together([lambda: s.with_overrides({"prt.bounces": 1})], 20,
                                                            0.5)[0][0], 2)}
        if args.cold:
            c0, c1 = _cold(name, S, 0), _cold(name, S, 1)
            row.update(cold_direct_cpu_s=round(c0[1], 3), cold_bounce1_cpu_s=round(c1[1], 3),
                       cold_cpu_ratio=round(c1[1] / c0[1], 2), cold_wall_ratio=round(c1[0] / c0[0], 2))
        if s.prt.tau == "traced":
            row.update(_march_split(s, g, S, args.reps))
        rows.append(row)
        print(row, flush=True)
    record("bounce_cost", rows, {"samples": args.samples or "each scene's prt.samples", "reps": args.reps, "min_time_s": args.min_time,
                                 "cold": args.cold,
                                 "load_avg_1min": f"{load0:.1f} -> {os.getloadavg()[0]:.1f}"})
    print(table(rows))


if __name__ == "__main__":
    main()
