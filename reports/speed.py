"""Speed against accuracy: the path tracer's time-to-error curve and honest equal-error speedups.

* :func:`path_tracer_curve`: the ground truth rendered at 1, 2, 4, ... spp (independent
  seeds), up to ``fraction`` (a quarter) of the reference's spp, so that the reference's own
  noise stays small against the curve's. Each point keeps its time and its error against the
  reference over the object's pixels: the RMSE with the reference's noise removed (the path
  tracer's own noise *is* its error), its standard error, and the error its own variance
  predicts. No point is dropped; a point whose error cannot be told from the reference's
  noise is marked ``at_floor``.
* :func:`equal_error_time`: the path-tracer time at which its error equals a given error:
  log-log interpolation inside the measured curve, else extrapolation with the Monte Carlo
  law MSE = c / t, c fitted on every point (its spread gives the uncertainty), marked
  ``extrapolated``.
* :func:`speed_study`: the method's costs measured separately (fixed-view relight frame, new
  view = camera-ray march + bake, precompute) and the equal-error speedup for a fixed view,
  a new view and a first image (precompute + new view + frame).

Both sides of a speedup are timed in the same run: the curve is rendered again (never read
from the ground-truth cache, whose ``render_time_s`` may come from another run on a busier or
quieter machine), and the headline configuration's PRT costs are measured again right after
it (``same_run``). The study's other rows keep the PRT times of the run that measured them
(``rows``, with their ``timed_at``); ``prt_time_drift`` says how far the headline row's
study timings are from the same-run ones.
"""
from __future__ import annotations

import math

import numpy as np

from furprt.provenance import git_commit, machine, utc_stamp as _utc

from . import metrics as M
from .results import certified_rmse

__all__ = ["path_tracer_curve", "equal_error_time", "speedups", "speed_study"]


def path_tracer_curve(scene, reference: M.Image, ref_spp: int, *, fraction: float = 0.25, mode: str = "direct",
                      progress: bool = False, seed0: int = 10_000) -> list[dict]:
    """Time-to-error points of the ground truth of ``scene`` against ``reference``.

    Every point is rendered now, without the ground-truth cache (a cached render's time may come
    from another run, on a busier or quieter machine): its ``time_s`` is this run's, with its
    ``timed_at`` (UTC). The images are the cache's for the same seeds (deterministic)."""
    from furprt.groundtruth import render
    integrator = scene.groundtruth.integrator
    top = max(1, int(ref_spp * fraction))
    spps = [2 ** i for i in range(0, 30) if 2 ** i <= top]
    render.render_moments(scene, mode, 1, seed0 - 1, integrator=integrator)          # warm the kernels
    out = []
    for i, spp in enumerate(spps):
        stamp = _utc()
        gt = render.render_moments(scene, mode, spp, seed0 + i, integrator=integrator, progress=progress)
        pt = M.Image(gt.mean, None, None, gt.coverage)     # its own noise counts as error
        mv = M.compute(pt, reference, ["rmse"])["rmse"]
        m = M.object_mask(pt, reference)
        out.append({"spp": spp, "time_s": float(gt.time_s), "error": mv.best,
                    "error_raw": mv.value, "error_se": mv.se, "at_floor": bool(mv.at_floor),
                    # at 1 spp a pixel's variance cannot be estimated from its one sample
                    "predicted_error": float(np.sqrt(np.mean(gt.variance[m]))) if spp > 1 else None,
                    "seed": seed0 + i, "timed_at": stamp,
                    "reference_noise": float(np.sqrt(np.mean(reference.variance[m])))})
    return out


def _fit_c(curve):
    """c of MSE = c / t over the curve's points (log-space mean), with its log-space spread."""
    pts = [(p["time_s"], p["error"]) for p in curve if p["error"] > 0 and p["time_s"] > 0]
    if not pts:
        return float("nan"), float("nan")
    logc = np.log([e * e * t for t, e in pts])
    sd = float(np.std(logc, ddof=1)) if len(logc) > 1 else float("nan")
    return float(np.exp(np.mean(logc))), sd / math.sqrt(len(logc)) if len(logc) > 1 else float("nan")


def equal_error_time(curve: list[dict], error: float) -> dict:
    """Path-tracer time to reach ``error``: {time_s, low, high, extrapolated, method}."""
    if not (error > 0) or not curve:
        return {"time_s": float("nan"), "low": float("nan"), "high": float("nan"), "extrapolated": True,
                "method": "undefined (error not positive)"}
    pts = sorted((p["time_s"], p["error"]) for p in curve if p["error"] > 0 and not p.get("at_floor"))
    c, slog = _fit_c(curve)
    if len(pts) >= 2:
        lt = np.log([p[0] for p in pts])
        le = np.log([p[1] for p in pts])
        order = np.argsort(le)
        le_s, lt_s = le[order], lt[order]
        x = math.log(error)
        if le_s[0] <= x <= le_s[-1]:
            t = float(np.exp(np.interp(x, le_s, lt_s)))
            spread = float(np.std(lt - np.log(c / np.exp(le) ** 2))) if np.isfinite(c) else 0.0
            return {"time_s": t, "low": t * math.exp(-spread), "high": t * math.exp(spread), "extrapolated": False,
                    "method": "log-log interpolation of the measured curve"}
    t = c / (error * error)
    k = math.exp(2 * slog) if np.isfinite(slog) else float("nan")
    return {"time_s": t, "low": t / k, "high": t * k, "extrapolated": True,
            "method": "extrapolated with MSE = c / t (c fitted on every point; low/high: 2 standard errors of log c)"}


