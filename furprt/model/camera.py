"""The camera, defined once: a Mitsuba ``perspective`` sensor used by both renderers.

The ground truth renders through it; the method's relighting renderer asks the same sensor
object for its rays (``sensor.sample_ray``), so the two see exactly the same pixels. The
film uses a box filter (every sample lands in its own pixel), so a pixel value is the mean
over the pixel's square, in both renderers.
"""
from __future__ import annotations

__all__ = ["sensor_dict"]


def sensor_dict(scene, spp: int = 1, resolution=None) -> dict:
    """The Mitsuba sensor of the scene's camera: perspective, horizontal fov, box-filtered film.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
        Its ``[camera]`` section (origin, target, up, fov in degrees, resolution).
    spp : int
        Samples per pixel of the sensor's ``independent`` sampler.
    resolution : (int, int), optional
        Width and height in pixels (default: ``camera.resolution``).

    Returns
    -------
    dict
        For ``mi.load_dict``.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> d = sensor_dict(load_scene("sphere"), resolution=(16, 8))
    >>> d["type"], d["film"]["width"], d["film"]["height"], d["film"]["rfilter"]
    ('perspective', 16, 8, {'type': 'box'})
    """
    from ..jit import mi
    c = scene.camera
    W, H = resolution or c.resolution
    return {
        "type": "perspective",
        "fov": c.fov,
        "fov_axis": "x",
        "near_clip": 1e-3,
        "far_clip": 1e4,
        "to_world": mi.ScalarTransform4f().look_at(origin=c.origin, target=c.target, up=c.up),
        "film": {"type": "hdrfilm", "width": int(W), "height": int(H), "rfilter": {"type": "box"},
                 "pixel_format": "rgb", "sample_border": False},
        "sampler": {"type": "independent", "sample_count": int(spp)},
    }
