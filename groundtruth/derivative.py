"""Ground-truth derivative images of the ``direct`` (or ``full``) image, with per-pixel variance.

The ``furprt`` integrator (``furpath.py``) picks where a segment scatters with a probability
built from the crossings' transmittances (select-*: c_k; analog: 1 - T), and weights the pick
by the contribution over that probability. Its probabilities are detached from Dr.Jit's AD
graph: the choice is drawn with a probability that does not depend on the parameter (its value
at the parameter's current value), and only the weights (T, 1 - T, the albedo, the light) are
differentiated. The estimator g(X, theta) / p(X, theta_0) is unbiased for the image at every
theta near theta_0, so its derivative is unbiased for the image's derivative: the pass/scatter
decision itself is never differentiated. The crossing transmittance is the model's
(:func:`furprt.model.optics.crossing_transmittance`), the one the method's transfer uses.

Two estimators of the same derivative (``estimator``):

* ``'ad'``: Mitsuba/Dr.Jit forward-mode AD through the integrator's ``sample`` (camera rays and
  sampler as ``mi.render`` makes them with a box filter; one tangent per sample).
* ``'crn'``: central differences (x + h, x - h) with common random numbers (same sampler seed):
  unbiased for the difference quotient, O(h^2) from the derivative; its discrete choices
  change with x (they are drawn with the probabilities at x +- h), which costs variance.

``lighting.scale``: the image is linear in it, so the derivative is the image over the scale
(sample by sample). ``lighting.sh[i]``: the image is linear in the lighting, so the derivative
is the image under the lighting Y_i (1, 1, 1): rendered as the difference of two positive
band-limited maps (c Y_0 + Y_i and c Y_0) with common random numbers.
"""
from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from furprt.errors import ParameterError
from furprt.jit import dr, mi
from furprt.model.differentiable import check_step, fur_basis_weights, parse_param

from .bsdf import FurBSDF
from .render import pass_sizes
from .scene import MODES, build_mitsuba_scene, check_choice

__all__ = ["GTDerivative", "gt_derivative", "ESTIMATORS"]

ESTIMATORS = ("ad", "crn")
#: Lat-long size of the maps of an SH coefficient's derivative (exact to ~1e-3 for <= 4 bands).
SH_MAP = (64, 128)


@dataclass
class GTDerivative:
    """``mean`` (H, W, 3): the derivative image; ``variance``: the variance of its pixel mean
    (ddof 1, over ``spp`` samples); ``image`` / ``image_variance``: the image (None for an SH
    coefficient); ``meta``: parameter, mode, estimator, spp, seed, step, time; ``covariance``
    (H, W, 3, 3): the channel covariance of the derivative's pixel mean (the channels of one
    sample share its path, so they are strongly correlated: a sum over channels needs it).

    Parameters
    ----------
    param : str
        The parameter's name.
    mean, variance : np.ndarray
        (H, W, 3).
    image, image_variance : np.ndarray or None
        (H, W, 3), None for an SH coefficient.
    meta : dict
    covariance : np.ndarray, optional
        (H, W, 3, 3).
    """
    param: str
    mean: np.ndarray
    variance: np.ndarray
    image: np.ndarray | None
    image_variance: np.ndarray | None
    meta: dict = field(default_factory=dict)
    covariance: np.ndarray | None = None


class _Acc:
    """Per-pixel sums of samples (lanes pixel-major, ``spp`` per pixel) over passes."""

    def __init__(self):
        self.s1 = self.s2 = self.sxy = 0.0
        self.n = 0

    def add(self, x: np.ndarray, H: int, W: int, spp: int):
        x = x.reshape(H, W, spp, 3).astype(np.float64)
        self.s1 = self.s1 + x.sum(2)
        self.s2 = self.s2 + (x * x).sum(2)
        self.sxy = self.sxy + np.einsum("hwsi,hwsj->hwij", x, x)
        self.n += spp

    def result(self):
        m = self.s1 / self.n
        return m, np.maximum(self.s2 / self.n - m * m, 0.0) / max(self.n - 1, 1)

    def covariance(self):
        """(H, W, 3, 3) channel covariance of the pixel means (ddof 1)."""
        m = self.s1 / self.n
        return (self.sxy / self.n - m[..., :, None] * m[..., None, :]) / max(self.n - 1, 1)


