"""The method's derivative images against the ground truth's (issue 24).

The agreement tests use a plane of size 8 (its edges out of the camera's view: with planar tau
an open edge is an approximation, NOTES.md) with the 'uniform' hair pattern, per-point
transfer with every layer and no polynomial (every approximation off), at 12 x 12 pixels.
Each states the smallest change it can see (``detectable_rel_l2``, ``detectable_mean_rel``) and
has negative controls: alpha scaled inside the transfer only (x1.3 and x0.7: errors of both
signs) and a sign flip on a checkerboard half of the pixels (zero-mean).
"""
import json

import numpy as np
import pytest

from conftest import needs_data, small
from furprt.errors import ParameterError

PLANE = {"camera.resolution": [12, 12], "fur.pattern": "uniform", "mesh.size": 8.0}
OFF = {"sh_bands": 2, "samples": 64, "transfer_at": "points", "subset": "all", "poly_order": -1, "tau": "planar"}


def _checker(shape):
    i, j = np.indices(shape[:2])
    return np.where(((i + j) % 2 == 0)[..., None], -1.0, 1.0)


def _check_with_controls(scene, param, spp=256):
    from furprt.groundtruth.derivative import gt_derivative
    from furprt.method.derivative import derivative
    from furprt.reports.gradcheck import compare_derivatives
    gd = gt_derivative(scene, param, spp=spp, seed=1)
    md = derivative(scene, param, OFF, groups=8, seed=2)
    mask = md.coverage > 0
    cov = {"cm": md.covariance, "cg": gd.covariance}
    r = compare_derivatives(md.mean, md.variance, gd.mean, gd.variance, mask, **cov)
    flip = compare_derivatives(md.mean * _checker(md.mean.shape), md.variance, gd.mean, gd.variance, mask, **cov)
    for f in (1.1, 0.9):                      # a 10 % error of either sign fails where the check resolves it
        if r["detectable_mean_rel"] < 0.05:
            assert not compare_derivatives(md.mean * f, md.variance, gd.mean, gd.variance, mask, **cov)["agree"], f
    return r, flip, (gd, md, mask)


#: one fur colour for every layer (a list): materials.fur_albedo moves the whole fur's albedo
ONE_COLOUR = {"materials.fur_albedo": [[0.6, 0.45, 0.3]] * 16, "materials.fur_albedo_tip": None}


@pytest.fixture(scope="module")
def bandlimited(tmp_path_factory):
    from furprt.model.lighting import write_bandlimited_envmap
    c = np.zeros((4, 3)); c[0] = 3.0; c[1] = -1.2; c[2] = 0.3; c[3] = -0.3
    path = write_bandlimited_envmap(tmp_path_factory.mktemp("bl") / "bl.exr", c)     # 128 x 256: ~1e-4 error
    return {"lighting.kind": "envmap", "lighting.path": str(path)}


@pytest.mark.parametrize("param", ["materials.fur_albedo", "materials.skin_albedo", "lighting.scale"])
def test_method_derivative_matches_gt_under_constant_light(param):
    s = small("plane-121", **PLANE, **ONE_COLOUR, **{"lighting.kind": "constant"})
    r, flip, _ = _check_with_controls(s, param, spp=1024)    # 256 saw only 11 % (skin) with the channel covariance
    assert r["agree"], r
    assert r["detectable_rel_l2"] < 0.1 and r["detectable_mean_rel"] < 0.03, r       # what the check can see
    assert r["sign_agreement"] > 0.99 and r["n_significant"] > 300 and r["cosine"] > 0.99, r
    assert not flip["agree"] and flip["z_l2"] > 10 and flip["cosine"] < 0.2, flip   # zero-mean: half the signs flipped


@pytest.mark.parametrize("param", ["lighting.sh[1]", "materials.fur_albedo"])
def test_method_derivative_matches_gt_under_bandlimited_light(param, bandlimited):
    s = small("plane-121", **PLANE, **ONE_COLOUR, **bandlimited)
    r, flip, _ = _check_with_controls(s, param)
    assert r["agree"] and r["cosine"] > 0.95, {k: v for k, v in r.items() if k not in ("method", "groundtruth")}
    assert r["detectable_rel_l2"] < 0.2, r
    assert not flip["agree"], flip


