"""Build the Mitsuba ground-truth scene from a furprt scene spec (the single source of truth)."""
from __future__ import annotations


from furprt.model.camera import sensor_dict
from furprt.model.geometry import FurGeometry, build_geometry
from furprt.jit import mi
from furprt.model.lighting import Lighting

from . import integrator as _integrator  # noqa: F401  (registers 'momentrgb')
from furprt.model.optics import albedo_table

from .bsdf import FurBSDF

__all__ = ["integrator_dict", "build_mitsuba_scene", "MODES"]

MODES = ("direct", "full")


def integrator_dict(mode: str, max_depth: int = 64) -> dict:
    """'direct': volpath with max_depth 2 (null passes are not counted as bounces, and shadow
    rays walk through null components, see NOTES.md): single scattering of the environment
    light attenuated through the shells and blocked by the skin. 'full': all bounces. Emitters seen directly (also through the fur) are hidden: the background is
    black in both renderers, and the fur at the silhouette composites over black."""
    if mode not in MODES:
        from furprt.errors import ParameterError
        raise ParameterError(f"mode {mode!r}: expected one of {', '.join(MODES)}")
    depth = 2 if mode == "direct" else max_depth
    return {"type": "momentrgb", "nested": {"type": "volpath", "max_depth": depth, "rr_depth": max(depth, 5),
                                            "hide_emitters": True}}


def build_mitsuba_scene(scene, mode: str, spp: int, geometry: FurGeometry | None = None,
                        lighting: Lighting | None = None, resolution=None):
    g = geometry or build_geometry(scene)
    light = lighting or Lighting.from_scene(scene)
    skin_bsdf = mi.load_dict({"type": "diffuse", "reflectance": {"type": "rgb", "value": list(scene.materials.skin_albedo)}})
    d = {
        "type": "scene",
        "integrator": integrator_dict(mode, scene.groundtruth.max_depth),
        "sensor": sensor_dict(scene, spp, resolution),
        "emitter": light.emitter_dict(),
        "skin": g.mitsuba_skin(bsdf=skin_bsdf),
    }
    if g.K > 1 and len(g.T):
        bsdf = FurBSDF(mi.Properties(), geometry=g, albedo=albedo_table(scene))
        fur = g.mitsuba_fur(bsdf=bsdf)
        bsdf.mesh = fur
        d["fur"] = fur
    return mi.load_dict(d), g
