"""Image error metrics as a registry with a dispatcher, each aware of both images' noise.

``compute(test, reference, names=None, *, mask=None)`` compares two :class:`Image` (mean,
variance of the pixel mean, variance of its luminance, coverage) over the **object's
pixels** (by default the union of both images' coverage, see :func:`object_mask`; pass
``whole_frame=True`` for the whole frame) and returns, per metric, a :class:`MetricValue`:

* ``value``: the metric as measured;
* ``noise_floor``: what the metric reads when the test image differs from the reference only
  by the two images' Monte Carlo noise (both variances);
* where the metric allows, ``corrected`` (the noise's expected contribution removed) with its
  standard error ``se``, ``significance`` (corrected squared error over its standard error, in
  sigmas) and ``at_floor``: a corrected value below twice its standard error cannot be told
  apart from noise; it is reported as "at the noise floor (< upper)", never clamped to 0.

Conventions: images are linear RGB (H, W, 3); variances are those of the pixel means
(squared standard errors); accumulation in float64.

* ``rmse``: sqrt(mean (x - r)^2) over object pixels and channels. With v = var_x + var_r
  (unbiased estimates), E[(x - r)^2] = (mu_x - mu_r)^2 + v, so MSE_c = MSE - mean(v) is
  unbiased: it is the mean over pixels of e_i = mean_c (d^2 - v) (d = x - r), never clipped
  (a term clipped at 0 is biased upward). Its standard error is the terms' own spread,
  sd(e) / sqrt(n) over the n object pixels (a pixel's channels averaged first: their noise is
  correlated): it includes the noise of the variance estimates (2 v^2 / dof for Gaussian
  noise, more for heavy-tailed samples) without a model. Where the squared bias differs
  between pixels the spread includes that difference too: the standard error of the MSE of
  the object's pixels taken as a sample of its surface, never smaller than the noise's.
* ``relmse``: mean w (x - r)^2 with w = 1 / (s^2 + 1e-2 m^2), m the object mean of s (a
  relative MSE with a floor, as in the path-tracing literature); corrected likewise. The
  weight's image is s = a x + (1 - a) r, a = sum var_r / (sum var_x + sum var_r) over the
  object (the reference where both images are noise-free). A weight of the noisy reference
  alone is large exactly where the reference's noise makes d^2 large (Cov(d, r) = -var_r):
  relMSE_c is biased upward even at zero error (measured: +12 standard errors at 10 %
  relative noise on 1024 pixels). With a in place, Cov(d, s) = a var_x - (1 - a) var_r
  vanishes on average over the object, and since a is pooled over every pixel, s does not
  depend on a pixel's own variance estimate (which e_i subtracts): relMSE_c is unbiased at
  zero error for Gaussian noise (a per-pixel a would tie s to e_i through var-hat). With a
  bias b the expectation is b^2 E[w(s)]: w's own noise enters at second order only.
* ``psnr``: 20 log10(peak / RMSE), peak = the reference's 99.9th percentile over the object;
  corrected from the corrected RMSE ("> X dB" at the noise floor).
* ``ssim``: scikit-image SSIM map of linear images (``data_range`` = the same peak, never a
  default), averaged over object pixels.
* ``flip``: NVIDIA FLIP, HDR mode (``flip-evaluator``), mean of the error map over object
  pixels; its exposure range is computed once from the reference's object pixels (not from
  a frame whose black background would shift it) and recorded in ``info``.
* ``delta_e_2000``: colour-science CIE 2000 on CIELAB from linear sRGB (D65), after a common
  exposure mapping the reference's 99th-percentile object luminance to Y = 1.
* ``z_pass``: fraction of object pixels whose luminance z = (Y_x - Y_r) / sqrt(vY_x + vY_r)
  is below 3 in magnitude. Its noise floor is what noise alone reads: 0.9973 when both
  variances are exact; with estimated variances z is Student-t with the Welch-Satterthwaite
  degrees of freedom of each pixel (e.g. 0.94 for a method variance from 4 groups), and the
  floor is the mean of P(|t| < 3) over the object's pixels. ``info`` has the mean z, its bound
  4 / sqrt(n), the standard error of the pass fraction and the median degrees of freedom.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from furprt.errors import InputError, ParameterError
from furprt.imaging import LUMINANCE, luminance


__all__ = ["Image", "MetricValue", "METRICS", "compute", "metric", "object_mask", "z_map", "flip_map",
           "Z_THRESHOLD", "z_pass_floor", "HIGHER_IS_BETTER", "CORRECTED", "DETECT_SIGMAS"]

Z_THRESHOLD = 3.0
#: A corrected value below DETECT_SIGMAS standard errors is "at the noise floor".
DETECT_SIGMAS = 2.0
_NOISE_DRAWS = 2
_W2 = np.asarray(LUMINANCE) ** 2


@dataclass
class Image:
    """A rendered image and what is known of its noise.

    Parameters
    ----------
    mean : (H, W, 3) linear RGB.
    var : (H, W, 3) variance of the pixel mean per channel, or None (noise-free / unknown).
    var_lum : (H, W) variance of the pixel mean's luminance (channel covariance included), or
        None (then sum_c w_c^2 var_c is used, which ignores the covariance).
    coverage : (H, W) fraction of the pixel's samples that hit the object, or None.
    dof : degrees of freedom of the variance estimate (``groups - 1`` for the method's
        independent view groups, ``spp - 1`` for the ground truth); inf when it is known exactly.
        With few degrees of freedom z is Student-t distributed, and ``z_pass``'s noise floor
        says so.
    """
    mean: np.ndarray
    var: np.ndarray | None = None
    var_lum: np.ndarray | None = None
    coverage: np.ndarray | None = None
    dof: float = math.inf

    def __post_init__(self):
        self.mean = np.asarray(self.mean, np.float64)
        if self.mean.ndim != 3 or self.mean.shape[-1] != 3:
            raise ParameterError(f"image shape {self.mean.shape}: expected (H, W, 3)")
        for name in ("var", "var_lum", "coverage"):
            a = getattr(self, name)
            if a is not None:
                a = np.asarray(a, np.float64)
                want = self.mean.shape if name == "var" else self.mean.shape[:2]
                if a.shape != want:
                    raise ParameterError(f"{name} shape {a.shape} differs from the image's {want}")
                setattr(self, name, a)

    @property
    def variance(self) -> np.ndarray:
        """Per-channel variance of the mean (zeros when not given)."""
        return np.zeros_like(self.mean) if self.var is None else self.var

    @property
    def variance_lum(self) -> np.ndarray:
        """Variance of the mean's luminance (``var_lum``, else ``var`` weighted by the luminance weights squared)."""
        if self.var_lum is not None:
            return self.var_lum
        return (self.variance * _W2).sum(-1)


