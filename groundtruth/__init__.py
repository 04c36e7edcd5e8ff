"""Mitsuba 3 ground truth of the layered translucent fur shells (see ``render.py``; the
``furprt`` integrator is ``furpath.py``, Mitsuba's ``volpath`` the cross-check)."""
from .render import GroundTruth, Moments, gt_cache_key, render_groundtruth, render_moments

__all__ = ["GroundTruth", "Moments", "render_groundtruth", "render_moments", "gt_cache_key"]