def _rays(ms, W: int, H: int, spp: int, seed: int):
    """A sampler and the camera rays of W*H*spp samples (box filter, as ``mi.render``)."""
    sensor = ms.sensors()[0]
    n = W * H * spp
    sampler = sensor.sampler().clone()
    sampler.seed(seed, n)
    pix = dr.arange(mi.UInt32, n) // spp
    pos = mi.Vector2f(mi.Float(pix % W), mi.Float(pix // W)) + sampler.next_2d()
    ray, _ = sensor.sample_ray(0.0, 0.5, pos / mi.Vector2f(W, H), mi.Point2f(0.5, 0.5))
    return sampler, ray


def _rgb(L) -> np.ndarray:
    return np.stack([np.asarray(L.x), np.asarray(L.y), np.asarray(L.z)], 1)


class _Setter:
    """Puts a value (or a tangent variable) of the parameter into the Mitsuba scene."""

    def __init__(self, scene, ms, p):
        self.p, self.ms = p, ms
        self.bsdf = next(s.bsdf() for s in ms.shapes() if isinstance(s.bsdf(), FurBSDF))
        self.params = mi.traverse(ms)
        self.skin_key = next(k for k in self.params.keys() if k.startswith("skin") and k.endswith("reflectance.value"))
        self.skin0 = mi.Color3f(self.params[self.skin_key])
        self.alb0 = mi.Color3f(self.bsdf.albedo)
        self.alpha0 = self.bsdf.alpha_dr
        _, w = fur_basis_weights(scene, p) if p.kind == "albedo" else (None, None)
        self.w = None if w is None else mi.Color3f(np.repeat(w[None].astype(np.float32), 3, 0))

    def set(self, t):
        """``t``: alpha itself ('alpha'), or the offset of the albedo ('albedo')."""
        if self.p.kind == "alpha":
            self.bsdf.alpha_dr = t
        elif self.p.key == "materials.skin_albedo":
            self.params[self.skin_key] = self.skin0 + t
            self.params.update()
        else:
            self.bsdf.albedo = self.alb0 + t * self.w

    def reset(self):
        self.bsdf.alpha_dr, self.bsdf.albedo = self.alpha0, self.alb0
        self.params[self.skin_key] = self.skin0
        self.params.update()


def _pass(ms, setter, x0, est, h, *, W, H, spp, seed):
    """(image samples, derivative samples) of one pass, (n, 3) numpy each."""
    integ = ms.integrator().nested
    if est == "ad":
        sampler, ray = _rays(ms, W, H, spp, seed)
        t = mi.Float(x0)
        dr.enable_grad(t)
        setter.set(t)
        L, _, _ = integ.sample(ms, sampler, ray, None, True)
        dr.set_grad(t, 1.0)
        dr.forward_to(L)
        out = _rgb(L), _rgb(dr.grad(L))
    else:
        vals = []
        for x in (x0 + h, x0 - h, x0):
            sampler, ray = _rays(ms, W, H, spp, seed)
            setter.set(dr.opaque(mi.Float, x))
            vals.append(_rgb(integ.sample(ms, sampler, ray, None, True)[0]))
        out = vals[2], (vals[0] - vals[1]) / (2 * h)
    setter.reset()
    return out


def gt_derivative(scene, param, *, mode: str = "direct", spp: int = 64, seed: int = 0, estimator: str = "ad",
                  step: float | None = None, resolution=None, progress: bool = False) -> GTDerivative:
    """The ground truth's derivative image of ``mode`` by ``param``, with its variance.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
    param : str
        As :func:`furprt.model.differentiable.parse_param`.
    mode : {'direct', 'full'}
    spp : int
        Samples per pixel (split into ``groundtruth.passes`` passes; pass i has seed seed*7919+i).
    seed : int
    estimator : {'ad', 'crn'}
        Forward-mode AD, or central differences with common random numbers ('alpha' and
        'albedo' parameters; the others are exact linear identities either way).
    step : float, optional
        'crn': the step h (default 2 % of alpha, 0.02 for an albedo); must be finite and > 0.
    resolution : (int, int), optional
    progress : bool

    Returns
    -------
    GTDerivative

    Raises
    ------
    ParameterError
        Bad parameter, mode, estimator, spp or step; a scene without fur.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> s = load_scene("plane-121", {"camera.resolution": [8, 8]})
    >>> d = gt_derivative(s, "fur.alpha", spp=16)       # doctest: +SKIP
    >>> d.mean.shape                                     # doctest: +SKIP
    (8, 8, 3)
    """
    import time
    p = parse_param(scene, param)
    check_choice("mode", mode, MODES)
    check_choice("estimator", estimator, ESTIMATORS)
    if isinstance(spp, bool) or not isinstance(spp, (int, np.integer)) or spp < 2:
        raise ParameterError(f"spp = {spp!r}: expected an integer of at least 2 (a variance needs two samples)")
    h = None
    if step is not None or estimator == "crn":
        h = check_step(step if step is not None else (0.02 * float(scene.fur.alpha) if p.kind == "alpha" else 0.02), p)
    W, H = (int(v) for v in (resolution or scene.camera.resolution))
    t0 = time.perf_counter()
    if p.kind == "sh":
        d = _sh(scene, p, mode, spp, seed, W, H)
    else:
        d = _render(scene, p, mode, spp, seed, estimator, h, W=W, H=H, progress=progress)
    d.meta.update(param=p.key, mode=mode, spp=int(spp), seed=int(seed), step=h, resolution=[W, H],
                  estimator=estimator if p.kind in ("alpha", "albedo") else "linear",
                  time_s=round(time.perf_counter() - t0, 3), alpha=float(scene.fur.alpha),
                  quantity=f"d({mode} image)/d({p.key}), pixel mean (box filter)")
    return d


def _render(scene, p, mode, spp, seed, est, h, *, W, H, progress) -> GTDerivative:
    ms, _ = build_mitsuba_scene(scene, mode, 1, resolution=(W, H))
    if ms.integrator().nested.__class__.__name__ != "FurPathIntegrator" or \
            not any(isinstance(s.bsdf(), FurBSDF) for s in ms.shapes()):
        raise ParameterError(f"scene {scene.name!r} has no fur mesh: nothing to differentiate the fur image by")
    setter = _Setter(scene, ms, p)
    x0 = float(scene.fur.alpha) if p.kind == "alpha" else 0.0
    img, der = _Acc(), _Acc()
    per = pass_sizes(scene, spp)
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=spp, desc=f"ground-truth derivative {p.key} [{mode}]", unit="spp", leave=False)
    for i, n in enumerate(per):
        if p.kind == "scale":
            sampler, ray = _rays(ms, W, H, n, seed * 7919 + i)
            L = _rgb(ms.integrator().nested.sample(ms, sampler, ray, None, True)[0])
            v, dv = L, L / float(scene.lighting.scale)
        else:
            v, dv = _pass(ms, setter, x0, est, h, W=W, H=H, spp=n, seed=seed * 7919 + i)
        img.add(v, H, W, n); der.add(dv, H, W, n)
        if bar:
            bar.update(n)
    if bar:
        bar.close()
    m, var = der.result()
    im, ivar = img.result()
    return GTDerivative(p.key, m, var, im, ivar, {}, der.covariance())


def _sh(scene, p, mode, spp, seed, W, H) -> GTDerivative:
    """Derivative by SH coefficient i: image(c Y_0 + Y_i) - image(c Y_0), common random numbers."""
    from furprt.model.lighting import latlong_directions, write_bandlimited_envmap
    from furprt.model.sh import sh_eval_np
    bands = int(np.floor(np.sqrt(p.index))) + 1
    e = np.zeros((bands * bands, 3)); e[p.index] = 1.0
    peak = float(np.abs(sh_eval_np(latlong_directions(*SH_MAP)[0], bands)[:, p.index]).max())
    c0 = 2.0 * peak / 0.28209479                                   # c0 Y_0 = twice the largest |Y_i|
    base = np.zeros_like(e); base[0] = c0
    with tempfile.TemporaryDirectory(prefix="furprt-shderiv-") as tmp:
        acc = _Acc()
        imgs = []
        for k, coeffs in enumerate((base + e, base)):
            path = write_bandlimited_envmap(Path(tmp) / f"map{k}.exr", coeffs, *SH_MAP)
            s = scene.with_overrides({"lighting.kind": "envmap", "lighting.path": str(path), "lighting.scale": 1.0,
                                      "lighting.rotation": 0.0, "lighting.tilt": 0.0})
            ms, _ = build_mitsuba_scene(s, mode, 1, resolution=(W, H))
            samples = []
            for i, n in enumerate(pass_sizes(scene, spp)):
                sampler, ray = _rays(ms, W, H, n, seed * 7919 + i)
                samples.append(_rgb(ms.integrator().nested.sample(ms, sampler, ray, None, True)[0]))
            imgs.append(samples)
        for i, n in enumerate(pass_sizes(scene, spp)):
            acc.add(imgs[0][i] - imgs[1][i], H, W, n)
    m, var = acc.result()
    return GTDerivative(p.key, m, var, None, None, {"sh_offset": c0}, acc.covariance())
