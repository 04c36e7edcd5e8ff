"""The driver: rounds of the kernels over the lanes left, and the records pass.

A march runs the lanes in rounds: ``BULK_ROUNDS`` rounds of a walk kernel followed by one
Embree query per lane that needs one, then one combined kernel for the lanes left; finished
lanes are written out and the others compacted after every round. Per-crossing records are
written in a second pass at offsets from the first pass's counts: deterministic, grouped by ray,
in order along each ray.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ...jit import dr, mi
from ...model.optics import RAY_EPS
from .cells import fur_cells
from .kernels import Context, Records, cap_lanes, combined, locate, trace, walk
from .state import DONE, OUTSIDE, QUERY, Lane, gather_lanes

__all__ = ["march", "Crossings", "MarchResult", "BULK_ROUNDS"]

#: Rounds of separate walk and query kernels before the lanes left finish in one combined loop.
BULK_ROUNDS = 3


@dataclass
class Crossings:
    """Per-crossing records (numpy), grouped by ray and in order along each ray.

    Parameters
    ----------
    lane : np.ndarray
        (R,) ray index of each crossing.
    gv : np.ndarray
        (R, 3) grid vertices (layer * V + base vertex) of the crossed triangle.
    bary : np.ndarray
        (R, 3) barycentrics of the crossing on them.
    t : np.ndarray
        (R,) distance along the ray from its origin.
    od_before, od : np.ndarray
        (R,) optical depth (without alpha) before the crossing, and of the crossing itself.
    fin : np.ndarray
        (R,) bool: a fin crossing.

    Examples
    --------
    >>> r = march(g, o, w, records=True)   # doctest: +SKIP
    >>> r.records.t[r.records.lane == 0]   # doctest: +SKIP
    """
    lane: np.ndarray        # (R,) ray index
    gv: np.ndarray          # (R, 3) grid vertices (layer * V + base vertex) of the crossed triangle
    bary: np.ndarray        # (R, 3) barycentrics of the crossing on those vertices
    t: np.ndarray           # (R,) distance along the ray from its origin
    od_before: np.ndarray   # (R,) optical depth accumulated before the crossing (without alpha)
    od: np.ndarray          # (R,) optical depth of the crossing itself
    fin: np.ndarray         # (R,) bool: a fin crossing


@dataclass
class MarchResult:
    """What :func:`march` returns.

    Parameters
    ----------
    tau : mi.Float
        Total optical depth (without alpha) per ray, 0 where inactive.
    count : mi.UInt32
        Crossings per ray (those of optical depth > 0, with ``dense_only``).
    records : Crossings or None
        The crossings, with ``records=True``.
    stats : dict
        Counters of the march (``envelope_queries``, ``fur_queries``, ``truncated``, ...).

    Examples
    --------
    >>> r = march(g, o, w)          # doctest: +SKIP
    >>> r.stats["truncated"]        # doctest: +SKIP
    0
    """
    tau: object             # mi.Float per ray: total optical depth (0 where inactive)
    count: object           # mi.UInt32 per ray: number of crossings
    records: Crossings | None
    stats: dict


def march(g, o, w, tmax=None, active=None, *, vertex=None, layer=None, records: bool = False,
          max_crossings: int | None = None, max_steps: int = 1 << 16, index_dtype=np.int64,
          dense_only: bool = False) -> MarchResult:
    """Every fur crossing along rays (o, w) up to tmax.

    Parameters
    ----------
    g : FurGeometry
    o, w : mi.Point3f, mi.Vector3f
        Ray origins and unit directions (one per lane).
    tmax : mi.Float, optional
        Crossings at t >= tmax are not counted (the skin hit); default infinity.
    active : mi.Bool, optional
        Lanes to march (others get tau 0, no records).
    vertex, layer : mi.UInt32, optional
        When every ray starts at fur-grid vertex (layer, vertex) (offset along w by at most
        ``RAY_EPS * d``): its first cell is found among that vertex's cells, not by Embree.
    records : bool
        Also return every crossing (:class:`Crossings`).
    max_crossings : int, optional
        A cap on the crossings of one ray; rays that reach it are counted in
        ``stats['truncated']``. Default: none (march until no fur is hit).
    max_steps : int
        Cell steps after which a lane continues with Embree queries (not a cap: counted in
        ``stats['walk_budget']``).
    index_dtype : numpy dtype
        dtype of the records' ``lane`` and ``gv``: int64 (default), or ``np.uint32`` for views of
        the marcher's own buffers without a copy (the bounce pass: two fewer record-size arrays).
    dense_only : bool
        Count and record only crossings of optical depth > 0, which the bounce pass asks for (the
        others add nothing to tau; a tenth are left on the bunny). Not with ``max_crossings``.

    Returns
    -------
    MarchResult
        ``tau`` (optical depth without alpha), ``count`` (crossings per lane), ``records`` and
        ``stats`` (walk steps, locate candidates, envelope and fur-mesh queries, rounds, truncated).

    Raises
    ------
    RuntimeError
        The records pass found other crossings than the counting pass (a marcher bug).
    ValueError
        ``dense_only`` with ``max_crossings``.

    Examples
    --------
    >>> r = march(g, o, w, tmax, vis, vertex=vx, layer=ly, records=True)  # doctest: +SKIP
    >>> int(dr.sum(r.count)[0]) == len(r.records.lane)                     # doctest: +SKIP
    True
    """
    _check_dense(dense_only, max_crossings)
    c, n_all = fur_cells(g), dr.width(o)
    tmax = dr.full(mi.Float, dr.inf, n_all) if tmax is None else tmax
    active = dr.full(mi.Bool, True, n_all) if active is None else active
    eps, stats = float(RAY_EPS * g.d), _stats(c, active)
    rays, limits = (o, w, tmax, active, vertex, layer, bool(dense_only)), (max_crossings, max_steps)
    tau, count = _run(g, c, rays, eps=eps, rec=None, limits=limits, stats=stats)
    recs = _records_pass(g, c, rays, count, eps=eps, limits=limits, stats=stats, dtype=index_dtype) if records else None
    return MarchResult(tau, count, recs, stats)


def _stats(c, active) -> dict:
    """The march's counters, zero, and what the cell complex tells."""
    return dict(rays=int(dr.count(active)[0]), walk_steps=0, locate_candidates=0, envelope_queries=0,
                fur_queries=0, rounds=0, truncated=0, unsafe_cells=c.n_unsafe, unsafe_walked=c.n_walk_unsafe,
                walk_budget=0, time_locate_s=0.0, time_walk_s=0.0, time_trace_s=0.0, time_tail_s=0.0)


