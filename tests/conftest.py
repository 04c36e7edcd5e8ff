import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
SHARED = (ROOT / ".." / "shared" / "data").resolve()


@pytest.fixture(scope="session", autouse=True)
def _cache_dir(tmp_path_factory):
    # tests never write into the source tree
    d = tmp_path_factory.mktemp("cache")
    os.environ["FURPRT_CACHE"] = str(d)
    import furprt.mesh as m
    m.CACHE_DIR = d
    yield d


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
