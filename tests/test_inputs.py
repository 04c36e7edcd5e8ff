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


def test_decimation_drops_back_to_back_faces_so_every_vertex_has_a_normal(tmp_path, monkeypatch):
    """The bunny at mesh.target_vertices=300: fast-simplification folds a sliver into a face and its
    reverse (a vertex on nothing else has no normal); loading drops them and says so."""
    from conftest import data_path
    import fast_simplification
    from furprt.model.mesh import _check, _drop_undefined_normals, load_file_mesh, vertex_normals
    bunny = str(data_path("stanford-bunny"))
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path))
    import trimesh
    tm = trimesh.load(bunny, force="mesh", process=False)
    full = _check(np.asarray(tm.vertices), np.asarray(tm.faces), bunny)
    target = 2 * 300 - 12
    V2, F2 = fast_simplification.simplify(full.V.astype(np.float32), full.F.astype(np.int32),
                                          target_reduction=1.0 - target / len(full.F))
    V2, F2 = np.asarray(V2, np.float64), np.asarray(F2, np.int64)
    # negative control: the raw decimation does leave a vertex without a normal
    with pytest.raises(InputError, match="vertices with no defined normal"):
        vertex_normals(V2, F2)
    m = load_file_mesh(bunny, None, 300)
    assert np.all(np.isfinite(m.N)) and np.allclose(np.linalg.norm(m.N, axis=1), 1.0)
    assert np.array_equal(np.unique(m.F), np.arange(m.n_vertices))          # no unreferenced vertex
    F_kept, counts = _drop_undefined_normals(V2, F2)
    assert counts["back_to_back"] >= 2 and len(F_kept) == m.n_faces == len(F2) - sum(counts.values())
    assert m.n_vertices == len(np.unique(F2)) - 1                            # the one vertex on the fold only
    assert "back-to-back" in m.note and "(1 vertices)" in m.note
    # a second load comes from the cache with the same mesh and note
    m2 = load_file_mesh(bunny, None, 300)
    assert np.array_equal(m2.F, m.F) and m2.note == m.note
    # positive control: a decimation without a fold is untouched (the paper's bunny, 1960 faces)
    p = load_file_mesh(bunny, 1960)
    assert p.note == "" and abs(p.n_faces - 1960) <= 2


def test_drop_undefined_normals_cases():
    from furprt.model.mesh import _drop_undefined_normals, vertex_normals
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0], [1, 1, 1.0]])
    tet = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    F, n = _drop_undefined_normals(V, tet)                   # a closed tetrahedron: nothing dropped
    assert np.array_equal(F, tet) and n == {"back_to_back": 0, "around_vertices": 0}
    # a fin (1, 2, 4) and its reverse (2, 1, 4) glued on the tetrahedron's edge 1-2: both dropped
    F, n = _drop_undefined_normals(V, np.vstack([tet, [[1, 2, 4], [2, 1, 4]]]))
    assert np.array_equal(F, tet) and n["back_to_back"] == 2
    with pytest.raises(InputError, match="1 vertices with no defined normal"):
        vertex_normals(V, np.vstack([tet, [[1, 2, 4], [2, 1, 4]]]))
    # the same face twice with one winding is kept once (a rotation of it is the same face)
    F, n = _drop_undefined_normals(V, np.vstack([tet, [[2, 3, 1]]]))
    assert np.array_equal(F, tet) and n["back_to_back"] == 1
