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

__all__ = ["PolyFit", "fit_layers", "layer_t", "parse_subset"]


def layer_t(layers: np.ndarray, K: int) -> np.ndarray:
    """Normalised position in [-1, 1] of 0-based layer indices."""
    return 2.0 * np.asarray(layers, np.float64) / max(K - 1, 1) - 1.0


def parse_subset(subset, K: int) -> list[int]:
    """1-based layer list (or None / 'all') -> sorted 0-based layer indices, validated
    (by the scene schema's parser, :func:`furprt.model.spec.parse_subset`)."""
    from ..model.spec import parse_subset as _parse
    sub = _parse(subset, K, where="subset")
    return list(range(K)) if sub is None else [x - 1 for x in sub]


@dataclass
class PolyFit:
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


def fit_layers(M_subset: np.ndarray, subset: list[int], K: int, order: int) -> PolyFit:
    """Fit ``M_subset`` (len(subset), V, n) by order-``order`` polynomials in the layer position.

    Raises ParameterError when the subset cannot determine the polynomial (fewer distinct
    layers than order + 1).
    """
    subset = list(subset)
    if order < 0:
        raise ParameterError(f"poly_order = {order}: expected >= 0 (use no compression instead)")
    if len(subset) < order + 1:
        raise ParameterError(f"poly_order = {order} needs at least {order + 1} layers in the subset, "
                             f"got {len(subset)} ({[s + 1 for s in subset]}); lower the order or add layers")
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
