"""The convergence proof: the instrument is proven before it measures.

With every approximation off (per-point transfer, all layers, traced tau, light the SH basis
holds exactly) the method must equal the matching ground truth (``direct``) within noise;
where one of the paper's approximations is on, the error it adds is measured and attributed
to it. The criterion, everywhere: a per-pixel z-score on luminance over the object's pixels,

    z = (Y_prt - Y_gt) / sqrt(var Y_prt + var Y_gt)      (Y: Rec. 709 luminance of linear RGB)

with at least ``PASS_FRACTION`` of the pixels below ``Z_LIMIT``, the mean luminance ratio within
``RATIO_SIGMAS`` standard errors of 1 (either sign) and mean z^2 within ``Z2_SIGMAS`` standard
errors of noise alone's (Student-t: nu / (nu - 2) per pixel), on images of 32 x 32; x0.99, x1.01,
a +-2 % checkerboard and the light turned 5 degrees fail the same assertion. var Y_gt is the ground truth's own
luminance variance of the pixel mean (channel covariance included); var Y_prt is estimated from
the relighting renderer's i.i.d. sub-pixel samples (``View(stratified=False)``, per-sample bake).

Scenes: the paper's plane (``plane-121``) made large (size 8, 41 x 41 vertices, the same 0.2
cell) so that the camera sees no open boundary; a close-up of the furry sphere (no silhouette
in view) where the light's rotation about +y shows: on a horizontal plane a rotation about its
own normal is invisible (measured: rotated and unrotated ground truths differ by 0.16 sigma
rms), so only a tilted surface can prove rotation and orientation.
"""
import dataclasses
import time

import numpy as np
import pytest

from conftest import needs_data, small
from furprt.errors import ParameterError
from furprt.imaging import luminance
from furprt.jit import dr, mi
from furprt.method.precompute import precompute
from furprt.method.relight import View
from furprt.model.geometry import build_geometry
from furprt.model.lighting import (Lighting, bandlimited_latlong, latlong_directions, lighting_to_world,
                                   quadratic_light, quadratic_light_sh, write_bandlimited_envmap)
from furprt.model.sh import rotate_coeffs, rotation_matrix_x, rotation_matrix_y, sh_eval_np, sh_rotation

pytestmark = pytest.mark.slow        # minutes: CI runs it in its own step (pyproject.toml)

#: At least this fraction of object pixels must have |z| below Z_LIMIT (a normal z gives 99.73 %).
PASS_FRACTION = 0.99
Z_LIMIT = 3.0
#: |mean z| must stay below MEAN_Z_SE / sqrt(n pixels): no bias beyond 4 standard errors (reported).
MEAN_Z_SE = 4.0
#: Two-sided criteria: the mean luminance ratio PRT / GT within RATIO_SIGMAS of its standard error
#: of 1 (a uniform change either way), and mean z^2 within Z2_SIGMAS standard errors of what noise
#: alone gives (a zero-mean per-pixel error raises it; an overstated variance lowers it). At 32 x 32,
#: 512 spp and 32 sub-pixel samples the ratio's standard error is 0.08 %: the ratio test refuses a
#: uniform change beyond 0.32 % (x0.99 and x1.01 read 9.6-13 standard errors off), and mean z^2
#: (standard error 0.05) a zero-mean per-pixel change of about +-1.2 % (the +-2 % checkerboard reads
#: 8-10 standard errors off). The transfer's own noise is in the PRT's per-sample variance: each
#: shading point draws its directions from its own seed (``transfer.sample_directions``), so pixels are independent.
#: 4 standard errors, not 3: the plane with fins reads -0.22 % and -0.23 % at GT seeds 0 and 1 (2.9 SE).
RATIO_SIGMAS = 4.0
Z2_SIGMAS = 3.0
#: Ground-truth seeds at which the unchanged method must pass.
GT_SEEDS = (0, 1)

#: The paper's plane, large: boundary out of the camera's view (checked in each test).
BIG_PLANE = {"mesh.size": 8.0, "mesh.resolution": 41}
#: The furry unit sphere seen from 2.2 units along a tilted direction with a 25 degree field of
#: view: the sphere fills the image (no silhouette), normals 0-24 degrees off the view axis.
SPHERE_CLOSE_UP = {"camera.origin": (2.2 * np.array([0.8, 0.5, 1.0]) / np.linalg.norm([0.8, 0.5, 1.0])).tolist(),
                   "camera.fov": 25.0}
#: Map size for the band-limited light: bilinear interpolation error about 1e-4 (measured below).
MAP_H, MAP_W = 128, 256
#: Image size, the relighting renderer's i.i.d. sub-pixel samples, per-point transfer directions,
#: and ground-truth samples per pixel of the per-point tests. 400 pixels: the 99 % rule allows 4
#: pixels beyond 3 sigma where a normal z expects 1.1; 32 sub-pixel samples estimate the PRT's
#: variance well enough (31 degrees of freedom) that z stays close to normal in its tails.
PIXELS, SUBPIXEL, DIRECTIONS, GT_SPP = 32, 32, 32, 512


