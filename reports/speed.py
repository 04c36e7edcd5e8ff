"""Speed against accuracy: the path tracer's time-to-error curve and honest equal-error speedups.

* :func:`path_tracer_curve`: the ground truth rendered at 1, 2, 4, ... spp (independent
  seeds), up to ``fraction`` (a quarter) of the reference's spp, so that the reference's own
  noise stays small against the curve's. Each point keeps its time and its error against the
  reference over the object's pixels: the RMSE with the reference's noise removed (the path
  tracer's own noise *is* its error), its standard error, and the error its own variance
  predicts. No point is dropped; a point whose error cannot be told from the reference's
  noise is marked ``at_floor``.
* :func:`fit_time_model`: the path tracer's time per image t = t0 + k spp. The Mitsuba scene is
  built once per curve (its build time, ``scene_build_s``, is kept apart), so t0 is the fixed cost
  of an image of a built scene (kernel tracing and launch) and k the cost of a sample per pixel.
* :func:`equal_error_time`: the spp at which the path tracer's error equals a given error
  (log-log interpolation inside the curve, else MSE = a / spp fitted on every point, marked
  ``extrapolated``) and its time t0 + k spp; ``marginal_time_s`` is k spp alone.
* :func:`speed_study`: the method's costs measured separately (fixed-view relight frame, new
  view = camera-ray march + bake, precompute) and the equal-error speedup for a fixed view,
  a new view and a first image (precompute + new view + frame; the path tracer's scene build
  added on its side). The PRT error is that of what is timed (:func:`view_errors`): one view,
  its own pixel noise included (the headline), or the mean of the G views against G views' time
  (``mean_of_views``); the noise-free bias (``prt_error_bias``) is kept beside them. Like with
  like: the PRT frame time includes its per-call cost, so ``speedup`` divides t0 + k spp;
  ``speedup_marginal`` (k spp only) is the lower figure.

Both sides of a speedup are timed in the same run: the curve is rendered again (never read
from the ground-truth cache, whose ``render_time_s`` may come from another run on a busier or
quieter machine), and the headline configuration's PRT costs are measured again right after
it (``same_run``). The study's other rows keep the PRT times of the run that measured them
(``rows``, with their ``timed_at``); ``prt_time_drift`` says how far the headline row's
study timings are from the same-run ones.
"""
from __future__ import annotations

import math
import time

import numpy as np

from furprt.provenance import git_commit, machine, utc_stamp as _utc

from . import layout
from . import metrics as M
from .evaluate import relit
from .results import certified_rmse

__all__ = ["path_tracer_curve", "equal_error_time", "speedups", "speed_study", "fit_time_model", "view_errors",
           "prt_costs", "prt_costs_of_views"]