@dataclass
class MetricValue:
    """One metric of one comparison (see the module docstring for the fields' meaning).

    Parameters
    ----------
    name : the metric (:data:`METRICS`).
    value : the raw value (both images' noise included).
    noise_floor : what noise alone gives (the value of a noise-only difference).
    corrected : the noise-corrected value (for the metrics of :data:`CORRECTED`), else None.
    se : its standard error.
    significance : corrected value / SE (in the squared error's space).
    at_floor : the corrected value cannot be told from zero (below ``DETECT_SIGMAS`` SE).
    upper : at the floor, the upper limit of the value.
    pixels : the pixels measured; region : ``object`` or ``frame``.
    info : the metric's extra numbers (e.g. ``mse_corrected``, ``mse_se``, ``peak``).

    Examples
    --------
    >>> m = MetricValue("rmse", 0.02, 0.01, corrected=0.017, se=0.001)
    >>> m.best, m.display()
    (0.017, '0.017 ± 0.001')
    """
    name: str
    value: float
    noise_floor: float
    corrected: float | None = None
    se: float | None = None
    significance: float | None = None
    at_floor: bool = False
    upper: float | None = None
    pixels: int = 0
    region: str = "object"
    info: dict = field(default_factory=dict)

    @property
    def best(self) -> float:
        """The corrected value where there is one, else the value."""
        return self.value if self.corrected is None else self.corrected

    def display(self) -> str:
        """Human-readable value: "0.0123 ± 0.0004", or "at the noise floor (< 0.002)".

        Returns
        -------
        str
        """
        if self.corrected is None:
            return f"{self.value:.4g} (noise floor {self.noise_floor:.3g})"
        if self.at_floor:
            rel = ">" if self.name in HIGHER_IS_BETTER else "<"
            return f"at the noise floor ({rel} {self.upper:.3g})"
        return f"{self.corrected:.4g} ± {self.se:.2g}" if self.se is not None and math.isfinite(self.se) \
            else f"{self.corrected:.4g}"


