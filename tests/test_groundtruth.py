import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, needs_data, small


@pytest.mark.parametrize("integrator", ["furprt", "volpath"])
@pytest.mark.parametrize("mode", ["direct", "full"])
def test_white_furnace(mode, integrator):
    from furprt.groundtruth import render_groundtruth
    a = 0.6
    s = small("sphere", **{"lighting.kind": "constant", "lighting.scale": 1.0, "fur.alpha": 0.0,
                           "materials.skin_albedo": [a, a, a], "materials.fur_albedo": [a, a, a],
                           "materials.fur_albedo_tip": [a, a, a], "camera.origin": [0, 0, 2.2],
                           "camera.fov": 20.0})
    gt = render_groundtruth(s, mode, 512 if integrator == "furprt" else 64, integrator=integrator)
    assert gt.meta["integrator"] == integrator
    centre = gt.mean[6:10, 6:10]
    z = (centre - a) / np.sqrt(gt.variance[6:10, 6:10] + 1e-12)
    se = np.sqrt(gt.variance[6:10, 6:10].sum()) / centre.size
    assert se < 0.003                                   # the test can see a 2 % error
    assert np.abs(centre.mean() - a) < max(4 * se, 1e-4), (centre.mean(), se)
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
    """Every damaged EXR: a clear InputError naming the file, no crash or hang.

    A hang fails through the child's timeout; how fast each file is refused is not asserted here
    (speed belongs in benchmarks, and a loaded CI machine took 23 s for the first file once)."""
    files = sorted(p for p in bad_inputs.iterdir() if not p.name.endswith(".rst"))
    code = ("import sys, json; sys.path.insert(0, %r)\n"
            "from furprt.errors import InputError\nfrom furprt.model.lighting import load_envmap\nres = {}\n"
            "for f in sys.argv[1:]:\n"
            "    try:\n        load_envmap(f); res[f] = 'loaded'\n"
            "    except InputError as e:\n        res[f] = 'ok' if f in str(e) else 'unnamed: ' + str(e)\n"
            "print(json.dumps(res))") % str(ROOT)
    out = subprocess.run([sys.executable, "-c", code, *map(str, files)], capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    for f in files:
        assert res[str(f)] == "ok", (f.name, res[str(f)])


def test_cli_every_bad_envmap_exits_cleanly(bad_inputs):
    """`furprt gt --envmap FILE` for every damaged file: exit 2, the file named, no traceback, in seconds.

    One child process runs the CLI's ``main`` on every file in turn (a crash or hang of any file still
    fails the test through the child's exit code and the timeout), instead of one process per file."""
    files = sorted(p for p in bad_inputs.iterdir() if not p.name.endswith(".rst"))
    assert len(files) > 40
    code = ("import contextlib, io, json, sys\nfrom furprt.cli import main\nres = {}\n"
            "for f in sys.argv[1:]:\n"
            "    err = io.StringIO()\n"
            "    with contextlib.redirect_stderr(err):\n"
            "        rc = main(['gt', 'sphere', '--envmap', f, '--spp', '1', '--quiet'])\n"
            "    res[f] = [rc, err.getvalue()]\n"
            "print(json.dumps(res))")
    r = subprocess.run([sys.executable, "-c", code, *map(str, files)], capture_output=True, text=True, timeout=300,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    for f in files:
        rc, err = res[str(f)]
        assert rc == 2, (f.name, rc, err[-500:])
        assert str(f) in err and "Traceback" not in err, (f.name, err[-500:])


# ----------------------------------------------------------------- the furprt integrator

def test_integrator_in_cache_key_meta_and_outputs(tmp_path):
    """Each integrator has its own cache entry; metadata names it; coverage for 'furprt' only."""
    from furprt.groundtruth import render_groundtruth
    from furprt.groundtruth.render import gt_cache_key
    from furprt.io import read_exr
    s = small("sphere", **{"lighting.kind": "constant"})
    assert gt_cache_key(s, "direct", 8, 1, integrator="furprt") != gt_cache_key(s, "direct", 8, 1, integrator="volpath")
    assert gt_cache_key(s, "direct", 8, 1) == gt_cache_key(s, "direct", 8, 1, integrator="furprt")  # the default
    assert gt_cache_key(s, "direct", 8, 1, integrator="furprt", estimator="select-mix") != \
        gt_cache_key(s, "direct", 8, 1, integrator="furprt", estimator="analog")
    f = render_groundtruth(s, "direct", 8, seed=1, out_dir=tmp_path)
    v = render_groundtruth(s, "direct", 8, seed=1, integrator="volpath", out_dir=tmp_path)
    assert not f.cache_hit and not v.cache_hit
    assert f.meta["integrator"] == "furprt" and f.meta["estimator"] and f.meta["integrator_version"] >= 1
    assert v.meta["integrator"] == "volpath" and v.coverage is None and v.coverage_path is None
    assert f.coverage.shape == (16, 16) and f.coverage.dtype == np.float32
    assert 0.0 <= f.coverage.min() and f.coverage.max() == 1.0 and f.coverage[0, 0] == 0.0   # sky in the corner
    assert f.meta["capped_walks"] == 0 and f.meta["rays_per_sample"] > 1
    for p in f.summary()["files"]:
        _, meta = read_exr(p)
        assert meta["furprt.integrator"] == "furprt", p
    cov, _ = read_exr(f.coverage_path)
    assert np.array_equal(cov[..., 0], f.coverage)
    with pytest.raises(Exception, match="no coverage AOV"):
        v.require_coverage()
    assert f.require_coverage() is f.coverage


@pytest.mark.parametrize("bad, match", [({"mode": "bogus"}, "mode 'bogus': expected one of 'direct', 'full'"),
                                        ({"integrator": "path"}, "integrator 'path': expected one of 'furprt', 'volpath'"),
                                        ({"spp": 0}, "spp = 0: expected an integer of at least 1")])
def test_bad_arguments_raise_and_write_nothing(bad, match, tmp_path, monkeypatch):
    from furprt.errors import ParameterError
    from furprt.groundtruth import render_groundtruth
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cache"))
    kw = {"mode": "direct", "spp": 4, **bad}
    with pytest.raises(ParameterError, match=match):
        render_groundtruth(small("sphere"), kw.pop("mode"), kw.pop("spp"), **kw, out_dir=tmp_path / "out")
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").rglob("*.exr"))
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("args, match", [(["--integrator", "nope"], "invalid choice: 'nope'"),
                                         (["--mode", "indirect"], "invalid choice: 'indirect'"),
                                         (["--spp", "0"], "spp = 0"),
                                         (["--integrator", "volpath", "--coverage"], "no coverage AOV"),
                                         (["--set", "groundtruth.integrator=mc"], "'furprt', 'volpath', got 'mc'"),
                                         (["--estimator", "mixed"], "invalid choice: 'mixed'"),
                                         (["--set", "groundtruth.estimator=nee"], "'select-nee', 'all', 'analog', got 'nee'"),
                                         (["--integrator", "volpath", "--estimator", "analog"],
                                          "estimator 'analog': only the 'furprt' integrator has estimators")])
def test_cli_gt_bad_input_exits_2_without_cache_entry(args, match, tmp_path):
    env = dict(os.environ, FURPRT_CACHE=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-m", "furprt.cli", "gt", "sphere", "--set", "camera.resolution=[8,8]",
                        "--quiet", "--out", str(tmp_path / "out"), *args], capture_output=True, text=True, env=env,
                       cwd=ROOT, timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr[-800:])
    assert match in r.stderr and "Traceback" not in r.stderr, r.stderr[-800:]
    assert not (tmp_path / "cache" / "groundtruth").exists() or not any((tmp_path / "cache" / "groundtruth").iterdir())
    assert not (tmp_path / "out").exists()


def test_cli_gt_writes_mean_variance_coverage(tmp_path):
    from furprt.io import read_exr
    env = dict(os.environ, FURPRT_CACHE=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-m", "furprt.cli", "gt", "sphere", "--set", "camera.resolution=[8,8]",
                        "--spp", "4", "--coverage", "--json", "--quiet", "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr[-800:]
    s = json.loads(r.stdout)
    names = sorted(os.path.basename(p) for p in s["files"])
    from furprt.groundtruth.render import gt_cache_key
    from furprt.model.spec import load_scene
    sc = load_scene("sphere", {"camera.resolution": [8, 8]})
    key = gt_cache_key(sc, "direct", 4, sc.groundtruth.seed, integrator="furprt")[:8]
    stem = f"gt-sphere-direct-furprt-{s['estimator']}-8x8-4spp-seed{sc.groundtruth.seed}-{key}"
    assert names == sorted(f"{stem}-{k}.exr" for k in ("mean", "variance", "variance-luminance", "coverage")), names
    for p in s["files"]:
        a, meta = read_exr(p)
        assert a.shape[:2] == (8, 8) and meta["furprt.integrator"] == "furprt" and "furprt.quantity" in meta


def test_gt_out_files_of_other_settings_are_kept_side_by_side(tmp_path, monkeypatch):
    """Ground truths of another resolution, spp or seed written to one folder keep their own files; the same
    settings again write the same names (one file per setting, no duplicates)."""
    from furprt.groundtruth import render_groundtruth
    from furprt.io import read_exr
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "d"
    runs = {"8x8": (small("sphere", **{"camera.resolution": [8, 8]}), 4, 0),
            "12x12": (small("sphere", **{"camera.resolution": [12, 12]}), 4, 0),
            "spp": (small("sphere", **{"camera.resolution": [8, 8]}), 2, 0),
            "seed": (small("sphere", **{"camera.resolution": [8, 8]}), 4, 5)}
    files = {}
    for name, (sc, spp, seed) in runs.items():
        gt = render_groundtruth(sc, "direct", spp, seed, out_dir=out)
        files[name] = gt.summary()["files"]
    assert len({p for v in files.values() for p in v}) == 4 * len(runs)       # nobody overwrote anybody
    assert sorted(str(p) for p in out.iterdir()) == sorted(p for v in files.values() for p in v)
    assert "-8x8-4spp-seed0-" in files["8x8"][0] and "-12x12-4spp-seed0-" in files["12x12"][0]
    assert "-8x8-2spp-" in files["spp"][0] and "-seed5-" in files["seed"][0]
    for name, (sc, spp, seed) in runs.items():          # each file still holds its own ground truth
        a, meta = read_exr(files[name][0])
        assert a.shape[:2] == tuple(sc.camera.resolution[::-1]) and int(meta["furprt.spp"]) == spp, name
    again = render_groundtruth(runs["8x8"][0], "direct", 4, 0, out_dir=out)
    assert again.cache_hit and again.summary()["files"] == files["8x8"] and len(list(out.iterdir())) == 4 * len(runs)


def test_no_walk_reaches_the_crossing_cap_on_the_bunny():
    """The walks' safety bound (max_crossings) is never reached: every crossing is counted."""
    needs_data("stanford-bunny", "kerner-parking-lot")
    from furprt.groundtruth.render import render_moments
    s = small("bunny-1000", **{"camera.resolution": [24, 24], "fur.fins": True})
    for mode in ("direct", "full"):
        r = render_moments(s, mode, 8, 3)
        assert r.stats["capped_walks"] == 0, (mode, r.stats)
        assert r.stats["rays_per_sample"] > 2


def test_crossing_cap_is_counted():
    """...and a walk that does reach it is counted, not silently truncated."""
    from furprt.jit import mi
    from furprt.groundtruth.scene import build_mitsuba_scene, integrator_dict
    s = small("sphere", **{"lighting.kind": "constant"})
    ms, _ = build_mitsuba_scene(s, "direct", 4)
    d = integrator_dict(s, "direct")
    d["nested"]["max_crossings"] = 2
    img = np.asarray(mi.render(ms, spp=4, integrator=mi.load_dict(d)))
    assert img[..., -1].sum() > 0                          # the 'capped' AOV


#: (scene, mode, camera fov framing the object's interior, furprt spp, volpath spp): the cheapest
#: setups measured whose interior mean has a standard error of the difference <= 0.5 %
#: (measured 0.44 %, 0.39 %, 0.43 %, 0.41 %; 10, 14, 40 and 24 s wall on 2 cores shared with other work)
VOLPATH_CASES = [("plane-121", "direct", 30.0, 768, 640), ("sphere", "direct", 20.0, 1024, 1024),
                 ("bunny-1000", "direct", 12.0, 1536, 1280), ("sphere", "full", 20.0, 1536, 1024)]


@pytest.mark.parametrize("name, mode, fov, spp_furprt, spp_volpath", VOLPATH_CASES)
def test_furprt_and_volpath_agree_on_interior_pixels(name, mode, fov, spp_furprt, spp_volpath):
    """The independent cross-check: Mitsuba's volpath and the furprt integrator, each scene's own
    lighting (Kerner map; the sphere's sun and sky), 8 x 8 pixels of a camera narrowed to the
    object's interior (independent seeds), on the pixels the object covers fully (coverage 1):
    the standard error of the difference of their mean luminance is at most 0.5 % (asserted), so
    the test refuses a bias of 2 % (4 standard errors), where its 16 x 16 version at 128 spp
    saw only 2.2-5.8 %; and a per-pixel z-test on luminance (97 % within 3 sigma; the sun makes
    the per-pixel noise heavy-tailed)."""
    if name != "sphere":
        needs_data("kerner-parking-lot")
    if name == "bunny-1000":
        needs_data("stanford-bunny")
    from furprt.groundtruth.render import render_moments
    from furprt.imaging import luminance
    s = small(name, **{"camera.resolution": [8, 8], "camera.fov": fov})
    a = render_moments(s, mode, spp_furprt, 1, integrator="furprt")
    b = render_moments(s, mode, spp_volpath, 2, integrator="volpath")
    inner = a.coverage >= 1
    Ya, Yb, v = luminance(a.mean)[inner], luminance(b.mean)[inner], (a.variance_lum + b.variance_lum)[inner]
    z = (Ya - Yb) / np.sqrt(v)
    assert inner.sum() >= 48
    se = np.sqrt(v.sum()) / Yb.sum()
    assert se <= 0.005, se
    assert np.mean(np.abs(z) < 3) >= 0.97, np.mean(np.abs(z) < 3)
    assert abs(Ya.sum() - Yb.sum()) < 4 * np.sqrt(v.sum()), (Ya.sum() / Yb.sum() - 1, se)


@pytest.mark.parametrize("mode", ["direct", "full"])
def test_one_kernel_per_pass(mode):
    """Each pass of the furprt integrator is one kernel over all its samples (symbolic loops)."""
    from furprt.jit import dr, mi
    from furprt.groundtruth.scene import build_mitsuba_scene
    s = small("sphere", **{"camera.resolution": [8, 8]})
    ms, _ = build_mitsuba_scene(s, mode, 4)
    dr.eval(mi.render(ms, spp=4, seed=0))
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        dr.eval(mi.render(ms, spp=4, seed=1))
        dr.sync_thread()
        h = dr.kernel_history()
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    jit = [k for k in h if k["type"] == dr.KernelType.JIT]
    # one kernel over the 8 x 8 x 4 samples, one over the film's pixels (development)
    assert sorted(k["size"] for k in jit) == [8 * 8 * 4, 8 * 8 * 13], [(k["type"], k["size"]) for k in h]
