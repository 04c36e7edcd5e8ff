"""Mitsuba 3 ground truth of the layered translucent fur shells (see ``render.py``)."""
from .render import GroundTruth, render_groundtruth, gt_cache_key

__all__ = ["GroundTruth", "render_groundtruth", "gt_cache_key"]
