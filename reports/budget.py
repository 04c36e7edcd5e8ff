"""The error budget: the squared error of a configuration attributed to each approximation.

Quantity: the noise-corrected mean squared error over the object's pixels,
v = mean over pixels and channels of ((x - r)^2 - var_x - var_r), against the ``direct``
ground truth (both images' noise removed, so v estimates the squared bias).

The approximations of the method, each switched off for real:

==================== ======================================= =========================================
approximation        on (the configuration)                   off
==================== ======================================= =========================================
SH truncation        ``sh_bands``                             the largest order used (``reduced``: not
                                                              removed, bands beyond it remain)
transfer sampling    ``samples`` directions                   removed: extrapolated to S -> inf in 1/S
                                                              from S/2 and S (v = 2 v_S - v_S/2)
layer subset         the subset's layers                      all K layers computed
polynomial order     the layer polynomial                     no polynomial (the computed layers, linear
                                                              between subset layers)
planar tau           planar (locally flat shells)             traced through the real fur mesh
vertex interpolation transfer interpolated from vertices       transfer at each shading point
==================== ======================================= =========================================

For the n applicable approximations the error v(A) is measured for every set A of them
switched on (2^n configurations, at a small image size), and the total v(all) - v(none) is
attributed by Shapley values, phi_i = sum over A not containing i of
|A|! (n - |A| - 1)! / n! (v(A + i) - v(A)), which add up to it exactly. Beside each: the
one-at-a-time difference v(all) - v(all - i) and the interaction (their difference). v(none),
the error with every approximation off, is the residual (a reduced approximation's remainder
and the convergence error, which should be at the noise floor). Standard errors come from a
bootstrap over pixels. The relit image's variance is estimated from 2 view groups of 1 jittered
sample per pixel (its mean over pixels, all the correction needs, is unbiased with any number of
groups and samples). The missing interreflection (``full`` against ``direct`` ground truth)
is a separate line: it is not an approximation of the method but of the comparison.
"""
from __future__ import annotations

import itertools
import math
import time

import numpy as np

from . import metrics as M

__all__ = ["APPROXIMATIONS", "error_budget", "shapley"]

APPROXIMATIONS = ("SH truncation", "transfer sampling", "layer subset", "polynomial order", "planar tau",
                  "vertex interpolation")
_BOOT = 200


def shapley(v: dict, names: list[str]) -> dict:
    """Shapley values of the value function ``v`` ({frozenset of names on: value})."""
    n = len(names)
    out = {}
    for i in names:
        others = [x for x in names if x != i]
        phi = 0.0
        for k in range(n):
            w = math.factorial(k) * math.factorial(n - k - 1) / math.factorial(n)
            for A in itertools.combinations(others, k):
                A = frozenset(A)
                phi += w * (v[A | {i}] - v[A])
        out[i] = phi
    return out


def _applicable(cfg) -> list[str]:
    out = ["SH truncation", "transfer sampling"]
    if cfg.subset != "all":
        out.append("layer subset")
    if cfg.poly_order >= 0:
        out.append("polynomial order")
    if cfg.tau == "planar":
        out.append("planar tau")
    if cfg.transfer_at == "vertices":
        out.append("vertex interpolation")
    return out


def _config_for(cfg, on: frozenset, off_bands: int, samples: int, pixel_samples: int):
    c = cfg.with_(pixel_samples=pixel_samples)
    if "SH truncation" not in on:
        c = c.with_(sh_bands=off_bands)
    c = c.with_(samples=samples)
    if "layer subset" not in on:
        c = c.with_(subset="all")
    if "polynomial order" not in on:
        c = c.with_(poly_order=-1)
    if "planar tau" not in on and cfg.tau == "planar":
        c = c.with_(tau="traced")
    if "vertex interpolation" not in on:
        c = c.with_(transfer_at="points")
    return c


def _pixel_errors(img: M.Image, ref: M.Image, mask) -> np.ndarray:
    """Per object pixel: sum over channels of (x - r)^2 - var_x - var_r, / 3."""
    d2 = (img.mean - ref.mean) ** 2 - img.variance - ref.variance
    return d2[mask].mean(-1)


