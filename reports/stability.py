"""Stability study: sweeps where the method is known to fail, each case marked for its failure.

Cases (each a small study in its own sub-folder, resumable like any study):

* ``alpha``: alpha from 0 to near-opaque;
* ``sh_ringing``: SH bands up to 10 under the ``sunsky`` sun, without and with windowing;
* ``poly_overfit``: polynomial order up to the subset size minus one, and a subset of low
  layers only (extrapolation above the highest fitted layer);
* ``few_samples``: 1 to 16 direction samples;
* ``grazing``: a camera a few degrees above the horizon;
* ``thin_parts``: the bunny's ears close up (bunny scenes only);
* ``tau_curved``: planar against traced tau.

Failure modes: ``error`` (noise-corrected RMSE over the object's pixels against the direct
ground truth above ``ERROR_BOUND`` times the reference's mean radiance over the same pixels;
at the noise floor its upper limit is compared), ``nan_inf``, ``negative`` (a pixel with negative radiance),
``ill_conditioned`` (fit condition number above ``COND_BOUND``).

The cases are measured at one transfer seed (``seed_replicates=1``): their failures are gross
(NaN, negative radiance, an error of a fifth of the radiance, ill-conditioning), which the
transfer's sampling does not decide, and replicates would triple the cases' cost; their rows
say "transfer seed not sampled".
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from furprt.io import atomic_write_json
from furprt.model.params import PAPER_SUBSET, TAUS
from furprt.model.spec import load_scene

from .results import certified_rmse
from .study import Study, move_aside


__all__ = ["CASES", "run_stability", "failure_flags", "ERROR_BOUND", "COND_BOUND"]

ERROR_BOUND = 0.20      # RMSE relative to the object's mean radiance
COND_BOUND = 1e3


def CASES(scene_name: str, scene) -> dict:
    """The stability cases of a scene: one sweep parameter pushed to its limits per case (grazing
    views, thin or dense fur, extreme alpha, high orders ...), each at the paper's subset.

    Parameters
    ----------
    scene_name : the scene as the study names it.
    scene : the loaded scene (its camera places the grazing view).

    Returns
    -------
    dict ``{case: {"param": the swept study argument, its values, "overrides": scene overrides}}``.
    """
    paper = PAPER_SUBSET
    cam = scene.camera
    o = np.asarray(cam.origin, float); t = np.asarray(cam.target, float)
    dist = float(np.linalg.norm(o - t))
    el = np.radians(4.0)
    grazing = (t + dist * np.array([0.0, np.sin(el), np.cos(el)])).tolist()
    cases = {
        "alpha": dict(param="alpha", alphas=[0, 5, 20, 80, 300, 1000], subsets=[paper], poly_orders=[3]),
        "sh_ringing": dict(param="sh_bands", sh_bands=[2, 4, 6, 8, 10], windows=["none", "hanning", "lanczos"],
                           subsets=[paper], poly_orders=[3],
                           overrides={"lighting.kind": "sunsky", "lighting.scale": 0.05}),
        "poly_overfit": dict(param="poly_order", poly_orders=[0, 1, 2, 3, 4, 5], subsets=[paper, "1,4,7,10"]),
        "few_samples": dict(param="samples", samples=[1, 2, 4, 16], subsets=[paper], poly_orders=[3]),
        "grazing": dict(param="poly_order", poly_orders=[1, 3], subsets=[paper],
                        overrides={"camera.origin": grazing}),
        "tau_curved": dict(param="tau", taus=sorted(TAUS), subsets=[paper], poly_orders=[3]),
    }
    if "bunny" in scene_name:
        cases["thin_parts"] = dict(param="tau", taus=sorted(TAUS), subsets=[paper], poly_orders=[3],
                                   overrides={"camera.target": [-0.15, 0.75, 0.0], "camera.origin": [-0.15, 0.9, 1.6],
                                              "camera.fov": 25.0})
    return cases


def failure_flags(row: dict) -> list[str]:
    """What is wrong with a result row: ``invalid``, ``nan_inf``, ``negative`` pixels,
    ``ill_conditioned`` fit (condition > :data:`COND_BOUND`), ``error`` (certified RMSE above
    :data:`ERROR_BOUND` of the object's mean radiance).

    Parameters
    ----------
    row : a result row.

    Returns
    -------
    list of flag names (empty: the row is sound).

    Examples
    --------
    >>> failure_flags({"status": "invalid: too few layers"}), failure_flags({"status": "ok", "negative_pixels": 2})
    (['invalid'], ['negative'])
    """
    if not str(row.get("status", "")).startswith("ok"):
        return ["invalid"]
    flags = []
    if row.get("nonfinite_pixels", 0) > 0:
        flags.append("nan_inf")
    if row.get("negative_pixels", 0) > 0:
        flags.append("negative")
    c = row.get("condition")
    if c is not None and isinstance(c, float) and np.isfinite(c) and c > COND_BOUND:
        flags.append("ill_conditioned")
    ref = row.get("direct_ref_mean")
    e = certified_rmse(row)
    if ref and e is not None and e > ERROR_BOUND * ref:
        flags.append("error")
    return flags


def run_stability(scene_name: str, out, *, gt_spp=None, resolution=None, overrides=None,
                  progress=True, only=None, new: bool = False, extend: bool = False) -> dict:
    """The stability cases of ``scene_name``, one study folder per case under ``out``.

    Parameters
    ----------
    scene_name : the scene (built-in name or TOML path).
    out : the stability folder (``out/<case>/`` per case, ``out/stability.json``).
    gt_spp, resolution, overrides, progress : as for :class:`~furprt.reports.study.Study`.
    only : the cases to run (default: all).
    new : move ``out`` aside first, whole, to ``OUT.replaced-STAMP``
        (:func:`furprt.reports.study.move_aside`), and start afresh.
    extend : passed to each case's Study; without ``new``, a case folder measured with other
        row settings is refused (a ParameterError naming them).

    Returns
    -------
    dict: the scene, the bounds and per case its parameter and rows (each with ``failures``).
    """
    base = load_scene(scene_name, overrides or {})
    out = Path(out)
    if new:
        move_aside(out)
    summary = {"scene": scene_name, "error_bound_relative": ERROR_BOUND, "condition_bound": COND_BOUND, "cases": {}}
    for name, spec in CASES(scene_name, base).items():
        if only and name not in only:
            continue
        spec = dict(spec)
        param = spec.pop("param")
        ov = dict(overrides or {}); ov.update(spec.pop("overrides", {}))
        st = Study([scene_name], out=out / name, gt_spp=gt_spp, resolution=resolution, modes=("direct",),
                   overrides=ov, progress=progress, frames=1, extend=extend, seed_replicates=1, **spec)
        rows = st.run()
        for r in rows:
            r["failures"] = failure_flags(r)
        summary["cases"][name] = {"param": param, "rows": rows}
    atomic_write_json(out / "stability.json", summary)
    return summary
