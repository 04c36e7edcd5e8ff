"""One place that imports Dr.Jit and Mitsuba, with the right libLLVM and variant.

Every module of the harness that computes imports ``dr`` and ``mi`` from here, so the LLVM
library is chosen before ``drjit`` loads. Importing ``furprt`` itself does not import this
module; importing this module sets Mitsuba's variant only if none is set yet:

* ``FURPRT_VARIANT`` (environment) or :func:`furprt.set_variant` names the variant;
* otherwise ``llvm_ad_rgb`` (CPU, differentiable, RGB) is used;
* a variant the user already set is kept when furprt can run on it (an AD RGB variant),
  and refused with a clear error otherwise. Mitsuba's variant is never changed behind a
  variant the user chose.
"""
from __future__ import annotations

import os

from ._llvm import configure_libllvm
from .jit_variants import DEFAULT_VARIANT, SUPPORTED_VARIANTS, set_mitsuba_variant

__all__ = ["dr", "mi", "VARIANT", "LIBLLVM", "SUPPORTED_VARIANTS", "DEFAULT_VARIANT"]


def _want() -> str | None:
    return os.environ.get("FURPRT_VARIANT") or None


def _choose(mi) -> str:
    from .errors import EnvironmentProblem
    want, cur = _want(), mi.variant()
    if want is not None and want not in SUPPORTED_VARIANTS:
        raise EnvironmentProblem(f"FURPRT_VARIANT={want!r}: furprt runs on {', '.join(SUPPORTED_VARIANTS)}")
    if cur is None:
        v = want or DEFAULT_VARIANT
        set_mitsuba_variant(mi, v)
        return v
    if want is not None and cur != want:
        raise EnvironmentProblem(f"Mitsuba's variant is {cur!r} but FURPRT_VARIANT asks for {want!r}; set one of them "
                                 f"before importing furprt's modules")
    if cur not in SUPPORTED_VARIANTS:
        raise EnvironmentProblem(f"Mitsuba's variant is {cur!r}; furprt needs one of {', '.join(SUPPORTED_VARIANTS)}: "
                                 f"call furprt.set_variant('{DEFAULT_VARIANT}') (or mi.set_variant) before using furprt")
    return cur


LIBLLVM = configure_libllvm() if (_want() or DEFAULT_VARIANT).startswith("llvm") else ""

import drjit as dr  # noqa: E402
import mitsuba as mi  # noqa: E402

#: The Mitsuba variant used by the method and the ground truth.
VARIANT = _choose(mi)
