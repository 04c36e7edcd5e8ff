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
