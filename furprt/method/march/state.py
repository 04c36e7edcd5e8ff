"""The marcher's typed structs: the lane state of the symbolic loops, a cell exit, a crossing.

:class:`Lane` is a Dr.Jit PyTree (a dataclass of Dr.Jit arrays), the loop state of every
``dr.while_loop`` of the kernels, as ``groundtruth/furpath.py``'s ``_Walk`` is there.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

from ...jit import dr, mi
from .table import NONE

__all__ = ["WALK", "OUTSIDE", "QUERY", "DONE", "Lane", "CellExit", "FaceHit", "gather_lanes"]

#: Lane modes: walking the cells; outside the fur (next: an envelope query); in an unsafe or
#: unknown place (next: a fur-mesh query); finished.
WALK, OUTSIDE, QUERY, DONE = 0, 1, 2, 3


@dataclass
class Lane:
    """Loop state of one ray of a march.

    Parameters
    ----------
    mode : mi.UInt32
        WALK, OUTSIDE, QUERY or DONE.
    f, s : mi.UInt32
        The current cell: base face ``f``, slab ``s`` (between layers s and s + 1).
    t_cur, t_last, t_q : mi.Float
        Distance reached, of the last recorded crossing, of the last query's hit.
    tau : mi.Float
        Optical depth so far (without alpha).
    n, steps, qe, qf : mi.UInt32
        Crossings recorded, cell steps, envelope and fur-mesh queries.
    capped : mi.UInt32
        1 where stopped by ``max_crossings``.

    Examples
    --------
    >>> st = Lane.start(dr.full(mi.UInt32, QUERY, 4), eps=1e-5)  # doctest: +SKIP
    """
    mode: mi.UInt32       # WALK, OUTSIDE, QUERY or DONE
    f: mi.UInt32          # the current cell (f, s): base face ...
    s: mi.UInt32          # ... and slab (between layers s and s + 1)
    t_cur: mi.Float       # distance reached along the ray
    t_last: mi.Float      # distance of the last recorded crossing
    tau: mi.Float         # optical depth so far (without alpha)
    n: mi.UInt32          # crossings recorded
    steps: mi.UInt32      # cell steps (walk budget)
    t_q: mi.Float         # distance of the last query's hit (queries always advance past it)
    qe: mi.UInt32         # envelope queries
    qf: mi.UInt32         # fur-mesh queries
    capped: mi.UInt32     # 1: stopped by max_crossings

    @staticmethod
    def start(mode, eps: float) -> "Lane":
        """The state of lanes before their first step.

        Parameters
        ----------
        mode : mi.UInt32
            Each lane's first mode (OUTSIDE or QUERY).
        eps : float
            The continuation offset (the first crossing may lie at t = 0).

        Returns
        -------
        Lane

        Examples
        --------
        >>> st = Lane.start(dr.full(mi.UInt32, QUERY, 4), 1e-5)  # doctest: +SKIP
        """
        n = dr.width(mode)
        z = lambda tp: dr.zeros(tp, n)
        return Lane(mode=mode, f=z(mi.UInt32), s=z(mi.UInt32), t_cur=z(mi.Float), t_last=dr.full(mi.Float, -eps, n),
                    tau=z(mi.Float), n=z(mi.UInt32), steps=z(mi.UInt32), t_q=dr.full(mi.Float, -dr.inf, n),
                    qe=z(mi.UInt32), qf=z(mi.UInt32), capped=z(mi.UInt32))


@dataclass
class CellExit:
    """The face through which a ray leaves a cell (:func:`.kernels.cell_exit`).

    Parameters
    ----------
    t : mi.Float
        Distance along the ray (inf: none).
    slot : mi.UInt32
        The face: 0 bottom, 1 top, 2.. walls; NONE where none was found.
    u, v : mi.Float
        Barycentrics on the face's cell vertices 1 and 2.
    e1, e2 : mi.Vector3f
        The face's edges from its vertex 0.
    A, B, C : mi.UInt32
        The cell's sorted base-face vertices.

    Examples
    --------
    >>> ex = CellExit.none(8)  # doctest: +SKIP
    """
    t: mi.Float           # distance along the ray (inf: none)
    slot: mi.UInt32       # the face (0 bottom, 1 top, 2.. walls; NONE: none found)
    u: mi.Float           # barycentrics on the face's cell vertices 1 and 2
    v: mi.Float
    e1: mi.Vector3f       # the face's edges (vertex 1 - vertex 0, vertex 2 - vertex 0)
    e2: mi.Vector3f
    A: mi.UInt32          # the cell's sorted base-face vertices
    B: mi.UInt32
    C: mi.UInt32

    @staticmethod
    def none(n: int) -> "CellExit":
        """n lanes with no exit found (t = inf, slot NONE).

        Parameters
        ----------
        n : int

        Returns
        -------
        CellExit

        Examples
        --------
        >>> CellExit.none(4).slot  # doctest: +SKIP
        [4294967295, 4294967295, 4294967295, 4294967295]
        """
        z = lambda tp: dr.zeros(tp, n)
        return CellExit(t=dr.full(mi.Float, dr.inf, n), slot=dr.full(mi.UInt32, NONE, n), u=z(mi.Float),
                        v=z(mi.Float), e1=z(mi.Vector3f), e2=z(mi.Vector3f), A=z(mi.UInt32), B=z(mi.UInt32),
                        C=z(mi.UInt32))

    def where(self, m, other: "CellExit") -> "CellExit":
        """This exit where ``m``, ``other`` elsewhere (field by field).

        Parameters
        ----------
        m : mi.Bool
        other : CellExit

        Returns
        -------
        CellExit

        Examples
        --------
        >>> best = ex.where(ex.t < best.t, best)  # doctest: +SKIP
        """
        return CellExit(**{k.name: dr.select(m, getattr(self, k.name), getattr(other, k.name)) for k in fields(self)})


@dataclass
class FaceHit:
    """A fur triangle a ray crosses: grid vertices, barycentrics on them, geometric normal,
    distance (plain Python container, not loop state).

    Parameters
    ----------
    gv : list of 3 mi.UInt32
        Grid vertices.
    bary : list of 3 mi.Float
        Barycentrics on them.
    ng : mi.Vector3f
        Geometric normal.
    t : mi.Float
        Distance along the ray.
    fin : mi.Bool
        A wall (fin) triangle.

    Examples
    --------
    >>> FaceHit(gv=[a, b, c], bary=[1 - u - v, u, v], ng=n, t=t, fin=wall)  # doctest: +SKIP
    """
    gv: list              # 3 x mi.UInt32 grid vertices
    bary: list            # 3 x mi.Float
    ng: mi.Vector3f       # geometric normal (normalised where a crossing is recorded)
    t: mi.Float
    fin: mi.Bool          # a wall (fin) triangle


def gather_lanes(st, keep):
    """The state ``st`` (a dataclass of Dr.Jit arrays) of lanes ``keep``.

    Parameters
    ----------
    st : Lane
    keep : mi.UInt32
        Lane indices.

    Returns
    -------
    Lane

    Examples
    --------
    >>> st = gather_lanes(st, dr.compress(st.mode != DONE))  # doctest: +SKIP
    """
    return type(st)(**{k.name: dr.gather(type(getattr(st, k.name)), getattr(st, k.name), keep) for k in fields(st)})
