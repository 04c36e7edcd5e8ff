"""The validated scene: sections as attributes, its content hash and its data files."""
from __future__ import annotations

import copy
import hashlib
import json
import os
from pathlib import Path
from typing import Any

from ...errors import SpecError
from .schema import SCHEMA
from .validate import validate

__all__ = ["Scene"]


class Scene:
    """A validated scene: ``scene.fur.alpha`` style access, plus ``data`` (plain dict).

    Built by :func:`~furprt.model.spec.load_scene` (or :meth:`with_overrides`); its values have
    been checked and defaulted by the schema, so a reader takes them as they are.

    Parameters
    ----------
    data : dict
        ``{section: {key: value}}``, validated (:func:`furprt.model.spec.validate.validate`).
    source : str
        What messages name: the scene file, or ``"scene 'sphere'"`` for a built-in scene.
    source_name : str, optional
        The name or path the scene was loaded by (what a study row records; default ``source``).

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> s = load_scene("sphere")
    >>> s.name, s.fur.layers, s.source
    ('sphere', 16, "scene 'sphere'")
    >>> s.with_overrides({"fur.alpha": 5}).fur.alpha
    5.0
    """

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
        """The scene's ``scene.name``."""
        return self.data["scene"]["name"]

    @property
    def layer_heights(self) -> list[float]:
        """Height of each layer: layer k (1-based) at (k-1) * fur.length / fur.layers."""
        K, H = self.data["fur"]["layers"], self.data["fur"]["length"]
        return [k * H / K for k in range(K)]

    def with_overrides(self, overrides: dict[str, Any] | None = None, **sections) -> "Scene":
        """A new scene with overrides applied and re-validated.

        Parameters
        ----------
        overrides : dict, optional
            ``{'fur.alpha': 5}`` style values.
        **sections : dict
            Whole-section updates, ``fur={'alpha': 5}``.

        Returns
        -------
        Scene
            The new scene (same ``source_name``; ``source`` says "(with overrides)").

        Examples
        --------
        >>> from furprt.model.spec import load_scene
        >>> load_scene("sphere").with_overrides(camera={"fov": 20}).camera.fov
        20.0
        """
        raw = copy.deepcopy(self.data)
        for key, value in (overrides or {}).items():
            sec, _, k = key.partition(".")
            raw.setdefault(sec, {})[k] = value
        for sec, vals in sections.items():
            raw.setdefault(sec, {}).update(vals)
        # paths in a validated scene are already absolute, so the base folder is never used
        source = self.source + " (with overrides)"
        return Scene(validate(raw, source, Path.cwd()), source, self.source_name)

    def file(self, name: str) -> str:
        """Path of the data file a key such as ``'mesh.path'`` names.

        Parameters
        ----------
        name : str
            A ``data`` key of the schema (``'mesh.path'``, ``'lighting.path'``).

        Returns
        -------
        str
            A registry key fetched (and verified) through :mod:`furprt.data`, or the path as it is.

        Raises
        ------
        SpecError
            The key is not set.

        Examples
        --------
        >>> from furprt.model.spec import load_scene
        >>> load_scene("sphere").file("mesh.path")
        Traceback (most recent call last):
        ...
        furprt.errors.SpecError: scene 'sphere': key 'mesh.path' is not set
        """
        sec, _, k = name.partition(".")
        v = self.data[sec][k]
        if v is None:
            raise SpecError(f"{self.source}: key '{name}' is not set")
        from ...data import fetch, is_key
        return str(fetch(v)) if is_key(v) else v

    def data_keys(self) -> dict[str, str]:
        """The registry keys this scene uses, where they apply.

        Returns
        -------
        dict
            ``{'mesh.path': 'stanford-bunny', ...}``.

        Examples
        --------
        >>> from furprt.model.spec import load_scene
        >>> load_scene("plane-121").data_keys()
        {'lighting.path': 'kerner-parking-lot'}
        """
        from ...data import is_key
        out = {}
        if self.data["mesh"]["kind"] == "file" and is_key(self.data["mesh"]["path"]):
            out["mesh.path"] = self.data["mesh"]["path"]
        if self.data["lighting"]["kind"] == "envmap" and is_key(self.data["lighting"]["path"]):
            out["lighting.path"] = self.data["lighting"]["path"]
        return out

    def hash(self, keys: tuple[str, ...] | None = None) -> str:
        """Content hash of the scene, or of some sections, including referenced files' bytes.

        Parameters
        ----------
        keys : tuple of str, optional
            The sections hashed (default: all).

        Returns
        -------
        str
            16 hex digits of a SHA-256 over the values and the files (a registry key contributes
            its registered SHA-256, so no file need be present).

        Examples
        --------
        >>> from furprt.model.spec import load_scene
        >>> s = load_scene("sphere")
        >>> s.hash() == load_scene("sphere").hash() != s.with_overrides({"fur.alpha": 5}).hash()
        True
        """
        from ...data import entry, is_key
        from ...io import file_digest
        d = {k: v for k, v in self.data.items() if keys is None or k in keys}
        d = _hash_neutral(d)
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
        """A deep copy of the scene's data, ``{section: {key: value}}``."""
        return copy.deepcopy(self.data)


#: Keys added after scenes were first hashed, left out of :meth:`Scene.hash` at this value (their
#: default), so that an old scene keeps its hash (and its caches).
HASH_NEUTRAL = {("prt", "bounces"): 0}


def _hash_neutral(d: dict) -> dict:
    """``d`` without the :data:`HASH_NEUTRAL` keys that hold their neutral value."""
    out = dict(d)
    for (sec, k), v in HASH_NEUTRAL.items():
        if sec in out and k in out[sec] and out[sec][k] == v:
            out[sec] = {kk: vv for kk, vv in out[sec].items() if kk != k}
    return out


class _Section:
    def __init__(self, d):
        self._d = d

    def __getattr__(self, k):
        try:
            return self._d[k]
        except KeyError:
            raise AttributeError(k) from None
