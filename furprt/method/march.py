"""The one fur marcher: every crossing of the fur mesh (shells and fins) along a batch of rays.

Traced tau (``transfer``) and the relighting renderer's primary visibility (``relight.View``)
both call :func:`march`. It finds the same crossings as the ground truth's shadow rays and the
old wavefront loop (closest hit, then continue from ``t + eps`` along the ray, with
``eps = RAY_EPS * d``), without a cap: a ray is marched until it leaves the fur for good, and
the count of rays that could not be finished is reported (``stats['truncated']``, always 0
unless a budget is given).

How (measured on the bunny, see ``benchmarks/results/prt.md``): one Embree BVH over all
stacked shells is a worst case (the boxes of layers a few thousandths apart all overlap, and
every crossing query re-traverses from the root: about 6 M queries/s against 30 M/s on the
skin). The marcher therefore walks the fur's own cell complex analytically:

* cell (f, s): the slab between layers s and s + 1 over base face f, bounded by the two layer
  triangles and three wall quads, each split into the fin triangles of
  ``geometry.FIN_TRIANGLES``. With the base vertices of f sorted (A < B < C) the cell is the
  three tetrahedra [A0 B0 C0 C1], [A0 B0 B1 C1], [A0 A1 B1 C1], so neighbouring cells share
  faces exactly and the cells tile the fur volume.
* a ray inside a cell leaves it through the face of smallest t among its 8 triangles (ray /
  triangle tests, no BVH); a layer triangle is a shell crossing, a wall triangle a fin crossing
  when the scene has fins (else a virtual wall), and the ray moves to the cell beyond.
* a ray from a mesh vertex (precompute) finds its first cell among the cells around the vertex;
  any other ray, a ray that left the fur through the top shell or an open boundary, and a ray
  in a cell flagged unsafe ask Embree for the next crossing: the envelope (top shell and
  boundary walls) when outside the fur (a camera ray from outside the box around every cell
  starts so), the whole fur mesh otherwise.
* a cell is safe when its tetrahedra are positively oriented and no edge of the complex crosses
  one of its faces (checked once per geometry with Embree segment queries): then no other
  triangle can lie inside it and the walk is exact. Where the shells fold (concave regions
  tighter than the fur length, fur of two parts of the mesh interpenetrating) cells are unsafe.
  An unsafe cell whose tetrahedra are still positive is walked all the same, with the fur
  triangles that enter it (found from those edge / face crossings and kept by a
  separating-axis test, :func:`_intruder_lists`) tested at every step: a ray inside the cell
  crosses them before it leaves. Inverted cells, and cells entered by more than
  ``_MAX_INTRUDERS`` triangles, fall back to Embree queries.

Per-crossing records (``records=True``) are written in a second pass at offsets from the first
pass's counts: deterministic, grouped by ray, in order along each ray.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..jit import dr, mi
from ..model.geometry import FIN_TRIANGLES
from ..model.hair import density_dr
from ..model.optics import RAY_EPS, crossing_optical_depth

__all__ = ["march", "march_embree", "fur_hit_attributes", "Crossings", "MarchResult", "RAY_EPS", "fur_cells"]

NONE = 0xFFFFFFFF
#: Rounds of separate walk and query kernels before the lanes left finish in one combined loop.
_BULK_ROUNDS = 3
#: Unsafe (positive) cells with at most this many fur triangles entering them are walked with
#: those triangles tested at every step; the others fall back to Embree queries (0: none
#: walked, the previous marcher). Tuned on the bunny's paper configuration, one process: 0
#: 7.05 s, 16: 5.65 s, 32: 5.32 s, no limit: 5.78 s; alternately with 0 in the recorded run, 32
#: is 1.15x faster there and 0.93x (slower) with all 16 layers (benchmarks/results/prt.notes.md).
_MAX_INTRUDERS = 32
# lane modes
_WALK, _OUTSIDE, _QUERY, _DONE = 0, 1, 2, 3

# cell vertices: index i = 3 * (layer offset) + (0: A, 1: B, 2: C); the 8 faces of a cell
# (bottom, top, then the walls AB, BC, AC, two fin triangles each, as FIN_TRIANGLES orders them)
_SLOTS = None


def _slots():
    """Faces of a cell as cell-vertex triples, the reference vertex inside each face's tetrahedron,
    and the orientation sign of each face for a cell whose sorted face is counter-clockwise."""
    global _SLOTS
    if _SLOTS is None:
        tri = [(0, 1, 2), (3, 4, 5)]
        for a, b in ((0, 1), (1, 2), (0, 2)):             # walls AB, BC, AC (a < b)
            for t in FIN_TRIANGLES:
                tri.append(tuple(3 * dk + (a if end == 0 else b) for end, dk in t))
        tets = [(0, 1, 2, 5), (0, 1, 4, 5), (0, 3, 4, 5)]
        ref = []
        for t in tri:
            opp = [tt for tt in tets if set(t) <= set(tt)]
            assert len(opp) == 1, (t, opp)      # every face belongs to exactly one tetrahedron
            ref.append(next(i for i in opp[0] if i not in t))
        X = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [0, 1, 1]], float)  # unit prism
        sign = []
        for t, r in zip(tri, ref):
            n = np.cross(X[t[1]] - X[t[0]], X[t[2]] - X[t[0]])
            sign.append(float(np.sign(np.dot(X[r] - X[t[0]], n))))
        tsign = [float(np.sign(np.linalg.det(X[list(tt[1:])] - X[tt[0]]))) for tt in tets]
        _SLOTS = (tri, ref, sign, tets, tsign)
    return _SLOTS


@dataclass
class Crossings:
    """Per-crossing records (numpy), grouped by ray and in order along each ray."""
    lane: np.ndarray        # (R,) ray index
    gv: np.ndarray          # (R, 3) grid vertices (layer * V + base vertex) of the crossed triangle
    bary: np.ndarray        # (R, 3) barycentrics of the crossing on those vertices
    t: np.ndarray           # (R,) distance along the ray from its origin
    od_before: np.ndarray   # (R,) optical depth accumulated before the crossing (without alpha)
    od: np.ndarray          # (R,) optical depth of the crossing itself
    fin: np.ndarray         # (R,) bool: a fin crossing


@dataclass
class MarchResult:
    tau: object             # mi.Float per ray: total optical depth (0 where inactive)
    count: object           # mi.UInt32 per ray: number of crossings
    records: Crossings | None
    stats: dict


# ----------------------------------------------------------------------------- the cell complex
class _Cells:
    """The fur's cell complex as Dr.Jit buffers (built once per geometry, see :func:`fur_cells`)."""

    def __init__(self, g, cache: bool = True):
        F = np.asarray(g.base.F, np.int64)
        V, N = np.asarray(g.base.V, np.float64), np.asarray(g.base.N, np.float64)
        K, nV, nf = g.K, len(V), len(F)
        E = np.asarray(g.edges, np.int64)
        nE = len(E)
        self.K, self.nV, self.nf, self.nE = K, nV, nf, nE
        self.fins = bool(g.fins)
        self.n_shell = int(g.n_shell_faces)
        # grid positions: exactly the float32 vertices of the Mitsuba fur mesh (layer 0 = the skin)
        grid = np.stack([(V + g.heights[k] * N) for k in range(K)]).astype(np.float32)   # (K, nV, 3)
        self.grid_np = grid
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
            from ..errors import InputError
            raise InputError(f"mesh has {int(np.sum(cnt > 2))} non-manifold edges (more than two faces): "
                             "the fur marcher needs a manifold mesh")
        nb = np.where(edge_f[fe, 0] == np.arange(nf)[:, None], edge_f[fe, 1], edge_f[fe, 0])
        # third vertex of each edge's first face (the side reference of a wall)
        opp = np.array([[v for v in Fs[edge_f[e, 0]] if v not in E[e]][0] for e in range(nE)], np.int64)
        self.Fs, self.fe, self.nb, self.edge_f, self.sigma_np = Fs, fe, nb, edge_f, sigma
        # one-ring of every vertex (CSR)
        vf = np.concatenate([np.stack([Fs[:, i], np.arange(nf)], 1) for i in range(3)])
        vf = vf[np.lexsort((vf[:, 1], vf[:, 0]))]
        ring_off = np.zeros(nV + 1, np.int64)
        np.add.at(ring_off, vf[:, 0] + 1, 1)
        ring_off = np.cumsum(ring_off)
        u32 = lambda a: mi.UInt32(np.where(np.asarray(a) < 0, NONE, np.asarray(a)).astype(np.uint32).ravel())
        self.grid = mi.Float(grid.ravel())
        self.heights = mi.Float(np.asarray(g.heights, np.float32))
        self.face_v, self.face_e, self.face_nb = u32(Fs), u32(fe), u32(nb)
        self.sigma = mi.Float(sigma.astype(np.float32))
        self.edge_v, self.edge_f, self.edge_opp = u32(E), u32(edge_f), u32(opp)
        self.ring_off, self.ring_f = u32(ring_off), u32(vf[:, 1])
        self.max_valence = int(np.max(np.diff(ring_off)))
        # fur-mesh prim -> grid vertices (for Embree hits and the intruder lists)
        self.T_gv_np = (np.asarray(g.layer, np.int64) * nV + np.asarray(g.vbase, np.int64))[np.asarray(g.T)]
        self.T_gv = u32(self.T_gv_np)
        # every cell's six grid vertices: (K - 1, nf, 6), layer s then s + 1, each A < B < C
        s_ = np.arange(K - 1)[:, None, None]
        self.cell_v_np = np.concatenate([s_ * nV + Fs[None], (s_ + 1) * nV + Fs[None]], 2)
        # envelope: top shell and the walls of boundary edges, as their own Mitsuba scene
        bE = np.nonzero(edge_f[:, 1] < 0)[0]
        env_gv = [(K - 1) * nV + F]                                # top shell, base order (as the fur mesh)
        env_code = [np.stack([np.zeros(nf), np.arange(nf), np.full(nf, K - 1), np.zeros(nf)], 1)]
        for s in range(K - 1):
            for half, t in enumerate(FIN_TRIANGLES):
                env_gv.append(np.stack([(s + dk) * nV + E[bE, end] for end, dk in t], 1))
                m = len(bE)
                env_code.append(np.stack([np.ones(m), bE, np.full(m, s), np.full(m, half)], 1))
        # and every face of an unsafe cell: with folds, inner layers can stick out of the top shell
        self.safe_np, walked, off, prims, self.analysis = _cell_analysis(self, E, cache)
        tri, _, _, _, _ = _slots()
        us, uf = np.nonzero(~self.safe_np)
        cvu = np.concatenate([us[:, None] * nV + Fs[uf], (us[:, None] + 1) * nV + Fs[uf]], 1)
        ufaces = np.unique(np.sort(np.concatenate([cvu[:, list(t)] for t in tri]), 1), axis=0)
        env_gv.append(ufaces)
        env_code.append(np.stack([np.full(len(ufaces), 2), np.zeros(len(ufaces)), np.zeros(len(ufaces)),
                                  np.zeros(len(ufaces))], 1))
        env_gv = np.concatenate(env_gv).astype(np.int64)
        self.env_gv_np = env_gv
        self.env_gv = u32(env_gv)
        self.env_code = u32(np.concatenate(env_code).astype(np.int64))
        gflat = grid.reshape(-1, 3)
        from ..model.geometry import _mi_mesh
        Pm = gflat[env_gv.ravel()]
        mesh = _mi_mesh("envelope", Pm, np.zeros_like(Pm) + [0, 0, 1], np.arange(3 * len(env_gv)).reshape(-1, 3))
        self.envelope = mi.load_dict({"type": "scene", "envelope": mesh})
        self.safe = mi.Bool(self.safe_np.ravel())
        # unsafe cells that are positive are walked too, testing the fur triangles that enter them
        self.walk_ok = mi.Bool(self.safe_np.ravel() | walked)
        self.int_off, self.int_prim = u32(off), u32(np.append(prims, 0))     # (one pad entry: never empty)
        self.n_walk_unsafe = int(np.sum(walked))
        self.n_unsafe = int(np.sum(~self.safe_np))
        # grid vertices all of whose cells are safe (rays from them find their first cell locally)
        vsafe = np.ones((K, nV), bool)
        for s_ in range(K - 1):
            vv = Fs[~self.safe_np[s_]].ravel()
            vsafe[s_, vv] = False
            vsafe[s_ + 1, vv] = False
        self.vsafe = mi.Bool(vsafe.ravel())
        # a box around every cell: a ray starting outside it starts outside the fur (envelope query)
        gf = grid.reshape(-1, 3)
        pad = 1e-3 * float(np.max(gf.max(0) - gf.min(0)))
        self.box_lo, self.box_hi = mi.Point3f(*[float(x) for x in gf.min(0) - pad]), mi.Point3f(*[float(x) for x in gf.max(0) + pad])


