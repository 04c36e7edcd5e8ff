import os
import tempfile
from pathlib import Path

# Tests never write into the source tree and never download: every cache goes to a temporary
# folder, set before any furprt module is imported (a child process of a test keeps the folder
# its test gave it); data files come from FURPRT_DATA (CI: the shared data folder beside the
# repository, when it is there).
ROOT = Path(__file__).resolve().parent.parent
_SHARED = (ROOT / ".." / "shared" / "data").resolve()
if "FURPRT_CACHE" not in os.environ:
    _OWN_CACHE = tempfile.mkdtemp(prefix="furprt-test-cache-")
    os.environ["FURPRT_CACHE"] = _OWN_CACHE
    import atexit
    import shutil
    atexit.register(shutil.rmtree, _OWN_CACHE, True)      # the suite leaves nothing behind in /tmp
if _SHARED.is_dir():
    os.environ.setdefault("FURPRT_DATA", str(_SHARED))
os.environ.setdefault("FURPRT_OFFLINE", "1")

import pytest


def data_path(key: str) -> Path:
    """The local file of a registry key, or skip the test (with the reason) when it is absent."""
    from furprt.data import locate
    p, _ = locate(key)
    if p is None:
        pytest.skip(f"data file {key!r} is not present (FURPRT_DATA={os.environ.get('FURPRT_DATA') or 'unset'}, "
                    f"downloads off); `furprt data fetch {key}` gets it")
    return p


def needs_data(*keys):
    """Skip unless every registry key is present."""
    for k in keys:
        data_path(k)


@pytest.fixture(scope="session")
def bad_inputs():
    """The damaged EXR files of the shared data folder (test data only, not in the registry)."""
    d = Path(os.environ.get("FURPRT_DATA", "")) / "bad-inputs"
    if not os.environ.get("FURPRT_DATA") or not d.is_dir():
        pytest.skip("no bad-inputs/ folder in FURPRT_DATA (the shared data folder is not beside the repository)")
    return d


def small(name, **ov):
    from furprt.model.spec import load_scene
    base = {"camera.resolution": [16, 16]}
    base.update(ov)
    return load_scene(name, base)


@pytest.fixture(scope="module", autouse=True)
def _release_memory_between_modules():
    """After each test module: collect its garbage and hand Dr.Jit's cached allocations back to the
    system (one pytest process of the whole suite otherwise keeps every module's peak)."""
    yield
    import gc
    import sys
    gc.collect()
    dr = sys.modules.get("drjit")
    if dr is not None:
        dr.sync_thread()
        dr.flush_malloc_cache()
