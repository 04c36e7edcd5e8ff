"""Every number means what its label says: masks, both noises, standard errors, noise floors, FLIP."""
import math

import numpy as np
import pytest
from scipy.stats import t as student_t

from conftest import small
from furprt.errors import ParameterError
from furprt.reports import metrics as M


def _pair(rng, shape=(48, 48), sigma=0.01, bias=0.0, bg=0.25):
    """A reference with a black background ring and a test image = truth + bias + noise."""
    H, W = shape
    yy, xx = np.mgrid[0:H, 0:W]
    obj = np.hypot(yy - H / 2, xx - W / 2) < (1 - bg) * H / 2
    truth = (0.2 + 0.6 * rng.random((H, W, 3))) * obj[..., None]
    var = np.where(obj[..., None], sigma ** 2, 0.0) * np.ones((H, W, 3))
    ref = truth + rng.normal(size=truth.shape) * np.sqrt(var)
    test = truth + bias * obj[..., None] + rng.normal(size=truth.shape) * np.sqrt(var)
    cov = obj.astype(float)
    return M.Image(test, var, None, cov), M.Image(ref, var, None, cov), obj


def test_registry_lists_valid_names():
    with pytest.raises(ParameterError, match="valid metrics: rmse, relmse, psnr, ssim, flip, delta_e_2000, z_pass"):
        M.metric("mse2")
    rng = np.random.default_rng(0)
    t, r, _ = _pair(rng)
    with pytest.raises(ParameterError, match="shapes differ"):
        M.compute(M.Image(t.mean[:2]), r)


def test_noise_only_is_at_the_noise_floor_and_never_clamped():
    """Test = another noisy sample of the truth: the corrected RMSE cannot be told from noise, and says so."""
    rng = np.random.default_rng(1)
    at_floor = 0
    for k in range(20):
        t, r, obj = _pair(rng)
        res = M.compute(t, r, ["rmse", "relmse", "psnr", "z_pass"])
        rm = res["rmse"]
        # the raw RMSE is what both noises predict, the floor says it
        assert abs(rm.value / rm.noise_floor - 1) < 0.05
        at_floor += rm.at_floor
        if rm.at_floor:
            assert rm.display().startswith("at the noise floor (< ") and rm.upper > 0
            assert res["psnr"].display().startswith("at the noise floor (> ")
        assert res["z_pass"].value > 0.99
        assert rm.pixels == int(obj.sum())
    # below twice its standard error ~97.7 % of the time for pure noise
    assert at_floor >= 17


def test_bias_is_detected_with_an_honest_standard_error():
    """A bias of half the combined noise per pixel: corrected RMSE recovers it; its standard error covers the truth."""
    rng = np.random.default_rng(2)
    hits, vals = 0, []
    for k in range(30):
        t, r, _ = _pair(rng, bias=0.01)
        rm = M.compute(t, r, ["rmse"])["rmse"]
        assert not rm.at_floor and rm.significance > 2
        vals.append(rm.corrected)
        hits += abs(rm.corrected - 0.01) < 3 * rm.se
    assert abs(np.mean(vals) - 0.01) < 3e-4
    assert hits >= 27
    assert "±" in rm.display()


def test_mask_excludes_background_and_whole_frame_is_on_request():
    rng = np.random.default_rng(3)
    t, r, obj = _pair(rng, bias=0.02)
    masked = M.compute(t, r, ["rmse"])["rmse"]
    frame = M.compute(t, r, ["rmse"], whole_frame=True)["rmse"]
    frac = obj.mean()
    assert abs(masked.corrected - 0.02) < 2e-3
    assert abs(frame.corrected - 0.02 * np.sqrt(frac)) < 2e-3           # diluted by the background's share
    assert frame.pixels == obj.size and masked.pixels == obj.sum() and frame.region == "frame"
    with pytest.raises(ParameterError, match="no object pixels"):
        M.compute(M.Image(np.zeros((4, 4, 3))), M.Image(np.zeros((4, 4, 3))))


