"""Validation of a whole scene: every key read through the schema, then the checks across keys.

:func:`validate` is the one place where a scene's values are checked and defaulted; the loader
(:func:`furprt.model.spec.load_scene`) and :meth:`Scene.with_overrides
<furprt.model.spec.Scene.with_overrides>` both go through it, and nothing downstream checks a
scene value again.
"""
from __future__ import annotations

import os
from pathlib import Path

from ...errors import SpecError
from .schema import SCHEMA
from .values import Where, coerce, parse_subset

__all__ = ["validate"]


def validate(raw: dict, source: str, base_dir: Path) -> dict:
    """The validated data of a scene: every schema key, defaulted, coerced and cross-checked.

    Parameters
    ----------
    raw : dict
        ``{section: {key: value}}`` as read from TOML (with any overrides applied).
    source : str
        What a refusal names (the scene file, or ``"scene 'sphere'"``).
    base_dir : pathlib.Path
        The folder relative data paths are relative to.

    Returns
    -------
    dict
        ``{section: {key: value}}`` with every key of :data:`SCHEMA` present.

    Raises
    ------
    SpecError
        An unknown section or key, a value out of range, a missing file, or keys that
        contradict each other (naming the key and what was expected).

    Examples
    --------
    >>> from pathlib import Path
    >>> d = validate({"fur": {"alpha": 5}}, "example", Path("."))
    >>> d["fur"]["alpha"], d["fur"]["layers"]
    (5.0, 16)
    >>> validate({"fur": {"alfa": 5}}, "example", Path("."))
    Traceback (most recent call last):
    ...
    furprt.errors.SpecError: example: unknown key 'fur.alfa'; valid keys in [fur]: layers, length, ...
    """
    _check_names(raw, source)
    out: dict[str, dict] = {}
    for sec, fields in SCHEMA.items():
        given = raw.get(sec, {})
        out[sec] = {k: coerce(f, given.get(k, f.default), Where(source, f"{sec}.{k}", base_dir))
                    for k, f in fields.items()}
    _check_files(out, source)
    _check_fur_albedo(out, source)
    _check_hair_density(out["fur"], source)
    _check_tilt(out["lighting"], source)
    # the subset's range (1..K) is checked where it is used (precompute, study, tune): a command that does
    # not read prt.subset (gt, render) must accept a scene whose fur.layers was overridden
    out["prt"]["subset"] = parse_subset(out["prt"]["subset"], None, where=f"{source}: key 'prt.subset'")
    cam = out["camera"]
    if cam["origin"] == cam["target"]:
        raise SpecError(f"{source}: key 'camera.target': must differ from camera.origin")
    return out


def _check_names(raw, source: str) -> None:
    """Refuse anything but a table of known sections holding known keys."""
    if not isinstance(raw, dict):
        raise SpecError(f"{source}: expected a table of sections")
    for sec in raw:
        if sec not in SCHEMA:
            raise SpecError(f"{source}: unknown section '{sec}'; valid sections: {', '.join(SCHEMA)}")
        if not isinstance(raw[sec], dict):
            raise SpecError(f"{source}: section '{sec}' must be a table")
        for k in raw[sec]:
            if k not in SCHEMA[sec]:
                raise SpecError(f"{source}: unknown key '{sec}.{k}'; valid keys in [{sec}]: {', '.join(SCHEMA[sec])}")


def _check_files(out: dict, source: str) -> None:
    """The mesh file of ``mesh.kind = 'file'`` and the map of ``lighting.kind = 'envmap'``: given,
    and a registry key or an existing file."""
    from ...data import REGISTRY, is_key
    for sec, kind in (("mesh", "file"), ("lighting", "envmap")):
        d = out[sec]
        if d["kind"] != kind:
            continue
        if not d["path"]:
            raise SpecError(f"{source}: key '{sec}.path': required when {sec}.kind = '{kind}'")
        if not is_key(d["path"]) and not os.path.isfile(d["path"]):
            raise SpecError(f"{source}: key '{sec}.path': file not found: {d['path']} (nor a data registry key: "
                            f"{', '.join(sorted(REGISTRY))})")


def _check_fur_albedo(out: dict, source: str) -> None:
    """A per-layer ``materials.fur_albedo`` has one RGB per layer and no ``fur_albedo_tip``."""
    K, mat = out["fur"]["layers"], out["materials"]
    fa = mat["fur_albedo"]
    if isinstance(fa[0], list):
        if len(fa) != K:
            raise SpecError(f"{source}: key 'materials.fur_albedo': expected one RGB per layer "
                            f"({K} for fur.layers = {K}), got {len(fa)}")
        if mat["fur_albedo_tip"] is not None:
            raise SpecError(f"{source}: key 'materials.fur_albedo_tip': not allowed with a per-layer fur_albedo list")


def _check_hair_density(fur: dict, source: str) -> None:
    """The 'hairs' pattern puts one hair per jittered grid cell: hairs must not overlap a cell boundary."""
    if fur["pattern"] != "hairs":
        return
    cell = (2.0 * fur["radius"] / fur["density"]) ** (1.0 / 3.0)
    if cell < 2.5 * fur["radius"]:
        dmax = 2.0 * fur["radius"] / (2.5 * fur["radius"]) ** 3
        raise SpecError(f"{source}: key 'fur.density': {fur['density']} hairs per unit area is too dense for "
                        f"fur.radius = {fur['radius']} (hairs would overlap); expected at most {dmax:.4g}")


def _check_tilt(lighting: dict, source: str) -> None:
    """``lighting.tilt`` turns a map (or a constant, unchanged); a sky has a horizon and is not tilted."""
    if lighting["tilt"] != 0 and lighting["kind"] == "sunsky":
        raise SpecError(f"{source}: key 'lighting.tilt': {lighting['tilt']} degrees is not allowed with lighting.kind "
                        f"= 'sunsky' (its sky keeps its horizon; turn it with lighting.rotation or move "
                        f"lighting.sun_direction); expected 0 or lighting.kind = 'envmap'")
