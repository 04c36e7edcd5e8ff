"""``calibrate`` (issue 21 item 2): recovery of alpha and the fur albedo from a ground truth rendered at
other values, its negative control, the CLI's bad input (exit 2) and the results folder's report."""
import json
import math

import numpy as np
import pytest

from conftest import needs_data, small
from furprt.errors import FurprtError, InputError, ParameterError


# -- bad input: refused before any rendering -------------------------------------------------

@pytest.mark.parametrize("argv, match, names", [
    (["--fit", "fur.layers"], "not differentiable", "fur.layers"),
    (["--fit", "fur.nope"], "not in scene", "fur.nope"),
    (["--fit", "lighting.sh[0]"], "not fitted by calibrate", "lighting.sh[0]"),
    (["--fit", " , "], "empty", "fit"),
    (["--fit", "fur.alpha,fur.alpha"], "named twice", "fur.alpha"),
    (["--fit", "fur.alpha", "--steps", "0"], "expected an integer >= 1", "steps = 0"),
    (["--fit", "fur.alpha", "--lr", "-1"], "expected a finite number > 0", "lr = -1"),
    (["--fit", "fur.alpha", "--against", "both"], "expected one of", "'both'"),
    (["--fit", "fur.alpha", "--decay", "0"], "expected a number in (0, 1]", "decay = 0"),
    (["--fit", "fur.alpha", "--groups", "1"], "expected >= 2", "groups = 1"),
    (["--fit", "fur.alpha", "--reference", "/nonexistent/mean.exr"], "no such file", "/nonexistent/mean.exr"),
])
def test_bad_input_is_a_clear_error_exit_2(argv, match, names, capsys, tmp_path, monkeypatch):
    import furprt.reports.calibrate as C
    from furprt.cli import main
    import furprt.groundtruth.render as R
    monkeypatch.setattr(C, "_Method", None)          # any work past the checks would fail otherwise
    monkeypatch.setattr(R, "render_groundtruth", None)
    rc = main(["calibrate", "plane-121", "--resolution", "4x4", "--json", "-o", str(tmp_path / "o")] + argv)
    out = capsys.readouterr().out
    assert rc == 2, out
    err = json.loads(out.strip().splitlines()[-1])["error"]
    assert match in err and names in err, err


def test_reference_of_the_wrong_size_names_both_sizes(tmp_path, capsys, monkeypatch):
    import furprt.reports.calibrate as C
    from furprt.cli import main
    from furprt.io import write_exr
    monkeypatch.setattr(C, "_Method", None)
    write_exr(tmp_path / "m.exr", np.ones((5, 4, 3), np.float32))
    rc = main(["calibrate", "plane-121", "--fit", "fur.alpha", "--resolution", "4x4", "--json",
               "--reference", str(tmp_path / "m.exr"), "-o", str(tmp_path / "o")])
    err = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["error"]
    assert rc == 2 and "(5, 4, 3)" in err and "(4, 4, 3)" in err and "4x4" in err, err
    s = small("plane-121", **{"camera.resolution": [4, 4]})
    with pytest.raises(InputError, match="negative"):
        C.calibrate(s, "fur.alpha", reference=(np.ones((4, 4, 3)), -np.ones((4, 4, 3))))
    assert issubclass(ParameterError, FurprtError)
    no_tip = small("plane-121", **{"materials.fur_albedo": [[0.5, 0.4, 0.3]] * 16, "materials.fur_albedo_tip": None})
    with pytest.raises(ParameterError, match="fur_albedo_tip.*not in scene"):
        C.calibrate(no_tip, "materials.fur_albedo_tip")
    with pytest.raises(ParameterError, match="one fur albedo per layer"):
        C.calibrate(no_tip, ["materials.fur_albedo"])