def fur_cells(g, *, cache: bool = True) -> _Cells:
    """The cell complex of a geometry (built once and kept on it).

    Its slow part, which cells are safe and which fur triangles enter the others (seconds on
    the bunny), is kept in the disk cache (``furprt.cache``, kind ``cells``) under a hash of
    everything it depends on; ``cache=False`` computes it and leaves the cache alone."""
    c = getattr(g, "_march_cells", None)
    if c is None:
        c = _Cells(g, cache)
        g._march_cells = c
    return c


#: Part of the cell cache's key, with the source of every function the analysis runs: bump it
#: when the analysis changes through something else (a helper of another module).
_ANALYSIS_VERSION = 2


def _analysis_key(c: _Cells, E) -> str:
    """What the cell analysis depends on: the float32 grid, the faces, their orientation signs,
    the edges and the fur prims (in order), the list cap, the source of the functions that
    compute it, and the Mitsuba / Dr.Jit versions and variant (Embree or OptiX finds the
    crossings)."""
    import hashlib
    import inspect
    import drjit
    h = hashlib.sha256()
    for a in (c.grid_np, c.Fs, c.sigma_np, E, c.T_gv_np):
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    for fn in (_safe_cells, _intruder_lists, _sat_overlap, _transversal, _slots, _cell_analysis):
        h.update(inspect.getsource(fn).encode())
    h.update(repr((c.K, c.nV, c.fins, c.n_shell, _MAX_INTRUDERS, _ANALYSIS_VERSION, mi.__version__,
                   drjit.__version__, mi.variant())).encode())
    return h.hexdigest()[:32]


