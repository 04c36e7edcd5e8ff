"""Polynomial compression of the per-layer transfer (the paper's section 3.2).

For every vertex and SH coefficient, the transfer over the layers is fitted by a least-squares
polynomial of order p in the normalised layer position t = 2 k / (K - 1) - 1 in [-1, 1]
(k = 0 the skin, k = K - 1 the top shell), using only the layers of a subset. The basis is
Legendre (well conditioned on [-1, 1]); the fit is one QR solve shared by all vertices and
coefficients, and its condition number is reported. Only the polynomial coefficients are
stored; the transfer of any layer is reconstructed by evaluating the polynomial.
"""
from __future__ import annotations

import operator
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre

from ..errors import ParameterError

__all__ = ["PolyFit", "fit_layers", "layer_t", "subset_layers", "check_layers", "take_layers", "NO_POLYNOMIAL",
           "is_polynomial", "check_fit", "interpolate_layers", "interpolate_at"]

#: The polynomial order that means "no polynomial": the computed layers are kept and linearly
#: interpolated between them (:func:`interpolate_layers`). The only place this ``-1`` is written;
#: code asks :func:`is_polynomial`.
NO_POLYNOMIAL = -1


def is_polynomial(order) -> bool:
    """Whether ``order`` fits a layer polynomial (else: the computed layers, interpolated).

    Parameters
    ----------
    order : a polynomial order; :data:`NO_POLYNOMIAL` (or None) means none.

    Returns
    -------
    bool

    Examples
    --------
    >>> is_polynomial(3), is_polynomial(0), is_polynomial(NO_POLYNOMIAL), is_polynomial(None)
    (True, True, False, False)
    """
    return order is not None and int(order) >= 0


def check_fit(order, n_layers: int, subset=None) -> None:
    """Refuse a subset that cannot determine the polynomial: order p needs p + 1 layers.

    Parameters
    ----------
    order : polynomial order (:data:`NO_POLYNOMIAL` passes).
    n_layers : number of distinct layers in the subset.
    subset : how to name the subset in the message (text or a list of 1-based layers).

    Raises
    ------
    ParameterError
        Fewer than ``order + 1`` layers.

    Examples
    --------
    >>> check_fit(3, 6)
    >>> check_fit(3, 2, "1,16")
    Traceback (most recent call last):
    ...
    furprt.errors.ParameterError: poly_order = 3 needs at least 4 layers in the subset, got 2 (1,16); lower the order or add layers
    """
    if is_polynomial(order) and n_layers < int(order) + 1:
        what = f" ({subset})" if subset is not None else ""
        raise ParameterError(f"poly_order = {order} needs at least {int(order) + 1} layers in the subset, "
                             f"got {n_layers}{what}; lower the order or add layers")


def _index(layers, K: int | None = None) -> np.ndarray:
    """The 0-based array indices of the 1-based ``layers``, validated: the one place in the package where
    the layers' numbers (1 the skin, K the top shell) become numpy indices. ParameterError names a
    layer outside 1..K, a repeated or unsorted layer, or a value that is not a whole number."""
    arr = np.asarray(layers)
    if arr.ndim != 1 or arr.size == 0 or not (np.issubdtype(arr.dtype, np.integer) or arr.dtype == object):
        raise ParameterError(f"layers {layers!r}: expected a non-empty sequence of 1-based layer numbers")
    try:
        arr = np.array([operator.index(x) for x in arr.tolist()], np.int64)
    except TypeError:
        raise ParameterError(f"layers {layers!r}: expected whole 1-based layer numbers") from None
    top = K if K is not None else np.iinfo(np.int64).max
    bad = arr[(arr < 1) | (arr > top)]
    if bad.size:
        want = f"1..{K}" if K is not None else ">= 1"
        raise ParameterError(f"layer {int(bad[0])} of layers {tuple(arr.tolist())}: expected {want} "
                             "(layers are numbered from 1, the skin)")
    if np.any(np.diff(arr) <= 0):
        raise ParameterError(f"layers {tuple(arr.tolist())}: expected increasing, distinct layer numbers")
    return arr - 1


