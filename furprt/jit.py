"""One place that imports Dr.Jit and Mitsuba, with the right libLLVM and variant.

Every module of the harness imports ``dr`` and ``mi`` from here, so the LLVM library is
chosen before ``drjit`` loads and the variant is set exactly once.
"""
from __future__ import annotations

import os

from ._llvm import configure_libllvm

__all__ = ["dr", "mi", "VARIANT", "LIBLLVM"]

LIBLLVM = configure_libllvm()

import drjit as dr  # noqa: E402
import mitsuba as mi  # noqa: E402

#: Mitsuba variant used by the method and the ground truth (CPU, differentiable, RGB).
VARIANT = os.environ.get("FURPRT_VARIANT", "llvm_ad_rgb")
if VARIANT not in mi.variants():
    raise RuntimeError(f"Mitsuba variant {VARIANT!r} is not available; have {mi.variants()}")
mi.set_variant(VARIANT)
