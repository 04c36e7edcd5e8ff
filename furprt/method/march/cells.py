"""The fur's cell complex: topology, envelope and safety as Dr.Jit buffers, built once per geometry.

Cell (f, s) is the slab between layers s and s + 1 over base face f (see ``table.py``). A ray
from a mesh vertex finds its first cell among the cells around the vertex (the one-ring); a ray
that left the fur through the top shell or an open boundary asks Embree for the next crossing
of the *envelope* (top shell, boundary walls, and every face of an unsafe cell: with folds,
inner layers can stick out of the top shell); a ray starting outside the box around every cell
starts outside the fur.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import InputError
from ...jit import mi
from ...model.geometry import FIN_TRIANGLES, mi_mesh
from .analysis import CellArrays, cell_analysis
from .table import NONE, cell_table

__all__ = ["CellComplex", "build_cells", "fur_cells", "kept_cells", "use_cells"]


def _u32(a):
    """A Dr.Jit UInt32 buffer of an int array (negative entries: NONE)."""
    return mi.UInt32(np.where(np.asarray(a) < 0, NONE, np.asarray(a)).astype(np.uint32).ravel())


@dataclass
class CellComplex:
    """The fur's cell complex (numpy arrays ``*_np`` and Dr.Jit buffers read by the kernels).

    Attributes
    ----------
    K, nV, nf, nE : int
        Layers, base vertices, base faces, base edges.
    fins : bool
        Wall triangles are real crossings (the scene has fins); else virtual walls.
    n_shell : int
        Number of shell triangles of the fur mesh (its prims before the fins).
    arrays : CellArrays
        What the safety analysis read.
    grid_np, Fs, safe_np, env_gv_np : np.ndarray
        Grid positions (K, nV, 3) float32; sorted base faces (nf, 3); safe cells (K - 1, nf);
        the envelope's triangles as grid vertices.
    grid, heights, sigma : mi.Float
        Grid positions (flat), layer heights, face orientation signs.
    face_v, face_nb, edge_f, edge_opp, ring_off, ring_f, T_gv, env_gv, env_code : mi.UInt32
        Sorted face vertices, the face beyond each wall (NONE: boundary), each edge's faces, the
        third vertex of an edge's first face, vertex one-rings (CSR), fur-prim grid vertices,
        the envelope's grid vertices and (kind: 0 shell, 1 wall, 2 unsafe face; id; layer;
        half) codes.
    envelope : mi.Scene
        The envelope as its own Mitsuba scene.
    safe, walk_ok, vsafe : mi.Bool
        Safe cells; cells walked (safe, or unsafe and positive with a short intruder list);
        grid vertices all of whose cells are safe.
    int_off, int_prim : mi.UInt32
        The intruder lists (CSR over cells; one pad entry so that it is never empty).
    n_unsafe, n_walk_unsafe : int
        Unsafe cells, and those of them walked.
    box_lo, box_hi : mi.Point3f
        A box around every cell.
    analysis : dict
        ``key``, ``cached``, ``time_s`` of the safety analysis.

    Examples
    --------
    >>> from furprt.model.geometry import build_geometry   # doctest: +SKIP
    >>> c = fur_cells(build_geometry(scene))                # doctest: +SKIP
    >>> c.safe_np.shape == (c.K - 1, c.nf)                  # doctest: +SKIP
    True
    """
    K: int
    nV: int
    nf: int
    nE: int
    fins: bool
    n_shell: int
    arrays: CellArrays
    grid_np: np.ndarray
    Fs: np.ndarray
    safe_np: np.ndarray
    env_gv_np: np.ndarray
    grid: object
    heights: object
    sigma: object
    face_v: object
    face_nb: object
    edge_f: object
    edge_opp: object
    ring_off: object
    ring_f: object
    T_gv: object
    env_gv: object
    env_code: object
    envelope: object
    safe: object
    walk_ok: object
    vsafe: object
    int_off: object
    int_prim: object
    n_unsafe: int
    n_walk_unsafe: int
    box_lo: object
    box_hi: object
    analysis: dict


def _topology(F, V, N, E):
    """(Fs, sigma, nb, edge_f, opp): sorted faces, their orientation signs, the neighbour across
    each of the walls AB, BC, AC (-1: none), each edge's two faces (-1: none), and the third
    vertex of each edge's first face (the side reference of a wall)."""
    nV, nf, nE = len(V), len(F), len(E)
    Fs = np.sort(F, 1)
    ns = np.cross(V[Fs[:, 1]] - V[Fs[:, 0]], V[Fs[:, 2]] - V[Fs[:, 0]])
    sigma = np.where(np.einsum("ij,ij->i", ns, N[Fs].sum(1)) >= 0, 1.0, -1.0)
    key = E[:, 0] * nV + E[:, 1]
    pairs = ((0, 1), (1, 2), (0, 2))
    fe = np.stack([np.searchsorted(key, Fs[:, a] * nV + Fs[:, b]) for a, b in pairs], 1)   # (nf, 3)
    assert np.all(key[fe] == np.stack([Fs[:, a] * nV + Fs[:, b] for a, b in pairs], 1))
    edge_f = np.full((nE, 2), -1, np.int64)
    cnt = np.zeros(nE, np.int64)
    for q in range(3):
        for f in range(nf):
            e = fe[f, q]
            if cnt[e] < 2:
                edge_f[e, cnt[e]] = f
            cnt[e] += 1
    if np.any(cnt > 2):
        raise InputError(f"mesh has {int(np.sum(cnt > 2))} non-manifold edges (more than two faces): "
                         "the fur marcher needs a manifold mesh")
    nb = np.where(edge_f[fe, 0] == np.arange(nf)[:, None], edge_f[fe, 1], edge_f[fe, 0])
    opp = np.array([[v for v in Fs[edge_f[e, 0]] if v not in E[e]][0] for e in range(nE)], np.int64)
    return Fs, sigma, nb, edge_f, opp


