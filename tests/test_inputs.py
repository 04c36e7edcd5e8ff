import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from furprt.errors import InputError
from furprt.io import read_exr, write_exr
from furprt.model.lighting import load_envmap
from furprt.model.mesh import load_file_mesh


def _cli(*a):
    return subprocess.run([sys.executable, "-m", "furprt.cli", *a], capture_output=True, text=True, cwd=ROOT, timeout=300)


def test_nonfinite_and_negative_envmaps_refused_unless_clamped(tmp_path):
    a = np.ones((8, 16, 3), np.float32)
    a[2, 3, 1] = np.nan
    p = tmp_path / "nan.exr"
    write_exr(p, a)
    with pytest.raises(InputError, match=r"nan.exr: 1 non-finite values"):
        load_envmap(str(p))
    c = load_envmap(str(p), clamp=True)
    assert np.all(np.isfinite(c)) and c[2, 3, 1] == 0
    a[2, 3, 1] = -1
    write_exr(p, a)
    with pytest.raises(InputError, match="negative values"):
        load_envmap(str(p))


def test_exr_roundtrip_with_metadata(tmp_path):
    a = np.random.default_rng(0).random((5, 7, 3)).astype(np.float32)
    p = write_exr(tmp_path / "x.exr", a, {"seed": 3, "scene_hash": "abc"})
    b, h = read_exr(p)
    assert np.array_equal(a, b) and h["furprt.scene_hash"] == "abc" and json.loads(h["furprt.seed"]) == 3
    (tmp_path / "no.exr").write_bytes(b"not an exr at all")
    with pytest.raises(InputError, match="no.exr: not an OpenEXR file"):
        read_exr(tmp_path / "no.exr")


def test_degenerate_meshes(tmp_path):
    p = tmp_path / "flat.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    with pytest.raises(InputError, match="flat.obj: every face has zero area"):
        load_file_mesh(str(p))
    q = tmp_path / "nan.obj"
    q.write_text("v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InputError, match="non-finite"):
        load_file_mesh(str(q))
    r = _cli("gt", "sphere", "--mesh", str(p), "--spp", "1", "--quiet")
    assert r.returncode == 2 and "flat.obj" in r.stderr and "Traceback" not in r.stderr


def test_gt_cli_json_and_scene_errors(tmp_path):
    r = _cli("gt", "plane-121", "--spp", "2", "--set", "camera.resolution=[8,8]", "--set", "lighting.kind=constant",
             "--out", str(tmp_path), "--json", "--quiet")
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    for k in ("mean", "variance", "spp", "time", "mean_relative_noise"):
        assert k in j
    m, h = read_exr(j["mean"])
    assert m.shape == (8, 8, 3) and h["furprt.mode"] == "direct" and "furprt.versions" in h
    r = _cli("gt", "plane-121", "--set", "fur.alpha=-3")
    assert r.returncode == 2 and "fur.alpha" in r.stderr and ">= 0" in r.stderr
    r = _cli("gt", "nosuchscene")
    assert r.returncode == 2 and "built-in scenes" in r.stderr
    r = _cli("scenes", "--json")
    assert {s["name"] for s in json.loads(r.stdout)} >= {"sphere", "plane-121", "bunny-1000"}