def _check_dense(dense_only: bool, max_crossings):
    """Refuse ``dense_only`` (a count of the crossings of od > 0) with ``max_crossings`` (a cap on all)."""
    if dense_only and max_crossings is not None:
        raise ValueError(f"march: dense_only counts only crossings of optical depth > 0; max_crossings = "
                         f"{max_crossings} caps every crossing: give one of them")


def _records_pass(g, c, rays, count, *, eps, limits, stats, dtype=np.int64) -> Crossings:
    """The crossings again, written at offsets from the counting pass's ``count``, marched only on the
    lanes that have some (the same records: most of a bounce pass's rays have no crossing of
    optical depth > 0)."""
    n_all = dr.width(rays[0])
    total = int(dr.sum(count)[0]) if n_all else 0
    if total == 0:          # (no crossing to write: Dr.Jit refuses a scatter into an empty buffer)
        f = np.zeros(0, np.float32)
        return Crossings(np.zeros(0, dtype), np.zeros((0, 3), dtype), np.zeros((0, 3), np.float32), f, f.copy(),
                         f.copy(), np.zeros(0, bool))
    R = Records.empty(dr.prefix_sum(count) if n_all else count, total)
    o, w, tmax, active, vertex, layer, dense_only = rays
    some = (o, w, tmax, mi.Bool(active) & (count > 0), vertex, layer, dense_only)   # (a lane of none writes none)
    _, count2 = _run(g, c, some, eps=eps, rec=R, limits=limits, stats=dict(stats))
    if not dr.all(count2 == count):
        raise RuntimeError("fur marcher: the records pass found other crossings than the counting pass")
    return Crossings(np.asarray(R.lane).astype(dtype, copy=False),
                     np.asarray(R.gv).reshape(-1, 3).astype(dtype, copy=False),
                     np.asarray(R.bary).reshape(-1, 3), np.asarray(R.t), np.asarray(R.od_before),
                     np.asarray(R.od), np.asarray(R.fin))


