"""The Embree comparison path: tau by closest-hit queries over the whole fur mesh (no cell walk),
and the fur-mesh hit attributes it (and traced tau's reference loops) reads."""
from __future__ import annotations

import numpy as np

from ...jit import dr, mi
from ...model.hair import density_dr
from ...model.optics import RAY_EPS, crossing_optical_depth

__all__ = ["march_embree", "fur_hit_attributes"]


def _fur_buffers(g):
    """The fur mesh arrays (the very arrays the Mitsuba mesh was built from) as Dr.Jit buffers."""
    if getattr(g, "_dr_buffers", None) is None:
        g._dr_buffers = (mi.UInt32(g.T.astype(np.uint32).ravel()), mi.Float(g.P.astype(np.float32).ravel()),
                         mi.Float(g.skin.astype(np.float32).ravel()), mi.Float(g.fur.astype(np.float32).ravel()))
    return g._dr_buffers


def fur_hit_attributes(g, prim, b1, b2, active=True):
    """The fur mesh's attributes at a hit, interpolated as Mitsuba's ``eval_attribute_3`` does.

    Parameters
    ----------
    g : FurGeometry
    prim : mi.UInt32
        Fur-mesh triangle.
    b1, b2 : mi.Float
        Barycentrics of vertices 1 and 2 (``prim_uv``).
    active : mi.Bool

    Returns
    -------
    skin : mi.Point3f
        The skin point under the hit.
    fur : mi.Vector3f
        (height, thickness d, is_fin).
    ng : mi.Vector3f
        The unit geometric normal.
    vs : list of mi.UInt32
        The triangle's vertex indices.

    Examples
    --------
    >>> skin, fur, ng, _ = fur_hit_attributes(g, pi.prim_index, pi.prim_uv.x, pi.prim_uv.y, hit)  # doctest: +SKIP
    """
    F, P, S, A = _fur_buffers(g)
    b0 = 1.0 - b1 - b2
    vs = [dr.gather(mi.UInt32, F, prim * 3 + c, active) for c in range(3)]
    ps = [dr.gather(mi.Point3f, P, v, active) for v in vs]
    skin = dr.fma(b0, dr.gather(mi.Point3f, S, vs[0], active), dr.fma(b1, dr.gather(mi.Point3f, S, vs[1], active),
                                                                b2 * dr.gather(mi.Point3f, S, vs[2], active)))
    fur = dr.fma(b0, dr.gather(mi.Vector3f, A, vs[0], active), dr.fma(b1, dr.gather(mi.Vector3f, A, vs[1], active),
                                                                b2 * dr.gather(mi.Vector3f, A, vs[2], active)))
    ng = dr.normalize(dr.cross(ps[1] - ps[0], ps[2] - ps[0]))
    return skin, fur, ng, vs


def march_embree(g, o, w, tmax=None, active=None):
    """Tau by Embree closest-hit queries over the whole fur mesh in one symbolic loop (no cell walk).

    The alternative kept for comparison (benchmarks): the same crossings as
    :func:`~furprt.method.march.march`, continued from ``t + eps`` along the ray.

    Parameters
    ----------
    g : FurGeometry
    o, w : mi.Point3f, mi.Vector3f
    tmax : mi.Float, optional
    active : mi.Bool, optional

    Returns
    -------
    tau : mi.Float
        Optical depth per ray (without alpha).
    queries : int
        Fur-mesh queries made.

    Examples
    --------
    >>> tau, q = march_embree(g, o, w, None, vis)  # doctest: +SKIP
    """
    fs = g.fur_scene()
    eps = float(RAY_EPS * g.d)
    n = dr.width(o)
    tmax = dr.full(mi.Float, dr.inf, n) if tmax is None else tmax
    active = dr.full(mi.Bool, True, n) if active is None else mi.Bool(active)

    def body(org, rem, acc, act, q):
        ray = mi.Ray3f(org, w)
        ray.maxt = rem
        pi = fs.ray_intersect_preliminary(ray, coherent=False, active=act)
        hit = act & pi.is_valid()
        skin, fur, ng, _ = fur_hit_attributes(g, pi.prim_index, pi.prim_uv.x, pi.prim_uv.y, hit)
        od = crossing_optical_depth(density_dr(skin, fur.x, g.hair), fur.y, dr.abs(dr.dot(w, ng)), g.opacity)
        return (dr.select(hit, org + w * (pi.t + eps), org), dr.select(hit, rem - pi.t - eps, rem),
                dr.select(hit, acc + od, acc), hit, q + 1)

    st = dr.while_loop((mi.Point3f(o), mi.Float(tmax), dr.zeros(mi.Float, n), active, dr.zeros(mi.UInt32, n)),
                       lambda org, rem, acc, act, q: act, body, label="furprt-embree-march")
    dr.eval(st[2], st[4])
    return st[2], int(dr.sum(st[4])[0])
