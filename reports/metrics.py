"""Image error metrics as a registry with a dispatcher, each aware of the reference's noise.

``compute(test, ref_mean, ref_var, names=None)`` returns, per metric, the ``value``, the
``noise_floor`` (what the metric reads when the test image is another independent sample of the
reference, i.e. the reference's own Monte Carlo noise alone) and, where the metric allows, a
``corrected`` value with the noise's expected contribution removed.

Conventions: images are linear RGB (H, W, 3), float. Metrics are over all pixels.

* ``rmse``: sqrt(mean (x - r)^2); corrected: sqrt(max(MSE - mean(var), 0)) since
  E[(x - r)^2] = (x - mu)^2 + var for an unbiased reference r of mean mu.
* ``relmse``: mean (x - r)^2 / (r^2 + 1e-2 m^2), m the reference mean (a relative MSE with a
  floor, as in the path-tracing literature); corrected likewise.
* ``psnr``: 20 log10(peak / RMSE), peak = the reference's 99.9th percentile; corrected from the
  corrected RMSE.
* ``ssim``: scikit-image SSIM on linear images, ``data_range`` = the same peak (never a default).
* ``flip``: NVIDIA FLIP, HDR mode (``flip-evaluator``), mean of the error map.
* ``delta_e_2000``: colour-science CIE 2000 on CIELAB from linear sRGB (D65 white), after a
  common exposure mapping the reference's 99th-percentile luminance to Y = 1; mean over pixels.
* ``z_pass``: fraction of pixels whose |x - r| / sqrt(var_r + var_x) < 3 (both variances of the
  pixel mean); 0.9973 is what pure noise reads.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["METRICS", "compute", "metric", "Z_THRESHOLD", "HIGHER_IS_BETTER"]

Z_THRESHOLD = 3.0
_NOISE_DRAWS = 2


def _peak(ref):
    p = float(np.percentile(ref, 99.9))
    return p if p > 0 else 1.0


def rmse(x, r, **_):
    return float(np.sqrt(np.mean((x - r) ** 2)))


def _rel_den(r):
    m = float(np.mean(r))
    return r * r + 1e-2 * m * m + 1e-30


def relmse(x, r, **_):
    return float(np.mean((x - r) ** 2 / _rel_den(r)))


def psnr(x, r, **_):
    e = rmse(x, r)
    return float(20 * math.log10(_peak(r) / e)) if e > 0 else float("inf")


def ssim(x, r, **_):
    from skimage.metrics import structural_similarity
    H, W = r.shape[:2]
    win = min(7, H if H % 2 else H - 1, W if W % 2 else W - 1)
    if win < 3:
        return float("nan")
    return float(structural_similarity(r.astype(np.float64), x.astype(np.float64), channel_axis=-1,
                                       data_range=_peak(r), win_size=win))


def flip(x, r, **_):
    import flip_evaluator
    err, mean, _ = flip_evaluator.evaluate(np.maximum(r, 0).astype(np.float32), np.maximum(x, 0).astype(np.float32),
                                           "HDR", applyMagma=False)
    return float(mean)


def flip_map(x, r):
    import flip_evaluator
    err, _, _ = flip_evaluator.evaluate(np.maximum(r, 0).astype(np.float32), np.maximum(x, 0).astype(np.float32),
                                        "HDR", applyMagma=False)
    return np.asarray(err)


def _lab(img, scale):
    import colour
    xyz = colour.RGB_to_XYZ(np.maximum(img, 0) * scale, "sRGB", apply_cctf_decoding=False)
    return colour.XYZ_to_Lab(xyz, colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"])


def delta_e_2000(x, r, **_):
    import colour
    Y = 0.2126 * r[..., 0] + 0.7152 * r[..., 1] + 0.0722 * r[..., 2]
    p = float(np.percentile(Y, 99))
    scale = 1.0 / p if p > 0 else 1.0
    return float(np.mean(colour.delta_E(_lab(r, scale), _lab(x, scale), method="CIE 2000")))


def z_pass(x, r, *, ref_var, test_var=None, **_):
    v = ref_var + (0 if test_var is None else test_var)
    z = np.abs(x - r) / np.sqrt(np.maximum(v, 1e-30))
    z = np.where((v <= 0) & (x == r), 0.0, z)
    return float(np.mean(z < Z_THRESHOLD))


METRICS = {"rmse": rmse, "relmse": relmse, "psnr": psnr, "ssim": ssim, "flip": flip,
           "delta_e_2000": delta_e_2000, "z_pass": z_pass}
#: Metrics for which a larger value is better (bounds are lower bounds).
HIGHER_IS_BETTER = {"psnr", "ssim", "z_pass"}


def metric(name: str):
    """The metric function of ``name``; an unknown name lists the valid ones."""
    if name not in METRICS:
        from furprt.errors import ParameterError
        raise ParameterError(f"unknown metric {name!r}; valid metrics: {', '.join(METRICS)}")
    return METRICS[name]


def _check(test, ref, var):
    test, ref = np.asarray(test, np.float64), np.asarray(ref, np.float64)
    if test.shape != ref.shape:
        from furprt.errors import ParameterError
        raise ParameterError(f"image shapes differ: test {test.shape}, reference {ref.shape}")
    if var is not None and np.shape(var) != ref.shape:
        from furprt.errors import ParameterError
        raise ParameterError(f"variance shape {np.shape(var)} differs from the reference's {ref.shape}")
    for n, a in (("test", test), ("reference", ref)):
        if not np.all(np.isfinite(a)):
            from furprt.errors import InputError
            raise InputError(f"{n} image has {int(np.sum(~np.isfinite(a)))} non-finite values")
    return test, ref, (np.zeros_like(ref) if var is None else np.asarray(var, np.float64))


def compute(test, ref_mean, ref_var=None, names=None, *, test_var=None, seed: int = 0) -> dict:
    """Every metric (or ``names``) of ``test`` against the reference, with its noise floor."""
    x, r, v = _check(test, ref_mean, ref_var)
    names = list(METRICS) if names is None else list(names)
    for n in names:
        metric(n)
    rng = np.random.default_rng(seed)
    noisy = [r + rng.normal(size=r.shape) * np.sqrt(v) for _ in range(_NOISE_DRAWS)]
    out = {}
    mse_noise = float(np.mean(v))
    for n in names:
        f = METRICS[n]
        val = f(x, r, ref_var=v, test_var=test_var)
        if n == "z_pass":
            floor = math.erf(Z_THRESHOLD / math.sqrt(2))
        else:
            floor = float(np.mean([f(y, r, ref_var=v) for y in noisy]))
        res = {"value": val, "noise_floor": floor}
        if n == "rmse":
            res["corrected"] = math.sqrt(max(val ** 2 - mse_noise, 0.0))
        elif n == "relmse":
            res["corrected"] = max(val - float(np.mean(v / _rel_den(r))), 0.0)
        elif n == "psnr":
            c = math.sqrt(max(rmse(x, r) ** 2 - mse_noise, 0.0))
            res["corrected"] = float(20 * math.log10(_peak(r) / c)) if c > 0 else float("inf")
        out[n] = res
    return out