def _start(g, c, rays, eps, rec, stats):
    """(ctx, lane, st) of the active rays (None if there are none): the first mode of each lane,
    and (rays from grid vertices) the first cell found around the vertex."""
    o, w, tmax, active, vertex, layer, dense_only = rays
    n_all = dr.width(o)
    lane = dr.compress(mi.Bool(active) | dr.zeros(mi.Bool, n_all))
    if dr.width(lane) == 0:
        return None
    sgv = None
    if vertex is not None:
        sgv = dr.gather(mi.UInt32, layer, lane) * c.nV + dr.gather(mi.UInt32, vertex, lane)
    ctx = Context(g, c, mi.Point3f(dr.gather(type(o), o, lane)), mi.Vector3f(dr.gather(type(w), w, lane)),
                  dr.gather(mi.Float, tmax, lane), eps, rec=rec, start_gv=sgv, dense_only=dense_only)
    # a ray from outside the fur's box enters it through the envelope; any other asks the fur mesh
    out_box = dr.any((ctx.o < c.box_lo) | (ctx.o > c.box_hi))
    st = Lane.start(dr.select(out_box, mi.UInt32(OUTSIDE), mi.UInt32(QUERY)), eps)
    if vertex is not None:
        vx = dr.gather(mi.UInt32, vertex, lane)
        ly = dr.gather(mi.UInt32, layer, lane)
        vs = dr.gather(mi.Bool, c.vsafe, ly * c.nV + vx)
        t_ = time.perf_counter()
        cand = locate(ctx, lane, st, vertex=vx, layer=ly, active=vs)
        dr.eval(st)
        dr.sync_thread()
        stats["time_locate_s"] += time.perf_counter() - t_
        stats["locate_candidates"] += int(dr.sum(cand)[0])
    return ctx, lane, st


def _round(ctx, lane, st, bulk: int, limits, stats) -> Lane:
    """One round: a walk kernel then one query per lane that needs one (bulk rounds), or one
    combined kernel to the end (the lanes left)."""
    max_crossings, max_steps = limits
    t_ = time.perf_counter()
    if bulk < BULK_ROUNDS:
        st = walk(ctx, lane, st, max_steps)
        dr.eval(st)
        dr.sync_thread()
        t1_ = time.perf_counter()
        trace(ctx, lane, st)
        cap_lanes(st, max_crossings)
        dr.eval(st)
        dr.sync_thread()
        stats["time_walk_s"] += t1_ - t_
        stats["time_trace_s"] += time.perf_counter() - t1_
    else:
        st = combined(ctx, lane, st, max_steps, max_crossings)
        dr.eval(st)
        dr.sync_thread()
        stats["time_tail_s"] += time.perf_counter() - t_
    stats["rounds"] += 1
    return st


def _run(g, c, rays, *, eps, rec, limits, stats):
    """(tau, count) of every ray (0 where inactive): rounds until every lane is done."""
    n_all = dr.width(rays[0])
    tau_all = dr.zeros(mi.Float, n_all)
    cnt_all = dr.zeros(mi.UInt32, n_all)
    started = _start(g, c, rays, eps, rec, stats)
    if started is None:
        return tau_all, cnt_all
    ctx, lane, st = started
    bulk = 0
    while True:
        st = _round(ctx, lane, st, bulk, limits, stats)
        bulk += 1
        done = st.mode == DONE
        if dr.any(done):
            # the finished lanes written out, the others compacted
            dr.scatter(tau_all, st.tau, lane, done)
            dr.scatter(cnt_all, st.n, lane, done)
            for k_, key in (("walk_steps", "steps"), ("envelope_queries", "qe"), ("fur_queries", "qf"),
                            ("truncated", "capped")):
                stats[k_] += int(dr.sum(dr.select(done, getattr(st, key), 0))[0])
            keep = dr.compress(~done)
            if dr.width(keep) == 0:
                break
            lane = dr.gather(mi.UInt32, lane, keep)
            st = gather_lanes(st, keep)
            ctx = ctx.keep(keep)
            dr.eval(st, lane, ctx.o, ctx.w, ctx.tmax, ctx.start_gv)
    dr.eval(tau_all, cnt_all)
    return tau_all, cnt_all
