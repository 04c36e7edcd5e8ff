"""The method converges to the ground truth on a curved surface, silhouette included.

The sphere (curved, traced tau, the 'hairs' pattern) under constant light, every
approximation of the method off (per-point transfer, all layers, band 1 is exact for
constant light): the PRT image equals the direct ground truth within noise over the whole
object, with the plane's criteria (``tests/test_method.py::
test_converges_to_ground_truth_under_constant_light``). This needs a ground truth that is
right at the silhouette: the ``furprt`` integrator continues rays along the ray (``volpath``
offsets them along the normal and is biased there, see ``tests/test_transparency.py``).

The method renders 128 i.i.d. sub-pixel samples per pixel: its per-pixel variance is estimated
from them, and with fewer samples the partially covered pixels of the silhouette make that
estimate unreliable (a pixel whose few samples all miss the object reads 0 with variance 0;
with 16 samples the z-values of the ring have a mean of -0.6 and a spread of 1.4 to 2,
whatever the ground truth).
"""
import numpy as np

from conftest import small


def test_curved_surface_converges_including_silhouette():
    from furprt.groundtruth import render_groundtruth
    from furprt.method.relight import View
    from furprt.model.geometry import build_geometry
    from furprt.model.lighting import Lighting
    s = small("sphere", **{"lighting.kind": "constant", "prt.subset": "all", "camera.resolution": [12, 12],
                           "camera.origin": [0, 0, 2.6], "camera.fov": 60.0})
    g = build_geometry(s)
    view = View(s, g, pixel_samples=128, stratified=False)
    bk = view.bake(per_sample=True, transfer_at="points", bands=1, samples=16, tau="traced", alpha=s.fur.alpha)
    mean, var = bk.relight_stats(Lighting.from_scene(s).sh(1))
    gt = render_groundtruth(s, "direct", 2048, integrator="furprt")
    ring = (gt.coverage > 0) & (gt.coverage < 1)
    assert ring.sum() >= 24                                   # the silhouette is in the test
    m = (gt.variance + var) > 0
    z = ((mean - gt.mean) / np.sqrt(gt.variance + var + 1e-20))[m]
    n = z.size
    assert np.mean(np.abs(z) < 3.0) > 0.95
    assert abs(z.mean()) < 4 / np.sqrt(n), (z.mean(), 4 / np.sqrt(n))      # no bias beyond 4 standard errors
    assert 0.7 < z.std() < 1.3, z.std()
    assert abs(mean.mean() / gt.mean.mean() - 1) < 0.01