def _position_t(pos, K: int) -> np.ndarray:
    """Normalised position in [-1, 1] of continuous 0-based layer positions (0 the skin, K - 1 the top)."""
    return 2.0 * np.asarray(pos, np.float64) / max(K - 1, 1) - 1.0


def layer_t(layers, K: int) -> np.ndarray:
    """Normalised position t = 2 (k - 1) / (K - 1) - 1 in [-1, 1] of the 1-based ``layers`` k.

    Parameters
    ----------
    layers : 1-based layer numbers (1 the skin, K the top shell), increasing.
    K : number of layers.

    Returns
    -------
    float64 array of t, one per layer.

    Raises
    ------
    ParameterError
        ``layers`` refused by :func:`check_layers`.

    Examples
    --------
    >>> layer_t((1, 3, 5), 5).tolist()
    [-1.0, 0.0, 1.0]
    """
    return _position_t(_index(layers, K), K)


def check_layers(layers, K: int | None = None) -> tuple[int, ...]:
    """The 1-based ``layers`` as the package holds them (a tuple of int), validated.

    Parameters
    ----------
    layers : 1-based layer numbers (1 the skin, K the top shell).
    K : number of layers (None: only ``>= 1`` is checked).

    Returns
    -------
    tuple of int.

    Raises
    ------
    ParameterError
        A layer outside 1..K (the value named), layers not increasing and distinct, or not whole numbers.

    Examples
    --------
    >>> check_layers([1, 4, 16], 16)
    (1, 4, 16)
    >>> check_layers((0, 3), 16)
    Traceback (most recent call last):
    ...
    furprt.errors.ParameterError: layer 0 of layers (0, 3): expected 1..16 (layers are numbered from 1, the skin)
    """
    return tuple(int(k) + 1 for k in _index(layers, K))


def take_layers(a, layers, K: int | None = None) -> np.ndarray:
    """The rows of ``a`` (indexed by layer on its first axis) at the 1-based ``layers``.

    Parameters
    ----------
    a : array whose first axis is the layer (row 0 the skin, layer 1).
    layers : 1-based layer numbers, increasing.
    K : number of layers (default: ``len(a)``).

    Returns
    -------
    np.ndarray of ``len(layers)`` rows.

    Raises
    ------
    ParameterError
        A layer past the array's K rows (or below 1), or layers out of order: :func:`check_layers`.

    Examples
    --------
    >>> take_layers(np.array([0.0, 0.1, 0.2, 0.3]), (1, 4)).tolist()
    [0.0, 0.3]
    """
    a = np.asarray(a)
    return a[_index(layers, len(a) if K is None else K)]


def subset_layers(subset, K: int) -> tuple[int, ...]:
    """A layer subset as the package holds it: the sorted tuple of its 1-based layers (all K for
    None / ``"all"``), parsed and validated by the scene schema's parser
    (:func:`furprt.model.spec.parse_subset`).

    Parameters
    ----------
    subset : text (``"1,4,16"``, ``"all"``), a sequence of 1-based layers, or None.
    K : number of layers.

    Returns
    -------
    tuple of int.

    Raises
    ------
    SpecError
        A layer outside 1..K, a repeated layer or unreadable text (the value named).

    Examples
    --------
    >>> subset_layers("16,1,4", 16), subset_layers("all", 3)
    ((1, 4, 16), (1, 2, 3))
    """
    from ..model.spec import parse_subset as _parse
    sub = _parse(subset, K, where="subset")
    return tuple(range(1, K + 1)) if sub is None else tuple(int(x) for x in sub)


