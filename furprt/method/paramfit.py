"""The transfer as a low-order fit over (alpha, fur length): relight at any alpha and length in a
box without recompute (issue 21 item 3; the paper names a change of fur length as a limitation).

The transfer is computed at ``nodes x nodes`` Chebyshev-Lobatto nodes of the box
[alpha_lo, alpha_hi] x [length_lo, length_hi] (the box's corners and edges included, so that no
point inside it is an extrapolation), and every stored number (the layer polynomial's Legendre
coefficients, or the computed layers) is fitted by least squares by a tensor Legendre
polynomial of order ``order`` in each of the normalised parameters t = 2 (x - lo) / (hi - lo) - 1,
the way :func:`furprt.method.compress.fit_layers` fits the layers: one QR solve shared by every
vertex and coefficient, its condition number reported. The layer fit and the box fit are both
linear least squares over separate axes, so fitting the layer coefficients over the box equals
fitting the layers over the box and then over the layers.

Only alpha and the length change: the transfer depends on the length through the shell heights
(layer k at k H / K, spacing d = H / K), the hair pattern (hairs end at [1 - jitter, 1] H and
taper with h / H) and, for traced tau, the shell mesh. At a new length the relight needs the
view of the new shells (:class:`furprt.method.estimate.ViewSet` of the scene with that
``fur.length``), not a new transfer.

Planar tau and the product alpha H: a crossing of layer j adds rho(q_j, h_j) d / |cos| with
d = H / K and h_j = j d, so at a fixed relative height the optical depth scales with H, and
exp(-alpha tau) depends on alpha H alone **when rho does not depend on the lateral crossing
point q_j** (the 'uniform' pattern) and the skin's visibility from the point does not depend on
its height (a plane or a convex mesh; a concave mesh such as the bunny shadows a lower point more). For the 'hairs' pattern the crossing point
q_j = s + (h_j - h) w_t / (w . n) moves by a distance proportional to H across a hair lattice of
fixed cell size, so the hairs a ray meets change with H: the invariance holds only in the mean
over the pattern, not per vertex (measured in ``studies/length_alpha.py``;
``tests/test_length_alpha.py`` checks both cases). The fit is therefore kept two-dimensional.

File: a transfer file (:mod:`furprt.method.precompute`) whose ``meta`` has ``fit_box`` (the box,
the nodes, the order, the condition number, the residual at the nodes) and whose array
``box_coeffs`` is float32 ((order + 1)^2, A, V, bands^2) with A = poly_order + 1 (or the computed
layers' count when uncompressed). ``meta['depends']`` records ``fur.alpha`` and ``fur.length`` as
their ranges [lo, hi]: the transfer is current for any value inside (:func:`in_box`).
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre

from ..errors import InputError, ParameterError
from .precompute import in_box, load_transfer, read_transfer_file

__all__ = ["BOX_KEYS", "BoxTransfer", "parse_fit_box", "box_nodes", "check_box_fit", "precompute_box", "in_box", "load_any",
           "is_box"]

#: The scene keys a fit box spans, by their name in ``--fit-box``.
BOX_KEYS = {"alpha": "fur.alpha", "length": "fur.length"}


def parse_fit_box(text) -> dict:
    """``"alpha=10:40,length=0.05:0.15"`` (or a dict of pairs) -> ``{"fur.alpha": (10.0, 40.0), ...}``.

    Parameters
    ----------
    text : str or dict
        Both ``alpha`` and ``length``, each ``LO:HI`` with LO < HI (alpha >= 0, length > 0).

    Returns
    -------
    dict of scene key -> (lo, hi).

    Raises
    ------
    ParameterError
        An unknown or missing name, a value that is not a number, an empty box (LO >= HI) or a
        range outside the key's schema range.

    Examples
    --------
    >>> parse_fit_box("alpha=10:40,length=0.05:0.15")
    {'fur.alpha': (10.0, 40.0), 'fur.length': (0.05, 0.15)}
    >>> parse_fit_box("alpha=40:10,length=0.05:0.15")
    Traceback (most recent call last):
    ...
    furprt.errors.ParameterError: fit box alpha = 40:10: empty range (expected LO < HI)
    """
    items = text.items() if isinstance(text, dict) else [p.split("=", 1) if "=" in p else (p, None)
                                                           for p in str(text).replace(" ", "").split(",") if p]
    out = {}
    for name, rng in items:
        if name not in BOX_KEYS:
            raise ParameterError(f"fit box {name!r}: expected the names {', '.join(BOX_KEYS)} "
                                 f"(e.g. alpha=10:40,length=0.05:0.15)")
        out[BOX_KEYS[name]] = _range(name, rng)
    missing = [n for n, k in BOX_KEYS.items() if k not in out]
    if missing:
        raise ParameterError(f"fit box {text!r}: no range for {', '.join(missing)} (expected alpha=LO:HI,length=LO:HI)")
    return out


def _range(name: str, rng) -> tuple[float, float]:
    """(lo, hi) of one ``LO:HI`` range (text or a pair), checked against the scene schema's range."""
    from ..model.spec import coerce_value
    try:
        lo, hi = (float(x) for x in (rng.split(":") if isinstance(rng, str) else rng))
    except (TypeError, ValueError, AttributeError):
        raise ParameterError(f"fit box {name} = {rng!r}: expected LO:HI, two numbers") from None
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo >= hi:
        raise ParameterError(f"fit box {name} = {lo:g}:{hi:g}: empty range (expected LO < HI)")
    for v in (lo, hi):
        coerce_value("fur", name, v, source=f"fit box {name}")        # the schema's range (SpecError, exit 2)
    return lo, hi