# ------------------------------------------------------------------ helpers
def object_mask(*images: Image, threshold: float = 0.0) -> np.ndarray:
    """Object pixels: the union over images of coverage > threshold (an image without coverage
    contributes its non-zero pixels).

    Parameters
    ----------
    *images : :class:`Image` of one size.
    threshold : the coverage above which a pixel is the object's.

    Returns
    -------
    (H, W) bool.

    Examples
    --------
    >>> a = Image(np.zeros((1, 2, 3)), coverage=np.array([[0.0, 0.5]]))
    >>> object_mask(a).tolist()
    [[False, True]]
    """
    m = None
    for im in images:
        part = im.coverage > threshold if im.coverage is not None else np.any(im.mean != 0, axis=-1)
        m = part if m is None else (m | part)
    return m


def _peak(r):
    p = float(np.percentile(r, 99.9)) if r.size else 0.0
    return p if p > 0 else 1.0


def _sq_stats(d2, v, w=None):
    """(mean, corrected mean, standard error of the corrected mean) of weighted squared errors.

    Parameters
    ----------
    d2, v : (n, C) (or (n,)) squared differences and combined variances (test's + reference's)
        of the n object pixels' channels.
    w : same shape, the weights (None: 1).

    Returns
    -------
    (raw, corrected, se): mean of w d^2; mean of the unclipped per-pixel terms
    e_i = mean_c w (d^2 - v); sd(e) / sqrt(n) (ddof 1; inf for a single pixel, whose spread
    is unknown).
    """
    d2 = np.asarray(d2, np.float64)
    v = np.asarray(v, np.float64)
    w = np.ones_like(d2) if w is None else np.asarray(w, np.float64)
    n = len(d2)
    raw = float(np.mean(w * d2))
    e = (w * (d2 - v)).reshape(n, -1).mean(1)            # per pixel, never clipped
    corr = float(np.mean(e))
    se = float(np.std(e, ddof=1)) / math.sqrt(n) if n > 1 else float("inf")
    return raw, corr, se


def _weight_image(x, r, vx, vr):
    """The relMSE weight's image: a x + (1 - a) r with a = sum var_r / (sum var_x + sum var_r)
    over the object (the reference where neither image has a variance)."""
    tx, tr = float(np.sum(vx)), float(np.sum(vr))
    if tx + tr <= 0:
        return r
    a = tr / (tx + tr)
    return a * x + (1 - a) * r


def _rel_weight(s_obj):
    """1 / (s^2 + 1e-2 m^2), m the object mean of the weight's image ``s_obj``."""
    m = float(np.mean(s_obj)) if s_obj.size else 0.0
    return 1.0 / (s_obj * s_obj + 1e-2 * m * m + 1e-30)


