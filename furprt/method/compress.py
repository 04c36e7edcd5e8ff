"""Polynomial compression of the per-layer transfer (the paper's section 3.2).

For every vertex and SH coefficient, the transfer over the layers is fitted by a least-squares
polynomial of order p in the normalised layer position t = 2 k / (K - 1) - 1 in [-1, 1]
(k = 0 the skin, k = K - 1 the top shell), using only the layers of a subset. The basis is
Legendre (well conditioned on [-1, 1]); the fit is one QR solve shared by all vertices and
coefficients, and its condition number is reported. Only the polynomial coefficients are
stored; the transfer of any layer is reconstructed by evaluating the polynomial.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre

from ..errors import ParameterError

__all__ = ["PolyFit", "fit_layers", "layer_t", "parse_subset", "layer_index", "layer_numbers", "NO_POLYNOMIAL", "is_polynomial", "check_fit",
           "interpolate_layers", "interpolate_at"]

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


def layer_t(layers: np.ndarray, K: int) -> np.ndarray:
    """Normalised position in [-1, 1] of 0-based layer indices."""
    return 2.0 * np.asarray(layers, np.float64) / max(K - 1, 1) - 1.0


def layer_index(layers) -> list[int]:
    """The 0-based indices of 1-based layers: the one conversion between the layers' numbers (what a
    scene, a row and a transfer file hold) and the arrays' and the fit's indices.

    Parameters
    ----------
    layers : 1-based layer numbers.

    Returns
    -------
    list of int.

    Examples
    --------
    >>> layer_index((1, 4, 16)), layer_numbers([0, 3, 15])
    ([0, 3, 15], [1, 4, 16])
    """
    return [int(x) - 1 for x in layers]


def layer_numbers(index) -> list[int]:
    """The 1-based numbers of 0-based layer indices (the inverse of :func:`layer_index`)."""
    return [int(x) + 1 for x in index]


def parse_subset(subset, K: int) -> list[int]:
    """1-based layer list (or None / 'all') -> sorted 0-based layer indices, validated
    (by the scene schema's parser, :func:`furprt.model.spec.parse_subset`)."""
    from ..model.spec import parse_subset as _parse
    sub = _parse(subset, K, where="subset")
    return list(range(K)) if sub is None else layer_index(sub)


@dataclass
class PolyFit:
    """A layer polynomial per vertex and SH coefficient (the paper's section 3.2), in the Legendre
    basis of the normalised layer position (:func:`layer_t`).

    Parameters
    ----------
    order : polynomial order p.
    K : number of layers.
    subset : 0-based layers the fit used.
    coeffs : float32 (p + 1, V, n) Legendre coefficients.
    condition : 2-norm condition number of the design matrix.
    residual_rms : RMS misfit at the fitted layers.

    Examples
    --------
    >>> M = np.array([0.0, 1.0, 4.0], np.float32).reshape(3, 1, 1)     # t^2 shape over 3 layers
    >>> fit = fit_layers(M, [0, 1, 2], 3, 2)
    >>> np.round(fit.evaluate()[:, 0, 0], 5).tolist(), round(fit.residual_rms, 6)
    ([0.0, 1.0, 4.0], 0.0)
    """
    order: int
    K: int
    subset: list[int]          # 0-based layers used in the fit
    coeffs: np.ndarray         # (order+1, V, n) Legendre coefficients
    condition: float           # 2-norm condition number of the design matrix
    residual_rms: float        # RMS misfit at the fitted layers

    def evaluate(self, layers=None) -> np.ndarray:
        """Transfer (L, V, n) at 0-based ``layers`` (default: all K)."""
        layers = np.arange(self.K) if layers is None else np.asarray(layers)
        B = legendre.legvander(layer_t(layers, self.K), self.order)          # (L, p+1)
        return np.einsum("lp,pvn->lvn", B, self.coeffs).astype(np.float32)

    def evaluate_at(self, u) -> np.ndarray:
        """Transfer (N, n) of point i at its own continuous 0-based layer coordinate ``u[i]``
        (the fit's V points are the N points: a per-point fit, :func:`furprt.method.estimate.record_transfer`)."""
        B = legendre.legvander(layer_t(u, self.K), self.order)              # (N, p+1)
        return np.einsum("np,pnc->nc", B, self.coeffs.astype(np.float64)).astype(np.float32)


def interpolate_layers(T: np.ndarray, subset: list[int], K: int) -> np.ndarray:
    """The transfer of all K layers, linear between the computed layers of ``subset``.

    Parameters
    ----------
    T : (len(subset), V, n) transfer at the subset's layers.
    subset : sorted 0-based layers of ``T``.
    K : number of layers.

    Returns
    -------
    float32 (K, V, n); below the first and above the last computed layer, the nearest one.

    Examples
    --------
    >>> T = np.array([0.0, 3.0], np.float32).reshape(2, 1, 1)
    >>> interpolate_layers(T, [0, 3], 4)[:, 0, 0].tolist()
    [0.0, 1.0, 2.0, 3.0]
    """
    if len(subset) == K:
        return T.astype(np.float32)
    k = np.arange(K)
    out = np.empty((K,) + T.shape[1:], np.float32)
    for v in range(T.shape[1]):
        for i in range(T.shape[2]):
            out[:, v, i] = np.interp(k, subset, T[:, v, i])
    return out


def interpolate_at(T: np.ndarray, subset: list[int], u) -> np.ndarray:
    """Point i's transfer at its own continuous layer coordinate ``u[i]``, linear between the
    computed layers of ``subset`` (the per-point form of :func:`interpolate_layers`).

    Parameters
    ----------
    T : (len(subset), N, n) transfer of the N points at the subset's layers.
    subset : sorted 0-based layers of ``T``.
    u : (N,) continuous 0-based layer coordinates (height / layer spacing).

    Returns
    -------
    float32 (N, n).

    Examples
    --------
    >>> T = np.array([[0.0, 0.0], [3.0, 6.0]], np.float32).reshape(2, 2, 1)
    >>> interpolate_at(T, [0, 3], np.array([1.0, 1.5]))[:, 0].tolist()
    [1.0, 3.0]
    """
    N = T.shape[1]
    lay = np.asarray(subset, np.float64)
    if len(lay) == 1:
        return T[0]
    idx = np.clip(np.searchsorted(lay, u, side="right") - 1, 0, len(lay) - 2)
    t = np.clip((u - lay[idx]) / (lay[idx + 1] - lay[idx]), 0.0, 1.0)
    rows = np.arange(N)
    return ((1 - t)[:, None] * T[idx, rows] + t[:, None] * T[idx + 1, rows]).astype(np.float32)


def fit_layers(M_subset: np.ndarray, subset: list[int], K: int, order: int) -> PolyFit:
    """Fit ``M_subset`` (len(subset), V, n) by order-``order`` polynomials in the layer position.

    Raises ParameterError when the subset cannot determine the polynomial (fewer distinct
    layers than order + 1).
    """
    subset = list(subset)
    if not is_polynomial(order):
        raise ParameterError(f"poly_order = {order}: expected >= 0 (use no compression instead)")
    check_fit(order, len(subset), layer_numbers(subset))
    M = np.asarray(M_subset, np.float64)
    L, V, n = M.shape
    if L != len(subset):
        raise ParameterError(f"transfer has {L} layers but the subset names {len(subset)}")
    A = legendre.legvander(layer_t(subset, K), order)
    Q, R = np.linalg.qr(A)
    C = np.linalg.solve(R, Q.T @ M.reshape(L, -1))
    cond = float(np.linalg.cond(A))
    resid = A @ C - M.reshape(L, -1)
    return PolyFit(order, K, subset, C.reshape(order + 1, V, n).astype(np.float32), cond,
                   float(np.sqrt(np.mean(resid ** 2))))
