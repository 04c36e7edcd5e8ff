"""Scene specifications: TOML files in ``scenes/``, validated, with command-line overrides.

A scene is the single source of truth for the mesh, the fur (shells, fins, hair pattern),
the materials, the lighting, the camera, the ground-truth settings and the method's default
parameters. Both the Dr.Jit method and the Mitsuba ground truth are built from it.

Conventions: lengths are in scene units; angles in **degrees**; colours are **linear** RGB
reflectances in [0, 1]; the up axis is +y and lighting rotation turns about it. Layers are
numbered as in the paper, 1..K, where layer 1 is the skin (height 0) and layer k sits at
height (k-1) * length / K.
"""
from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import SpecError

__all__ = ["SCHEMA", "Scene", "load_scene", "scene_names", "scene_file", "parse_override", "parse_subset",
           "format_subset", "coerce_value", "SCENE_COMMANDS", "readers", "reads", "check_overrides_read"]


def _scenes_dir():
    """The built-in scenes: package data of ``furprt.scenes`` (read through importlib.resources)."""
    from importlib.resources import files
    try:
        return files("furprt.scenes")
    except ModuleNotFoundError:
        raise SpecError("the package data 'furprt.scenes' is missing: this installation of furprt is "
                        "incomplete; reinstall it (pip install --force-reinstall furprt)") from None


@dataclass(frozen=True)
class Field:
    kind: str                      # int, float, bool, str, vec3, vec2i, rgb, rgb_or_list, intlist, data
    default: Any
    doc: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple | None = None
    optional: bool = False         # may be absent (None)


F = Field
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
        "scale": F("float", 1.0, "radiance scale", lo=0, lo_open=True),
        "clamp": F("bool", False, "envmap: clamp negative and non-finite texels instead of refusing"),
        "sun_direction": F("vec3", [0.3, 0.8, 0.5], "sunsky: direction towards the sun"),
        "turbidity": F("float", 3.0, "sunsky: atmospheric turbidity", lo=1, hi=10),
    },
    "camera": {
        "origin": F("vec3", [0.0, 2.0, 4.0], "camera position"),
        "target": F("vec3", [0.0, 0.0, 0.0], "look-at point"),
        "up": F("vec3", [0.0, 1.0, 0.0], "up vector"),
        "fov": F("float", 35.0, "horizontal field of view, degrees", lo=0, hi=180, lo_open=True),
        "resolution": F("vec2i", [64, 64], "image width and height in pixels"),
    },
    "groundtruth": {
        "spp": F("int", 256, "samples per pixel", lo=1, hi=1 << 20),
        "mode": F("str", "direct", "'direct' (single scattering) or 'full' (all bounces)",
                  choices=("direct", "full")),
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
        "tau": F("str", "planar", "'traced' or 'planar' attenuation", choices=("traced", "planar")),
        "transfer_at": F("str", "vertices", "'vertices' (the method) or 'points' (per shading point)",
                         choices=("vertices", "points")),
        "pixel_samples": F("int", 4, "sub-pixel samples of the relighting renderer", lo=1, hi=4096),
        "seed": F("int", 0, "seed of the transfer direction samples", lo=0, hi=2**31 - 1),
        "window": F("str", "none", "SH windowing: 'none', 'hanning' or 'lanczos'",
                    choices=("none", "hanning", "lanczos")),
    },
}