def z_map(test: Image, ref: Image) -> np.ndarray:
    """Per-pixel z on luminance: (Y_test - Y_ref) / sqrt(vY_test + vY_ref); where both variances are
    0, z is 0 if the luminances agree and +-inf otherwise (never NaN).

    Parameters
    ----------
    test, ref : :class:`Image` (their luminance variance, :attr:`Image.variance_lum`).

    Returns
    -------
    ndarray (H, W) of z.

    Examples
    --------
    >>> a = Image(np.ones((1, 2, 3)), np.full((1, 2, 3), 0.0))
    >>> b = Image(np.array([[[1.0] * 3, [2.0] * 3]]), np.zeros((1, 2, 3)))
    >>> z_map(b, a).tolist()
    [[0.0, inf]]
    """
    d = luminance(test.mean) - luminance(ref.mean)
    v = test.variance_lum + ref.variance_lum
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(v > 0, d / np.sqrt(np.maximum(v, 0.0)), np.where(d == 0, 0.0, np.sign(d) * np.inf))


def flip_exposure(ref_obj_pixels: np.ndarray) -> dict:
    """FLIP's HDR exposure range computed from the reference's object pixels only.

    Parameters
    ----------
    ref_obj_pixels : (N, 3) linear RGB of the reference's object pixels.

    Returns
    -------
    dict: ``startExposure``, ``stopExposure`` (never below the start), ``numExposures``.

    References
    ----------
    P. Andersson, J. Nilsson, T. Akenine-Moller, M. Oskarsson, K. Astrom, M. D. Fairchild,
    "FLIP: A Difference Evaluator for Alternating Images", Proc. ACM Comput. Graph. Interact.
    Tech. 3(2), 2020; HDR-FLIP: P. Andersson et al., "Visualizing Errors in Rendered High Dynamic
    Range Images", Eurographics short papers 2021.

    Examples
    --------
    >>> e = flip_exposure(np.full((4, 3), 0.5))
    >>> e["startExposure"] <= e["stopExposure"], e["numExposures"] >= 1
    (True, True)
    """
    import flip_evaluator        # lazy: the FLIP evaluator's extension module is only needed for FLIP
    a = np.maximum(np.asarray(ref_obj_pixels, np.float32), 0).reshape(1, -1, 3)
    if a.shape[1] == 0 or not np.any(a > 0):
        a = np.full((1, 4, 3), 1e-3, np.float32)
    _, _, p = flip_evaluator.evaluate(a, a, "HDR", applyMagma=False, computeMeanError=False)
    out = {k: p[k] for k in ("startExposure", "stopExposure", "numExposures")}
    # flip-evaluator aborts the process when start > stop: never hand it such a range
    out["stopExposure"] = max(out["stopExposure"], out["startExposure"])
    return out


def flip_map(x, r, exposure: dict | None = None) -> np.ndarray:
    """HDR-FLIP error map (H, W) of test ``x`` against reference ``r`` (linear RGB).

    Parameters
    ----------
    x, r : (H, W, 3) linear RGB test and reference (negative values clamped to 0).
    exposure : the exposure range (:func:`flip_exposure`; default: FLIP's own from ``r``).

    Returns
    -------
    ndarray (H, W) of per-pixel FLIP errors in [0, 1].

    References
    ----------
    See :func:`flip_exposure` (Andersson et al. 2020, 2021).

    Examples
    --------
    >>> r = np.full((8, 8, 3), 0.5, np.float32)
    >>> float(flip_map(r, r).max())
    0.0
    """
    import flip_evaluator        # lazy: see flip_exposure
    err, _, _ = flip_evaluator.evaluate(np.maximum(r, 0).astype(np.float32), np.maximum(x, 0).astype(np.float32),
                                        "HDR", applyMagma=False, computeMeanError=False,
                                        parameters=dict(exposure or {}))
    err = np.asarray(err)
    return err.reshape(err.shape[0], err.shape[1])


