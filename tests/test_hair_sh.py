import numpy as np

from conftest import data_path

from furprt.model.hair import HairParams, density_dr, density_np
from furprt.jit import mi
from furprt.model.lighting import latlong_directions, load_envmap, project_emitter, project_latlong
from furprt.model.sh import rotate_coeffs, sh_eval_np, window
from furprt.model.spec import load_scene


def test_hair_numpy_matches_drjit_and_falls_with_height():
    hp = HairParams.from_scene(load_scene("sphere"))
    rng = np.random.default_rng(1)
    P = rng.normal(size=(50000, 3)); P /= np.linalg.norm(P, axis=1, keepdims=True)
    cov = []
    for h in (0.0, 0.03, 0.06, 0.09):
        a = density_np(P, h, hp)
        b = np.asarray(density_dr(mi.Point3f(P.T.astype(np.float32)), mi.Float(h), hp))
        assert np.mean(np.abs(a - b) > 1e-3) < 1e-3
        cov.append(a.mean())
    assert cov[0] > 0.1 and all(x > y for x, y in zip(cov, cov[1:]))


def test_sh_orthonormal_by_quadrature():
    d, w = latlong_directions(256, 512)
    Y = sh_eval_np(d, 5)
    G = (Y * w[:, None]).T @ Y
    assert abs(w.sum() - 4 * np.pi) < 1e-9
    assert np.abs(G - np.eye(25)).max() < 2e-3


def test_constant_environment_exact_at_any_order():
    from furprt.model.lighting import Lighting
    L = Lighting("constant", None, np.array([1.0, 0.5, 2.0]), 0.0, 1.0, [0, 1, 0], 3.0)
    for bands in (1, 3, 8):
        c = L.sh(bands)
        rgb = np.full((64, 128, 3), [1.0, 0.5, 2.0], np.float32)
        assert np.allclose(project_latlong(rgb, bands), c, atol=2e-3)
        assert np.all(c[1:] == 0)


def test_project_emitter_of_a_constant_emitter_equals_the_closed_form():
    """A ``constant`` emitter's weight is one value for every direction (a width-1 array): its projection
    is the constant's, DC only (4 pi L Y00 = 2 sqrt(pi) L), and a wrong radiance does not match."""
    from furprt.jit import mi
    from furprt.model.lighting import Lighting
    L = Lighting("constant", None, np.array([1.0, 0.5, 2.0]), 0.0, 1.0, [0, 1, 0], 3.0)
    e = mi.load_dict({"type": "constant", "radiance": {"type": "rgb", "value": [1.0, 0.5, 2.0]}})
    c = project_emitter(e, 3, n=1 << 16)
    assert np.allclose(c[0], 2 * np.sqrt(np.pi) * np.array([1.0, 0.5, 2.0]), rtol=1e-5)
    se = np.sqrt(4 * np.pi) * np.array([1.0, 0.5, 2.0]) / np.sqrt(1 << 16)   # SE of a higher band's estimate
    assert np.all(np.abs(c[1:] - L.sh(3)[1:]) < 5 * se), (c, L.sh(3))
    assert not np.allclose(c[0], 1.01 * L.sh(3)[0], rtol=2e-3)


def test_latlong_orientation_matches_mitsuba_envmap():
    from furprt.model.lighting import Lighting
    rgb = load_envmap(str(data_path("openexr-orientation")))
    for rot in (0.0, 40.0):
        L = Lighting("envmap", rgb, np.ones(3), rot, 1.0, [0, 1, 0], 3.0)
        a = L.sh(4)
        b = project_emitter(L.emitter(), 4, 1 << 21)
        assert np.abs(a - b).max() < 0.02 * np.abs(a).max()


def test_rotation_equals_projecting_rotated_map():
    rgb = load_envmap(str(data_path("kerner-parking-lot")))[::4, ::4]
    c0 = project_latlong(rgb, 6)
    for deg in (30.0, 135.0):
        assert np.allclose(rotate_coeffs(c0, deg), project_latlong(rgb, 6, deg), atol=1e-4 * np.abs(c0).max())


def test_windows():
    assert np.all(window(4, "none") == 1)
    for k in ("hanning", "lanczos"):
        w = window(4, k)
        assert w[0] == 1 and np.all(np.diff(w) <= 1e-12) and w[-1] < 1
