"""Speed against accuracy, the equal-error speedup, and the error budget.

* ``path_tracer_curve``: the ground truth rendered at increasing spp (independent seeds),
  each with its time and its error against the reference (the study's ground truth); errors
  are noise-corrected (the reference's own variance removed), so the curve is the path
  tracer's time-to-error.
* ``equal_error_speedup``: for a PRT error e, the path-tracer time to reach e (log-log
  interpolation of the curve, extrapolated with error ~ time^-1/2 outside it, and flagged)
  divided by the PRT frame time.
* ``error_budget``: the error of a configuration split by turning one approximation off at a
  time: SH truncation, transfer sampling, polynomial order, layer subset, tau approximation,
  vertex interpolation (transfer per shading point), and the missing interreflection (the
  configuration against the ``full`` instead of the ``direct`` ground truth).
"""
from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from . import metrics as M

__all__ = ["path_tracer_curve", "equal_error_speedup", "error_budget"]


def path_tracer_curve(scene, reference, spps=(1, 2, 4, 8, 16, 32, 64), mode="direct", metric="rmse",
                      progress=False) -> list[dict]:
    from furprt.groundtruth import render_groundtruth
    out = []
    for i, spp in enumerate(spps):
        gt = render_groundtruth(scene, mode, spp, seed=10_000 + i, progress=progress)
        res = M.compute(gt.mean, reference.mean, reference.variance, [metric])[metric]
        out.append({"spp": spp, "time_s": float(gt.meta["render_time_s"]), "error": res["value"],
                    "error_corrected": res.get("corrected", res["value"]), "seed": 10_000 + i})
    return out


def equal_error_speedup(curve: list[dict], error: float, frame_time_s: float) -> dict:
    pts = sorted((c["time_s"], c["error_corrected"]) for c in curve if c["error_corrected"] > 0)
    if len(pts) < 2 or not error > 0 or frame_time_s <= 0:
        return {"pt_time_s": float("nan"), "speedup": float("nan"), "extrapolated": True}
    lt = np.log([p[0] for p in pts]); le = np.log([p[1] for p in pts])
    order = np.argsort(-le)                      # error decreasing
    le, lt = le[order], lt[order]
    x = math.log(error)
    if le[-1] <= x <= le[0]:
        t = float(np.exp(np.interp(-x, -le, lt)))
        extra = False
    else:
        # Monte Carlo: error ~ t^-1/2, anchored at the nearest end of the measured curve
        j = 0 if x > le[0] else len(le) - 1
        t = float(math.exp(lt[j] + 2.0 * (le[j] - x)))
        extra = True
    return {"pt_time_s": t, "speedup": t / frame_time_s, "extrapolated": extra}


def error_budget(state, cfg, modes=("direct", "full"), max_bands=None, metric="rmse") -> list[dict]:
    """Error of ``cfg`` and, one at a time, with each approximation turned off."""
    from .study import evaluate_config
    hi_bands = max(cfg.sh_bands + 4, 8)
    variants = [("configuration", cfg),
                ("SH truncation", replace(cfg, sh_bands=min(hi_bands, 10))),
                ("transfer sampling", replace(cfg, samples=cfg.samples * 8)),
                ("polynomial order", replace(cfg, poly_order=-1)),
                ("layer subset", replace(cfg, subset="all")),
                ("tau approximation", replace(cfg, tau="traced")),
                ("vertex interpolation", replace(cfg, transfer_at="points", subset="all", poly_order=-1))]
    rows = []
    base = None
    mb = max(max_bands or 0, max(v.sh_bands for _, v in variants))
    for name, v in variants:
        if name != "configuration" and v == cfg:
            rows.append({"approximation": name, "applies": False, "error": base, "explained": 0.0})
            continue
        t0 = time.perf_counter()
        row, _ = evaluate_config(state, v, mb, modes, frames=1)
        e = row[f"direct_{metric}_corrected"] if f"direct_{metric}_corrected" in row else row[f"direct_{metric}"]
        if base is None:
            base = e
            full = row.get(f"full_{metric}_corrected", row.get(f"full_{metric}"))
        rows.append({"approximation": name, "applies": True, "error": e,
                     "explained": (base - e) if name != "configuration" else 0.0, "time_s": time.perf_counter() - t0})
    if "full" in modes:
        rows.append({"approximation": "missing interreflection (full vs direct GT)", "applies": True,
                     "error": full, "explained": full - base})
    return rows
