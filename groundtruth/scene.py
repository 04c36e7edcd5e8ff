"""Build the Mitsuba ground-truth scene from a furprt scene spec (the single source of truth).

Two integrators render it (``groundtruth.integrator``):

* ``'furprt'`` (default, ``furpath.py``): continues rays through shell crossings along the ray,
  shadow rays multiply the shells' null transmission, one scattering vertex per segment chosen
  by its expected contribution; writes a coverage AOV.
* ``'volpath'``: Mitsuba's own volumetric path tracer, kept as an independent cross-check
  (null passes are not counted as bounces and its shadow rays walk through null components,
  see NOTES.md; it offsets every continuation along the surface normal, which biases the
  silhouette at grazing incidence).

Modes: ``'direct'`` (single scattering of the environment light attenuated through the shells
and blocked by the skin: volpath's max_depth 2) and ``'full'`` (all bounces up to
``groundtruth.max_depth`` segments). Emitters seen directly (also through the fur) are hidden:
the background is black in both renderers, and the fur at the silhouette composites over black.
"""
from __future__ import annotations

from furprt.errors import ParameterError
from furprt.jit import mi
from furprt.model.camera import sensor_dict
from furprt.model.geometry import FurGeometry, build_geometry
from furprt.model.lighting import Lighting
from furprt.model.optics import RAY_EPS, albedo_table

from . import furpath as _furpath  # noqa: F401  (registers 'furprt')
from . import integrator as _integrator  # noqa: F401  (registers 'momentrgb')
from .bsdf import FurBSDF
from .furpath import DEFAULT_ESTIMATOR, ESTIMATORS, MAX_CROSSINGS, MODES

__all__ = ["integrator_dict", "build_mitsuba_scene", "resolve_estimator", "MODES", "INTEGRATORS", "ESTIMATORS",
           "ESTIMATOR_CHOICES", "DEFAULT_ESTIMATOR", "check_choice"]

INTEGRATORS = ("furprt", "volpath")
#: What ``groundtruth.estimator``, ``--estimator`` and ``estimator=`` accept: 'auto' is the mode's own.
ESTIMATOR_CHOICES = ("auto",) + ESTIMATORS


def check_choice(what: str, value, choices) -> str:
    """``value`` if it is one of ``choices``, else a ParameterError naming both.

    Parameters
    ----------
    what : str
        The parameter's name in the message.
    value : Any
    choices : sequence

    Returns
    -------
    Any
        ``value``.

    Examples
    --------
    >>> check_choice("mode", "full", MODES)
    'full'
    >>> check_choice("mode", "fast", MODES)
    Traceback (most recent call last):
    ...
    furprt.errors.ParameterError: mode 'fast': expected one of 'direct', 'full'
    """
    if value not in choices:
        raise ParameterError(f"{what} {value!r}: expected one of {', '.join(map(repr, choices))}")
    return value


def resolve_estimator(scene, mode: str, integrator: str = "furprt", estimator: str | None = None) -> str | None:
    """The estimator a ground truth of ``scene`` uses: a name of ``ESTIMATORS``, or None for 'volpath'.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
        Its ``groundtruth.estimator`` is used when ``estimator`` is None ('furprt' only:
        'volpath' ignores the key).
    mode : {'direct', 'full'}
    integrator : {'furprt', 'volpath'}
    estimator : str, optional
        One of ``ESTIMATOR_CHOICES``; 'auto' is ``DEFAULT_ESTIMATOR[mode]``. Naming one for
        'volpath' (other than 'auto') is a ParameterError.

    Returns
    -------
    str or None

    Examples
    --------
    >>> resolve_estimator(scene, "full")                         # doctest: +SKIP
    'select-mix'
    """
    check_choice("mode", mode, MODES)
    check_choice("integrator", integrator, INTEGRATORS)
    if integrator == "volpath":
        if estimator not in (None, "auto"):
            raise ParameterError(f"estimator {estimator!r}: only the 'furprt' integrator has estimators")
        return None
    if estimator is None:
        estimator = scene.data.get("groundtruth", {}).get("estimator", "auto")
    check_choice("estimator", estimator, ESTIMATOR_CHOICES)
    return DEFAULT_ESTIMATOR[mode] if estimator == "auto" else estimator