def test_z_pass_uses_both_variances_on_luminance():
    """Two equally noisy images: with only the reference's variance the z-test fails too often."""
    rng = np.random.default_rng(4)
    t, r, obj = _pair(rng, sigma=0.02)
    both = M.compute(t, r, ["z_pass"])["z_pass"]
    one = M.compute(M.Image(t.mean, None, None, t.coverage), r, ["z_pass"])["z_pass"]
    assert both.value > 0.99 and one.value < 0.98
    assert abs(both.info["mean_z"]) < both.info["mean_z_bound"]
    # the luminance variance includes the channel covariance when given
    Y = M.z_map(t, r)
    assert Y.shape == obj.shape


def test_flip_map_has_image_shape_and_ignores_background_extent():
    """FLIP's exposure range comes from the reference's object pixels, so padding the frame with
    black background changes neither the exposures nor the object's mean FLIP."""
    rng = np.random.default_rng(5)
    t, r, obj = _pair(rng, bias=0.05, shape=(32, 32))
    a = M.compute(t, r, ["flip"])["flip"]
    pad = lambda im: M.Image(np.pad(im.mean, ((16, 16), (16, 16), (0, 0))), np.pad(im.var, ((16, 16), (16, 16), (0, 0))),
                             None, np.pad(im.coverage, 16))
    b = M.compute(pad(t), pad(r), ["flip"])["flip"]
    assert a.info["start_exposure"] == pytest.approx(b.info["start_exposure"], rel=1e-6)
    assert a.value == pytest.approx(b.value, rel=1e-3)
    fm = M.flip_map(t.mean, r.mean, M.flip_exposure(r.mean[obj]))
    assert fm.shape == (32, 32)


def test_masked_error_holds_when_the_camera_moves_back(tmp_path):
    """The same scene and configuration from twice as far: the object covers ~1/4 of the pixels; the
    masked corrected RMSE stays within noise while the whole-frame RMSE falls."""
    from furprt.reports.study import Study
    res = {}
    for name, origin in (("near", [0.0, 0.6, 2.6]), ("far", [0.0, 1.2, 5.2])):
        st = Study(["sphere"], out=tmp_path / name,
                   subsets="1,16", poly_orders=[0], sh_bands=[2], samples=[16], gt_spp=64, resolution=[32, 32],
                   modes=["direct"], overrides={"camera.origin": origin, "camera.fov": 40.0}, progress=False, frames=1)
        res[name] = st.run()[0]
    near, far = res["near"], res["far"]
    assert far["direct_object_pixels"] < 0.4 * near["direct_object_pixels"]
    e_n, e_f = near["direct_rmse"], far["direct_rmse"]
    se = np.hypot(near["direct_rmse_se"], far["direct_rmse_se"])
    assert abs(e_n - e_f) < 4 * se, (e_n, e_f, se)
    assert far["direct_rmse_frame"] < 0.7 * near["direct_rmse_frame"]


def test_z_pass_floor_follows_the_variance_estimates_degrees_of_freedom():
    """A method variance from 4 groups (3 dof) makes z Student-t: noise alone passes ~0.94, not
    0.997, and the floor says so; with the variance known exactly the floor is 0.9973."""
    rng = np.random.default_rng(3)
    H = W = 120
    g = rng.normal(1.0, 0.1, (4, H, W, 1)) * np.ones(3)          # 4 independent group means
    mean = g.mean(0)
    var = g.var(0, ddof=1) / 4
    ref = M.Image(np.ones((H, W, 3)), np.full((H, W, 3), 1e-12), dof=math.inf)
    est = M.compute(M.Image(mean, var, var[..., 0], dof=3), ref, ["z_pass"])["z_pass"]
    assert abs(est.noise_floor - (2 * student_t.cdf(3, 3) - 1)) < 1e-3
    assert abs(est.value - est.noise_floor) < 4 * est.info["floor_se"], est
    assert est.value < 0.97                                     # the normal floor would call this a failure
    exact = M.compute(M.Image(mean, np.full((H, W, 3), 0.01 / 4), np.full((H, W), 0.01 / 4)), ref, ["z_pass"])["z_pass"]
    assert abs(exact.noise_floor - math.erf(3 / math.sqrt(2))) < 1e-6
    assert abs(exact.value - exact.noise_floor) < 4 * exact.info["floor_se"] + 1e-3
