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


def test_hdr_and_pfm_envmaps_give_the_exr_maps_sh_and_texels(tmp_path):
    """One map written as EXR, Radiance .hdr and .pfm (Mitsuba's writer), each a scene's lighting:
    the method's SH projection and the ground truth's envmap texels agree, .pfm exactly, .hdr
    within RGBE's precision (8 mantissa bits under a shared exponent: error < max channel / 128)."""
    from furprt.jit import mi
    from furprt.model.lighting import Lighting, bandlimited_latlong, latlong_directions
    from furprt.model.sh import rotation_matrix_y, sh_eval_np
    from furprt.model.spec import load_scene
    c = np.zeros((9, 3)); c[0] = [3.0, 2.5, 2.0]; c[2] = [0.8, 0.5, 0.3]; c[7] = [0.2, -0.3, 0.1]
    a = bandlimited_latlong(c, 16, 32) * np.random.default_rng(3).uniform(0.5, 1.5, (16, 32, 3)).astype(np.float32)
    paths = {"exr": write_exr(tmp_path / "map.exr", a)}
    for ext in ("hdr", "pfm"):
        paths[ext] = tmp_path / f"map.{ext}"
        mi.Bitmap(a).write(str(paths[ext]))
    got = {}
    for ext, p in paths.items():
        L = Lighting.from_scene(load_scene("sphere", {"lighting.kind": "envmap", "lighting.path": str(p),
                                                      "lighting.rotation": 30.0}))
        data = np.asarray(mi.traverse(L.emitter())["data"])        # Mitsuba pads one column on each side
        got[ext] = (L.rgb, L.sh(4), data[:, 1:-1, :3])
        assert np.array_equal(got[ext][2], L.rgb), ext                 # the ground truth renders the same texels
    rgb, sh, _ = got["exr"]
    assert np.array_equal(rgb, a)
    assert np.array_equal(got["pfm"][0], a) and np.array_equal(got["pfm"][1], sh)
    h_rgb, h_sh, _ = got["hdr"]
    err = np.abs(h_rgb - a)
    bound = a.max(-1, keepdims=True) / 128
    assert err.max() > 0 and np.all(err <= bound)                      # really quantised, within RGBE's step
    # |delta c_k| <= scale sum_i w_i |Y_k(d_i)| bound_i, over the (rotated) texel directions
    d, w = latlong_directions(16, 32)
    Y = sh_eval_np(d @ rotation_matrix_y(30.0).T, 4)
    tol = L.scale * np.abs(Y).T @ (w * bound.reshape(-1))
    assert np.all(np.abs(h_sh - sh) <= tol[:, None])
    # negative control: a map 3 % brighter is outside that tolerance
    mi.Bitmap(a * 1.03).write(str(tmp_path / "brighter.pfm"))
    Lb = Lighting.from_scene(load_scene("sphere", {"lighting.kind": "envmap", "lighting.path": str(tmp_path / "brighter.pfm"),
                                                   "lighting.rotation": 30.0}))
    assert np.any(np.abs(Lb.sh(4) - sh) > tol[:, None])


def test_damaged_hdr_and_pfm_envmaps_refused_naming_the_file(tmp_path):
    import contextlib
    import io as _io
    from furprt.cli import main
    from furprt.jit import mi
    a = np.random.default_rng(0).uniform(0.1, 4, (8, 16, 3)).astype(np.float32)
    mi.Bitmap(a).write(str(tmp_path / "ok.hdr"))
    mi.Bitmap(a).write(str(tmp_path / "ok.pfm"))
    hdr, pfm = (tmp_path / "ok.hdr").read_bytes(), (tmp_path / "ok.pfm").read_bytes()
    bad = {"trunc.hdr": (hdr[:len(hdr) // 2], "hdr"), "huge.hdr": (hdr.replace(b"-Y 8 +X 16", b"-Y 16000 +X 16000"), "truncated"),
           "flipped.hdr": (hdr.replace(b"-Y 8", b"+Y 8"), "resolution line"),
           "noheader.hdr": (b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n", "end of header"),
           "trunc.pfm": (pfm[:len(pfm) - 10], "truncated .pfm"), "text.pfm": (b"PF\nhello\n", "damaged .pfm header"),
           "empty.hdr": (b"", "not a radiance image")}
    for name, (data, why) in bad.items():
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(InputError, match=why) as e:
            load_envmap(str(p))
        assert str(p) in str(e.value)
    # the command line: exit 2, the file named, no traceback (positive control: the good .hdr loads)
    assert load_envmap(str(tmp_path / "ok.hdr")).shape == (8, 16, 3)
    err = _io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["gt", "sphere", "--envmap", str(tmp_path / "trunc.hdr"), "--spp", "1", "--quiet"])
    assert rc == 2 and str(tmp_path / "trunc.hdr") in err.getvalue() and "Traceback" not in err.getvalue()