def integrator_dict(scene, mode: str, integrator: str = "furprt", estimator: str | None = None) -> dict:
    """The Mitsuba integrator (wrapped in ``momentrgb``) rendering ``scene`` in ``mode``.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
        Gives the shell spacing (the continuation offset ``RAY_EPS * length / layers``) and
        ``groundtruth.max_depth`` (full mode).
    mode : {'direct', 'full'}
    integrator : {'furprt', 'volpath'}
    estimator : str, optional
        'furprt' only: one of ``ESTIMATOR_CHOICES`` (default: the scene's
        ``groundtruth.estimator``; see :func:`resolve_estimator`).

    Returns
    -------
    dict
        A ``mi.load_dict`` description; plain data (it is part of the cache key).

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> d = integrator_dict(load_scene("sphere"), "full")
    >>> d["type"], d["nested"]["type"], d["nested"]["estimator"], d["nested"]["max_depth"]
    ('momentrgb', 'furprt', 'select-mix', 64)
    >>> integrator_dict(load_scene("sphere"), "direct", "volpath")["nested"]["type"]
    'volpath'
    """
    est = resolve_estimator(scene, mode, integrator, estimator)
    depth = 2 if mode == "direct" else int(scene.groundtruth.max_depth)
    if integrator == "volpath":
        nested = {"type": "volpath", "max_depth": depth, "rr_depth": max(depth, 5), "hide_emitters": True}
    else:
        spacing = float(scene.fur.length) / int(scene.fur.layers)
        nested = {"type": "furprt", "mode": mode, "estimator": est, "max_depth": depth, "rr_depth": 5,
                  "ray_eps": RAY_EPS * spacing, "max_crossings": MAX_CROSSINGS}
    return {"type": "momentrgb", "nested": nested}


def build_mitsuba_scene(scene, mode: str, spp: int, geometry: FurGeometry | None = None,
                        lighting: Lighting | None = None, resolution=None, *, integrator: str = "furprt",
                        estimator: str | None = None, fur: bool = True, object_rotation=None):
    """The Mitsuba scene of ``scene`` and its geometry.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
    mode : {'direct', 'full'}
    spp : int
        Samples per pixel of the sensor's sampler (``mi.render`` may override it).
    geometry, lighting : optional
        Prebuilt geometry and lighting of ``scene``.
    resolution : (int, int), optional
        Film width and height (default: the scene camera's).
    integrator, estimator : see :func:`integrator_dict`.
    fur : bool
        False: the skin alone, without any fur mesh (the reference of the transparency test).
    object_rotation : (axis, degrees), optional
        Rotate the mesh (skin, shells, fins) rigidly by this rotation
        (:func:`furprt.model.rotation.rotate_geometry`; the fur pattern moves with it, the
        emitter and camera stay); the returned geometry is the rotated one.

    Returns
    -------
    (mi.Scene, FurGeometry)

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> s = load_scene("sphere", {"camera.resolution": [8, 8], "fur.layers": 4, "mesh.resolution": 6})
    >>> ms, g = build_mitsuba_scene(s, "direct", 4)
    >>> sorted(sh.id() for sh in ms.shapes()), g.K
    (['fur', 'skin'], 4)
    """
    g = geometry or build_geometry(scene)
    if object_rotation is not None:
        from furprt.model.rotation import rotate_geometry, rotation_matrix
        g = rotate_geometry(g, rotation_matrix(*object_rotation))
    light = lighting or Lighting.from_scene(scene)
    skin_bsdf = mi.load_dict({"type": "diffuse", "reflectance": {"type": "rgb", "value": list(scene.materials.skin_albedo)}})
    d = {
        "type": "scene",
        "integrator": integrator_dict(scene, mode, integrator, estimator),
        "sensor": sensor_dict(scene, spp, resolution),
        "emitter": light.emitter_dict(),
        "skin": g.mitsuba_skin(bsdf=skin_bsdf),
    }
    if fur and g.K > 1 and len(g.T):
        bsdf = FurBSDF(mi.Properties(), geometry=g, albedo=albedo_table(scene), alpha=scene.fur.alpha)
        fur_mesh = g.mitsuba_fur(bsdf=bsdf)
        bsdf.mesh = fur_mesh
        d["fur"] = fur_mesh
    return mi.load_dict(d), g
