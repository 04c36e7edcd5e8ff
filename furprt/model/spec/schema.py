"""The scene schema: every section and key of a scene file, its kind, default, range and meaning.

``SCHEMA[section][key]`` is a :class:`Field`. How a value of each ``kind`` is read is
:data:`furprt.model.spec.values.COERCERS`; which command reads which key is the CLI's concern
(:mod:`furprt.cli.scene_keys`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..params import MODES, TAUS

__all__ = ["Field", "SCHEMA"]


@dataclass(frozen=True)
class Field:
    """One key of the scene schema.

    Parameters
    ----------
    kind : str
        How the value is read: a key of :data:`furprt.model.spec.values.COERCERS` (``int``,
        ``float``, ``bool``, ``str``, ``data``, ``vec3``, ``vec2i``, ``rgb``, ``rgb_any``,
        ``rgb_or_list``, ``intlist``).
    default : Any
        The value of a key a scene does not set (validated like a given value).
    doc : str
        One line on the key's meaning and units (shown by ``furprt keys``).
    lo, hi : float, optional
        Inclusive bounds of a number (``lo`` exclusive with ``lo_open``).
    lo_open : bool
        ``lo`` itself is refused (``> lo`` rather than ``>= lo``).
    choices : tuple, optional
        The valid strings of a ``str`` key.
    optional : bool
        The key may be absent (None).
    nonzero : bool
        A ``vec3`` that must not be the zero vector (a direction).
    hash_default : bool
        At its default the key is left out of :meth:`Scene.hash <furprt.model.spec.Scene.hash>`: a key
        added after scenes were hashed, so that a scene that does not set it keeps its hash (its caches and
        baselines stay valid).

    Examples
    --------
    >>> from furprt.model.spec import SCHEMA
    >>> f = SCHEMA["fur"]["alpha"]
    >>> f.kind, f.default, f.lo
    ('float', 20.0, 0)
    """
    kind: str
    default: Any
    doc: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple | None = None
    optional: bool = False
    nonzero: bool = False
    hash_default: bool = False


F = Field
#: The scene schema: ``SCHEMA[section][key]`` is the :class:`Field` of ``section.key``.
SCHEMA: dict[str, dict[str, Field]] = {
    "scene": {
        "name": F("str", "unnamed", "scene name, shown in reports"),
        "description": F("str", "", "one line describing the scene"),
    },
    "mesh": {
        "kind": F("str", "sphere", "procedural 'plane' or 'sphere', or 'file'", choices=("plane", "sphere", "file")),
        "size": F("float", 2.0, "plane: side length; sphere: radius", lo=0, lo_open=True),
        "resolution": F("int", 11, "plane: vertices per side; sphere: latitude rings", lo=2, hi=2048),
        "path": F("data", None, "mesh for kind = 'file': a data registry key (`furprt data`) or an OBJ/PLY path",
                  optional=True),
        "target_vertices": F("int", None, "decimate a file mesh to about this many vertices", lo=4, optional=True),
        "target_faces": F("int", None, "decimate a file mesh to this many faces", lo=4, optional=True),
        "normalize": F("bool", True, "file meshes: centre and scale to unit bounding radius"),
    },
    "fur": {
        "layers": F("int", 16, "K: layers including the skin (layer 1)", lo=2, hi=64),
        "length": F("float", 0.1, "H: hair length; layer k sits at (k-1) H / K", lo=0, lo_open=True),
        "pattern": F("str", "hairs", "'hairs' (random tapered hairs) or 'uniform' (constant coverage)",
                     choices=("hairs", "uniform")),
        "density": F("float", 1100.0, "hairs per unit skin area", lo=0, lo_open=True),
        "radius": F("float", 0.01, "hair radius at the root", lo=0, lo_open=True),
        "taper": F("float", 0.8, "fraction by which the radius shrinks from root to tip", lo=0, hi=1),
        "length_jitter": F("float", 0.4, "hair length varies in [1-j, 1] * length", lo=0, hi=0.99),
        "coverage": F("float", 0.5, "'uniform' pattern: hair density rho everywhere", lo=0, hi=1),
        "seed": F("int", 1, "seed of the hair pattern", lo=0, hi=2**31 - 1),
        "alpha": F("float", 20.0, "attenuation coefficient alpha (per unit length in hair)", lo=0),
        "opacity": F("str", "physical", "'physical': exp(-alpha rho d/|cos|); 'mask': exp(-alpha rho d)",
                     choices=("physical", "mask")),
        "fins": F("bool", False, "add fins (vertical slices of the same hair) on every mesh edge"),
        "fin_thickness": F("float", None, "slab thickness a fin stands for (default: the shell spacing)",
                           lo=0, lo_open=True, optional=True),
    },
    "materials": {
        "skin_albedo": F("rgb", [0.6, 0.45, 0.35], "diffuse albedo of the skin (linear RGB)"),
        "fur_albedo": F("rgb_or_list", [0.8, 0.6, 0.4], "fur albedo at the root, or one RGB per layer"),
        "fur_albedo_tip": F("rgb", None, "fur albedo at the top layer (linear in height)", optional=True),
    },
    "lighting": {
        "kind": F("str", "constant", "'envmap' (lat-long map), 'constant' or 'sunsky'",
                  choices=("envmap", "constant", "sunsky")),
        "path": F("data", None, "lat-long map for kind = 'envmap' (OpenEXR, Radiance .hdr or .pfm): a data "
                  "registry key or a file path",
                  optional=True),
        "radiance": F("rgb_any", [1.0, 1.0, 1.0], "constant: radiance (linear RGB)"),
        "rotation": F("float", 0.0, "rotation of the lighting about +y, degrees"),
        "tilt": F("float", 0.0, "envmap: tilt of the lighting about +x, degrees, after the rotation about +y "
                  "(to_world = rotate(+x, tilt) rotate(+y, rotation))", lo=-180, hi=180, hash_default=True),
        "scale": F("float", 1.0, "radiance scale", lo=0, lo_open=True),
        "clamp": F("bool", False, "envmap: clamp negative and non-finite texels instead of refusing"),
        "sun_direction": F("vec3", [0.3, 0.8, 0.5], "sunsky: direction towards the sun", nonzero=True),
        "turbidity": F("float", 3.0, "sunsky: atmospheric turbidity", lo=1, hi=10),
    },
    "camera": {
        "origin": F("vec3", [0.0, 2.0, 4.0], "camera position"),
        "target": F("vec3", [0.0, 0.0, 0.0], "look-at point"),
        "up": F("vec3", [0.0, 1.0, 0.0], "up vector", nonzero=True),
        "fov": F("float", 35.0, "horizontal field of view, degrees", lo=0, hi=180, lo_open=True),
        "resolution": F("vec2i", [64, 64], "image width and height in pixels"),
    },
    "groundtruth": {
        "spp": F("int", 256, "samples per pixel", lo=1, hi=1 << 20),
        "mode": F("str", "direct", "'direct' (single scattering) or 'full' (all bounces)",
                  choices=MODES),
        "seed": F("int", 0, "sampler seed", lo=0, hi=2**31 - 1),
        "max_depth": F("int", 64, "'full' mode path depth", lo=3, hi=1024),
        "passes": F("int", 8, "independent render passes (progress and variance)", lo=1, hi=4096),
        "integrator": F("str", "furprt", "'furprt' (continues rays along the ray, coverage AOV) or 'volpath' "
                        "(Mitsuba's, the independent cross-check)", choices=("furprt", "volpath")),
        "estimator": F("str", "auto", "'furprt' integrator: where a ray segment scatters and how a vertex samples "
                       "its light: 'select-nee', 'select-mix', 'all' or 'analog' (groundtruth/furpath.py); 'auto' = "
                       "the mode's own (select-nee in direct, select-mix in full); volpath ignores it",
                       choices=("auto", "select-mix", "select-nee", "all", "analog")),
    },
    "prt": {
        "sh_bands": F("int", 4, "SH bands (order + 1); coefficients = bands^2", lo=1, hi=11),
        "samples": F("int", 256, "directions per transfer point", lo=1, hi=1 << 16),
        "subset": F("intlist", None, "layers (1-based) computed and fitted; absent = all", optional=True),
        "poly_order": F("int", 3, "polynomial order of the layer fit; -1 = no compression", lo=-1, hi=32),
        "tau": F("str", "planar", "'traced' or 'planar' attenuation", choices=TAUS),
        "transfer_at": F("str", "vertices", "'vertices' (the method) or 'points' (per shading point)",
                         choices=("vertices", "points")),
        "pixel_samples": F("int", 4, "sub-pixel samples of the relighting renderer", lo=1, hi=4096),
        "seed": F("int", 0, "seed of the transfer direction samples", lo=0, hi=2**31 - 1),
        "window": F("str", "none", "SH windowing: 'none', 'hanning' or 'lanczos'",
                    choices=("none", "hanning", "lanczos")),
        "bounces": F("int", 0, "bounce passes of the interreflected transfer (0 = direct transfer only)",
                     lo=0, hi=64, hash_default=True),
    },
}
