"""The transfer of the paper's eq. 2 with fur attenuation, vectorised in Dr.Jit.

For a point x at height h above skin point s, with base normal n:

    M_i(x) = 1/pi Integral Y_i(w) V(w) max(w.n, 0) exp(-alpha tau(w)) dw

estimated with cosine-weighted directions (pdf = max(w.n, 0) / pi), so that
M_i = 1/S sum_s Y_i(w_s) V(w_s) exp(-alpha tau(w_s)). Directions are a Hammersley set
rotated per point (Cranley-Patterson, from a hash of the point index and the seed):
deterministic, stratified, and decorrelated between points.

* V: a Mitsuba ``ray_test`` against the skin alone.
* tau ``traced``: every crossing of the real fur mesh (shells and fins) between x and the skin
  or infinity, each adding rho d / |cos theta| (``physical``) or rho d (``mask``): the exact
  counterpart of the ground truth's shadow rays (``direct`` mode), found by the one fur marcher
  (:mod:`furprt.method.march`), with no cap on the number of crossings.
* tau ``planar``: locally flat shells: the ray crosses every layer j strictly above the point
  (h_j > h) at the skin point s + (h_j - h) w_t / (w.n) (w_t: the tangential part of w). No ray
  casts; exact on a plane.

All points and directions are one flat Dr.Jit array (point-major), so one kernel serves
every vertex, layer and sample; alpha is an opaque (or differentiable) variable and the
kernels are reused across calls that change it.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..jit import dr, mi
from ..model.hair import density_dr
from ..model.optics import crossing_optical_depth
from ..model.params import TAUS
from ..model.rng import GOLD, mix32_dr, seed_key_dr, unit_float_dr
from ..model.sh import sh_eval_dr
from ..model.spec import coerce_value
from .march import RAY_EPS, fur_hit_attributes, march

__all__ = ["transfer_points", "point_rays", "project_rays", "PointRays", "transfer_points_np", "sample_directions", "alpha_dr", "TAU_MODES", "RAY_EPS", "STATS", "fur_hit_attributes"]

#: Counts of the calls since the caller last reset them: 'visibility_rays' (skin queries),
#: 'crossing_rays' (Embree queries of the fur marcher: envelope and fur mesh), 'walk_steps'
#: (analytic cell steps), 'locate_candidates' (cells tried around a start vertex), 'truncated'
#: (rays stopped by a cap: 0 without one).
STATS = {"visibility_rays": 0, "crossing_rays": 0, "walk_steps": 0, "locate_candidates": 0, "truncated": 0}

TAU_MODES = TAUS          # (furprt.model.params: the one definition)


def alpha_dr(alpha):
    """alpha as a Dr.Jit ``mi.Float``: an ``mi.Float`` passes through (opaque, or with gradients);
    a number becomes an opaque value, so that kernels compile once for every alpha.

    Parameters
    ----------
    alpha : float or mi.Float
        The attenuation coefficient (``scene.fur.alpha``); there is no default: the geometry
        does not carry one.

    Returns
    -------
    mi.Float

    Raises
    ------
    ParameterError
        No alpha (None) or a bool.
    SpecError
        A number the scene schema's ``fur.alpha`` refuses (negative or not finite): the range
        is the schema's, defined once.

    Examples
    --------
    >>> from furprt.method.transfer import alpha_dr
    >>> float(alpha_dr(25)[0])
    25.0
    >>> alpha_dr(-1.0)
    Traceback (most recent call last):
    ...
    furprt.errors.SpecError: alpha: key 'fur.alpha': expected a value >= 0, got -1.0
    """
    if isinstance(alpha, mi.Float):
        return alpha
    if alpha is None or isinstance(alpha, bool):
        from ..errors import ParameterError
        raise ParameterError(f"alpha = {alpha!r}: expected a number >= 0 (the scene's fur.alpha)")
    return dr.opaque(mi.Float, coerce_value("fur", "alpha", float(alpha), source="alpha"))


def sample_directions(pt, s, S: int, seed: int, n):
    """Cosine-weighted direction of sample s of point pt around normal n (world space).

    A Hammersley set of S points rotated per point (Cranley-Patterson, from a hash of the point
    index and the seed), mapped to the hemisphere with pdf max(w.n, 0) / pi.

    Parameters
    ----------
    pt, s : mi.UInt32
        Global point index and sample index (0..S-1) of each lane.
    S : int
        Samples per point.
    seed : int
    n : mi.Vector3f
        Unit normals.

    Returns
    -------
    mi.Vector3f

    References
    ----------
    R. Cranley, T. Patterson, "Randomization of number theoretic methods for multiple
    integration", SIAM J. Numer. Anal. 13(6), 1976; J. M. Hammersley, "Monte Carlo methods for
    solving multivariable problems", Ann. N.Y. Acad. Sci. 86, 1960.

    Examples
    --------
    >>> from furprt.jit import dr, mi
    >>> from furprt.method.transfer import sample_directions
    >>> w = sample_directions(dr.zeros(mi.UInt32, 4), dr.arange(mi.UInt32, 4), 4, 0, mi.Vector3f(0, 0, 1))
    >>> bool(dr.all(w.z > 0))
    True
    """
    h = seed_key_dr(pt, seed)
    r1 = unit_float_dr(h)
    r2 = unit_float_dr(mix32_dr(h + mi.UInt32(GOLD)))
    u1 = (mi.Float(s) + 0.5) * (1.0 / S) + r1
    u1 = u1 - dr.floor(u1)
    u2 = mi.radical_inverse_2(s, mi.UInt32(0)) + r2
    u2 = u2 - dr.floor(u2)
    local = mi.warp.square_to_cosine_hemisphere(mi.Point2f(u1, u2))
    return mi.Frame3f(n).to_world(local)


def first_layer_above(h, d: float, K: int):
    """Index j of the first layer strictly above height ``h``: h_j = j d > h.

    A point exactly on layer k (h = k d, up to float rounding of h and d) starts at k + 1;
    a point between layers k and k + 1 starts at k + 1 too.

    Parameters
    ----------
    h : mi.Float
        Heights above the skin.
    d : float
        The layer spacing.
    K : int
        The number of layers (unused: j may be K, no layer above).

    Returns
    -------
    mi.Int32

    Examples
    --------
    >>> from furprt.jit import mi
    >>> from furprt.method.transfer import first_layer_above
    >>> [int(j) for j in first_layer_above(mi.Float([0.0, 0.1, 0.15]), 0.1, 16)]
    [1, 2, 2]
    """
    q = h / d
    k = dr.round(q)
    on_layer = dr.abs(q - k) <= 1e-4                   # on layer k (float rounding of h = k d)
    return mi.Int32(dr.select(on_layer, k + 1, dr.floor(q) + 1))


def _tau_planar(g, s, h, n, w):
    cosn = dr.maximum(dr.dot(w, n), 1e-4)
    wt = w - dr.dot(w, n) * n
    tau = mi.Float(0.0)
    d = g.d
    # layers strictly above h: j = first_layer_above(h) .. K-1
    j0 = first_layer_above(h, d, g.K)
    for j in range(1, g.K):
        hj = float(g.heights[j])
        act = mi.Int32(j) >= j0
        q = s + ((hj - h) / cosn) * wt
        rho = density_dr(q, mi.Float(hj), g.hair)
        tau += dr.select(act, crossing_optical_depth(rho, d, cosn, g.opacity), 0.0)
    return tau


def _tau_traced(g, o, w, tmax, active, vertex=None, layer=None, max_crossings=None):
    """Sum of crossing optical depths along rays (o, w) up to tmax (the fur marcher, no records)."""
    r = march(g, o, w, tmax, active, vertex=vertex, layer=layer, max_crossings=max_crossings)
    STATS["crossing_rays"] += r.stats["envelope_queries"] + r.stats["fur_queries"]
    for k in ("walk_steps", "locate_candidates", "truncated"):
        STATS[k] += r.stats[k]
    return r.tau


def _sample_rays(g, skin, h, n, S: int, *, seed: int, index_offset: int, origin):
    """(point index, skin point, height, normal, direction, origin) of the N * S rays (point-major)."""
    N = dr.width(h)
    idx = dr.arange(mi.UInt32, N * S)
    pt = idx // S
    s_idx = idx - pt * S
    sp = mi.Point3f(dr.gather(type(skin), skin, pt))
    hp = dr.gather(mi.Float, h, pt)
    npt = mi.Vector3f(dr.gather(type(n), n, pt))
    w = sample_directions(pt + index_offset, s_idx, S, seed, npt)   # directions depend on the global point index
    base = sp + hp * npt if origin is None else mi.Point3f(dr.gather(type(origin), origin, pt))
    return pt, sp, hp, npt, w, base + w * (RAY_EPS * g.d)


def transfer_points(g, skin, h, n, *, bands: int, samples: int, tau: str, alpha, seed: int = 0,
                    max_crossings: int | None = None, origin=None, index_offset: int = 0, vertex=None, layer=None):
    """The transfer vectors M_i of N points (the paper's eq. 2 with fur attenuation).

    Parameters
    ----------
    g : FurGeometry
    skin, h, n : mi.Point3f, mi.Float, mi.Vector3f
        Skin points, heights above them, unit base normals.
    bands : int
        SH bands (bands**2 coefficients).
    samples : int
        Directions per point.
    tau : {'traced', 'planar'}
    alpha : float or mi.Float
        Required: mi.Float (opaque or with gradients) or a number (made opaque).
    seed, index_offset : int
        The direction set's seed; the global index of the first point (directions depend on it).
    max_crossings : int, optional
        A cap on the crossings of one ray (counted in ``STATS['truncated']``); default none.
    origin : mi.Point3f, optional
        The points when they are not exactly skin + h n (points inside a shell triangle lie on
        the interpolated shell, slightly lower).
    vertex, layer : mi.UInt32, optional
        Per point, when every point is the fur-grid vertex (layer, vertex) (precompute): traced
        tau then finds each ray's first cell around that vertex.

    Returns
    -------
    list of mi.Float
        bands**2 arrays of size N.

    References
    ----------
    Yamada, Yamamoto, Dobashi, "Real-time Rendering of Fur with Global Illumination" (Hokkaido
    University), eq. 2 and section 3.1; Sloan, Kautz, Snyder, "Precomputed Radiance Transfer
    for Real-Time Rendering in Dynamic, Low-Frequency Lighting Environments", SIGGRAPH 2002.

    Examples
    --------
    >>> M = transfer_points(g, skin, h, n, bands=4, samples=200, tau="traced", alpha=25.0)  # doctest: +SKIP
    """
    rays = point_rays(g, skin, h, n, samples=samples, tau=tau, seed=seed, max_crossings=max_crossings,
                      origin=origin, index_offset=index_offset, vertex=vertex, layer=layer)
    return project_rays(rays, alpha, bands)


class PointRays(NamedTuple):
    """The rays of :func:`transfer_points` before alpha enters (:func:`point_rays`).

    Parameters
    ----------
    w : mi.Vector3f
        The directions, N * S, point-major.
    tau : mi.Float
        Each ray's optical depth per unit alpha.
    visible : mi.Bool
        The ray leaves the skin's side (it does not hit the skin).
    samples : int
        S, the directions per point.

    Examples
    --------
    >>> PointRays(w=None, tau=None, visible=None, samples=8).samples
    8
    """
    w: object
    tau: object
    visible: object
    samples: int


def point_rays(g, skin, h, n, *, samples: int, tau: str, seed: int = 0, max_crossings: int | None = None,
               origin=None, index_offset: int = 0, vertex=None, layer=None) -> PointRays:
    """The first half of :func:`transfer_points` (its arguments but ``bands`` and ``alpha``): each point's
    directions, their skin visibility and optical depth. They do not depend on alpha, so a caller that
    relights at many alphas (``calibrate``) traces them once and calls :func:`project_rays` per alpha.

    Parameters
    ----------
    g, skin, h, n, samples, tau, seed, max_crossings, origin, index_offset, vertex, layer
        As :func:`transfer_points`'.

    Returns
    -------
    PointRays

    Examples
    --------
    >>> r = point_rays(g, skin, h, n, samples=200, tau="traced")             # doctest: +SKIP
    >>> project_rays(r, 25.0, 4) == transfer_points(g, skin, h, n, bands=4, samples=200, tau="traced",
    ...                                             alpha=25.0)             # doctest: +SKIP
    """
    if tau not in TAU_MODES:
        from ..errors import ParameterError
        raise ParameterError(f"tau {tau!r}: expected one of {', '.join(TAU_MODES)}")
    N = dr.width(h)
    S = int(samples)
    pt, sp, hp, npt, w, o = _sample_rays(g, skin, h, n, S, seed=seed, index_offset=index_offset, origin=origin)
    si_skin = g.skin_scene().ray_intersect(mi.Ray3f(o, w), mi.RayFlags.Minimal, coherent=False)
    STATS["visibility_rays"] += N * S
    visible = ~si_skin.is_valid()
    if tau == "planar":
        t = _tau_planar(g, sp, hp, npt, w)
    else:
        vx = ly = None
        if vertex is not None:
            vx, ly = dr.gather(mi.UInt32, vertex, pt), dr.gather(mi.UInt32, layer, pt)
        t = _tau_traced(g, o, w, dr.select(visible, dr.inf, si_skin.t), visible, vx, ly, max_crossings)
    return PointRays(w, t, visible, S)


def project_rays(rays: PointRays, alpha, bands: int) -> list:
    """The second half of :func:`transfer_points`: the transfer vectors of ``rays`` at ``alpha``.

    Parameters
    ----------
    rays : PointRays
        From :func:`point_rays`.
    alpha : float or mi.Float
        As :func:`transfer_points`' (a number is made opaque; a Dr.Jit value may carry gradients).
    bands : int
        SH bands (bands**2 coefficients).

    Returns
    -------
    list of mi.Float
        bands**2 arrays of size N.

    Examples
    --------
    >>> M = project_rays(point_rays(g, skin, h, n, samples=64, tau="planar"), 25.0, 3)   # doctest: +SKIP
    """
    alpha = alpha_dr(alpha)
    return _project(rays.w, dr.select(rays.visible, dr.exp(-alpha * rays.tau), 0.0), bands, rays.samples)


def _project(w, weight, bands: int, S: int) -> list:
    """1/S sum over each point's S directions of Y_i(w) weight (the cosine-weighted estimate)."""
    if not dr.grad_enabled(weight):
        dr.eval(weight, w)
    Y = sh_eval_dr(w, bands)
    inv = 1.0 / S
    out = []
    for y in Y:
        out.append(dr.block_sum(y * weight, S) * inv)
    dr.eval(out)
    return out


def _grid_vertices(g, skin, h, n):
    """(vertex, layer) uint32 arrays when every point is exactly a fur-grid vertex: its skin point
    and normal are a base vertex's and its height a layer's (float32); else None."""
    V = np.asarray(g.base.V, np.float32)
    Nb = np.asarray(g.base.N, np.float32)
    H = np.asarray(g.heights, np.float32)
    key = {tuple(v): i for i, v in enumerate(map(tuple, V))}
    vid = np.fromiter((key.get(tuple(p), -1) for p in map(tuple, skin)), np.int64, len(skin))
    if np.any(vid < 0) or not np.array_equal(Nb[vid], n):
        return None
    lay = np.searchsorted(H, h)
    lay = np.minimum(lay, len(H) - 1)
    if not np.array_equal(H[lay], h):
        return None
    return vid.astype(np.uint32), lay.astype(np.uint32)


def transfer_points_np(g, skin, h, n, *, bands: int, samples: int, tau: str, alpha: float,
                       seed: int = 0, chunk_lanes: int = 1 << 24, progress=None) -> np.ndarray:
    """numpy wrapper of :func:`transfer_points`, in chunks of at most ``chunk_lanes`` rays.

    Parameters
    ----------
    g : FurGeometry
    skin, n : array_like
        (N, 3) skin points and unit base normals.
    h : array_like
        (N,) heights (or one height for every point).
    bands, samples, tau, alpha, seed
        As :func:`transfer_points` (``alpha`` required).
    chunk_lanes : int
    progress : callable, optional
        Called with the number of points done after each chunk.

    Returns
    -------
    np.ndarray
        (N, bands**2) float32.

    Examples
    --------
    >>> M = transfer_points_np(g, g.base.V, g.heights[3], g.base.N, bands=3, samples=64, tau="planar",
    ...                        alpha=25.0)  # doctest: +SKIP
    >>> M.shape == (g.base.n_vertices, 9)  # doctest: +SKIP
    True
    """
    skin = np.asarray(skin, np.float32); n = np.asarray(n, np.float32)
    h = np.broadcast_to(np.asarray(h, np.float32), (len(skin),))
    N = len(skin)
    per = max(1, chunk_lanes // int(samples))
    out = np.zeros((N, bands * bands), np.float32)
    a = alpha_dr(alpha)
    grid = _grid_vertices(g, skin, h, n) if tau == "traced" else None
    for s in range(0, N, per):
        e = min(N, s + per)
        vk = {} if grid is None else {"vertex": mi.UInt32(grid[0][s:e]), "layer": mi.UInt32(grid[1][s:e])}
        M = transfer_points(g, mi.Point3f(skin[s:e].T), mi.Float(h[s:e]), mi.Vector3f(n[s:e].T), bands=bands,
                            samples=samples, tau=tau, alpha=a, seed=seed, index_offset=s, **vk)
        for i, m in enumerate(M):
            out[s:e, i] = np.asarray(m)
        if progress is not None:
            progress(e - s)
    return out