def path_tracer_curve(scene, reference: M.Image, ref_spp: int, *, fraction: float = 0.25, mode: str = "direct",
                      progress: bool = False, seed0: int = 10_000) -> list[dict]:
    """Time-to-error points of the ground truth of ``scene`` against ``reference``.

    The Mitsuba scene is built once for the whole curve (its build time is each point's
    ``scene_build_s``, kept apart from the render time), warmed by one 1 spp render, and every
    point is rendered now with it, without the ground-truth cache (a cached render's time may come
    from another run, on a busier or quieter machine): its ``time_s`` is this run's render time,
    with its ``timed_at`` (UTC). The images are the cache's for the same seeds (deterministic).
    Parameters
    ----------
    scene : the scene (its ground-truth integrator).
    reference : the ground truth compared with (its noise removed from the error).
    ref_spp : the reference's spp; the curve doubles from 1 spp up to ``fraction`` of it.
    fraction : see ``ref_spp``.
    mode : ``direct`` or ``full``.
    progress : progress bars.
    seed0 : the first point's seed (then seed0 + i).

    Returns
    -------
    list of dict per point: ``spp``, ``time_s``, ``error`` (RMSE, the reference's noise removed),
    ``error_raw``, ``error_se``, ``at_floor``, ``predicted_error``, ``seed``, ``timed_at``,
    ``scene_build_s``, ``passes``, ``reference_noise``.
    """
    from furprt.groundtruth import render
    from furprt.groundtruth import scene as gscene
    integrator = scene.groundtruth.integrator
    top = max(1, int(ref_spp * fraction))
    spps = [2 ** i for i in range(0, 30) if 2 ** i <= top]
    tb = time.perf_counter()
    mscene, _ = gscene.build_mitsuba_scene(scene, mode, 1, integrator=integrator)
    build_s = time.perf_counter() - tb
    render.render_moments(scene, mode, 1, seed0 - 1, integrator=integrator, mscene=mscene)     # warm the kernels
    out = []
    for i, spp in enumerate(spps):
        stamp = _utc()
        gt = render.render_moments(scene, mode, spp, seed0 + i, integrator=integrator, progress=progress,
                                   mscene=mscene)
        pt = M.Image(gt.mean, None, None, gt.coverage)     # its own noise counts as error
        mv = M.compute(pt, reference, ["rmse"])["rmse"]
        m = M.object_mask(pt, reference)
        out.append({"spp": spp, "time_s": float(gt.time_s), "error": mv.best,
                    "error_raw": mv.value, "error_se": mv.se, "at_floor": bool(mv.at_floor),
                    # at 1 spp a pixel's variance cannot be estimated from its one sample
                    "predicted_error": float(np.sqrt(np.mean(gt.variance[m]))) if spp > 1 else None,
                    "seed": seed0 + i, "timed_at": stamp, "scene_build_s": build_s,
                    "passes": len(gt.stats.get("pass_times_s", [])),
                    "reference_noise": float(np.sqrt(np.mean(reference.variance[m])))})
    return out


def fit_time_model(curve: list[dict]) -> dict:
    """The path tracer's time per image as t = t0 + k spp, fitted on the curve's points.

    Weighted least squares on relative residuals (weights 1 / t), so the few-spp points, which fix t0,
    count as much as the many-spp ones, which fix k. ``t0`` is the fixed cost of an image with the scene
    built (kernel tracing and launch, passes); ``k`` the cost of one sample per pixel.

    Parameters
    ----------
    curve : list of dict
        The path tracer's measured points, each with ``spp`` and ``time_s``.

    Returns
    -------
    dict: ``t0``, ``k``, their standard errors ``t0_se``, ``k_se`` (from the residuals; NaN with two
    points), ``points``.

    Examples
    --------
    >>> fit = fit_time_model([{"spp": s, "time_s": 0.5 + 0.01 * s} for s in (1, 2, 4, 8)])
    >>> round(fit["t0"], 6), round(fit["k"], 6)
    (0.5, 0.01)
    """
    pts = [(float(p["spp"]), float(p["time_s"])) for p in curve if p.get("time_s", 0) > 0]
    if len(pts) < 2:
        t = pts[0][1] if pts else float("nan")
        return {"t0": 0.0, "k": t / pts[0][0] if pts else float("nan"), "t0_se": float("nan"),
                "k_se": float("nan"), "points": len(pts)}
    s = np.array([p[0] for p in pts])
    t = np.array([p[1] for p in pts])
    w = 1.0 / t
    X = np.stack([np.ones_like(s), s], 1) * w[:, None]
    y = t * w
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    se = [float("nan")] * 2
    if len(pts) > 2:
        r = y - X @ coef
        s2 = float(r @ r) / (len(pts) - 2)
        cov = s2 * np.linalg.inv(X.T @ X)
        se = [float(math.sqrt(max(cov[0, 0], 0))), float(math.sqrt(max(cov[1, 1], 0)))]
    return {"t0": float(coef[0]), "k": float(coef[1]), "t0_se": se[0], "k_se": se[1], "points": len(pts)}