# ----------------------------------------------------------------- statistics
def view_coverage(view: View) -> np.ndarray:
    """Fraction (H, W) of each pixel's sub-pixel rays that meet the object (a fur or skin record)."""
    hit = np.zeros(view.W * view.H * view.S, bool)
    hit[view.records.lane] = True
    return hit.reshape(view.H, view.W, view.S).mean(2)


def object_mask(gt, y_prt: np.ndarray, y_gt: np.ndarray, view: View | None = None) -> np.ndarray:
    """Pixels the object covers: the ground truth's coverage AOV when it has one, else pixels
    that the relighting renderer's rays meet or where either image is non-zero (the background
    is black in both renderers)."""
    cov = getattr(gt, "coverage", None)
    if cov is not None:
        return np.asarray(cov, np.float64).reshape(y_gt.shape) > 0
    m = (y_prt > 0) | (y_gt > 0)
    if view is not None:
        m |= view_coverage(view) > 0
    return m


def prt_luminance(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean, variance of the mean) of the luminance per pixel, from per-sample frames (H, W, S, 3)."""
    y = luminance(samples)
    S = y.shape[2]
    return y.mean(2), y.var(2, ddof=1) / S


@dataclasses.dataclass
class ZStats:
    z: np.ndarray          # z of every pixel in the region
    ratio: float           # mean PRT luminance / mean GT luminance over the region
    ratio_se: float = 0.0  # its standard error (both images' noise, the transfer's included)
    z2_null: float = 1.0   # E[z^2] of noise alone (Student-t, Welch-Satterthwaite dof per pixel)

    @property
    def n(self) -> int:
        return int(self.z.size)

    @property
    def pass_fraction(self) -> float:
        return float(np.mean(np.abs(self.z) < Z_LIMIT))

    @property
    def mean_z(self) -> float:
        return float(self.z.mean())

    @property
    def mean_z_limit(self) -> float:
        return MEAN_Z_SE / np.sqrt(self.n)

    @property
    def mean_z2(self) -> float:
        return float(np.mean(self.z * self.z))

    @property
    def mean_z2_se(self) -> float:
        """Standard error of mean z^2 from the spread of the pixels' z^2."""
        return float(np.std(self.z * self.z, ddof=1) / np.sqrt(self.n))

    def failures(self) -> list[str]:
        """Every criterion this region fails (empty: converged). Two-sided: the mean ratio
        within RATIO_SIGMAS of 1 either way; mean z^2 within Z2_SIGMAS of noise alone's."""
        out = []
        if self.pass_fraction < PASS_FRACTION:
            out.append(f"only {100 * self.pass_fraction:.2f} % of pixels within {Z_LIMIT} sigma "
                       f"({100 * (PASS_FRACTION - self.pass_fraction):.2f} % short)")
        if abs(self.ratio - 1) >= RATIO_SIGMAS * self.ratio_se:
            out.append(f"mean ratio - 1 = {100 * (self.ratio - 1):+.2f} % beyond {RATIO_SIGMAS} standard errors "
                       f"({100 * RATIO_SIGMAS * self.ratio_se:.2f} %)")
        if abs(self.mean_z2 - self.z2_null) >= Z2_SIGMAS * self.mean_z2_se:
            out.append(f"mean z^2 = {self.mean_z2:.3f} against noise alone's {self.z2_null:.3f}: beyond "
                       f"{Z2_SIGMAS} standard errors ({Z2_SIGMAS * self.mean_z2_se:.3f})")
        return out

    def converged(self) -> bool:
        return not self.failures()

    def __str__(self):
        return (f"n = {self.n}, {100 * self.pass_fraction:.2f} % of |z| < {Z_LIMIT} (need {100 * PASS_FRACTION:.0f} %), "
                f"mean z = {self.mean_z:+.3f}, mean z^2 = {self.mean_z2:.3f} (noise {self.z2_null:.3f} "
                f"+- {self.mean_z2_se:.3f}), max |z| = {np.abs(self.z).max():.2f}, "
                f"mean ratio - 1 = {100 * (self.ratio - 1):+.2f} % +- {100 * self.ratio_se:.2f} %")


def z_stats(samples: np.ndarray, gt, region: np.ndarray, scale=1.0) -> ZStats:
    """Luminance z of a per-sample PRT frame (H, W, S, 3) against a ground truth, over ``region``;
    ``scale`` (a number or an (H, W) map) multiplies the PRT image (negative controls)."""
    y_p, v_p = prt_luminance(samples.astype(np.float64))
    y_p, v_p = y_p * scale, v_p * np.square(scale)
    y_g, v_g = luminance(gt.mean), np.asarray(gt.variance_lum, np.float64)
    yp, yg, vp, vg = y_p[region], y_g[region], v_p[region], v_g[region]
    v = vp + vg
    assert np.all(v > 0), f"{int(np.sum(v <= 0))} object pixels have zero variance in both renderers"
    ratio = float(yp.sum() / yg.sum())
    ratio_se = ratio * float(np.sqrt(vp.sum() / yp.sum() ** 2 + vg.sum() / yg.sum() ** 2))
    # Welch-Satterthwaite dof of each pixel's variance estimate; E[t_nu^2] = nu / (nu - 2)
    nu = v * v / (vp * vp / (samples.shape[2] - 1) + vg * vg / max(int(gt.spp) - 1, 1))
    z2_null = float(np.mean(nu / (nu - 2)))
    return ZStats((yp - yg) / np.sqrt(v), ratio, ratio_se, z2_null)


