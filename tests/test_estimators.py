"""The ground truth's estimators (``groundtruth/furpath.py``) measured against each other.

Each test states the standard error it reaches and the smallest relative difference it can
see (its detection limit), so that a bias of that size fails it.
"""
import numpy as np
import pytest

from conftest import small


def _point(**ov):
    """The sphere under its own sunsky, seen through one pixel of a 1 degree camera: the
    lit skin around one shading point (the sun's share of its light is about 80 %)."""
    return small("sphere", **{"camera.resolution": [1, 1], "camera.fov": 1.0, "groundtruth.passes": 4, **ov})


def _lum(r):
    from furprt.imaging import luminance
    return float(luminance(r.mean).sum()), float(np.sqrt(r.variance_lum.sum()))


def test_select_mix_agrees_with_select_nee_under_the_sun():
    """select-mix's emitter lanes use the pdf and radiance that ``sample_emitter_direction``
    returned: about 0.2 % of the sunsky's sun samples land on the rim of its disc, where
    ``pdf_direction`` and ``eval`` see no sun (the old code read the sun 0.2 % too dark here).

    Skin alone (no fur: the fur adds variance and cost, not the emitter's rim), direct mode,
    32 M samples of select-mix and 16 M of select-nee at one pixel: relative standard errors
    0.018 % and 0.014 %, 0.023 % together, so |z| < 4 refuses a difference of 0.1 %. Measured:
    the old code -0.198 % (z = -8.5), the fixed one -0.010 % (z = -0.4); 9 s with compilation."""
    from furprt.groundtruth.render import render_moments
    s = _point()
    ya, sa = _lum(render_moments(s, "direct", 1 << 25, 1, estimator="select-mix", fur=False))
    yb, sb = _lum(render_moments(s, "direct", 1 << 24, 2, estimator="select-nee", fur=False))
    se = np.hypot(sa, sb)
    assert se / yb < 0.0003, se / yb                  # the 0.15 % of the issue is 5 standard errors
    assert abs(ya - yb) < 4 * se, (ya / yb - 1, se / yb)


# ----------------------------------------------------------------- choosing the estimator

def test_estimator_from_the_api_the_scene_and_the_cli(tmp_path):
    """``estimator=``, ``groundtruth.estimator`` and ``--estimator`` choose it; it is in the
    cache key and the metadata as the name it resolves to ('auto' = the mode's own)."""
    import json
    import os
    import subprocess
    import sys
    from conftest import ROOT
    from furprt.groundtruth import render_groundtruth
    from furprt.groundtruth.render import gt_cache_key
    from furprt.groundtruth.scene import DEFAULT_ESTIMATOR, ESTIMATOR_CHOICES, ESTIMATORS
    from furprt.model.spec import SCHEMA
    assert SCHEMA["groundtruth"]["estimator"].choices == ESTIMATOR_CHOICES == ("auto",) + ESTIMATORS
    s = small("sphere", **{"camera.resolution": [8, 8], "lighting.kind": "constant"})
    keys = {e: gt_cache_key(s, "direct", 4, 1, estimator=e) for e in ESTIMATORS}
    assert len(set(keys.values())) == len(ESTIMATORS)
    assert gt_cache_key(s, "direct", 4, 1) == gt_cache_key(s, "direct", 4, 1, estimator="auto") \
        == keys[DEFAULT_ESTIMATOR["direct"]]
    assert gt_cache_key(s, "full", 4, 1) == gt_cache_key(s, "full", 4, 1, estimator=DEFAULT_ESTIMATOR["full"])
    sa = s.with_overrides({"groundtruth.estimator": "analog"})
    assert gt_cache_key(sa, "direct", 4, 1) == keys["analog"]
    # volpath: the scene key is ignored, only 'auto' may be named
    assert gt_cache_key(sa, "direct", 4, 1, integrator="volpath") == gt_cache_key(s, "direct", 4, 1, integrator="volpath")
    with pytest.raises(Exception, match="only the 'furprt' integrator has estimators"):
        render_groundtruth(s, "direct", 4, integrator="volpath", estimator="analog")
    with pytest.raises(Exception, match="estimator 'bogus': expected one of 'auto'"):
        render_groundtruth(s, "direct", 4, estimator="bogus")
    a = render_groundtruth(s, "direct", 4, seed=1, estimator="analog")
    d = render_groundtruth(s, "direct", 4, seed=1)
    assert not a.cache_hit and not d.cache_hit and a.meta["estimator"] == "analog"
    assert d.meta["estimator"] == DEFAULT_ESTIMATOR["direct"] and not np.array_equal(a.mean, d.mean)
    assert render_groundtruth(sa, "direct", 4, seed=1).cache_hit              # the scene key: the same entry
    env = dict(os.environ, FURPRT_CACHE=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-m", "furprt.cli", "gt", "sphere", "--set", "camera.resolution=[8,8]",
                        "--spp", "2", "--estimator", "all", "--json", "--quiet", "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr[-800:]
    assert json.loads(r.stdout)["estimator"] == "all"


# ----------------------------------------------------------------- the four estimators agree

#: samples per pixel of each estimator (2 x 2 pixels): a relative standard error of about 0.12 %
#: each (select-mix has about 1.8x the per-sample standard deviation of the others here)
AGREE_SPP = {"select-mix": 1 << 18, "select-nee": 1 << 16, "all": 1 << 16, "analog": 1 << 16}
#: |z| at which two estimates disagree (8 comparisons: about 0.4 % false alarms together)
Z_MAX = 3.5


def _agreement(ys, ses):
    """Each estimate against the inverse-variance mean of the others: z (both standard errors)
    and the detection limit Z_MAX * SE of the difference, relative to the mean."""
    out = {}
    for e in ys:
        w = {o: 1.0 / ses[o] ** 2 for o in ys if o != e}
        rest = sum(w[o] * ys[o] for o in w) / sum(w.values())
        se = np.hypot(ses[e], 1.0 / np.sqrt(sum(w.values())))
        out[e] = ((ys[e] - rest) / se, Z_MAX * se / rest)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["direct", "full"])
