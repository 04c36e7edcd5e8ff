"""Pick a libLLVM that Dr.Jit's LLVM backend can use, before ``drjit`` is imported.

Dr.Jit loads libLLVM at run time. Debian's libLLVM 14 and 15 abort the process on the
first Mitsuba render (``LLVM ERROR: Cannot select: ... fminimum``); 19 works (see
the project's measured notes). A ``DRJIT_LIBLLVM_PATH`` set by the user always wins.
"""
from __future__ import annotations

import glob
import os

from .errors import EnvironmentProblem

__all__ = ["find_libllvm", "configure_libllvm", "LLVMNotFoundError", "MIN_LLVM_MAJOR"]

#: Oldest LLVM major version known to work with drjit 1.5 / mitsuba 3.9 here.
MIN_LLVM_MAJOR = 16

INSTALL_HINT = (
    "Dr.Jit's LLVM backend needs libLLVM >= %d (Debian's 14 and 15 crash it). Install one with "
    "`apt-get install libllvm19` (then nothing else is needed), or point DRJIT_LIBLLVM_PATH at a "
    "libLLVM.so of version >= %d." % (MIN_LLVM_MAJOR, MIN_LLVM_MAJOR)
)


class LLVMNotFoundError(EnvironmentProblem):
    """No usable libLLVM was found."""


def _major(path: str) -> int:
    name = os.path.basename(path)
    digits = ""
    for part in name.replace("-", ".").split("."):
        if part.isdigit():
            digits = part
            break
    return int(digits) if digits else -1


def find_libllvm() -> str | None:
    """The path of the newest libLLVM of a working version (>= ``MIN_LLVM_MAJOR``), or None.

    Returns
    -------
    str or None
        Searched in the usual system library folders.

    Examples
    --------
    >>> p = find_libllvm()
    >>> p is None or "libLLVM" in p
    True
    """
    candidates = []
    for pattern in ("/usr/lib/x86_64-linux-gnu/libLLVM*.so*", "/usr/lib/aarch64-linux-gnu/libLLVM*.so*",
                    "/usr/lib/llvm-*/lib/libLLVM*.so*", "/usr/lib64/libLLVM*.so*", "/usr/local/lib/libLLVM*.so*"):
        candidates.extend(glob.glob(pattern))
    good = [(p, _major(p)) for p in candidates if _major(p) >= MIN_LLVM_MAJOR and os.path.isfile(p)]
    if not good:
        return None
    good.sort(key=lambda pm: (pm[1], len(pm[0])), reverse=True)
    return good[0][0]


def configure_libllvm() -> str:
    """Set ``DRJIT_LIBLLVM_PATH`` (unless the user did) and return the path used.

    Returns
    -------
    str

    Raises
    ------
    LLVMNotFoundError
        The user's path does not exist, or no usable libLLVM is installed (exit 3).

    Examples
    --------
    >>> import os
    >>> configure_libllvm() == os.environ["DRJIT_LIBLLVM_PATH"]
    True
    """
    user = os.environ.get("DRJIT_LIBLLVM_PATH")
    if user:
        if not os.path.isfile(user):
            raise LLVMNotFoundError(f"DRJIT_LIBLLVM_PATH={user!r} does not exist. " + INSTALL_HINT)
        return user
    path = find_libllvm()
    if path is None:
        raise LLVMNotFoundError("no usable libLLVM found. " + INSTALL_HINT)
    os.environ["DRJIT_LIBLLVM_PATH"] = path
    return path
