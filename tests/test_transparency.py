"""Transparency: with alpha = 0 the shells change nothing, silhouettes included.

The furred sphere and the furred bunny (alpha = 0: every crossing passes) against the same
meshes rendered without any fur mesh (``build_mitsuba_scene(..., fur=False)``), direct mode,
constant light, the scene's own camera at 32 x 32:

* **per-pixel z-test** on luminance, independent renders (fur: seed 1, 512 spp; no fur:
  seed 2, 2048 spp): z = (Y_fur - Y_skin) / sqrt(var_fur + var_skin) over the object pixels
  (a camera ray of either render hits the skin or the fur; pixels the fur alone covers are 0
  in both, with zero variance: z = 0 if equal, infinite otherwise); at least 99 % below 3.
* **silhouette ring**: the pixels the skin covers only partly (no-fur coverage strictly
  between 0 and 1: the one-pixel ring). Its mean luminance must agree within 0.5 %. The
  ring's noise is dominated by its partial coverage (whether a sample hits the object), so
  the ring mean is compared between *paired* renders (the same seed: the same sample
  positions, so the coverage noise cancels); its standard error comes from the spread of the
  8 passes' paired ring means.

What Mitsuba's ``volpath`` reads in the same test (it continues every null crossing from a
point offset along the surface normal; measured 2026-12-13 with this test's settings, its
object pixels being those the skin covers):

* sphere: z-test 0.994 of 485 object pixels within 3 sigma (0.989 of the 93 ring pixels),
  ring mean +3.98 % (+- 0.48 %): fails the ring bound by 8 standard errors;
* bunny: z-test 0.997 of 333 (0.991 of 108), ring mean +3.15 % (+- 0.61 %): fails by 5.
  (At 48 x 48 and 512 spp on the sphere the issue measured +10.5 % over the ring and 5 % of
  its pixels failing the z-test.) The ``furprt`` integrator draws no random number at a
  crossing that cannot scatter, so its paired renders agree sample for sample: ring mean
  within 1e-8.
"""
import numpy as np
import pytest

from conftest import needs_data, small

RES, SPP, SPP_SKIN = 32, 512, 2048
#: Required fraction of object pixels with |z| < 3, and the bound on the ring's mean.
Z_PASS, RING_TOL = 0.99, 0.005


def _passes(scene, spp, seed, *, integrator="furprt", fur=True):
    """Moments of each pass (list) of a render without the cache."""
    from furprt.groundtruth.render import MomentAccumulator, pass_sizes
    from furprt.groundtruth.scene import build_mitsuba_scene
    per = pass_sizes(scene, spp)
    ms, _ = build_mitsuba_scene(scene, "direct", per[0], integrator=integrator, fur=fur)
    out = []
    for i, n in enumerate(per):
        acc = MomentAccumulator(ms)
        acc.add_pass(n, seed * 7919 + i)
        out.append(acc.result())
    return out


def _combine(ps):
    """Mean, variance of the mean (luminance) and coverage of passes of equal size."""
    from furprt.imaging import luminance
    Y = np.mean([luminance(p.mean) for p in ps], axis=0)
    var = np.mean([p.variance_lum for p in ps], axis=0) / len(ps)
    cov = np.mean([p.coverage for p in ps], axis=0) if ps[0].coverage is not None else None
    return Y, var, cov


def transparency_stats(scene, integrator="furprt"):
    """(z pass fraction over the object, over the ring, ring mean difference, its standard
    error, number of object pixels, number of ring pixels) of the alpha = 0 test."""
    from furprt.imaging import luminance
    fur = _passes(scene, SPP, 1, integrator=integrator)
    skin_ind = _passes(scene, SPP_SKIN, 2, fur=False)
    skin_pair = _passes(scene, SPP, 1, fur=False)
    Yf, vf, covf = _combine(fur)
    Ys, vs, covs = _combine(skin_ind)
    obj = covs > 0
    if covf is not None:
        obj |= covf > 0
    ring = (covs > 0) & (covs < 1)
    v = vf + vs
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(v > 0, (Yf - Ys) / np.sqrt(v), np.where(Yf == Ys, 0.0, np.inf))
    # paired ring means, pass by pass
    d = np.array([luminance(a.mean)[ring].sum() / luminance(b.mean)[ring].sum() - 1 for a, b in zip(fur, skin_pair)])
    Yp = np.mean([luminance(b.mean) for b in skin_pair], axis=0)
    Ya = np.mean([luminance(a.mean) for a in fur], axis=0)
    ring_diff = Ya[ring].sum() / Yp[ring].sum() - 1
    ring_se = d.std(ddof=1) / np.sqrt(len(d))
    return (float(np.mean(np.abs(z[obj]) < 3)), float(np.mean(np.abs(z[ring]) < 3)), float(ring_diff),
            float(ring_se), int(obj.sum()), int(ring.sum()))


def _scene(name):
    return small(name, **{"fur.alpha": 0.0, "lighting.kind": "constant", "camera.resolution": [RES, RES]})


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sphere", "bunny-1000"])
def test_transparent_fur_changes_nothing(name):
    if name == "bunny-1000":
        needs_data("stanford-bunny")
    z_obj, z_ring, ring_diff, ring_se, n_obj, n_ring = transparency_stats(_scene(name))
    assert n_ring > 20 and n_obj > 200, (n_obj, n_ring)
    assert z_obj >= Z_PASS, f"{name}: {z_obj:.4f} of {n_obj} object pixels within 3 sigma (need {Z_PASS})"
    assert abs(ring_diff) < RING_TOL, (f"{name}: silhouette ring ({n_ring} px) mean off by {ring_diff:+.4%} "
                                       f"(+- {ring_se:.4%}; bound {RING_TOL:.1%})")