def test_cli_writes_the_results_folder_and_report_shows_it(tmp_path, capsys):
    from furprt.cli import main
    from furprt.io import read_exr
    needs_data("kerner-parking-lot")                            # plane-121's environment map
    out = tmp_path / "cal"
    rc = main(["calibrate", "plane-121", "--fit", "fur.alpha,materials.fur_albedo", "--resolution", "6x6",
               "--spp", "8", "--groups", "2", "--sh-bands", "2", "--samples", "8", "--steps", "2", "--json",
               "--quiet", "-o", str(out)])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert set(s["values"]) == {"fur.alpha", "materials.fur_albedo"} and len(s["values"]["materials.fur_albedo"]) == 3
    doc = json.loads((out / "calibration.json").read_text())
    assert doc["kind"] == "calibration" and len(doc["loss"]) == len(doc["trajectory"]) == doc["steps_run"] + 1
    assert doc["trajectory"][0]["fur.alpha"] == pytest.approx(25.0, rel=1e-6)      # the scene's value is the start
    assert doc["trajectory"][1]["fur.alpha"] != doc["trajectory"][0]["fur.alpha"]  # Adam moved it
    for k in ("before", "after", "reference", "before-variance", "after-variance", "reference-variance"):
        img, _ = read_exr(out / f"{k}.exr")
        assert img.shape == (6, 6, 3) and np.all(np.isfinite(img))
    rc = main(["report", str(out), "-o", str(tmp_path / "rep")])
    assert rc == 0
    page = (tmp_path / "rep" / "index.html").read_text()
    assert 'id="calibration"' in page and "<svg" in page and page.count("data:image/png") == 3
    assert "fur.alpha" in page and "Trajectory" in page
    assert '<link rel="stylesheet" href="report.css">' in page and (tmp_path / "rep" / "report.css").is_file()
    assert json.loads((tmp_path / "rep" / "report.json").read_text())["kind"] == "calibration"
    # the written target as --reference: the same loss at the start (same views, same image)
    rc = main(["calibrate", "plane-121", "--fit", "fur.alpha", "--resolution", "6x6", "--groups", "2", "--sh-bands",
               "2", "--samples", "8", "--steps", "1", "--json", "--quiet", "--reference", str(out / "reference.exr"),
               "--reference-variance", str(out / "reference-variance.exr"), "-o", str(tmp_path / "cal2")])
    assert rc == 0
    doc2 = json.loads((tmp_path / "cal2" / "calibration.json").read_text())
    assert doc2["against"] == "reference" and doc2["meta"]["reference"] == "given"
    assert doc2["loss"][0] == pytest.approx(doc["loss"][0], rel=1e-4)


# -- recovery against a ground truth rendered at other values ---------------------------------
# plane-121 at 16x16, its albedos, ground truth (direct) at alpha = 40, 256 spp; the method with 64
# directions and 2 view groups (its other settings the scene's). Measured on this plane (README,
# "Calibration by gradients"): alpha and the root fur albedo are not separately identifiable at this
# size (the ground truth at alpha 40 is matched within its noise by alpha ~ 25-31 with a darker root
# albedo, and by alpha ~ 30 with the albedo held at x0.7), so the test fits alpha with the albedos
# known, and the control is a target the method cannot reach.
_CFG = {"samples": 64}
_G = 2
ALPHA_TOL = 0.03            # the issue's bound; measured 40.76 (+1.9 %, deterministic seeds): studies/calibration.py --recovery


@pytest.fixture(scope="module")
def truth():
    from furprt.groundtruth.render import render_groundtruth
    from furprt.reports.calibrate import loss_terms, method_image
    needs_data("kerner-parking-lot")
    s = small("plane-121", **{"fur.alpha": 40.0})
    gt = render_groundtruth(s, "direct", 256, 0)
    m, v, mask = method_image(s, _CFG, groups=_G)
    return gt, loss_terms(m, v, gt.mean, gt.variance, mask)       # the method's own floor at the true values


@pytest.fixture(scope="module")
def alpha_fit(truth):
    from furprt.reports.calibrate import calibrate
    gt, _ = truth
    return calibrate(small("plane-121", **{"fur.alpha": 10.0}), "fur.alpha", reference=(gt.mean, gt.variance),
                     steps=40, lr=0.15, groups=_G, config=_CFG)