def box_nodes(lo: float, hi: float, n: int) -> np.ndarray:
    """``n`` Chebyshev-Lobatto nodes of [lo, hi], ascending (lo and hi included; n = 1: the middle).

    Parameters
    ----------
    lo, hi : float
        The range.
    n : int
        The number of nodes (at least 1).

    Returns
    -------
    numpy.ndarray, shape (n,)
        The nodes, ascending.

    Examples
    --------
    >>> box_nodes(10.0, 40.0, 3).tolist()
    [10.0, 25.0, 40.0]
    """
    if n == 1:
        return np.array([(lo + hi) / 2])
    x = -np.cos(np.pi * np.arange(n) / (n - 1))
    x[np.abs(x) < 1e-15] = 0.0
    return lo + (x + 1) * (hi - lo) / 2


def check_box_fit(order: int, nodes: int) -> None:
    """Refuse a fit the nodes cannot determine: order p in each parameter needs p + 1 nodes per axis.

    Parameters
    ----------
    order : int
        The polynomial order in each parameter.
    nodes : int
        The nodes per parameter.

    Raises
    ------
    ParameterError
        ``order`` < 0, ``nodes`` < 2, or ``nodes`` < ``order`` + 1.

    Examples
    --------
    >>> check_box_fit(2, 3)
    >>> check_box_fit(3, 3)
    Traceback (most recent call last):
    ...
    furprt.errors.ParameterError: fit order 3 needs at least 4 nodes per parameter, got 3; lower --fit-order or raise --fit-nodes
    """
    if int(order) < 0:
        raise ParameterError(f"fit order {order}: expected >= 0")
    if int(nodes) < 2:
        raise ParameterError(f"fit nodes {nodes}: expected >= 2 per parameter")
    if int(nodes) < int(order) + 1:
        raise ParameterError(f"fit order {order} needs at least {int(order) + 1} nodes per parameter, got {nodes}; "
                             "lower --fit-order or raise --fit-nodes")


def _t(x, lo, hi):
    return 2.0 * (np.asarray(x, np.float64) - lo) / (hi - lo) - 1.0


def _design(box: dict, a, ln, order: int) -> np.ndarray:
    """(N, (order + 1)^2) tensor Legendre basis at the points (a[i], ln[i]) of ``box``."""
    (alo, ahi), (llo, lhi) = box["fur.alpha"], box["fur.length"]
    return legendre.legvander2d(_t(a, alo, ahi), _t(ln, llo, lhi), [order, order])


