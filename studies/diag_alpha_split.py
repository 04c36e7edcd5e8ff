"""Diagnostic (issue 24): d(image sum)/d(fur.alpha) split by where alpha enters.

    python studies/diag_alpha_split.py '{}' 2048      # scene overrides (JSON), GT spp

Method: alpha in the compositing weights only ('cam') or in the per-point transfer only
('light'), by forward AD with the other detached. Ground truth: CRN central differences
(h = 0.5) with alpha changed on the camera side only (camera walk's T, the vertex's own 1 - T)
or in the shadow / material-sample walks only. Monkeypatches internals: a diagnostic, not a
product path. Measured 2026-12-18 (the tests' 12 x 12 plane, constant light, 2048 spp):
GT light -1.7394 +- 0.0020 against the method's -1.7413; GT cam +1.883 +- 0.025, method +1.845.
GT SEs: over sample indices of the image sum (channels and pixels summed per sample).
"""

import numpy as np, time, sys, json
from furprt.jit import dr, mi
from furprt.model.spec import load_scene
from furprt.groundtruth import furpath, bsdf as gbsdf
from furprt.groundtruth.scene import build_mitsuba_scene
from furprt.groundtruth.derivative import _rays, _rgb
from furprt.groundtruth.render import pass_sizes
from furprt.model.hair import density_dr
from furprt.model.optics import crossing_transmittance
FLAG = {"shadow": False}
_walk = furpath.FurPathIntegrator._walk
def walk(self, scene, sampler, o, d, maxt, ss, sp, active, select, nee=None, coherent=False):
    old = FLAG["shadow"]; FLAG["shadow"] = select is None
    try:
        return _walk(self, scene, sampler, o, d, maxt, ss, sp, active, select, nee=nee, coherent=coherent)
    finally:
        FLAG["shadow"] = old
furpath.FurPathIntegrator._walk = walk
def _T(self, si, active=True):
    g = self.g
    skin = self.mesh.eval_attribute_3("vertex_skin", si, active)
    fur = self.mesh.eval_attribute_3("vertex_fur", si, active)
    rho = density_dr(mi.Point3f(skin), fur.x, g.hair)
    cos_abs = dr.abs(dr.dot(si.to_world(si.wi), si.n))
    a = self.alpha_sh if FLAG["shadow"] else self.alpha_dr
    return crossing_transmittance(a, rho, fur.y, cos_abs, g.opacity), fur.x
gbsdf.FurBSDF._T = _T

PLANE = {"camera.resolution": [12, 12], "fur.pattern": "uniform", "mesh.size": 8.0}
ONE = {"materials.fur_albedo": [[0.6, 0.45, 0.3]] * 16, "materials.fur_albedo_tip": None}
def run(extra, spp, h=0.5, seed=1):
    s = load_scene("plane-121", {**PLANE, **ONE, "lighting.kind": "constant", **extra})
    W, H = s.camera.resolution
    ms, _ = build_mitsuba_scene(s, "direct", 1, resolution=(W, H))
    integ = ms.integrator().nested
    b = next(x.bsdf() for x in ms.shapes() if isinstance(x.bsdf(), gbsdf.FurBSDF))
    a0 = float(s.fur.alpha)
    combos = {"0": (a0, a0), "c+": (a0 + h, a0), "c-": (a0 - h, a0), "l+": (a0, a0 + h), "l-": (a0, a0 - h)}
    sums = {k: [] for k in combos}
    for i, n in enumerate(pass_sizes(s, spp)):
        for k, (ac, al) in combos.items():
            b.alpha_dr = dr.opaque(mi.Float, ac); b.alpha_sh = dr.opaque(mi.Float, al)
            sampler, ray = _rays(ms, W, H, n, seed * 7919 + i)
            L = _rgb(integ.sample(ms, sampler, ray, None, True)[0]).reshape(H * W, n, 3)
            sums[k].append(L.sum(axis=(0, 2)))       # per sample index: image sum (all pixels, channels)
    S = {k: np.concatenate(v) for k, v in sums.items()}   # image-sum samples (one per spp index)
    N = len(S["0"])
    def est(x):
        return x.mean(), x.std(ddof=1) / np.sqrt(N)
    out = {"image": est(S["0"] * 1.0), "cam": est((S["c+"] - S["c-"]) / (2 * h)),
           "light": est((S["l+"] - S["l-"]) / (2 * h)),
           "total": est((S["c+"] - S["c-"] + S["l+"] - S["l-"]) / (2 * h))}
    return out
def method_split(extra):
    import furprt.method.transfer as mtr
    import furprt.method.relight as mrl
    from furprt.method.derivative import derivative
    OFF = {"sh_bands": 2, "samples": 64, "transfer_at": "points", "subset": "all", "poly_order": -1, "tau": "planar"}
    s = load_scene("plane-121", {**PLANE, **ONE, "lighting.kind": "constant", **extra})
    tp0, bake0 = mtr.transfer_points, mrl.View.bake
    out = {}
    for part in ("total", "cam", "light"):
        def tp(*a, **k):
            if part == "cam":
                k["alpha"] = dr.detach(k["alpha"])
            return tp0(*a, **k)
        def bake(self, *a, alpha, **k):
            return bake0(self, *a, alpha=dr.detach(alpha) if part == "light" else alpha, **k)
        mtr.transfer_points, mrl.View.bake = tp, bake
        try:
            md = derivative(s, "fur.alpha", OFF, groups=8, seed=2)
        finally:
            mtr.transfer_points, mrl.View.bake = tp0, bake0
        m = md.coverage > 0
        out[part] = (md.mean[m].sum(), float(np.sqrt(md.covariance[m].sum())))
    return out


if __name__ == "__main__":
    extra = json.loads(sys.argv[1]) if len(sys.argv) > 1 else {}
    t = time.time()
    r = run(extra, int(sys.argv[2]) if len(sys.argv) > 2 else 1024)
    for k, (m, e) in r.items():
        print(f"GT     {k:6s} {m:+.5f} +- {e:.5f}")
    for k, (m, e) in method_split(extra).items():
        print(f"method {k:6s} {m:+.5f} +- {e:.5f}")
    print("time", time.time() - t)
