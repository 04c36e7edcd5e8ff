import pytest

from conftest import needs_data

from furprt.errors import SpecError
from furprt.model.spec import load_scene, parse_override, scene_names


def test_builtin_scenes_load():
    names = scene_names()
    for n in ("plane-121", "bunny-1000", "sphere"):
        assert n in names
        s = load_scene(n)
        assert s.fur.layers == 16


def test_plane_121_matches_paper():
    from furprt.model.geometry import build_geometry
    g = build_geometry(load_scene("plane-121"))
    assert g.base.n_vertices == 121 and g.base.n_faces == 200   # 100 quads


def test_bunny_decimated_to_paper_size():
    needs_data("stanford-bunny")
    from furprt.model.mesh import mesh_from_scene
    m = mesh_from_scene(load_scene("bunny-1000"))
    # fast-simplification lands within a face of the target (NOTES.md: 986 vertices / 1959 faces)
    assert abs(m.n_faces - 1960) <= 2 and 950 <= m.n_vertices <= 1050


@pytest.mark.parametrize("ov, msg", [
    ({"fur.nope": 1}, "unknown key; valid keys in [fur]"),
    ({"fur.alpha": "x"}, "key 'fur.alpha': expected a number"),
    ({"fur.alpha": -1}, "key 'fur.alpha': expected a value >= 0"),
    ({"fur.layers": 2.5}, "key 'fur.layers': expected an integer"),
    ({"fur.opacity": "foo"}, "expected one of 'physical', 'mask'"),
    ({"materials.skin_albedo": [1, 2, 3]}, "expected three reflectances in [0, 1]"),
    ({"prt.subset": [0, 3]}, "layers are numbered from 1"),
    ({"fur.density": 1e6}, "too dense"),
    ({"lighting.kind": "envmap"}, "key 'lighting.path': required"),
    ({"lighting.tilt": 200}, "key 'lighting.tilt': expected a value <= 180, got 200.0"),
    ({"lighting.tilt": -181}, "key 'lighting.tilt': expected a value >= -180 and <= 180"),
    ({"lighting.tilt": "5deg"}, "key 'lighting.tilt': expected a number"),
    ({"lighting.tilt": 5}, "key 'lighting.tilt': 5.0 degrees is not allowed with lighting.kind = 'sunsky'"),
    ({"bogus.key": 1}, "unknown section 'bogus'"),
])
def test_validation_messages(ov, msg):
    with pytest.raises(SpecError) as e:
        load_scene("sphere", ov)
    assert msg in str(e.value)
    assert "sphere" in str(e.value) or "override" in str(e.value)


