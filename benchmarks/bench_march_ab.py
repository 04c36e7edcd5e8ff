"""The marcher package (furprt/method/march/) against the single-file marcher it replaced, timed
alternately in one process on the same rays (issue 18: performance must not regress).

The old marcher is read from git (``--ref``, default f9a8c3b: the last commit with
``furprt/method/march.py``) into a temporary module; each keeps its own geometry and cell
complex. Rays: the bunny's transfer rays (every layer of ``--vertices`` vertices, ``--samples``
directions each). Wall and process CPU time (all threads) per march, warm; the outputs must be
equal bit for bit.

    python benchmarks/bench_march_ab.py [--reps 6] [--out benchmarks/results/march_package]
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def old_marcher(ref: str):
    """The marcher of commit ``ref`` as module furprt.method._march_ref."""
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{ref}:furprt/method/march.py"], capture_output=True,
                         text=True, check=True).stdout.replace("_mi_mesh", "mi_mesh")
    path = Path(tempfile.mkdtemp(prefix="march-ref-")) / "_march_ref.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("furprt.method._march_ref", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def transfer_rays(g, n_vert: int, S: int, seed: int = 5):
    """Rays from every layer of n_vert random base vertices, S directions each (as transfer_points)."""
    from furprt.jit import dr, mi
    from furprt.method.transfer import RAY_EPS, sample_directions
    rng = np.random.default_rng(seed)
    vid = np.sort(rng.choice(g.base.n_vertices, min(n_vert, g.base.n_vertices), replace=False))
    vv, kk = np.tile(vid, g.K), np.repeat(np.arange(g.K), len(vid))
    lane = dr.arange(mi.UInt32, len(vv) * S)
    pt = lane // S
    vx = dr.gather(mi.UInt32, mi.UInt32(vv.astype(np.uint32)), pt)
    ly = dr.gather(mi.UInt32, mi.UInt32(kk.astype(np.uint32)), pt)
    sp = dr.gather(mi.Point3f, mi.Point3f(g.base.V[vv].T.astype(np.float32)), pt)
    nn = dr.gather(mi.Vector3f, mi.Vector3f(g.base.N[vv].T.astype(np.float32)), pt)
    h = dr.gather(mi.Float, mi.Float(g.heights[kk].astype(np.float32)), pt)
    w = sample_directions(pt, lane - pt * S, S, 0, nn)
    o = sp + h * nn + w * (RAY_EPS * g.d)
    si = g.skin_scene().ray_intersect_preliminary(mi.Ray3f(o, w), coherent=False)
    vis = ~si.is_valid()
    dr.eval(o, w, vis, vx, ly)
    return o, w, dr.select(vis, dr.inf, si.t), vis, vx, ly


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", default="f9a8c3b")
    ap.add_argument("--reps", type=int, default=6)
    ap.add_argument("--vertices", type=int, default=1000)
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--out", default=None, help="write OUT.json and OUT.md")
    args = ap.parse_args()
    from furprt.jit import dr
    from furprt.method import march as new
    from furprt.model.geometry import build_geometry
    from furprt.model.spec import load_scene
    old = old_marcher(args.ref)
    sc = load_scene("bunny-1000", {"fur.fins": True})
    impl = {}
    for which, M in (("old", old), ("new", new)):
        g = build_geometry(sc)
        M.fur_cells(g, cache=False)
        impl[which] = (g, M)
    rays = transfer_rays(impl["new"][0], args.vertices, args.samples)
    n_vert = min(args.vertices, impl["new"][0].base.n_vertices)
    res = {k: [] for k in ("old_wall_s", "new_wall_s", "old_cpu_s", "new_cpu_s")}
    tau = {}
    for which, (g, M) in impl.items():
        M.march(g, *rays[:4], vertex=rays[4], layer=rays[5])             # warm: kernels compiled
    load0 = os.getloadavg()
    for rep in range(args.reps):
        for which in (("old", "new") if rep % 2 == 0 else ("new", "old")):
            g, M = impl[which]
            t0, c0 = time.perf_counter(), time.process_time()
            r = M.march(g, *rays[:4], vertex=rays[4], layer=rays[5])
            dr.eval(r.tau, r.count)
            dr.sync_thread()
            res[f"{which}_wall_s"].append(time.perf_counter() - t0)
            res[f"{which}_cpu_s"].append(time.process_time() - c0)
            tau[which] = (np.asarray(r.tau), np.asarray(r.count))
    med = {k: float(np.median(v)) for k, v in res.items()}
    out = {"what": "march of the bunny's transfer rays, warm, old single-file marcher vs the march/ package, "
                   "alternately in one process", "ref": args.ref, "rays": int(dr.width(rays[0])),
           "vertices": n_vert, "samples": args.samples, "reps": args.reps, "runs": res, "median": med,
           "new/old wall": med["new_wall_s"] / med["old_wall_s"], "new/old cpu": med["new_cpu_s"] / med["old_cpu_s"],
           "tau_and_count_bit_equal": bool(np.array_equal(tau["old"][0], tau["new"][0])
                                           and np.array_equal(tau["old"][1], tau["new"][1])),
           "loadavg_before_after": [list(load0), list(os.getloadavg())], "cpus": os.cpu_count(),
           "machine": platform.platform(),
           "commit": subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                                    text=True).stdout.strip(),
           "command": "python benchmarks/bench_march_ab.py " + " ".join(sys.argv[1:])}
    print(json.dumps(out, indent=1))
    if args.out:
        from furprt.io import atomic_write_text
        atomic_write_text(Path(args.out + ".json"), json.dumps(out, indent=1) + "\n")
        md = (f"# The marcher package against the single-file marcher ({args.ref})\n\n"
              f"- {out['what']}; {out['rays']} rays ({n_vert} vertices x 16 layers x {args.samples} "
              f"directions), {args.reps} alternating repeats\n"
              f"- median wall: old {med['old_wall_s']:.3f} s, new {med['new_wall_s']:.3f} s "
              f"(new / old {out['new/old wall']:.3f})\n"
              f"- median process CPU (all threads): old {med['old_cpu_s']:.3f} s, new {med['new_cpu_s']:.3f} s "
              f"(new / old {out['new/old cpu']:.3f})\n"
              f"- tau and counts bit-equal: {out['tau_and_count_bit_equal']}\n"
              f"- machine: {out['machine']}, {out['cpus']} CPUs, load average before / after "
              f"{load0[0]:.1f} / {out['loadavg_before_after'][1][0]:.1f} (a shared machine: wall times are noisy)\n"
              f"- commit {out['commit']}; command: `{out['command']}`\n")
        atomic_write_text(Path(args.out + ".md"), md)


if __name__ == "__main__":
    main()