@pytest.mark.slow
@pytest.mark.parametrize("light", ["constant", "bandlimited"])
def test_alpha_controls_fail_gradcheck(light, bandlimited):
    """alpha scaled inside the transfer only (x1.3, x0.7: both signs) and a checkerboard sign
    flip (zero-mean) each fail the check."""
    from furprt.method.derivative import derivative
    from furprt.reports.gradcheck import compare_derivatives
    s = small("plane-121", **PLANE, **ONE_COLOUR, **({"lighting.kind": "constant"} if light == "constant" else bandlimited))
    r, flip, (gd, md, mask) = _check_with_controls(s, "fur.alpha", spp=2048)
    assert r["sign_agreement"] > 0.9 and r["detectable_mean_rel"] < 0.3, r
    assert not flip["agree"], flip
    shifts = []
    for f in (1.3, 0.7):
        bad = derivative(s, "fur.alpha", OFF, groups=8, seed=2, alpha_factor=f)
        rb = compare_derivatives(bad.mean, bad.variance, gd.mean, gd.variance, mask, cm=bad.covariance, cg=gd.covariance)
        assert not rb["agree"], (f, rb)
        shifts.append(rb["z_mean"] - r["z_mean"])
    # each control moves the mean difference by more than 5 sigma, in opposite directions (the baseline
    # itself is off by ~3.5 sigma: see the xfail below, so "fails" alone would prove little)
    assert min(abs(x) for x in shifts) > 5 and shifts[0] * shifts[1] < 0, (shifts, r)
    assert flip["z_l2"] > r["z_l2"] + 5, (flip, r)


def test_alpha_derivative_matches_gt_with_approximations_off():
    """Once an xfail (method 8-12 % low, z_mean -3.3): the z figures then summed the channels as
    if independent, while one sample's channels share its path (SE 1.65x too small, see
    test_channel_covariance_matters); with the channel covariance they agree. 2048 spp: the check
    sees a mean error of ~22 % (detectable_mean_rel), the derivative being a small difference of
    a camera-side (+1.85) and a light-side (-1.74) term."""
    s = small("plane-121", **PLANE, **ONE_COLOUR, **{"lighting.kind": "constant"})
    r, flip, _ = _check_with_controls(s, "fur.alpha", spp=2048)
    assert r["agree"], r
    assert r["detectable_mean_rel"] < 0.3 and r["sign_agreement"] > 0.95, r
    assert not flip["agree"], flip


@pytest.mark.slow
def test_channel_covariance_matters():
    """The SE of the GT's image-summed d/d alpha: the spread over 8 seeds (256 spp) matches the SE
    from the channel covariance, and is 1.4x or more the SE of independent channels (the
    pre-covariance z_mean's; for albedo (0.6, 0.45, 0.3) fully correlated channels give 1.67x)."""
    from furprt.groundtruth.derivative import gt_derivative
    s = small("plane-121", **PLANE, **ONE_COLOUR, **{"lighting.kind": "constant"})
    runs = [gt_derivative(s, "fur.alpha", spp=256, seed=k) for k in range(8)]
    spread = np.std([r.mean.sum() for r in runs], ddof=1)
    se_cov = np.mean([np.sqrt(r.covariance.sum()) for r in runs])
    se_ind = np.mean([np.sqrt(r.variance.sum()) for r in runs])
    assert se_cov > 1.4 * se_ind, (se_cov, se_ind)
    # 7 degrees of freedom: the spread's SD is ~27 % of itself; the independent-channel SE is outside
    assert 0.55 < spread / se_cov < 1.6 and spread / se_ind > 1.2, (spread, se_cov, se_ind)


@pytest.mark.slow
def test_gt_ad_derivative_matches_independent_central_differences():
    """Forward AD (and CRN differences) of the GT against (I(a+h) - I(a-h)) / 2h of two
    independent 1024-spp renders, summed over the image (h = 10 % of alpha: curvature bias
    O(h^2) below the noise); the CRN estimator costs more variance than AD."""
    from furprt.groundtruth.derivative import gt_derivative
    from furprt.groundtruth.render import render_moments
    s = small("plane-121", **dict(PLANE, **{"lighting.kind": "constant", "camera.resolution": [8, 8]}))
    a, h = float(s.fur.alpha), 2.5
    hi = render_moments(s.with_overrides({"fur.alpha": a + h}), "direct", 1024, 11)
    lo = render_moments(s.with_overrides({"fur.alpha": a - h}), "direct", 1024, 12)
    fd = (hi.mean.astype(np.float64) - lo.mean).sum() / (2 * h)
    fd_se = np.sqrt(hi.variance.sum() + lo.variance.sum()) / (2 * h)
    ad = gt_derivative(s, "fur.alpha", spp=256, seed=3)
    crn = gt_derivative(s, "fur.alpha", spp=256, seed=4, estimator="crn", step=1.0)
    for d in (ad, crn):
        se = np.sqrt(d.variance.sum() + fd_se ** 2)
        assert abs(d.mean.sum() - fd) < 3 * se, (d.meta["estimator"], d.mean.sum(), fd, se)
    assert 3 * np.sqrt(ad.variance.sum()) < 0.2 * abs(fd)                  # the check resolves 20 % of it
    assert crn.variance.sum() > 2 * ad.variance.sum()                      # AD is the more efficient