def test_alpha_is_recovered_and_the_loss_reaches_the_floor_at_the_truth(alpha_fit, truth):
    _, (L_true, se_true) = truth
    c = alpha_fit
    assert c.start["fur.alpha"] == 10.0 and c.trajectory[0]["fur.alpha"] == pytest.approx(10.0)
    assert c.values["fur.alpha"] == pytest.approx(40.0, rel=ALPHA_TOL)
    assert c.loss[0] > L_true + 10 * se_true                                  # the start is far off
    assert c.loss[-1] <= L_true + 2 * math.hypot(se_true, c.loss_se[-1])     # the method's floor at the truth
    assert all(math.isfinite(x) for x in c.loss) and len(c.trajectory) == len(c.loss)
    print(f"alpha {c.values['fur.alpha']:.3f}; loss {c.loss[-1]:.3g} +- {c.loss_se[-1]:.2g}, at the truth "
          f"{L_true:.3g} +- {se_true:.2g}; {len(c.loss) - 1} steps")


def test_an_unreachable_target_does_not_reach_the_floor(truth):
    """Negative control: the same fit against the ground truth times a +-20 % pixel checkerboard (a
    zero-mean change no alpha gives) stays well above the noise floor, and is not reported converged.
    (A uniform x1.3 is not a control here: alpha absorbs most of it, measured 3.3 SE above the floor.)"""
    from furprt.reports.calibrate import calibrate
    gt, _ = truth
    y, x = np.indices(gt.mean.shape[:2])
    f = np.where((x + y) % 2 == 0, 1.2, 0.8)[:, :, None]
    c = calibrate(small("plane-121", **{"fur.alpha": 10.0}), "fur.alpha", reference=(f * gt.mean, f * f * gt.variance),
                  steps=6, lr=0.15, groups=_G, config=_CFG)
    assert not c.converged
    assert c.loss[-1] > 10 * c.loss_se[-1]


# -- the reverse-mode gradient against central differences of the same loss --------------------

def _loss_and_grad(method, keys, u, ref):
    from furprt.jit import dr, mi
    import furprt.reports.calibrate as C
    g = mi.Float(ref.astype(np.float32).ravel())
    us = {k: (mi.Float(float(u[k])) if k == "fur.alpha" else mi.Color3f(*[float(x) for x in u[k]])) for k in keys}
    for v in us.values():
        dr.enable_grad(v)
    imgs = method.images({k: C._from_opt(k, us[k]) for k in keys})
    m = sum(i.array for i in imgs) * (1.0 / len(imgs))
    L = dr.sum(dr.square(m - g))
    dr.backward(L)
    return float(L[0]), {k: np.asarray(dr.grad(us[k]), np.float64).ravel() for k in keys}


