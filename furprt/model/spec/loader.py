"""The loader: a scene by name or path, with command-line overrides, validated once.

Built-in scenes are the package data ``furprt.scenes`` (``scenes/`` in the repository).
"""
from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

from ...errors import SpecError
from ...io import read_toml
from .scene import Scene
from .schema import SCHEMA
from .validate import validate

__all__ = ["load_scene", "scene_names", "scene_file", "parse_override"]


def _scenes_dir():
    """The built-in scenes: package data of ``furprt.scenes`` (read through importlib.resources)."""
    from importlib.resources import files
    try:
        return files("furprt.scenes")
    except ModuleNotFoundError:
        raise SpecError("the package data 'furprt.scenes' is missing: this installation of furprt is "
                        "incomplete; reinstall it (pip install --force-reinstall furprt)") from None


def parse_override(text: str) -> tuple[str, Any]:
    """Parse one command-line override, ``section.key=value``.

    Parameters
    ----------
    text : str
        ``SECTION.KEY=VALUE``, the value in TOML syntax (a bare word is a string).

    Returns
    -------
    tuple
        ``(key, value)``; the key is checked against the schema when the override is applied.

    Raises
    ------
    SpecError
        No ``=`` in ``text``.

    Examples
    --------
    >>> parse_override("camera.resolution=[16, 16]"), parse_override("prt.tau=traced")
    (('camera.resolution', [16, 16]), ('prt.tau', 'traced'))
    """
    if "=" not in text:
        raise SpecError(f"override {text!r}: expected SECTION.KEY=VALUE")
    key, raw = text.split("=", 1)
    key = key.strip()
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key, value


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
    """The TOML source of a built-in scene.

    Parameters
    ----------
    name : str
        A name of :func:`scene_names`.

    Returns
    -------
    importlib.resources.abc.Traversable
        The scene file in the package data (it need not exist: see :func:`load_scene`).

    Examples
    --------
    >>> scene_file("sphere").name
    'sphere.toml'
    """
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
    p, builtin = _locate(name_or_path)
    raw = read_toml(p, "scene file")
    source = f"scene '{name_or_path}'" if builtin else str(p)
    base_dir = Path.cwd() if builtin else p.parent
    if isinstance(overrides, list):
        overrides = dict(parse_override(o) for o in overrides)
    _apply_overrides(raw, overrides or {})
    return Scene(validate(raw, source, base_dir), source, str(name_or_path))


def _locate(name_or_path: str):
    """``(file, is_builtin)``: a built-in scene's resource, or the path of a scene file."""
    p = Path(name_or_path)
    builtin = False
    if not p.suffix and not p.exists():
        if name_or_path in scene_names():
            p, builtin = scene_file(name_or_path), True
    if not p.is_file():
        raise SpecError(f"scene {name_or_path!r}: no such file; built-in scenes: {', '.join(scene_names())}")
    return p, builtin


def _apply_overrides(raw: dict, overrides: dict) -> None:
    """Set ``{'section.key': value}`` in the raw scene table, refusing unknown keys; a data path
    given here (not a registry key) is relative to the working folder."""
    from ...data import is_key
    for key, value in overrides.items():
        sec, dot, k = key.partition(".")
        if not dot or not k:
            raise SpecError(f"override {key!r}: expected SECTION.KEY")
        if sec not in SCHEMA:
            raise SpecError(f"override {key!r}: unknown section '{sec}'; valid sections: {', '.join(SCHEMA)}")
        if k not in SCHEMA[sec]:
            raise SpecError(f"override {key!r}: unknown key; valid keys in [{sec}]: {', '.join(SCHEMA[sec])}")
        if isinstance(value, str) and SCHEMA[sec][k].kind == "data" and not is_key(value):
            value = str(Path(os.path.expanduser(value)).resolve())  # CLI paths are relative to the cwd
        raw.setdefault(sec, {})[k] = value