# ------------------------------------------------------------------ metrics
# Each metric: f(ctx) -> MetricValue, where ctx holds the masked arrays.

def _m_rmse(c):
    raw, corr, se = _sq_stats(c["d2"], c["v"])
    return _corrected("rmse", math.sqrt(raw), math.sqrt(float(np.mean(c["v"]))), corr, se, sqrt=True)


def _m_relmse(c):
    w = _rel_weight(_weight_image(c["x"], c["r"], c["vx"], c["vr"]))
    raw, corr, se = _sq_stats(c["d2"], c["v"], w)
    return _corrected("relmse", raw, float(np.mean(w * c["v"])), corr, se, sqrt=False)


def _m_psnr(c):
    raw, corr, se = _sq_stats(c["d2"], c["v"])
    peak = c["peak"]
    db = lambda mse: float(20 * math.log10(peak / math.sqrt(mse))) if mse > 0 else float("inf")
    mv = MetricValue("psnr", db(raw), db(float(np.mean(c["v"]))))
    mv.significance = corr / se if se > 0 else float("inf")
    if corr > DETECT_SIGMAS * se:
        mv.corrected = db(corr)
        mv.se = float(20 / math.log(10) * 0.5 * se / corr)      # d(dB) = -10/ln10 dMSE/MSE
    else:
        mv.at_floor = True
        mv.upper = db(max(corr, 0.0) + DETECT_SIGMAS * se)
        mv.corrected = mv.upper
        mv.se = float("nan")
    mv.info["peak"] = peak
    return mv


def _corrected(name, value, floor, corr, se, *, sqrt):
    mv = MetricValue(name, value, floor)
    mv.significance = corr / se if se > 0 else (float("inf") if corr > 0 else 0.0)
    detected = corr > DETECT_SIGMAS * se
    if sqrt:
        mv.info.update({"mse_corrected": corr, "mse_se": se})
        if detected:
            mv.corrected = math.sqrt(corr)
            mv.se = se / (2 * mv.corrected)
        else:
            mv.at_floor = True
            mv.upper = math.sqrt(max(corr, 0.0) + DETECT_SIGMAS * se)
            mv.corrected = math.sqrt(max(corr, 0.0))
            mv.se = float("nan")
    else:
        mv.corrected, mv.se = corr, se
        if not detected:
            mv.at_floor = True
            mv.upper = max(corr, 0.0) + DETECT_SIGMAS * se
    return mv


def _ssim_mean(x, r, mask, peak):
    from skimage.metrics import structural_similarity
    H, W = r.shape[:2]
    win = min(7, H if H % 2 else H - 1, W if W % 2 else W - 1)
    if win < 3:
        return float("nan")
    _, smap = structural_similarity(r, x, channel_axis=-1, data_range=peak, win_size=win, full=True)
    return float(np.mean(smap.mean(-1)[mask]))


def _m_ssim(c):
    val = _ssim_mean(c["X"], c["R"], c["mask"], c["peak"])
    floor = float(np.mean([_ssim_mean(y, c["R"], c["mask"], c["peak"]) for y in c["noisy"]]))
    return MetricValue("ssim", val, floor)


def _m_flip(c):
    exp = c["flip_exposure"]
    val = float(np.mean(flip_map(c["X"], c["R"], exp)[c["mask"]]))
    floor = float(np.mean([np.mean(flip_map(y, c["R"], exp)[c["mask"]]) for y in c["noisy"]]))
    mv = MetricValue("flip", val, floor)
    mv.info.update({"start_exposure": exp["startExposure"], "stop_exposure": exp["stopExposure"],
                    "num_exposures": exp["numExposures"]})
    return mv


