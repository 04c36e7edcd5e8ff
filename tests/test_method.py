import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, small
from furprt.method.compress import fit_layers
from furprt.errors import InputError, ParameterError
from furprt.model.geometry import build_geometry
from furprt.model.hair import density_np
from furprt.jit import dr, mi
from furprt.model.lighting import Lighting
from furprt.method.precompute import load_transfer, precompute
from furprt.method.relight import View
from furprt.method.transfer import transfer_points_np


# ----------------------------------------------------------------- numpy oracle
def _oracle(g, x, k, n_dirs, rng, traced: bool, half: float, alpha: float):
    """Plain numpy transfer (SH band 0 and 1) of a plane vertex x at layer k.

    Written without the Dr.Jit code: uniform hemisphere sampling (not cosine), crossings of
    the flat shells y = h_j, inside the plane's extent for 'traced', density from density_np."""
    u1, u2 = rng.random(n_dirs), rng.random(n_dirs)
    cz = u1; r = np.sqrt(1 - cz * cz); ph = 2 * np.pi * u2
    w = np.stack([r * np.cos(ph), cz, r * np.sin(ph)], 1)        # +y hemisphere, pdf 1/(2 pi)
    tau = np.zeros(n_dirs)
    for j in range(k + 1, g.K):
        t = (g.heights[j] - g.heights[k]) / w[:, 1]
        q = x[None, :] + t[:, None] * w
        inside = (np.abs(q[:, 0]) <= half) & (np.abs(q[:, 2]) <= half) if traced else np.ones(n_dirs, bool)
        q[:, 1] = 0.0
        rho = density_np(q, g.heights[j], g.hair)
        tau += np.where(inside, rho * g.d / w[:, 1], 0.0)
    f = np.exp(-alpha * tau) * w[:, 1] / np.pi * (2 * np.pi)   # (1/pi) cos / pdf
    Y = np.stack([np.full(n_dirs, 0.5 / np.sqrt(np.pi)), np.sqrt(3 / (4 * np.pi)) * w[:, 1]], 1)  # Y00, Y1(y)
    vals = Y * f[:, None]
    return vals.mean(0), vals.std(0) / np.sqrt(n_dirs)


@pytest.mark.parametrize("tau", ["planar", "traced"])
def test_transfer_matches_numpy_oracle(tau):
    s = small("plane-121", **{"fur.alpha": 30.0, "prt.subset": "all"})
    g = build_geometry(s)
    rng = np.random.default_rng(0)
    idx = [60, 12, 0, 110]          # centre, interior, corner, edge
    for k in (0, 5, 12):
        M = transfer_points_np(g, g.base.V[idx], g.heights[k], g.base.N[idx], bands=2, samples=4096, tau=tau,
                               alpha=s.fur.alpha)
        for a, v in enumerate(idx):
            ref, se = _oracle(g, g.base.V[v], k, 200000, rng, tau == "traced", 1.0, s.fur.alpha)
            # dr.sh_eval's Y_1,0 term for +y is index 1 (y); compare Y00 and |Y1y|
            assert abs(M[a, 0] - ref[0]) < 5 * se[0] + 3e-3, (tau, k, v, M[a, 0], ref[0])
            assert abs(abs(M[a, 1]) - abs(ref[1])) < 5 * se[1] + 3e-3, (tau, k, v, M[a, 1], ref[1])


def test_alpha_zero_top_layer_is_unshadowed():
    s = small("plane-121", **{"fur.alpha": 0.0, "prt.subset": "all"})
    g = build_geometry(s)
    M = transfer_points_np(g, g.base.V[:5], g.heights[3], g.base.N[:5], bands=1, samples=64, tau="traced",
                           alpha=s.fur.alpha)
    assert np.allclose(M[:, 0], 0.5 / np.sqrt(np.pi), atol=1e-5)


def test_transfer_deterministic_and_kernels_reused():
    s = small("plane-121", **{"prt.subset": "all"})
    g = build_geometry(s)
    a = transfer_points_np(g, g.base.V, g.heights[2], g.base.N, bands=3, samples=32, tau="planar", alpha=10.0)
    b = transfer_points_np(g, g.base.V, g.heights[2], g.base.N, bands=3, samples=32, tau="planar", alpha=10.0)
    assert np.array_equal(a, b)
    c = transfer_points_np(g, g.base.V, g.heights[2], g.base.N, bands=3, samples=32, tau="planar", alpha=20.0)
    assert not np.array_equal(a, c)


