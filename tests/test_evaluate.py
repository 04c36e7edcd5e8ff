"""The evaluation engine's compression is precompute's own (issue 18), and compress.py owns the fit rules."""
from __future__ import annotations

import numpy as np
import pytest

from furprt.errors import ParameterError
from furprt.method.compress import (NO_POLYNOMIAL, check_fit, fit_layers, interpolate_at, interpolate_layers,
                                    is_polynomial)
from furprt.method.precompute import TransferData, fit_transfer, precompute

SUBSET = [1, 4, 7, 10, 13, 16]


@pytest.fixture(scope="module")
def sphere():
    from furprt.model.geometry import build_geometry
    from furprt.model.spec import load_scene
    sc = load_scene("sphere")
    g = build_geometry(sc)
    td = precompute(sc, geometry=g, subset=SUBSET, poly_order=NO_POLYNOMIAL, bands=3, samples=8, seed=1)
    return sc, g, td


@pytest.mark.parametrize("order", [1, 3])
def test_precompute_stores_what_fit_transfer_of_its_uncompressed_transfer_gives(sphere, order):
    sc, g, td = sphere
    direct = precompute(sc, geometry=g, subset=SUBSET, poly_order=order, bands=3, samples=8, seed=1)
    c = fit_transfer(td, order)
    assert direct.fit.coeffs.tobytes() == c.fit.coeffs.tobytes()
    assert direct.meta["condition"] == c.meta["condition"] and direct.nbytes == c.nbytes == direct.meta["bytes"]
    # negative control: another order is another fit (the comparison can fail)
    other = fit_transfer(td, order + 1)
    assert other.fit.coeffs.shape != c.fit.coeffs.shape and other.meta["condition"] != c.meta["condition"]


@pytest.mark.parametrize("order", [NO_POLYNOMIAL, 0, 2])
@pytest.mark.parametrize("bands", [1, 2, 3])
def test_fit_transfer_at_fewer_bands_is_the_fit_of_the_prefix_bit_for_bit(sphere, order, bands):
    _, g, td = sphere
    n = bands * bands
    Msub = td.transfer[:, :, :n]
    c = fit_transfer(td, order, bands=bands)
    if is_polynomial(order):
        ref = fit_layers(Msub, SUBSET, g.K, order).evaluate()
        assert c.nbytes == (order + 1) * Msub.shape[1] * n * 4
    else:
        ref = TransferData(dict(td.meta), Msub, None).layers()
        assert c.nbytes == Msub.nbytes and "condition" not in c.meta
    out = c.layers()
    assert out.shape == (g.K, Msub.shape[1], n) and out.tobytes() == ref.tobytes()
    assert c.meta["sh_bands"] == bands and c.meta["poly_order"] == order
    # a small change is seen: one coefficient of one vertex at one layer, by 1e-5 of itself (one float32
    # step is not always: the order-0 fit averages it with 5 other layers and rounds it away)
    bumped = td.transfer.copy()
    bumped[0, 0, 0] *= np.float32(1 + 1e-5)
    assert fit_transfer(TransferData(dict(td.meta), bumped), order, bands=bands).layers().tobytes() != out.tobytes()


def test_fit_transfer_refuses_a_compressed_transfer_and_a_subset_too_small(sphere):
    _, _, td = sphere
    with pytest.raises(ParameterError, match="already compressed"):
        fit_transfer(fit_transfer(td, 1), 2)
    with pytest.raises(ParameterError, match=r"poly_order = 6 needs at least 7 layers in the subset, got 6 "
                                             r"\(\[1, 4, 7, 10, 13, 16\]\)"):
        fit_transfer(td, 6)
    fit_transfer(td, 5)                                              # 6 layers determine order 5


def test_the_fit_rule_is_one_function_and_no_polynomial_one_name():
    assert NO_POLYNOMIAL == -1 and not is_polynomial(NO_POLYNOMIAL) and not is_polynomial(None)
    assert is_polynomial(0) and is_polynomial(3)
    check_fit(NO_POLYNOMIAL, 1)
    check_fit(2, 3)
    with pytest.raises(ParameterError, match=r"poly_order = 2 needs at least 3 layers in the subset, got 2 \(1,16\)"):
        check_fit(2, 2, "1,16")


def test_the_two_linear_interpolations_agree_at_whole_layers():
    rng = np.random.default_rng(0)
    T = rng.normal(size=(3, 5, 2)).astype(np.float32)             # 3 computed layers, 5 points, 2 coefficients
    sub, K = (1, 3, 6), 6                                         # 1-based layers; rows 0, 2, 5
    full = interpolate_layers(T, sub, K)                         # (K, V, n) per vertex
    for k in range(K):
        at = interpolate_at(T, sub, np.full(5, float(k)))        # (N, n) per point at layer k
        np.testing.assert_allclose(at, full[k], rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(full[[0, 2, 5]], T)                  # the computed layers are kept
    with pytest.raises(AssertionError):                          # negative control: a wrong layer is caught
        np.testing.assert_allclose(interpolate_at(T, sub, np.full(5, 1.0)), full[2], rtol=1e-6, atol=1e-7)