def _rings(Fs, nV):
    """(offsets (nV + 1,), faces): the faces around every vertex (CSR, by vertex then face)."""
    nf = len(Fs)
    vf = np.concatenate([np.stack([Fs[:, i], np.arange(nf)], 1) for i in range(3)])
    vf = vf[np.lexsort((vf[:, 1], vf[:, 0]))]
    ring_off = np.zeros(nV + 1, np.int64)
    np.add.at(ring_off, vf[:, 0] + 1, 1)
    return np.cumsum(ring_off), vf[:, 1]


def _envelope(a: CellArrays, F, edge_f, safe):
    """(grid vertices (n, 3), codes (n, 4)) of the envelope: the top shell (base order, as the
    fur mesh), the walls of boundary edges, and every face of an unsafe cell."""
    K, nV, nf, E = a.K, a.nV, a.nf, a.edges
    bE = np.nonzero(edge_f[:, 1] < 0)[0]
    env_gv = [(K - 1) * nV + F]
    env_code = [np.stack([np.zeros(nf), np.arange(nf), np.full(nf, K - 1), np.zeros(nf)], 1)]
    for s in range(K - 1):
        for half, t in enumerate(FIN_TRIANGLES):
            env_gv.append(np.stack([(s + dk) * nV + E[bE, end] for end, dk in t], 1))
            m = len(bE)
            env_code.append(np.stack([np.ones(m), bE, np.full(m, s), np.full(m, half)], 1))
    us, uf = np.nonzero(~safe)
    Fs = a.faces
    cvu = np.concatenate([us[:, None] * nV + Fs[uf], (us[:, None] + 1) * nV + Fs[uf]], 1)
    ufaces = np.unique(np.sort(np.concatenate([cvu[:, list(t)] for t in cell_table().faces]), 1), axis=0)
    env_gv.append(ufaces)
    env_code.append(np.stack([np.full(len(ufaces), 2), np.zeros(len(ufaces)), np.zeros(len(ufaces)),
                              np.zeros(len(ufaces))], 1))
    return np.concatenate(env_gv).astype(np.int64), np.concatenate(env_code).astype(np.int64)


def _envelope_scene(grid, env_gv):
    """The envelope's triangles as their own Mitsuba scene."""
    Pm = grid.reshape(-1, 3)[env_gv.ravel()]
    mesh = mi_mesh("envelope", Pm, np.zeros_like(Pm) + [0, 0, 1], np.arange(3 * len(env_gv)).reshape(-1, 3))
    return mi.load_dict({"type": "scene", "envelope": mesh})


def _vertex_safe(Fs, safe, K, nV):
    """(K * nV,) bool: grid vertices all of whose cells are safe (rays from them find their
    first cell locally)."""
    vsafe = np.ones((K, nV), bool)
    for s_ in range(K - 1):
        vv = Fs[~safe[s_]].ravel()
        vsafe[s_, vv] = False
        vsafe[s_ + 1, vv] = False
    return vsafe.ravel()


def _box(grid):
    """(lo, hi) mi.Point3f: the box around every grid point, padded by 1e-3 of its size."""
    gf = grid.reshape(-1, 3)
    pad = 1e-3 * float(np.max(gf.max(0) - gf.min(0)))
    return mi.Point3f(*[float(x) for x in gf.min(0) - pad]), mi.Point3f(*[float(x) for x in gf.max(0) + pad])


def _arrays(g):
    """(CellArrays, F, edge_f, nb, opp, ring (off, faces)) of a geometry."""
    F = np.asarray(g.base.F, np.int64)
    V, N = np.asarray(g.base.V, np.float64), np.asarray(g.base.N, np.float64)
    E = np.asarray(g.edges, np.int64)
    K, nV = g.K, len(V)
    # grid positions: exactly the float32 vertices of the Mitsuba fur mesh (layer 0 = the skin)
    grid = np.stack([(V + g.heights[k] * N) for k in range(K)]).astype(np.float32)   # (K, nV, 3)
    Fs, sigma, nb, edge_f, opp = _topology(F, V, N, E)
    # fur-mesh prim -> grid vertices (for Embree hits and the intruder lists)
    T_gv = (np.asarray(g.layer, np.int64) * nV + np.asarray(g.vbase, np.int64))[np.asarray(g.T)]
    # every cell's six grid vertices: (K - 1, nf, 6), layer s then s + 1, each A < B < C
    s_ = np.arange(K - 1)[:, None, None]
    cell_v = np.concatenate([s_ * nV + Fs[None], (s_ + 1) * nV + Fs[None]], 2)
    a = CellArrays(grid, Fs, sigma, E, T_gv, cell_v, bool(g.fins), int(g.n_shell_faces))
    return a, F, edge_f, nb, opp, _rings(Fs, nV)