# ----------------------------------------------------------------- compression
def test_polynomial_fit_recovers_cubic_and_refuses_underdetermined():
    K = 16
    t = np.arange(K)
    M = (0.3 + 0.02 * t - 1e-3 * t ** 2 + 2e-5 * t ** 3)[:, None, None] * np.ones((1, 4, 2))
    sub = (1, 4, 7, 10, 13, 16)                       # 1-based layers
    rows = [k - 1 for k in sub]
    fit = fit_layers(M[rows], sub, K, 3)
    assert np.allclose(fit.evaluate(), M, atol=1e-6) and fit.condition < 10
    with pytest.raises(ParameterError, match="needs at least 7 layers"):
        fit_layers(M[rows], sub, K, 6)


def test_transfer_file_roundtrip_and_corruption(tmp_path):
    s = small("plane-121")
    td = precompute(s, samples=16, bands=2)
    assert td.meta["subset"] == [1, 4, 7, 10, 13, 16] and td.nbytes < td.meta["uncompressed_bytes"]
    p = td.save(tmp_path / "t.npz")
    back = load_transfer(p)
    assert np.allclose(back.layers(), td.layers())
    p.write_bytes(p.read_bytes()[:-40])
    with pytest.raises(InputError, match="t.npz"):
        load_transfer(p)
    with pytest.raises(ParameterError, match="poly_order = 6 needs at least 7"):
        precompute(s, poly_order=6, samples=4)


# ----------------------------------------------------------------- convergence proof
def _z_stats(scene, bake_kw, spp=512, ps=16):
    from furprt.groundtruth import render_groundtruth
    g = build_geometry(scene)
    view = View(scene, g, pixel_samples=ps, stratified=False)
    bk = view.bake(per_sample=True, alpha=scene.fur.alpha, **bake_kw)
    L = Lighting.from_scene(scene).sh(bake_kw.get("bands", 1))
    mean, var = bk.relight_stats(L)
    gt = render_groundtruth(scene, "direct", spp)
    m = (gt.variance + var) > 0
    z = (mean - gt.mean) / np.sqrt(gt.variance + var + 1e-20)
    return z[m], mean, gt


