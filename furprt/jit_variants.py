"""Variant names furprt runs on (kept apart from :mod:`furprt.jit` so checking a name loads nothing)."""
from .errors import EnvironmentProblem

__all__ = ["SUPPORTED_VARIANTS", "DEFAULT_VARIANT", "check_variant_name"]

SUPPORTED_VARIANTS = ("llvm_ad_rgb", "cuda_ad_rgb")
DEFAULT_VARIANT = "llvm_ad_rgb"


def check_variant_name(name: str) -> None:
    if name not in SUPPORTED_VARIANTS:
        raise EnvironmentProblem(f"Mitsuba variant {name!r}: furprt runs on {', '.join(SUPPORTED_VARIANTS)}")
