"""Benchmark of the ground truth: plane-121 and bunny-1000 at 256x256, both modes.

Prints samples per second and the mean relative noise (standard error / mean) at the spp used
and scaled to 1 spp (noise x sqrt(spp)); writes ``benchmarks/results/groundtruth.{json,md}``.
    python benchmarks/bench_groundtruth.py [--spp 64]
"""
from __future__ import annotations

import argparse
import math
import time

from _common import record, table


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--quick", action="store_true", help="accepted for symmetry with bench_prt.py")
    args = ap.parse_args()
    from furprt.model.spec import load_scene
    from furprt.groundtruth import render_groundtruth
    rows = []
    for name in ("plane-121", "bunny-1000"):
        sc = load_scene(name, {"camera.resolution": [args.res, args.res]})
        for mode in ("direct", "full"):
            render_groundtruth(sc, mode, 1, seed=123, refresh=True)       # warm the kernels
            t = time.perf_counter()
            gt = render_groundtruth(sc, mode, args.spp, seed=1, refresh=True, progress=True)
            dt = time.perf_counter() - t
            s = gt.summary()
            rows.append({"scene": name, "mode": mode, "res": f"{args.res}x{args.res}", "spp": args.spp,
                         "time_s": dt, "Msamples_per_s": args.res * args.res * args.spp / dt / 1e6,
                         "rel_noise": s["mean_relative_noise"],
                         "rel_noise_1spp": s["mean_relative_noise"] * math.sqrt(args.spp)})
            print(rows[-1], flush=True)
    print(table(rows))
    record("groundtruth", rows, {"note": "rel_noise = mean per-pixel standard error / mean pixel value"})


if __name__ == "__main__":
    main()