def _fit_a(curve):
    """a of MSE = a / spp over the curve's points (log-space mean), with the log-space standard error."""
    pts = [(p["spp"], p["error"]) for p in curve if p["error"] > 0 and not p.get("at_floor")]
    if not pts:
        return float("nan"), float("nan")
    loga = np.log([e * e * s for s, e in pts])
    se = float(np.std(loga, ddof=1)) / math.sqrt(len(loga)) if len(loga) > 1 else float("nan")
    return float(np.exp(np.mean(loga))), se


def _fit_c(curve):
    """c of MSE = c / t (t the curve's render times; kept for the chart's extrapolation line)."""
    pts = [(p["time_s"], p["error"]) for p in curve if p["error"] > 0 and p["time_s"] > 0]
    if not pts:
        return float("nan"), float("nan")
    logc = np.log([e * e * t for t, e in pts])
    sd = float(np.std(logc, ddof=1)) if len(logc) > 1 else float("nan")
    return float(np.exp(np.mean(logc))), sd / math.sqrt(len(logc)) if len(logc) > 1 else float("nan")


def equal_error_time(curve: list[dict], error: float) -> dict:
    """Path-tracer time to reach ``error``.

    The spp that reaches ``error`` is read off the curve's error against spp (log-log interpolation
    inside the measured curve, else the Monte Carlo law MSE = a / spp, a fitted on every point:
    ``extrapolated``); its time is t0 + k spp (:func:`fit_time_model`, the scene built once).

    Parameters
    ----------
    curve : :func:`path_tracer_curve`'s points (spp, time_s, error).
    error : the RMSE to reach.

    Returns
    -------
    dict: ``time_s`` (t0 + k spp), ``marginal_time_s`` (k spp: the samples alone), ``t0``, ``k``,
    ``spp``, ``low``/``high`` (of ``time_s``), ``extrapolated``, ``method``.
    """
    nan = float("nan")
    tm = fit_time_model(curve) if curve else {"t0": nan, "k": nan, "t0_se": nan, "k_se": nan}
    if not (error > 0) or not curve:
        return {"time_s": nan, "marginal_time_s": nan, "low": nan, "high": nan, "spp": nan, "t0": tm["t0"],
                "k": tm["k"], "extrapolated": True, "method": "undefined (error not positive)"}
    pts = sorted((p["spp"], p["error"]) for p in curve if p["error"] > 0 and not p.get("at_floor"))
    a, sloga = _fit_a(curve)
    spp, lo, hi, extrap = None, None, None, True
    method = "extrapolated with MSE = a / spp (a fitted on every point; low/high: 2 standard errors of log a)"
    if len(pts) >= 2:
        ls = np.log([p[0] for p in pts])
        le = np.log([p[1] for p in pts])
        order = np.argsort(le)
        x = math.log(error)
        if le[order][0] <= x <= le[order][-1]:
            spp = float(np.exp(np.interp(x, le[order], ls[order])))
            spread = float(np.std(ls - np.log(a / np.exp(le) ** 2))) if np.isfinite(a) else 0.0
            lo, hi, extrap = spp * math.exp(-spread), spp * math.exp(spread), False
            method = "log-log interpolation of the measured error against spp"
    if spp is None:
        spp = a / (error * error)
        f = math.exp(2 * sloga) if np.isfinite(sloga) else nan
        lo, hi = spp / f, spp * f
    t0, k = max(tm["t0"], 0.0), tm["k"]
    return {"time_s": t0 + k * spp, "marginal_time_s": k * spp, "low": t0 + k * lo, "high": t0 + k * hi,
            "spp": spp, "t0": tm["t0"], "k": k, "t0_se": tm.get("t0_se"), "k_se": tm.get("k_se"),
            "extrapolated": extrap, "method": method + "; time = t0 + k spp (t0 clipped at 0)"}


