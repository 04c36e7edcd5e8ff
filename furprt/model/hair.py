"""The hair pattern, defined once: hair density rho(p, h) at skin point p and height h.

Used by the Dr.Jit method (transfer, compositing) and by the Mitsuba ground truth (the shell
BSDF evaluates the same Dr.Jit function), so the two can differ only in the physics.

Model ('hairs'): space is cut into cubic cells of side ``c`` (a fixed rotated lattice); each cell holds one hair whose
axis passes through a random point of the cell (kept ``r_max`` away from the cell walls, so a
point can only be inside its own cell's hair) and follows the surface normal. A hair has a
random length ``l`` in ``[1 - length_jitter, 1] * H`` and radius ``r(h) = r0 (1 - taper h / l)``.
A skin point p lies in the hair's cross-section at height h when ``|p - c_j| < r(h)``, with a
soft edge of width ``EDGE * r0`` to avoid aliasing. Because the pattern is a solid texture of
the skin position, it needs no texture coordinates (the bunny has none), and its statistics
do not depend on the surface orientation. Hairs per unit skin area are ``2 r0 / c^3``, so the
cell size follows from ``fur.density``. Coverage falls with height through the taper and the
length spread: this is what makes the transfer vary smoothly over the layers.

Model ('uniform'): rho = ``fur.coverage`` everywhere below the hair length.

``density_np`` is an independent plain-numpy implementation used by the oracle tests.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .rng import GOLD as _GOLD, mix32_dr, mix32_np, unit_float_dr, unit_float_np

__all__ = ["HairParams", "density_dr", "density_np", "EDGE"]

#: Soft edge of a hair's cross-section, as a fraction of the root radius.
EDGE = 0.25
_OFFSET = 1 << 20           # keeps cell indices positive before the unsigned hash
#: Fixed rotation (and offset) of the hair lattice, so that no axis-aligned surface runs along
#: the cell walls (where the margin leaves no hair). Rows of an orthonormal matrix.
_R = np.array([[0.8191520442889918, 0.3213938048432697, 0.4752789076292823],
               [-0.5735764363510461, 0.4590000000000000, 0.6786546452924960],
               [0.0, -0.8283393630061014, 0.5601702263604580]])
_R[1] = np.cross(_R[2], _R[0]); _R /= np.linalg.norm(_R, axis=1, keepdims=True)
_R[2] = np.cross(_R[0], _R[1])
_SHIFT = np.array([0.3711, 0.5923, 0.1377])


@dataclass(frozen=True)
class HairParams:
    """The numbers of the hair pattern (see the module text), from a scene's ``[fur]`` section.

    Parameters
    ----------
    pattern : {'hairs', 'uniform'}
    length : float
        H, the hair length (scene units).
    radius : float
        r0, the root radius.
    taper : float
        The radius shrinks to r0 (1 - taper) at a hair's tip.
    length_jitter : float
        Hair lengths are uniform in [1 - length_jitter, 1] H.
    cell : float
        c, the lattice cell side: 2 r0 / c^3 hairs per unit area = ``fur.density``.
    seed : int
        Seed of the pattern's hash.
    coverage : float
        'uniform': the density everywhere below H.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> hp = HairParams.from_scene(load_scene("sphere"))
    >>> round(2 * hp.radius / hp.cell ** 3, 6) == load_scene("sphere").fur.density
    True
    """
    pattern: str
    length: float           # H
    radius: float           # r0
    taper: float
    length_jitter: float
    cell: float             # c
    seed: int
    coverage: float

    @classmethod
    def from_scene(cls, scene) -> "HairParams":
        """The hair pattern of a validated scene (the cell side from ``fur.density``).

        Parameters
        ----------
        scene : a validated :class:`furprt.model.spec.Scene` (its ``fur`` section).

        Returns
        -------
        HairParams
            With cell side (2 radius / density)^(1/3).
        """
        f = scene.fur
        cell = (2.0 * f.radius / f.density) ** (1.0 / 3.0)
        return cls(f.pattern, f.length, f.radius, f.taper, f.length_jitter, cell, f.seed, f.coverage)

    @property
    def margin(self) -> float:
        """Distance, in cell units, kept between a hair axis and the cell walls."""
        return self.radius * (1 + 0.5 * EDGE) / self.cell


# ------------------------------------------------------------------ Dr.Jit version

_JIT: dict = {}


def jit_params(hp: HairParams) -> dict:
    """The pattern's numbers as opaque Dr.Jit values (one set per HairParams), so that every kernel
    reading the hair pattern compiles once whatever the scene's fur. Call it outside symbolic loops
    first (``build_geometry`` does).

    Parameters
    ----------
    hp : HairParams

    Returns
    -------
    dict
        ``{name: mi.Float or mi.UInt32}``, the same objects on every call for equal ``hp``.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> hp = HairParams.from_scene(load_scene("sphere"))
    >>> jit_params(hp) is jit_params(hp), sorted(jit_params(hp))[:3]
    (True, ['cell', 'coverage', 'edge_r'])
    """
    if hp not in _JIT:
        from ..jit import dr, mi
        f = lambda x: dr.opaque(mi.Float, float(x))
        _JIT[hp] = {"inv_c": f(1.0 / hp.cell), "cell": f(hp.cell), "margin": f(hp.margin),
                    "one_m2": f(1 - 2 * hp.margin), "length": f(hp.length), "jitter": f(hp.length_jitter),
                    "radius": f(hp.radius), "taper": f(hp.taper), "edge_r": f(EDGE * hp.radius),
                    "coverage": f(hp.coverage),
                    "seed_key": dr.opaque(mi.UInt32, (hp.seed * _GOLD) & 0xFFFFFFFF)}
    return _JIT[hp]


def density_dr(p, h, hp: HairParams):
    """The hair density rho at a skin point and height, in Dr.Jit (the model of the module text).

    Parameters
    ----------
    p : mi.Point3f or mi.Vector3f
        Skin points (the pattern is a solid texture of the skin position).
    h : mi.Float
        Heights above the skin.
    hp : HairParams

    Returns
    -------
    mi.Float
        rho in [0, 1]: the fraction of a texel covered by hair (soft-edged).

    References
    ----------
    .. [1] J. Lengyel, E. Praun, A. Finkelstein, H. Hoppe, "Real-time Fur over Arbitrary Surfaces",
       I3D 2001 (shell textures as cross-sections of a hair volume; this volume is the project's own).

    Examples
    --------
    >>> from furprt.jit import mi
    >>> from furprt.model.spec import load_scene
    >>> hp = HairParams.from_scene(load_scene("sphere"))
    >>> p = np.random.default_rng(0).uniform(-1, 1, (64, 3))
    >>> rho = density_dr(mi.Point3f(p.T.astype(np.float32)), mi.Float(np.full(64, 0.01, np.float32)), hp)
    >>> bool(np.allclose(rho.numpy(), density_np(p, 0.01, hp), atol=1e-4))   # the numpy oracle agrees
    True
    """
    from ..jit import dr, mi
    Float, UInt32, Int32 = mi.Float, mi.UInt32, mi.Int32
    j = jit_params(hp)
    if hp.pattern == "uniform":
        return dr.select(h <= j["length"], Float(j["coverage"]), Float(0.0))
    R = _R.tolist()
    inv_c = j["inv_c"]
    # lattice coordinates: rotated skin point in cell units
    qx = (R[0][0] * p[0] + R[0][1] * p[1] + R[0][2] * p[2]) * inv_c + float(_SHIFT[0])
    qy = (R[1][0] * p[0] + R[1][1] * p[1] + R[1][2] * p[2]) * inv_c + float(_SHIFT[1])
    qz = (R[2][0] * p[0] + R[2][1] * p[1] + R[2][2] * p[2]) * inv_c + float(_SHIFT[2])
    fx, fy, fz = dr.floor(qx), dr.floor(qy), dr.floor(qz)
    cx = UInt32(Int32(fx) + _OFFSET)
    cy = UInt32(Int32(fy) + _OFFSET)
    cz = UInt32(Int32(fz) + _OFFSET)
    # the cell's hair: a random axis point (kept off the walls) and a random length
    key = j["seed_key"] ^ (cx * UInt32(0x85EBCA6B)) ^ (cy * UInt32(0xC2B2AE35)) ^ (cz * UInt32(0x27D4EB2F))
    key = mix32_dr(key)
    u = [unit_float_dr(mix32_dr(key + UInt32((i + 1) * _GOLD & 0xFFFFFFFF))) for i in range(4)]
    m, k = j["margin"], j["one_m2"]
    dx = (qx - fx) - (m + k * u[0])
    dy = (qy - fy) - (m + k * u[1])
    dz = (qz - fz) - (m + k * u[2])
    dist = dr.sqrt(dx * dx + dy * dy + dz * dz) * j["cell"]
    length = j["length"] * (1.0 - j["jitter"] * u[3])
    # tapered radius at height h, soft edge of EDGE * r0
    r = j["radius"] * (1.0 - j["taper"] * h / length)
    rho = dr.clip((r - dist) / j["edge_r"] + 0.5, 0.0, 1.0)
    return dr.select((h <= length) & (r > 0), rho, Float(0.0))


# ------------------------------------------------------------------ numpy version

def density_np(p: np.ndarray, h, hp: HairParams) -> np.ndarray:
    """Plain-numpy rho, an independent implementation of :func:`density_dr` (the tests' oracle).

    Parameters
    ----------
    p : numpy.ndarray, shape (n, 3)
        Skin points.
    h : float or numpy.ndarray, shape (n,)
        Heights.
    hp : HairParams

    Returns
    -------
    numpy.ndarray, shape (n,), float64
        rho in [0, 1].

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> hp = HairParams.from_scene(load_scene("sphere", {"fur.pattern": "uniform", "fur.coverage": 0.3}))
    >>> density_np(np.zeros((2, 3)), [0.05, 1.0], hp).tolist()        # coverage below the hair length
    [0.3, 0.0]
    """
    p = np.asarray(p, np.float64)
    h = np.broadcast_to(np.asarray(h, np.float64), p.shape[:1])
    if hp.pattern == "uniform":
        return np.where(h <= hp.length, hp.coverage, 0.0)
    with np.errstate(over="ignore"):
        q = p @ (_R / hp.cell).T + _SHIFT
        f = np.floor(q)
        c = (f.astype(np.int64) + _OFFSET).astype(np.uint32)
        key = (np.uint32(hp.seed) * np.uint32(_GOLD)) ^ (c[:, 0] * np.uint32(0x85EBCA6B)) \
            ^ (c[:, 1] * np.uint32(0xC2B2AE35)) ^ (c[:, 2] * np.uint32(0x27D4EB2F))
        key = mix32_np(key)
        u = [unit_float_np(mix32_np(key + np.uint32((i + 1) * _GOLD & 0xFFFFFFFF))) for i in range(4)]
    m = hp.margin
    feat = np.stack([m + (1 - 2 * m) * u[i] for i in range(3)], 1)
    dist = np.linalg.norm((q - f) - feat, axis=1) * hp.cell
    length = hp.length * (1.0 - hp.length_jitter * u[3])
    r = hp.radius * (1.0 - hp.taper * h / length)
    rho = np.clip((r - dist) / (EDGE * hp.radius) + 0.5, 0.0, 1.0)
    return np.where((h <= length) & (r > 0), rho, 0.0)
