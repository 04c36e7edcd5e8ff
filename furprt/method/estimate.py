"""The relit image with its own noise: independent groups of stratified sub-pixel samples.

The relighting renderer samples each pixel with ``pixel_samples`` stratified sub-pixel rays
(:class:`~furprt.method.relight.View`). Its image is a Monte Carlo estimate of the pixel
mean (hair-scale coverage, silhouettes, fins), so it has a variance of its own, which every
comparison with the ground truth must count. A :class:`ViewSet` renders ``groups``
independent stratified views (seeds 0..G-1); the image is their mean, and the variance of
that mean is estimated per pixel from the G group images (G - 1 degrees of freedom), per
channel and for the luminance (channel covariance included).

:func:`record_transfer` computes the transfer at every record (crossing or skin hit) of a
view itself, the approximation-off counterpart of vertex interpolation: at the record's own
height (all layers, no polynomial), or at the heights of a layer subset (same skin point and
normal) reconstructed at the record's height by the same polynomial or linear interpolation
the vertex method uses, so that each approximation can be switched off on its own.
"""
from __future__ import annotations

import time

import numpy as np

from ..imaging import luminance
from ..jit import mi
from .compress import NO_POLYNOMIAL, check_layers, fit_layers, interpolate_at, is_polynomial, take_layers
from .relight import View
from .transfer import alpha_dr, transfer_points

__all__ = ["ViewSet", "BakedSet", "record_transfer", "DEFAULT_GROUPS"]

#: Independent view groups of a relit image (variance with G - 1 degrees of freedom).
DEFAULT_GROUPS = 4


class ViewSet:
    """``groups`` independent stratified views of a scene's camera.

    Parameters
    ----------
    scene : the scene (camera, fur).
    g : its FurGeometry.
    groups : number of independent views (>= 2 for a variance).
    pixel_samples : stratified sub-pixel samples of each view (a square number stratifies);
        default the scene's ``prt.pixel_samples``.
    resolution : (W, H) or None for the scene camera's.
    seed : base seed; view i uses seed * 1000 + i.
    object_rotation : (axis, degrees), optional
        The object rotated rigidly (issue 21 item 4), without recompute: the views are built
        from the camera moved by the inverse rotation (:func:`furprt.model.rotation.object_space_camera`)
        and every relight of the baked set turns its (world) lighting into the object's space
        (:func:`furprt.model.rotation.object_lighting`). The transfer stays the unrotated object's.

    Examples
    --------
    >>> vs = ViewSet(scene, build_geometry(scene), groups=4)               # doctest: +SKIP
    >>> mean, var, var_lum = vs.bake(td.layers(), alpha=25.0).relight_stats(light)  # doctest: +SKIP
    """

    def __init__(self, scene, g, *, groups: int = DEFAULT_GROUPS, pixel_samples: int | None = None, resolution=None,
                 seed: int = 0, object_rotation=None):
        if groups < 1:
            from ..errors import ParameterError
            raise ParameterError(f"groups = {groups}: expected >= 1")
        self.scene, self.g, self.groups = scene, g, int(groups)
        self.R = None
        view_scene = scene
        if object_rotation is not None:
            from ..model.rotation import object_space_camera, rotation_matrix
            self.R = rotation_matrix(*object_rotation)
            view_scene = object_space_camera(scene, self.R)
        self.views = [View(view_scene, g, pixel_samples=pixel_samples, seed=seed * 1000 + i, resolution=resolution)
                      for i in range(self.groups)]
        v0 = self.views[0]
        self.W, self.H, self.S = v0.W, v0.H, v0.S
        times = [v.build_time_s for v in self.views]
        #: seconds to build one view (camera rays and their march through the fur): warm (kernels
        #: compiled by the first view), and the first view's own time (cold when first in the process)
        self.march_s = float(np.median(times[1:] if len(times) > 1 else times))
        self.march_first_s = float(times[0])
        self.coverage = np.mean([_coverage(v) for v in self.views], axis=0)

    def bake(self, layers=None, *, alpha, record_transfer_fn=None, **kw) -> "BakedSet":
        """Bake every view.

        Parameters
        ----------
        layers : np.ndarray, optional
            (K, V, n) vertex transfer.
        alpha : float or mi.Float
            Required: the compositing's (and any per-point transfer's) attenuation coefficient.
        record_transfer_fn : callable, optional
            ``record_transfer_fn(view)`` -> per-record transfer (as ``View.bake``'s
            ``record_transfer``).
        **kw
            Passed to :meth:`View.bake` (e.g. its points mode).

        Returns
        -------
        BakedSet
            One :class:`~furprt.method.relight.Baked` per view group, with the groups' coverage;
            ``relight_stats`` gives the mean image and its variance over the groups.

        Examples
        --------
        >>> mean, var, var_lum = vs.bake(td.layers(), alpha=25.0).relight_stats(light)  # doctest: +SKIP
        """
        bakes = []
        for v in self.views:
            rt = record_transfer_fn(v) if record_transfer_fn is not None else None
            bakes.append(v.bake(layers, alpha=alpha, record_transfer=rt, **kw))
        return BakedSet(bakes, self.coverage, object_rotation=self.R)