def _cell_analysis(c: _Cells, E, cache: bool):
    """(safe (K-1, nf), walked (cells,), offsets, prims, info) from :func:`_safe_cells` and
    :func:`_intruder_lists`, through the disk cache (key: :func:`_analysis_key`). A corrupt or
    partial entry, or one whose arrays do not fit this complex, is rebuilt; where the cache
    cannot be written the analysis is computed without it."""
    def compute():
        safe, positive, crossings = _safe_cells(c)
        walked, off, prims = _intruder_lists(c, (positive & ~safe).ravel(), crossings, _MAX_INTRUDERS)
        return safe, walked, off, prims

    key = _analysis_key(c, E)
    t0 = time.perf_counter()
    info = lambda cached: {"key": key, "cached": cached, "time_s": time.perf_counter() - t0}
    if not cache:
        return (*compute(), info(False))
    from ..cache import Cache

    def make(tmp):
        safe, walked, off, prims = compute()
        with open(tmp / "analysis.npz", "wb") as fh:
            np.savez(fh, safe=safe, walked=walked, off=off, prims=prims)
        return {"what": "fur cell complex: safe cells and intruder lists", "shape": list(safe.shape),
                "max_intruders": _MAX_INTRUDERS, "version": _ANALYSIS_VERSION, "mitsuba": mi.__version__}

    nc = (c.K - 1) * c.nf
    n_prims = len(c.T_gv_np)

    def load(folder):
        try:
            with np.load(folder / "analysis.npz") as z:
                safe, walked, off, prims = z["safe"], z["walked"], z["off"], z["prims"]
        except (OSError, ValueError, KeyError, EOFError):
            return None
        ok = (safe.shape == (c.K - 1, c.nf) and safe.dtype == bool and walked.shape == (nc,)
              and walked.dtype == bool and off.shape == (nc + 1,) and off.dtype.kind in "iu"
              and prims.dtype.kind in "iu" and int(off[0]) == 0 and int(off[-1]) == len(prims)
              and bool(np.all(np.diff(off) >= 0))
              and (len(prims) == 0 or (int(prims.min()) >= 0 and int(prims.max()) < n_prims)))
        return (safe, walked, off, prims) if ok else None

    try:
        cells = Cache("cells")
        folder, _, hit = cells.get_or_make(key, make)
        out = load(folder)
        if out is None:         # digests fine but not this complex's arrays (a hand-edited entry): rebuilt
            folder, _, hit = cells.get_or_make(key, make, refresh=True)
            out = load(folder)
    except OSError:             # a cache folder that cannot be written: computed here, not kept
        out, hit = None, False
    if out is None:             # (also an entry replaced by another process between build and read)
        out, hit = compute(), False
    return (*out, info(hit))