#: The commands that take a scene, and which of them read each key (as their default; an explicit
#: flag overrides it). ``render:points`` = only ``render --transfer-at points``. ``--set`` of a key the
#: running command does not read is refused (see :func:`check_overrides_read`).
SCENE_COMMANDS = ("gt", "precompute", "render", "study", "tune")
_IMAGE = ("gt", "render", "study", "tune")
_SECTION_READERS = {
    "scene": SCENE_COMMANDS, "mesh": SCENE_COMMANDS, "fur": SCENE_COMMANDS,
    "materials": _IMAGE, "lighting": _IMAGE, "camera": _IMAGE,
    "groundtruth": ("gt", "study", "tune"),
    "prt": ("study", "tune"),
}
_KEY_READERS = {
    "scene.description": (),
    "groundtruth.mode": ("gt",),
    "prt.sh_bands": ("precompute", "render:points", "study", "tune"),
    "prt.samples": ("precompute", "render:points", "study", "tune"),
    "prt.tau": ("precompute", "render:points", "study", "tune"),
    "prt.seed": ("precompute", "render:points", "study", "tune"),
    "prt.subset": ("precompute", "study", "tune"),
    "prt.poly_order": ("precompute", "study", "tune"),
    "prt.transfer_at": ("render", "study", "tune"),
    "prt.pixel_samples": ("render", "study", "tune"),
    "prt.window": ("render", "study", "tune"),
}
_NOT_READ_WHY = {
    "scene.description": "it is shown by `furprt scenes`; no command's output depends on it",
    "groundtruth.mode": "study and tune compare with both modes (study --modes chooses)",
}


def readers(key: str) -> tuple[str, ...]:
    """The commands that read scene key ``'section.key'`` (``render:points``: render in points mode)."""
    sec = key.partition(".")[0]
    return _KEY_READERS.get(key, _SECTION_READERS.get(sec, ()))


def reads(command: str, key: str, *, transfer_at: str = "vertices") -> bool:
    """Whether ``command`` (in the given render mode) reads scene key ``key``."""
    r = readers(key)
    return command in r or (command == "render" and transfer_at == "points" and "render:points" in r)


def check_overrides_read(command: str, keys, *, transfer_at: str = "vertices") -> None:
    """Refuse overrides of keys ``command`` does not read (SpecError naming the key and its readers)."""
    for key in keys:
        if not reads(command, key, transfer_at=transfer_at):
            who = ", ".join(r.replace("render:points", "render --transfer-at points") for r in readers(key)) or "none"
            why = _NOT_READ_WHY.get(key, "")
            raise SpecError(f"override {key!r}: `furprt {command}` does not read it"
                            + (f" ({why})" if why else "") + f"; it is read by: {who}")


def _where(source: str, key: str) -> str:
    return f"{source}: key '{key}'"