def assert_converged(st: ZStats, what: str):
    bad = st.failures()
    assert not bad, f"{what}: {'; '.join(bad)}; {st}"


def assert_controls_fail(x, gt, region, what: str, t0, extra=()):
    """Negative controls through the very assertion the method must pass: the PRT image x0.99,
    x1.01 and with a zero-mean +-2 % checkerboard (and ``extra``: (name, samples) pairs) must
    each fail it."""
    H, W = region.shape
    checker = 1 + 0.02 * np.where((np.add.outer(np.arange(H), np.arange(W)) % 2) == 0, 1.0, -1.0)
    controls = [("x0.99", x, 0.99), ("x1.01", x, 1.01), ("+-2 % checkerboard", x, checker)]
    controls += [(name, xs, 1.0) for name, xs in extra]
    for name, xs, scale in controls:
        st = z_stats(xs, gt, region, scale)
        _report(f"  negative control {name}", st, t0)
        with pytest.raises(AssertionError):
            assert_converged(st, f"{what}, {name}")


def skin_distance_to_plane_edge(view: View, half_size: float) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel: the smallest distance of its skin points from the plane's open boundary, and the
    fraction of its sub-pixel rays that reach the skin."""
    r = view.records
    sk = r.layer < 0
    pix = r.lane[sk] // view.S
    d = half_size - np.max(np.abs(r.skin[sk][:, [0, 2]]), axis=1)
    out = np.full(view.W * view.H, np.inf)
    np.minimum.at(out, pix, d)
    frac = np.bincount(pix, minlength=view.W * view.H) / view.S
    return out.reshape(view.H, view.W), frac.reshape(view.H, view.W)


def _gt(scene, spp, seed=0):
    from furprt.groundtruth import render_groundtruth
    return render_groundtruth(scene, "direct", spp, seed)


def _report(name, st: ZStats, t0):
    print(f"[convergence] {name}: {st}; {time.perf_counter() - t0:.1f} s")


# ----------------------------------------------------------------- band-limited light
_light_polynomial = quadratic_light        # the validations' light (furprt.model.lighting): 3 bands hold it


def _unit(n, seed):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def light_coeffs() -> np.ndarray:
    """SH coefficients (9, 3) of ``_light_polynomial`` (exact: least squares on a span that holds it)."""
    d = _unit(4000, 0)
    Y = sh_eval_np(d, 3)
    c = quadratic_light_sh()
    assert np.abs(Y @ c - _light_polynomial(d)).max() < 1e-5      # the polynomial is in the span
    return c


@pytest.fixture(scope="module")
def bandlimited_map(tmp_path_factory):
    return write_bandlimited_envmap(tmp_path_factory.mktemp("envmap") / "bandlimited.exr", light_coeffs(), MAP_H, MAP_W)


def _emitter_radiance(light: Lighting, d: np.ndarray) -> np.ndarray:
    """The ground truth's emitter radiance (n, 3) arriving from world directions ``d`` (n, 3)."""
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = mi.Vector3f(-d.T.astype(np.float32))                 # an envmap is seen along -wi
    return np.asarray(light.emitter().eval(si), np.float64).T


