"""Rigid object rotation without recompute (issue 21 item 4).

The method relights the unrotated object's transfer under the lighting turned by R^-1 in SH,
from the camera moved by R^-1; the ground truth renders the rotated mesh. Validation
(``studies/rotation.py``, the same measurement as the README's block): on the plane under a
band-limited order-2 map, per-point transfer (approximations off), 24 x 24, at 30, 90 and 145
degrees about a tilted axis, the noise-corrected relMSE against the rotated direct ground
truth equals the unrotated one within 3 combined standard errors, over the pixels both images
cover fully. Negative controls, each of which must fail the same criterion at every angle:
the lighting turned the wrong way (R), not turned at all (camera moved only), the unrotated
image, and the right image x0.95, x1.05 and with a +-5 % checkerboard (zero-mean).
Smallest change seen: a uniform x0.97 reads 3.8 standard errors or more (listed by the study,
not asserted); the asserted +-5 % controls read 7.5 SE or more.

Measured (``python studies/rotation.py``, benchmarks/results/rotation.md; 24 x 24, 12 view
groups x 4 sub-pixel samples, 32 directions, GT 512 spp, 2-core x86_64): relMSE -6.0e-5 +- 3.7e-5
unrotated; 30 / 90 / 145 deg read -0.9, -0.8, -0.2 SE from it. Controls: lighting the wrong way
11.9 SE or more, lighting not turned 10.4, nothing rotated 4.1, x0.95 9.6, x1.05 7.5,
checkerboard 9.3 (the smallest over the three angles). About 40 s with the ground truths cached.
"""
import importlib.util
import json

import numpy as np
import pytest

from conftest import ROOT, small
from furprt.cli import main
from furprt.errors import ParameterError