def _safe_cells(c: _Cells):
    """(safe, positive, crossings): (K - 1, nf) bool arrays of the cells whose tetrahedra are
    positive and whose faces no edge of the complex crosses (safe), and of the cells whose
    tetrahedra are positive; and the crossings found, as (faces (n, 3), edges (n, 2)) of grid
    vertices.

    Every face of the complex (layer triangles and walls, real or virtual) goes into one Embree
    scene; every edge is cast as a segment against it (all hits, its end points' neighbourhoods
    of 1e-4 of its length left out, faces through an end point ignored). A crossing marks the
    cells of the face and of the edge unsafe."""
    P = c.grid_np.reshape(-1, 3).astype(np.float64)
    tri, _, _, tets, tsign = _slots()
    cv = c.cell_v_np                                                                   # (K-1, nf, 6)
    X = P[np.stack([cv[:, :, list(t)] for t in tets], 2)]                              # (K-1, nf, 3, 4, 3)
    vol = np.einsum("...i,...i->...", np.cross(X[..., 1, :] - X[..., 0, :], X[..., 2, :] - X[..., 0, :]),
                    X[..., 3, :] - X[..., 0, :]) * c.sigma_np[None, :, None] * np.array(tsign)
    positive = np.all(vol > 0, axis=2).ravel()
    safe = positive.copy()
    faces = np.stack([cv[:, :, list(t)] for t in tri], 2).reshape(-1, 3)             # (cells * 8, 3)
    cell_of = np.repeat(np.arange((c.K - 1) * c.nf), 8)
    uk, inv = np.unique(np.sort(faces, 1), axis=0, return_inverse=True)
    inv = inv.ravel()
    ekey = lambda a, b: np.minimum(a, b) * len(P) + np.maximum(a, b)
    edges = np.unique(np.concatenate([ekey(uk[:, 0], uk[:, 1]), ekey(uk[:, 1], uk[:, 2]), ekey(uk[:, 0], uk[:, 2])]))
    ea, eb = edges // len(P), edges % len(P)
    from ..model.geometry import _mi_mesh
    Pm = P[uk.ravel()].astype(np.float32)
    mesh = _mi_mesh("complex", Pm, np.zeros_like(Pm) + [0, 0, 1], np.arange(3 * len(uk)).reshape(-1, 3))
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
        real = ~incident & _transversal(P[fv], a[idx], d[idx], delta[idx], L[idx])
        bad_f.append(pr[real]); bad_e.append(idx[real])
        t0[idx] += np.asarray(pi.t).astype(np.float64)[hit] + delta[idx]
        alive = idx[t0[idx] < L[idx] - delta[idx]]
    bad_f = np.concatenate(bad_f) if bad_f else np.zeros(0, np.int64)
    bad_e = edges[np.concatenate(bad_e)] if bad_e else np.zeros(0, np.int64)
    fe = np.stack([ekey(uk[:, 0], uk[:, 1]), ekey(uk[:, 1], uk[:, 2]), ekey(uk[:, 0], uk[:, 2])], 1)
    bf = np.zeros(len(uk), bool)
    bf[bad_f] = True
    bf |= np.isin(fe, bad_e).any(1)
    safe[cell_of[bf[inv]]] = False
    shape = (c.K - 1, c.nf)
    return safe.reshape(shape), positive.reshape(shape), (uk[bad_f], np.stack([bad_e // len(P), bad_e % len(P)], 1))


def _intruder_lists(c: _Cells, cells: np.ndarray, crossings, cap: int):
    """(walked, offsets, prims): the cells flagged in ``cells`` (positive, unsafe) met by at
    most ``cap`` fur triangles (none when cap <= 0), and CSR lists over all cells of the fur
    triangles meeting the interior of each walked cell (empty for the others: a cell with a
    longer list stays with Embree, as every lane of a SIMD packet waits for the longest).

    A triangle T meets the interior of a cell Y only if an edge of T crosses a face of Y, an
    edge of Y crosses T, or T lies inside Y (then an edge from a vertex of T crosses a face of
    Y). Every such edge / face crossing is among ``crossings`` (found by :func:`_safe_cells`),
    so the candidates are: for a crossed face of Y, every fur triangle at an end of the crossing
    edge; for a crossing edge of Y, the crossed face. A separating-axis test (float64, against
    Y's three tetrahedra, touching excluded) keeps those that enter Y."""
    K, nV, nf = c.K, c.nV, c.nf
    nc = (K - 1) * nf
    NP = K * nV
    P = c.grid_np.reshape(-1, 3).astype(np.float64)
    Tgv = c.T_gv_np
    key3 = lambda a: (a[:, 0] * NP + a[:, 1]) * NP + a[:, 2]
    pk = key3(np.sort(Tgv, 1))
    porder = np.argsort(pk)
    pks = pk[porder]
    tri, _, _, tets, _ = _slots()
    cv = c.cell_v_np.reshape(nc, 6)
    cand = np.nonzero(cells)[0] if cap > 0 else np.zeros(0, np.int64)
    faces, edges = crossings
    if not len(cand) or not len(faces):
        return cells & (cap > 0), np.zeros(nc + 1, np.int64), np.zeros(0, np.int64)

    def csr(keys, vals, n):
        o = np.argsort(keys, kind="stable")
        off = np.zeros(n + 1, np.int64)
        np.add.at(off, keys + 1, 1)
        return np.cumsum(off), vals[o]

    def expand(off, vals, q):
        cnt = off[q + 1] - off[q]
        rep = np.repeat(np.arange(len(q)), cnt)
        start = np.repeat(off[q], cnt)
        return rep, vals[start + np.arange(len(rep)) - np.repeat(np.cumsum(cnt) - cnt, cnt)]

    # cells around each grid vertex (candidate cells only), fur prims at each grid vertex
    cc = cv[cand]
    v_off, v_cell = csr(cc.ravel(), np.repeat(cand, 6), NP)
    p_off, p_prim = csr(Tgv.ravel(), np.repeat(np.arange(len(Tgv)), 3), NP)
    pairs = []
    # (a) a crossed face of Y: Y holds all three of its vertices; candidates at the edge's ends
    r, ycell = expand(v_off, v_cell, faces[:, 0])
    ym = np.stack([np.any(cv[ycell] == faces[r, j, None], 1) for j in range(3)], 1).all(1)
    r, ycell = r[ym], ycell[ym]
    for end in (0, 1):
        rr, prim = expand(p_off, p_prim, edges[r, end])
        pairs.append(np.stack([ycell[rr], prim], 1))
    # (b) a crossing edge of Y: Y holds both its ends; the candidate is the crossed face (if real)
    fk = key3(np.sort(faces, 1))
    pos = np.minimum(np.searchsorted(pks, fk), len(pks) - 1)
    real = pks[pos] == fk
    fprim = porder[pos]
    r, ycell = expand(v_off, v_cell, edges[:, 0])
    ym = np.any(cv[ycell] == edges[r, 1, None], 1) & real[r]
    pairs.append(np.stack([ycell[ym], fprim[r[ym]]], 1))
    pairs = np.concatenate(pairs)
    m = len(Tgv)
    u = np.unique(pairs[:, 0] * m + pairs[:, 1])
    pairs = np.stack([u // m, u % m], 1)
    # boxes that overlap
    X6, T3 = P[cv[pairs[:, 0]]], P[Tgv[pairs[:, 1]]]
    box = np.all((T3.min(1) <= X6.max(1)) & (T3.max(1) >= X6.min(1)), 1)
    pairs = pairs[box]
    # not the cell's own faces
    own = np.sort(np.stack([cv[pairs[:, 0]][:, list(t)] for t in tri], 1), 2)       # (n, 8, 3)
    st = np.sort(Tgv[pairs[:, 1]], 1)
    pairs = pairs[~np.any(np.all(own == st[:, None, :], 2), 1)]
    scale = float(np.max(P.max(0) - P.min(0)))
    X = P[cv[pairs[:, 0]]]
    TP = P[Tgv[pairs[:, 1]]]
    meets = _sat_overlap(np.concatenate([X[:, list(tt)] for tt in tets]), np.concatenate([TP] * len(tets)),
                         1e-9 * scale).reshape(len(tets), -1).any(0)
    pairs = pairs[meets]
    count = np.bincount(pairs[:, 0], minlength=nc)
    walked = cells & (count <= cap)
    pairs = pairs[walked[pairs[:, 0]]]
    off, prims = csr(pairs[:, 0], pairs[:, 1], nc)
    return walked, off, prims


def _sat_overlap(X, T, tol):
    """(P,) bool: tetrahedra X (P, 4, 3) and triangles T (P, 3, 3) overlap by more than ``tol``
    along every candidate separating axis (face normals of both, cross products of their edges;
    float64); a pair is dropped at the first axis that separates it."""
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


def _transversal(T, a, d, delta, L):
    """Float64 check of Embree's segment hits: the segment crosses the triangle's plane at an
    angle (coplanar grazes, which Embree may report, are no crossing) inside the triangle."""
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


def _fur_buffers(g):
    """The fur mesh arrays (the very arrays the Mitsuba mesh was built from) as Dr.Jit buffers."""
    if getattr(g, "_dr_buffers", None) is None:
        g._dr_buffers = (mi.UInt32(g.T.astype(np.uint32).ravel()), mi.Float(g.P.astype(np.float32).ravel()),
                         mi.Float(g.skin.astype(np.float32).ravel()), mi.Float(g.fur.astype(np.float32).ravel()))
    return g._dr_buffers


def fur_hit_attributes(g, prim, b1, b2, active=True):
    """(skin point, fur attributes (h, d, is_fin), geometric normal) at a fur-mesh hit,
    interpolated with the barycentrics exactly as Mitsuba's ``eval_attribute_3`` does."""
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


# ----------------------------------------------------------------------------- kernels
def _tables():
    """The cell faces' vertex triples as a Dr.Jit table (slot * 3 + j)."""
    tri = _slots()[0]
    return mi.UInt32(np.array(tri, np.uint32).ravel())


def _ray_triangle(o, w, p0, p1, p2):
    """Moller-Trumbore: (det, u, v, t, e1, e2) of ray (o, w) against triangle (p0, p1, p2)."""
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


def _cell_exit(c, o, w, f, s, t_min, skip_iv=None, active=True):
    """First face (smallest t > t_min) through which the ray leaves cell (f, s).

    Returns (t, slot, u, v, e1, e2, A, B, C) with slot NONE when no face is found."""
    tri, _, sign, _, _ = _slots()
    nV = c.nV
    A = dr.gather(mi.UInt32, c.face_v, f * 3 + 0, active)
    B = dr.gather(mi.UInt32, c.face_v, f * 3 + 1, active)
    C = dr.gather(mi.UInt32, c.face_v, f * 3 + 2, active)
    b0, b1 = s * nV, (s + 1) * nV
    X = [dr.gather(mi.Point3f, c.grid, b + v, active) for b in (b0, b1) for v in (A, B, C)]
    sg = dr.gather(mi.Float, c.sigma, f, active)
    best_t = dr.full(mi.Float, dr.inf, dr.width(f))
    best_slot = dr.full(mi.UInt32, NONE, dr.width(f))
    best_u = dr.zeros(mi.Float, dr.width(f))
    best_v = dr.zeros(mi.Float, dr.width(f))
    best_e1 = dr.zeros(mi.Vector3f, dr.width(f))
    best_e2 = dr.zeros(mi.Vector3f, dr.width(f))
    for k, (i0, i1, i2) in enumerate(tri):
        # the cell's face k; kept if the ray leaves the cell through it
        det, u, v, t, e1, e2 = _ray_triangle(o, w, X[i0], X[i1], X[i2])
        ok = (det * (sg * sign[k]) > 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > t_min) & (t < best_t)
        if skip_iv is not None:
            ok &= (skip_iv != i0) & (skip_iv != i1) & (skip_iv != i2)
        best_t = dr.select(ok, t, best_t)
        best_slot = dr.select(ok, mi.UInt32(k), best_slot)
        best_u = dr.select(ok, u, best_u)
        best_v = dr.select(ok, v, best_v)
        best_e1 = dr.select(ok, e1, best_e1)
        best_e2 = dr.select(ok, e2, best_e2)
    return best_t, best_slot, best_u, best_v, best_e1, best_e2, A, B, C


class _Ctx:
    """What every kernel of one march reads."""

    def __init__(self, g, c, o, w, tmax, eps, rec, start_gv=None):
        self.g, self.c, self.o, self.w, self.tmax, self.eps, self.rec = g, c, o, w, tmax, eps, rec
        self.tab = _tables()
        # the grid vertex a ray starts at (NONE if none): a triangle through it is no crossing
        self.start_gv = start_gv if start_gv is not None else dr.full(mi.UInt32, NONE, dr.width(tmax))

    def not_start(self, gv):
        """False where the triangle (grid vertices gv) passes through the ray's start vertex: a
        planar triangle through the origin cannot be crossed at t > 0 (Embree may report such
        grazing self-hits in float)."""
        sg = self.start_gv
        return (gv[0] != sg) & (gv[1] != sg) & (gv[2] != sg)


def _crossing_od(ctx, gv, bary, ng, fin, active):
    """Optical depth of a crossing from its grid vertices and barycentrics (the fur mesh's
    vertex_skin / vertex_fur attributes interpolated as Mitsuba does)."""
    g, c = ctx.g, ctx.c
    nV = mi.UInt32(c.nV)
    skin = mi.Point3f(0.0)
    h = mi.Float(0.0)
    for j in range(3):
        lay = gv[j] // nV
        base = gv[j] - lay * nV
        skin = dr.fma(bary[j], dr.gather(mi.Point3f, c.grid, base, active), skin)
        h = dr.fma(bary[j], dr.gather(mi.Float, c.heights, lay, active), h)
    thick = dr.select(fin, mi.Float(g.d_fin), mi.Float(g.d))
    rho = density_dr(skin, h, g.hair)
    return crossing_optical_depth(rho, thick, dr.abs(dr.dot(ctx.w, ng)), g.opacity)


def _record(ctx, st, lane, gv, bary, t, od, fin, ok):
    """Count (and in the records pass write) a crossing of lanes ``ok``."""
    if ctx.rec is not None:
        R = ctx.rec
        idx = dr.gather(mi.UInt32, R["offset"], lane, ok) + st["n"]
        ok2 = ok & (idx < R["capacity"])
        dr.scatter(R["lane"], lane, idx, ok2)
        for j in range(3):
            dr.scatter(R["gv"], gv[j], idx * 3 + j, ok2)
            dr.scatter(R["bary"], bary[j], idx * 3 + j, ok2)
        dr.scatter(R["t"], t, idx, ok2)
        dr.scatter(R["od_before"], st["tau"], idx, ok2)
        dr.scatter(R["od"], od, idx, ok2)
        dr.scatter(R["fin"], fin, idx, ok2)
    st["tau"] = dr.select(ok, st["tau"] + od, st["tau"])
    st["n"] = dr.select(ok, st["n"] + 1, st["n"])
    st["t_last"] = dr.select(ok, t, st["t_last"])


def _apply_exit(ctx, st, lane, f, s, t, slot, u, v, e1, e2, A, B, C, active, lost, intruder=None):
    """Leave cell (f, s) through face ``slot`` at t: record a real crossing, move to the next cell.

    ``intruder`` = (prim, t, u, v): lanes where prim is not NONE cross that fur triangle inside
    the cell first instead; they record it and stay in the cell."""
    g, c = ctx.g, ctx.c
    K, nV = c.K, c.nV
    found = active & (slot != NONE)
    wall = slot >= 2
    q = (slot - 2) >> 1
    skin_hit = (slot == 0) & (s == 0)
    real = dr.select(wall, c.fins, ~skin_hit)
    # the crossed triangle's grid vertices and barycentrics
    bary = [1.0 - u - v, u, v]
    gv = []
    for j in range(3):
        i = dr.gather(mi.UInt32, ctx.tab, slot * 3 + j, found)
        lay = s + i // 3
        base = dr.select(i % 3 == 0, A, dr.select(i % 3 == 1, B, C))
        gv.append(lay * nV + base)
    ng = dr.cross(e1, e2)
    fin = wall
    ih = False
    if intruder is not None:
        prim, ti, ui, vi = intruder
        ih = active & (prim != NONE)
        gvi = [dr.gather(mi.UInt32, c.T_gv, prim * 3 + j, ih) for j in range(3)]
        Pi = [dr.gather(mi.Point3f, c.grid, x, ih) for x in gvi]
        gv = [dr.select(ih, a_, b_) for a_, b_ in zip(gvi, gv)]
        bary = [dr.select(ih, a_, b_) for a_, b_ in zip([1.0 - ui - vi, ui, vi], bary)]
        ng = dr.select(ih, dr.cross(Pi[1] - Pi[0], Pi[2] - Pi[0]), ng)
        t = dr.select(ih, ti, t)
        fin = dr.select(ih, prim >= c.n_shell, wall)
        real = real | ih
        found = found | ih
    inside = found & (t < ctx.tmax)
    ng = dr.normalize(ng)
    rec = inside & real & (t > st["t_last"] + ctx.eps) & ctx.not_start(gv)
    od = _crossing_od(ctx, gv, bary, ng, fin, rec)
    _record(ctx, st, lane, gv, bary, t, od, fin, rec)
    # next cell (a lane that crossed a triangle inside the cell stays in it)
    nb = dr.gather(mi.UInt32, c.face_nb, f * 3 + q, inside & wall & ~ih)
    top = slot == 1
    nf_ = dr.select(wall, nb, f)
    ns_ = dr.select(slot == 0, s - 1, dr.select(top, s + 1, s))
    out = (top & (s + 1 >= K - 1)) | (wall & (nb == NONE))
    mode = dr.select(out, mi.UInt32(_OUTSIDE), mi.UInt32(_WALK))
    mode = dr.select(skin_hit, mi.UInt32(_DONE), mode)
    walk_ok = dr.gather(mi.Bool, c.walk_ok, ns_ * c.nf + nf_, inside & (mode == _WALK) & ~ih)
    mode = dr.select((mode == _WALK) & ~walk_ok, mi.UInt32(_QUERY), mode)
    if intruder is not None:
        mode = dr.select(ih, mi.UInt32(_WALK), mode)
        nf_ = dr.select(ih, f, nf_)
        ns_ = dr.select(ih, s, ns_)
    st["mode"] = dr.select(active, dr.select(inside, mode, dr.select(found, mi.UInt32(_DONE), lost)), st["mode"])
    st["f"] = dr.select(inside, nf_, f)
    st["s"] = dr.select(inside, ns_, s)
    st["t_cur"] = dr.select(inside, t, st["t_cur"])


def _step(ctx, d, lane, act):
    """One step of lanes ``act`` in their cell: the nearest of the cell's exit and the fur
    triangles entering it (walked unsafe cells only); record it, and move on or stay."""
    c = ctx.c
    t, slot, u, v, e1, e2, A, B, C = _cell_exit(c, ctx.o, ctx.w, d["f"], d["s"], d["t_cur"], None, act)
    intr = None
    if c.n_walk_unsafe:
        intr = _intruder_hit(ctx, d, dr.select(slot != NONE, t, dr.inf), act)
    _apply_exit(ctx, d, lane, d["f"], d["s"], t, slot, u, v, e1, e2, A, B, C, act, mi.UInt32(_QUERY), intr)


def _intruder_hit(ctx, d, t_exit, act):
    """Nearest crossing before ``t_exit`` (and past the last crossing + eps) with the fur
    triangles listed for the lanes' cells: (prim or NONE, t, u, v)."""
    c = ctx.c
    ci = d["s"] * c.nf + d["f"]
    j0 = dr.gather(mi.UInt32, c.int_off, ci, act)
    j1 = dr.gather(mi.UInt32, c.int_off, ci + 1, act)
    lo = dr.maximum(d["t_cur"], d["t_last"] + ctx.eps)
    o, w = ctx.o, ctx.w
    n = dr.width(j0)

    def cond(j, *_):
        return j < j1

    def body(j, bt, bp, bu, bv):
        prim = dr.gather(mi.UInt32, c.int_prim, j)
        X = [dr.gather(mi.Point3f, c.grid, dr.gather(mi.UInt32, c.T_gv, prim * 3 + k)) for k in range(3)]
        _, u, v, t, _, _ = _ray_triangle(o, w, *X)
        ok = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > lo) & (t < bt)
        return (j + 1, dr.select(ok, t, bt), dr.select(ok, prim, bp), dr.select(ok, u, bu), dr.select(ok, v, bv))

    _, bt, bp, bu, bv = dr.while_loop((mi.UInt32(j0), mi.Float(t_exit), dr.full(mi.UInt32, NONE, n),
                                       dr.zeros(mi.Float, n), dr.zeros(mi.Float, n)), cond, body,
                                      label="furprt-intruders")
    return bp, bt, bu, bv


_KEYS = ("mode", "f", "s", "t_cur", "t_last", "tau", "n", "steps", "t_q", "qe", "qf", "capped")


def _walk(ctx, lane, st, max_steps):
    """Symbolic loop: walk every lane in mode WALK until it leaves the cells (one kernel)."""
    c = ctx.c

    def cond(*x):
        return x[0] == _WALK

    def body(*x):
        d = dict(zip(_KEYS, x))
        act = d["mode"] == _WALK
        _step(ctx, d, lane, act)
        d["steps"] = d["steps"] + 1
        # a lane past its step budget goes on with Embree queries
        d["mode"] = dr.select((d["mode"] == _WALK) & (d["steps"] >= max_steps), mi.UInt32(_QUERY), d["mode"])
        return tuple(d[k] for k in _KEYS)

    out = dr.while_loop(tuple(st[k] for k in _KEYS), cond, body, label="furprt-walk")
    return dict(zip(_KEYS, out))


def _combined(ctx, lane, st, max_steps, max_crossings):
    """Symbolic loop doing both cell steps and Embree queries until every lane is done (one
    kernel: for the few lanes left after the bulk rounds, which would otherwise need many)."""
    c = ctx.c

    def cond(*x):
        return x[0] != _DONE

    def body(*x):
        d = dict(zip(_KEYS, x))
        act = d["mode"] == _WALK
        _step(ctx, d, lane, act)
        d["steps"] = dr.select(act, d["steps"] + 1, d["steps"])
        d["mode"] = dr.select((d["mode"] == _WALK) & (d["steps"] >= max_steps), mi.UInt32(_QUERY), d["mode"])
        _trace(ctx, lane, d)
        if max_crossings is not None:
            cap = (d["mode"] != _DONE) & (d["n"] >= max_crossings)
            d["capped"] = dr.select(cap, 1, d["capped"])
            d["mode"] = dr.select(cap, mi.UInt32(_DONE), d["mode"])
        return tuple(d[k] for k in _KEYS)

    out = dr.while_loop(tuple(st[k] for k in _KEYS), cond, body, label="furprt-march-tail")
    return dict(zip(_KEYS, out))


def _locate(ctx, lane, st, vertex, layer, active):
    """First cell of rays starting at grid vertex (vertex, layer): the cell among those around
    the vertex that the ray leaves first (its faces through the vertex excluded)."""
    c = ctx.c
    K = c.K
    n = dr.width(lane)
    off = dr.gather(mi.UInt32, c.ring_off, vertex)
    cnt = 2 * (dr.gather(mi.UInt32, c.ring_off, vertex + 1) - off)
    keys = ("j", "t", "slot", "u", "v", "e1", "e2", "f", "s", "A", "B", "C")
    z = lambda tp: dr.zeros(tp, n)
    init = (z(mi.UInt32), dr.full(mi.Float, dr.inf, n), dr.full(mi.UInt32, NONE, n), z(mi.Float), z(mi.Float),
            z(mi.Vector3f), z(mi.Vector3f), z(mi.UInt32), z(mi.UInt32), z(mi.UInt32), z(mi.UInt32), z(mi.UInt32))

    def cond(j, *_):
        return j < cnt

    def body(*x):
        d = dict(zip(keys, x))
        j = d["j"]
        f = dr.gather(mi.UInt32, c.ring_f, off + (j >> 1))
        s_i = mi.Int32(layer) - 1 + mi.Int32(j & 1)
        valid = (s_i >= 0) & (s_i <= K - 2)
        s = mi.UInt32(dr.maximum(s_i, 0))
        A = dr.gather(mi.UInt32, c.face_v, f * 3 + 0)
        B = dr.gather(mi.UInt32, c.face_v, f * 3 + 1)
        lv = dr.select(vertex == A, mi.UInt32(0), dr.select(vertex == B, mi.UInt32(1), mi.UInt32(2)))
        iv = mi.UInt32(layer - s) * 3 + mi.UInt32(lv)
        t, slot, u, v, e1, e2, A_, B_, C_ = _cell_exit(c, ctx.o, ctx.w, f, s, mi.Float(0.0), iv, valid & active)
        better = valid & active & (slot != NONE) & (t < d["t"])
        for k_, val in (("t", t), ("slot", slot), ("u", u), ("v", v), ("e1", e1), ("e2", e2), ("f", f), ("s", s),
                        ("A", A_), ("B", B_), ("C", C_)):
            d[k_] = dr.select(better, val, d[k_])
        d["j"] = j + 1
        return tuple(d[k] for k in keys)

    out = dict(zip(keys, dr.while_loop(init, cond, body, label="furprt-locate")))
    # nothing found: a ray from the top layer has left the fur; any other asks Embree
    lost = dr.select(mi.UInt32(layer) == K - 1, mi.UInt32(_OUTSIDE), mi.UInt32(_QUERY))
    _apply_exit(ctx, st, lane, out["f"], out["s"], out["t"], out["slot"], out["u"], out["v"], out["e1"], out["e2"],
                out["A"], out["B"], out["C"], active, lost)
    st["steps"] = dr.select(active, st["steps"] + 1, st["steps"])
    return dr.select(active, cnt, 0)


def _trace(ctx, lane, st):
    """One Embree query for lanes outside the fur (envelope) or in unsafe / unknown places (fur mesh)."""
    g, c = ctx.g, ctx.c
    K, nV, nf, nE = c.K, c.nV, c.nf, c.nE
    mode = st["mode"]
    outm, qm = mode == _OUTSIDE, mode == _QUERY
    act = outm | qm
    # from the last real crossing + eps (the ground truth's rule), and at least eps past this lane's
    # previous query hit (so that queries always advance, also past virtual walls)
    t0 = dr.maximum(dr.maximum(st["t_cur"], st["t_last"] + ctx.eps), st["t_q"] + ctx.eps)
    ray = mi.Ray3f(ctx.o + ctx.w * t0, ctx.w)
    ray.maxt = dr.maximum(ctx.tmax - t0, 0.0)
    pe = c.envelope.ray_intersect_preliminary(ray, coherent=False, active=outm)
    pf = g.fur_scene().ray_intersect_preliminary(ray, coherent=False, active=qm)
    hit = (outm & pe.is_valid()) | (qm & pf.is_valid())
    prim = dr.select(outm, pe.prim_index, pf.prim_index)
    b1 = dr.select(outm, pe.prim_uv.x, pf.prim_uv.x)
    b2 = dr.select(outm, pe.prim_uv.y, pf.prim_uv.y)
    t = t0 + dr.select(outm, pe.t, pf.t)
    # the face: kind (0 shell, 1 wall), id (face or edge), layer / slab, half
    kind_e = dr.gather(mi.UInt32, c.env_code, prim * 4 + 0, hit & outm)
    id_e = dr.gather(mi.UInt32, c.env_code, prim * 4 + 1, hit & outm)
    ls_e = dr.gather(mi.UInt32, c.env_code, prim * 4 + 2, hit & outm)
    is_shell_f = prim < c.n_shell
    qf = prim - c.n_shell
    # an unsafe cell's face seen from outside: ask the whole fur mesh from the same start instead
    to_query = hit & outm & (kind_e == 2)
    hit &= ~to_query
    kind = dr.select(outm, kind_e, dr.select(is_shell_f, 0, 1))
    fid = dr.select(outm, id_e, dr.select(is_shell_f, prim % nf, (qf % nE)))
    ls = dr.select(outm, ls_e, dr.select(is_shell_f, prim // nf + 1, (qf // nE) >> 1))
    gv = [dr.select(outm, dr.gather(mi.UInt32, c.env_gv, prim * 3 + j, hit & outm),
                    dr.gather(mi.UInt32, c.T_gv, prim * 3 + j, hit & qm)) for j in range(3)]
    P = [dr.gather(mi.Point3f, c.grid, x, hit) for x in gv]
    ng = dr.normalize(dr.cross(P[1] - P[0], P[2] - P[0]))
    bary = [1.0 - b1 - b2, b1, b2]
    wall = kind == 1
    real = (~wall | c.fins) & ctx.not_start(gv)
    rec = hit & real
    od = _crossing_od(ctx, gv, bary, ng, wall, rec)
    _record(ctx, st, lane, gv, bary, t, od, wall, rec)
    # the cell beyond the face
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
    # shell: up -> slab ls (outside above the top), down -> slab ls - 1; wall: the face on the far side
    nf_ = dr.select(wall, dr.select(to1, f1, f2), fid)
    ns_ = dr.select(wall, ls, dr.select(up, ls, ls - 1))
    out = dr.select(wall, nf_ == NONE, up & (ls >= K - 1))
    # the cell on the near side (where the ray comes from) decides whether 'outside' is trusted
    near_f = dr.select(wall, dr.select(to1, f2, f1), fid)
    near_s = dr.select(wall, ls, dr.select(up, ls - 1, ls))
    near_safe = dr.gather(mi.Bool, c.safe, near_s * nf + near_f, hit & out & (near_f != NONE))
    walk_ok = dr.gather(mi.Bool, c.walk_ok, ns_ * nf + nf_, hit & ~out)
    mode_n = dr.select(out, dr.select(near_safe, mi.UInt32(_OUTSIDE), mi.UInt32(_QUERY)),
                       dr.select(walk_ok, mi.UInt32(_WALK), mi.UInt32(_QUERY)))
    st["mode"] = dr.select(act, dr.select(hit, mode_n, dr.select(to_query, mi.UInt32(_QUERY), mi.UInt32(_DONE))), mode)
    st["t_cur"] = dr.select(to_query, t0, st["t_cur"])
    st["f"] = dr.select(hit & ~out, nf_, st["f"])
    st["s"] = dr.select(hit & ~out, ns_, st["s"])
    st["t_cur"] = dr.select(hit, t, st["t_cur"])
    st["t_q"] = dr.select(hit, t, st["t_q"])
    st["qe"] = dr.select(outm, st["qe"] + 1, st["qe"])
    st["qf"] = dr.select(qm, st["qf"] + 1, st["qf"])


def march(g, o, w, tmax=None, active=None, *, vertex=None, layer=None, records: bool = False,
          max_crossings: int | None = None, max_steps: int = 1 << 16) -> MarchResult:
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
        ``RAY_EPS * d``), its first cell is found among the cells around that vertex instead of
        by an Embree query.
    records : bool
        Also return every crossing (:class:`Crossings`).
    max_crossings : int, optional
        A cap on the crossings of one ray; rays that reach it are counted in
        ``stats['truncated']``. Default: none (march until no fur is hit).
    max_steps : int
        Cell steps after which a lane continues with Embree queries (not a cap: counted in
        ``stats['walk_budget']``).

    Returns
    -------
    MarchResult
        ``tau`` (optical depth without alpha), ``count`` (crossings per lane), ``records`` and
        ``stats`` (walk steps, locate candidates, envelope and fur-mesh queries, rounds,
        truncated rays).
    """
    c = fur_cells(g)
    n_all = dr.width(o)
    if tmax is None:
        tmax = dr.full(mi.Float, dr.inf, n_all)
    if active is None:
        active = dr.full(mi.Bool, True, n_all)
    eps = float(RAY_EPS * g.d)
    stats = dict(rays=int(dr.count(active)[0]), walk_steps=0, locate_candidates=0, envelope_queries=0,
                 fur_queries=0, rounds=0, truncated=0, unsafe_cells=c.n_unsafe, unsafe_walked=c.n_walk_unsafe,
                 walk_budget=0,
                 time_locate_s=0.0, time_walk_s=0.0, time_trace_s=0.0, time_tail_s=0.0)
    res = _run(g, c, o, w, tmax, active, vertex, layer, eps, None, max_crossings, max_steps, stats)
    tau, count = res
    recs = None
    if records:
        cnt = count
        total = int(dr.sum(cnt)[0]) if n_all else 0
        offset = dr.prefix_sum(cnt) if n_all else cnt
        R = {"offset": offset, "capacity": mi.UInt32(total),
             "lane": dr.zeros(mi.UInt32, total), "gv": dr.zeros(mi.UInt32, 3 * total),
             "bary": dr.zeros(mi.Float, 3 * total), "t": dr.zeros(mi.Float, total),
             "od_before": dr.zeros(mi.Float, total), "od": dr.zeros(mi.Float, total),
             "fin": dr.zeros(mi.Bool, total)}
        st2 = dict(stats)
        tau2, count2 = _run(g, c, o, w, tmax, active, vertex, layer, eps, R, max_crossings, max_steps, st2)
        if not dr.all(count2 == count):
            raise RuntimeError("fur marcher: the records pass found other crossings than the counting pass")
        recs = Crossings(np.asarray(R["lane"]).astype(np.int64), np.asarray(R["gv"]).reshape(-1, 3).astype(np.int64),
                         np.asarray(R["bary"]).reshape(-1, 3), np.asarray(R["t"]), np.asarray(R["od_before"]),
                         np.asarray(R["od"]), np.asarray(R["fin"]))
    return MarchResult(tau, count, recs, stats)


def _run(g, c, o, w, tmax, active, vertex, layer, eps, R, max_crossings, max_steps, stats):
    n_all = dr.width(o)
    tau_all = dr.zeros(mi.Float, n_all)
    cnt_all = dr.zeros(mi.UInt32, n_all)
    lane = dr.compress(mi.Bool(active) | dr.zeros(mi.Bool, n_all))
    n = dr.width(lane)
    if n == 0:
        return tau_all, cnt_all
    sgv = None
    if vertex is not None:
        sgv = dr.gather(mi.UInt32, layer, lane) * c.nV + dr.gather(mi.UInt32, vertex, lane)
    ctx = _Ctx(g, c, mi.Point3f(dr.gather(type(o), o, lane)), mi.Vector3f(dr.gather(type(w), w, lane)),
               dr.gather(mi.Float, tmax, lane), eps, R, sgv)
    # a ray from outside the fur's box enters it through the envelope; any other asks the fur mesh
    out_box = dr.any((ctx.o < c.box_lo) | (ctx.o > c.box_hi))
    st = {"mode": dr.select(out_box, mi.UInt32(_OUTSIDE), mi.UInt32(_QUERY)), "f": dr.zeros(mi.UInt32, n), "s": dr.zeros(mi.UInt32, n),
          "t_cur": dr.zeros(mi.Float, n), "t_last": dr.full(mi.Float, -eps, n), "tau": dr.zeros(mi.Float, n),
          "n": dr.zeros(mi.UInt32, n), "steps": dr.zeros(mi.UInt32, n), "t_q": dr.full(mi.Float, -dr.inf, n),
          "qe": dr.zeros(mi.UInt32, n), "qf": dr.zeros(mi.UInt32, n), "capped": dr.zeros(mi.UInt32, n)}
    if vertex is not None:
        vx = dr.gather(mi.UInt32, vertex, lane)
        ly = dr.gather(mi.UInt32, layer, lane)
        vs = dr.gather(mi.Bool, c.vsafe, ly * c.nV + vx)
        t_ = time.perf_counter()
        cand = _locate(ctx, lane, st, vx, ly, vs)
        dr.eval(st)
        dr.sync_thread()
        stats["time_locate_s"] += time.perf_counter() - t_
        stats["locate_candidates"] += int(dr.sum(cand)[0])
    bulk = 0
    while True:
        t_ = time.perf_counter()
        if bulk < _BULK_ROUNDS:
            # bulk rounds: a walk kernel, then one query per lane that needs one (compacted after)
            st = _walk(ctx, lane, st, max_steps)
            dr.eval(st)
            dr.sync_thread()
            t1_ = time.perf_counter()
            _trace(ctx, lane, st)
            if max_crossings is not None:
                cap = (st["mode"] != _DONE) & (st["n"] >= max_crossings)
                st["capped"] = dr.select(cap, 1, st["capped"])
                st["mode"] = dr.select(cap, mi.UInt32(_DONE), st["mode"])
            dr.eval(st)
            dr.sync_thread()
            stats["time_walk_s"] += t1_ - t_
            stats["time_trace_s"] += time.perf_counter() - t1_
        else:
            # the lanes left: one kernel to the end
            st = _combined(ctx, lane, st, max_steps, max_crossings)
            dr.eval(st)
            dr.sync_thread()
            stats["time_tail_s"] += time.perf_counter() - t_
        bulk += 1
        stats["rounds"] += 1
        done = st["mode"] == _DONE
        if dr.any(done):
            dr.scatter(tau_all, st["tau"], lane, done)
            dr.scatter(cnt_all, st["n"], lane, done)
            for k_, key in (("walk_steps", "steps"), ("envelope_queries", "qe"), ("fur_queries", "qf"),
                            ("truncated", "capped")):
                stats[k_] += int(dr.sum(dr.select(done, st[key], 0))[0])
            keep = dr.compress(~done)
            if dr.width(keep) == 0:
                break
            lane = dr.gather(mi.UInt32, lane, keep)
            st = {k: dr.gather(type(v), v, keep) for k, v in st.items()}
            ctx = _Ctx(g, c, dr.gather(mi.Point3f, ctx.o, keep), dr.gather(mi.Vector3f, ctx.w, keep),
                       dr.gather(mi.Float, ctx.tmax, keep), eps, R, dr.gather(mi.UInt32, ctx.start_gv, keep))
            dr.eval(st, lane, ctx.o, ctx.w, ctx.tmax, ctx.start_gv)
    dr.eval(tau_all, cnt_all)
    return tau_all, cnt_all


def march_embree(g, o, w, tmax=None, active=None):
    """Alternative kept for comparison (benchmarks): tau by Embree closest-hit queries over the
    whole fur mesh in one symbolic loop (no cell walk). Returns (tau, queries)."""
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