def is_box(td) -> bool:
    """Whether ``td`` (a loaded transfer) is a :class:`BoxTransfer`.

    Parameters
    ----------
    td : TransferData or BoxTransfer
        What :func:`furprt.method.precompute.load_transfer` returned.

    Returns
    -------
    bool
    """
    return isinstance(td, BoxTransfer)


@dataclass
class BoxTransfer:
    """A transfer fitted over a box of (alpha, fur length); :meth:`at` gives the transfer at a point.

    Attributes
    ----------
    meta : dict
        A transfer's meta (:mod:`furprt.method.precompute`) with ``fit_box``: ``ranges``
        ({key: [lo, hi]}), ``order``, ``nodes`` (per axis), ``points`` ([[alpha, length], ...]),
        ``condition``, ``residual_rms`` and ``relative_residual``; ``alpha`` and ``length`` are ranges.
    coeffs : np.ndarray
        float32 ((order + 1)^2, A, V, bands^2).

    Examples
    --------
    >>> bt = precompute_box(load_scene("plane-121"), "alpha=12.5:50,length=0.06:0.18")  # doctest: +SKIP
    >>> bt.at(30.0, 0.1).layers().shape == (16, 121, 9)   # doctest: +SKIP
    True
    """
    meta: dict
    coeffs: np.ndarray

    @property
    def K(self) -> int:
        """Number of layers."""
        return int(self.meta["K"])

    @property
    def bands(self) -> int:
        """SH bands of the transfer."""
        return int(self.meta["sh_bands"])

    @property
    def nbytes(self) -> int:
        """Bytes of the stored coefficients."""
        return int(self.coeffs.nbytes)

    def ranges(self) -> dict:
        """The box's ranges.

        Returns
        -------
        dict
            {scene key: (lo, hi)}.
        """
        return {k: tuple(v) for k, v in self.meta["fit_box"]["ranges"].items()}

    def check_inside(self, alpha: float, length: float, source: str = "transfer") -> None:
        """Refuse a point outside the box (a ParameterError naming the value and the range, exit 2).

        Parameters
        ----------
        alpha, length : float
            The point.
        source : str
            What the message names (the transfer file).

        Raises
        ------
        ParameterError
            A value outside its fitted range (or not a number).
        """
        for key, v in (("fur.alpha", alpha), ("fur.length", length)):
            lo, hi = self.ranges()[key]
            if not (isinstance(v, (int, float)) and lo <= float(v) <= hi):
                raise ParameterError(f"{source}: {key} = {v!r} is outside the fitted range [{lo:g}, {hi:g}] of the "
                                     f"transfer (fitted over a box; precompute it with a --fit-box that contains "
                                     f"{v!r}, or choose a value inside)")

    def at(self, alpha: float, length: float, *, source: str = "transfer"):
        """The transfer at ``alpha`` and ``length`` (inside the box), without recompute.

        Parameters
        ----------
        alpha, length : float
            A point of the box.
        source : str
            The file, named in an error.

        Returns
        -------
        TransferData
            The stored polynomial (or computed layers) evaluated at the point; its meta is the
            box's with ``alpha``, ``length`` and ``heights`` of the point and ``fit_box_at``.

        Raises
        ------
        ParameterError
            A point outside the box.

        Examples
        --------
        >>> td = bt.at(30.0, 0.1)                         # doctest: +SKIP
        """
        from .compress import PolyFit, is_polynomial, subset_layers
        from .precompute import TransferData
        self.check_inside(alpha, length, source)
        order = int(self.meta["fit_box"]["order"])
        B = _design(self.ranges(), [float(alpha)], [float(length)], order)[0]
        arr = np.einsum("p,pavn->avn", B, self.coeffs.astype(np.float64)).astype(np.float32)
        K = self.K
        meta = dict(self.meta, alpha=float(alpha), length=float(length),
                    heights=(np.arange(K) * float(length) / K).tolist(),
                    fit_box_at={"fur.alpha": float(alpha), "fur.length": float(length)})
        if is_polynomial(meta["poly_order"]):
            fit = PolyFit(int(meta["poly_order"]), K, subset_layers(meta["subset"], K), arr,
                          meta.get("condition", float("nan")), meta.get("residual_rms", float("nan")))
            return TransferData(meta, None, fit)
        return TransferData(meta, arr, None)

    def layers(self):
        """Refused: a box transfer has no layers until evaluated at a point (:meth:`at`)."""
        raise ParameterError("transfer fitted over a box of alpha and length: evaluate it at a point first "
                             "(BoxTransfer.at(alpha, length); `furprt render --alpha A --length L`)")

    def save(self, path):
        """Write the transfer file (``meta`` and ``box_coeffs``, atomically).

        Parameters
        ----------
        path : str or pathlib.Path
            The ``.npz`` file.

        Returns
        -------
        pathlib.Path
            The path written.

        Examples
        --------
        >>> bt.save(tmp_path / "box.npz")                  # doctest: +SKIP
        """
        from ..io import atomic_write_npz
        meta = dict(self.meta, bytes=self.nbytes)
        return atomic_write_npz(path, meta=np.array(json.dumps(meta, sort_keys=True, default=str)),
                                box_coeffs=self.coeffs.astype(np.float32))


