"""The marcher's kernels: one cell step, one Embree query, and the symbolic loops over them.

Every function here builds Dr.Jit code over the lanes of one march; the loop state is the
typed :class:`~.state.Lane` (see ``state.py``), changed in place by the steps. The steps:

* :func:`cell_exit`: the face (smallest t past ``t_min``) through which a ray leaves its cell:
  ray / triangle tests against the cell's 8 faces, no BVH;
* :func:`leave_cell`: record the crossing of that face (or of a fur triangle inside the cell
  first) and move the lane to the cell beyond, outside, or to a query;
* :func:`trace`: one Embree query (the envelope when outside the fur, the fur mesh in unsafe or
  unknown places) and the cell beyond the face it hits;
* :func:`locate`: the first cell of rays that start at a fur-grid vertex;
* :func:`walk` and :func:`combined`: the symbolic loops (cells only; cells and queries).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...jit import dr, mi
from ...model.hair import density_dr
from ...model.optics import crossing_optical_depth
from .state import DONE, OUTSIDE, QUERY, WALK, CellExit, FaceHit, Lane
from .table import NONE, cell_table

__all__ = ["Context", "Records", "cell_exit", "leave_cell", "trace", "locate", "walk", "combined", "cap_lanes"]


@dataclass
class Records:
    """Per-crossing output buffers of the records pass (flat Dr.Jit arrays, ``capacity`` rows).

    Parameters
    ----------
    offset : mi.UInt32
        Each lane's first row (prefix sum of the counting pass's counts).
    capacity : mi.UInt32
        Rows allocated.
    lane, gv, bary, t, od_before, od, fin : Dr.Jit arrays
        As :class:`furprt.method.march.driver.Crossings` (``gv`` and ``bary``: 3 per row).

    Examples
    --------
    >>> R = Records.empty(offset, total)  # doctest: +SKIP
    """
    offset: mi.UInt32     # each lane's first row (prefix sum of the counting pass's counts)
    capacity: mi.UInt32
    lane: mi.UInt32
    gv: mi.UInt32         # 3 per row
    bary: mi.Float        # 3 per row
    t: mi.Float
    od_before: mi.Float
    od: mi.Float
    fin: mi.Bool

    @staticmethod
    def empty(offset, total: int) -> "Records":
        """Buffers for ``total`` rows at offsets ``offset``.

        Parameters
        ----------
        offset : mi.UInt32
        total : int

        Returns
        -------
        Records

        Examples
        --------
        >>> R = Records.empty(dr.prefix_sum(count), int(dr.sum(count)[0]))  # doctest: +SKIP
        """
        z = dr.zeros
        # capacity opaque: a literal would bake each run's crossing count into the records pass's kernels
        return Records(offset=offset, capacity=dr.opaque(mi.UInt32, total), lane=z(mi.UInt32, total), gv=z(mi.UInt32, 3 * total),
                       bary=z(mi.Float, 3 * total), t=z(mi.Float, total), od_before=z(mi.Float, total),
                       od=z(mi.Float, total), fin=z(mi.Bool, total))


class Context:
    """What every kernel of one march reads: geometry, complex, the lanes' rays and limits.

    Parameters
    ----------
    g : FurGeometry
    c : CellComplex
    o, w : mi.Point3f, mi.Vector3f
        The lanes' ray origins and directions.
    tmax : mi.Float
        Crossings at t >= tmax are not counted.
    eps : float
        The continuation offset (``RAY_EPS * d``).
    rec : Records or None
        The records pass's buffers.
    start_gv : mi.UInt32, optional
        The grid vertex each ray starts at (NONE: none).
    dense_only : bool
        Count (and record) only the crossings of optical depth > 0 (:func:`record`).

    Examples
    --------
    >>> ctx = Context(g, c, o, w, tmax, eps)  # doctest: +SKIP
    """

    def __init__(self, g, c, o, w, tmax, eps, *, rec=None, start_gv=None, dense_only: bool = False):
        self.g, self.c, self.o, self.w, self.tmax, self.eps, self.rec = g, c, o, w, tmax, eps, rec
        self.dense_only = bool(dense_only)
        #: the cell faces' vertex triples as a Dr.Jit table (slot * 3 + j)
        self.tab = mi.UInt32(np.array(cell_table().faces, np.uint32).ravel())
        # the grid vertex a ray starts at (NONE if none): a triangle through it is no crossing
        self.start_gv = start_gv if start_gv is not None else dr.full(mi.UInt32, NONE, dr.width(tmax))

    def keep(self, keep) -> "Context":
        """The context of lanes ``keep`` (mi.UInt32 indices).

        Parameters
        ----------
        keep : mi.UInt32

        Returns
        -------
        Context

        Examples
        --------
        >>> ctx = ctx.keep(dr.compress(st.mode != DONE))  # doctest: +SKIP
        """
        return Context(self.g, self.c, dr.gather(mi.Point3f, self.o, keep), dr.gather(mi.Vector3f, self.w, keep),
                       dr.gather(mi.Float, self.tmax, keep), self.eps, rec=self.rec,
                       start_gv=dr.gather(mi.UInt32, self.start_gv, keep), dense_only=self.dense_only)

    def not_start(self, gv):
        """False where the triangle (grid vertices gv) passes through the ray's start vertex: a
        planar triangle through the origin cannot be crossed at t > 0 (Embree may report such
        grazing self-hits in float).

        Parameters
        ----------
        gv : list of mi.UInt32

        Returns
        -------
        mi.Bool

        Examples
        --------
        >>> rec = hit & ctx.not_start(face.gv)  # doctest: +SKIP
        """
        sg = self.start_gv
        return (gv[0] != sg) & (gv[1] != sg) & (gv[2] != sg)


# ----------------------------------------------------------------------------- ray / cell
def _ray_triangle(o, w, p0, p1, p2):
    """(det, u, v, t, e1, e2) of ray (o, w) against triangle (p0, p1, p2) (Moller-Trumbore)."""
    e1, e2 = p1 - p0, p2 - p0
    pv = dr.cross(w, e2)
    det = dr.dot(e1, pv)
    inv = dr.rcp(det)
    tv = o - p0
    u = dr.dot(tv, pv) * inv
    qv = dr.cross(tv, e1)
    v = dr.dot(w, qv) * inv
    t = dr.dot(e2, qv) * inv
    return det, u, v, t, e1, e2


def cell_exit(c, o, w, *, f, s, t_min, skip_iv=None, active=True) -> CellExit:
    """The first face (smallest t > t_min) through which rays (o, w) leave cell (f, s).

    Parameters
    ----------
    c : CellComplex
    o, w : mi.Point3f, mi.Vector3f
    f, s : mi.UInt32
        The cell: base face and slab.
    t_min : mi.Float
    skip_iv : mi.UInt32, optional
        A cell vertex (0..5) whose faces are not tested (the ray starts there).
    active : mi.Bool

    Returns
    -------
    CellExit
        Slot NONE where no face is found. A face counts when the ray leaves through it (its
        determinant has the face's outward sign).

    References
    ----------
    T. Moller, B. Trumbore, "Fast, minimum storage ray-triangle intersection", Journal of
    Graphics Tools 2(1), 1997.

    Examples
    --------
    >>> ex = cell_exit(c, o, w, f=f, s=s, t_min=mi.Float(0.0))  # doctest: +SKIP
    """
    tab = cell_table()
    nV = c.nV
    A = dr.gather(mi.UInt32, c.face_v, f * 3 + 0, active)
    B = dr.gather(mi.UInt32, c.face_v, f * 3 + 1, active)
    C = dr.gather(mi.UInt32, c.face_v, f * 3 + 2, active)
    b0, b1 = s * nV, (s + 1) * nV
    X = [dr.gather(mi.Point3f, c.grid, b + v, active) for b in (b0, b1) for v in (A, B, C)]
    sg = dr.gather(mi.Float, c.sigma, f, active)
    best = CellExit.none(dr.width(f))
    for k, (i0, i1, i2) in enumerate(tab.faces):
        # the cell's face k; kept if the ray leaves the cell through it
        det, u, v, t, e1, e2 = _ray_triangle(o, w, X[i0], X[i1], X[i2])
        ok = (det * (sg * tab.sign[k]) > 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > t_min) & (t < best.t)
        if skip_iv is not None:
            ok &= (skip_iv != i0) & (skip_iv != i1) & (skip_iv != i2)
        best.t = dr.select(ok, t, best.t)
        best.slot = dr.select(ok, mi.UInt32(k), best.slot)
        best.u = dr.select(ok, u, best.u)
        best.v = dr.select(ok, v, best.v)
        best.e1 = dr.select(ok, e1, best.e1)
        best.e2 = dr.select(ok, e2, best.e2)
    best.A, best.B, best.C = A, B, C
    return best


# ----------------------------------------------------------------------------- crossings
def crossing_od(ctx: Context, hit: FaceHit, active):
    """Optical depth of a crossing from its grid vertices and barycentrics (the fur mesh's
    vertex_skin / vertex_fur attributes interpolated as Mitsuba does).

    Parameters
    ----------
    ctx : Context
    hit : FaceHit
        With a unit normal.
    active : mi.Bool

    Returns
    -------
    mi.Float

    Examples
    --------
    >>> od = crossing_od(ctx, hit, rec)  # doctest: +SKIP
    """
    g, c = ctx.g, ctx.c
    nV = mi.UInt32(c.nV)
    skin = mi.Point3f(0.0)
    h = mi.Float(0.0)
    for j in range(3):
        lay = hit.gv[j] // nV
        base = hit.gv[j] - lay * nV
        skin = dr.fma(hit.bary[j], dr.gather(mi.Point3f, c.grid, base, active), skin)
        h = dr.fma(hit.bary[j], dr.gather(mi.Float, c.heights, lay, active), h)
    thick = dr.select(hit.fin, mi.Float(g.d_fin), mi.Float(g.d))
    rho = density_dr(skin, h, g.hair)
    return crossing_optical_depth(rho, thick, dr.abs(dr.dot(ctx.w, hit.ng)), g.opacity)


def _eval_before_record(ctx: Context, *xs):
    """In the records pass and outside a symbolic loop, evaluate what a step's records are written
    from: else Dr.Jit splits the step into several kernels around the scatters, each recomputing the
    step (measured on the sphere: locate 284 -> 154 ms, one trace round 115 -> 47 ms; bunny-1000: the
    records pass 2.4-3.0 -> 1.5 CPU s against a 1.2-1.4 s counting pass); nothing changes
    in what is computed. The counting pass (no records) is left as it was."""
    if ctx.rec is not None and not dr.flag(dr.JitFlag.SymbolicScope):
        dr.eval(*xs)


def record(ctx: Context, st: Lane, lane, hit: FaceHit, od, ok):
    """Count (and in the records pass write) a crossing of lanes ``ok``: every one, or with
    ``ctx.dense_only`` those of optical depth > 0 (a crossing of none adds nothing to tau and
    scatters nothing: the bounce pass's records are a tenth of all crossings). Either way the
    crossing is passed (``t_last``), so what is found next is the same.

    Parameters
    ----------
    ctx : Context
    st : Lane
        Changed in place: ``tau``, ``n``, ``t_last``.
    lane : mi.UInt32
        The lanes' ray indices.
    hit : FaceHit
    od : mi.Float
    ok : mi.Bool

    Examples
    --------
    >>> record(ctx, st, lane, hit, od, rec)  # doctest: +SKIP
    """
    counted = ok & (od > 0) if ctx.dense_only else ok
    if ctx.rec is not None:
        R = ctx.rec
        idx = dr.gather(mi.UInt32, R.offset, lane, counted) + st.n
        ok2 = counted & (idx < R.capacity)
        dr.scatter(R.lane, lane, idx, ok2)
        for j in range(3):
            dr.scatter(R.gv, hit.gv[j], idx * 3 + j, ok2)
            dr.scatter(R.bary, hit.bary[j], idx * 3 + j, ok2)
        dr.scatter(R.t, hit.t, idx, ok2)
        dr.scatter(R.od_before, st.tau, idx, ok2)
        dr.scatter(R.od, od, idx, ok2)
        dr.scatter(R.fin, hit.fin, idx, ok2)
    st.tau = dr.select(ok, st.tau + od, st.tau)
    st.n = dr.select(counted, st.n + 1, st.n)
    st.t_last = dr.select(ok, hit.t, st.t_last)


# ----------------------------------------------------------------------------- one cell step
def _exit_face(ctx: Context, ex: CellExit, s, found) -> FaceHit:
    """The crossed face of a cell exit: its grid vertices, barycentrics, normal (not unit), t."""
    nV = ctx.c.nV
    gv = []
    for j in range(3):
        i = dr.gather(mi.UInt32, ctx.tab, ex.slot * 3 + j, found)
        lay = s + i // 3
        base = dr.select(i % 3 == 0, ex.A, dr.select(i % 3 == 1, ex.B, ex.C))
        gv.append(lay * nV + base)
    return FaceHit(gv=gv, bary=[1.0 - ex.u - ex.v, ex.u, ex.v], ng=dr.cross(ex.e1, ex.e2), t=ex.t, fin=ex.slot >= 2)


def _intruder_face(ctx: Context, intr, ih, face: FaceHit) -> FaceHit:
    """``face``, replaced by the intruding fur triangle ``intr`` = (prim, t, u, v) where ``ih``."""
    c = ctx.c
    prim, ti, ui, vi = intr
    gvi = [dr.gather(mi.UInt32, c.T_gv, prim * 3 + j, ih) for j in range(3)]
    Pi = [dr.gather(mi.Point3f, c.grid, x, ih) for x in gvi]
    return FaceHit(gv=[dr.select(ih, a_, b_) for a_, b_ in zip(gvi, face.gv)],
                   bary=[dr.select(ih, a_, b_) for a_, b_ in zip([1.0 - ui - vi, ui, vi], face.bary)],
                   ng=dr.select(ih, dr.cross(Pi[1] - Pi[0], Pi[2] - Pi[0]), face.ng), t=dr.select(ih, ti, face.t),
                   fin=dr.select(ih, prim >= c.n_shell, face.fin))


def _next_cell(ctx: Context, ex: CellExit, f, s, inside, ih):
    """(mode, f, s) after leaving cell (f, s) through ``ex.slot``: the cell beyond (WALK, or QUERY
    where it is not walked), OUTSIDE past the top shell or an open wall, DONE at the skin."""
    c = ctx.c
    slot = ex.slot
    wall = slot >= 2
    q = (slot - 2) >> 1
    skin_hit = (slot == 0) & (s == 0)
    nb = dr.gather(mi.UInt32, c.face_nb, f * 3 + q, inside & wall & ~ih)
    top = slot == 1
    nf_ = dr.select(wall, nb, f)
    ns_ = dr.select(slot == 0, s - 1, dr.select(top, s + 1, s))
    out = (top & (s + 1 >= c.K - 1)) | (wall & (nb == NONE))
    mode = dr.select(out, mi.UInt32(OUTSIDE), mi.UInt32(WALK))
    mode = dr.select(skin_hit, mi.UInt32(DONE), mode)
    walk_ok = dr.gather(mi.Bool, c.walk_ok, ns_ * c.nf + nf_, inside & (mode == WALK) & ~ih)
    mode = dr.select((mode == WALK) & ~walk_ok, mi.UInt32(QUERY), mode)
    return mode, nf_, ns_


def leave_cell(ctx: Context, st: Lane, lane, ex: CellExit, *, f, s, active, lost, intruder=None):
    """Leave cell (f, s) through face ``ex.slot`` at ``ex.t``: record a real crossing, move on.

    Parameters
    ----------
    ctx : Context
    st : Lane
        Changed in place (mode, cell, t_cur; the crossing through :func:`record`).
    lane : mi.UInt32
    ex : CellExit
    f, s : mi.UInt32
        The cell left.
    active : mi.Bool
    lost : mi.UInt32
        The mode of active lanes with no exit found.
    intruder : tuple, optional
        (prim, t, u, v): lanes where prim is not NONE cross that fur triangle inside the cell
        first instead; they record it and stay in the cell.

    Examples
    --------
    >>> leave_cell(ctx, st, lane, ex, f=st.f, s=st.s, active=act, lost=mi.UInt32(QUERY))  # doctest: +SKIP
    """
    c = ctx.c
    found = active & (ex.slot != NONE)
    wall = ex.slot >= 2
    skin_hit = (ex.slot == 0) & (s == 0)
    real = dr.select(wall, c.fins, ~skin_hit)
    # The crossed triangle: the exit face, or a fur triangle inside the cell before it
    hit = _exit_face(ctx, ex, s, found)
    ih = mi.Bool(False)
    if intruder is not None:
        ih = active & (intruder[0] != NONE)
        hit = _intruder_face(ctx, intruder, ih, hit)
        real = real | ih
        found = found | ih
    inside = found & (hit.t < ctx.tmax)
    hit.ng = dr.normalize(hit.ng)
    # Record it if real (not a virtual wall, not the skin) and past the last crossing + eps
    rec = inside & real & (hit.t > st.t_last + ctx.eps) & ctx.not_start(hit.gv)
    od = crossing_od(ctx, hit, rec)
    _eval_before_record(ctx, hit.gv, hit.bary, hit.t, hit.fin, hit.ng, rec, od, st)
    record(ctx, st, lane, hit, od, rec)
    # The next cell (a lane that crossed a triangle inside the cell stays in it)
    mode, nf_, ns_ = _next_cell(ctx, ex, f, s, inside, ih)
    if intruder is not None:
        mode = dr.select(ih, mi.UInt32(WALK), mode)
        nf_ = dr.select(ih, f, nf_)
        ns_ = dr.select(ih, s, ns_)
    st.mode = dr.select(active, dr.select(inside, mode, dr.select(found, mi.UInt32(DONE), lost)), st.mode)
    st.f = dr.select(inside, nf_, f)
    st.s = dr.select(inside, ns_, s)
    st.t_cur = dr.select(inside, hit.t, st.t_cur)


def _intruder_hit(ctx: Context, st: Lane, t_exit, act):
    """Nearest crossing before ``t_exit`` (and past the last crossing + eps) with the fur
    triangles listed for the lanes' cells: (prim or NONE, t, u, v)."""
    c = ctx.c
    ci = st.s * c.nf + st.f
    j0 = dr.gather(mi.UInt32, c.int_off, ci, act)
    j1 = dr.gather(mi.UInt32, c.int_off, ci + 1, act)
    lo = dr.maximum(st.t_cur, st.t_last + ctx.eps)
    o, w = ctx.o, ctx.w
    n = dr.width(j0)

    def body(j, bt, bp, bu, bv):
        # The listed triangle j: kept if crossed nearer than the best so far
        prim = dr.gather(mi.UInt32, c.int_prim, j)
        X = [dr.gather(mi.Point3f, c.grid, dr.gather(mi.UInt32, c.T_gv, prim * 3 + k)) for k in range(3)]
        _, u, v, t, _, _ = _ray_triangle(o, w, *X)
        ok = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > lo) & (t < bt)
        return (j + 1, dr.select(ok, t, bt), dr.select(ok, prim, bp), dr.select(ok, u, bu), dr.select(ok, v, bv))

    _, bt, bp, bu, bv = dr.while_loop((mi.UInt32(j0), mi.Float(t_exit), dr.full(mi.UInt32, NONE, n),
                                       dr.zeros(mi.Float, n), dr.zeros(mi.Float, n)), lambda j, *_: j < j1, body,
                                      label="furprt-intruders")
    return bp, bt, bu, bv


def _step(ctx: Context, st: Lane, lane, act):
    """One step of lanes ``act`` in their cell: the nearest of the cell's exit and the fur
    triangles entering it (walked unsafe cells only); record it, and move on or stay."""
    ex = cell_exit(ctx.c, ctx.o, ctx.w, f=st.f, s=st.s, t_min=st.t_cur, active=act)
    intr = None
    if ctx.c.n_walk_unsafe:
        intr = _intruder_hit(ctx, st, dr.select(ex.slot != NONE, ex.t, dr.inf), act)
    leave_cell(ctx, st, lane, ex, f=st.f, s=st.s, active=act, lost=mi.UInt32(QUERY), intruder=intr)


# ----------------------------------------------------------------------------- one Embree query
@dataclass
class _Query:
    """An Embree query of the lanes outside the fur (envelope) or in unsafe / unknown places
    (fur mesh), and the face it hit (plain container)."""
    outm: mi.Bool         # lanes that asked the envelope
    qm: mi.Bool           # lanes that asked the fur mesh
    t0: mi.Float          # where the query started
    hit: mi.Bool          # a face was hit (not an unsafe cell's face seen from outside)
    to_query: mi.Bool     # an unsafe cell's face seen from outside: ask the fur mesh instead
    kind: mi.UInt32       # the face: 0 shell, 1 wall
    fid: mi.UInt32        # base face (shell) or base edge (wall)
    ls: mi.UInt32         # layer (shell) or slab (wall)


def _query(ctx: Context, st: Lane):
    """(query, crossed face) of one Embree query from the lanes' current distance."""
    g, c = ctx.g, ctx.c
    nf, nE = c.nf, c.nE
    outm, qm = st.mode == OUTSIDE, st.mode == QUERY
    # From the last real crossing + eps (the ground truth's rule), and at least eps past this lane's
    # previous query hit (so that queries always advance, also past virtual walls)
    t0 = dr.maximum(dr.maximum(st.t_cur, st.t_last + ctx.eps), st.t_q + ctx.eps)
    ray = mi.Ray3f(ctx.o + ctx.w * t0, ctx.w)
    ray.maxt = dr.maximum(ctx.tmax - t0, 0.0)
    pe = c.envelope.ray_intersect_preliminary(ray, coherent=False, active=outm)
    pf = g.fur_scene().ray_intersect_preliminary(ray, coherent=False, active=qm)
    hit = (outm & pe.is_valid()) | (qm & pf.is_valid())
    prim = dr.select(outm, pe.prim_index, pf.prim_index)
    b1 = dr.select(outm, pe.prim_uv.x, pf.prim_uv.x)
    b2 = dr.select(outm, pe.prim_uv.y, pf.prim_uv.y)
    t = t0 + dr.select(outm, pe.t, pf.t)
    # The face: kind (0 shell, 1 wall), id (face or edge), layer / slab, from the envelope's codes
    # or the fur mesh's prim order (shells layer by layer, then two fin triangles per edge and slab)
    kind_e = dr.gather(mi.UInt32, c.env_code, prim * 4 + 0, hit & outm)
    id_e = dr.gather(mi.UInt32, c.env_code, prim * 4 + 1, hit & outm)
    ls_e = dr.gather(mi.UInt32, c.env_code, prim * 4 + 2, hit & outm)
    is_shell_f = prim < c.n_shell
    qf = prim - c.n_shell
    to_query = hit & outm & (kind_e == 2)
    hit &= ~to_query
    q = _Query(outm=outm, qm=qm, t0=t0, hit=hit, to_query=to_query,
               kind=dr.select(outm, kind_e, dr.select(is_shell_f, 0, 1)),
               fid=dr.select(outm, id_e, dr.select(is_shell_f, prim % nf, (qf % nE))),
               ls=dr.select(outm, ls_e, dr.select(is_shell_f, prim // nf + 1, (qf // nE) >> 1)))
    gv = [dr.select(outm, dr.gather(mi.UInt32, c.env_gv, prim * 3 + j, hit & outm),
                    dr.gather(mi.UInt32, c.T_gv, prim * 3 + j, hit & qm)) for j in range(3)]
    return q, FaceHit(gv=gv, bary=[1.0 - b1 - b2, b1, b2], ng=None, t=t, fin=q.kind == 1)


def _cell_beyond(ctx: Context, q: _Query, P):
    """(mode, f, s, out) beyond the face a query hit (triangle P): a shell is crossed upwards
    (slab ls, outside above the top) or downwards (slab ls - 1); a wall into the face on its far
    side. Outside is trusted where the cell on the near side is safe, else the fur mesh is asked."""
    c = ctx.c
    nV, nf, K = c.nV, c.nf, c.K
    hit, fid, ls, wall = q.hit, q.fid, q.ls, q.kind == 1
    shell = hit & ~wall
    sg = dr.gather(mi.Float, c.sigma, fid, shell)
    As = [dr.gather(mi.UInt32, c.face_v, fid * 3 + j, shell) for j in range(3)]
    Ps = [dr.gather(mi.Point3f, c.grid, ls * nV + a, shell) for a in As]
    up = sg * dr.dot(ctx.w, dr.cross(Ps[1] - Ps[0], Ps[2] - Ps[0])) > 0
    f1 = dr.gather(mi.UInt32, c.edge_f, fid * 2 + 0, hit & wall)
    f2 = dr.gather(mi.UInt32, c.edge_f, fid * 2 + 1, hit & wall)
    ref = dr.gather(mi.Point3f, c.grid, ls * nV + dr.gather(mi.UInt32, c.edge_opp, fid, hit & wall), hit & wall)
    n_w = dr.cross(P[1] - P[0], P[2] - P[0])
    to1 = dr.dot(ctx.w, n_w) * dr.dot(ref - P[0], n_w) > 0
    nf_ = dr.select(wall, dr.select(to1, f1, f2), fid)
    ns_ = dr.select(wall, ls, dr.select(up, ls, ls - 1))
    out = dr.select(wall, nf_ == NONE, up & (ls >= K - 1))
    near_f = dr.select(wall, dr.select(to1, f2, f1), fid)
    near_s = dr.select(wall, ls, dr.select(up, ls - 1, ls))
    near_safe = dr.gather(mi.Bool, c.safe, near_s * nf + near_f, hit & out & (near_f != NONE))
    walk_ok = dr.gather(mi.Bool, c.walk_ok, ns_ * nf + nf_, hit & ~out)
    mode = dr.select(out, dr.select(near_safe, mi.UInt32(OUTSIDE), mi.UInt32(QUERY)),
                     dr.select(walk_ok, mi.UInt32(WALK), mi.UInt32(QUERY)))
    return mode, nf_, ns_, out


def trace(ctx: Context, lane, st: Lane):
    """One Embree query for lanes outside the fur (envelope) or in unsafe / unknown places (fur
    mesh): record the crossing it finds and move the lane to the cell beyond.

    Parameters
    ----------
    ctx : Context
    lane : mi.UInt32
    st : Lane
        Changed in place.

    Examples
    --------
    >>> trace(ctx, lane, st)  # doctest: +SKIP
    """
    c = ctx.c
    mode = st.mode
    act = (mode == OUTSIDE) | (mode == QUERY)
    # 1. The query and the face it hit
    q, face = _query(ctx, st)
    # 2. Record the crossing (a real face, not through the ray's start vertex)
    P = [dr.gather(mi.Point3f, c.grid, x, q.hit) for x in face.gv]
    face.ng = dr.normalize(dr.cross(P[1] - P[0], P[2] - P[0]))
    rec = q.hit & (~face.fin | c.fins) & ctx.not_start(face.gv)
    od = crossing_od(ctx, face, rec)
    _eval_before_record(ctx, face.gv, face.bary, face.t, face.fin, face.ng, rec, od, q, P)
    record(ctx, st, lane, face, od, rec)
    # 3. The cell beyond the face
    mode_n, nf_, ns_, out = _cell_beyond(ctx, q, P)
    # 4. The lane's new state: walk on, query again (an unsafe face seen from outside: from the
    #    same start), or done (nothing hit)
    st.mode = dr.select(act, dr.select(q.hit, mode_n, dr.select(q.to_query, mi.UInt32(QUERY), mi.UInt32(DONE))), mode)
    st.t_cur = dr.select(q.to_query, q.t0, st.t_cur)
    st.f = dr.select(q.hit & ~out, nf_, st.f)
    st.s = dr.select(q.hit & ~out, ns_, st.s)
    st.t_cur = dr.select(q.hit, face.t, st.t_cur)
    st.t_q = dr.select(q.hit, face.t, st.t_q)
    st.qe = dr.select(q.outm, st.qe + 1, st.qe)
    st.qf = dr.select(q.qm, st.qf + 1, st.qf)


# ----------------------------------------------------------------------------- the loops
def cap_lanes(st: Lane, max_crossings):
    """Stop (DONE, ``capped``) the lanes that reached ``max_crossings`` (None: no cap).

    Parameters
    ----------
    st : Lane
        Changed in place.
    max_crossings : int or None

    Examples
    --------
    >>> cap_lanes(st, 3)  # doctest: +SKIP
    """
    if max_crossings is not None:
        cap = (st.mode != DONE) & (st.n >= max_crossings)
        st.capped = dr.select(cap, 1, st.capped)
        st.mode = dr.select(cap, mi.UInt32(DONE), st.mode)


def _query_past_budget(st: Lane, max_steps: int):
    """A walking lane past its step budget (``max_steps`` cell steps) goes on with Embree queries."""
    st.mode = dr.select((st.mode == WALK) & (st.steps >= max_steps), mi.UInt32(QUERY), st.mode)


def walk(ctx: Context, lane, st: Lane, max_steps: int) -> Lane:
    """Symbolic loop: walk every lane in mode WALK until it leaves the cells (one kernel).

    Parameters
    ----------
    ctx : Context
        The cell complex, its safety and the meshes of the march.
    lane : mi.UInt32
        The lanes' indices.
    st : Lane
        The lanes' state (the walking ones advance).
    max_steps : int
        A lane past this many steps goes on with Embree queries.

    Returns
    -------
    Lane

    Examples
    --------
    >>> st = walk(ctx, lane, st, 1 << 16)  # doctest: +SKIP
    """
    def body(st):
        # One cell step
        _step(ctx, st, lane, st.mode == WALK)
        st.steps = st.steps + 1
        _query_past_budget(st, max_steps)
        return (st,)

    return dr.while_loop((st,), lambda st: st.mode == WALK, body, label="furprt-walk")[0]


def combined(ctx: Context, lane, st: Lane, max_steps: int, max_crossings) -> Lane:
    """Symbolic loop doing both cell steps and Embree queries until every lane is done (one
    kernel: for the few lanes left after the bulk rounds, which would otherwise need many).

    Parameters
    ----------
    ctx : Context
    lane : mi.UInt32
    st : Lane
    max_steps : int
    max_crossings : int or None

    Returns
    -------
    Lane

    Examples
    --------
    >>> st = combined(ctx, lane, st, 1 << 16, None)  # doctest: +SKIP
    """
    def body(st):
        # One cell step of the walking lanes
        act = st.mode == WALK
        _step(ctx, st, lane, act)
        st.steps = dr.select(act, st.steps + 1, st.steps)
        _query_past_budget(st, max_steps)
        # One query of the lanes outside or in unsafe places
        trace(ctx, lane, st)
        cap_lanes(st, max_crossings)
        return (st,)

    return dr.while_loop((st,), lambda st: st.mode != DONE, body, label="furprt-march-tail")[0]


def locate(ctx: Context, lane, st: Lane, *, vertex, layer, active):
    """The first cell of rays starting at grid vertex (vertex, layer): the cell among those around
    the vertex that the ray leaves first (its faces through the vertex excluded).

    Parameters
    ----------
    ctx : Context
    lane : mi.UInt32
    st : Lane
        Changed in place (as :func:`leave_cell` does, and ``steps``).
    vertex, layer : mi.UInt32
    active : mi.Bool
        Lanes to locate (those whose vertex has only safe cells).

    Returns
    -------
    mi.UInt32
        The candidate cells tested per lane (0 where inactive).

    Examples
    --------
    >>> cand = locate(ctx, lane, st, vertex=vx, layer=ly, active=vs)  # doctest: +SKIP
    """
    c = ctx.c
    K = c.K
    n = dr.width(lane)
    off = dr.gather(mi.UInt32, c.ring_off, vertex)
    cnt = 2 * (dr.gather(mi.UInt32, c.ring_off, vertex + 1) - off)

    def body(j, best, bf, bs):
        # Candidate j: face j // 2 of the one-ring, the slab below (even) or above (odd) the layer
        f = dr.gather(mi.UInt32, c.ring_f, off + (j >> 1))
        s_i = mi.Int32(layer) - 1 + mi.Int32(j & 1)
        valid = (s_i >= 0) & (s_i <= K - 2)
        s = mi.UInt32(dr.maximum(s_i, 0))
        A = dr.gather(mi.UInt32, c.face_v, f * 3 + 0)
        B = dr.gather(mi.UInt32, c.face_v, f * 3 + 1)
        lv = dr.select(vertex == A, mi.UInt32(0), dr.select(vertex == B, mi.UInt32(1), mi.UInt32(2)))
        iv = mi.UInt32(layer - s) * 3 + mi.UInt32(lv)
        ex = cell_exit(c, ctx.o, ctx.w, f=f, s=s, t_min=mi.Float(0.0), skip_iv=iv, active=valid & active)
        # Kept if the ray leaves this cell nearer than the best so far
        better = valid & active & (ex.slot != NONE) & (ex.t < best.t)
        return j + 1, ex.where(better, best), dr.select(better, f, bf), dr.select(better, s, bs)

    z = lambda tp: dr.zeros(tp, n)
    _, best, f, s = dr.while_loop((z(mi.UInt32), CellExit.none(n), z(mi.UInt32), z(mi.UInt32)),
                                  lambda j, *_: j < cnt, body, label="furprt-locate")
    _eval_before_record(ctx, best, f, s)
    # Nothing found: a ray from the top layer has left the fur; any other asks Embree
    lost = dr.select(mi.UInt32(layer) == K - 1, mi.UInt32(OUTSIDE), mi.UInt32(QUERY))
    leave_cell(ctx, st, lane, best, f=f, s=s, active=active, lost=lost)
    st.steps = dr.select(active, st.steps + 1, st.steps)
    return dr.select(active, cnt, 0)
