"""Scene specifications: TOML files in ``scenes/``, validated, with command-line overrides.

A scene is the single source of truth for the mesh, the fur (shells, fins, hair pattern),
the materials, the lighting, the camera, the ground-truth settings and the method's default
parameters. Both the Dr.Jit method and the Mitsuba ground truth are built from it.

Conventions: lengths are in scene units; angles in **degrees**; colours are **linear** RGB
reflectances in [0, 1]; the up axis is +y and lighting rotation turns about it (lighting tilt, about +x). Layers are
numbered as in the paper, 1..K, where layer 1 is the skin (height 0) and layer k sits at
height (k-1) * length / K.

The package: :mod:`~furprt.model.spec.schema` (``SCHEMA``: every key, its kind, default and
range), :mod:`~furprt.model.spec.values` (``COERCERS``: how a value of each kind is read),
:mod:`~furprt.model.spec.validate` (a whole scene, with the checks across keys),
:mod:`~furprt.model.spec.scene` (``Scene``) and :mod:`~furprt.model.spec.loader`
(``load_scene``). Which command reads which key is the CLI's concern
(:mod:`furprt.cli.scene_keys`).

>>> from furprt.model.spec import load_scene
>>> load_scene("sphere").fur.alpha
25.0
"""
from __future__ import annotations

from .loader import load_scene, parse_override, scene_file, scene_names
from .scene import Scene
from .schema import SCHEMA, Field
from .values import COERCERS, coerce_value, format_subset, parse_subset

__all__ = ["SCHEMA", "Field", "COERCERS", "Scene", "load_scene", "scene_names", "scene_file", "parse_override",
           "parse_subset", "format_subset", "coerce_value"]