@pytest.mark.slow
def test_variance_estimates_match_spread_across_seeds():
    from furprt.groundtruth.derivative import gt_derivative
    from furprt.method.derivative import derivative
    s = small("plane-121", **dict(PLANE, **{"lighting.kind": "constant", "camera.resolution": [10, 10]}))
    cfg = dict(OFF, samples=16)
    for make in (lambda k: gt_derivative(s, "fur.alpha", spp=16, seed=k),
                 lambda k: derivative(s, "fur.alpha", cfg, groups=4, pixel_samples=1, seed=k)):
        runs = [make(k) for k in range(8)]
        means = np.stack([r.mean for r in runs])
        m = runs[0].meta
        spread = means.var(0, ddof=1).mean()
        predicted = np.mean([r.variance.mean() for r in runs])
        # 8 seeds x 300 values: the spread is known to about 5 %
        assert abs(predicted / spread - 1) < 0.2, (m.get("estimator", "method"), predicted, spread)


@pytest.mark.parametrize("argv, match", [
    (["--param", "fur.layers"], "not differentiable"),
    (["--param", "fur.nope"], "not in scene"),
    (["--param", "lighting.sh[9]", "--sh-bands", "2"], "does not depend"),
    (["--param", "fur.alpha", "--estimator", "crn", "--step", "0"], "step"),
    (["--param", "fur.alpha", "--estimator", "crn", "--step", "nan"], "step"),
    (["--param", "fur.alpha", "--set", "fur.pattern=uniform", "--set", "fur.coverage=0"], "no fur"),
])
def test_bad_input_is_a_clear_error_exit_2(argv, match, capsys, tmp_path):
    from furprt.cli import main
    rc = main(["gradcheck", "plane-121", "--resolution", "4x4", "--json", "-o", str(tmp_path / "o")] + argv)
    out = capsys.readouterr().out
    assert rc == 2, out
    err = json.loads(out.strip().splitlines()[-1])["error"]
    assert match in err, err
    assert argv[1] in err or match in ("step", "no fur"), err          # the message names the parameter


def test_fur_albedo_tip_absent_names_the_key():
    from furprt.model.differentiable import parse_param
    s = small("plane-121", **{"materials.fur_albedo": [[0.5, 0.4, 0.3]] * 16, "materials.fur_albedo_tip": None})
    with pytest.raises(ParameterError, match="fur_albedo_tip.*not in scene"):
        parse_param(s, "materials.fur_albedo_tip")


def test_gradcheck_cli_writes_exrs_json_and_section(tmp_path, capsys):
    from furprt.cli import main
    from functools import partial
    from furprt.io import read_exr
    from furprt.reports.gradcheck import report_sections
    read_exr = partial(read_exr, allow_negative=True)           # derivatives and differences have signs
    needs_data("kerner-parking-lot")                            # plane-121's environment map
    out = tmp_path / "gradcheck"
    rc = main(["gradcheck", "plane-121", "--param", "materials.skin_albedo", "--resolution", "6x6", "--spp", "8",
               "--groups", "2", "--sh-bands", "2", "--samples", "8", "--json", "--quiet", "-o", str(out)])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    r = s["results"][0]
    for k in ("sign_agreement", "sign_agreement_se", "rel_l2", "rel_l2_se", "cosine", "cosine_se", "z_mean", "z_l2"):
        assert k in r
    w = r["written"]
    for k in ("method", "method-variance", "gt", "gt-variance", "difference"):
        img, meta = read_exr(w[k])
        assert img.shape[:2] == (6, 6) and np.all(np.isfinite(img))
    d = read_exr(w["difference"])[0]
    assert np.allclose(d, read_exr(w["method"])[0] - read_exr(w["gt"])[0], atol=1e-6)
    assert 'id="gradcheck"' in open(w["html"]).read() and "data:image/png" in open(w["html"]).read()
    sec = report_sections(tmp_path)                 # the study report's hook finds it, maps included
    assert sec.count('id="gradcheck"') == 1 and "data:image/png" in sec and "materials.skin_albedo" in sec