def test_file_errors_name_the_file(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("[fur]\nlayers = 'many'\n")
    with pytest.raises(SpecError) as e:
        load_scene(str(p))
    assert str(p) in str(e.value) and "fur.layers" in str(e.value)
    p.write_text("[fur\n")
    with pytest.raises(SpecError, match="not valid TOML"):
        load_scene(str(p))


def test_overrides_and_hash():
    assert parse_override("fur.alpha=20") == ("fur.alpha", 20)
    assert parse_override("prt.tau=planar") == ("prt.tau", "planar")
    a, b = load_scene("sphere"), load_scene("sphere", ["fur.alpha=3"])
    assert b.fur.alpha == 3.0
    assert a.hash() != b.hash() and a.hash() == load_scene("sphere").hash()


def test_lighting_tilt_at_its_default_leaves_every_hash_unchanged():
    """``lighting.tilt`` came after scenes were hashed: absent or 0 it is left out of the hash, so every
    shipped check's scene hashes as its stored baseline recorded it (no cache or baseline goes stale), and
    any other tilt is a different scene."""
    from furprt.reports import check as C
    checks = C.load_thresholds(C.default_thresholds())
    stored = C.load_baseline(C.default_baseline(C.default_thresholds()))
    assert checks and all(c["name"] in stored for c in checks)
    for c in checks:
        assert C.check_definition(c)["scene_hash"] == stored[c["name"]]["provenance"]["scene_hash"], c["name"]
    a = load_scene("plane-121")
    for tilt0 in (0, 0.0, -0.0):
        b = load_scene("plane-121", {"lighting.tilt": tilt0})
        assert b.lighting.tilt == 0 and b.hash() == a.hash() and b.hash(("lighting",)) == a.hash(("lighting",))
    assert load_scene("plane-121", {"lighting.tilt": 5}).hash() != a.hash()
    assert load_scene("plane-121", {"lighting.tilt": 5}).hash() != load_scene("plane-121", {"lighting.tilt": -5}).hash()


# ---------------------------------------------------------------------------- the spec package (issue 18)

def test_every_schema_kind_has_exactly_one_reader_and_each_reader_refuses_a_wrong_type():
    """The value coercion is a registry: one reader per kind, each dispatched by coerce_value."""
    from furprt.model.spec import COERCERS, SCHEMA, coerce_value
    kinds = {f.kind for fields in SCHEMA.values() for f in fields.values()}
    assert kinds == set(COERCERS)                         # no kind without a reader, no unused reader
    for sec, fields in SCHEMA.items():
        for k, f in fields.items():
            if f.kind in ("str", "data"):
                bad = 3                                   # a number where text is expected
            elif f.kind == "bool":
                bad = "yes"
            else:
                bad = {"a": 1}                            # a table where a number or list is expected
            with pytest.raises(SpecError, match=rf"key '{sec}\.{k}'"):
                coerce_value(sec, k, bad)
            if f.default is not None:                     # and the default passes its own reader unchanged
                assert coerce_value(sec, k, f.default) == f.default


def test_nonzero_vectors_are_the_directions_only():
    from furprt.model.spec import coerce_value
    for key in ("up", "sun_direction"):
        with pytest.raises(SpecError, match="expected a non-zero vector"):
            coerce_value("camera" if key == "up" else "lighting", key, [0, 0, 0])
    assert coerce_value("camera", "target", [0, 0, 0]) == [0.0, 0.0, 0.0]     # a point may be the origin


def test_the_model_knows_no_cli_command():
    """Which command reads which key is the CLI's table (furprt.cli.scene_keys), not the model's."""
    import furprt.model.spec as spec
    from furprt.cli.scene_keys import SCENE_COMMANDS, check_overrides_read, reads
    assert not any(hasattr(spec, n) for n in ("SCENE_COMMANDS", "readers", "reads", "check_overrides_read"))
    assert set(SCENE_COMMANDS) == {"gt", "precompute", "render", "study", "tune"}
    assert reads("gt", "fur.alpha") and not reads("gt", "prt.samples")
    with pytest.raises(SpecError, match="`furprt gt` does not read it"):
        check_overrides_read("gt", ["prt.samples"])


@pytest.mark.parametrize("alpha", [-1.0, float("inf"), float("nan")])
def test_alpha_range_is_the_schemas_in_the_method_too(alpha):
    """fur.alpha's range is defined once (the schema): the method's alpha_dr refuses what a scene
    refuses, with the schema's message (before issue 18 it accepted inf, which a scene refuses)."""
    from furprt.method.transfer import alpha_dr
    with pytest.raises(SpecError, match="key 'fur.alpha'") as e1:
        alpha_dr(alpha)
    with pytest.raises(SpecError, match="key 'fur.alpha'") as e2:
        load_scene("sphere", {"fur.alpha": alpha})
    assert str(e1.value).split(": ", 1)[1] == str(e2.value).split(": ", 1)[1]   # the same words after the source
    assert float(alpha_dr(0.0)[0]) == 0.0 and float(alpha_dr(25)[0]) == 25.0


def test_shell_material_has_no_alpha_of_its_own():
    """No default alpha on the ground truth's material: it is the scene's, passed in."""
    from furprt.groundtruth.bsdf import FurBSDF
    from furprt.jit import mi
    from furprt.model.geometry import build_geometry
    g = build_geometry(load_scene("sphere", {"fur.layers": 4, "mesh.resolution": 6}))
    with pytest.raises(TypeError, match="alpha"):
        FurBSDF(mi.Properties(), geometry=g, albedo=[[0.5] * 3] * 4)
    assert FurBSDF(mi.Properties(), geometry=g, albedo=[[0.5] * 3] * 4, alpha=7.0).alpha_value == 7.0


def test_a_tilted_sunsky_is_refused_by_the_model_too():
    """A Lighting built without a scene (no validation) still refuses to tilt a sky, naming the tilt."""
    import dataclasses
    from furprt.errors import ParameterError
    from furprt.model.lighting import Lighting
    sky = Lighting.from_scene(load_scene("sphere"))
    assert sky.kind == "sunsky" and sky.emitter_dict()["type"] == "sunsky"
    with pytest.raises(ParameterError, match="lighting tilt 5.0: a sunsky keeps its horizon"):
        dataclasses.replace(sky, tilt=5.0).emitter_dict()
