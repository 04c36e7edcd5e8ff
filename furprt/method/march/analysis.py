"""The safety analysis of the cell complex and its disk cache.

A cell is *safe* when its tetrahedra are positively oriented and no edge of the complex crosses
one of its faces (checked once per geometry with Embree segment queries): then no other triangle
can lie inside it and the walk is exact. Where the shells fold (concave regions tighter than the
fur length, fur of two parts of the mesh interpenetrating) cells are unsafe. An unsafe cell whose
tetrahedra are still positive is walked all the same, with the fur triangles that enter it
(:func:`intruder_lists`) tested at every step; inverted cells, and cells entered by more than
``max_intruders`` triangles, fall back to Embree queries.

Everything here takes numpy arrays (:class:`CellArrays`), not the complex, so that the complex
(``cells.py``) imports this module and never the reverse.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ...jit import mi
from ...model.geometry import mi_mesh
from .table import cell_table

__all__ = ["MAX_INTRUDERS", "ANALYSIS_VERSION", "CellArrays", "Analysis", "cell_analysis", "analysis_key",
           "safe_cells", "intruder_lists", "sat_overlap", "transversal"]

#: Unsafe (positive) cells with at most this many fur triangles entering them are walked with
#: those triangles tested at every step; the others fall back to Embree queries (0: none
#: walked, the previous marcher). Tuned on the bunny's paper configuration, one process: 0
#: 7.05 s, 16: 5.65 s, 32: 5.32 s, no limit: 5.78 s; alternately with 0 in the recorded run, 32
#: is 1.15x faster there and 0.93x (slower) with all 16 layers (benchmarks/results/prt.notes.md).
MAX_INTRUDERS = 32
#: Part of the cell cache's key, with the source of every function the analysis runs: bump it
#: when the analysis changes through something else (a helper of another module).
ANALYSIS_VERSION = 2


@dataclass
class CellArrays:
    """What the analysis reads of a cell complex (numpy arrays, float32 positions as Mitsuba's).

    Attributes
    ----------
    grid : np.ndarray
        (K, nV, 3) float32 grid positions (layer k of base vertex v), the fur mesh's vertices.
    faces : np.ndarray
        (nf, 3) base faces with their vertices sorted.
    sigma : np.ndarray
        (nf,) +1 / -1: whether the sorted face is counter-clockwise seen along the normals.
    edges : np.ndarray
        (nE, 2) base edges (sorted pairs, sorted by ``a * nV + b``).
    prim_gv : np.ndarray
        (n_prims, 3) grid vertices of every fur-mesh triangle, in the mesh's order.
    cell_v : np.ndarray
        (K - 1, nf, 6) the six grid vertices of every cell (layer s then s + 1, each A < B < C).
    fins, n_shell : bool, int
        Whether the fur mesh has fins; its number of shell triangles (part of the cache key).

    Examples
    --------
    >>> from furprt.method.march import fur_cells  # doctest: +SKIP
    >>> fur_cells(g).arrays.cell_v.shape            # doctest: +SKIP
    (15, 1996, 6)
    """
    grid: np.ndarray
    faces: np.ndarray
    sigma: np.ndarray
    edges: np.ndarray
    prim_gv: np.ndarray
    cell_v: np.ndarray
    fins: bool
    n_shell: int

    @property
    def K(self) -> int:
        """Number of layers."""
        return self.grid.shape[0]

    @property
    def nV(self) -> int:
        """Number of base vertices."""
        return self.grid.shape[1]

    @property
    def nf(self) -> int:
        """Number of base faces."""
        return len(self.faces)


@dataclass
class Analysis:
    """The result of :func:`cell_analysis`.

    Attributes
    ----------
    safe : np.ndarray
        (K - 1, nf) bool: the safe cells.
    walked : np.ndarray
        (cells,) bool: the unsafe cells walked with their intruder lists.
    offsets, prims : np.ndarray
        CSR lists over all cells (``offsets`` has cells + 1 entries) of the fur-mesh triangles
        entering each walked cell.
    info : dict
        ``key`` (the cache key), ``cached`` (read from the cache), ``time_s``.

    Examples
    --------
    >>> a = cell_analysis(arrays, cache=False)   # doctest: +SKIP
    >>> a.safe.shape == (arrays.K - 1, arrays.nf)  # doctest: +SKIP
    True
    """
    safe: np.ndarray
    walked: np.ndarray
    offsets: np.ndarray
    prims: np.ndarray
    info: dict


def analysis_key(a: CellArrays, max_intruders: int = MAX_INTRUDERS) -> str:
    """The cell cache's key: everything the analysis depends on.

    Parameters
    ----------
    a : CellArrays
        The complex's arrays: the float32 grid, the faces, their orientation signs, the edges
        and the fur prims (in order) are hashed.
    max_intruders : int
        The list cap.

    Returns
    -------
    str
        32 hex digits of a SHA-256 over those arrays, the list cap, the source of the functions
        that compute the analysis, and the Mitsuba / Dr.Jit versions and variant (Embree or
        OptiX finds the crossings).

    Examples
    --------
    >>> len(analysis_key(arrays))  # doctest: +SKIP
    32
    """
    import hashlib
    import inspect
    import drjit
    h = hashlib.sha256()
    for x in (a.grid, a.faces, a.sigma, a.edges, a.prim_gv):
        x = np.ascontiguousarray(x)
        h.update(str((x.dtype.str, x.shape)).encode())
        h.update(x.tobytes())
    for fn in (safe_cells, _edge_crossings, intruder_lists, _candidate_pairs, _entering_pairs, sat_overlap,
               transversal, cell_table, cell_analysis, _compute):
        h.update(inspect.getsource(fn).encode())
    h.update(repr((a.K, a.nV, a.fins, a.n_shell, max_intruders, ANALYSIS_VERSION, mi.__version__,
                   drjit.__version__, mi.variant())).encode())
    return h.hexdigest()[:32]


def _compute(a: CellArrays, max_intruders: int):
    """(safe, walked, offsets, prims) computed (no cache)."""
    safe, positive, crossings = safe_cells(a)
    walked, off, prims = intruder_lists(a, (positive & ~safe).ravel(), crossings, max_intruders)
    return safe, walked, off, prims


def _load_entry(folder, a: CellArrays):
    """The arrays of a cache entry, or None when unreadable or not this complex's."""
    try:
        with np.load(folder / "analysis.npz") as z:
            safe, walked, off, prims = z["safe"], z["walked"], z["off"], z["prims"]
    except (OSError, ValueError, KeyError, EOFError):
        return None
    nc = (a.K - 1) * a.nf
    n_prims = len(a.prim_gv)
    ok = (safe.shape == (a.K - 1, a.nf) and safe.dtype == bool and walked.shape == (nc,)
          and walked.dtype == bool and off.shape == (nc + 1,) and off.dtype.kind in "iu"
          and prims.dtype.kind in "iu" and int(off[0]) == 0 and int(off[-1]) == len(prims)
          and bool(np.all(np.diff(off) >= 0))
          and (len(prims) == 0 or (int(prims.min()) >= 0 and int(prims.max()) < n_prims)))
    return (safe, walked, off, prims) if ok else None


def _cached(a: CellArrays, key: str, max_intruders: int):
    """(arrays or None, hit) through the disk cache (kind ``cells``)."""
    from ...cache import Cache

    def make(tmp):
        safe, walked, off, prims = _compute(a, max_intruders)
        with open(tmp / "analysis.npz", "wb") as fh:
            np.savez(fh, safe=safe, walked=walked, off=off, prims=prims)
        return {"what": "fur cell complex: safe cells and intruder lists", "shape": list(safe.shape),
                "max_intruders": max_intruders, "version": ANALYSIS_VERSION, "mitsuba": mi.__version__}

    try:
        cells = Cache("cells")
        folder, _, hit = cells.get_or_make(key, make)
        out = _load_entry(folder, a)
        if out is None:         # digests fine but not this complex's arrays (a hand-edited entry): rebuilt
            folder, _, hit = cells.get_or_make(key, make, refresh=True)
            out = _load_entry(folder, a)
    except OSError:             # a cache folder that cannot be written: computed here, not kept
        out, hit = None, False
    return out, hit


def cell_analysis(a: CellArrays, *, cache: bool = True, max_intruders: int | None = None) -> Analysis:
    """Safe cells and intruder lists (:func:`safe_cells`, :func:`intruder_lists`), through the disk cache.

    Parameters
    ----------
    a : CellArrays
        The complex's arrays.
    cache : bool
        Read and write the disk cache (``furprt.cache``, kind ``cells``, key
        :func:`analysis_key`); False computes and leaves the cache alone.
    max_intruders : int, optional
        The list cap (default :data:`MAX_INTRUDERS`, read at call time).

    Returns
    -------
    Analysis
        A corrupt or partial entry, or one whose arrays do not fit this complex, is rebuilt;
        where the cache cannot be written the analysis is computed without it.

    Examples
    --------
    >>> cell_analysis(arrays).info["cached"]  # doctest: +SKIP
    True
    """
    cap = MAX_INTRUDERS if max_intruders is None else int(max_intruders)
    key = analysis_key(a, cap)
    t0 = time.perf_counter()
    out, hit = _cached(a, key, cap) if cache else (None, False)
    if out is None:             # (also an entry replaced by another process between build and read)
        out, hit = _compute(a, cap), False
    return Analysis(*out, {"key": key, "cached": hit, "time_s": time.perf_counter() - t0})


# ----------------------------------------------------------------------------- safe cells
def safe_cells(a: CellArrays):
    """Which cells are safe.

    Every face of the complex (layer triangles and walls, real or virtual) goes into one Embree
    scene; every edge is cast as a segment against it (all hits, its end points' neighbourhoods
    of 1e-4 of its length left out, faces through an end point ignored). A crossing marks the
    cells of the face and of the edge unsafe.

    Parameters
    ----------
    a : CellArrays
        The complex's arrays.

    Returns
    -------
    safe, positive : np.ndarray
        (K - 1, nf) bool: cells whose tetrahedra are positive and whose faces no edge of the
        complex crosses (safe); cells whose tetrahedra are positive.
    crossings : tuple of np.ndarray
        The crossings found, as (faces (n, 3), edges (n, 2)) of grid vertices.

    Examples
    --------
    >>> safe, positive, (faces, edges) = safe_cells(arrays)  # doctest: +SKIP
    """
    P = a.grid.reshape(-1, 3).astype(np.float64)
    tab = cell_table()
    cv = a.cell_v                                                                      # (K-1, nf, 6)
    X = P[np.stack([cv[:, :, list(t)] for t in tab.tets], 2)]                          # (K-1, nf, 3, 4, 3)
    vol = np.einsum("...i,...i->...", np.cross(X[..., 1, :] - X[..., 0, :], X[..., 2, :] - X[..., 0, :]),
                    X[..., 3, :] - X[..., 0, :]) * a.sigma[None, :, None] * np.array(tab.tet_sign)
    positive = np.all(vol > 0, axis=2).ravel()
    safe = positive.copy()
    faces = np.stack([cv[:, :, list(t)] for t in tab.faces], 2).reshape(-1, 3)       # (cells * 8, 3)
    cell_of = np.repeat(np.arange((a.K - 1) * a.nf), 8)
    uk, inv = np.unique(np.sort(faces, 1), axis=0, return_inverse=True)
    inv = inv.ravel()
    ekey = lambda x, y: np.minimum(x, y) * len(P) + np.maximum(x, y)
    edges = np.unique(np.concatenate([ekey(uk[:, 0], uk[:, 1]), ekey(uk[:, 1], uk[:, 2]), ekey(uk[:, 0], uk[:, 2])]))
    bad_f, bad_e = _edge_crossings(P, uk, edges)
    bad_e = edges[bad_e]
    fe = np.stack([ekey(uk[:, 0], uk[:, 1]), ekey(uk[:, 1], uk[:, 2]), ekey(uk[:, 0], uk[:, 2])], 1)
    bf = np.zeros(len(uk), bool)
    bf[bad_f] = True
    bf |= np.isin(fe, bad_e).any(1)
    safe[cell_of[bf[inv]]] = False
    shape = (a.K - 1, a.nf)
    return safe.reshape(shape), positive.reshape(shape), (uk[bad_f], np.stack([bad_e // len(P), bad_e % len(P)], 1))


def _edge_crossings(P, uk, edges):
    """(face indices, edge indices): the transversal crossings of the complex's edges (keys
    ``a * len(P) + b``) with its faces ``uk``, by Embree segment queries checked in float64."""
    ea, eb = edges // len(P), edges % len(P)
    Pm = P[uk.ravel()].astype(np.float32)
    mesh = mi_mesh("complex", Pm, np.zeros_like(Pm) + [0, 0, 1], np.arange(3 * len(uk)).reshape(-1, 3))
    scene = mi.load_dict({"type": "scene", "complex": mesh})
    a, b = P[ea], P[eb]
    L = np.linalg.norm(b - a, axis=1)
    d = (b - a) / L[:, None]
    delta = 1e-4 * L
    t0 = delta.copy()
    alive = np.arange(len(edges))
    bad_f, bad_e = [], []
    while len(alive):
        ray = mi.Ray3f(mi.Point3f((a[alive] + d[alive] * t0[alive, None]).T.astype(np.float32)),
                       mi.Vector3f(d[alive].T.astype(np.float32)))
        ray.maxt = mi.Float(np.maximum(L[alive] - delta[alive] - t0[alive], 0).astype(np.float32))
        pi = scene.ray_intersect_preliminary(ray, coherent=False)
        hit = np.asarray(pi.is_valid())
        idx = alive[hit]
        pr = np.asarray(pi.prim_index).astype(np.int64)[hit]
        fv = uk[pr]
        incident = np.any((fv == ea[idx, None]) | (fv == eb[idx, None]), axis=1)
        real = ~incident & transversal(P[fv], a[idx], d[idx], delta[idx], L[idx])
        bad_f.append(pr[real]); bad_e.append(idx[real])
        t0[idx] += np.asarray(pi.t).astype(np.float64)[hit] + delta[idx]
        alive = idx[t0[idx] < L[idx] - delta[idx]]
    bad_f = np.concatenate(bad_f) if bad_f else np.zeros(0, np.int64)
    bad_e = np.concatenate(bad_e) if bad_e else np.zeros(0, np.int64)
    return bad_f, bad_e


def transversal(T, a, d, delta, L):
    """Float64 check of Embree's segment hits.

    Parameters
    ----------
    T : np.ndarray
        (n, 3, 3) triangles.
    a, d : np.ndarray
        (n, 3) segment starts and unit directions.
    delta, L : np.ndarray
        (n,) the end neighbourhoods left out, and the segment lengths.

    Returns
    -------
    np.ndarray
        (n,) bool: the segment crosses the triangle's plane at an angle (coplanar grazes, which
        Embree may report, are no crossing), inside the triangle, at delta < t < L - delta.

    Examples
    --------
    >>> T = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], float)
    >>> bool(transversal(T, np.array([[.2, .2, -1.]]), np.array([[0, 0, 1.]]), np.array([1e-4]), np.array([2.]))[0])
    True
    """
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    nn = np.linalg.norm(n, axis=1)
    den = np.einsum("ij,ij->i", d, n)
    ok = np.abs(den) > 1e-4 * nn
    t = np.einsum("ij,ij->i", T[:, 0] - a, n) / np.where(ok, den, 1.0)
    x = a + t[:, None] * d
    inside = np.ones(len(T), bool)
    for i in range(3):
        e = T[:, (i + 1) % 3] - T[:, i]
        inside &= np.einsum("ij,ij->i", np.cross(e, x - T[:, i]), n) >= -1e-9 * nn * np.linalg.norm(e, axis=1)
    return ok & inside & (t > delta) & (t < L - delta)


# ----------------------------------------------------------------------------- intruder lists
def _csr(keys, vals, n):
    """CSR (offsets (n + 1,), values) of ``vals`` grouped by ``keys`` (stable order)."""
    o = np.argsort(keys, kind="stable")
    off = np.zeros(n + 1, np.int64)
    np.add.at(off, keys + 1, 1)
    return np.cumsum(off), vals[o]


def _expand(off, vals, q):
    """(row in q, value) for every value of the CSR rows ``q``."""
    cnt = off[q + 1] - off[q]
    rep = np.repeat(np.arange(len(q)), cnt)
    start = np.repeat(off[q], cnt)
    return rep, vals[start + np.arange(len(rep)) - np.repeat(np.cumsum(cnt) - cnt, cnt)]


def _candidate_pairs(a: CellArrays, cand, crossings):
    """(cell, prim) pairs (unique, sorted) that may meet: for a crossed face of a cell Y, every fur
    triangle at an end of the crossing edge; for a crossing edge of Y, the crossed face (if real)."""
    NP = a.K * a.nV
    nc = (a.K - 1) * a.nf
    Tgv = a.prim_gv
    key3 = lambda x: (x[:, 0] * NP + x[:, 1]) * NP + x[:, 2]
    pk = key3(np.sort(Tgv, 1))
    porder = np.argsort(pk)
    pks = pk[porder]
    cv = a.cell_v.reshape(nc, 6)
    faces, edges = crossings
    # cells around each grid vertex (candidate cells only), fur prims at each grid vertex
    v_off, v_cell = _csr(cv[cand].ravel(), np.repeat(cand, 6), NP)
    p_off, p_prim = _csr(Tgv.ravel(), np.repeat(np.arange(len(Tgv)), 3), NP)
    pairs = []
    # (a) a crossed face of Y: Y holds all three of its vertices; candidates at the edge's ends
    r, ycell = _expand(v_off, v_cell, faces[:, 0])
    ym = np.stack([np.any(cv[ycell] == faces[r, j, None], 1) for j in range(3)], 1).all(1)
    r, ycell = r[ym], ycell[ym]
    for end in (0, 1):
        rr, prim = _expand(p_off, p_prim, edges[r, end])
        pairs.append(np.stack([ycell[rr], prim], 1))
    # (b) a crossing edge of Y: Y holds both its ends; the candidate is the crossed face (if real)
    fk = key3(np.sort(faces, 1))
    pos = np.minimum(np.searchsorted(pks, fk), len(pks) - 1)
    real = pks[pos] == fk
    fprim = porder[pos]
    r, ycell = _expand(v_off, v_cell, edges[:, 0])
    ym = np.any(cv[ycell] == edges[r, 1, None], 1) & real[r]
    pairs.append(np.stack([ycell[ym], fprim[r[ym]]], 1))
    pairs = np.concatenate(pairs)
    m = len(Tgv)
    u = np.unique(pairs[:, 0] * m + pairs[:, 1])
    return np.stack([u // m, u % m], 1)


def _entering_pairs(a: CellArrays, pairs):
    """The (cell, prim) pairs whose triangle enters the cell: boxes overlap, not one of the cell's
    own faces, and a separating-axis test (float64, against the cell's tetrahedra) finds overlap."""
    P = a.grid.reshape(-1, 3).astype(np.float64)
    Tgv = a.prim_gv
    tab = cell_table()
    cv = a.cell_v.reshape(-1, 6)
    # boxes that overlap
    X6, T3 = P[cv[pairs[:, 0]]], P[Tgv[pairs[:, 1]]]
    box = np.all((T3.min(1) <= X6.max(1)) & (T3.max(1) >= X6.min(1)), 1)
    pairs = pairs[box]
    # not the cell's own faces
    own = np.sort(np.stack([cv[pairs[:, 0]][:, list(t)] for t in tab.faces], 1), 2)       # (n, 8, 3)
    st = np.sort(Tgv[pairs[:, 1]], 1)
    pairs = pairs[~np.any(np.all(own == st[:, None, :], 2), 1)]
    scale = float(np.max(P.max(0) - P.min(0)))
    X = P[cv[pairs[:, 0]]]
    TP = P[Tgv[pairs[:, 1]]]
    meets = sat_overlap(np.concatenate([X[:, list(tt)] for tt in tab.tets]), np.concatenate([TP] * len(tab.tets)),
                        1e-9 * scale).reshape(len(tab.tets), -1).any(0)
    return pairs[meets]


def intruder_lists(a: CellArrays, cells: np.ndarray, crossings, cap: int):
    """The fur triangles entering each unsafe cell that is walked.

    A triangle T meets the interior of a cell Y only if an edge of T crosses a face of Y, an
    edge of Y crosses T, or T lies inside Y (then an edge from a vertex of T crosses a face of
    Y). Every such edge / face crossing is among ``crossings`` (found by :func:`safe_cells`),
    so the candidates are: for a crossed face of Y, every fur triangle at an end of the crossing
    edge; for a crossing edge of Y, the crossed face. A separating-axis test (float64, against
    Y's three tetrahedra, touching excluded) keeps those that enter Y.

    Parameters
    ----------
    a : CellArrays
        The complex's arrays.
    cells : np.ndarray
        (cells,) bool: the candidates (positive, unsafe cells).
    crossings : tuple of np.ndarray
        (faces (n, 3), edges (n, 2)) of grid vertices, from :func:`safe_cells`.
    cap : int
        Cells met by more fur triangles are not walked (none when cap <= 0): a cell with a
        longer list stays with Embree, as every lane of a SIMD packet waits for the longest.

    Returns
    -------
    walked, offsets, prims : np.ndarray
        The cells of ``cells`` met by at most ``cap`` triangles; CSR lists over all cells of the
        fur triangles meeting the interior of each walked cell (empty for the others).

    Examples
    --------
    >>> safe, positive, crossings = safe_cells(arrays)                          # doctest: +SKIP
    >>> walked, off, prims = intruder_lists(arrays, (positive & ~safe).ravel(), crossings, 32)  # doctest: +SKIP
    """
    nc = (a.K - 1) * a.nf
    cand = np.nonzero(cells)[0] if cap > 0 else np.zeros(0, np.int64)
    if not len(cand) or not len(crossings[0]):
        return cells & (cap > 0), np.zeros(nc + 1, np.int64), np.zeros(0, np.int64)
    pairs = _entering_pairs(a, _candidate_pairs(a, cand, crossings))
    count = np.bincount(pairs[:, 0], minlength=nc)
    walked = cells & (count <= cap)
    pairs = pairs[walked[pairs[:, 0]]]
    off, prims = _csr(pairs[:, 0], pairs[:, 1], nc)
    return walked, off, prims


def sat_overlap(X, T, tol):
    """Separating-axis test of tetrahedra against triangles.

    Parameters
    ----------
    X : np.ndarray
        (P, 4, 3) tetrahedra (float64).
    T : np.ndarray
        (P, 3, 3) triangles.
    tol : float
        Overlap below this (times the axis length) along an axis counts as separated (touching).

    Returns
    -------
    np.ndarray
        (P,) bool: X and T overlap by more than ``tol`` along every candidate separating axis
        (face normals of both, cross products of their edges); a pair is dropped at the first
        axis that separates it.

    References
    ----------
    S. Gottschalk, M. C. Lin, D. Manocha, "OBBTree: a hierarchical structure for rapid
    interference detection", SIGGRAPH 1996 (the separating axis theorem for convex polyhedra).

    Examples
    --------
    >>> X = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]], float)
    >>> T = np.array([[[.1, .1, .1], [.2, .1, .1], [.1, .2, .1]]], float)
    >>> bool(sat_overlap(X, T, 1e-9)[0]), bool(sat_overlap(X, T + 5, 1e-9)[0])
    (True, False)
    """
    def axes():
        for a, b, c_ in ((0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)):
            yield lambda x, t, a=a, b=b, c_=c_: np.cross(x[:, b] - x[:, a], x[:, c_] - x[:, a])
        yield lambda x, t: np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        for i, j in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)):
            for k, l in ((0, 1), (1, 2), (2, 0)):
                yield lambda x, t, i=i, j=j, k=k, l=l: np.cross(x[:, j] - x[:, i], t[:, l] - t[:, k])

    alive = np.arange(len(X))
    for axf in axes():
        x, t = X[alive], T[alive]
        ax = axf(x, t)
        nrm = np.sqrt(np.einsum("pi,pi->p", ax, ax))
        px = [np.einsum("pj,pj->p", x[:, i], ax) for i in range(4)]
        pt = [np.einsum("pj,pj->p", t[:, i], ax) for i in range(3)]
        xlo = np.minimum(np.minimum(px[0], px[1]), np.minimum(px[2], px[3]))
        xhi = np.maximum(np.maximum(px[0], px[1]), np.maximum(px[2], px[3]))
        tlo = np.minimum(np.minimum(pt[0], pt[1]), pt[2])
        thi = np.maximum(np.maximum(pt[0], pt[1]), pt[2])
        sep = ((xhi <= tlo + tol * nrm) | (thi <= xlo + tol * nrm)) & (nrm > 1e-12)
        alive = alive[~sep]
        if not len(alive):
            break
    ok = np.zeros(len(X), bool)
    ok[alive] = True
    return ok