def test_reverse_gradient_matches_central_differences_and_a_wrong_transfer_tangent_fails(monkeypatch):
    """d loss / d (log alpha, logit albedo) by the reverse pass against central differences of the
    loss (step 1e-2: the loss is smooth in both; float32 images), at alpha 20 against a target at
    alpha 30; both within 1 % (the smallest error the test sees; measured ratio 1.0000 for both).
    Control: the vertex transfer's alpha tangent dropped (the transfer held at alpha0): its alpha
    gradient must be off by more than 10 % (measured: -0.11 times the central difference)."""
    import furprt.reports.calibrate as C
    from furprt.method.derivative import method_settings
    needs_data("kerner-parking-lot")
    cfg = {"samples": 16, "sh_bands": 3}
    s = small("plane-121", **{"fur.alpha": 20.0, "camera.resolution": [8, 8]})
    ref = C.method_image(small("plane-121", **{"fur.alpha": 30.0, "camera.resolution": [8, 8]}), cfg, groups=2)[0]
    keys = ["fur.alpha", "materials.fur_albedo"]
    st = method_settings(s, cfg)
    method = C._Method(s, st, groups=2, resolution=None, seed=0, params=C._check_fit(s, keys, st))
    u = {"fur.alpha": np.log(20.0), "materials.fur_albedo": np.log(np.array([0.45, 0.3, 0.18]) / (1 - np.array([0.45, 0.3, 0.18])))}
    _, grad = _loss_and_grad(method, keys, u, ref)
    h = 1e-2
    fd = lambda k, i: (_loss_and_grad(method, keys, _shift(u, k, i, h), ref)[0]
                       - _loss_and_grad(method, keys, _shift(u, k, i, -h), ref)[0]) / (2 * h)
    fa, fb = fd("fur.alpha", 0), fd("materials.fur_albedo", 0)
    print(f"reverse / central: alpha {grad['fur.alpha'][0] / fa:.4f}, albedo (red) {grad['materials.fur_albedo'][0] / fb:.4f}")
    assert grad["fur.alpha"][0] == pytest.approx(fa, rel=0.01)
    assert grad["materials.fur_albedo"][0] == pytest.approx(fb, rel=0.01)
    real = C._Method._vertex_transfer
    monkeypatch.setattr(C._Method, "_vertex_transfer", lambda self, a: (real(self, a)[0], 0 * real(self, a)[1]))
    _, wrong = _loss_and_grad(method, keys, u, ref)
    print(f"control (no transfer tangent): alpha {wrong['fur.alpha'][0] / fa:.4f}")
    assert abs(wrong["fur.alpha"][0] / fa - 1) > 0.1


def _shift(u, k, i, h):
    v = {a: np.array(b, np.float64, copy=True) for a, b in u.items()}
    v[k] = v[k] + h * (np.arange(v[k].size) == i).reshape(v[k].shape)
    return {a: (float(b) if b.ndim == 0 else b.tolist()) for a, b in v.items()}


# -- several targets at once (calibrate(..., targets=...)) --------------------------------------

def test_targets_sum_the_losses_and_a_bad_target_is_refused():
    """A second target identical to the first doubles the loss (SE x sqrt 2) and leaves Adam's path
    unchanged (the gradient only doubles); a second, different view adds its own loss; a target
    whose reference has the wrong size is refused naming both sizes. (A target that were dropped
    would fail the doubling; one added twice would give x3.)"""
    from furprt.reports.calibrate import calibrate, method_image
    needs_data("kerner-parking-lot")
    cfg = {"samples": 8, "sh_bands": 2}
    ov = {"camera.resolution": [6, 6]}
    s = small("plane-121", **dict(ov, **{"fur.alpha": 20.0}))
    ref = method_image(small("plane-121", **dict(ov, **{"fur.alpha": 30.0})), cfg, groups=2)[:2]
    kw = dict(reference=ref, steps=2, groups=2, config=cfg)
    one = calibrate(s, "fur.alpha", **kw)
    two = calibrate(s, "fur.alpha", targets=[(s, ref)], **kw)
    assert two.loss[0] == pytest.approx(2 * one.loss[0], rel=1e-6)
    assert two.loss_se[0] == pytest.approx(math.sqrt(2) * one.loss_se[0], rel=1e-6)
    assert [t["fur.alpha"] for t in two.trajectory] == pytest.approx([t["fur.alpha"] for t in one.trajectory], rel=1e-3)
    assert two.meta["targets"] == 2 and one.meta["targets"] == 1
    graze = small("plane-121", **dict(ov, **{"fur.alpha": 20.0, "camera.origin": [0.0, 0.45, 2.2]}))
    gref = method_image(small("plane-121", **dict(ov, **{"fur.alpha": 30.0, "camera.origin": [0.0, 0.45, 2.2]})),
                        cfg, groups=2)[:2]
    mixed = calibrate(s, "fur.alpha", targets=[(graze, gref)], **dict(kw, steps=1))
    alone = calibrate(graze, "fur.alpha", **dict(kw, reference=gref, steps=1))
    assert mixed.loss[0] == pytest.approx(one.loss[0] + alone.loss[0], rel=1e-6)
    assert alone.loss[0] != pytest.approx(one.loss[0], rel=1e-3)           # the second view is another target
    with pytest.raises(InputError, match=r"\(5, 6, 3\).*\(6, 6, 3\)"):
        calibrate(s, "fur.alpha", targets=[(s, (np.ones((5, 6, 3)), None))], **kw)