class BakedSet:
    """The baked views of a :class:`ViewSet`; relights into (mean, variance) images.

    Parameters
    ----------
    bakes : list of Baked
    coverage : np.ndarray
        (H, W) fraction of sub-pixel rays hitting skin or fur.

    Examples
    --------
    >>> imgs = vs.bake(td.layers(), alpha=25.0).images(light)  # doctest: +SKIP
    """

    def __init__(self, bakes, coverage, object_rotation=None):
        self.bakes = bakes
        self.coverage = coverage
        #: the object's rotation (3x3) or None: world lighting is turned into object space before relighting
        self.R = object_rotation
        #: seconds to bake one view
        self.bake_s = float(np.median([b.bake_time_s for b in bakes]))

    def images(self, light, colours=None) -> np.ndarray:
        """The relit images of the groups.

        Parameters
        ----------
        light : np.ndarray
            (n, 3) SH lighting.
        colours : dict, optional

        Returns
        -------
        np.ndarray
            (G, H, W, 3) float64. ``light`` is the world lighting; with an object rotation it is
            turned into the object's space first.

        Examples
        --------
        >>> baked.images(light).shape[0] == len(baked.bakes)  # doctest: +SKIP
        True
        """
        light = self._object_light(light)
        return np.stack([b.relight(light, colours) for b in self.bakes]).astype(np.float64)

    def _object_light(self, light):
        """``light`` (world) in the object's space (unchanged without a rotation)."""
        if self.R is None:
            return light
        from ..model.rotation import object_lighting
        return object_lighting(light, self.R)

    def relight_stats(self, light, colours=None) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """The groups' mean image and its variance (G - 1 degrees of freedom).

        Parameters
        ----------
        light : np.ndarray
            (n, 3) SH coefficients of the lighting in world space (rotated into the object's here).
        colours : dict, optional
            As :meth:`furprt.method.relight.Baked.relight_dr`, for every group.

        Returns
        -------
        mean : np.ndarray
            (H, W, 3).
        var, var_lum : np.ndarray or None
            The variance of the mean (H, W, 3) and of its luminance (H, W); None for a single
            group.

        Examples
        --------
        >>> mean, var, var_lum = baked.relight_stats(light)  # doctest: +SKIP
        """
        x = self.images(light, colours)
        G = len(x)
        mean = x.mean(0)
        if G < 2:
            return mean, None, None
        var = x.var(0, ddof=1) / G
        var_lum = luminance(x).var(0, ddof=1) / G
        return mean, var, var_lum

    def frame_time(self, light, colours=None, reps: int = 5) -> float:
        """Median seconds of one relit frame of one view (the method's real-time cost).

        Parameters
        ----------
        light : np.ndarray
        colours : dict, optional
        reps : int
            Timed frames (after one untimed).

        Returns
        -------
        float

        Examples
        --------
        >>> baked.frame_time(light) < 1.0  # doctest: +SKIP
        True
        """
        b = self.bakes[0]
        light = self._object_light(light)      # once per lighting change (a 9x9..36x36 matrix product)
        b.relight(light, colours)
        ts = []
        for _ in range(reps):
            t = time.perf_counter()
            b.relight(light, colours)
            ts.append(time.perf_counter() - t)
        return float(np.median(ts))


