"""Interreflected transfer: the bounce passes of Sloan et al. 2002 within the fur (issue 21 item 1).

The direct transfer M^(0) (:mod:`furprt.method.transfer`) lights a point only by the
environment through the fur. The ground truth's ``full`` mode also lights it by the light that
other fur crossings and the skin scatter towards it. With the shell model of the ground truth
(``groundtruth/bsdf.py``: a crossing of transmittance T scatters with probability 1 - T, with
the layer's albedo a, lit from the hemisphere of its base normal and seen alike from both
sides, f = (1 - T) a / pi [wo . n > 0]; the skin is Mitsuba's one-sided ``diffuse``), the
radiance a crossing c sends along any direction is (1 - T_c) a_c (M(c) . L), and one bounce
pass reads

    M^(n+1)(x) = M^(0)(x) + 1/pi Int Y(w) max(w.n, 0) [ sum_j Tr_j (1 - T_j) a_j M^(n)(c_j)
                                                      + Tr_skin a_skin g_skin M^(n)(skin hit) ] dw

over the crossings c_j the ray (x, w) meets before the skin, Tr_j = exp(-alpha od_before_j)
their transmittance up to c_j, T_j = exp(-alpha od_j) (the same optical depths as tau),
g_skin = 1 where the ray meets the skin from above its shading normal (0 below: one-sided),
and M^(n) interpolated at c_j's layer and position (barycentrically from the vertex table of
every layer; layer 0 is the skin's). The integral uses the same cosine-weighted direction sets
as M^(0) (:func:`~furprt.method.transfer.sample_directions`).

* tau ``'traced'``: the crossings are the fur marcher's records (:func:`furprt.method.march.march`,
  shells and fins, every crossing up to the skin hit), with their grid vertices and barycentrics.
* tau ``'planar'``: the crossings of planar tau (layer j strictly above x at skin point
  s + (h_j - h) w_t / (w.n)), located on the skin by a ray along -n (none beyond the skin's
  edge: no fur there scatters); a direction that meets the skin sees it through all of them.

**Colour.** The albedos make the bounced term coloured: a point's transfer is then RGB, three
transfers (one per colour channel, each the grey M^(0) plus that channel's bounced term); the
relighting renderer multiplies each channel's transfer by the receiving point's albedo in that
channel as before (:meth:`furprt.method.relight.View.bake` with an RGB table). The albedos
*inside* the bounced term are the scene's at precompute time, so a transfer with bounces
depends on ``materials.*`` (recorded in its ``depends``); a relight with other colours
changes only the receiving albedo.

References
----------
Sloan, Kautz, Snyder, "Precomputed Radiance Transfer for Real-Time Rendering in Dynamic,
Low-Frequency Lighting Environments", SIGGRAPH 2002, section 5 (interreflected transfer).
"""
from __future__ import annotations

import numpy as np

from ..jit import dr, mi
from ..model.hair import density_dr
from ..model.optics import crossing_optical_depth, layer_index_np
from .march import march
from .transfer import _sample_rays, alpha_dr, first_layer_above

__all__ = ["bounce_points", "bounce_points_np", "interreflect", "check_bounces", "MAX_BOUNCES"]

#: The largest bounce count accepted (each pass costs about one direct transfer and more).
MAX_BOUNCES = 64


def check_bounces(bounces, source: str = "bounces") -> int:
    """``bounces`` as an int >= 0, or a ParameterError naming the value and the valid range.

    Parameters
    ----------
    bounces : int
    source : str
        What the value is called in the message.

    Returns
    -------
    int

    Raises
    ------
    ParameterError
        Not an integer (a bool, a float with a fraction, a string) or outside 0..MAX_BOUNCES.

    Examples
    --------
    >>> check_bounces(2)
    2
    >>> check_bounces(-1)
    Traceback (most recent call last):
    ...
    furprt.errors.ParameterError: bounces = -1: expected an integer 0..64 (the bounce passes of the interreflected transfer)
    """
    from ..errors import ParameterError
    ok = isinstance(bounces, (int, np.integer)) and not isinstance(bounces, bool)
    if ok and 0 <= int(bounces) <= MAX_BOUNCES:
        return int(bounces)
    raise ParameterError(f"{source} = {bounces!r}: expected an integer 0..{MAX_BOUNCES} (the bounce passes of the "
                         f"interreflected transfer)")