def test_a_calibration_inside_a_study_folder_is_reported(tmp_path, capsys):
    """A ``furprt calibrate`` folder inside a study's results folder gets its section in the study's
    report with no flag; a subfolder whose calibration.json is not a calibration's output does not.
    The length x alpha, rotation and interreflection studies' JSONs in the folder get theirs (one chart each);
    a damaged JSON is a named error."""
    import shutil
    import furprt
    from furprt.cli import main
    from furprt.reports.html import write_report
    needs_data("kerner-parking-lot")
    st = furprt.Study(["sphere"], out=tmp_path / "st", subsets="1,4,7,10,13,16", poly_orders=[1], sh_bands=[2],
                      samples=[16], gt_spp=4, resolution=[8, 8], modes=["direct"], progress=False)
    st.run()
    assert 'id="calibration"' not in write_report(st.out, tmp_path / "rep0").read_text()
    rc = main(["calibrate", "plane-121", "--fit", "fur.alpha", "--resolution", "6x6", "--spp", "4", "--groups", "2",
               "--sh-bands", "2", "--samples", "8", "--steps", "1", "--quiet", "-o", str(st.out / "cal")])
    assert rc == 0
    (st.out / "other").mkdir()
    (st.out / "other" / "calibration.json").write_text('{"kind": "something else"}')
    page = write_report(st.out, tmp_path / "rep").read_text()
    assert page.count('id="calibration"') == 1 and "Calibration of fur.alpha on plane-121" in page
    assert "furprt accuracy report" in page
    # the studies' JSONs (and the length x alpha chart) in the folder: their sections; a damaged one: a named error
    import pathlib
    res = pathlib.Path(__file__).resolve().parent.parent / "benchmarks" / "results"
    for n in ("length_alpha.json", "length_alpha.svg", "rotation.json", "interreflection.json"):
        shutil.copy(res / n, st.out / n)
    assert 'id="length-alpha"' not in page and 'id="rotation"' not in page and 'id="interreflection"' not in page
    page2 = write_report(st.out, tmp_path / "rep2").read_text()
    assert 'id="length-alpha"' in page2 and page2.count("<svg") == page.count("<svg") + 3
    assert 'id="rotation"' in page2 and 'id="interreflection"' in page2 and "furprt accuracy report" in page2
    (st.out / "rotation.json").write_text('{"rows": []}')
    with pytest.raises(InputError, match="rotation.json: not the output of studies/rotation.py"):
        write_report(st.out, tmp_path / "rep3")
    (st.out / "length_alpha.json").write_text('{"configs": [{"rows": [{}]}]}')
    with pytest.raises(InputError, match="length_alpha.json: not the output of studies/length_alpha.py"):
        write_report(st.out, tmp_path / "rep4")


# -- the issue's joint recovery, well posed (alpha + fur albedo from alpha 10, albedo x 0.7) -----
# The method configured so that its image converges to the ground truth (studies/calibration.py's
# WELL_POSED: per-point transfer, every layer, a light 3 SH bands hold exactly, planar tau on the plane made
# large, where it is exact), so the loss's minimum is at the true values; two cameras; 32x32, 2048 spp.
# The albedos are solved at each iterate (calibrate(..., solve_albedos=True)) and Adam moves alpha
# (cosine rate): Adam moving both crawls along the valley of alpha against the albedo (measured:
# alpha 10 -> about 27 in 60 steps at every rate tried). Measured figures: studies/calibration.py --recovery.
ALBEDO_TOL = 0.01           # the issue's bound on the fur albedo (each channel, absolute)


def _study():
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "studies"))
    import calibration
    return calibration