def error_budget(study, cfg, *, resolution=None, progress: bool = False, max_bands: int | None = None,
                 groups: int = 2, pixel_samples: int = 1, seed: int = 0) -> dict:
    """The Shapley error budget of ``cfg`` (see the module docstring); a JSON-able dict."""
    from furprt.model.sh import MAX_BANDS
    from .study import Study, SceneState, evaluate_config
    t0 = time.perf_counter()
    base = study.base_scene(cfg.scene)
    W, H = base.camera.resolution
    res = list(resolution) if resolution else [min(W, 48), min(H, 48)]
    bst = Study([cfg.scene], out=study.out / "budget-work", gt_spp=study.gt_spp, resolution=res, groups=groups,
                modes=("direct", "full"), overrides=study.overrides, progress=False, frames=1)
    state = SceneState(bst, cfg)
    if cfg.samples < 2:
        from furprt.errors import ParameterError
        raise ParameterError(f"error budget of {cfg.samples} sample: the 1/S extrapolation needs at least 2")
    sweep_bands = max([cfg.sh_bands] + list(study.axes.get("sh_bands") or []))
    off_bands = int(max_bands or min(MAX_BANDS, max(sweep_bands, cfg.sh_bands + 2)))
    names = _applicable(cfg)
    ref = state.gt_images["direct"]
    values, errs, cache = {}, {}, {}
    combos = [frozenset(c) for k in range(len(names) + 1) for c in itertools.combinations(names, k)]
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=len(combos), desc="error budget", unit="cfg", leave=False)
    mask = None

    def measure(c):
        nonlocal mask
        k = c.key()
        if k not in cache:
            row, img = evaluate_config(state, c, max(off_bands, c.sh_bands), ("direct",), metric_names=["rmse"])
            if mask is None:
                mask = M.object_mask(img, ref)
            cache[k] = (_pixel_errors(img, ref, mask), row)
        return cache[k]

    detail = []
    for A in combos:
        S = cfg.samples
        if "transfer sampling" in A:
            e, row = measure(_config_for(cfg, A, off_bands, pixel_samples=pixel_samples, samples=S))
            how = f"{S} samples"
        else:
            # E[v(S)] = B + c / S: B = 2 v(S) - v(S/2)
            e_half, _ = measure(_config_for(cfg, A, off_bands, pixel_samples=pixel_samples, samples=max(1, S // 2)))
            e_full, row = measure(_config_for(cfg, A, off_bands, pixel_samples=pixel_samples, samples=S))
            e = 2 * e_full - e_half
            how = f"extrapolated in 1/S from {max(1, S // 2)} and {S} samples"
        errs[A] = e
        values[A] = float(np.mean(e))
        detail.append({"on": sorted(A), "mse": values[A], "rmse": math.sqrt(max(values[A], 0.0)), "sampling": how,
                       "config": _config_for(cfg, A, off_bands, pixel_samples=pixel_samples, samples=S).as_dict()})
        if bar:
            bar.update(1)
    if bar:
        bar.close()
    full = frozenset(names)
    none = frozenset()
    phi = shapley(values, names)
    # bootstrap over pixels: standard errors of every derived quantity
    rng = np.random.default_rng(seed)
    npx = len(errs[full])
    boot_phi = {i: [] for i in names}
    boot_tot, boot_res = [], []
    for _ in range(_BOOT):
        idx = rng.integers(0, npx, npx)
        vb = {A: float(np.mean(e[idx])) for A, e in errs.items()}
        ph = shapley(vb, names)
        for i in names:
            boot_phi[i].append(ph[i])
        boot_tot.append(vb[full])
        boot_res.append(vb[none])
    se = {i: float(np.std(boot_phi[i], ddof=1)) for i in names}
    rows = []
    for i in APPROXIMATIONS:
        if i not in names:
            rows.append({"approximation": i, "status": "not applicable", "shapley": 0.0, "shapley_se": 0.0,
                         "one_at_a_time": 0.0, "interaction": 0.0,
                         "why": _why_not(i, cfg)})
            continue
        oat = values[full] - values[full - {i}]
        status = "reduced" if i == "SH truncation" else "removed"
        off = {"SH truncation": f"{off_bands} bands (reduced, not removed)",
               "transfer sampling": f"S -> infinity (extrapolated in 1/S from {max(1, cfg.samples // 2)} and "
                                    f"{cfg.samples})",
               "layer subset": "all layers", "polynomial order": "no polynomial",
               "planar tau": "traced tau", "vertex interpolation": "transfer per shading point"}[i]
        rows.append({"approximation": i, "status": status, "off": off, "shapley": phi[i], "shapley_se": se[i],
                     "at_floor": bool(abs(phi[i]) < M.DETECT_SIGMAS * se[i]),
                     "one_at_a_time": oat, "interaction": phi[i] - oat})
    total = values[full]
    residual = values[none]
    inter = _interreflection(state, cfg, mask)
    return {"quantity": "noise-corrected MSE over object pixels against the direct ground truth (linear radiance)",
            "config": cfg.as_dict(), "resolution": res, "object_pixels": int(npx), "gt_spp": state.gt["direct"].spp,
            "approximations": rows, "total_mse": total, "total_mse_se": float(np.std(boot_tot, ddof=1)),
            "total_rmse": math.sqrt(max(total, 0.0)), "residual_mse": residual,
            "residual_mse_se": float(np.std(boot_res, ddof=1)),
            "residual_note": "every approximation off: the reduced SH remainder plus convergence error",
            "sum_check": float(sum(phi.values()) + residual - total), "evaluations": len(cache),
            "combinations": detail, "interreflection": inter, "time_s": time.perf_counter() - t0}


def _why_not(i, cfg) -> str:
    return {"layer subset": "the configuration computes all layers", "polynomial order": "no polynomial",
            "planar tau": f"tau is {cfg.tau}", "vertex interpolation": "transfer is already per point"}.get(i, "")


def _interreflection(state, cfg, mask) -> dict:
    """The missing interreflection: the full (multiple scattering) ground truth against the direct one."""
    if "full" not in state.gt_images:
        return {}
    f, d = state.gt_images["full"], state.gt_images["direct"]
    e = _pixel_errors(f, d, mask)
    mv = M.compute(f, d, ["rmse"], mask=mask)["rmse"]
    return {"mse": float(np.mean(e)), "rmse": mv.best, "display": mv.display(),
            "mean_full_over_direct": float(f.mean[mask].mean() / max(d.mean[mask].mean(), 1e-30)),
            "note": "multiple scattering of the same shell model (full) minus single scattering (direct); the method "
                    "models single scattering only"}