def speedups(curve: list[dict], error: float, costs: dict) -> dict:
    """Equal-error speedups for each PRT cost in ``costs`` ({'fixed_view': s, 'new_view': s, ...}).

    ``speedup`` divides the path tracer's t0 + k spp (an image with its scene built: like the PRT
    frame, which includes its own per-call cost; for ``first_image`` the scene's build time is added,
    as the method's precompute is); ``speedup_marginal`` divides k spp only.

    Parameters
    ----------
    curve : :func:`path_tracer_curve`'s points.
    error : the PRT's error (RMSE) to reach.
    costs : the PRT's seconds per kind (:func:`prt_costs`).

    Returns
    -------
    dict per kind: ``speedup``, ``speedup_marginal``, their ``low``/``high``, the path tracer's
    time (:func:`equal_error_time`) and the PRT's seconds.
    """
    tt = equal_error_time(curve, error)
    out = {"pt_time": tt}
    build = float(curve[0].get("scene_build_s") or 0.0) if curve else 0.0
    for name, cost in costs.items():
        # a first image: the path tracer's scene build counts, as the method's precompute does
        b = build if name == "first_image" else 0.0
        if cost and cost > 0 and np.isfinite(tt["time_s"]):
            out[name] = {"speedup": (tt["time_s"] + b) / cost, "low": (tt["low"] + b) / cost,
                         "high": (tt["high"] + b) / cost, "pt_time_s": tt["time_s"] + b,
                         "speedup_marginal": tt["marginal_time_s"] / cost,
                         "prt_time_s": cost, "extrapolated": tt["extrapolated"]}
        else:
            out[name] = {"speedup": float("nan"), "low": float("nan"), "high": float("nan"),
                         "speedup_marginal": float("nan"), "prt_time_s": cost, "extrapolated": tt["extrapolated"]}
    return out


def view_errors(img: M.Image, ref: M.Image, groups: int) -> dict:
    """The errors of what the PRT side times, from the mean of ``groups`` views and its variance.

    The relit image is the mean of G independent views; one view's pixel variance is G times that of
    the mean (the estimated ``img.variance``). With the reference's noise removed (as on the path
    tracer's side, whose own noise is its error):

    * ``one_view``: RMSE of a single view, its own noise included: sqrt(mean((x - r)^2 - var_r - var_x
      + G var_x)) -- the error of one relit frame, which is what is timed;
    * ``mean_of_views``: RMSE of the mean of the G views, its remaining noise included
      (sqrt(mean((x - r)^2 - var_r))), the error of G views' time;
    * ``bias``: with all the method's noise removed (the row's noise-corrected RMSE).

    Parameters
    ----------
    img : Image
        The relit image: the mean of ``groups`` views, with the variance of that mean.
    ref : Image
        The reference (ground truth) with its variance.
    groups : int
        G, the views averaged in ``img``.

    Returns
    -------
    dict
        ``one_view``, ``mean_of_views``, ``bias`` (RMSE over the object's pixels).

    Examples
    --------
    >>> import numpy as np
    >>> x = M.Image(np.full((2, 2, 3), 1.1), np.full((2, 2, 3), 0.01))
    >>> r = M.Image(np.ones((2, 2, 3)), np.zeros((2, 2, 3)))
    >>> e = view_errors(x, r, 4)
    >>> round(e["one_view"] ** 2, 6), round(e["mean_of_views"] ** 2, 6), round(e["bias"] ** 2, 6)
    (0.04, 0.01, 0.0)
    """
    m = M.object_mask(img, ref)
    d2 = (img.mean[m] - ref.mean[m]) ** 2 - ref.variance[m]
    vx = img.variance[m]
    G = int(groups)
    one = float(np.mean(d2 - vx + G * vx))
    mean = float(np.mean(d2))
    bias = float(np.mean(d2 - vx))
    return {"one_view": math.sqrt(max(one, 0.0)), "mean_of_views": math.sqrt(max(mean, 0.0)),
            "bias": math.sqrt(max(bias, 0.0)), "groups": G, "pixels": int(m.sum())}