@dataclass
class PolyFit:
    """A layer polynomial per vertex and SH coefficient (the paper's section 3.2), in the Legendre
    basis of the normalised layer position (:func:`layer_t`).

    Parameters
    ----------
    order : polynomial order p.
    K : number of layers.
    layers : the 1-based layers the fit used (a tuple, increasing).
    coeffs : float32 (p + 1, V, n) Legendre coefficients.
    condition : 2-norm condition number of the design matrix.
    residual_rms : RMS misfit at the fitted layers.

    Examples
    --------
    >>> M = np.array([0.0, 1.0, 4.0], np.float32).reshape(3, 1, 1)     # t^2 shape over 3 layers
    >>> fit = fit_layers(M, (1, 2, 3), 3, 2)
    >>> np.round(fit.evaluate()[:, 0, 0], 5).tolist(), round(fit.residual_rms, 6), fit.layers
    ([0.0, 1.0, 4.0], 0.0, (1, 2, 3))
    """
    order: int
    K: int
    layers: tuple              # 1-based layers used in the fit
    coeffs: np.ndarray         # (order+1, V, n) Legendre coefficients
    condition: float           # 2-norm condition number of the design matrix
    residual_rms: float        # RMS misfit at the fitted layers

    def evaluate(self, layers=None) -> np.ndarray:
        """Transfer (L, V, n) at the 1-based ``layers`` (default: all K).

        Parameters
        ----------
        layers : 1-based layer numbers, increasing; None for 1..K.

        Returns
        -------
        float32 (L, V, n).

        Examples
        --------
        >>> fit = fit_layers(np.array([0.0, 2.0], np.float32).reshape(2, 1, 1), (1, 3), 3, 1)
        >>> np.round(fit.evaluate((2,))[:, 0, 0], 5).tolist()
        [1.0]
        """
        t = _position_t(np.arange(self.K), self.K) if layers is None else layer_t(layers, self.K)
        B = legendre.legvander(t, self.order)                                 # (L, p+1)
        return np.einsum("lp,pvn->lvn", B, self.coeffs).astype(np.float32)

    def evaluate_at(self, u) -> np.ndarray:
        """Transfer (N, n) of point i at its own continuous layer position ``u[i]`` (height / layer
        spacing: 0 at the skin, layer 1; K - 1 at the top shell). The fit's V points are the N
        points: a per-point fit, :func:`furprt.method.estimate.record_transfer`.

        Parameters
        ----------
        u : (N,) continuous 0-based layer positions.

        Returns
        -------
        float32 (N, n).

        Examples
        --------
        >>> fit = fit_layers(np.array([[0.0, 0.0], [2.0, 4.0]], np.float32).reshape(2, 2, 1), (1, 3), 3, 1)
        >>> np.round(fit.evaluate_at(np.array([1.0, 0.5]))[:, 0], 5).tolist()
        [1.0, 1.0]
        """
        B = legendre.legvander(_position_t(u, self.K), self.order)            # (N, p+1)
        return np.einsum("np,pnc->nc", B, self.coeffs.astype(np.float64)).astype(np.float32)


def interpolate_layers(T: np.ndarray, layers, K: int) -> np.ndarray:
    """The transfer of all K layers, linear between the computed ``layers``.

    Parameters
    ----------
    T : (len(layers), ...) transfer at the computed layers (any trailing shape: (V, n), (V, 3, n), ...).
    layers : the 1-based computed layers of ``T``, increasing.
    K : number of layers.

    Returns
    -------
    float32 (K, ...); below the first and above the last computed layer, the nearest one. The one
    linear layer interpolation of the package (the codecs' decode uses it too).

    Raises
    ------
    ParameterError
        A layer outside 1..K, or layers not increasing.

    Examples
    --------
    >>> T = np.array([0.0, 3.0], np.float32).reshape(2, 1, 1)
    >>> interpolate_layers(T, (1, 4), 4)[:, 0, 0].tolist()
    [0.0, 1.0, 2.0, 3.0]
    """
    T = np.asarray(T)
    sub = np.asarray(_index(layers, K), np.float64)
    if len(sub) == K:
        return T.astype(np.float32)
    if len(sub) == 1:
        return np.repeat(T[:1].astype(np.float32), K, axis=0)
    k = np.arange(K, dtype=np.float64)                 # 0-based rows, as ``sub``
    j = np.clip(np.searchsorted(sub, k, side="right") - 1, 0, len(sub) - 2)
    w = np.clip((k - sub[j]) / (sub[j + 1] - sub[j]), 0.0, 1.0).reshape((K,) + (1,) * (T.ndim - 1))
    return ((1 - w) * T[j] + w * T[j + 1]).astype(np.float32)


