"""furprt: a validation harness for real-time fur rendering (shells + PRT against Mitsuba 3).

The public API is imported lazily, so ``import furprt`` loads neither Dr.Jit nor Mitsuba
and never changes Mitsuba's variant; see :mod:`furprt.jit` for how the variant is chosen.

>>> import furprt
>>> scene = furprt.load_scene("sphere", {"fur.alpha": 10})
>>> scene.fur.alpha
10.0
"""
from __future__ import annotations

from importlib import import_module

try:
    from importlib.metadata import PackageNotFoundError, version as _version
    __version__ = _version("furprt")
except PackageNotFoundError:          # running from a source tree that is not installed
    __version__ = "0+unknown"

__all__ = ["__version__", "set_variant", "load_scene", "Study", "run_study", "write_report", "load_images",
           "scene_names"]

_LAZY = {
    "load_scene": ("furprt.model.spec", "load_scene"),
    "scene_names": ("furprt.model.spec", "scene_names"),
    "Study": ("furprt.reports.study", "Study"),
    "run_study": ("furprt.reports.study", "run_study"),
    "load_images": ("furprt.reports.layout", "load_images"),
    "write_report": ("furprt.reports.html", "write_report"),
}


def set_variant(name: str) -> None:
    """Choose Mitsuba's variant for furprt (``'llvm_ad_rgb'`` or ``'cuda_ad_rgb'``).

    Call it before any computation; it is an error to change the variant after furprt's
    Mitsuba-based modules have been imported with another one.
    """
    import os
    import sys
    from .jit_variants import check_variant_name
    check_variant_name(name)
    if "furprt.jit" in sys.modules:
        cur = sys.modules["furprt.jit"].VARIANT
        if cur != name:
            from .errors import EnvironmentProblem
            raise EnvironmentProblem(f"furprt already runs on Mitsuba variant {cur!r}; set_variant({name!r}) must "
                                     f"come before the first computation (or set FURPRT_VARIANT)")
        return
    os.environ["FURPRT_VARIANT"] = name
    import mitsuba as mi
    if mi.variant() != name:
        mi.set_variant(name)


def __getattr__(name):
    if name in _LAZY:
        mod, attr = _LAZY[name]
        return getattr(import_module(mod), attr)
    raise AttributeError(f"module 'furprt' has no attribute {name!r}")