def prt_costs(row: dict) -> dict:
    """The method's costs of a row (seconds): fixed view, new view, first image.

    Parameters
    ----------
    row : a result row or :func:`~furprt.reports.evaluate.relit`'s info (``relight_ms``,
        ``view_march_s``, ``bake_s``, ``precompute_s``).

    Returns
    -------
    dict ``fixed_view`` (one relight frame), ``new_view`` (march + bake + frame), ``first_image``
    (precompute + new view).
    """
    frame = row["relight_ms"] / 1e3
    new_view = row["view_march_s"] + row["bake_s"] + frame
    pre = row.get("precompute_s")
    first = new_view + pre if pre is not None and np.isfinite(pre) else float("nan")
    return {"fixed_view": frame, "new_view": new_view, "first_image": first}


def prt_costs_of_views(row: dict, views: int) -> dict:
    """The costs of ``views`` views (seconds): their frames, their new views, and a first image of them
    (one precompute, shared).

    Parameters
    ----------
    row : as :func:`prt_costs`.
    views : the number of views (the G view groups of a relit image).

    Returns
    -------
    dict with the keys of :func:`prt_costs`.
    """
    one = prt_costs(row)
    pre = row.get("precompute_s")
    first = (pre + views * one["new_view"]) if pre is not None and np.isfinite(pre) else float("nan")
    return {"fixed_view": views * one["fixed_view"], "new_view": views * one["new_view"], "first_image": first}


def _like_with_like(curve, errs: dict | None, row: dict, groups: int) -> dict:
    """Speedups where the PRT error is that of what is timed: one view (headline keys) and the mean of the
    G views (``mean_of_views``: G views timed)."""
    nan = float("nan")
    e1 = errs["one_view"] if errs else nan
    out = speedups(curve, e1, prt_costs(row))
    out.update(prt_error=e1, views_timed=1, views_in_error=1,
               error_of="one view, its own noise included (the reference's noise removed)")
    eg = errs["mean_of_views"] if errs else nan
    mv = speedups(curve, eg, prt_costs_of_views(row, groups))
    mv.update(prt_error=eg, views_timed=groups, views_in_error=groups,
              error_of=f"the mean of {groups} views, its remaining noise included")
    out["mean_of_views"] = mv
    out["prt_error_bias"] = errs["bias"] if errs else nan
    return out


def _row_speed(study, r, curve, ref) -> dict:
    """The equal-error speedups of one row, from its stored image (the error of one view and of the
    mean of its G views)."""
    img = layout.load_image(layout.config_image(study.out, r["key"]))
    G = int(r.get("groups") or study.groups)
    errs = view_errors(img, ref, G) if img is not None and img.mean.shape == ref.mean.shape else None
    s = _like_with_like(curve, errs, r, G)
    s["prt_error_at_floor"] = bool(r.get("direct_rmse_at_floor"))
    s["prt_error_certified"] = certified_rmse(r)
    s["prt_timed_at"] = r.get("timed_at")
    if errs is None:
        s["note"] = "the row's image is missing from the study folder: no error of one view"
    return s


def _same_run(state, cfg, head, mine, curve, ref, head_speed) -> dict:
    """The headline configuration's costs measured again, now (precompute, view and frame all afresh),
    and its speedups against this run's curve."""
    max_bands = int(head.get("precompute_bands") or max(int(r["sh_bands"]) for r in mine))
    stamp = _utc()
    state.settings.views.clear()
    img, info = relit(state, cfg, max_bands)
    costs = prt_costs(info)
    study_costs = prt_costs(head)
    G = int(info["groups"])
    same = _like_with_like(curve, view_errors(img, ref, G), info, G)
    same.update(key=head["key"], prt_error_at_floor=head_speed["prt_error_at_floor"], prt_timed_at=stamp,
                prt_time_drift={k: (study_costs[k] / costs[k] if costs[k] and np.isfinite(costs[k]) else float("nan"))
                                for k in costs},
                note="path tracer and PRT timed in this run, one after the other; prt_time_drift = the study "
                     "row's time / this run's; the error is this run's image's")
    return same