@pytest.fixture(scope="module")
def well_posed():
    """(study module, its config, the band-limited map, the ground truths of both cameras at the true values)."""
    from furprt.groundtruth.render import render_groundtruth
    S = _study()
    cfg = dict(S.WELL_POSED)
    light = S.bandlimited_light()                                  # in the cache: its ground truths are cached
    gts = [render_groundtruth(S.well_posed_scene(cfg, light, v), "direct", cfg["spp"], 0) for _, v in S.WELL_POSED_VIEWS]
    return S, cfg, light, gts


@pytest.fixture(scope="module")
def joint_fit(well_posed):
    S, cfg, light, gts = well_posed
    return S.well_posed_fit(cfg, light, gts)


def _misses(c, true_albedo, alpha=40.0) -> list:
    """The issue's tolerances that fit ``c`` misses (empty: recovered)."""
    out = []
    if abs(c.values["fur.alpha"] / alpha - 1) > ALPHA_TOL:
        out.append(f"alpha {c.values['fur.alpha']:.2f}")
    err = np.abs(np.subtract(c.values.get("materials.fur_albedo", true_albedo), true_albedo)).max()
    if err > ALBEDO_TOL:
        out.append(f"albedo off by {err:.4f}")
    return out


@pytest.mark.slow
def test_joint_recovery_of_alpha_and_albedo_meets_the_issue_tolerances(joint_fit, well_posed):
    """From alpha 10 and the root fur albedo x0.7: alpha within 3 %, each albedo channel within 0.01 and the
    final loss within 2 SE of its floor (0), from a start more than 100 SE above it."""
    S, cfg, light, _ = well_posed
    c = joint_fit
    true = list(S.well_posed_scene(cfg, light, {}).materials.fur_albedo)
    assert c.trajectory[0]["fur.alpha"] == pytest.approx(10.0)
    assert c.trajectory[0]["materials.fur_albedo"] == pytest.approx([0.7 * x for x in true])
    assert c.loss[0] > 100 * c.loss_se[0]
    print(f"[joint] {c.values}, loss {c.loss[-1]:.3g} +- {c.loss_se[-1]:.2g}")
    assert not _misses(c, true), _misses(c, true)
    assert c.loss[-1] <= 2 * c.loss_se[-1]
    print(f"[joint] alpha {c.values['fur.alpha']:.3f}, albedo {np.round(c.values['materials.fur_albedo'], 4)} (true {true}); "
          f"loss {c.loss[-1]:.3g} +- {c.loss_se[-1]:.2g}; {len(c.loss) - 1} steps")


@pytest.mark.slow
def test_controls_alpha_alone_and_a_brighter_reference_are_not_recovered(joint_fit, well_posed):
    """Negative controls of the joint recovery: (a) the same fit with the albedo held at x0.7 (alpha alone)
    ends far above the floor (> 10 SE); (b) against the ground truth x1.03 (a 3 % brighter target, started at
    the true values) the fit does not land within the issue's tolerances of the true values."""
    S, cfg, light, gts = well_posed
    true = list(S.well_posed_scene(cfg, light, {}).materials.fur_albedo)
    held = S.well_posed_fit(cfg, light, gts, fit="fur.alpha")
    assert held.loss[-1] > 10 * held.loss_se[-1], (held.loss[-1], held.loss_se[-1])
    bright = S.well_posed_fit(cfg, light, gts, scale=1.03, start={"fur.alpha": cfg["alpha"]}, steps=8)
    assert _misses(bright, true), bright.values
    assert not _misses(joint_fit, true)                       # the same check passes the real fit
    print(f"held x0.7: alpha {held.values['fur.alpha']:.2f}, loss {held.loss[-1]:.3g} +- {held.loss_se[-1]:.2g}; "
          f"x1.03: {bright.values}")


