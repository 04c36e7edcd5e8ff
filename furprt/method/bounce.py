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

A pass is linear in M^(n): the bounced term of the points is a sparse matrix W (points x
grid rows, one per colour channel) times the table (:func:`bounce_operator`); W depends only
on the points, directions, alpha and albedos, so :func:`interreflect` computes it once and
every further pass is one sparse product.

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
from .compress import check_layers, take_layers
from .march import march
from .transfer import _grid_vertices, _sample_rays, alpha_dr, first_layer_above

__all__ = ["BounceOperator", "bounce_operator", "bounce_operator_np", "apply_operator", "interreflect",
           "record_transfer_rgb", "record_parts", "summed", "SUM_FROM_PASSES",
           "check_bounces", "MAX_BOUNCES"]

#: The largest bounce count accepted (the scene schema's ``prt.bounces`` range).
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


def _skin_rows(g, prim, uv, active=None):
    """(rows of layer 0, barycentrics, interpolated normal) of skin hits: triangle ``prim`` at
    barycentrics ``uv`` (a preliminary intersection's ``prim_index`` and ``prim_uv``), the lanes
    not ``active`` (None: all are) read as vertex 0 of face 0."""
    F = mi.UInt32(g.base.F.astype(np.uint32).ravel())
    Nb = mi.Float(g.base.N.astype(np.float32).ravel())
    b1, b2 = uv[0], uv[1]
    if active is not None:
        prim, b1, b2 = dr.select(active, prim, 0), dr.select(active, b1, 0.0), dr.select(active, b2, 0.0)
    rows = [dr.gather(mi.UInt32, F, prim * 3 + c) for c in range(3)]
    bary = [1.0 - b1 - b2, b1, b2]                # (a miss: vertex 0 of face 0, weighted 0 by the caller)
    nrm = dr.normalize(sum(bary[t] * dr.gather(mi.Vector3f, Nb, rows[t]) for t in range(3)))
    return rows, bary, nrm