def interpolate_at(T: np.ndarray, layers, u) -> np.ndarray:
    """Point i's transfer at its own continuous layer position ``u[i]``, linear between the
    computed ``layers`` (the per-point form of :func:`interpolate_layers`).

    Parameters
    ----------
    T : (len(layers), N, n) transfer of the N points at the computed layers.
    layers : the 1-based computed layers of ``T``, increasing.
    u : (N,) continuous 0-based layer positions (height / layer spacing: 0 at layer 1, the skin).

    Returns
    -------
    float32 (N, n).

    Raises
    ------
    ParameterError
        A layer below 1, or layers not increasing.

    Examples
    --------
    >>> T = np.array([[0.0, 0.0], [3.0, 6.0]], np.float32).reshape(2, 2, 1)
    >>> interpolate_at(T, (1, 4), np.array([1.0, 1.5]))[:, 0].tolist()
    [1.0, 3.0]
    """
    N = T.shape[1]
    lay = _index(layers).astype(np.float64)
    if len(lay) == 1:
        return T[0]
    idx = np.clip(np.searchsorted(lay, u, side="right") - 1, 0, len(lay) - 2)
    t = np.clip((u - lay[idx]) / (lay[idx + 1] - lay[idx]), 0.0, 1.0)
    rows = np.arange(N)
    return ((1 - t)[:, None] * T[idx, rows] + t[:, None] * T[idx + 1, rows]).astype(np.float32)


def fit_layers(M_subset: np.ndarray, layers, K: int, order: int) -> PolyFit:
    """Fit ``M_subset`` (len(layers), V, n) by order-``order`` Legendre polynomials in the layer
    position (:func:`layer_t`): one least-squares QR solve shared by every vertex and coefficient.

    Parameters
    ----------
    M_subset : (L, V, n) transfer at the computed layers.
    layers : the 1-based computed layers of ``M_subset`` (L of them, increasing, in 1..K).
    K : number of layers.
    order : polynomial order p >= 0.

    Returns
    -------
    PolyFit
        The coefficients, the design matrix's condition number and the RMS misfit at ``layers``.

    Raises
    ------
    ParameterError
        ``order`` < 0, a subset that cannot determine the polynomial (fewer than order + 1
        layers), a layer outside 1..K (named), or a transfer whose layer count is not len(layers).

    References
    ----------
    The paper's section 3.2 (polynomial compression of the per-layer transfer over the shells).

    Examples
    --------
    >>> M = np.array([1.0, 2.0, 3.0], np.float32).reshape(3, 1, 1)
    >>> fit_layers(M, (1, 2, 3), 3, 1).coeffs[:, 0, 0].round(5).tolist()
    [2.0, 1.0]
    >>> fit_layers(M, (0, 1, 2), 3, 1)
    Traceback (most recent call last):
    ...
    furprt.errors.ParameterError: layer 0 of layers (0, 1, 2): expected 1..3 (layers are numbered from 1, the skin)
    """
    if not is_polynomial(order):
        raise ParameterError(f"poly_order = {order}: expected >= 0 (use no compression instead)")
    layers = check_layers(layers, K)
    idx = _index(layers, K)
    check_fit(order, len(layers), list(layers))
    M = np.asarray(M_subset, np.float64)
    L, V, n = M.shape
    if L != len(layers):
        raise ParameterError(f"transfer has {L} layers but the subset names {len(layers)}")
    A = legendre.legvander(_position_t(idx, K), order)
    Q, R = np.linalg.qr(A)
    C = np.linalg.solve(R, Q.T @ M.reshape(L, -1))
    cond = float(np.linalg.cond(A))
    resid = A @ C - M.reshape(L, -1)
    return PolyFit(order, K, layers, C.reshape(order + 1, V, n).astype(np.float32), cond,
                   float(np.sqrt(np.mean(resid ** 2))))
