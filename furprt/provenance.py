"""What every output records so that any figure can be reproduced."""
from __future__ import annotations

import os
import platform
import subprocess
import time
from functools import lru_cache

__all__ = ["versions", "machine", "git_commit", "utc_stamp"]


@lru_cache(None)
def versions() -> dict:
    """The versions of Python and the packages whose numbers a result depends on, the LLVM
    library and the Mitsuba variant (recorded in every output).

    Returns
    -------
    dict
        ``{'python': '3.11.7', 'furprt': ..., 'mitsuba': ..., 'drjit': ..., 'libllvm': ...,
        'variant': 'llvm_ad_rgb', ...}`` (packages not installed are left out).

    Examples
    --------
    >>> v = versions()
    >>> sorted(k for k in ("python", "mitsuba", "drjit", "variant") if k in v)
    ['drjit', 'mitsuba', 'python', 'variant']
    """
    from importlib.metadata import PackageNotFoundError, version
    out = {"python": platform.python_version()}
    for pkg in ("furprt", "mitsuba", "drjit", "numpy", "OpenEXR", "colour-science", "scikit-image", "flip-evaluator"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            pass
    from .jit import LIBLLVM
    out["libllvm"] = os.path.basename(LIBLLVM) if LIBLLVM else None
    from .jit import VARIANT
    out["variant"] = VARIANT
    return out


@lru_cache(None)
def machine() -> dict:
    """The machine a timing was measured on.

    Returns
    -------
    dict
        ``cpu`` (model name), ``cores``, ``system`` and ``node``.

    Examples
    --------
    >>> sorted(machine())
    ['cores', 'cpu', 'node', 'system']
    """
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "system": platform.platform(), "node": platform.node()}


@lru_cache(None)
def git_commit() -> str:
    """The source's git commit, ``-dirty`` when tracked files differ from it.

    Returns
    -------
    str
        The short hash (``'f9a8c3b'``, ``'f9a8c3b-dirty'``), or ``'unknown'`` outside a git
        checkout (an installed wheel).

    Examples
    --------
    >>> isinstance(git_commit(), str)
    True
    """
    try:
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        r = subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "-C", root, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return (r.stdout.strip() or "unknown") + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def utc_stamp() -> str:
    """Now, UTC, ISO 8601 to the second (``2026-12-13T14:03:27Z``): when a figure was measured.

    Returns
    -------
    str

    Examples
    --------
    >>> s = utc_stamp()
    >>> len(s), s[10], s[-1]
    (20, 'T', 'Z')
    """
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