def _number(v, source, key, integer=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SpecError(f"{_where(source, key)}: expected {'an integer' if integer else 'a number'}, got {v!r}")
    if integer and not isinstance(v, int):
        if float(v).is_integer():
            return int(v)
        raise SpecError(f"{_where(source, key)}: expected an integer, got {v!r}")
    if not integer and not math.isfinite(float(v)):
        raise SpecError(f"{_where(source, key)}: expected a finite number, got {v!r}")
    return int(v) if integer else float(v)


def _check_range(x, f: Field, source, key):
    if f.lo is not None and (x < f.lo or (f.lo_open and x == f.lo)):
        raise SpecError(f"{_where(source, key)}: expected a value {'>' if f.lo_open else '>='} {f.lo}"
                        f"{'' if f.hi is None else f' and <= {f.hi}'}, got {x!r}")
    if f.hi is not None and x > f.hi:
        raise SpecError(f"{_where(source, key)}: expected a value <= {f.hi}, got {x!r}")


def _vec(v, n, source, key, integer=False):
    if not isinstance(v, (list, tuple)) or len(v) != n:
        hint = None
        if isinstance(v, str) and "," in v:       # `--set camera.resolution=32,32`: a bare comma list is a string
            parts = [x.strip() for x in v.split(",")]
            hint = (f"values are TOML and a list needs brackets: write [{', '.join(parts)}] "
                    f"(--set {key}=[{','.join(parts)}]; in a scene file {key.partition('.')[2]} = [{', '.join(parts)}])")
        raise SpecError(f"{_where(source, key)}: expected a list of {n} numbers, got {v!r}", hint=hint)
    return [_number(x, source, key, integer) for x in v]


def _coerce(f: Field, v, source, key, base_dir: Path):
    if v is None:
        if f.optional:
            return None
        raise SpecError(f"{_where(source, key)}: a value is required")
    k = f.kind
    if k == "int":
        x = _number(v, source, key, integer=True); _check_range(x, f, source, key); return x
    if k == "float":
        x = _number(v, source, key); _check_range(x, f, source, key); return x
    if k == "bool":
        if not isinstance(v, bool):
            raise SpecError(f"{_where(source, key)}: expected true or false, got {v!r}")
        return v
    if k == "str":
        if not isinstance(v, str):
            raise SpecError(f"{_where(source, key)}: expected a string, got {v!r}")
        if f.choices and v not in f.choices:
            raise SpecError(f"{_where(source, key)}: expected one of {', '.join(map(repr, f.choices))}, got {v!r}")
        return v
    if k == "data":
        if not isinstance(v, str) or not v:
            raise SpecError(f"{_where(source, key)}: expected a data registry key or a file path, got {v!r}")
        from ..data import is_key
        if is_key(v):
            return v
        p = Path(os.path.expanduser(v))
        if not p.is_absolute():
            p = (base_dir / p)
        return str(p.resolve())
    if k == "vec3":
        x = _vec(v, 3, source, key)
        if key.endswith("up") or key.endswith("sun_direction"):
            if sum(c * c for c in x) == 0:
                raise SpecError(f"{_where(source, key)}: expected a non-zero vector, got {v!r}")
        return x
    if k == "vec2i":
        x = _vec(v, 2, source, key, integer=True)
        if not all(1 <= c <= 8192 for c in x):
            raise SpecError(f"{_where(source, key)}: expected two integers in 1..8192, got {v!r}")
        return x
    if k in ("rgb", "rgb_any"):
        x = _vec(v, 3, source, key)
        if k == "rgb" and not all(0 <= c <= 1 for c in x):
            raise SpecError(f"{_where(source, key)}: expected three reflectances in [0, 1], got {v!r}")
        if k == "rgb_any" and not all(c >= 0 for c in x):
            raise SpecError(f"{_where(source, key)}: expected three non-negative values, got {v!r}")
        return x
    if k == "rgb_or_list":
        if isinstance(v, (list, tuple)) and v and isinstance(v[0], (list, tuple)):
            return [_coerce(Field("rgb", None, ""), c, source, key, base_dir) for c in v]
        return _coerce(Field("rgb", None, ""), v, source, key, base_dir)
    if k == "intlist":
        return parse_subset(v, None, where=_where(source, key))
    raise AssertionError(k)


def parse_subset(value, K: int | None = None, *, where: str = "subset") -> list[int] | None:
    """The one parser of a layer subset: 1-based layer numbers, sorted; None means all layers.

    Accepts ``None``, ``"all"``, ``"1,4,7"`` or a list of integers. With ``K``, checks that the
    layers are in 1..K. Raises SpecError naming ``where`` otherwise.

    >>> parse_subset("16,1, 4"), parse_subset("all"), format_subset([1, 4, 16])
    ([1, 4, 16], None, '1,4,16')
    """
    if value is None or (isinstance(value, str) and value.strip().lower() == "all"):
        return None
    if isinstance(value, str):
        try:
            value = [int(s) for s in value.replace(";", ",").split(",") if s.strip()]
        except ValueError:
            raise SpecError(f"{where}: expected a comma-separated list of layer numbers or 'all', got {value!r}") from None
    if not isinstance(value, (list, tuple)) or not value:
        raise SpecError(f"{where}: expected a non-empty list of layer numbers or 'all', got {value!r}")
    sub = [_number(c, where, "subset", integer=True) if not isinstance(c, int) or isinstance(c, bool) else c
           for c in value]
    if len(set(sub)) != len(sub):
        raise SpecError(f"{where}: repeated layers in {sorted(sub)}")
    bad = [x for x in sub if not 1 <= x <= (K or x)]
    if bad:
        rng = f"1..{K}" if K is not None else "from 1"
        raise SpecError(f"{where}: layers are numbered {rng} (1 = skin), got {bad}")
    return sorted(sub)


def format_subset(sub) -> str:
    """Canonical text of a subset: 'all' or '1,4,7'."""
    return "all" if sub is None else ",".join(str(int(x)) for x in sub)


def coerce_value(section: str, key: str, value, source: str = "value"):
    """Validate one value as the schema's ``section.key`` (type, range, choices)."""
    if section not in SCHEMA or key not in SCHEMA[section]:
        raise SpecError(f"{source}: unknown key '{section}.{key}'")
    return _coerce(SCHEMA[section][key], value, source, f"{section}.{key}", Path.cwd())


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``section.key=value`` (value in TOML syntax; bare words are strings)."""
    if "=" not in text:
        raise SpecError(f"override {text!r}: expected SECTION.KEY=VALUE")
    key, raw = text.split("=", 1)
    key = key.strip()
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key, value


class Scene:
    """A validated scene: ``scene.fur.alpha`` style access, plus ``data`` (plain dict)."""

    def __init__(self, data: dict, source: str, source_name: str | None = None):
        self.data = data
        self.source = source
        #: the name or path the scene was loaded by (what a study row records)
        self.source_name = source_name or source

    def __getattr__(self, section):
        data = self.__dict__.get("data")
        if data is None or section not in data:
            raise AttributeError(section)
        return _Section(data[section])

    @property
    def name(self) -> str:
        return self.data["scene"]["name"]

    @property
    def layer_heights(self) -> list[float]:
        K, H = self.data["fur"]["layers"], self.data["fur"]["length"]
        return [k * H / K for k in range(K)]

    def with_overrides(self, overrides: dict[str, Any] | None = None, **sections) -> "Scene":
        """A new scene with ``{'fur.alpha': 5}`` style overrides applied and re-validated."""
        raw = copy.deepcopy(self.data)
        for key, value in (overrides or {}).items():
            sec, _, k = key.partition(".")
            raw.setdefault(sec, {})[k] = value
        for sec, vals in sections.items():
            raw.setdefault(sec, {}).update(vals)
        # paths in a validated scene are already absolute, so the base folder is never used
        out = _validate(raw, self.source + " (with overrides)", Path.cwd())
        out.source_name = self.source_name
        return out

    def file(self, name: str) -> str:
        """Path of the data file a key such as ``'mesh.path'`` names: a registry key is fetched
        (and verified) through :mod:`furprt.data`, a path is returned as it is."""
        sec, _, k = name.partition(".")
        v = self.data[sec][k]
        if v is None:
            raise SpecError(f"{self.source}: key '{name}' is not set")
        from ..data import fetch, is_key
        return str(fetch(v)) if is_key(v) else v

    def data_keys(self) -> dict[str, str]:
        """``{'mesh.path': 'stanford-bunny', ...}``: the registry keys this scene uses (where they apply)."""
        from ..data import is_key
        out = {}
        if self.data["mesh"]["kind"] == "file" and is_key(self.data["mesh"]["path"]):
            out["mesh.path"] = self.data["mesh"]["path"]
        if self.data["lighting"]["kind"] == "envmap" and is_key(self.data["lighting"]["path"]):
            out["lighting.path"] = self.data["lighting"]["path"]
        return out

    def hash(self, keys: tuple[str, ...] | None = None) -> str:
        """Content hash of the scene (or of some sections), including referenced files' bytes
        (a registry key contributes its registered SHA-256, so no file need be present)."""
        from ..data import entry, is_key
        from ..io import file_digest
        d = {k: v for k, v in self.data.items() if keys is None or k in keys}
        files = {}
        for sec, fields in SCHEMA.items():
            if keys is not None and sec not in keys:
                continue
            for k, f in fields.items():
                if f.kind == "data" and d.get(sec, {}).get(k):
                    p = d[sec][k]
                    if is_key(p):
                        files[f"{sec}.{k}"] = entry(p).sha256
                    else:
                        files[f"{sec}.{k}"] = file_digest(p) if os.path.isfile(p) else "missing"
        blob = json.dumps({"spec": d, "files": files}, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def to_dict(self) -> dict:
        return copy.deepcopy(self.data)


class _Section:
    def __init__(self, d):
        self._d = d

    def __getattr__(self, k):
        try:
            return self._d[k]
        except KeyError:
            raise AttributeError(k) from None


def _validate(raw: dict, source: str, base_dir: Path) -> Scene:
    if not isinstance(raw, dict):
        raise SpecError(f"{source}: expected a table of sections")
    out: dict[str, dict] = {}
    for sec in raw:
        if sec not in SCHEMA:
            raise SpecError(f"{source}: unknown section '{sec}'; valid sections: {', '.join(SCHEMA)}")
        if not isinstance(raw[sec], dict):
            raise SpecError(f"{source}: section '{sec}' must be a table")
        for k in raw[sec]:
            if k not in SCHEMA[sec]:
                raise SpecError(f"{source}: unknown key '{sec}.{k}'; valid keys in [{sec}]: {', '.join(SCHEMA[sec])}")
    for sec, fields in SCHEMA.items():
        given = raw.get(sec, {})
        out[sec] = {}
        for k, f in fields.items():
            v = given.get(k, f.default)
            out[sec][k] = _coerce(f, v, source, f"{sec}.{k}", base_dir)
    # cross-field checks
    m, fur, mat, light = out["mesh"], out["fur"], out["materials"], out["lighting"]
    if m["kind"] == "file" and not m["path"]:
        raise SpecError(f"{source}: key 'mesh.path': required when mesh.kind = 'file'")
    if m["kind"] == "file" and not _is_key(m["path"]) and not os.path.isfile(m["path"]):
        raise SpecError(f"{source}: key 'mesh.path': file not found: {m['path']} (nor a data registry key: "
                        f"{_keys()})")
    if light["kind"] == "envmap" and not light["path"]:
        raise SpecError(f"{source}: key 'lighting.path': required when lighting.kind = 'envmap'")
    if light["kind"] == "envmap" and not _is_key(light["path"]) and not os.path.isfile(light["path"]):
        raise SpecError(f"{source}: key 'lighting.path': file not found: {light['path']} (nor a data registry key: "
                        f"{_keys()})")
    K = fur["layers"]
    fa = mat["fur_albedo"]
    if isinstance(fa[0], list):
        if len(fa) != K:
            raise SpecError(f"{source}: key 'materials.fur_albedo': expected one RGB per layer "
                            f"({K} for fur.layers = {K}), got {len(fa)}")
        if mat["fur_albedo_tip"] is not None:
            raise SpecError(f"{source}: key 'materials.fur_albedo_tip': not allowed with a per-layer fur_albedo list")
    if fur["pattern"] == "hairs":
        # one hair per jittered grid cell, hairs must not overlap a cell boundary
        cell = (2.0 * fur["radius"] / fur["density"]) ** (1.0 / 3.0)
        if cell < 2.5 * fur["radius"]:
            dmax = 2.0 * fur["radius"] / (2.5 * fur["radius"]) ** 3
            raise SpecError(f"{source}: key 'fur.density': {fur['density']} hairs per unit area is too dense for "
                            f"fur.radius = {fur['radius']} (hairs would overlap); expected at most {dmax:.4g}")
    # the subset's range (1..K) is checked where it is used (precompute, study, tune): a command that does
    # not read prt.subset (gt, render) must accept a scene whose fur.layers was overridden
    out["prt"]["subset"] = parse_subset(out["prt"]["subset"], None, where=f"{source}: key 'prt.subset'")
    cam = out["camera"]
    if cam["origin"] == cam["target"]:
        raise SpecError(f"{source}: key 'camera.target': must differ from camera.origin")
    return Scene(out, source)


def _is_key(v) -> bool:
    from ..data import is_key
    return is_key(v)


def _keys() -> str:
    from ..data import REGISTRY
    return ", ".join(sorted(REGISTRY))


def scene_names() -> list[str]:
    """Names of the built-in scenes.

    Returns
    -------
    list of str
        Sorted names of the TOML files in the package data ``furprt.scenes`` (``scenes/`` in
        the repository), each loadable with :func:`load_scene`.

    Raises
    ------
    SpecError
        The package data is missing (an incomplete installation; exit 2).

    Examples
    --------
    >>> from furprt.model.spec import scene_names
    >>> scene_names()
    ['bunny-1000', 'plane-121', 'sphere']
    """
    names = sorted(p.name[:-5] for p in _scenes_dir().iterdir() if p.name.endswith(".toml"))
    if not names:
        raise SpecError("the package data 'furprt.scenes' holds no scene files (*.toml): this installation of furprt "
                        "is incomplete; reinstall it (pip install --force-reinstall furprt)")
    return names


def scene_file(name: str):
    """The TOML text source of a built-in scene, as an importlib.resources Traversable."""
    return _scenes_dir() / f"{name}.toml"


def load_scene(name_or_path: str, overrides: dict[str, Any] | list[str] | None = None) -> Scene:
    """Load a scene by name or path, apply overrides, and validate it.

    Parameters
    ----------
    name_or_path : str
        A built-in scene name (:func:`scene_names`) or the path of a scene TOML file. Relative
        data paths in a file are relative to that file; a data field may also hold a registry
        key (:mod:`furprt.data`), fetched only when the file is needed.
    overrides : dict or list of str, optional
        ``{'fur.alpha': 20, 'camera.resolution': [32, 32]}`` or ``['fur.alpha=20']`` (values in
        TOML syntax). Units as in the schema: lengths in scene units, angles in degrees,
        colours linear RGB; a relative path given here is relative to the working folder.

    Returns
    -------
    Scene
        The validated scene: sections as attributes (``scene.fur.alpha``), ``hash()``,
        ``with_overrides()``, ``file('mesh.path')``, ``data_keys()``.

    Raises
    ------
    SpecError
        Unknown scene, invalid TOML, unknown section or key, a value out of range, a missing
        file (the message names the file, the key and what was expected; exit 2).

    Examples
    --------
    >>> from furprt import load_scene
    >>> s = load_scene("sphere", {"fur.alpha": 10})
    >>> s.fur.alpha, s.fur.layers
    (10.0, 16)
    >>> load_scene("plane-121", ["camera.resolution=[16, 16]"]).camera.resolution
    [16, 16]
    >>> load_scene("plane-121").data_keys()
    {'lighting.path': 'kerner-parking-lot'}
    >>> load_scene("sphere", {"fur.alpha": -1})
    Traceback (most recent call last):
    ...
    furprt.errors.SpecError: scene 'sphere': key 'fur.alpha': expected a value >= 0, got -1.0
    """
    p = Path(name_or_path)
    builtin = False
    if not p.suffix and not p.exists():
        if name_or_path in scene_names():
            p, builtin = scene_file(name_or_path), True
    if not p.is_file():
        raise SpecError(f"scene {name_or_path!r}: no such file; built-in scenes: {', '.join(scene_names())}")
    from ..io import read_toml
    raw = read_toml(p, "scene file")
    source = f"scene '{name_or_path}'" if builtin else str(p)
    base_dir = Path.cwd() if builtin else p.parent
    if isinstance(overrides, list):
        overrides = dict(parse_override(o) for o in overrides)
    for key, value in (overrides or {}).items():
        sec, dot, k = key.partition(".")
        if not dot or not k:
            raise SpecError(f"override {key!r}: expected SECTION.KEY")
        if sec not in SCHEMA:
            raise SpecError(f"override {key!r}: unknown section '{sec}'; valid sections: {', '.join(SCHEMA)}")
        if k not in SCHEMA[sec]:
            raise SpecError(f"override {key!r}: unknown key; valid keys in [{sec}]: {', '.join(SCHEMA[sec])}")
        if isinstance(value, str) and SCHEMA[sec][k].kind == "data" and not _is_key(value):
            value = str(Path(os.path.expanduser(value)).resolve())  # CLI paths are relative to the cwd
        raw.setdefault(sec, {})[k] = value
    out = _validate(raw, source, base_dir)
    out.source_name = str(name_or_path)
    return out