def build_cells(g, *, cache: bool = True, max_intruders: int | None = None) -> CellComplex:
    """Build the cell complex of a geometry (not kept on it: see :func:`fur_cells`).

    Parameters
    ----------
    g : FurGeometry
        A manifold base mesh's fur geometry.
    cache : bool
        Read and write the safety analysis's disk cache (see :func:`.analysis.cell_analysis`).
    max_intruders : int, optional
        The intruder-list cap (default ``analysis.MAX_INTRUDERS``; 0: the marcher that sends
        every unsafe cell to Embree).

    Returns
    -------
    CellComplex

    Raises
    ------
    InputError
        The base mesh has non-manifold edges.

    Examples
    --------
    >>> prev = build_cells(g, cache=False, max_intruders=0)  # doctest: +SKIP
    """
    a, F, edge_f, nb, opp, (ring_off, ring_f) = _arrays(g)
    an = cell_analysis(a, cache=cache, max_intruders=max_intruders)
    env_gv, env_code = _envelope(a, F, edge_f, an.safe)
    lo, hi = _box(a.grid)
    return CellComplex(
        K=a.K, nV=a.nV, nf=a.nf, nE=len(a.edges), fins=a.fins, n_shell=a.n_shell, arrays=a,
        grid_np=a.grid, Fs=a.faces, safe_np=an.safe, env_gv_np=env_gv,
        grid=mi.Float(a.grid.ravel()), heights=mi.Float(np.asarray(g.heights, np.float32)),
        sigma=mi.Float(a.sigma.astype(np.float32)), face_v=_u32(a.faces), face_nb=_u32(nb),
        edge_f=_u32(edge_f), edge_opp=_u32(opp), ring_off=_u32(ring_off), ring_f=_u32(ring_f),
        T_gv=_u32(a.prim_gv), env_gv=_u32(env_gv), env_code=_u32(env_code),
        envelope=_envelope_scene(a.grid, env_gv), safe=mi.Bool(an.safe.ravel()),
        # unsafe cells that are positive are walked too, testing the fur triangles that enter them
        walk_ok=mi.Bool(an.safe.ravel() | an.walked), vsafe=mi.Bool(_vertex_safe(a.faces, an.safe, a.K, a.nV)),
        int_off=_u32(an.offsets), int_prim=_u32(np.append(an.prims, 0)),     # (one pad entry: never empty)
        n_unsafe=int(np.sum(~an.safe)), n_walk_unsafe=int(np.sum(an.walked)), box_lo=lo, box_hi=hi,
        analysis=an.info)


def fur_cells(g, *, cache: bool = True) -> CellComplex:
    """The cell complex of a geometry (built once and kept on it).

    Its slow part, which cells are safe and which fur triangles enter the others (seconds on
    the bunny), is kept in the disk cache (``furprt.cache``, kind ``cells``) under a hash of
    everything it depends on.

    Parameters
    ----------
    g : FurGeometry
    cache : bool
        False computes the analysis and leaves the cache alone (when the complex is built here).

    Returns
    -------
    CellComplex
        The complex every :func:`~furprt.method.march.march` on ``g`` walks.

    Examples
    --------
    >>> fur_cells(g) is fur_cells(g)  # doctest: +SKIP
    True
    """
    c = getattr(g, "_march_cells", None)
    if c is None:
        c = build_cells(g, cache=cache)
        g._march_cells = c
    return c


def use_cells(g, cells: CellComplex | None) -> CellComplex | None:
    """Make ``cells`` the complex that marches on ``g`` walk (None: build it again when needed).

    Parameters
    ----------
    g : FurGeometry
    cells : CellComplex or None
        A complex of this geometry (from :func:`build_cells`), e.g. with another list cap.

    Returns
    -------
    CellComplex or None
        The complex kept on ``g`` before.

    Examples
    --------
    >>> keep = use_cells(g, build_cells(g, cache=False, max_intruders=0))  # doctest: +SKIP
    >>> _ = use_cells(g, keep)                                              # doctest: +SKIP
    """
    prev = getattr(g, "_march_cells", None)
    g._march_cells = cells
    return prev


def kept_cells(g) -> CellComplex | None:
    """The complex kept on ``g`` (None while no march has built it).

    Parameters
    ----------
    g : FurGeometry

    Returns
    -------
    CellComplex or None

    Examples
    --------
    >>> kept_cells(g) is None or kept_cells(g) is fur_cells(g)  # doctest: +SKIP
    True
    """
    return getattr(g, "_march_cells", None)
