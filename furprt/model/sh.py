"""Real spherical harmonics (through ``dr.sh_eval``), rotation and windowing.

Convention: Dr.Jit's real, orthonormal SH (integral of Y_i Y_j over the sphere = delta_ij),
with the Condon-Shortley phase of ``scipy.special.sph_harm`` folded into the sqrt(2) Re/Im
parts (see ``dr.sh_eval``); index i = l (l + 1) + m. "bands" = order + 1, so ``bands``
bands hold ``bands**2`` coefficients. Directions are unit vectors in world space; the up
axis is +y but the SH basis itself uses Dr.Jit's z-up spherical coordinates, which does not
matter as long as lighting and transfer are projected with the same function.
"""
from __future__ import annotations

import numpy as np

__all__ = ["sh_eval_np", "sh_eval_dr", "n_coeffs", "rotation_matrix_y", "sh_rotation", "rotate_coeffs",
           "window", "WINDOWS", "MAX_BANDS"]

MAX_BANDS = 11   # dr.sh_eval supports orders 0..10
WINDOWS = ("none", "hanning", "lanczos")


def n_coeffs(bands: int) -> int:
    """Coefficients of ``bands`` SH bands: ``bands**2``.

    Parameters
    ----------
    bands : int

    Returns
    -------
    int

    Examples
    --------
    >>> n_coeffs(4)
    16
    """
    return bands * bands


def _check_bands(bands: int):
    if not 1 <= bands <= MAX_BANDS:
        from ..errors import ParameterError
        raise ParameterError(f"sh_bands = {bands}: expected 1..{MAX_BANDS} (dr.sh_eval supports orders 0..10)")


def sh_eval_dr(d, bands: int) -> list:
    """SH basis (list of bands**2 mi.Float) at unit directions ``d`` (mi.Vector3f)."""
    from ..jit import dr
    _check_bands(bands)
    return dr.sh_eval(d, bands - 1)


def sh_eval_np(d: np.ndarray, bands: int) -> np.ndarray:
    """SH basis at unit directions ``d`` (n, 3): returns (n, bands**2) float64."""
    from ..jit import mi
    d = np.asarray(d, np.float64)
    v = mi.Vector3f(np.ascontiguousarray(d.T, dtype=np.float32))
    Y = sh_eval_dr(v, bands)
    return np.stack([np.broadcast_to(np.asarray(y, np.float64), (len(d),)) for y in Y], 1)


def rotation_matrix_y(degrees: float) -> np.ndarray:
    """Right-handed rotation about +y by ``degrees`` (Mitsuba's ``rotate([0, 1, 0], deg)``)."""
    t = np.radians(degrees)
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


_ROT_DIRS = None


def sh_rotation(R: np.ndarray, bands: int) -> np.ndarray:
    """Block-diagonal matrix D with coeffs(L o R^-1) = D @ coeffs(L), for a 3x3 rotation R.

    Each band's block is solved exactly (least squares on more directions than unknowns):
    Y_l(R e) = D_l Y_l(e) holds for every direction e because each band is rotation-invariant.
    """
    global _ROT_DIRS
    if _ROT_DIRS is None:
        rng = np.random.default_rng(12345)
        e = rng.normal(size=(4 * (2 * MAX_BANDS + 1), 3))
        _ROT_DIRS = e / np.linalg.norm(e, axis=1, keepdims=True)
    e = _ROT_DIRS
    Ye = sh_eval_np(e, bands)
    YRe = sh_eval_np(e @ np.asarray(R).T, bands)
    n = bands * bands
    D = np.zeros((n, n))
    for l in range(bands):
        s = slice(l * l, (l + 1) * (l + 1))
        X, *_ = np.linalg.lstsq(Ye[:, s], YRe[:, s], rcond=None)
        D[s, s] = X.T
    return D


def rotate_coeffs(coeffs: np.ndarray, degrees_y: float) -> np.ndarray:
    """Rotate lighting coefficients (n, 3) about +y by ``degrees_y`` (same as Mitsuba's to_world)."""
    coeffs = np.asarray(coeffs)
    bands = int(round(np.sqrt(coeffs.shape[0])))
    if degrees_y == 0:
        return coeffs.copy()
    return sh_rotation(rotation_matrix_y(degrees_y), bands) @ coeffs


def window(bands: int, kind: str = "none") -> np.ndarray:
    """Per-coefficient window factors against ringing (length bands**2).

    'hanning': w_l = (1 + cos(pi l / bands)) / 2; 'lanczos' (sigma factors): w_l = sinc(l / bands).
    """
    if kind not in WINDOWS:
        from ..errors import ParameterError
        raise ParameterError(f"window {kind!r}: expected one of {', '.join(WINDOWS)}")
    l = np.repeat(np.arange(bands), [2 * l + 1 for l in range(bands)]).astype(np.float64)
    if kind == "none":
        return np.ones_like(l)
    if kind == "hanning":
        return 0.5 * (1.0 + np.cos(np.pi * l / bands))
    return np.sinc(l / bands)
