"""Variant names furprt runs on (kept apart from :mod:`furprt.jit` so checking a name loads nothing)."""
from .errors import EnvironmentProblem, ParameterError

__all__ = ["SUPPORTED_VARIANTS", "DEFAULT_VARIANT", "check_variant_name", "set_mitsuba_variant"]

SUPPORTED_VARIANTS = ("llvm_ad_rgb", "cuda_ad_rgb")
DEFAULT_VARIANT = "llvm_ad_rgb"


def check_variant_name(name: str) -> None:
    """Refuse a variant name furprt cannot run on (ParameterError listing the valid ones).

    Parameters
    ----------
    name : str

    Examples
    --------
    >>> check_variant_name("llvm_ad_rgb")
    >>> check_variant_name("scalar_rgb")
    Traceback (most recent call last):
    ...
    furprt.errors.ParameterError: Mitsuba variant 'scalar_rgb': furprt runs on llvm_ad_rgb, cuda_ad_rgb
    """
    if name not in SUPPORTED_VARIANTS:
        raise ParameterError(f"Mitsuba variant {name!r}: furprt runs on {', '.join(SUPPORTED_VARIANTS)}",
                             hint="furprt's method and ground truth need a differentiable RGB (AD) variant")


def set_mitsuba_variant(mi, name: str) -> None:
    """``mi.set_variant(name)``, with a variant this machine cannot run (no GPU, no LLVM) as an
    EnvironmentProblem naming it instead of Mitsuba's own exception.

    Parameters
    ----------
    mi : module
        ``mitsuba``.
    name : str

    Raises
    ------
    EnvironmentProblem
        The variant is not built or cannot start here (exit 3).
    """
    if name not in mi.variants():
        raise EnvironmentProblem(f"Mitsuba variant {name!r} is not available; this Mitsuba has {mi.variants()}")
    try:
        mi.set_variant(name)
    except Exception as e:            # noqa: BLE001 - Mitsuba raises ImportError or RuntimeError here
        raise EnvironmentProblem(f"Mitsuba variant {name!r} cannot run on this machine ({type(e).__name__}: {e})",
                                 hint="use furprt.set_variant('llvm_ad_rgb') or FURPRT_VARIANT=llvm_ad_rgb "
                                      "(CPU) where there is no CUDA GPU") from e