def test_the_four_estimators_agree(mode):
    """select-mix, select-nee, all and analog read the same value: the furry sphere under its own
    sunsky (the sun's near-delta disc), 2 x 2 pixels of a 2 degree camera on the lit fur,
    independent seeds. Each estimate's relative standard error is at most 0.15 % (measured
    0.11-0.13 %); each is compared with the others' inverse-variance mean by a z-test with both
    standard errors, which sees a change of at most 0.6 % (asserted: its detection limit), and a
    negative control (one estimate scaled by 1 + twice that limit) is refused. Measured 13-15 s
    (direct) and 23-25 s (full) on 2 shared cores, compilation included."""
    from furprt.groundtruth.render import render_moments
    s = small("sphere", **{"camera.resolution": [2, 2], "camera.fov": 2.0, "groundtruth.passes": 2})
    ys, ses = {}, {}
    for i, (est, spp) in enumerate(AGREE_SPP.items()):
        r = render_moments(s, mode, spp, 10 + i, estimator=est)
        assert r.coverage.min() == 1.0 and r.stats["capped_walks"] == 0, (est, r.stats)
        ys[est], ses[est] = _lum(r)
        assert ses[est] / ys[est] <= 0.0015, (est, ses[est] / ys[est])
    for est, (z, limit) in _agreement(ys, ses).items():
        assert limit <= 0.006, (est, limit)
        assert abs(z) < Z_MAX, (mode, est, z, {e: y / ys["select-nee"] - 1 for e, y in ys.items()})
        # the negative control: the same test refuses this estimate made 2 limits brighter or darker
        for f in (1 + 2 * limit, 1 - 2 * limit):
            zc, _ = _agreement({**ys, est: ys[est] * f}, {**ses, est: ses[est] * f})[est]
            assert abs(zc) >= Z_MAX, (est, f, zc)


# ----------------------------------------------------------------- a furnace with scattering fur

def _furnace(albedo, spp):
    from furprt.groundtruth.render import render_moments
    from furprt.imaging import luminance
    a = [albedo] * 3
    s = small("sphere", **{"lighting.kind": "constant", "lighting.radiance": [1.0, 1.0, 1.0], "lighting.scale": 1.0,
                           "fur.alpha": 25.0, "materials.skin_albedo": a, "materials.fur_albedo": a,
                           "materials.fur_albedo_tip": a, "camera.origin": [0.0, 0.0, 2.2], "camera.fov": 35.0,
                           "camera.resolution": [2, 2], "groundtruth.passes": 2, "groundtruth.max_depth": 1024})
    r = render_moments(s, "full", spp, 3)
    assert r.coverage.min() == 1.0 and r.stats["capped_walks"] == 0, r.stats
    return luminance(r.mean), r.variance_lum


def test_furnace_with_scattering_fur():
    """Albedo 1 (skin and fur), alpha 25, 'full' mode, a constant environment of radiance 1:
    every crossing passes T and scatters 1 - T of a radiance that is 1 everywhere, so every
    pixel whose rays all reach the skin reads exactly 1 (a 35 degree camera at 2.2 from the unit
    sphere: its corners see the skin at 66 degrees from the normal, through the full fur).
    2 x 2 pixels at 65536 spp: per-pixel relative standard errors 0.27 % (<= 0.3 % asserted),
    0.13 % for their mean; each pixel and the mean within 3 of them. The negative control,
    albedo 0.99 (measured 1.3 % darker: multiple scattering amplifies the 1 % loss), at a quarter
    of the samples (standard error of the mean 0.26 %), is refused. Measured 6-11 s."""
    Y, v = _furnace(1.0, 1 << 16)
    se = np.sqrt(v)
    assert np.all(se <= 0.003), se
    assert np.all(np.abs(Y - 1.0) < 3 * se), (Y - 1.0, se)
    se_mean = np.sqrt(v.sum()) / Y.size
    assert abs(Y.mean() - 1.0) < 3 * se_mean, (Y.mean() - 1.0, se_mean)
    Y99, v99 = _furnace(0.99, 1 << 14)
    se99 = np.sqrt(v99.sum()) / Y99.size
    assert se99 < 0.004 and Y99.mean() < 1.0 - 3 * se99, (Y99.mean() - 1.0, se99)
