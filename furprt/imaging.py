"""Display helpers: exposure, sRGB encoding, PNG output (for reports; EXR stays linear)."""
from __future__ import annotations

import io

import numpy as np

__all__ = ["LUMINANCE", "luminance", "to_srgb8", "png_bytes", "save_png", "false_colour"]

#: Rec. 709 / sRGB weights of linear RGB for the luminance Y (the z-tests' scalar).
LUMINANCE = (0.2126, 0.7152, 0.0722)


def luminance(img: np.ndarray) -> np.ndarray:
    """Luminance Y = 0.2126 R + 0.7152 G + 0.0722 B of linear RGB.

    Parameters
    ----------
    img : array_like, shape (..., 3)
        Linear RGB.

    Returns
    -------
    numpy.ndarray, shape (...), float64

    References
    ----------
    .. [1] ITU-R Recommendation BT.709-6, 2015 (the luminance weights of linear RGB).

    Examples
    --------
    >>> float(luminance([1.0, 1.0, 1.0])), float(luminance([0.0, 1.0, 0.0]))
    (1.0, 0.7152)
    """
    a = np.asarray(img, np.float64)
    return a[..., 0] * LUMINANCE[0] + a[..., 1] * LUMINANCE[1] + a[..., 2] * LUMINANCE[2]


def to_srgb8(img: np.ndarray, exposure: float = 0.0) -> np.ndarray:
    """Linear RGB -> 8-bit sRGB after scaling by 2**exposure (clipped; NaN -> 0).

    Parameters
    ----------
    img : array_like, shape (..., 3)
        Linear RGB.
    exposure : float
        Stops.

    Returns
    -------
    numpy.ndarray of uint8

    References
    ----------
    .. [1] IEC 61966-2-1:1999, the sRGB transfer function.

    Examples
    --------
    >>> to_srgb8(np.array([0.0, 0.0031308, 0.5, 1.0])).tolist()
    [0, 10, 188, 255]
    """
    x = np.clip(np.nan_to_num(np.asarray(img, np.float64) * 2.0 ** exposure), 0, 1)
    x = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return (np.clip(x, 0, 1) * 255 + 0.5).astype(np.uint8)


def false_colour(err: np.ndarray, vmax: float | None = None) -> np.ndarray:
    """Scalar map -> RGB in [0, 1] (magma colour map), 0 to ``vmax``.

    Parameters
    ----------
    err : array_like, shape (H, W)
    vmax : float, optional
        The value shown brightest (default: the 99th percentile of the positive map, else 1).

    Returns
    -------
    numpy.ndarray, shape (H, W, 3)

    Examples
    --------
    >>> false_colour(np.array([[0.0, 1.0]]), vmax=1.0).shape
    (1, 2, 3)
    """
    from matplotlib import colormaps
    e = np.asarray(err, np.float64)
    vmax = vmax or (np.nanpercentile(e, 99) if np.any(e > 0) else 1.0) or 1.0
    return colormaps["magma"](np.clip(e / vmax, 0, 1))[..., :3]


def png_bytes(rgb8_or_float: np.ndarray) -> bytes:
    """An image as PNG file bytes (matplotlib's writer).

    Parameters
    ----------
    rgb8_or_float : numpy.ndarray, shape (H, W, 3)
        uint8, written as it is, or floats in [0, 1] (display-encoded; clipped and rounded).

    Returns
    -------
    bytes

    Examples
    --------
    >>> png_bytes(np.zeros((2, 2, 3)))[1:4]
    b'PNG'
    """
    from matplotlib.image import imsave
    a = rgb8_or_float
    if a.dtype != np.uint8:
        a = (np.clip(a, 0, 1) * 255 + 0.5).astype(np.uint8)
    buf = io.BytesIO()
    imsave(buf, a, format="png")
    return buf.getvalue()


def save_png(path, img: np.ndarray) -> None:
    """Write :func:`png_bytes` of ``img`` to ``path`` atomically.

    Parameters
    ----------
    path : str or path-like
    img : numpy.ndarray
        As for :func:`png_bytes`.

    Examples
    --------
    >>> import os, tempfile
    >>> p = os.path.join(tempfile.mkdtemp(), "a.png")
    >>> save_png(p, np.ones((2, 2, 3))); os.path.getsize(p) > 0
    True
    """
    from .io import atomic_write_bytes
    atomic_write_bytes(path, png_bytes(img))
