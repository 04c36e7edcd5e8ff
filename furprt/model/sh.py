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

__all__ = ["sh_eval_np", "sh_eval_dr", "n_coeffs", "rotation_matrix_x", "rotation_matrix_y", "sh_rotation",
           "rotate_coeffs", "window", "WINDOWS", "MAX_BANDS"]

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
    """The SH basis at unit directions, in Dr.Jit (inside kernels).

    Parameters
    ----------
    d : mi.Vector3f
        Unit directions.
    bands : int
        1..:data:`MAX_BANDS`.

    Returns
    -------
    list of mi.Float
        ``bands**2`` values, index l (l + 1) + m (module text for the convention).

    Examples
    --------
    >>> from furprt.jit import mi
    >>> Y = sh_eval_dr(mi.Vector3f(0, 0, 1), 2)
    >>> len(Y), round(float(Y[0][0]), 6)                      # Y_00 = 1 / (2 sqrt(pi))
    (4, 0.282095)
    """
    from ..jit import dr
    _check_bands(bands)
    return dr.sh_eval(d, bands - 1)


def sh_eval_np(d: np.ndarray, bands: int) -> np.ndarray:
    """The SH basis at unit directions, as numpy (the same Dr.Jit function, float32, widened).

    Parameters
    ----------
    d : numpy.ndarray, shape (n, 3)
        Unit directions.
    bands : int

    Returns
    -------
    numpy.ndarray, shape (n, bands**2), float64

    Examples
    --------
    >>> Y = sh_eval_np(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]), 3)
    >>> Y.shape, bool(np.allclose(Y[:, 0], 0.5 / np.sqrt(np.pi)))
    ((2, 9), True)
    """
    from ..jit import mi
    d = np.asarray(d, np.float64)
    v = mi.Vector3f(np.ascontiguousarray(d.T, dtype=np.float32))
    Y = sh_eval_dr(v, bands)
    return np.stack([np.broadcast_to(np.asarray(y, np.float64), (len(d),)) for y in Y], 1)


def rotation_matrix_y(degrees: float) -> np.ndarray:
    """Right-handed rotation about +y (Mitsuba's ``rotate([0, 1, 0], deg)``).

    Parameters
    ----------
    degrees : float

    Returns
    -------
    numpy.ndarray, shape (3, 3)

    Examples
    --------
    >>> np.round(rotation_matrix_y(90) @ [1.0, 0.0, 0.0], 12).tolist()      # +x turns to -z
    [0.0, 0.0, -1.0]
    """
    t = np.radians(degrees)
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rotation_matrix_x(degrees: float) -> np.ndarray:
    """Right-handed rotation about +x (Mitsuba's ``rotate([1, 0, 0], deg)``).

    Parameters
    ----------
    degrees : float

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        The identity, exactly, for 0 degrees.

    Examples
    --------
    >>> np.round(rotation_matrix_x(90) @ [0.0, 1.0, 0.0], 12).tolist()      # +y turns to +z
    [0.0, 0.0, 1.0]
    """
    t = np.radians(degrees)
    c, s = np.cos(t), np.sin(t)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


_ROT_DIRS = None


def sh_rotation(R: np.ndarray, bands: int) -> np.ndarray:
    """Block-diagonal matrix D with coeffs(L o R^-1) = D @ coeffs(L), for a 3x3 rotation R.

    Each band's block is solved exactly (least squares on more directions than unknowns):
    Y_l(R e) = D_l Y_l(e) holds for every direction e because each band is rotation-invariant.

    Parameters
    ----------
    R : numpy.ndarray, shape (3, 3)
        A rotation matrix.
    bands : int

    Returns
    -------
    numpy.ndarray, shape (bands**2, bands**2)

    References
    ----------
    .. [1] R. Green, "Spherical Harmonic Lighting: The Gritty Details", GDC 2003 (each band
       rotates within itself; the rotation of SH-projected lighting).

    Examples
    --------
    >>> D = sh_rotation(rotation_matrix_y(30), 3)
    >>> bool(np.allclose(D @ D.T, np.eye(9), atol=1e-5)), round(float(D[0, 0]), 6)   # orthogonal; band 0 fixed
    (True, 1.0)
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
    """Rotate lighting coefficients about +y, as Mitsuba's emitter ``to_world`` rotates the map.

    Parameters
    ----------
    coeffs : numpy.ndarray, shape (bands**2, 3)
    degrees_y : float

    Returns
    -------
    numpy.ndarray, shape (bands**2, 3)
        A copy for 0 degrees.

    Examples
    --------
    >>> c = np.zeros((4, 3)); c[0] = 1.0
    >>> bool(np.allclose(rotate_coeffs(c, 45), c))            # a constant is invariant
    True
    """
    coeffs = np.asarray(coeffs)
    bands = int(round(np.sqrt(coeffs.shape[0])))
    if degrees_y == 0:
        return coeffs.copy()
    return sh_rotation(rotation_matrix_y(degrees_y), bands) @ coeffs


def window(bands: int, kind: str = "none") -> np.ndarray:
    """Per-coefficient window factors against ringing (length bands**2).

    'hanning': w_l = (1 + cos(pi l / bands)) / 2; 'lanczos' (sigma factors): w_l = sinc(l / bands).

    Parameters
    ----------
    bands : int
    kind : {'none', 'hanning', 'lanczos'}

    Returns
    -------
    numpy.ndarray, shape (bands**2,)
        Band l's factor repeated over its 2 l + 1 coefficients.

    Raises
    ------
    ParameterError
        An unknown ``kind``.

    References
    ----------
    .. [1] P.-P. Sloan, "Stupid Spherical Harmonics (SH) Tricks", GDC 2008 (windowing SH
       lighting against ringing: Hanning and Lanczos sigma factors).

    Examples
    --------
    >>> window(3, "hanning").round(3).tolist()
    [1.0, 0.75, 0.75, 0.75, 0.25, 0.25, 0.25, 0.25, 0.25]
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