def load_box(path, meta: dict, d) -> BoxTransfer:
    """The :class:`BoxTransfer` of a transfer file whose meta has ``fit_box`` (checked shapes).

    Parameters
    ----------
    path : str or pathlib.Path
        The file (named in errors).
    meta : dict
        Its meta.
    d : mapping
        Its arrays (``box_coeffs``).

    Returns
    -------
    BoxTransfer

    Raises
    ------
    InputError
        A missing or malformed ``fit_box`` or ``box_coeffs``.
    """
    try:
        fb = meta["fit_box"]
        C = np.asarray(d["box_coeffs"])
        order = int(fb["order"])
        for k in BOX_KEYS.values():
            lo, hi = (float(x) for x in fb["ranges"][k])
            if not lo < hi:
                raise ValueError(f"range {k} [{lo}, {hi}]")
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(f"{path}: box-fitted transfer lacks or mangles {e} (expected meta fit_box with ranges, "
                         "order, and the array box_coeffs)") from None
    if C.ndim != 4 or C.shape[0] != (order + 1) ** 2 or C.shape[2] != int(meta["n_vertices"]):
        raise InputError(f"{path}: box_coeffs of shape {list(C.shape)}, expected (({order} + 1)^2, A, "
                         f"{meta['n_vertices']}, bands^2)")
    return BoxTransfer(meta, C)


def _node_array(td) -> np.ndarray:
    """What a node's transfer stores: the layer polynomial's coefficients, or the computed layers."""
    return td.fit.coeffs if td.fit is not None else td.transfer