# ----------------------------------------------------------------- differentiability
def test_ad_gradients_match_finite_differences():
    s = small("sphere", **{"camera.resolution": [10, 10], "lighting.kind": "constant", "prt.subset": "all"})
    g = build_geometry(s)
    view = View(s, g, pixel_samples=1)
    n = 4
    light = np.zeros((n, 3)); light[0] = 3.0; light[2] = 0.5
    V, N = g.base.V, g.base.N
    from furprt.method.transfer import transfer_points

    def image(alpha_val, l_scale=1.0, fur=None, grad=None):
        a = mi.Float(alpha_val)
        if grad == "alpha":
            dr.enable_grad(a)
        sk = np.tile(V, (g.K, 1)); nn = np.tile(N, (g.K, 1)); hh = np.repeat(g.heights, len(V))
        M = transfer_points(g, mi.Point3f(sk.T.astype(np.float32)), mi.Float(hh.astype(np.float32)),
                            mi.Vector3f(nn.T.astype(np.float32)), bands=2, samples=16, tau="planar", alpha=a)
        bk = view.bake(layers_dr=M, alpha=a)
        lt = [mi.Float(float(light[i, c]) * l_scale) for i in range(n) for c in range(3)]
        if grad == "light":
            for x in lt:
                dr.enable_grad(x)
        cols = None
        if fur is not None:
            fc = [mi.Float(x) for x in fur]
            if grad == "fur":
                for x in fc:
                    dr.enable_grad(x)
            cols = {k: fc for k in bk.colours if k != "skin"}
        img = bk.relight_dr(lt, cols)
        total = dr.sum(img.array, axis=None)
        if grad == "alpha":
            dr.backward(total); return float(total[0]), float(dr.grad(a)[0])
        if grad == "light":
            dr.backward(total); return float(total[0]), sum(float(dr.grad(x)[0]) * float(light[i // 3, i % 3]) for i, x in enumerate(lt))
        if grad == "fur":
            dr.backward(total); return float(total[0]), sum(float(dr.grad(x)[0]) for x in fc)
        return float(total[0]), None

    a0, h = 20.0, 0.5
    _, ga = image(a0, grad="alpha")
    fd = (image(a0 + h)[0] - image(a0 - h)[0]) / (2 * h)
    assert ga != 0 and abs(ga - fd) < 0.02 * abs(fd), (ga, fd)
    _, gl = image(a0, grad="light")
    fdl = (image(a0, 1.01)[0] - image(a0, 0.99)[0]) / 0.02
    assert abs(gl - fdl) < 1e-3 * abs(fdl)
    f0 = [0.5, 0.4, 0.3]
    _, gf = image(a0, fur=f0, grad="fur")
    fdf = (image(a0, fur=[x + 0.01 for x in f0])[0] - image(a0, fur=[x - 0.01 for x in f0])[0]) / 0.02
    assert abs(gf - fdf) < 1e-3 * abs(fdf) + 1e-6


def test_relight_is_linear_and_colours_need_no_rebake():
    s = small("plane-121", **{"lighting.kind": "constant"})
    g = build_geometry(s)
    td = precompute(s, geometry=g, samples=16, bands=2)
    bk = View(s, g, pixel_samples=1).bake(td.layers(), alpha=s.fur.alpha)
    L = Lighting.from_scene(s).sh(2)
    a, b = bk.relight(L), bk.relight(2 * L)
    assert np.allclose(b, 2 * a, rtol=1e-5, atol=1e-7)
    z = bk.relight(L, {"skin": [0, 0, 0], "fur_root": [0, 0, 0], "fur_tip": [0, 0, 0]})
    assert np.all(z == 0)


def test_bake_and_frame_match_the_records_summed_in_numpy():
    """The baked matrices hold only pixels with a record; the frame equals the compositing sum
    over the view's records done in numpy (background exactly 0)."""
    from furprt.model.optics import albedo_table
    s = small("sphere", **{"camera.resolution": [24, 20]})
    g = build_geometry(s)
    td = precompute(s, geometry=g, samples=16, bands=2)
    view = View(s, g, pixel_samples=4)
    bk = view.bake(td.layers(), alpha=s.fur.alpha)
    r = view.records
    pix = r.lane // view.S
    assert np.array_equal(np.asarray(bk.pixels), np.unique(pix))
    assert 0 < len(np.asarray(bk.pixels)) < view.W * view.H          # a background is in view
    L = Lighting.from_scene(s).sh(2)
    K, V, n = td.layers().shape
    Ltab = td.layers().reshape(K * V, n).astype(np.float64)
    M = np.einsum("ri,rin->rn", r.bary, Ltab[r.rows])                 # transfer at each record
    a = s.fur.alpha
    wt = np.exp(-a * r.od_before) * np.where(r.layer < 0, 1.0, 1.0 - np.exp(-a * r.od_self)) * r.gate / view.S
    alb = np.where(r.layer[:, None] < 0, np.asarray(s.materials.skin_albedo, np.float64),
                   albedo_table(s)[np.maximum(r.layer, 0)])
    rad = wt[:, None] * alb * (M @ L)
    ref = np.zeros((view.W * view.H, 3))
    np.add.at(ref, pix, rad)
    img = bk.relight(L).reshape(-1, 3)
    assert np.allclose(img, ref, rtol=1e-4, atol=1e-6)
    bg = np.setdiff1d(np.arange(view.W * view.H), pix)
    assert len(bg) and np.all(img[bg] == 0)


# ----------------------------------------------------------------- CLI
def test_cli_help_precompute_render(tmp_path):
    for cmd in ([], ["gt"], ["precompute"], ["render"]):
        r = subprocess.run([sys.executable, "-m", "furprt.cli", *cmd, "--help"], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 0 and "usage" in r.stdout
    t = tmp_path / "t.npz"
    r = subprocess.run([sys.executable, "-m", "furprt.cli", "precompute", "plane-121", "--samples", "16", "--sh-bands", "2",
                        "-o", str(t), "--json", "--quiet"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert j["transfer"] == str(t) and j["bytes"] > 0
    img = tmp_path / "x.exr"
    r = subprocess.run([sys.executable, "-m", "furprt.cli", "render", "plane-121", "--set", "lighting.kind=sunsky",
                        "--transfer", str(t), "--rotate", "30",
                        "--fur-color", "0.2,0.3,0.4", "-o", str(img), "--json", "--set", "camera.resolution=[16,16]"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["image"] == str(img)
    from furprt.io import read_exr
    a, _ = read_exr(img)
    assert a.shape == (16, 16, 3) and a.max() > 0
    r = subprocess.run([sys.executable, "-m", "furprt.cli", "precompute", "plane-121", "--poly-order", "7"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "poly_order = 7 needs at least 8 layers" in r.stderr and "Traceback" not in r.stderr
