import os
import tempfile
from pathlib import Path

# tests never write into the source tree: every cache goes to a temporary folder, set before
# any furprt module is imported (a child process of a test keeps the folder its test gave it)
os.environ.setdefault("FURPRT_CACHE", tempfile.mkdtemp(prefix="furprt-test-cache-"))

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHARED = (ROOT / ".." / "shared" / "data").resolve()


@pytest.fixture(scope="session")
def shared():
    if not SHARED.is_dir():
        pytest.skip("../shared/data not present")
    return SHARED


def small(name, **ov):
    from furprt.spec import load_scene
    base = {"camera.resolution": [16, 16]}
    base.update(ov)
    return load_scene(name, base)
