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
