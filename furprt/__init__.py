"""furprt: a validation harness for real-time fur rendering (shells + PRT against Mitsuba 3).

The public API is imported lazily, so ``import furprt`` loads neither Dr.Jit nor Mitsuba
and never changes Mitsuba's variant; see :mod:`furprt.jit` for how the variant is chosen
(:func:`set_variant`, ``FURPRT_VARIANT``, or ``llvm_ad_rgb`` when none is set).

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
           "scene_names", "derivative"]

_LAZY = {
    "load_scene": ("furprt.model.spec", "load_scene"),
    "scene_names": ("furprt.model.spec", "scene_names"),
    "Study": ("furprt.reports.study", "Study"),
    "run_study": ("furprt.reports.run", "run_study"),
    "load_images": ("furprt.reports.layout", "load_images"),
    "write_report": ("furprt.reports.html", "write_report"),
    "derivative": ("furprt.method.derivative", "derivative"),
}


def set_variant(name: str) -> None:
    """Choose the Mitsuba variant furprt computes with, explicitly.

    ``import furprt`` never sets a variant. Without this call, the first computation uses
    ``FURPRT_VARIANT``, else a variant the user already set (if furprt can run on it), else
    ``llvm_ad_rgb``. This call sets Mitsuba's variant to ``name`` (choosing a working libLLVM
    first for an LLVM variant) and must come before furprt's first computation.

    Parameters
    ----------
    name : str
        ``'llvm_ad_rgb'`` (CPU) or ``'cuda_ad_rgb'`` (NVIDIA GPU).

    Returns
    -------
    None

    Raises
    ------
    ParameterError
        ``name`` is not a variant furprt runs on (exit 2).
    EnvironmentProblem
        This Mitsuba lacks the variant, no usable libLLVM was found, or furprt already computes
        with another variant (exit 3).

    Examples
    --------
    >>> import furprt
    >>> furprt.set_variant("scalar_rgb")
    Traceback (most recent call last):
    ...
    furprt.errors.ParameterError: Mitsuba variant 'scalar_rgb': furprt runs on llvm_ad_rgb, cuda_ad_rgb
    >>> furprt.set_variant("llvm_ad_rgb")            # doctest: +SKIP
    """
    import os
    import sys
    from .errors import EnvironmentProblem
    from .jit_variants import check_variant_name
    check_variant_name(name)
    if "furprt.jit" in sys.modules:
        cur = sys.modules["furprt.jit"].VARIANT
        if cur != name:
            raise EnvironmentProblem(f"furprt already computes with Mitsuba variant {cur!r}; set_variant({name!r}) "
                                     f"must come before the first computation",
                                     hint="call furprt.set_variant first, or set FURPRT_VARIANT before starting Python")
        return
    os.environ["FURPRT_VARIANT"] = name
    mi = sys.modules.get("mitsuba")
    if mi is not None and mi.variant() not in (None, name):   # the user imported Mitsuba with another one
        from .jit_variants import set_mitsuba_variant
        set_mitsuba_variant(mi, name)
    import_module("furprt.jit")       # chooses the libLLVM, imports Mitsuba, sets and records the variant


def __getattr__(name):
    if name in _LAZY:
        mod, attr = _LAZY[name]
        return getattr(import_module(mod), attr)
    raise AttributeError(f"module 'furprt' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