def _coverage(view) -> np.ndarray:
    """Fraction of a view's sub-pixel rays that hit skin or fur, per pixel (H, W)."""
    lanes = np.unique(view.records.lane)
    hits = np.bincount(lanes // view.S, minlength=view.W * view.H)
    return (hits / view.S).reshape(view.H, view.W)


def _transfer_at(r, g, heights, origins, offset: int, *, bands: int, samples: int, tau: str, seed: int,
                 alpha: float, chunk_lanes: int, cache: dict) -> np.ndarray:
    """(R, bands**2) transfer at the records ``r``'s skin points and normals, at ``heights`` and
    ``origins``; kept in ``cache`` under (offset, bands, samples, tau, seed, alpha)."""
    ck = (offset, bands, samples, tau, seed, alpha)
    if ck in cache:
        return cache[ck]
    N = len(r.lane)
    a = alpha_dr(alpha)
    out = np.zeros((N, bands * bands), np.float32)
    per = max(1, chunk_lanes // int(samples))
    for s in range(0, N, per):
        e = min(N, s + per)
        M = transfer_points(g, mi.Point3f(r.skin[s:e].astype(np.float32).T),
                            mi.Float(heights[s:e].astype(np.float32)),
                            mi.Vector3f(r.normal[s:e].astype(np.float32).T), bands=bands, samples=samples,
                            tau=tau, alpha=a, seed=seed, origin=mi.Point3f(origins[s:e].astype(np.float32).T),
                            index_offset=offset + s)
        for i, m in enumerate(M):
            out[s:e, i] = np.asarray(m)
    cache[ck] = out
    return out


def record_transfer(view, g, *, bands: int, samples: int, tau: str, alpha: float, seed: int = 0,
                    layers=None, poly_order: int = NO_POLYNOMIAL, chunk_lanes: int = 1 << 23,
                    cache: dict | None = None) -> np.ndarray:
    """Transfer at every record of ``view``: (R, bands**2) float32, in ``view.records`` order.

    Parameters
    ----------
    alpha : the attenuation coefficient (required: the geometry and the view carry none).
    layers : the 1-based layers of a subset (a tuple), or None for the record's own height (no layers).
    poly_order : with a subset: the Legendre order fitted over the subset's heights and evaluated
        at the record's height (t = 2 h / (d (K - 1)) - 1, as :mod:`furprt.method.compress`), or
        :data:`~furprt.method.compress.NO_POLYNOMIAL` for linear interpolation between the subset's layers.
    cache : a dict kept by the caller for the same view: the transfer at each height is computed
        once and shared by every subset and polynomial that uses it.

    Returns
    -------
    np.ndarray
        (R, bands**2) float32.

    Examples
    --------
    >>> M = record_transfer(view, g, bands=4, samples=64, tau="traced", alpha=25.0)  # doctest: +SKIP
    """
    r = view.records
    N = len(r.lane)
    alpha = float(alpha)

    cache = {} if cache is None else cache
    kw = dict(bands=bands, samples=samples, tau=tau, seed=seed, alpha=alpha, chunk_lanes=chunk_lanes, cache=cache)
    run = lambda heights, origins, offset: _transfer_at(r, g, heights, origins, offset, **kw)
    h = np.asarray(r.height, np.float64)
    if layers is None or len(layers) == g.K and not is_polynomial(poly_order):
        M = run(h, np.asarray(r.point, np.float64), 0)
    else:
        layers = check_layers(layers, g.K)
        nrm = np.asarray(r.normal, np.float64)
        Ms = []
        for k, hk in zip(layers, take_layers(g.heights, layers, g.K)):
            hk = float(hk)                                    # the sample stream of layer k starts at k N
            Ms.append(run(np.full(N, hk), np.asarray(r.point, np.float64) + (hk - h)[:, None] * nrm, k * N))
        Msub = np.stack(Ms)                                   # (L, N, n)
        u = h / g.d                                           # continuous layer position (0 at the skin)
        if is_polynomial(poly_order):
            M = fit_layers(Msub, layers, g.K, poly_order).evaluate_at(u)
        else:
            M = interpolate_at(Msub, layers, u)
    return M