def test_bandlimited_map_is_read_back_exactly(bandlimited_map):
    """Both renderers read the map as the function it was built from, rotated and tilted alike
    (``lighting_to_world``: R_x(tilt) R_y(rotation); the other order is another light).

    Measured (128 x 256): Mitsuba's ``envmap`` (bilinear between texels) against the function at
    20,000 random directions: max relative error 1.1e-4 (4.5e-4 at 64 x 128, 1.8e-3 at 32 x 64:
    it falls as the texel spacing squared); ``Lighting.sh`` of the map against the analytic
    coefficients: 5.1e-5 of the constant term, band 3 (absent from the function) 2.9e-5. The
    ground truth's per-pixel noise in the tests below is 2-3 %: the map is band-limited to far
    below the noise."""
    c = light_coeffs()
    s = small("plane-121", **{"lighting.kind": "envmap", "lighting.path": str(bandlimited_map)})
    light = Lighting.from_scene(s)
    d = _unit(20000, 1)
    for rot, tilt in ((0.0, 0.0), (37.0, 0.0), (37.0, 30.0), (-50.0, -20.0)):
        lt = dataclasses.replace(light, rotation=rot, tilt=tilt)
        R = lighting_to_world(rot, tilt)
        seen = _emitter_radiance(lt, d)
        want = _light_polynomial(d @ R)                          # turned map: L(R^-1 d), R^-1 = R^T
        err = np.abs(seen - want).max() / want.max()
        assert err < 3e-4, (rot, tilt, err)
        sh = lt.sh(4)
        assert np.abs(sh[:9] - sh_rotation(R, 3) @ c).max() < 2e-4 * c[0].max(), (rot, tilt)
        assert np.abs(sh[9:]).max() < 1e-4 * c[0].max(), (rot, tilt)
        if tilt == 0:
            assert np.abs(sh[:9] - rotate_coeffs(c, rot)).max() < 2e-4 * c[0].max(), rot
        else:                                                    # the order is pinned: R_y R_x is another light
            swapped = rotation_matrix_y(rot) @ rotation_matrix_x(tilt)
            assert np.abs(_light_polynomial(d @ swapped) - seen).max() > 100 * err * want.max(), (rot, tilt)
    # the map is the function at every texel, positive; a function negative somewhere is refused
    m = bandlimited_latlong(c, 16, 32)
    assert np.allclose(m.reshape(-1, 3), _light_polynomial(latlong_directions(16, 32)[0]), atol=1e-5)
    neg = c.copy(); neg[0] *= 0.2
    with pytest.raises(ParameterError, match="not positive at every texel"):
        bandlimited_latlong(neg, 16, 32)
    with pytest.raises(ParameterError, match=r"shape \(bands\*\*2, 3\)"):
        bandlimited_latlong(c[:8], 16, 32)
    with pytest.raises(ParameterError, match="2 x 2"):
        bandlimited_latlong(c, 1, 32)


def test_a_zero_tilt_is_the_untilted_light_bit_for_bit(bandlimited_map):
    """``lighting.tilt = 0`` changes nothing: the method's SH coefficients and the ground truth's emitter are
    bit-identical to a scene without the key (unrotated and rotated about +y); 0.01 degrees already differs."""
    d = _unit(4000, 2)
    for rot in (0.0, 37.0):
        ov = {"lighting.kind": "envmap", "lighting.path": str(bandlimited_map), "lighting.rotation": rot}
        a, b, c = (Lighting.from_scene(small("plane-121", **ov, **t))
                   for t in ({}, {"lighting.tilt": 0.0}, {"lighting.tilt": 0.01}))
        assert a.tilt == b.tilt == 0.0 and c.tilt == 0.01
        assert np.array_equal(a.sh(4), b.sh(4)) and not np.array_equal(a.sh(4), c.sh(4)), rot
        ea, eb, ec = (_emitter_radiance(x, d) for x in (a, b, c))
        assert np.array_equal(ea, eb) and not np.array_equal(ea, ec), rot


def _sphere_scene(bandlimited_map, rotation):
    return small("sphere", **{"lighting.kind": "envmap", "lighting.path": str(bandlimited_map), "lighting.rotation": rotation,
                              "prt.subset": "all", "camera.resolution": [PIXELS, PIXELS], **SPHERE_CLOSE_UP})


#: Bands of the sphere's bake: the per-pixel transfer does not depend on the light, so one
#: bake serves every rotation, and its first 9 coefficients are exactly a 3-band bake's.
SPHERE_BAKE_BANDS = 4


@pytest.fixture(scope="module")
def sphere_bake(bandlimited_map):
    """(view, per-sample bake) of the sphere close-up: per-point transfer, all layers, traced tau."""
    t0 = time.perf_counter()
    s = _sphere_scene(bandlimited_map, 0.0)
    view = View(s, build_geometry(s), pixel_samples=SUBPIXEL, stratified=False)
    bk = view.bake(per_sample=True, transfer_at="points", bands=SPHERE_BAKE_BANDS, samples=DIRECTIONS, tau="traced",
                   alpha=s.fur.alpha)
    print(f"[convergence] sphere close-up bake: {time.perf_counter() - t0:.1f} s")
    return view, bk


def _padded(L, bands):
    """Lighting coefficients (n, 3) zero-padded to ``bands`` bands."""
    out = np.zeros((bands * bands, 3))
    out[:len(L)] = L
    return out


def _converged_at_gt_seeds(x, s, view, label, t0):
    """PRT ``x`` equals the direct ground truth of ``s`` at every seed of GT_SEEDS (assert_converged);
    returns the last seed's ground truth and object mask (for the negative controls)."""
    for seed in GT_SEEDS:
        gt = _gt(s, GT_SPP, seed)
        mask = object_mask(gt, prt_luminance(x)[0], luminance(gt.mean), view)
        st = z_stats(x, gt, mask)
        _report(f"{label}, GT seed {seed}", st, t0)
        assert_converged(st, f"{label}, GT seed {seed}")
    return gt, mask