def _study():
    spec = importlib.util.spec_from_file_location("rotation_study", ROOT / "studies" / "rotation.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# ----------------------------------------------------------------- the pieces
def test_rotation_module_examples_pass(tmp_path, monkeypatch):
    import doctest
    import furprt.model.rotation as m
    monkeypatch.chdir(tmp_path)
    res = doctest.testmod(m, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.attempted >= 6 and res.failed == 0, res


def test_object_lighting_is_the_world_lighting_seen_from_the_rotated_object():
    """L_obj(e) = L_world(R e) at random directions (4 bands); R in place of R^-1 fails."""
    from furprt.model.rotation import object_lighting, rotation_matrix
    from furprt.model.sh import sh_eval_np
    rng = np.random.default_rng(3)
    c = rng.normal(size=(16, 3))
    e = rng.normal(size=(200, 3))
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    for deg in (30.0, 90.0, 145.0):
        R = rotation_matrix([0.2, 1.0, 0.15], deg)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)
        world = sh_eval_np(e @ R.T, 4) @ c
        assert np.abs(sh_eval_np(e, 4) @ object_lighting(c, R) - world).max() < 1e-4
        assert np.abs(sh_eval_np(e, 4) @ object_lighting(c, R.T) - world).max() > 0.1     # the wrong way


def test_rotate_geometry_moves_the_mesh_and_keeps_the_pattern_in_object_space():
    from furprt.model.geometry import build_geometry
    from furprt.model.rotation import object_space_camera, rotate_geometry, rotation_matrix
    s = small("plane-121", **{"lighting.kind": "constant"})
    g = build_geometry(s)
    R = rotation_matrix([1, 1, 0], 30)
    g2 = rotate_geometry(g, R)
    assert np.allclose(g2.P, g.P @ R.T) and np.allclose(g2.N, g.N @ R.T)
    assert np.allclose(g2.base.V, g.base.V @ R.T) and np.allclose(g2.base.N, g.base.N @ R.T)
    assert g2.skin is g.skin and g2.fur is g.fur and np.array_equal(g2.T, g.T)     # the hair pattern's argument
    assert not np.allclose(g2.P, g.P) and np.allclose(g.base.V[:, 1], 0)            # g itself unchanged
    s2 = object_space_camera(s, R)
    assert np.allclose(s2.camera.origin, R.T @ np.asarray(s.camera.origin))
    assert np.allclose(s2.camera.up, R.T @ np.asarray(s.camera.up)) and s2.camera.fov == s.camera.fov


@pytest.mark.parametrize("text, what", [("0,0,0,30", "zero length"), ("1,nan,0,30", "finite"),
                                        ("1,1,inf,30", "finite"), ("1,1,0", "four numbers"),
                                        ("1,1,0,30,2", "four numbers"), ("x,1,0,30", "four numbers")])
def test_bad_rotation_is_a_parameter_error_naming_the_value(text, what):
    from furprt.model.rotation import parse_axis_angle
    with pytest.raises(ParameterError, match=what) as e:
        parse_axis_angle(text)
    assert repr(text) in str(e.value)


def test_bad_rotation_exits_2_before_any_work(capsys, tmp_path, monkeypatch):
    from furprt.groundtruth import render_groundtruth
    from furprt.model.rotation import rotation_matrix
    monkeypatch.chdir(tmp_path)
    for cmd in (["render", "sphere", "--transfer-at", "points"], ["gt", "sphere"]):
        assert main(cmd + ["--object-rotate", "0,0,0,30", "--json"]) == 2
        err = json.loads(capsys.readouterr().out)
        assert "'0,0,0,30'" in err["error"] and "zero length" in err["error"], err
    assert not list(tmp_path.iterdir())                                   # nothing written
    with pytest.raises(ParameterError, match=r"\[0.0, 0.0, 0.0\].*zero length"):
        render_groundtruth(small("sphere"), "direct", 4, object_rotation=([0, 0, 0], 30))
    with pytest.raises(ParameterError, match="finite"):
        rotation_matrix([1, 0, 0], float("nan"))


def test_cli_render_records_the_rotation(tmp_path, capsys):
    """``furprt render --object-rotate`` (points mode, 8 x 8): the rotation is in the JSON and the
    EXR metadata, and it changes the image (the plane's edge and lighting move)."""
    from furprt.io import read_exr
    base = ["render", "plane-121", "--transfer-at", "points", "--resolution", "8x8", "--set", "lighting.kind=sunsky",
            "--samples", "8", "--sh-bands", "3", "--json", "--quiet"]
    assert main(base + ["-o", str(tmp_path / "a.exr")]) == 0
    assert json.loads(capsys.readouterr().out)["object_rotation"] is None
    assert main(base + ["-o", str(tmp_path / "b.exr"), "--object-rotate", "0.2,1,0.15,90"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["object_rotation"]["axis"] == [0.2, 1.0, 0.15] and out["object_rotation"]["degrees"] == 90.0
    a, _ = read_exr(tmp_path / "a.exr")
    b, meta = read_exr(tmp_path / "b.exr")
    rec = json.loads(meta["furprt.object_rotation"])
    assert rec["degrees"] == 90.0 and np.allclose(rec["matrix"], out["object_rotation"]["matrix"])
    assert np.abs(a - b).max() > 0.05 * a.max()


# ----------------------------------------------------------------- validation against the rotated ground truth
@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    from furprt.model.lighting import write_bandlimited_envmap
    st = _study()
    env = write_bandlimited_envmap(tmp_path_factory.mktemp("envmap") / "bandlimited.exr", st.light_coeffs(), 128, 256)
    doc = st.measure(env, st.SETTINGS, progress=True)
    print(st.markdown({**doc, "command": "tests/test_rotation.py", "commit": "-", "date": "-", "machine": "-"}))
    return doc


def test_rotated_error_equals_the_unrotated_error_within_noise(measured):
    rows = measured["rows"]
    assert [r["degrees"] for r in rows] == [0.0, 30.0, 90.0, 145.0]
    for r in rows:
        assert r["pixels"] >= 100, r                       # the plane covers a good part of the 576 pixels
        assert 0 < r["relmse_se"] < 1e-3, r                # the comparison resolves ~1e-3 in relMSE
        assert r["same"], f"{r['degrees']} deg: relMSE {r['relmse']:.3g} +- {r['relmse_se']:.2g} differs by {r['z']:+.1f} SE"


CONTROLS = ("lighting turned the wrong way (R, not R^-1)", "lighting not turned (camera moved only)",
            "nothing rotated (the unrotated image)", "x0.95", "x1.05", "+-5 % checkerboard")


def test_wrong_rotations_and_injected_errors_fail(measured):
    by = {(c["control"], c["degrees"]): c for c in measured["controls"]}
    for name in CONTROLS:
        for deg in (30.0, 90.0, 145.0):
            c = by[(name, deg)]
            assert not c["same"] and c["z"] > measured["sigmas"], \
                f"control {name!r} at {deg} deg passes: {c['relmse']:.3g} +- {c['relmse_se']:.2g} ({c['z']:+.1f} SE)"


def test_cli_gt_renders_the_rotated_mesh_and_keys_its_cache(tmp_path, capsys):
    """``furprt gt --object-rotate``: its own cache entry (the unrotated key is unchanged), the
    rotation in the JSON and the EXR metadata, and a different image (8 x 8, 16 spp)."""
    from furprt.groundtruth.render import gt_cache_key
    from furprt.io import read_exr
    base = ["gt", "plane-121", "--resolution", "8x8", "--spp", "16", "--set", "lighting.kind=sunsky", "--json",
            "--quiet", "-o", str(tmp_path)]
    assert main(base) == 0
    a = json.loads(capsys.readouterr().out)
    assert a["object_rotation"] is None
    assert main(base + ["--object-rotate", "1,1,0,90"]) == 0
    b = json.loads(capsys.readouterr().out)
    assert b["object_rotation"]["axis"] == [1.0, 1.0, 0.0] and b["object_rotation"]["degrees"] == 90.0
    s = small("plane-121", **{"camera.resolution": [8, 8], "lighting.kind": "sunsky"})
    k0 = gt_cache_key(s, "direct", 16, 0)
    assert gt_cache_key(s, "direct", 16, 0, object_rotation=None) == k0
    assert gt_cache_key(s, "direct", 16, 0, object_rotation=([1, 1, 0], 90)) != k0
    assert gt_cache_key(s, "direct", 16, 0, object_rotation=([1, 1, 0], 91)) != \
        gt_cache_key(s, "direct", 16, 0, object_rotation=([1, 1, 0], 90))
    means = sorted(tmp_path.glob("gt-*-mean.exr"))
    assert len(means) == 2
    (m0, h0), (m1, h1) = (read_exr(p) for p in means)
    rec = [json.loads(h["furprt.object_rotation"]) for h in (h0, h1) if "furprt.object_rotation" in h]
    assert len(rec) == 1 and rec[0]["degrees"] == 90.0
    assert np.abs(m0 - m1).max() > 0.05 * max(m0.max(), m1.max())
