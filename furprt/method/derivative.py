"""The method's derivative image by Dr.Jit forward-mode AD, with its variance over view groups.

The relit image of the method (:class:`furprt.method.relight.View`, baked and relit) is a
differentiable Dr.Jit program of ``fur.alpha`` (in the transfer's exp(-alpha tau) and in the
compositing weights), the colours (skin, fur basis) and the SH lighting. One forward-mode pass
per view group gives the tangent image d(image)/d(param); the groups are independent
stratified views (:class:`furprt.method.estimate.ViewSet`), so the derivative's variance
is estimated from the G group derivatives (G - 1 degrees of freedom), as the image's is.

Vertex transfer (the method) is computed once on the fur grid with its alpha tangent, the
layer subset reconstructed by the same linear map as the precompute (polynomial fit or linear
interpolation: both are linear in the layers, so the map is applied to value and tangent);
per-point transfer ('points', subset 'all' and no polynomial: every approximation off) is
differentiated at each record.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..jit import dr, mi
from ..model.differentiable import DiffParam, fur_basis_weights, parse_param
from ..model.spec import format_subset

__all__ = ["derivative", "MethodDerivative", "method_settings", "layer_map", "vertex_transfer_tangent"]

_KEYS = ("subset", "poly_order", "sh_bands", "samples", "tau", "transfer_at", "window", "pixel_samples", "seed")


@dataclass
class MethodDerivative:
    """A derivative image of the method and its noise.

    ``mean`` (H, W, 3): d(relit image)/d(param), the mean of the groups; ``variance`` (H, W, 3):
    the variance of that mean (G - 1 degrees of freedom); ``image`` / ``image_variance``: the relit
    image itself; ``coverage`` (H, W); ``meta``: the parameter, settings, groups, seed;
    ``covariance`` (H, W, 3, 3): the channel covariance of the mean (the channels of one group
    are correlated: a sum over channels needs it).

    Parameters
    ----------
    param : str
        The parameter's name (:func:`furprt.model.differentiable.parse_param`).
    mean, variance : np.ndarray
        (H, W, 3) derivative image and the variance of that mean.
    image, image_variance : np.ndarray
        (H, W, 3) the relit image and its variance.
    coverage : np.ndarray
        (H, W) the method's coverage.
    meta : dict
        The parameter, the method's settings, the groups and the seed.
    covariance : np.ndarray, optional
        (H, W, 3, 3) channel covariance of ``mean``.
    """
    param: str
    mean: np.ndarray
    variance: np.ndarray
    image: np.ndarray
    image_variance: np.ndarray
    coverage: np.ndarray
    meta: dict = field(default_factory=dict)
    covariance: np.ndarray | None = None


def method_settings(scene, config=None) -> dict:
    """The method's settings: the scene's ``[prt]`` values, overridden by ``config``.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
    config : mapping or object, optional
        Keys or attributes among subset, poly_order, sh_bands, samples, tau, transfer_at, window,
        pixel_samples, seed (e.g. a :class:`furprt.reports.config.Config`); others are ignored.

    Returns
    -------
    dict

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> method_settings(load_scene("plane-121"), {"sh_bands": 2})["sh_bands"]
    2
    """
    p = dict(scene.data["prt"])
    out = {k: p[k] for k in _KEYS}
    for k in _KEYS:
        v = config.get(k) if isinstance(config, dict) else getattr(config, k, None)
        if v is not None:
            out[k] = v
    if isinstance(out["subset"], (list, tuple)):
        out["subset"] = format_subset(out["subset"])
    out["subset"] = "all" if out["subset"] in (None, "all") else str(out["subset"])
    return out


def layer_map(layers, K: int, poly_order: int) -> np.ndarray:
    """The (K, L) linear map from a subset's layer transfer to every layer's (the precompute's
    reconstruction: Legendre fit of order ``poly_order``, or linear interpolation when < 0).

    Parameters
    ----------
    layers : tuple of int
        The 1-based layers of the subset.
    K : int
    poly_order : int

    Returns
    -------
    numpy.ndarray

    Examples
    --------
    >>> layer_map((1, 3), 3, -1).tolist()
    [[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]]
    """
    from .compress import fit_layers, interpolate_layers, is_polynomial
    eye = np.eye(len(layers))
    if is_polynomial(poly_order):
        return fit_layers(eye[:, :, None], layers, K, poly_order).evaluate()[:, :, 0].astype(np.float64)
    return interpolate_layers(eye[:, :, None], layers, K)[:, :, 0].astype(np.float64)


def vertex_transfer_tangent(g, st, alpha: float, alpha_factor: float = 1.0):
    """The vertex transfer of all K layers and its alpha tangent (forward mode).

    Alpha is an opaque Dr.Jit variable, so the transfer's kernels compile once for every alpha
    (a calibration calls this at each iterate).

    Parameters
    ----------
    g : FurGeometry
    st : dict
        The method's settings (``subset``, ``poly_order``, ``sh_bands``, ``samples``, ``tau``, ``seed``).
    alpha : float
        The attenuation coefficient.
    alpha_factor : float
        Scales alpha inside the transfer only (1: the true derivative; another value is the tests'
        negative control).

    Returns
    -------
    tuple of numpy.ndarray
        (value, tangent), each (n, K*V): the layer subset reconstructed by :func:`layer_map`.
    """
    from .compress import subset_layers, take_layers
    from .transfer import transfer_points
    layers = subset_layers(st["subset"], g.K)
    V = g.base.n_vertices
    R = layer_map(layers, g.K, int(st["poly_order"]))               # (K, L)
    sk = np.tile(g.base.V, (len(layers), 1)); nn = np.tile(g.base.N, (len(layers), 1))
    hh = np.repeat(take_layers(g.heights, layers, g.K), V)
    a = dr.opaque(mi.Float, alpha)
    dr.enable_grad(a)
    # the negative control of the tests: alpha scaled inside the transfer only (alpha_factor != 1)
    M = transfer_points(g, mi.Point3f(sk.T.astype(np.float32)), mi.Float(hh.astype(np.float32)),
                        mi.Vector3f(nn.T.astype(np.float32)), bands=int(st["sh_bands"]), samples=int(st["samples"]),
                        tau=st["tau"], alpha=a * alpha_factor, seed=int(st["seed"]))
    dr.set_grad(a, 1.0)
    dr.forward_to(*M)
    val = np.stack([np.asarray(m, np.float64).reshape(len(layers), V) for m in M])      # (n, L, V)
    tan = np.stack([np.asarray(dr.grad(m), np.float64).reshape(len(layers), V) for m in M])
    full = lambda x: np.einsum("kl,nlv->nkv", R, x).reshape(len(M), g.K * V)
    return full(val), full(tan)


def _light_and_colours(bk, light: np.ndarray, scale: float, p: DiffParam, scene, t):
    """The relight inputs: 3n lighting floats and the colours, with tangent variable ``t`` in
    the place ``p`` names."""
    n = light.shape[0]
    lt = []
    for i in range(n):
        for c in range(3):
            v = mi.Float(float(light[i, c]))
            if p.kind == "scale":
                v = v * (t / scale)            # lighting = L0 * t / scale at t = scale
            elif p.kind == "sh" and i == p.index:
                v = v + t
            lt.append(v)
    cols = None
    if p.kind == "albedo":
        name, _ = fur_basis_weights(scene, p)
        keys = ["skin"] if p.key == "materials.skin_albedo" else \
            [k for k in bk.colours if k != "skin"] if name == "layers" else [name]
        cols = {k: [mi.Float(float(x)) + t for x in bk.colours[k]] for k in keys}
    return lt, cols


def derivative(scene, param, config=None, *, groups: int = 4, pixel_samples: int | None = None, resolution=None,
               seed: int = 0, progress: bool = False, alpha_factor: float = 1.0) -> MethodDerivative:
    """The derivative image of the method's relit image with respect to ``param``.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
    param : str
        ``fur.alpha``, ``materials.skin_albedo``, ``materials.fur_albedo``,
        ``materials.fur_albedo_tip``, ``lighting.scale`` or ``lighting.sh[i]``
        (:mod:`furprt.model.differentiable`).
    config : mapping or Config, optional
        The method's settings (see :func:`method_settings`); default the scene's ``[prt]``.
    groups : int
        Independent view groups (>= 2: the variance has G - 1 degrees of freedom).
    pixel_samples : int, optional
        Sub-pixel samples per group (default the settings' ``pixel_samples``).
    resolution : (int, int), optional
    seed : int
        Seed of the views (group i: seed * 1000 + i).
    progress : bool
        A progress bar over the groups.
    alpha_factor : float
        Test hook: alpha inside the transfer is ``alpha_factor * alpha`` (1 = the method); a
        deliberately wrong derivative for the negative controls.

    Returns
    -------
    MethodDerivative

    Raises
    ------
    ParameterError
        ``param`` is not differentiable, not in the scene, or the method does not depend on it
        (an SH coefficient beyond its bands); the scene has no fur; a per-point transfer with a
        layer subset or polynomial (not differentiated).

    Examples
    --------
    >>> import furprt
    >>> s = furprt.load_scene("plane-121", {"camera.resolution": [8, 8]})
    >>> d = furprt.derivative(s, "fur.alpha", {"sh_bands": 2, "samples": 16})   # doctest: +SKIP
    >>> d.mean.shape                                                            # doctest: +SKIP
    (8, 8, 3)
    """
    p = parse_param(scene, param)
    st = method_settings(scene, config)
    _check(scene, p, st, groups)
    return _run(scene, p, st, groups=groups, pixel_samples=pixel_samples, resolution=resolution, seed=seed,
                progress=progress, alpha_factor=alpha_factor)


def _check(scene, p: DiffParam, st: dict, groups: int) -> None:
    """The ParameterErrors of :func:`derivative` that need no computation."""
    n = int(st["sh_bands"]) ** 2
    if p.kind == "sh" and p.index >= n:
        raise ParameterError(f"parameter {p.key!r}: the method does not depend on it (it uses {n} SH coefficients, "
                             f"sh_bands = {st['sh_bands']}: indices 0..{n - 1})")
    if groups < 2:
        raise ParameterError(f"groups = {groups}: expected >= 2 (the derivative's variance needs two groups)")
    if st["transfer_at"] == "points" and (st["subset"] != "all" or int(st["poly_order"]) >= 0):
        raise ParameterError(f"transfer_at 'points' with subset {st['subset']!r} and poly_order {st['poly_order']}: "
                             f"the per-point derivative is computed with every layer and no polynomial "
                             f"(subset 'all', poly_order -1)")


def _run(scene, p: DiffParam, st: dict, *, groups, pixel_samples, resolution, seed, progress, alpha_factor):
    """The body of :func:`derivative`: views, transfer, one forward pass per group."""
    from ..model.geometry import build_geometry
    from ..model.lighting import Lighting
    from .estimate import ViewSet
    g = build_geometry(scene)
    if g.K < 2 or not len(g.T):
        raise ParameterError(f"scene {scene.name!r} has no fur mesh: nothing to differentiate the fur image by")
    points = st["transfer_at"] == "points"
    alpha = float(scene.fur.alpha)
    views = ViewSet(scene, g, groups=groups, pixel_samples=int(pixel_samples or st["pixel_samples"]),
                    resolution=resolution, seed=seed)
    light = Lighting.from_scene(scene).sh(int(st["sh_bands"]), st["window"])
    vt = None if points else vertex_transfer_tangent(g, st, alpha, alpha_factor)
    x0 = {"alpha": alpha, "scale": float(scene.lighting.scale), "sh": 0.0, "albedo": 0.0}[p.kind]
    vals, tans = [], []
    it = views.views
    if progress:
        from tqdm.auto import tqdm
        it = tqdm(it, desc=f"method derivative {p.key}", unit="group", leave=False)
    for view in it:
        img, tan = _group(view, g, st, p, scene, light=light, vt=vt, alpha=alpha, x0=x0, alpha_factor=alpha_factor)
        vals.append(img); tans.append(tan)
    G = len(vals)
    V, T = np.stack(vals), np.stack(tans)
    meta = {"param": p.key, "settings": st, "groups": G, "pixel_samples": views.S, "seed": seed,
            "alpha": alpha, "alpha_factor": alpha_factor, "quantity": f"d(relit image)/d({p.key}), mean of groups"}
    Tc = T - T.mean(0)
    cov = np.einsum("ghwi,ghwj->hwij", Tc, Tc) / ((G - 1) * G)
    return MethodDerivative(p.key, T.mean(0), T.var(0, ddof=1) / G, V.mean(0), V.var(0, ddof=1) / G,
                            views.coverage, meta, cov)


def _group(view, g, st, p, scene, *, light, vt, alpha, x0, alpha_factor):
    """(image, derivative) of one view group, both (H, W, 3) numpy."""
    t = mi.Float(x0)
    dr.enable_grad(t)
    a = t if p.kind == "alpha" else mi.Float(alpha)
    if vt is None:
        from .transfer import transfer_points
        r = view.records               # the transfer at each record, as View.bake's 'points' mode computes it
        f32 = lambda x: x.astype(np.float32).T
        M = transfer_points(g, mi.Point3f(f32(r.skin)), mi.Float(r.height.astype(np.float32)),
                            mi.Vector3f(f32(r.normal)), bands=int(st["sh_bands"]), samples=int(st["samples"]),
                            tau=st["tau"], alpha=a * alpha_factor, seed=int(st["seed"]), origin=mi.Point3f(f32(r.point)))
        bk = view.bake(record_transfer=M, alpha=a)
    else:
        val, tan = vt
        # first order in alpha around its value: exact value and tangent of the vertex transfer
        da = (a - dr.detach(a)) if p.kind == "alpha" else mi.Float(0.0)
        layers = [mi.Float(val[i].astype(np.float32)) + da * mi.Float(tan[i].astype(np.float32))
                  for i in range(val.shape[0])]
        bk = view.bake(layers_dr=layers, alpha=a)
    lt, cols = _light_and_colours(bk, light, float(scene.lighting.scale), p, scene, t)
    img = bk.relight_dr(lt, cols)
    dr.set_grad(t, 1.0)
    dr.forward_to(img)
    return np.asarray(img, np.float64), np.asarray(dr.grad(img), np.float64)