@pytest.mark.parametrize("rotation, bands", [(0.0, 3), (37.0, 4)], ids=["unrotated-3bands", "rot37-4bands"])
def test_converges_under_bandlimited_light(bandlimited_map, sphere_bake, rotation, bands):
    """Order-2 light, PRT with 3 or 4 bands (both hold it exactly; one 4-band bake, relit with 3
    bands zero-padded or 4), per-point transfer, all layers, traced tau, on the tilted close-up
    of the sphere: PRT = direct GT within noise,
    unrotated and rotated by 37 degrees. The same bake relit with the light turned a further 37
    degrees fails the criteria: the test sees the light's orientation and rotation.

    Measured (32 x 32, 512 spp, 32 sub-pixel samples, 32 directions), GT seeds 0 and 1: unrotated
    mean ratio -0.13 % and -0.04 % (+- 0.08 %), mean z^2 0.969 and 0.975 (noise 1.009 +- 0.04);
    rotated -0.11 %, -0.04 %, 0.990, 1.037. Negative controls (each fails): x0.99 -1.04 %, x1.01
    +0.96 %, the +-2 % checkerboard mean z^2 1.58-1.63 (8 SE), the light turned 5 degrees -2.66 %
    and -1.80 %, mean z^2 2.3 and 1.7; 37 degrees -16.7 % and -6.0 %."""
    t0 = time.perf_counter()
    s = _sphere_scene(bandlimited_map, rotation)
    view, bk = sphere_bake
    assert np.all(view_coverage(view) == 1.0), "the sphere must fill the view (no silhouette)"
    light = Lighting.from_scene(s)
    assert light.rotation == rotation
    relit = lambda rot: bk.relight(_padded(dataclasses.replace(light, rotation=rot).sh(bands), SPHERE_BAKE_BANDS))
    x = relit(rotation)
    gt, mask = _converged_at_gt_seeds(x, s, view, f"band-limited light rotated {rotation} deg, {bands} bands", t0)
    # the method's light turned 5 degrees (and a further 37) is seen, as are x0.99, x1.01, +-2 %
    assert_controls_fail(x, gt, mask, f"band-limited light rotated {rotation} deg", t0,
                         [(f"light turned to {rotation + 5.0} deg", relit(rotation + 5.0)),
                          (f"light turned to {rotation + 37.0} deg", relit(rotation + 37.0))])


#: The tilted light of the agreement test: turned about +y, then tilted about +x (``lighting.tilt``).
TILTED = {"lighting.rotation": 37.0, "lighting.tilt": 30.0}