def speedups(curve: list[dict], error: float, costs: dict) -> dict:
    """Equal-error speedups for each PRT cost in ``costs`` ({'fixed_view': s, 'new_view': s, ...})."""
    tt = equal_error_time(curve, error)
    out = {"pt_time": tt}
    for name, cost in costs.items():
        if cost and cost > 0 and np.isfinite(tt["time_s"]):
            out[name] = {"speedup": tt["time_s"] / cost, "low": tt["low"] / cost, "high": tt["high"] / cost,
                         "prt_time_s": cost, "extrapolated": tt["extrapolated"]}
        else:
            out[name] = {"speedup": float("nan"), "low": float("nan"), "high": float("nan"), "prt_time_s": cost,
                         "extrapolated": tt["extrapolated"]}
    return out


def prt_costs(row: dict) -> dict:
    """The method's costs of a row (seconds): fixed view, new view, first image."""
    frame = row["relight_ms"] / 1e3
    new_view = row["view_march_s"] + row["bake_s"] + frame
    pre = row.get("precompute_s")
    first = new_view + pre if pre is not None and np.isfinite(pre) else float("nan")
    return {"fixed_view": frame, "new_view": new_view, "first_image": first}


def speed_study(study, cfg, rows, *, fraction: float = 0.25, progress: bool = False) -> dict:
    """The curve of ``cfg``'s scene and the equal-error speedups of every row of that scene.

    ``same_run``: the speedups of ``cfg`` (the headline configuration) with its PRT costs
    measured again right after the curve, so that both sides come from this run."""
    from .study import SceneState, _relit
    state = SceneState(study, cfg)
    ref = state.gt_images["direct"]
    ref_spp = state.gt["direct"].spp
    curve = path_tracer_curve(state.scene, ref, ref_spp, fraction=fraction, progress=progress)
    curve_end = _utc()
    c, slog = _fit_c(curve)
    per_row = {}
    head_key = cfg.key(*study.context(cfg))
    head = None
    mine = [r for r in rows if r.get("scene") == cfg.scene and r.get("alpha") == cfg.alpha and r.get("status") == "ok"]
    for r in mine:
        at_floor = bool(r.get("direct_rmse_at_floor"))
        err = certified_rmse(r)
        s = speedups(curve, err, prt_costs(r))
        s["prt_error"] = err
        s["prt_error_at_floor"] = at_floor
        s["prt_timed_at"] = r.get("timed_at")
        per_row[r["key"]] = s
        if r["key"] == head_key:
            head = r
    same = None
    if head is not None:
        # the headline configuration's costs again, now (precompute, view and frame all measured afresh)
        max_bands = int(head.get("precompute_bands") or max(int(r["sh_bands"]) for r in mine))
        stamp = _utc()
        state.study._views.clear()
        _, info = _relit(state, cfg, max_bands)
        costs = prt_costs(info)
        study_costs = prt_costs(head)
        err = per_row[head_key]["prt_error"]
        same = speedups(curve, err, costs)
        same.update(key=head_key, prt_error=err, prt_error_at_floor=per_row[head_key]["prt_error_at_floor"],
                    prt_timed_at=stamp,
                    prt_time_drift={k: (study_costs[k] / costs[k] if costs[k] and np.isfinite(costs[k]) else float("nan"))
                                    for k in costs},
                    note="path tracer and PRT timed in this run, one after the other; prt_time_drift = the study "
                         "row's time / this run's")
    same_note = None if same is not None else (f"the headline configuration ({head_key}) has no ok row in this "
                                               "study: nothing re-timed")
    return {"config": cfg.as_dict(), "commit": git_commit(), "machine": machine()["cpu"], "same_run_note": same_note,
            "reference_spp": ref_spp, "curve_top_spp": curve[-1]["spp"] if curve else None,
            "fraction": fraction, "curve": curve, "mse_time_constant": c, "mse_time_constant_log_se": slog,
            "curve_timed": [curve[0]["timed_at"], curve_end] if curve else None,
            "rows": per_row, "same_run": same,
            "note": ("PRT error = noise-corrected RMSE over object pixels (its bias against the truth); at the noise "
                     "floor the upper bound is used, so the speedup is then a lower bound. Path tracer error = its "
                     "RMSE with only the reference's noise removed. The path tracer is timed in this run; the rows' "
                     "PRT times are those of the run that measured each row (prt_timed_at); same_run re-times the "
                     "headline configuration next to the curve.")}
