"""The 32-bit integer mix and unit floats: the one hash every random decision of furprt uses.

The hair pattern, the transfer's direction rotation and the relighting renderer's pixel
jitter all draw from these functions, so the Dr.Jit and numpy versions agree bit for bit.

``mix32`` is the "lowbias32" finaliser (Wellons, https://nullprogram.com/blog/2018/07/31/):
x ^= x >> 16; x *= 0x7FEB352D; x ^= x >> 15; x *= 0x846CA68B; x ^= x >> 16 (mod 2^32).
``unit_float`` keeps the top 24 bits: a float in [0, 1) with 2^-24 resolution.
"""
from __future__ import annotations

import numpy as np

__all__ = ["GOLD", "mix32_dr", "mix32_np", "unit_float_dr", "unit_float_np", "seed_key_dr"]

#: 2^32 / golden ratio: the Weyl increment between successive draws of one key.
GOLD = 0x9E3779B9
_INV24 = 1.0 / 16777216.0


def mix32_dr(x):
    """lowbias32 of a ``mi.UInt32`` array (Dr.Jit, wrapping arithmetic).

    Parameters
    ----------
    x : mi.UInt32

    Returns
    -------
    mi.UInt32

    References
    ----------
    .. [1] C. Wellons, "Prospecting for Hash Functions", 2018,
       https://nullprogram.com/blog/2018/07/31/ (the ``lowbias32`` constants).

    Examples
    --------
    >>> from furprt.jit import mi
    >>> int(mix32_dr(mi.UInt32(1))[0]) == int(mix32_np(np.uint32(1)))
    True
    """
    from ..jit import mi
    x = x ^ (x >> 16)
    x = x * mi.UInt32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * mi.UInt32(0x846CA68B)
    return x ^ (x >> 16)


def mix32_np(x: np.ndarray) -> np.ndarray:
    """lowbias32 of a ``uint32`` numpy array (same bits as :func:`mix32_dr`).

    Parameters
    ----------
    x : array_like of uint32

    Returns
    -------
    numpy.ndarray of uint32

    Examples
    --------
    >>> mix32_np([0, 1]).tolist()[0]
    0
    """
    x = np.asarray(x, np.uint32)
    with np.errstate(over="ignore"):
        x = x ^ (x >> np.uint32(16))
        x = x * np.uint32(0x7FEB352D)
        x = x ^ (x >> np.uint32(15))
        x = x * np.uint32(0x846CA68B)
        return x ^ (x >> np.uint32(16))


def unit_float_dr(x):
    """Top 24 bits of a ``mi.UInt32`` as a ``mi.Float`` in [0, 1) (exact in float32).

    Parameters
    ----------
    x : mi.UInt32

    Returns
    -------
    mi.Float

    Examples
    --------
    >>> from furprt.jit import mi
    >>> float(unit_float_dr(mi.UInt32(0xFFFFFFFF))[0]) == 1 - 2 ** -24
    True
    """
    from ..jit import mi
    return mi.Float(x >> 8) * _INV24


def unit_float_np(x: np.ndarray) -> np.ndarray:
    """Top 24 bits of a ``uint32`` array as float64 in [0, 1) (the bits of :func:`unit_float_dr`).

    Parameters
    ----------
    x : array_like of uint32

    Returns
    -------
    numpy.ndarray of float64

    Examples
    --------
    >>> unit_float_np([0, 0x80000000]).tolist()
    [0.0, 0.5]
    """
    return (np.asarray(x, np.uint32) >> np.uint32(8)).astype(np.float64) * _INV24


def seed_key_dr(index, seed: int):
    """Key of element ``index`` (``mi.UInt32``) under ``seed``: mix32(index * GOLD ^ seed * 0x85EBCA6B).

    The seed enters as an opaque value, so kernels compile once for every seed.

    Parameters
    ----------
    index : mi.UInt32
    seed : int

    Returns
    -------
    mi.UInt32

    Examples
    --------
    >>> from furprt.jit import mi
    >>> a, b = seed_key_dr(mi.UInt32([0, 1]), 0), seed_key_dr(mi.UInt32([0, 1]), 1)
    >>> bool(a[1] != b[1])
    True
    """
    from ..jit import dr, mi
    return mix32_dr(index * mi.UInt32(GOLD) ^ dr.opaque(mi.UInt32, seed * 0x85EBCA6B & 0xFFFFFFFF))