def test_converges_under_a_tilted_light(bandlimited_map, sphere_bake):
    """``lighting.tilt``, defined once (:func:`~furprt.model.lighting.lighting_to_world`), is the same light
    in both renderers: the sphere close-up under the band-limited map turned 37 degrees about +y and tilted
    30 degrees about +x (3 bands hold it exactly; the shared per-point bake) equals the direct ground truth
    rendered with the tilted ``envmap`` within noise (GT seed 0). The method's light tilted 5 degrees either
    way, untilted, tilted the other way, or composed in the other order (R_y R_x) fails, as do x0.99, x1.01
    and the +-2 % checkerboard.

    Measured (32 x 32, 256 ground-truth spp, half the other sphere tests', 32 sub-pixel samples, 32
    directions), GT seed 0: 99.71 % within 3 sigma, mean z^2 0.942 (noise 1.009 +- 0.041), mean ratio
    -0.06 % +- 0.10 % (a uniform change beyond 0.39 % is refused). Negative controls (each fails): x0.99
    -1.06 %, x1.01 +0.94 %, the checkerboard mean z^2 1.40; tilted 35 deg +2.66 %, 25 deg -2.82 %,
    untilted -16.5 %, -30 deg -29.9 %, the other order +0.67 % (mean z^2 1.34, 5.6 SE)."""
    t0 = time.perf_counter()
    s = _sphere_scene(bandlimited_map, TILTED["lighting.rotation"]).with_overrides(TILTED)
    view, bk = sphere_bake
    light = Lighting.from_scene(s)
    assert (light.rotation, light.tilt) == (37.0, 30.0)
    relit = lambda L: bk.relight(_padded(L, SPHERE_BAKE_BANDS))
    x = relit(light.sh(3))
    gt = _gt(s, GT_SPP // 2, 0)
    mask = object_mask(gt, prt_luminance(x)[0], luminance(gt.mean), view)
    st = z_stats(x, gt, mask)
    _report("tilted light (rotation 37, tilt 30 deg), GT seed 0", st, t0)
    print(f"[convergence] tilted light: smallest uniform change refused {100 * RATIO_SIGMAS * st.ratio_se:.2f} %")
    assert RATIO_SIGMAS * st.ratio_se < 0.01, st.ratio_se
    assert_converged(st, "tilted light, GT seed 0")
    tilted = lambda t: relit(dataclasses.replace(light, tilt=t).sh(3))
    swapped = sh_rotation(rotation_matrix_y(37.0) @ rotation_matrix_x(30.0), 3) @ (light.scale * light_coeffs())
    assert_controls_fail(x, gt, mask, "tilted light", t0,
                         [("method tilted 35 deg", tilted(35.0)), ("method tilted 25 deg", tilted(25.0)),
                          ("method untilted", tilted(0.0)), ("method tilted -30 deg", tilted(-30.0)),
                          ("method's rotations in the other order", relit(swapped))])


# ----------------------------------------------------------------- constant light
@pytest.mark.parametrize("fins", [False, True], ids=["shells", "shells+fins"])
def test_converges_under_constant_light(fins):
    """All approximations off (per-point transfer, all layers, traced tau, 1 band holds constant
    light): on the large plane (no open boundary in view) PRT = direct GT within noise, with and
    without fins; the image means agree within 1 %.

    Measured (32 x 32, 512 spp, 32 sub-pixel samples, 32 directions), GT seeds 0 and 1: shells
    mean ratio -0.12 %, -0.17 % (+- 0.08 %), mean z^2 1.068, 1.038 (noise 1.017 +- 0.05); with
    fins -0.22 %, -0.23 %, 1.092, 1.041. x0.99, x1.01 and the +-2 % checkerboard each fail."""
    t0 = time.perf_counter()
    s = small("plane-121", **{"lighting.kind": "constant", "prt.subset": "all", "fur.fins": fins,
                              "camera.resolution": [PIXELS, PIXELS], **BIG_PLANE})
    g = build_geometry(s)
    view = View(s, g, pixel_samples=SUBPIXEL, stratified=False)
    dist, frac = skin_distance_to_plane_edge(view, s.mesh.size / 2)
    # every ray meets the object and every skin point lies more than 1 from the open boundary (at 32 x 32
    # one sub-pixel ray in 32768 stops in the fur before the skin: frac >= 0.96)
    assert np.all(view_coverage(view) == 1.0) and frac.min() > 0.9 and dist.min() > 1.0, "the plane's boundary must be out of view"
    bk = view.bake(per_sample=True, transfer_at="points", bands=1, samples=DIRECTIONS, tau="traced", alpha=s.fur.alpha)
    x = bk.relight(Lighting.from_scene(s).sh(1))
    gt, mask = _converged_at_gt_seeds(x, s, view, f"constant light, fins = {fins}", t0)
    assert_controls_fail(x, gt, mask, f"constant light, fins = {fins}", t0)


# ----------------------------------------------------------------- vertex transfer
def test_vertex_transfer_converges_away_from_open_boundaries(bandlimited_map):
    """The method with vertex transfer (the paper's; planar tau, exact on a plane without fins)
    on the large plane with the ``uniform`` pattern (no hair-scale variation, which vertex
    transfer cannot show), under the band-limited light: vertex interpolation is then exact and
    PRT = direct GT within noise. All 16 layers, uncompressed: the paper's layer subset and cubic
    add an error of their own, measured here on the same view without ground-truth noise and
    attributed to the compression (per layer up to 4.6 % on this plane; on the image a mean
    shift of +0.41 %, more than 4 standard errors at 16 x 16 and 1024 spp, where the compressed
    method reads mean z +0.36 against a limit of 0.25: the compression's error, not noise).

    Measured (32 x 32, 1024 spp, 32 sub-pixel samples), GT seeds 0 and 1: all layers 99.61 % and
    99.90 % within 3 sigma, mean z^2 1.013 and 1.099 (noise 1.002 +- 0.046), mean ratio -0.01 % and
    -0.05 % +- 0.06 %. Its limits, at either seed: a uniform change beyond 0.24 % (4 ratio SEs) and a
    zero-mean one that moves mean z^2 by 0.14 (3 SEs). Negative controls against seed 1's ground truth
    (each fails the same assertion): x0.99 -1.05 %, x1.01 +0.95 %, the +-2 % checkerboard mean z^2
    2.26 (96.78 % within 3 sigma), the light tilted 5 degrees about +x (``lighting.tilt``) +0.50 % and
    (the other way) -0.90 %.

    Precompute with 512 directions per vertex: its Monte Carlo error is shared by every pixel
    of a cell (not in the per-sample variance), so it must be far below the ground truth's."""
    t0 = time.perf_counter()
    s = small("plane-121", **{"lighting.kind": "envmap", "lighting.path": str(bandlimited_map), "fur.pattern": "uniform",
                              "camera.resolution": [PIXELS, PIXELS], **BIG_PLANE})
    g = build_geometry(s)
    view = View(s, g, pixel_samples=SUBPIXEL, stratified=False)
    dist, frac = skin_distance_to_plane_edge(view, s.mesh.size / 2)
    # every ray meets the object and every skin point lies more than 1 from the open boundary (at 32 x 32
    # one sub-pixel ray in 32768 stops in the fur before the skin: frac >= 0.96)
    assert np.all(view_coverage(view) == 1.0) and frac.min() > 0.9 and dist.min() > 1.0, "the plane's boundary must be out of view"
    L = Lighting.from_scene(s).sh(3)
    full = precompute(s, geometry=g, subset="all", poly_order=-1, bands=3, samples=512, tau="planar")
    bk = view.bake(full.layers(), per_sample=True, alpha=s.fur.alpha)
    x = bk.relight(L)
    for seed in GT_SEEDS:                    # the unchanged method passes at every ground-truth seed
        gt = _gt(s, 2 * GT_SPP, seed)
        mask = object_mask(gt, prt_luminance(x)[0], luminance(gt.mean), view)
        st = z_stats(x, gt, mask)
        _report(f"vertex transfer, all layers, planar tau, uniform pattern, GT seed {seed}", st, t0)
        assert_converged(st, f"vertex transfer away from open boundaries, GT seed {seed}")
        # its limits: a uniform change beyond RATIO_SIGMAS ratio SEs, a zero-mean one that moves mean z^2 by
        # Z2_SIGMAS SEs
        print(f"[convergence] vertex transfer, GT seed {seed}: smallest uniform change refused "
              f"{100 * RATIO_SIGMAS * st.ratio_se:.2f} %, mean z^2 limit {st.z2_null:.3f} "
              f"+- {Z2_SIGMAS * st.mean_z2_se:.3f}")
        assert RATIO_SIGMAS * st.ratio_se < 0.005, st.ratio_se
    # negative controls through the same assertion: x0.99, x1.01, +-2 % checkerboard, and the method's light tilted
    # by 5 degrees about +x either way (lighting.tilt; a turn about +y, the plane's normal, is invisible on it: see
    # the module docstring)
    tilt = lambda deg: bk.relight(Lighting.from_scene(s.with_overrides({"lighting.tilt": deg})).sh(3))
    assert_controls_fail(x, gt, mask, "vertex transfer away from open boundaries", t0,
                         [("light tilted +5 deg about +x", tilt(5.0)), ("light tilted -5 deg about +x", tilt(-5.0))])
    # the paper's compression: layers 1, 4, ..., 16 and a cubic (the scene's defaults)
    paper = precompute(s, geometry=g, bands=3, samples=512)
    assert paper.meta["subset"] == [1, 4, 7, 10, 13, 16]
    x_paper = view.bake(paper.layers(), per_sample=True, alpha=s.fur.alpha).relight(L)
    _report("  the paper's subset + cubic (not asserted against the GT)", z_stats(x_paper, gt, mask), t0)
    y_full = prt_luminance(x)[0][mask]
    y_paper = prt_luminance(x_paper)[0][mask]
    shift = y_paper.mean() / y_full.mean() - 1
    print(f"[convergence] paper's subset + cubic against all layers: mean shift {100 * shift:+.2f} %, "
          f"per pixel max {100 * np.abs(y_paper / y_full - 1).max():.2f} %")
    assert 0 < abs(shift) < 0.01, shift


def test_vertex_transfer_is_biased_at_an_open_boundary():
    """A property of vertex transfer on open meshes, not an error of the instrument.

    With traced tau a vertex on the plane's edge sees less fur above it along outward directions
    (rays leave through the side), so its transfer is higher, and linear interpolation spreads
    that over the whole cell next to the edge; a shading point in that cell sees the fur it
    really has. The paper's plane (size 2, its edges in view), ``uniform`` pattern, constant
    light, all layers, traced tau, 24 x 24, 512 spp, measured: the skin-layer transfer of the
    edge vertices is 4.6 times the interior's; vertex-transfer PRT reads +19 % (mean z +6.9,
    limit 0.63, 40 pixels) where the skin lies within half a cell of the edge and +0.26 % (mean
    z +0.105, limit 0.40, 99 pixels: within noise) more than 0.5 from it; per-point transfer
    is within noise on every pixel whose sub-pixel rays all reach the skin, the edge cells
    included (420 pixels, 100 % within 3 sigma, mean z +0.005, mean -0.03 %).

    Not asserted: the 56 silhouette pixels (fur seen edge-on beyond the skin, partial
    coverage): today's ``volpath`` ground truth is not silhouette-correct, and a pixel that
    the PRT's 32 rays miss but the ground truth grazes has no PRT variance (with 16 rays: 92.6 %
    within 3 sigma, max |z| 8.2; with 32: 100 %, mean +1.2 %)."""
    t0 = time.perf_counter()
    s = small("plane-121", **{"lighting.kind": "constant", "fur.pattern": "uniform", "prt.subset": "all",
                              "camera.resolution": [24, 24]})
    g = build_geometry(s)
    half, cell = s.mesh.size / 2, s.mesh.size / (s.mesh.resolution - 1)
    view = View(s, g, pixel_samples=SUBPIXEL, stratified=False)
    dist, frac = skin_distance_to_plane_edge(view, half)
    L = Lighting.from_scene(s).sh(1)
    vt = precompute(s, geometry=g, subset="all", poly_order=-1, bands=1, samples=256, tau="traced")
    # the mechanism: an edge vertex's skin-layer transfer exceeds an interior vertex's
    V = g.base.V
    edge = np.max(np.abs(V[:, [0, 2]]), 1) > half - 1e-6
    inner = np.max(np.abs(V[:, [0, 2]]), 1) < half - 2 * cell
    t_edge, t_inner = vt.layers()[0, edge, 0].mean(), vt.layers()[0, inner, 0].mean()
    assert t_edge > 1.2 * t_inner, (t_edge, t_inner)
    x_v = view.bake(vt.layers(), per_sample=True, alpha=s.fur.alpha).relight(L)
    x_p = view.bake(per_sample=True, transfer_at="points", bands=1, samples=DIRECTIONS, tau="traced",
                    alpha=s.fur.alpha).relight(L)
    gt = _gt(s, GT_SPP)
    on_skin = frac == 1.0                    # every sub-pixel ray reaches the skin: no silhouette
    near = on_skin & (dist < cell / 2)
    centre = on_skin & (dist > 0.5)
    assert near.sum() >= 20 and centre.sum() >= 50, (near.sum(), centre.sum())
    v_near, v_centre, p_all = z_stats(x_v, gt, near), z_stats(x_v, gt, centre), z_stats(x_p, gt, on_skin)
    obj = object_mask(gt, prt_luminance(x_p)[0], luminance(gt.mean), view)
    p_sil = z_stats(x_p, gt, obj & ~on_skin)
    _report("open boundary, vertex transfer, within half a cell of the edge", v_near, t0)
    _report("open boundary, vertex transfer, centre", v_centre, t0)
    _report("open boundary, per-point transfer, every pixel on the skin", p_all, t0)
    _report("open boundary, per-point transfer, silhouette pixels (not asserted)", p_sil, t0)
    print(f"[convergence] edge vertex transfer / interior: {t_edge / t_inner:.3f}")
    assert v_near.ratio > 1.10 and v_near.mean_z > 10 * v_near.mean_z_limit, str(v_near)
    assert_converged(v_centre, "vertex transfer in the plane's centre")
    assert_converged(p_all, "per-point transfer over the whole plane, cells at the edge included")


# ----------------------------------------------------------------- SH order under a real map
def test_error_falls_with_sh_order_under_envmap():
    needs_data("kerner-parking-lot")
    from furprt.groundtruth import render_groundtruth
    s = small("plane-121", **{"prt.subset": "all", "camera.resolution": [16, 16]})
    g = build_geometry(s)
    gt = render_groundtruth(s, "direct", 256)
    view = View(s, g, pixel_samples=4)
    light = Lighting.from_scene(s)
    errs = []
    for bands in (1, 2, 4, 6):
        td = precompute(s, geometry=g, subset="all", poly_order=-1, bands=bands, samples=256, tau="traced")
        img = view.bake(td.layers(), alpha=s.fur.alpha).relight(light.sh(bands))
        errs.append(float(np.sqrt(np.mean((img - gt.mean) ** 2))))
    # band 1 alone can overshoot (ringing of linear SH); from there the error falls with the order
    assert errs[1] > errs[2] > errs[3] and errs[3] < 0.6 * min(errs[0], errs[1]), errs
    errs_s = []
    for samples in (4, 32, 256):
        td = precompute(s, geometry=g, subset="all", poly_order=-1, bands=4, samples=samples, tau="traced")
        img = view.bake(td.layers(), alpha=s.fur.alpha).relight(light.sh(4))
        errs_s.append(float(np.sqrt(np.mean((img - gt.mean) ** 2))))
    assert errs_s[0] > errs_s[1] > errs_s[2], errs_s


def test_cli_render_points_matches_the_direct_ground_truth(tmp_path):
    """`furprt render --transfer-at points` is the approximation-off reference: under constant light it
    equals `furprt gt` within both images' noise (per-pixel z on luminance over object pixels)."""
    import json
    import subprocess
    import sys
    from conftest import ROOT
    from furprt.io import read_exr
    ov = ["--set", "lighting.kind=constant", "--set", "camera.resolution=[14,14]", "--set", "fur.fins=false"]
    cli = [sys.executable, "-m", "furprt.cli"]
    r = subprocess.run(cli + ["render", "plane-121", *ov, "--transfer-at", "points", "--tau", "traced", "--samples", "64",
                              "--set", "prt.pixel_samples=16", "--groups", "4", "-o", str(tmp_path / "p.exr"), "--json",
                              "--quiet"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert j["transfer_at"] == "points" and j["parameters_from"] == "scene" and j["groups"] == 4
    g = subprocess.run(cli + ["gt", "plane-121", *ov, "--spp", "512", "--out", str(tmp_path), "--json", "--quiet"],
                       capture_output=True, text=True, cwd=ROOT)
    assert g.returncode == 0, g.stderr
    gj = json.loads(g.stdout)
    from furprt.reports.metrics import Image, compute
    t = Image(read_exr(j["image"])[0], read_exr(j["variance"])[0], read_exr(j["variance_luminance"])[0][..., 0],
              read_exr(j["coverage"])[0][..., 0])
    ref = Image(read_exr(gj["mean"])[0], read_exr(gj["variance"])[0], read_exr(gj["variance_luminance"])[0][..., 0],
                read_exr(gj["coverage"])[0][..., 0])
    res = compute(t, ref, ["z_pass", "rmse"])
    assert res["z_pass"].value >= 0.99 and abs(res["z_pass"].info["mean_z"]) < res["z_pass"].info["mean_z_bound"], res
    assert res["rmse"].at_floor, res["rmse"].display()