def precompute_box(scene, box, *, order: int = 2, nodes: int = 3, progress: bool = False, **kw) -> BoxTransfer:
    """The transfer of ``scene`` at ``nodes`` x ``nodes`` points of ``box``, fitted over the box.

    Parameters
    ----------
    scene : Scene
    box : str or dict
        ``"alpha=LO:HI,length=LO:HI"`` (:func:`parse_fit_box`).
    order : int
        Legendre order in each of alpha and length (``nodes`` >= ``order`` + 1).
    nodes : int
        Chebyshev-Lobatto nodes per parameter (:func:`box_nodes`).
    progress : bool
        A progress bar over the nodes.
    **kw
        ``subset``, ``poly_order``, ``bands``, ``samples``, ``tau``, ``seed`` of
        :func:`furprt.method.precompute.precompute` (``compress`` is refused).

    Returns
    -------
    BoxTransfer

    Raises
    ------
    ParameterError
        A bad box, an order the nodes cannot determine, or ``compress``.

    Examples
    --------
    >>> bt = precompute_box(load_scene("plane-121"), "alpha=12.5:50,length=0.06:0.18", samples=64)  # doctest: +SKIP
    """
    from ..model.geometry import build_geometry
    from .precompute import precompute
    rng = parse_fit_box(box)
    check_box_fit(order, nodes)
    if kw.get("compress") is not None:
        raise ParameterError(f"compress = {kw['compress']!r} and a fit box: give one of them (the box fit stores "
                             "the layer polynomial's coefficients, --poly-order)")
    kw.pop("compress", None)
    a_n, l_n = box_nodes(*rng["fur.alpha"], nodes), box_nodes(*rng["fur.length"], nodes)
    pts = [(float(a), float(ln)) for ln in l_n for a in a_n]
    t0 = time.perf_counter()
    arrs, tds = [], []
    bar = _bar(len(pts), f"fit box {scene.name}", progress)
    for ln in l_n:
        s_l = scene.with_overrides({"fur.length": float(ln)})
        g = build_geometry(s_l)                         # the shells at this length, shared by its alphas
        for a in a_n:
            tds.append(precompute(s_l, alpha=float(a), geometry=g, **kw))
            arrs.append(_node_array(tds[-1]))
            bar.update(1) if bar else None
    bar.close() if bar else None
    fit = _fit(rng, pts, np.stack(arrs), order)
    center = scene.with_overrides({k: (lo + hi) / 2 for k, (lo, hi) in rng.items()})
    return BoxTransfer(_box_meta(tds[len(tds) // 2], center, rng, pts, nodes, order, fit,
                                 time.perf_counter() - t0), fit.pop("coeffs"))


def _bar(n, desc, progress):
    if not progress:
        return None
    from tqdm.auto import tqdm
    return tqdm(total=n, desc=desc, unit="node", leave=False)


def _fit(rng: dict, pts, Y: np.ndarray, order: int) -> dict:
    """Least-squares tensor Legendre fit of ``Y`` (N points, ...) over the box: coefficients,
    condition number of the design, RMS and relative RMS residual at the nodes."""
    t1 = time.perf_counter()
    A = _design(rng, [p[0] for p in pts], [p[1] for p in pts], order)
    N = len(pts)
    Yf = Y.reshape(N, -1).astype(np.float64)
    Q, R = np.linalg.qr(A)
    C = np.linalg.solve(R, Q.T @ Yf)
    resid = A @ C - Yf
    rms = float(np.sqrt(np.mean(resid ** 2)))
    return {"coeffs": C.reshape((A.shape[1],) + Y.shape[1:]).astype(np.float32), "condition": float(np.linalg.cond(A)),
            "residual_rms": rms, "relative_residual": rms / max(float(np.sqrt(np.mean(Yf ** 2))), 1e-30),
            "fit_time_s": round(time.perf_counter() - t1, 4)}


def _box_meta(td, center, rng, pts, nodes, order, fit, elapsed) -> dict:
    """The box transfer's meta: a node's (settings, layers, vertices) with the box, the ranges in
    ``alpha``, ``length`` and ``depends``, and the timings."""
    from .precompute import transfer_depends
    dep = transfer_depends(center)
    dep.update({k: [lo, hi] for k, (lo, hi) in rng.items()})
    meta = dict(td.meta, alpha=list(rng["fur.alpha"]), length=list(rng["fur.length"]), depends=dep,
                scene_hash=center.hash(("mesh", "fur")),
                rays=int(td.meta["rays"]) * len(pts), precompute_time_s=round(elapsed, 4))
    meta["fit_box"] = {"ranges": {k: list(v) for k, v in rng.items()}, "order": int(order), "nodes": int(nodes),
                       "points": [list(p) for p in pts], "node_kind": "Chebyshev-Lobatto (box edges included)",
                       "basis": "tensor Legendre in t = 2 (x - lo) / (hi - lo) - 1",
                       **{k: v for k, v in fit.items() if k != "coeffs"}}
    return meta


def load_any(path):
    """Read any transfer file: a :class:`BoxTransfer` for one fitted over a box (``precompute
    --fit-box``), else what :func:`furprt.method.precompute.load_transfer` reads.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.npz`` transfer file.

    Returns
    -------
    BoxTransfer or TransferData

    Raises
    ------
    InputError
        A damaged file, invalid metadata, another format version, or missing arrays.

    Examples
    --------
    >>> td = load_any("plane-box.npz")                 # doctest: +SKIP
    >>> td.at(30.0, 0.1) if is_box(td) else td          # doctest: +SKIP
    """
    meta, d = read_transfer_file(path)
    return load_box(path, meta, d) if "fit_box" in meta else load_transfer(path)