def test_study_gradients_flag_runs_the_gradient_study_and_writes_its_results(tmp_path, capsys, monkeypatch):
    """`furprt study --gradients` is wired to reports.gradstudy (its computation stubbed: the study
    itself runs in studies/gradients.py, minutes long); the JSON and .md land in -o."""
    import furprt.reports.gradstudy as gs
    from furprt.cli import main
    row = {"alpha": 25.0, "param": "fur.alpha", "config": "vertex transfer", "agree": False, "z_mean": 4.0,
           "z_l2": 1.0, "sign_agreement": 1.0, "sign_agreement_se": 0.0, "rel_l2": 0.1, "rel_l2_se": 0.02,
           "cosine": 0.99, "cosine_se": 0.01, "detectable_rel_l2": 0.05}
    seen = {}

    def fake_run(quick=False, progress=True, command=""):
        seen.update(quick=quick, command=command)
        return {"command": command, "commit": "x", "date": "d", "machine": {}, "versions": {}, "time_s": 0,
                "scene": "plane-121", "overrides": {}, "resolution": [8, 8], "gt_spp": 8, "groups": 2, "samples": 4,
                "rows": [row, {"alpha": 25.0, "param": "lighting.sh[6]", "config": "vertex, 2 SH bands",
                               "skipped": "does not depend"}]}
    monkeypatch.setattr(gs, "run", fake_run)
    assert main(["study", "plane-121", "--gradients", "--json", "--quiet", "-o", str(tmp_path)]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["checks"] == 1 and s["agree"] == 0 and seen["command"] == "furprt study --gradients"
    md = (tmp_path / "gradients.md").read_text()
    assert "| 25 | `fur.alpha` | vertex transfer | **no** | +4.0 |" in md and "n/a (method does not depend)" in md
    assert json.loads((tmp_path / "gradients.json").read_text())["rows"][0]["z_mean"] == 4.0


@pytest.mark.slow
def test_alpha_derivative_at_alpha_10_fails_by_the_sh_band_limit_alone():
    """The gradient study's one disagreement with every approximation of the transfer off (the alpha
    derivative at alpha 10, the plane's own hair pattern and map, traced tau) is the relit image's SH
    band limit (reports/gradstudy.py band_limit_rows, the README's isolation table, its own code here):
    under the plane's map the check fails at 4 bands and the z of the mean falls as bands are added
    (4, 6, 8), and under a light that 3 bands hold exactly it agrees. Controls under the band-limited
    light: the method's derivative x1.1 and x0.9 (both signs) and a checkerboard sign flip (zero-mean)
    must fail. Smallest mean change seen: ``detectable_mean_rel``, 5.9 % when written (z of the mean
    +0.5 at x1, -4.5 at x1.1, +5.5 at x0.9)."""
    from furprt.reports.gradcheck import compare_derivatives
    from furprt.reports.gradstudy import BAND_LIMIT_CASES, band_limit_rows
    needs_data("kerner-parking-lot")
    d = {}
    rows = {(r["light"], r["bands"]): r for r in band_limit_rows(derivatives=d)}
    assert set(rows) == set(BAND_LIMIT_CASES)
    z = [rows[("plane's map", b)]["z_mean"] for b in (4, 6, 8)]
    bl = rows[("band-limited light", 3)]
    assert not rows[("plane's map", 4)]["agree"] and bl["agree"] and z[0] > z[1] > z[2] > abs(bl["z_mean"]), rows
    md, gd, mask = d[("band-limited light", 3)]
    cmp = lambda m: compare_derivatives(m, md.variance, gd.mean, gd.variance, mask, cm=md.covariance, cg=gd.covariance)
    for f in (1.1, 0.9):
        assert not cmp(md.mean * f)["agree"], f
    assert not cmp(md.mean * _checker(md.mean.shape))["agree"]
    assert bl["detectable_mean_rel"] < 0.1, bl
