import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import ROOT, small


@pytest.mark.parametrize("mode", ["direct", "full"])
def test_white_furnace(mode):
    from furprt.groundtruth import render_groundtruth
    a = 0.6
    s = small("sphere", **{"lighting.kind": "constant", "lighting.scale": 1.0, "fur.alpha": 0.0,
                           "materials.skin_albedo": [a, a, a], "materials.fur_albedo": [a, a, a],
                           "materials.fur_albedo_tip": [a, a, a], "camera.origin": [0, 0, 2.2],
                           "camera.fov": 20.0})
    gt = render_groundtruth(s, mode, 64)
    centre = gt.mean[6:10, 6:10]
    z = (centre - a) / np.sqrt(gt.variance[6:10, 6:10] + 1e-12)
    assert np.abs(centre.mean() - a) < 0.01
    assert np.mean(np.abs(z) < 4) > 0.95


@pytest.mark.parametrize("opacity", ["physical", "mask"])
def test_shell_transmittance_matches_model(opacity):
    """One shell: the BSDF's null fraction, sampled, equals exp(-alpha rho d / |cos theta|)
    ('physical') or exp(-alpha rho d) ('mask', the real-time renderer's reading)."""
    from furprt.jit import dr, mi
    from furprt.groundtruth.scene import build_mitsuba_scene
    s = small("plane-121", **{"fur.layers": 2, "fur.pattern": "uniform", "fur.coverage": 0.7, "fur.alpha": 30.0,
                              "lighting.kind": "constant", "prt.subset": "all", "fur.opacity": opacity})
    ms, g = build_mitsuba_scene(s, "direct", 1)
    n = 200000
    for theta in (0.0, 30.0, 60.0, 75.0):
        t = np.radians(theta)
        d = mi.Vector3f(float(np.sin(t)), -float(np.cos(t)), 0.0)
        o = mi.Point3f(0.1, float(g.heights[1]), 0.2) - d * 0.5     # aims at the shell above (0.1, 0, 0.2)
        rays = mi.Ray3f(dr.full(mi.Point3f, 0, n) + o, dr.full(mi.Vector3f, 0, n) + d)
        si = ms.ray_intersect(rays)
        assert dr.all(si.is_valid())
        bsdf = si.bsdf()
        sampler = mi.load_dict({"type": "independent"}); sampler.seed(0, n)
        ctx = mi.BSDFContext()
        bs, w = bsdf.sample(ctx, si, sampler.next_1d(), sampler.next_2d())
        null = np.asarray(mi.has_flag(bs.sampled_type, mi.BSDFFlags.Null), bool)
        measured = null.mean()
        expected = np.exp(-30.0 * 0.7 * g.d / (np.cos(t) if opacity == "physical" else 1.0))
        se = np.sqrt(expected * (1 - expected) / n)
        assert abs(measured - expected) < 5 * se + 1e-4, (theta, measured, expected)
        Tn = np.asarray(bsdf.eval_null_transmission(si))[0]
        assert np.allclose(Tn, expected, rtol=1e-4)


def test_determinism_and_cache(tmp_path):
    from furprt.groundtruth import render_groundtruth
    from furprt.groundtruth.render import gt_cache_key
    from furprt.cache import Cache
    s = small("plane-121", **{"lighting.kind": "constant"})
    a = render_groundtruth(s, "direct", 8, seed=5, refresh=True)
    b = render_groundtruth(s, "direct", 8, seed=5, refresh=True)
    assert np.array_equal(a.mean, b.mean) and np.array_equal(a.variance, b.variance)
    c = render_groundtruth(s, "direct", 8, seed=5)
    assert c.cache_hit and np.array_equal(c.mean, a.mean)
    d = render_groundtruth(s, "direct", 8, seed=6)
    assert not np.array_equal(d.mean, a.mean)
    # corrupt the entry: detected and rebuilt
    key = gt_cache_key(s, "direct", 8, 5)
    p = Cache("groundtruth").path(key) / "mean.exr"
    p.write_bytes(p.read_bytes()[:100])
    e = render_groundtruth(s, "direct", 8, seed=5)
    assert not e.cache_hit and np.array_equal(e.mean, a.mean)
    assert "scene_hash" in e.meta and e.meta["spp"] == 8


def test_concurrent_requests_leave_one_good_entry(tmp_path):
    code = ("import sys, json; sys.path.insert(0, %r); sys.path.insert(0, %r)\n"
            "from conftest import small\nfrom groundtruth import render_groundtruth\n"
            "g = render_groundtruth(small('plane-121', **{'lighting.kind': 'constant'}), 'direct', 4, seed=99)\n"
            "print(json.dumps({'hit': g.cache_hit, 'sum': float(g.mean.sum())}))") % (str(ROOT), str(ROOT / "tests"))
    env = dict(os.environ, FURPRT_CACHE=str(tmp_path))
    ps = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, env=env, text=True) for _ in range(2)]
    outs = [json.loads(p.communicate(timeout=300)[0].strip().splitlines()[-1]) for p in ps]
    assert sorted(o["hit"] for o in outs) == [False, True]
    assert outs[0]["sum"] == outs[1]["sum"]
    entries = [p for p in (tmp_path / "groundtruth").iterdir() if not p.name.startswith(".")]
    assert len(entries) == 1


def test_bad_envmaps_fail_cleanly(bad_inputs):
    """Every damaged EXR: a clear InputError naming the file, within seconds, no crash or hang."""
    files = sorted(p for p in bad_inputs.iterdir() if not p.name.endswith(".rst"))
    code = ("import sys, json, time; sys.path.insert(0, %r)\n"
            "from furprt.errors import InputError\nfrom furprt.model.lighting import load_envmap\nres = {}\n"
            "for f in sys.argv[1:]:\n"
            "    t = time.time()\n"
            "    try:\n        load_envmap(f); res[f] = 'loaded'\n"
            "    except InputError as e:\n        res[f] = 'ok' if f in str(e) else 'unnamed: ' + str(e)\n"
            "    res[f + ':t'] = time.time() - t\n"
            "print(json.dumps(res))") % str(ROOT)
    out = subprocess.run([sys.executable, "-c", code, *map(str, files)], capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    for f in files:
        assert res[str(f)] == "ok", (f.name, res[str(f)])
        assert res[str(f) + ":t"] < 10


def test_cli_every_bad_envmap_exits_cleanly(bad_inputs):
    """`furprt gt --envmap FILE` for every damaged file: exit 2, the file named, no traceback, in seconds."""
    files = sorted(p for p in bad_inputs.iterdir() if not p.name.endswith(".rst"))
    assert len(files) > 40
    for f in files:
        t = time.time()
        r = subprocess.run([sys.executable, "-m", "furprt.cli", "gt", "sphere", "--envmap", str(f), "--spp", "1",
                            "--quiet"], capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert r.returncode == 2, (f.name, r.returncode, r.stderr[-500:])
        assert str(f) in r.stderr and "Traceback" not in r.stderr, (f.name, r.stderr[-500:])
        assert time.time() - t < 30, f.name