def _interp_rows(table, rows, bary, m: int):
    """m arrays: sum_t bary_t table[rows_t] of the flat (rows x m) table."""
    out = []
    for i in range(m):
        v = mi.Float(0.0)
        for t in range(3):
            v = dr.fma(bary[t], dr.gather(mi.Float, table, rows[t] * m + i), v)
        out.append(v)
    return out


def _skin_rows(g, pi, active):
    """(rows of layer 0, barycentrics, interpolated normal) of a preliminary skin intersection."""
    F = mi.UInt32(g.base.F.astype(np.uint32).ravel())
    Nb = mi.Float(g.base.N.astype(np.float32).ravel())
    prim = dr.select(active, pi.prim_index, 0)
    rows = [dr.gather(mi.UInt32, F, prim * 3 + c) for c in range(3)]
    b1, b2 = dr.select(active, pi.prim_uv.x, 0.0), dr.select(active, pi.prim_uv.y, 0.0)
    bary = [1.0 - b1 - b2, b1, b2]                # (a miss: vertex 0 of face 0, weighted 0 by the caller)
    nrm = dr.normalize(sum(bary[t] * dr.gather(mi.Vector3f, Nb, rows[t]) for t in range(3)))
    return rows, bary, nrm


def _planar_crossings(g, sp, hp, npt, w, alpha, table, albedo, m: int, acc):
    """Add every planar crossing's scattered transfer to ``acc`` (3 * n arrays, channel-major);
    returns the optical depth of all layers above (for the skin term)."""
    V = g.base.n_vertices
    n = m // 3
    cosn = dr.maximum(dr.dot(w, npt), 1e-4)
    wt = w - dr.dot(w, npt) * npt
    j0 = first_layer_above(hp, g.d, g.K)
    od_before = mi.Float(0.0)
    reach = 4.0 * float(g.H) + 1.0
    for j in range(1, g.K):
        hj = float(g.heights[j])
        act = mi.Int32(j) >= j0
        q = sp + ((hj - hp) / cosn) * wt
        od = dr.select(act, crossing_optical_depth(density_dr(q, mi.Float(hj), g.hair), g.d, cosn, g.opacity), 0.0)
        wgt = dr.exp(-alpha * od_before) * (1.0 - dr.exp(-alpha * od))
        # the skin point under the crossing (none beyond the skin's edge: no fur scatters there)
        pi = g.skin_scene().ray_intersect_preliminary(mi.Ray3f(q + npt * reach, -npt), coherent=False,
                                                      active=act & (wgt > 0))
        on = act & pi.is_valid() & (wgt > 0)
        rows, bary, _ = _skin_rows(g, pi, on)
        rows = [r + j * V for r in rows]
        val = _interp_rows(table, rows, bary, m)
        for c in range(3):
            wc = dr.select(on, wgt * float(albedo[j][c]), 0.0)
            for i in range(n):
                acc[c * n + i] = dr.fma(wc, val[c * n + i], acc[c * n + i])
        od_before += od
        dr.eval(acc, od_before)
    return od_before