class _Triplets:
    """The (point, grid row, weight per colour channel) entries of a bounce operator, kept as blocks
    of the factors of each entry (as given: views, no copies) and made sparse matrices once
    (:meth:`operator`, coordinate form, duplicates kept; :func:`summed` sums them for an operator
    applied many times): no dense points x rows scatter target (the cost of the first version, issue
    21 item 1), and no (entries, 3) float64 copies per block (the page-touching cost of the second:
    on the shared 2-core VM a fresh 160 MB array has cost 2-3 s).

    A block added without a colour, and the entries made elsewhere (:meth:`add_entries`: the planar
    crossings' and the skin hits', made in the kernels that find them), take their columns' colour
    (``column_colour[column // V]``: the skin's for layer 0, the layer's albedo above it), as does
    every traced crossing whose three grid vertices lie on one layer above the skin. Their entries
    need no colour of their own, so one matrix holds them for all three channels
    (:class:`BounceOperator`)."""

    def __init__(self, column_colour=None, V: int = 0):
        self.column_colour = None if column_colour is None else np.asarray(column_colour, np.float64)
        self.V = int(V)
        self.blocks = []   # (pt, rows (3 arrays), bary (3 arrays), wgt, (colour index or None, (M, 3) table) or None)
        self.entries = []  # (row, column, value) arrays of entries made elsewhere, their columns' colour

    def add_entries(self, row, col, val):
        """Entries made elsewhere (:func:`_planar_skin_rows`, :func:`_skin_entries`: in the kernel that
        locates them): rows, columns and values (``wgt * bary``), each entry's colour its column's.
        They are kept as given, an entry of value 0 included (a planar crossing beyond the skin's
        edge: 19 % of the plane's entries at 200 directions; it adds 0 to every product)."""
        if self.column_colour is None:
            raise ValueError("entries without a colour need the column colours (_Triplets(column_colour, V))")
        if len(val):
            self.entries.append((row, col, val))

    def add(self, pt, rows, bary, wgt, colour=None, index=None):
        """Entries of the lanes with ``wgt`` > 0: row ``pt``, columns ``rows[t]`` (3 arrays), value
        ``wgt * bary[t] * colour`` (``colour``: (3,), or a (M, 3) table read at each lane's ``index``;
        None: the colour of the entry's column, ``column_colour[rows[t] // V]``).
        The arrays are kept as given (views, no copies) until :meth:`operator`."""
        if colour is None and self.column_colour is None:
            raise ValueError("a block without a colour needs the column colours (_Triplets(column_colour, V))")
        keep = wgt > 0
        if not np.any(keep):
            return
        if not np.all(keep):           # (a copy only where some lane drops out)
            pt, wgt = pt[keep], wgt[keep]
            rows, bary = [r[keep] for r in rows], [b[keep] for b in bary]
            index = None if index is None else index[keep]
        col = None if colour is None else (index, np.atleast_2d(np.asarray(colour, np.float64)))
        self.blocks.append((pt, list(rows), list(bary), wgt, col))

    def _pieces(self, blocks=None):
        """(block, t, first entry) of every block and t = 0, 1, 2 (the first version's triplet order)."""
        pos = 0
        for b in self.blocks if blocks is None else blocks:
            for t in range(3):
                yield b, t, pos
                pos += len(b[3])

    def _column(self, cols, ch: int):
        """Channel ``ch`` of the colour of columns ``cols``."""
        return self.column_colour[:, ch][cols // self.V]

    def _coo(self, blocks, shape, scale: float, channels, entries=()):
        """Coordinate matrices of ``blocks``' entries (and the ``entries`` after them): one per item of
        ``channels`` (a channel, whose colour each value carries, or None: no colour), sharing the
        row and column arrays."""
        from scipy.sparse import coo_matrix
        n3 = 3 * sum(len(b[3]) for b in blocks)
        nnz = n3 + sum(len(e[2]) for e in entries)
        if not nnz:
            return [coo_matrix(shape, dtype=np.float32) for _ in channels]
        r, c = _buffer(nnz, np.int32), _buffer(nnz, np.int32)
        for b, t, p in self._pieces(blocks):
            r[p:p + len(b[3])], c[p:p + len(b[3])] = b[0], b[1][t]
        p = n3
        for e in entries:
            r[p:p + len(e[2])], c[p:p + len(e[2])] = e[0], e[1]
            p += len(e[2])
        out, v = [], _buffer(nnz, np.float64)
        for ch in channels:
            p = n3
            for e in entries:
                v[p:p + len(e[2])] = e[2]
                if ch is not None:
                    v[p:p + len(e[2])] *= self._column(e[1], ch)
                p += len(e[2])
            colour = {}
            for b, t, p in self._pieces(blocks):
                e = p + len(b[3])
                np.multiply(b[3], b[2][t], out=v[p:e], dtype=np.float64)
                if ch is None:
                    continue
                if b[4] is None:
                    v[p:e] *= self._column(b[1][t], ch)
                    continue
                if id(b) not in colour:                  # (once per block: its three pieces share it)
                    colour[id(b)] = _channel(b[4], ch)
                v[p:e] *= colour[id(b)]
            v *= scale
            out.append(coo_matrix((v.astype(np.float32), (r, c)), shape=shape))
        return out

    def matrices(self, shape, scale: float) -> list:
        """The 3 sparse matrices (one per channel) of the entries, times ``scale``, in coordinate form
        (``scipy.sparse.coo_matrix``, the row and column arrays shared by the channels): each entry's
        value ``((wgt * bary) * colour) * scale`` computed in float64 and rounded to float32. The
        entries are kept as added, duplicates (the same point and row, from several directions)
        included: a product with the matrix sums them in one pass over the entries, where building
        a compressed (csr) matrix sorts every row first, which costs as much as about 7-13 products
        (the largest part of building the plane's operator, issue 21 item 1; :func:`summed` does it
        where the operator is applied more often, its products then 3-5x cheaper). The index arrays
        come from Dr.Jit's allocator (:func:`_buffer`: a fresh large numpy array costs page faults,
        seconds per GB on the shared VM)."""
        return self._coo(self.blocks, shape, scale, (0, 1, 2), self.entries)

    def operator(self, shape, scale: float) -> "BounceOperator":
        """The entries as a :class:`BounceOperator`: the blocks without a colour of their own in one
        matrix (values ``(wgt * bary) * scale``) whose product reads the table times its columns'
        colours, the others in one matrix per channel (as :meth:`matrices`)."""
        plain = [b for b in self.blocks if b[4] is None]
        own = [b for b in self.blocks if b[4] is not None]
        base = self._coo(plain, shape, scale, (None,), self.entries)[0] if plain or self.entries else None
        rest = self._coo(own, shape, scale, (0, 1, 2)) if own else None
        return BounceOperator(shape, self.V, self.column_colour, base, rest)


class BounceOperator:
    """A bounce pass as a linear operator on the RGB transfer table (:func:`bounce_operator`):
    channel c's bounced term is ``W_c @ table_c``, with

        W_c = base @ diag(colour_c of each column) + rest_c

    ``base`` holds every entry whose colour is its column's (the layer's albedo; the skin's on
    layer 0), once for the three channels, so one product on the colour-scaled table gives all
    three (a third of the index reads and of the values to build: the plane's bounce pass, issue
    21 item 1); ``rest`` (None where there is none) the entries of their own colour, one matrix
    per channel (a fin crossing's albedo is that of its interpolated height).

    Parameters
    ----------
    shape : (int, int)
        (points, K * V).
    V : int
        Base vertices (a column's layer is ``column // V``).
    column_colour : np.ndarray or None
        (K, 3) colour of the columns of each layer.
    base : scipy.sparse matrix or None
    rest : list of 3 scipy.sparse matrices or None

    Examples
    --------
    >>> from scipy.sparse import coo_matrix
    >>> b = coo_matrix(([0.5], ([0], [1])), shape=(1, 2))
    >>> W = BounceOperator((1, 2), 1, np.array([[1.0, 1, 1], [0.2, 0.4, 0.6]]), b, None)
    >>> W.apply(np.ones((2, 1, 3, 1), np.float32))[0, :, 0].tolist()
    [0.10000000149011612, 0.20000000298023224, 0.30000001192092896]
    """

    def __init__(self, shape, V: int, column_colour, base, rest):
        if base is not None and column_colour is None:
            raise ValueError("BounceOperator: a colour-free matrix needs the column colours")
        self.shape, self.V, self.column_colour, self.base, self.rest = tuple(shape), int(V), column_colour, base, rest

    @property
    def nnz(self) -> int:
        """Values stored: the colour-free matrix's and each channel's own (duplicates kept until :meth:`summed`)."""
        return (0 if self.base is None else self.base.nnz) + (0 if self.rest is None else sum(w.nnz for w in self.rest))

    def apply(self, table: np.ndarray) -> np.ndarray:
        """The bounced term of every point from an RGB transfer table.

        The colour-free matrix's product is taken in float32 on the colour-scaled table (twice as
        fast as float64): a row sums up to thousands of entries at the scenes' own directions, and
        the product differs from a float64 one by 1.1e-6 of the largest value on plane-121 (200
        directions, up to 1482 entries a row), 1.4e-6 on the sphere (256, 2487) and 2.6e-6 on
        bunny-1000 (800, 14181), far below the transfer's sampling noise; the per-channel
        matrices' products are float64.

        Parameters
        ----------
        table : np.ndarray
            (K, V, 3, n) RGB transfer of every layer and vertex.

        Returns
        -------
        np.ndarray
            (N, 3, n) float32.
        """
        K, V, _, nc = table.shape
        out = np.zeros((self.shape[0], 3, nc), np.float32)
        if self.base is not None:        # (float32: twice as fast as float64; the method text says how close)
            X = np.asarray(table, np.float32) * self.column_colour[:K, None, :, None].astype(np.float32)
            out = (self.base @ X.reshape(K * V, 3 * nc)).reshape(-1, 3, nc)
        if self.rest is not None:
            flat = np.ascontiguousarray(table.reshape(K * V, 3, nc).transpose(1, 0, 2), dtype=np.float64)
            out = out + np.stack([self.rest[c] @ flat[c] for c in range(3)], 1)
        return out.astype(np.float32, copy=False)

    def summed(self) -> "BounceOperator":
        """The same operator with its duplicate entries summed (compressed rows).

        Returns
        -------
        BounceOperator
        """
        return BounceOperator(self.shape, self.V, self.column_colour, None if self.base is None else self.base.tocsr(),
                              None if self.rest is None else [w.tocsr() for w in self.rest])

    def matrices(self) -> list:
        """The 3 per-channel matrices W_c (coordinate form; duplicates as stored).

        Returns
        -------
        list of scipy.sparse.coo_matrix
            (N, K * V) each, float32.
        """
        from scipy.sparse import coo_matrix
        out = []
        for c in range(3):
            parts = []
            if self.base is not None:
                b = self.base.tocoo()
                parts.append((b.data.astype(np.float64) * self.column_colour[:, c][b.col // self.V], b.row, b.col))
            if self.rest is not None:
                r = self.rest[c].tocoo()
                parts.append((r.data.astype(np.float64), r.row, r.col))
            if not parts:
                out.append(coo_matrix(self.shape, dtype=np.float32))
                continue
            v, r, k = (np.concatenate([p[i] for p in parts]) for i in range(3))
            out.append(coo_matrix((v.astype(np.float32), (r, k)), shape=self.shape))
        return out


#: Entries per slice of the per-crossing float64 arithmetic (:func:`_crossing_layers`, :func:`_crossing_weights`).
_SLICE = 1 << 20

_DR_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.float32): "Float", np.dtype(np.int32): "Int32"}


def _buffer(n: int, dtype) -> np.ndarray:
    """An uninitialised numpy array of ``n`` entries in memory from Dr.Jit's allocator (a view that
    keeps it alive): Dr.Jit keeps freed blocks for reuse, where numpy hands large arrays back to the
    system at once and faults fresh pages in at the next call (0.2-3 s per pass on the shared VM)."""
    return np.asarray(dr.empty(getattr(mi, _DR_TYPES[np.dtype(dtype)]), int(n))) if n else np.empty(0, dtype)


def _channel(colour, ch: int):
    """Channel ``ch`` of a block's colour (index or None, (M, 3) table) for each of its lanes."""
    index, table = colour
    return table[0, ch] if index is None else table[:, ch][index]


def _np(*xs):
    """numpy copies of Dr.Jit arrays (one evaluation for all)."""
    dr.eval(*xs)
    return [np.asarray(x) for x in xs]


def _planar_layer_weights(g, sp, hp, npt, w, alpha):
    """(weights Tr_j (1 - T_j) of layers 1..K-1 as one array, layer-major; optical depth of all the
    layers above each lane's point), both lazy: the caller evaluates them in one kernel with the
    rest of its rays' values (:func:`_operator_chunk`). A layer not above the point weighs 0."""
    cosn, wt = _planar_frame(w, npt)
    j0 = first_layer_above(hp, g.d, g.K)
    od_before = mi.Float(0.0)
    wgts = []
    for j in range(1, g.K):
        hj = float(g.heights[j])
        act = mi.Int32(j) >= j0
        q = sp + ((hj - hp) / cosn) * wt
        od = dr.select(act, crossing_optical_depth(density_dr(q, mi.Float(hj), g.hair), g.d, cosn, g.opacity), 0.0)
        wgts.append(dr.exp(-alpha * od_before) * (1.0 - dr.exp(-alpha * od)))
        od_before = od_before + od
    return dr.concat(wgts), od_before


def _planar_entries(g, flat, points, w, S: int, out: _Triplets, offset: int):
    """Add every planar crossing's entries Tr_j (1 - T_j) a_j on its skin triangle's rows of layer j
    to ``out``, from the evaluated ``flat`` weights (:func:`_planar_layer_weights`) of the rays of
    the ``points`` (skin point, height and normal of each point) in the directions ``w`` (S per
    point, point-major, evaluated).

    The skin point under a crossing is located (a ray along -n) only for the crossings of weight
    > 0, all layers in one query (:func:`_planar_skin_rows`, which also makes their entries): a
    lane's layers below its point weigh 0 and cast no ray. Each crossing's colour is its
    layer's, the colour of its columns."""
    idx = dr.compress(flat > 0)                              # per layer, lanes ascending
    if dr.width(idx) == 0:
        return
    n = dr.opaque(mi.UInt32, dr.width(w))
    out.add_entries(*_planar_skin_rows(g, idx % n, idx // n + 1, points, w, S, dr.gather(mi.Float, flat, idx), offset))


def _planar_frame(w, npt):
    """(max(w.n, 1e-4), the tangential part of w) of planar tau's crossing points."""
    return dr.maximum(dr.dot(w, npt), 1e-4), w - dr.dot(w, npt) * npt


def _planar_skin_rows(g, lane, layer, points, w, S: int, wgt, offset: int):
    """(row, column, value) numpy arrays of the entries of candidate crossings (``lane``, 1-based
    ``layer``, ``wgt`` > 0) of the rays of the ``points`` (skin point, height, normal of each) in
    the directions ``w`` (S per point), made in one kernel: the skin triangle under each crossing (a ray along -n from
    above it), the crossing's owner point (+ ``offset``) as row, the triangle's vertices on the
    crossing's layer as columns, ``wgt`` times their barycentric weights as values (0 beyond the
    skin's edge: no fur scatters there); vertex t's entries of every crossing, then t + 1's.
    The crossing point is the one of :func:`_planar_layer_weights`, recomputed from the lane's ray."""
    pt = lane // dr.opaque(mi.UInt32, S)
    sp, hp, npt = (dr.gather(type(x), x, pt) for x in points)      # (from the points: cached, unlike the lanes')
    w = dr.gather(type(w), w, lane)
    cosn, wt = _planar_frame(w, npt)
    hj = dr.gather(mi.Float, mi.Float(np.asarray(g.heights, np.float32)), layer)
    q = sp + ((hj - hp) / cosn) * wt
    reach = 4.0 * float(g.H) + 1.0
    pi = g.skin_scene().ray_intersect_preliminary(mi.Ray3f(q + npt * reach, -npt), coherent=True)   # (sorted by
    on = pi.is_valid()                        # layer and lane: neighbouring rays start close; a fifth faster)
    rows, bary, _ = _skin_rows(g, pi.prim_index, pi.prim_uv, on)
    row0 = layer * dr.opaque(mi.UInt32, g.base.n_vertices)
    wn = dr.select(on, wgt, 0.0)
    owner = pt + dr.opaque(mi.UInt32, offset)
    r, c, v = _np(dr.concat([owner] * 3), dr.concat([x + row0 for x in rows]), dr.concat([wn * b for b in bary]))
    return r.view(np.int32), c.view(np.int32), v


def _crossing_layers(g, c) -> np.ndarray:
    """The layer of each marched crossing (its albedo's), as ``layer_index_np`` of its barycentric
    height: a crossing whose three grid vertices lie on one layer (every shell crossing) takes that
    layer's index directly (the same value: its height is the layer's, times barycentrics summing to
    1), the others (fins) the height interpolated in float64 as before. In slices of ``_SLICE``."""
    V = g.base.n_vertices
    H = np.asarray(g.heights, np.float64)
    table = layer_index_np(H, g.d, g.K).astype(np.int32)
    out = _buffer(len(c.gv), np.int32)
    for s0 in range(0, len(out), _SLICE):
        gv = c.gv[s0:s0 + _SLICE]
        lay = gv // V                                        # (n, 3) the vertices' layers
        o = table[lay[:, 0]]
        mixed = np.flatnonzero((lay[:, 0] != lay[:, 1]) | (lay[:, 0] != lay[:, 2]))
        if len(mixed):
            height = np.einsum("ri,ri->r", c.bary[s0:s0 + _SLICE][mixed], H[lay[mixed]])
            o[mixed] = layer_index_np(height, g.d, g.K)
        out[s0:s0 + len(o)] = o
    return out


def _crossing_weights(od_before, od, alpha: float) -> np.ndarray:
    """Tr (1 - T) = exp(-alpha od_before) (1 - exp(-alpha od)) in float64, in slices of ``_SLICE``
    (one array the size of the records rather than eight: a fresh large array costs page faults,
    seconds on the shared VM); the same operations and values as the one-line expression."""
    out = _buffer(len(od), np.float64)
    for s0 in range(0, len(od), _SLICE):
        s1 = min(len(od), s0 + _SLICE)
        out[s0:s1] = np.exp(-alpha * od_before[s0:s1].astype(np.float64)) * \
            (1.0 - np.exp(-alpha * od[s0:s1].astype(np.float64)))
    return out


def _traced_weights(g, pt, o, w, tmax, *, alpha: float, albedo, out: _Triplets, offset: int, grid=None):
    """Add every marched crossing's entries Tr (1 - T) a on its triangle's grid rows to ``out`` (as
    :func:`_planar_entries`); returns the optical depth of each ray. ``grid``: (vertex, layer) of each
    point when the points are fur-grid vertices (the marcher then starts from that vertex's cells, as
    the direct transfer's precompute does)."""
    vk = {} if grid is None else {"vertex": dr.gather(mi.UInt32, grid[0], pt),
                                  "layer": dr.gather(mi.UInt32, grid[1], pt)}
    r = march(g, o, w, tmax, records=True, index_dtype=np.uint32, dense_only=True, **vk)   # (od = 0 weighs 0)
    c = r.records
    if len(c.lane) == 0:
        return r.tau
    wgt = _crossing_weights(c.od_before, c.od, float(alpha))
    keep = np.flatnonzero(wgt > 0)                 # (the march records only od > 0: Tr (1 - T) > 0 but where Tr
    if len(keep) == 0:                             # underflows)
        return r.tau
    if len(keep) < len(wgt):                       # the rest weigh 0: no layers, owners or entries for them
        c, wgt = _take(c, keep), wgt[keep]
    owner = np.asarray(pt).astype(np.int32)[c.lane]
    owner += np.int32(offset)
    layer = _crossing_layers(g, c)
    V = g.base.n_vertices
    own = np.flatnonzero((layer == 0) | np.any(c.gv // V != layer[:, None], axis=1))   # colour not its columns'
    if len(own):                                    # (fins across layers; a crossing on the skin's layer)
        plain = np.ones(len(wgt), bool)
        plain[own] = False
        out.add(owner[own], [c.gv[own, t] for t in range(3)], [c.bary[own, t] for t in range(3)], wgt[own],
                np.asarray(albedo, np.float64), index=layer[own])
        wgt = np.where(plain, wgt, 0.0)             # (add keeps the lanes of weight > 0)
    out.add(owner, [c.gv[:, t] for t in range(3)], [c.bary[:, t] for t in range(3)], wgt)
    return r.tau


def _take(c, keep):
    """The crossings ``keep`` (indices, increasing) of a marcher's records, in their order."""
    import dataclasses
    return type(c)(**{f.name: getattr(c, f.name)[keep] for f in dataclasses.fields(c)})


def _triplets(g, albedo, skin_albedo) -> _Triplets:
    """An empty :class:`_Triplets` whose columns take their layer's colour: the skin's on layer 0, the
    layer's albedo above it."""
    colour = np.array(albedo, np.float64, copy=True).reshape(g.K, 3)
    colour[0] = np.asarray(skin_albedo, np.float64)
    return _Triplets(colour, g.base.n_vertices)


def _skin_entries(g, sw, pt, prim, uv, out: _Triplets, offset: int):
    """Add the entries of the rays that see the skin (weight ``sw`` > 0: Tr, the skin seen from
    above) on the skin triangle's rows (``prim``, barycentrics ``uv`` of the hit) to ``out``, their
    colour the skin's (layer 0's columns); only those rays are gathered (none for a plane's points)."""
    idx = dr.compress(sw > 0)
    if dr.width(idx) == 0:
        return
    rows, bary, _ = _skin_rows(g, dr.gather(mi.UInt32, prim, idx), [dr.gather(mi.Float, x, idx) for x in (uv.x, uv.y)])
    wgt = dr.gather(mi.Float, sw, idx)
    r, c, val = _np(dr.concat([dr.gather(mi.UInt32, pt, idx) + dr.opaque(mi.UInt32, offset)] * 3), dr.concat(rows),
                    dr.concat([wgt * b for b in bary]))
    out.add_entries(r.view(np.int32), c.view(np.int32), val)


def _operator_chunk(g, skin, h, n, out: _Triplets, *, samples: int, tau: str, alpha: float, albedo,
                    seed: int, index_offset: int, origin, row_offset: int, grid=None, bands=None):
    """Add the entries of N points (rows ``row_offset``...) to ``out`` (:func:`bounce_operator`); with
    ``bands`` also return the points' direct transfer (bands**2 numpy arrays) from the same rays and
    tau (the march, traced; the layers' optical depths, planar): the rays that miss the skin, weighted
    exp(-alpha tau), as :func:`~furprt.method.transfer.transfer_points` computes it."""
    S = int(samples)
    a = alpha_dr(alpha)
    pt, sp, hp, npt, w, o = _sample_rays(g, skin, h, n, S, seed=seed, index_offset=index_offset, origin=origin)
    pis = g.skin_scene().ray_intersect_preliminary(mi.Ray3f(o, w), coherent=False)
    hit = pis.is_valid()
    _, _, snrm = _skin_rows(g, pis.prim_index, pis.prim_uv, hit)
    front = hit & (dr.dot(w, snrm) < 0)               # the skin is seen from above its shading normal only
    prim, uv = dr.select(hit, pis.prim_index, 0), dr.select(hit, pis.prim_uv, 0.0)
    if tau == "planar":
        flat, od_all = _planar_layer_weights(g, sp, hp, npt, w, a)
    else:
        od_all = _traced_weights(g, pt, o, w, dr.select(hit, pis.t, dr.inf), alpha=float(alpha), albedo=albedo,
                                 out=out, offset=row_offset, grid=grid)
    sw = dr.select(front, dr.exp(-a * od_all), 0.0)       # the skin: seen through every crossing before it
    seen = dr.select(~hit, dr.exp(-a * od_all), 0.0)      # the environment (the direct transfer)
    if tau == "planar":                                   # the layers' weights and every ray's values: one kernel
        dr.eval(flat, sw, seen, pt, w, prim, uv)
        _planar_entries(g, flat, (skin, h, n), w, S, out, row_offset)
    _skin_entries(g, sw, pt, prim, uv, out, row_offset)
    if bands is not None:
        from .transfer import _project
        return [np.asarray(m) for m in _project(w, seen, int(bands), S)]
    return None


def bounce_operator(g, skin, h, n, *, samples: int, tau: str, alpha: float, albedo, skin_albedo,
                    seed: int = 0, index_offset: int = 0, origin=None) -> BounceOperator:
    """The bounce pass of N points as a linear operator on the transfer table (module text).

    The bounced term of point p in colour channel c is ``(W_c @ table_c)[p]``, with table_c the
    (K * V, n) transfer of channel c (row = layer * V + vertex): W_c[p, row] sums, over p's S
    directions and the crossings (and skin hit) each meets, the weight Tr (1 - T) a_c (skin:
    Tr a_skin,c) times the crossing's barycentric weight on that row, / S. W does not depend on
    the table, so every pass of :func:`interreflect` reuses it. The entries are gathered as
    (point, row, weight) triplets and kept in coordinate form, duplicates included (a product sums
    them; :func:`summed` makes the compressed matrices for an operator applied many times), the
    entries whose colour is their column's layer's (every one but a fin crossing's) in one matrix
    for the three channels (:class:`BounceOperator`).

    Parameters
    ----------
    g : FurGeometry
    skin, h, n : mi.Point3f, mi.Float, mi.Vector3f
        Skin points, heights, unit base normals (as :func:`~furprt.method.transfer.transfer_points`).
    samples, tau, alpha, seed, index_offset, origin
        As :func:`~furprt.method.transfer.transfer_points` (the same direction sets).
    albedo : array_like
        (K, 3) albedo of each layer (:func:`furprt.model.optics.albedo_table`).
    skin_albedo : array_like
        (3,) the skin's albedo.

    Returns
    -------
    BounceOperator
        Shape (N, K * V); :meth:`BounceOperator.matrices` gives the three channels' matrices.

    Examples
    --------
    >>> W = bounce_operator(g, skin, h, nrm, samples=64, tau="planar", alpha=25.0,
    ...                     albedo=albedo_table(scene), skin_albedo=[0.5] * 3)   # doctest: +SKIP
    """
    out = _triplets(g, albedo, skin_albedo)
    _operator_chunk(g, skin, h, n, out, samples=samples, tau=tau, alpha=alpha, albedo=albedo,
                    seed=seed, index_offset=index_offset, origin=origin, row_offset=0)
    return out.operator((dr.width(h), g.K * g.base.n_vertices), 1.0 / int(samples))


def bounce_operator_np(g, skin, h, n, *, chunk_lanes: int = 1 << 20, progress=None, **kw) -> BounceOperator:
    """numpy wrapper of :func:`bounce_operator`, in chunks of at most ``chunk_lanes`` rays.

    Parameters
    ----------
    g : FurGeometry
    skin, n : array_like
        (N, 3) skin points and unit base normals.
    h : array_like
        (N,) heights.
    chunk_lanes : int
    progress : callable, optional
        Called with the number of points done after each chunk.
    **kw
        ``samples``, ``tau``, ``alpha``, ``albedo``, ``skin_albedo``, ``seed``; ``origin`` (N, 3)
        optionally.

    Returns
    -------
    BounceOperator
        Shape (N, K * V).

    Examples
    --------
    >>> W = bounce_operator_np(g, g.base.V, np.full(V, g.heights[3]), g.base.N, samples=64,
    ...                        tau="planar", alpha=25.0, albedo=alb, skin_albedo=[0.5] * 3)  # doctest: +SKIP
    """
    return _operator_np(g, skin, h, n, chunk_lanes=chunk_lanes, progress=progress, **kw)[0]


def _operator_np(g, skin, h, n, *, chunk_lanes: int = 1 << 20, progress=None, bands=None, **kw) -> tuple:
    """(W, direct transfer (N, bands**2) or None) of :func:`bounce_operator_np`; the direct transfer
    (``bands`` given) from the same rays and tau as W."""
    skin = np.asarray(skin, np.float32); n = np.asarray(n, np.float32)
    h = np.broadcast_to(np.asarray(h, np.float32), (len(skin),))
    origin = kw.pop("origin", None)
    N = len(skin)
    M0 = None if bands is None else np.zeros((N, int(bands) ** 2), np.float32)
    per = max(1, chunk_lanes // int(kw["samples"]))      # points per chunk: at most chunk_lanes rays
    grid = _grid_vertices(g, skin, h, n) if origin is None and kw.get("tau") == "traced" else None
    out = _triplets(g, kw["albedo"], kw.pop("skin_albedo"))      # (the skin's colour: layer 0's columns')
    for s in range(0, N, per):
        e = min(N, s + per)
        og = None if origin is None else mi.Point3f(np.asarray(origin, np.float32)[s:e].T)
        gk = None if grid is None else (mi.UInt32(grid[0][s:e]), mi.UInt32(grid[1][s:e]))
        m = _operator_chunk(g, mi.Point3f(skin[s:e].T), mi.Float(h[s:e]), mi.Vector3f(n[s:e].T), out,
                            index_offset=s, origin=og, row_offset=s, grid=gk, bands=bands, **kw)
        if m is not None:
            M0[s:e] = np.stack(m, 1)
        if progress is not None:
            progress(e - s)
    return out.operator((N, g.K * g.base.n_vertices), 1.0 / int(kw["samples"])), M0


def apply_operator(W: "BounceOperator", table: np.ndarray) -> np.ndarray:
    """The bounced term ``W_c @ table_c`` of every point: (N, 3, n) float32 (:meth:`BounceOperator.apply`).

    Parameters
    ----------
    W : BounceOperator
        :func:`bounce_operator`'s.
    table : np.ndarray
        (K, V, 3, n) RGB transfer of every layer and vertex.

    Returns
    -------
    np.ndarray

    Examples
    --------
    >>> B = apply_operator(W, table)   # doctest: +SKIP
    """
    return W.apply(table)


#: Passes from which :func:`interreflect` sums the operator's duplicates first (:func:`summed`): each entry
#: appears 3-5 times (the same point and row from several directions), so a product of the coordinate form
#: costs 3-5x one of the summed matrices, while their sort costs about 7 (plane-121) to 13 (sphere,
#: bunny-1000) coordinate-form products (measured at 128 samples).
SUM_FROM_PASSES = 8


def summed(W: "BounceOperator") -> "BounceOperator":
    """The operator with its duplicate entries summed (compressed rows, ``tocsr``): the form for an
    operator applied many times (its products 3-5x cheaper, its memory 3-5x smaller), at the cost
    of one sort of the entries (:meth:`BounceOperator.summed`).

    Parameters
    ----------
    W : BounceOperator
        :func:`bounce_operator`'s.

    Returns
    -------
    BounceOperator

    Examples
    --------
    >>> from scipy.sparse import coo_matrix
    >>> w = coo_matrix(([1.0, 2.0], ([0, 0], [1, 1])), shape=(1, 2))
    >>> summed(BounceOperator((1, 2), 1, np.ones((2, 3)), w, None)).base.toarray().tolist()
    [[0.0, 3.0]]
    """
    return W.summed()


def interreflect(g, M0, layers, bounces: int, *, progress=None, bands=None, **kw) -> np.ndarray:
    """The transfer after ``bounces`` passes at every base vertex of the 1-based ``layers``.

    Each pass reads the previous pass's transfer of all K layers (linear between the computed
    layers, as :meth:`~furprt.method.precompute.TransferData.layers` of an uncompressed
    transfer) and adds its bounced term to the direct transfer M0.

    Parameters
    ----------
    g : FurGeometry
    M0 : np.ndarray or None
        (L, V, n) direct transfer of ``layers``; None (``bands`` given): computed from the bounce
        operator's own rays and tau (the same directions and crossings as
        :func:`~furprt.method.transfer.transfer_points`'), which saves the direct pass (its march,
        traced; its layer loop, planar).
    bands : int, optional
        SH bands of the direct transfer when ``M0`` is None.
    layers : tuple of int
        The 1-based computed layers, increasing.
    bounces : int
        Passes (>= 1).
    progress : callable, optional
        Called with points done.
    **kw
        As :func:`bounce_operator` (``samples``, ``tau``, ``alpha``, ``albedo``, ``skin_albedo``, ``seed``).

    Returns
    -------
    np.ndarray
        (L, V, 3, n) float32 RGB transfer.

    Examples
    --------
    >>> T = interreflect(g, M0, (1, 6, 16), 2, samples=64, tau="planar", alpha=25.0, albedo=alb,
    ...                  skin_albedo=[0.5] * 3)   # doctest: +SKIP
    """
    L, V = len(layers), g.base.n_vertices
    # linear between the computed layers, the nearest beyond them (compress.interpolate_layers) as a (K, L) matrix
    A = np.stack([np.interp(np.arange(1, g.K + 1), check_layers(layers, g.K), e) for e in np.eye(L)], 1)
    skin = np.tile(g.base.V, (L, 1))
    nrm = np.tile(g.base.N, (L, 1))
    h = np.repeat(take_layers(g.heights, layers, g.K), V)
    W, M1 = _operator_np(g, skin, h, nrm, progress=progress, bands=bands if M0 is None else None, **kw)  # once
    M0 = M1.reshape(L, V, -1) if M0 is None else M0
    W = summed(W) if int(bounces) >= SUM_FROM_PASSES else W
    nc = M0.shape[2]
    T = np.repeat(M0[:, :, None, :], 3, axis=2)
    for _ in range(int(bounces)):
        full = np.einsum("kl,lx->kx", A, T.reshape(L, -1)).reshape(g.K, V, 3, nc)   # (not A @ T: numpy's
        # matmul of float64 by float32 takes a slow loop, and BLAS threads on a (K, L) matrix cost more than the work)
        T = M0[:, :, None, :] + apply_operator(W, full).reshape(L, V, 3, nc)
    return T.astype(np.float32)


def record_parts(view, *, bands: int, samples: int, tau: str, alpha: float, albedo, skin_albedo, seed: int = 0):
    """(direct transfer (R, bands**2), bounce operator) at every record of a view, computed at the
    record's point: the interreflected transfer there is ``M0 + apply_operator(W, table)`` for any
    table (:func:`record_transfer_rgb`); W is computed once for every pass count.

    Parameters
    ----------
    view : furprt.method.relight.View
    bands, samples, tau, alpha, seed
        The transfer's settings.
    albedo, skin_albedo
        As :func:`bounce_operator`.

    Returns
    -------
    (np.ndarray, BounceOperator)
        The direct transfer and the operator, its duplicates summed (:func:`summed`: the caller keeps it
        and applies it at every relight).

    Examples
    --------
    >>> M0, W = record_parts(view, bands=3, samples=64, tau="planar", alpha=25.0, albedo=alb,
    ...                      skin_albedo=[0.5] * 3)   # doctest: +SKIP
    """
    from .transfer import transfer_points
    g, r = view.g, view.records
    skin, nrm, pt = (x.astype(np.float32) for x in (r.skin, r.normal, r.point))
    hgt = r.height.astype(np.float32)
    M = transfer_points(g, mi.Point3f(skin.T), mi.Float(hgt), mi.Vector3f(nrm.T), bands=bands, samples=samples,
                        tau=tau, alpha=alpha, seed=seed, origin=mi.Point3f(pt.T))
    M0 = np.stack([np.asarray(m) for m in M], 1)
    W = bounce_operator_np(g, skin, hgt, nrm, samples=samples, tau=tau, alpha=alpha, albedo=albedo,
                           skin_albedo=skin_albedo, seed=seed, origin=pt)
    return M0, summed(W)                 # (kept by the caller and applied at every relight)


def record_transfer_rgb(view, table, *, bands: int, samples: int, tau: str, alpha: float, albedo, skin_albedo,
                        seed: int = 0) -> np.ndarray:
    """The interreflected transfer at every record of a view, computed at the record's point
    (the approximation-off counterpart of vertex interpolation): its direct transfer
    (:func:`~furprt.method.transfer.transfer_points`) plus one bounced term read from ``table``.

    Parameters
    ----------
    view : furprt.method.relight.View
    table : np.ndarray
        (K, V, 3, n) RGB transfer of every layer and vertex after N - 1 passes (the bounced
        term of the record's point reads it).
    bands, samples, tau, alpha, seed
        The transfer's settings.
    albedo, skin_albedo
        As :func:`bounce_operator`.

    Returns
    -------
    np.ndarray
        (R, 3, bands**2) float32 (``View.bake``'s RGB ``record_transfer``).

    Examples
    --------
    >>> rt = record_transfer_rgb(view, td.layers(), bands=3, samples=64, tau="planar", alpha=25.0,
    ...                          albedo=alb, skin_albedo=[0.5] * 3)   # doctest: +SKIP
    """
    M0, W = record_parts(view, bands=bands, samples=samples, tau=tau, alpha=alpha, albedo=albedo,
                         skin_albedo=skin_albedo, seed=seed)
    return (M0[:, None, :] + apply_operator(W, table[..., :bands * bands])).astype(np.float32)