def test_per_point_rays_traced_once_give_transfer_points_transfer_bit_for_bit():
    """The per-point transfer that calibrate rebuilds each step from its kept rays (direction, optical depth,
    visible) equals :func:`transfer_points` at that alpha with the group's seed (seed * 1000 + group), bit for
    bit; with the seed shared by all groups (the old direction sets) it differs."""
    import furprt.reports.calibrate as C
    from furprt.jit import mi
    from furprt.method.derivative import method_settings
    from furprt.method.transfer import project_rays, transfer_points
    s = small("plane-121", **{"camera.resolution": [6, 6], "lighting.kind": "constant"})
    st = method_settings(s, {"transfer_at": "points", "subset": "all", "samples": 8, "sh_bands": 2, "tau": "traced"})
    m = C._Method(s, st, groups=2, resolution=None, seed=0, params=[])
    f32 = lambda x: x.astype(np.float32).T
    a = mi.Float(31.0)
    for i, view in enumerate(m.views.views):
        r = view.records
        args = (m.g, mi.Point3f(f32(r.skin)), mi.Float(r.height.astype(np.float32)), mi.Vector3f(f32(r.normal)))
        kw = dict(bands=2, samples=8, tau="traced", alpha=a, origin=mi.Point3f(f32(r.point)))
        got = [np.asarray(x) for x in project_rays(m._rays(view), a, 2)]
        want = [np.asarray(x) for x in transfer_points(*args, seed=int(st["seed"]) * 1000 + i, **kw)]
        assert all(np.array_equal(g, w_) for g, w_ in zip(got, want)), i
        if i == 1:
            shared = [np.asarray(x) for x in transfer_points(*args, seed=int(st["seed"]), **kw)]
            assert not all(np.array_equal(g, w_) for g, w_ in zip(got, shared))


@pytest.mark.parametrize("kw, match", [
    ({"schedule": "linear"}, "schedule = 'linear': expected one of exponential, cosine"),
    ({"betas": (1.0, 0.5)}, r"betas = \(1.0, 0.5\): expected two numbers in \[0, 1\)"),
    ({"betas": (0.5,)}, "expected two numbers"),
    ({"solve_albedos": True, "fit": "materials.fur_albedo"}, "at least one parameter that is not an albedo"),
    ({"solve_albedos": True, "fit": "fur.alpha,materials.fur_albedo,lighting.scale"}, "not lighting.scale"),
])
def test_bad_schedule_betas_and_solve_albedos_are_refused_before_rendering(kw, match, monkeypatch):
    import furprt.reports.calibrate as C
    import furprt.groundtruth.render as R
    monkeypatch.setattr(C, "_Method", None)
    monkeypatch.setattr(R, "render_groundtruth", None)
    kw = dict(kw)
    fit = kw.pop("fit", "fur.alpha")
    with pytest.raises(ParameterError, match=match):
        C.calibrate(small("plane-121", **{"camera.resolution": [4, 4]}), fit, **kw)


def test_a_folder_with_the_calibration_studys_json_is_not_taken_for_a_calibration(tmp_path, capsys):
    # benchmarks/results holds studies/calibration.py's calibration.json (not a `furprt calibrate` output) beside the
    # rotation and interreflection studies' JSONs: `furprt report` gives the studies' page (once: internal error,
    # KeyError 'start'); a calibration.json that claims to be calibrate's but lacks its keys is a named error, exit 2
    import shutil
    from furprt.cli import main
    from conftest import ROOT
    for name in ("calibration.json", "rotation.json", "interreflection.json"):
        shutil.copy(ROOT / "benchmarks" / "results" / name, tmp_path)
    assert main(["report", str(tmp_path), "-o", str(tmp_path / "r")]) == 0
    page = (tmp_path / "r" / "index.html").read_text()
    assert 'id="rotation"' in page and 'id="interreflection"' in page
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "calibration.json").write_text('{"kind": "calibration", "fit": ["fur.alpha"]}')
    assert main(["report", str(bad), "-o", str(tmp_path / "r2")]) == 2
    err = capsys.readouterr().err
    assert f"{bad / 'calibration.json'}: not the output of `furprt calibrate`" in err and "start" in err
