"""Every number means what its label says: masks, both noises, standard errors, noise floors, FLIP."""
import math

import numpy as np
import pytest
from scipy.stats import t as student_t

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


# ----------------------------------------------------------------- standard errors over seeds
def _estimated(rng, mu, sigma, K, corr):
    """An image (N, 3) of the mean of K samples per pixel and its ESTIMATED variance of the mean
    (ddof 1, K - 1 degrees of freedom; luminance variance with the channels' covariance): each
    sample is a grey component shared by the channels (fraction ``corr`` of the variance) plus
    a component of its own per channel."""
    from furprt.imaging import luminance
    n = len(mu)
    s = mu[:, None, :] + sigma[:, None, :] * (math.sqrt(corr) * rng.normal(size=(n, K, 1))
                                              + math.sqrt(1 - corr) * rng.normal(size=(n, K, 3)))
    return s.mean(1), s.var(1, ddof=1) / K, luminance(s).var(1, ddof=1) / K


def _old_mse_se(d2, v):
    """The standard error this module reported before issue 17: sqrt(sum(2 v^2 + 4 max(d^2 - v, 0) v)) / n
    over channels as independent terms, with the clipped squared bias and no term for the variance
    estimates' own noise."""
    return float(np.sqrt(np.sum(2 * v * v + 4 * np.maximum(d2 - v, 0.0) * v))) / d2.size


def _over_seeds(seeds, *, bias=0.0, Kx=4, Kr=32, corr=0.7, rel=0.1, names=("rmse", "relmse", "psnr"), side=32):
    """Per seed: the metrics of a test image (truth + bias, Kx samples per pixel) against a
    reference (Kr samples), both with relative noise ``rel`` of the pixel mean and estimated
    variances, plus the old standard error and the old relMSE (weight of the noisy reference)."""
    mu = 0.2 + 0.8 * np.random.default_rng(123).random((side * side, 3))
    sh = (side, side)
    rows = []
    for sd in seeds:
        rng = np.random.default_rng(sd)
        xm, xv, xy = _estimated(rng, mu + bias, rel * mu * math.sqrt(Kx), Kx, corr)
        rm, rv, ry = _estimated(rng, mu, rel * mu * math.sqrt(Kr), Kr, corr)
        X = M.Image(xm.reshape(*sh, 3), xv.reshape(*sh, 3), xy.reshape(sh), np.ones(sh), dof=Kx - 1)
        R = M.Image(rm.reshape(*sh, 3), rv.reshape(*sh, 3), ry.reshape(sh), np.ones(sh), dof=Kr - 1)
        res = M.compute(X, R, list(names))
        d2, v = (xm - rm) ** 2, xv + rv
        w_old = 1.0 / (rm * rm + 1e-2 * rm.mean() ** 2)
        rows.append({"res": res, "old_se": _old_mse_se(d2, v), "old_relmse": float(np.mean(w_old * (d2 - v)))})
    return rows


def _col(rows, f):
    return np.array([f(r) for r in rows], float)


def test_corrected_mse_and_relmse_standard_errors_match_their_spread_over_seeds():
    """Zero error, estimated variances (the test's from 4 samples: 3 dof; the reference's from 32),
    channels correlated as a renderer's are, 200 seeds: the corrected MSE and relMSE are unbiased
    (their mean over seeds within 3 standard errors of 0) and the standard error each reports is
    their spread over seeds within 20 %. Negative control: the relMSE weighted by the noisy
    reference alone is biased upward by more than 3 standard errors (measured +10). About 1.5 s."""
    rows = _over_seeds(range(200))
    mse = _col(rows, lambda r: r["res"]["rmse"].info["mse_corrected"])
    mse_se = _col(rows, lambda r: r["res"]["rmse"].info["mse_se"])
    rel = _col(rows, lambda r: r["res"]["relmse"].corrected)
    rel_se = _col(rows, lambda r: r["res"]["relmse"].se)
    old_rel = _col(rows, lambda r: r["old_relmse"])
    n = len(rows)
    for name, val, se in (("mse", mse, mse_se), ("relmse", rel, rel_se)):
        spread = val.std(ddof=1)
        assert abs(se.mean() / spread - 1) < 0.2, (name, se.mean(), spread)
        assert abs(val.mean()) < 3 * spread / math.sqrt(n), (name, val.mean(), spread / math.sqrt(n))
    # the reference's own noise in its weight: biased
    assert old_rel.mean() > 3 * old_rel.std(ddof=1) / math.sqrt(n), (old_rel.mean(), old_rel.std(ddof=1) / math.sqrt(n))
    # the PSNR's floor is stated from the same corrected MSE and SE: no pure-noise PSNR is "measured"
    assert np.mean([r["res"]["psnr"].at_floor for r in rows]) > 0.9