def _lab(img, scale):
    import colour
    xyz = colour.RGB_to_XYZ(np.maximum(img, 0) * scale, "sRGB", apply_cctf_decoding=False)
    return colour.XYZ_to_Lab(xyz, colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"])


def _de(x, r, scale):
    import colour
    return float(np.mean(colour.delta_E(_lab(r, scale), _lab(x, scale), method="CIE 2000")))


def _m_delta_e(c):
    Y = luminance(c["r"])
    p = float(np.percentile(Y, 99)) if Y.size else 0.0
    scale = 1.0 / p if p > 0 else 1.0
    val = _de(c["x"], c["r"], scale)
    floor = float(np.mean([_de(y[c["mask"]], c["r"], scale) for y in c["noisy"]]))
    return MetricValue("delta_e_2000", val, floor)


def z_pass_floor(vx, vr, dof_x=math.inf, dof_r=math.inf, threshold: float = Z_THRESHOLD):
    """Per-pixel probability that noise alone gives |z| < ``threshold``, when z's denominator uses
    the variance estimates ``vx``, ``vr`` (luminance) of ``dof_x``, ``dof_r`` degrees of freedom
    (Welch-Satterthwaite; a pixel with no variance at all counts as 1).

    Parameters
    ----------
    vx, vr : per-pixel luminance variances of the test's and the reference's mean.
    dof_x, dof_r : their degrees of freedom (inf: known exactly).
    threshold : the z bound.

    Returns
    -------
    (p, nu): per pixel P(|t_nu| < threshold) (1 where there is no variance) and the degrees of
    freedom nu = (vx + vr)^2 / (vx^2 / dof_x + vr^2 / dof_r).

    References
    ----------
    B. L. Welch, "The generalization of 'Student's' problem when several different population
    variances are involved", Biometrika 34 (1947) 28-35; F. E. Satterthwaite, "An approximate
    distribution of estimates of variance components", Biometrics Bulletin 2 (1946) 110-114.

    Examples
    --------
    >>> p, nu = z_pass_floor(np.array([1.0]), np.array([1.0]), 3, 3, threshold=3.0)
    >>> float(nu[0]), round(float(p[0]), 4)               # Student t of 6 dof: P(|t| < 3)
    (6.0, 0.976)
    """
    from scipy.stats import t as student_t    # lazy: scipy.stats takes ~0.5 s to import (CLI startup)
    vx, vr = np.asarray(vx, np.float64), np.asarray(vr, np.float64)
    v = vx + vr
    den = np.zeros_like(v)
    for a, d in ((vx, dof_x), (vr, dof_r)):
        if math.isfinite(d):
            den = den + a * a / max(float(d), 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        nu = np.where(den > 0, v * v / den, np.inf)
    p = np.where(np.isfinite(nu), 2.0 * student_t.cdf(threshold, np.where(np.isfinite(nu), nu, 1.0)) - 1.0,
                 math.erf(threshold / math.sqrt(2)))
    return np.where(v > 0, p, 1.0), nu


def _m_z_pass(c):
    z = c["z"]
    n = z.size
    p, nu = c["z_floor"]
    floor = float(np.mean(p)) if n else math.erf(Z_THRESHOLD / math.sqrt(2))
    mv = MetricValue("z_pass", float(np.mean(np.abs(z) < Z_THRESHOLD)) if n else float("nan"), floor)
    mv.info.update({"mean_z": float(np.mean(z)) if n else float("nan"),
                    "mean_z_bound": 4.0 / math.sqrt(n) if n else float("nan"),
                    "z_std": float(np.std(z)) if n else float("nan"),
                    "floor_se": float(np.sqrt(np.sum(p * (1 - p)))) / n if n else float("nan"),
                    "median_dof": float(np.median(nu)) if n else float("nan")})
    return mv


METRICS = {"rmse": _m_rmse, "relmse": _m_relmse, "psnr": _m_psnr, "ssim": _m_ssim, "flip": _m_flip,
           "delta_e_2000": _m_delta_e, "z_pass": _m_z_pass}
#: Metrics for which a larger value is better (bounds are lower bounds).
HIGHER_IS_BETTER = {"psnr", "ssim", "z_pass"}
#: Metrics with a noise-corrected value.
CORRECTED = {"rmse", "relmse", "psnr"}


def metric(name: str):
    """The metric function of ``name``; an unknown name lists the valid ones.

    Parameters
    ----------
    name : a key of :data:`METRICS`.

    Returns
    -------
    the metric's function (of the comparison's context, returning a :class:`MetricValue`).

    Raises
    ------
    ParameterError
        An unknown name (the message lists the valid ones).

    Examples
    --------
    >>> metric("rmse") is METRICS["rmse"]
    True
    """
    if name not in METRICS:
        raise ParameterError(f"unknown metric {name!r}; valid metrics: {', '.join(METRICS)}")
    return METRICS[name]


def _as_image(a) -> Image:
    if isinstance(a, Image):
        return a
    return Image(np.asarray(a, np.float64))


def compute(test, reference, names=None, *, mask=None, whole_frame: bool = False, seed: int = 0,
            flip_exposure_params: dict | None = None) -> dict[str, MetricValue]:
    """Every metric (or ``names``) of ``test`` against ``reference`` over the object's pixels.

    Parameters
    ----------
    test, reference : Image (or (H, W, 3) arrays, taken as noise-free with unknown coverage).
    names : metric names (default: all of ``METRICS``).
    mask : (H, W) bool, the pixels compared; default :func:`object_mask` of both images.
    whole_frame : compare every pixel of the frame (background included) instead.
    seed : seed of the noise draws that estimate the floors of SSIM, FLIP and Delta E.
    flip_exposure_params : FLIP exposure range; default computed from the reference's object pixels.

    Returns
    -------
    dict of name -> MetricValue.
    """
    x, r = _as_image(test), _as_image(reference)
    if x.mean.shape != r.mean.shape:
        raise ParameterError(f"image shapes differ: test {x.mean.shape}, reference {r.mean.shape}")
    for n, a in (("test", x.mean), ("reference", r.mean)):
        if not np.all(np.isfinite(a)):
            raise InputError(f"{n} image has {int(np.sum(~np.isfinite(a)))} non-finite values")
    names = list(METRICS) if names is None else list(names)
    for n in names:
        metric(n)
    if whole_frame:
        m = np.ones(r.mean.shape[:2], bool)
    elif mask is not None:
        m = np.asarray(mask, bool)
        if m.shape != r.mean.shape[:2]:
            raise ParameterError(f"mask shape {m.shape} differs from the image's {r.mean.shape[:2]}")
    else:
        m = object_mask(x, r)
    if not m.any():
        raise ParameterError("no object pixels to compare (empty mask: the object is not in view)")
    v_all = x.variance + r.variance
    ctx = {"X": x.mean, "R": r.mean, "mask": m, "x": x.mean[m], "r": r.mean[m], "v": v_all[m],
           "vx": x.variance[m], "vr": r.variance[m],
           "d2": (x.mean[m] - r.mean[m]) ** 2, "peak": _peak(r.mean[m])}
    if "z_pass" in names:
        ctx["z"] = z_map(x, r)[m]
        p, nu = z_pass_floor(x.variance_lum[m], r.variance_lum[m], x.dof, r.dof)
        ctx["z_floor"] = (p, nu)
    if any(n in names for n in ("ssim", "flip", "delta_e_2000")):
        rng = np.random.default_rng(seed)
        ctx["noisy"] = [r.mean + rng.normal(size=r.mean.shape) * np.sqrt(v_all) for _ in range(_NOISE_DRAWS)]
    if "flip" in names:
        ctx["flip_exposure"] = flip_exposure_params or flip_exposure(r.mean[m])
    out = {}
    for n in names:
        mv = METRICS[n](ctx)
        mv.pixels = int(m.sum())
        mv.region = "frame" if whole_frame else "object"
        out[n] = mv
    return out
