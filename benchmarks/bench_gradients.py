"""The ground truth's two derivative estimators, AD and CRN central differences: cost and variance.

    python benchmarks/bench_gradients.py

For fur.alpha and the skin albedo on the large plane (uniform pattern, constant light, 12 x 12,
64 spp), each estimator is run twice (the first run compiles its kernels; the second is timed)
and its mean per-pixel variance is recorded; efficiency = 1 / (variance x time), relative to
CRN. Writes benchmarks/results/gradients-estimators.{json,md} (machine, command, commit).
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    import numpy as np
    from furprt.groundtruth.derivative import gt_derivative
    from furprt.io import atomic_write_text
    from furprt.model.spec import load_scene
    from furprt.provenance import versions
    s = load_scene("plane-121", {"camera.resolution": [12, 12], "fur.pattern": "uniform", "mesh.size": 8.0,
                                 "lighting.kind": "constant"})
    load0 = list(os.getloadavg())
    rows = []
    for param, step in (("fur.alpha", 0.5), ("materials.skin_albedo", 0.02)):
        for est in ("ad", "crn"):
            gt_derivative(s, param, spp=64, seed=1, estimator=est, step=step)          # compile
            t = time.perf_counter()
            d = gt_derivative(s, param, spp=64, seed=2, estimator=est, step=step)
            dt = time.perf_counter() - t
            rows.append({"param": param, "estimator": est, "step": step if est == "crn" else None, "time_s": dt,
                         "mean_variance": float(np.mean(d.variance)), "mean": float(np.mean(d.mean))})
    for r in rows:
        c = next(x for x in rows if x["param"] == r["param"] and x["estimator"] == "crn")
        r["efficiency_vs_crn"] = (c["mean_variance"] * c["time_s"]) / (r["mean_variance"] * r["time_s"])
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    doc = {"command": "python benchmarks/bench_gradients.py", "commit": commit,
           "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
           "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count()},
           "versions": {k: v for k, v in versions().items() if k in ("mitsuba", "drjit", "furprt")},
           "load_average_at_start": load0, "load_average_at_end": list(os.getloadavg()), "rows": rows}
    out = ROOT / "benchmarks" / "results"
    atomic_write_text(out / "gradients-estimators.json", json.dumps(doc, indent=1))
    lines = ["| parameter | estimator | time s (64 spp, 12x12) | mean pixel variance | efficiency vs CRN |",
             "|---|---|---|---|---|"]
    lines += [f"| `{r['param']}` | {r['estimator']}{'' if r['step'] is None else ' (h = %g)' % r['step']} | "
              f"{r['time_s']:.2f} | {r['mean_variance']:.3g} | {r['efficiency_vs_crn']:.2f} |" for r in rows]
    atomic_write_text(out / "gradients-estimators.md",
                      f"# Ground-truth derivative estimators\n\n`{doc['command']}`, commit {commit}, {doc['date']}, "
                      f"{doc['machine']}, {doc['versions']}, load {load0[0]:.2f} at start, "
                      f"{doc['load_average_at_end'][0]:.2f} at end.\n\n" + "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