def speed_study(study, cfg, rows, *, fraction: float = 0.25, progress: bool = False) -> dict:
    """The curve of ``cfg``'s scene and the equal-error speedups of every row of that scene.

    The PRT error is the error of what is timed: one relit view, its own pixel noise included
    (:func:`view_errors`, from the row's stored image: the mean of its G views and their variance),
    against one view's time; ``mean_of_views`` gives the mean of the G views against G views' time.
    The path tracer's time is t0 + k spp (:func:`fit_time_model`, the scene built once per curve;
    ``time_model`` holds t0, k and the build time apart).

    ``same_run``: the speedups of ``cfg`` (the headline configuration) with its PRT costs
    measured again right after the curve, so that both sides come from this run.

    Parameters
    ----------
    study : the :class:`~furprt.reports.study.Study` whose rows these are (its folder, its
        ``state(cfg)``: the scene state through :mod:`furprt.reports.evaluate`).
    cfg : the headline configuration (:func:`furprt.reports.picks.budget_row`).
    rows : the study's ok rows; those of ``cfg``'s scene and alpha get speedups.
    fraction : the path tracer's curve goes up to this fraction of the reference's spp.
    progress : progress bars.

    Returns
    -------
    dict: the path tracer's ``curve`` and ``time_model``, the speedups of each row (``rows``, by
    key), ``same_run`` (None when ``cfg`` has no ok row) and notes.
    """
    state = study.state(cfg)
    ref, ref_spp = state.gt_images["direct"], state.gt["direct"].spp
    curve = path_tracer_curve(state.scene, ref, ref_spp, fraction=fraction, progress=progress)
    curve_end = _utc()
    (c, slog), (a, sloga), tm = _fit_c(curve), _fit_a(curve), fit_time_model(curve)
    head_key = cfg.key(*study.context(cfg))
    mine = [r for r in rows if r.get("scene") == cfg.scene and r.get("alpha") == cfg.alpha and r.get("status") == "ok"]
    per_row = {r["key"]: _row_speed(study, r, curve, ref) for r in mine}
    head = next((r for r in mine if r["key"] == head_key), None)
    same = None if head is None else _same_run(state, cfg, head, mine, curve, ref, per_row[head_key])
    same_note = None if same is not None else (f"the headline configuration ({head_key}) has no ok row in this "
                                               "study: nothing re-timed")
    return {"config": cfg.as_dict(), "commit": git_commit(), "machine": machine()["cpu"], "same_run_note": same_note,
            "reference_spp": ref_spp, "curve_top_spp": curve[-1]["spp"] if curve else None,
            "fraction": fraction, "curve": curve, "mse_time_constant": c, "mse_time_constant_log_se": slog,
            "time_model": dict(tm, scene_build_s=curve[0]["scene_build_s"] if curve else None,
                               mse_spp_constant=a, mse_spp_constant_log_se=sloga,
                               note="path tracer time per image t = t0 + k spp, the Mitsuba scene built once per "
                                    "curve (its build time apart); MSE = a / spp"),
            "curve_timed": [curve[0]["timed_at"], curve_end] if curve else None,
            "rows": per_row, "same_run": same,
            "note": ("PRT error = the error of what is timed: one relit view, its own pixel noise included, the "
                     "reference's noise removed (mean_of_views: the mean of the G views against G views' time). "
                     "Path tracer error = its RMSE with only the reference's noise removed; its time = t0 + k spp "
                     "with the scene built once (speedup: t0 + k spp, like the PRT frame's own per-call cost; "
                     "speedup_marginal: k spp only; a first image adds the scene's build, as the PRT side adds its "
                     "precompute). The path tracer is timed in this run; the rows' PRT times are those of the run "
                     "that measured each row (prt_timed_at); same_run re-times the headline configuration next to "
                     "the curve.")}