def _traced_crossings(g, pt, o, w, tmax, alpha: float, table_np, albedo, m: int, N: int):
    """(N, m) numpy: every marched crossing's scattered transfer, summed per point (not yet / S)."""
    r = march(g, o, w, tmax, records=True)
    c = r.records
    out = np.zeros((N, m), np.float64)
    if len(c.lane) == 0:
        return out, r.tau
    V = g.base.n_vertices
    n = m // 3
    height = np.einsum("ri,ri->r", c.bary, np.asarray(g.heights)[c.gv // V])
    a = np.asarray(albedo, np.float64)[layer_index_np(height, g.d, g.K)]            # (R, 3)
    wgt = np.exp(-alpha * c.od_before.astype(np.float64)) * (1.0 - np.exp(-alpha * c.od.astype(np.float64)))
    owner = np.asarray(pt)[c.lane]
    for ch in range(3):
        val = np.einsum("rt,rti->ri", c.bary, table_np[c.gv][:, :, ch * n:(ch + 1) * n])
        wv = (wgt * a[:, ch])[:, None] * val
        for i in range(n):
            out[:, ch * n + i] += np.bincount(owner, wv[:, i], minlength=N)
    return out, r.tau


def bounce_points(g, skin, h, n, table, *, samples: int, tau: str, alpha: float, albedo, skin_albedo,
                  seed: int = 0, index_offset: int = 0, origin=None) -> np.ndarray:
    """The bounced term of N points (module text): what one pass adds to their direct transfer.

    Parameters
    ----------
    g : FurGeometry
    skin, h, n : mi.Point3f, mi.Float, mi.Vector3f
        Skin points, heights, unit base normals (as :func:`~furprt.method.transfer.transfer_points`).
    table : np.ndarray
        (K, V, 3, n) RGB transfer M^(n) of every layer and base vertex (layer 0: the skin's).
    samples, tau, alpha, seed, index_offset, origin
        As :func:`~furprt.method.transfer.transfer_points` (the same direction sets).
    albedo : array_like
        (K, 3) albedo of each layer (:func:`furprt.model.optics.albedo_table`).
    skin_albedo : array_like
        (3,) the skin's albedo.

    Returns
    -------
    np.ndarray
        (N, 3, n) float32.

    Examples
    --------
    >>> B = bounce_points(g, skin, h, nrm, table, samples=64, tau="planar", alpha=25.0,
    ...                   albedo=albedo_table(scene), skin_albedo=[0.5] * 3)   # doctest: +SKIP
    """
    K, V, _, nc = table.shape
    m = 3 * nc
    N, S = dr.width(h), int(samples)
    a = alpha_dr(alpha)
    flat = np.ascontiguousarray(table.reshape(K * V, m), np.float32)
    pt, sp, hp, npt, w, o = _sample_rays(g, skin, h, n, S, seed=seed, index_offset=index_offset, origin=origin)
    pis = g.skin_scene().ray_intersect_preliminary(mi.Ray3f(o, w), coherent=False)
    hit = pis.is_valid()
    srows, sbary, snrm = _skin_rows(g, pis, hit)
    if tau == "planar":
        acc = [dr.zeros(mi.Float, N * S) for _ in range(m)]
        od_all = _planar_crossings(g, sp, hp, npt, w, a, mi.Float(flat.ravel()), albedo, m, acc)
        out = np.zeros((N, m), np.float64)
    else:
        acc = [dr.zeros(mi.Float, N * S) for _ in range(m)]
        out, od_all = _traced_crossings(g, pt, o, w, dr.select(hit, pis.t, dr.inf), float(alpha), flat,
                                        albedo, m, N)
    # the skin: seen through every crossing before it, from above its shading normal only
    sw = dr.select(hit & (dr.dot(w, snrm) < 0), dr.exp(-a * od_all), 0.0)
    sval = _interp_rows(mi.Float(flat.ravel()), srows, sbary, m)
    for c in range(3):
        for i in range(nc):
            k = c * nc + i
            acc[k] = dr.fma(sw * float(skin_albedo[c]), sval[k], acc[k])
    res = np.stack([np.asarray(dr.block_sum(x, S)) for x in acc], 1).astype(np.float64) + out
    return (res / S).reshape(N, 3, nc).astype(np.float32)


def bounce_points_np(g, skin, h, n, table, *, chunk_lanes: int = 1 << 18, progress=None, **kw) -> np.ndarray:
    """numpy wrapper of :func:`bounce_points`, in chunks of at most ``chunk_lanes`` rays.

    Parameters
    ----------
    g : FurGeometry
    skin, n : array_like
        (N, 3) skin points and unit base normals.
    h : array_like
        (N,) heights.
    table : np.ndarray
        (K, V, 3, n) RGB transfer of the previous pass.
    chunk_lanes : int
    progress : callable, optional
        Called with the number of points done after each chunk.
    **kw
        ``samples``, ``tau``, ``alpha``, ``albedo``, ``skin_albedo``, ``seed``; ``origin`` (N, 3)
        optionally.

    Returns
    -------
    np.ndarray
        (N, 3, n) float32.

    Examples
    --------
    >>> B = bounce_points_np(g, g.base.V, np.full(V, g.heights[3]), g.base.N, table, samples=64,
    ...                      tau="planar", alpha=25.0, albedo=alb, skin_albedo=[0.5] * 3)  # doctest: +SKIP
    """
    skin = np.asarray(skin, np.float32); n = np.asarray(n, np.float32)
    h = np.broadcast_to(np.asarray(h, np.float32), (len(skin),))
    origin = kw.pop("origin", None)
    N = len(skin)
    per = max(1, chunk_lanes // int(kw["samples"]))
    out = np.zeros((N, 3, table.shape[-1]), np.float32)
    for s in range(0, N, per):
        e = min(N, s + per)
        og = None if origin is None else mi.Point3f(np.asarray(origin, np.float32)[s:e].T)
        out[s:e] = bounce_points(g, mi.Point3f(skin[s:e].T), mi.Float(h[s:e]), mi.Vector3f(n[s:e].T), table,
                                 index_offset=s, origin=og, **kw)
        if progress is not None:
            progress(e - s)
    return out


def interreflect(g, M0: np.ndarray, subset0, bounces: int, *, progress=None, **kw) -> np.ndarray:
    """The transfer after ``bounces`` passes at every base vertex of the layers ``subset0``.

    Each pass reads the previous pass's transfer of all K layers (linear between the computed
    layers, as :meth:`~furprt.method.precompute.TransferData.layers` of an uncompressed
    transfer) and adds its bounced term to the direct transfer M0.

    Parameters
    ----------
    g : FurGeometry
    M0 : np.ndarray
        (L, V, n) direct transfer of the layers ``subset0`` (0-based).
    subset0 : list of int
    bounces : int
        Passes (>= 1).
    progress : callable, optional
        Called with points done.
    **kw
        As :func:`bounce_points` (``samples``, ``tau``, ``alpha``, ``albedo``, ``skin_albedo``, ``seed``).

    Returns
    -------
    np.ndarray
        (L, V, 3, n) float32 RGB transfer.

    Examples
    --------
    >>> T = interreflect(g, M0, [0, 5, 15], 2, samples=64, tau="planar", alpha=25.0, albedo=alb,
    ...                  skin_albedo=[0.5] * 3)   # doctest: +SKIP
    """
    from .compress import interpolate_layers
    L, V, nc = M0.shape
    skin = np.tile(g.base.V, (L, 1))
    nrm = np.tile(g.base.N, (L, 1))
    h = np.repeat(g.heights[list(subset0)], V)
    T = np.repeat(M0[:, :, None, :], 3, axis=2)
    for _ in range(int(bounces)):
        full = interpolate_layers(T.reshape(L, V, 3 * nc), list(subset0), g.K).reshape(g.K, V, 3, nc)
        B = bounce_points_np(g, skin, h, nrm, full, progress=progress, **kw)
        T = M0[:, :, None, :] + B.reshape(L, V, 3, nc)
    return T.astype(np.float32)


def record_transfer_rgb(view, table, *, bands: int, samples: int, tau: str, alpha: float, albedo, skin_albedo,
                        seed: int = 0) -> np.ndarray:
    """The interreflected transfer at every record of a view, computed at the record's point
    (the approximation-off counterpart of vertex interpolation): its direct transfer
    (:func:`~furprt.method.transfer.transfer_points_np`) plus one bounced term read from ``table``.

    Parameters
    ----------
    view : furprt.method.relight.View
    table : np.ndarray
        (K, V, 3, n) RGB transfer of every layer and vertex after N - 1 passes (the bounced
        term of the record's point reads it).
    bands, samples, tau, alpha, seed
        The transfer's settings.
    albedo, skin_albedo
        As :func:`bounce_points`.

    Returns
    -------
    np.ndarray
        (R, 3, bands**2) float32 (``View.bake``'s RGB ``record_transfer``).

    Examples
    --------
    >>> rt = record_transfer_rgb(view, td.layers(), bands=3, samples=64, tau="planar", alpha=25.0,
    ...                          albedo=alb, skin_albedo=[0.5] * 3)   # doctest: +SKIP
    """
    from .transfer import transfer_points
    g, r = view.g, view.records
    skin, nrm, pt = (x.astype(np.float32) for x in (r.skin, r.normal, r.point))
    hgt = r.height.astype(np.float32)
    M = transfer_points(g, mi.Point3f(skin.T), mi.Float(hgt), mi.Vector3f(nrm.T), bands=bands, samples=samples,
                        tau=tau, alpha=alpha, seed=seed, origin=mi.Point3f(pt.T))
    M0 = np.stack([np.asarray(m) for m in M], 1)
    B = bounce_points_np(g, skin, hgt, nrm, table[..., :bands * bands], samples=samples, tau=tau, alpha=alpha,
                         albedo=albedo, skin_albedo=skin_albedo, seed=seed, origin=pt)
    return (M0[:, None, :] + B).astype(np.float32)