def test_at_the_noise_floor_is_granted_at_two_sigma():
    """Zero error, independent channels, variances from 16 samples, 1000 seeds of 32 x 32: the
    corrected MSE's standard error matches its spread within 20 % and "at the noise floor" holds
    ~97.7 % of the time (2 sigma; measured 97.9 %). Negative control: the old formula's standard
    error is more than 20 % too large (measured 1.39x), so it grants the floor at ~2.8 sigma
    (measured 99.9 %). About 11 s."""
    rows = _over_seeds(range(1000), Kx=16, Kr=16, corr=0.0, names=("rmse",))
    mse = _col(rows, lambda r: r["res"]["rmse"].info["mse_corrected"])
    se = _col(rows, lambda r: r["res"]["rmse"].info["mse_se"])
    old = _col(rows, lambda r: r["old_se"])
    spread = mse.std(ddof=1)
    assert abs(se.mean() / spread - 1) < 0.2, (se.mean(), spread)
    assert old.mean() / spread > 1.2, (old.mean(), spread)                   # the old formula fails the 20 % test
    rate = np.mean([r["res"]["rmse"].at_floor for r in rows])
    old_rate = np.mean(mse < M.DETECT_SIGMAS * old)
    assert 0.965 <= rate <= 0.99, rate
    assert old_rate >= 0.995, old_rate


@pytest.mark.parametrize("sigmas", [4, 10])
def test_a_true_error_is_measured_without_bias_and_detected(sigmas):
    """A uniform bias whose true MSE is ``sigmas`` standard errors (of the zero-error case), 200
    seeds, estimated variances: the corrected MSE's mean over seeds is within 3 standard errors
    of the true MSE; at 4 SE it is at the noise floor on few seeds (~2.3 % expected: below 10 %);
    at 10 SE every seed detects it and the RMSE's and PSNR's standard errors match their
    spread within 20 % (measured: mean within 0.5 SE; SE / spread 0.95-1.11). About 2.5 s each."""
    zero = _over_seeds(range(1000, 1040), names=("rmse",))
    se0 = float(np.mean([r["res"]["rmse"].info["mse_se"] for r in zero]))
    b = math.sqrt(sigmas * se0)
    rows = _over_seeds(range(200), bias=b)
    mse = _col(rows, lambda r: r["res"]["rmse"].info["mse_corrected"])
    mse_se = _col(rows, lambda r: r["res"]["rmse"].info["mse_se"])
    n = len(rows)
    assert abs(mse.mean() - b * b) < 3 * mse.std(ddof=1) / math.sqrt(n), (mse.mean(), b * b)
    assert abs(mse_se.mean() / mse.std(ddof=1) - 1) < 0.2
    floor = np.mean([r["res"]["rmse"].at_floor for r in rows])
    if sigmas == 4:
        assert floor < 0.1, floor
    else:
        assert floor == 0
        for name in ("rmse", "psnr"):
            val = _col(rows, lambda r: r["res"][name].corrected)
            se = _col(rows, lambda r: r["res"][name].se)
            assert abs(se.mean() / val.std(ddof=1) - 1) < 0.2, (name, se.mean(), val.std(ddof=1))
