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
    try:
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        r = subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "-C", root, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return (r.stdout.strip() or "unknown") + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def utc_stamp() -> str:
    """Now, UTC, ISO 8601 to the second (``2026-12-13T14:03:27Z``): when a figure was measured."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
