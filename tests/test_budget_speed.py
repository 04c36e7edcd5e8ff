"""The error budget adds up (Shapley values), and the speed comparison says what it compares."""
import itertools
import math

import numpy as np
import pytest

from furprt.reports.budget import shapley
from furprt.reports.speed import equal_error_time, path_tracer_curve, speedups


def test_shapley_values_sum_to_the_total_and_split_interactions_evenly():
    names = ["a", "b", "c"]
    rng = np.random.default_rng(0)
    v = {frozenset(s): float(rng.random()) for k in range(4) for s in itertools.combinations(names, k)}
    phi = shapley(v, names)
    assert sum(phi.values()) == pytest.approx(v[frozenset(names)] - v[frozenset()], abs=1e-12)
    # an additive game: each player gets exactly its own part
    add = {frozenset(s): sum({"a": 1.0, "b": 2.0, "c": 4.0}[x] for x in s) for k in range(4)
           for s in itertools.combinations(names, k)}
    assert shapley(add, names) == pytest.approx({"a": 1.0, "b": 2.0, "c": 4.0})
    # a pure interaction (error only when a and b are both on) is shared equally
    inter = {A: (1.0 if {"a", "b"} <= A else 0.0) for A in add}
    assert shapley(inter, names) == pytest.approx({"a": 0.5, "b": 0.5, "c": 0.0})


def test_equal_error_time_interpolates_inside_and_marks_extrapolation():
    curve = [{"spp": 2 ** i, "time_s": 0.1 * 2 ** i, "error": 0.1 / math.sqrt(2 ** i), "at_floor": False}
             for i in range(6)]
    inside = equal_error_time(curve, 0.1 / math.sqrt(8))
    assert not inside["extrapolated"] and inside["time_s"] == pytest.approx(0.8, rel=1e-6)
    outside = equal_error_time(curve, 0.001)
    assert outside["extrapolated"] and outside["time_s"] == pytest.approx(0.1 * (0.1 / 0.001) ** 2, rel=1e-6)
    assert outside["low"] <= outside["time_s"] <= outside["high"]
    s = speedups(curve, 0.001, {"fixed_view": 0.001, "new_view": 0.5, "first_image": float("nan")})
    assert s["fixed_view"]["extrapolated"] and s["fixed_view"]["speedup"] == pytest.approx(1000 / 0.001 * 1e-3 * 1e3,
                                                                                           rel=1e-6)
    assert s["new_view"]["speedup"] == pytest.approx(s["fixed_view"]["speedup"] * 0.001 / 0.5)
    assert math.isnan(s["first_image"]["speedup"])


def test_path_tracer_curve_stops_at_a_quarter_of_the_reference_and_keeps_every_point():
    from conftest import small
    from furprt.groundtruth import render_groundtruth
    from furprt.reports.metrics import Image
    sc = small("sphere", **{"camera.resolution": [12, 12]})
    ref = render_groundtruth(sc, "direct", 64)
    curve = path_tracer_curve(sc, Image(ref.mean, ref.variance, ref.variance_lum), 64)
    assert [p["spp"] for p in curve] == [1, 2, 4, 8, 16]
    errs = [p["error"] for p in curve]
    assert errs[0] > errs[-1] and all(p["time_s"] > 0 for p in curve)
    # the path tracer's error is its own noise: what its variance predicts (within sampling error)
    assert curve[0]["predicted_error"] is None             # one sample: no variance estimate
    for p in curve[3:]:                 # from 8 spp on, where a pixel's variance estimate is meaningful
        assert p["error"] == pytest.approx(p["predicted_error"], rel=0.5)


def test_path_tracer_curve_is_timed_in_this_run_not_read_from_the_cache(monkeypatch, tmp_path):
    # the curve's times are what the speedups divide: a cached render_time_s from another run (another
    # machine load) must not be used, so every point is rendered in the call, and the cache is left alone
    from conftest import small
    from furprt.cache import Cache
    from furprt.groundtruth import render, render_groundtruth
    from furprt.reports.metrics import Image
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path))
    sc = small("sphere", **{"camera.resolution": [8, 8]})
    ref = render_groundtruth(sc, "direct", 16)
    image = Image(ref.mean, ref.variance, ref.variance_lum)
    cached = render_groundtruth(sc, "direct", 2, seed=10_001)          # what the curve's 2 spp point renders
    entries = sorted(p.name for p in Cache("groundtruth").root.iterdir())
    calls = []
    real = render.render_moments
    monkeypatch.setattr(render, "render_moments", lambda *a, **k: calls.append(a[2]) or real(*a, **k))
    curve = path_tracer_curve(sc, image, 16)
    assert [p["spp"] for p in curve] == [1, 2, 4]
    assert calls == [1, 1, 2, 4]                                   # a warm-up render, then every point
    assert sorted(p.name for p in Cache("groundtruth").root.iterdir()) == entries
    assert all(p["timed_at"] for p in curve) and all(p["time_s"] > 0 for p in curve)
    # the same seed gives the cache's image: only the time is new
    pt = Image(cached.mean, None, None, cached.coverage)
    from furprt.reports import metrics as M
    assert curve[1]["error"] == pytest.approx(M.compute(pt, image, ["rmse"])["rmse"].best, rel=1e-6)


def test_error_budget_adds_up_and_switches_approximations_off(tmp_path):
    from furprt.reports.budget import error_budget
    from furprt.reports.study import Study
    st = Study(["sphere"], out=tmp_path, subsets="1,4,16", poly_orders=[1], sh_bands=[2], samples=[8], taus=["planar"],
               gt_spp=32, resolution=[8, 8], progress=False, frames=1)
    cfg = st.configs()[0]
    b = error_budget(st, cfg, resolution=[8, 8], replicates=2, groups=2, pixel_samples=1, sh_ladder=False)
    ap = {a["approximation"]: a for a in b["approximations"]}
    assert set(ap) == {"SH truncation", "transfer sampling", "layer subset", "polynomial order", "planar tau",
                       "vertex interpolation"}
    assert all(a["status"] in ("removed", "reduced", "not resolved") for a in ap.values())
    assert ap["SH truncation"]["status"] in ("reduced", "not resolved") and "4 bands" in ap["SH truncation"]["off"]
    total = sum(a["shapley"] for a in ap.values()) + b["residual_mse"]
    assert total == pytest.approx(b["total_mse"], rel=1e-9, abs=1e-15) and abs(b["sum_check"]) < 1e-12
    assert b["evaluations"] == 2 * 2 ** 6      # per replicate: 32 sets at S, and S/2 for the 32 with sampling off
    for a in ap.values():
        assert a["interaction"] == pytest.approx(a["shapley"] - a["one_at_a_time"])
        # the share is the mean over the replicates, its SE at least their spread's
        assert a["shapley"] == pytest.approx(np.mean(a["shapley_replicates"]), rel=1e-9, abs=1e-15)
        assert a["shapley_se"] >= np.std(a["shapley_replicates"], ddof=1) / math.sqrt(2) * (1 - 1e-9)
    assert b["seeds"]["transfer"] == [cfg.seed, cfg.seed + 1] and b["replicates"] == 2
    combos = {tuple(c["on"]): c for c in b["combinations"]}
    off = combos[()]["config"]
    assert off["transfer_at"] == "points" and off["subset"] == "all" and off["poly_order"] == -1
    assert off["tau"] == "traced" and off["sh_bands"] == 4
    assert "interreflection" in b and b["interreflection"]["mean_full_over_direct"] > 1
    # power: said either way, and a warning with what would reach it where the total is below 5 SE
    p = b["power"]
    assert p["total_sigmas"] == pytest.approx(b["total_mse"] / b["total_mse_se"])
    assert p["reached"] == (p["total_sigmas"] >= 5) and (bool(b["warnings"]) or p["reached"])
    if not p["reached"]:
        assert p["what_would"] and any("below 5 SE" in w for w in b["warnings"])


def test_budget_standard_errors_come_from_replicates_and_the_shared_ground_truth():
    # a synthetic game: the replicates' spread is the SE when the ground truth is noise-free; its noise adds
    # for the total (its eps^2 term) but not for a difference of identical images
    from furprt.reports.budget import _Replicates, shapley_coefficients
    names = ["a", "b"]
    sets = [frozenset(), frozenset("a"), frozenset("b"), frozenset("ab")]
    ref = np.zeros((50, 3))
    rng = np.random.default_rng(1)
    reps = _Replicates(ref, np.zeros_like(ref))
    reps.vals = [{A: len(A) + 0.1 * rng.normal() for A in sets} for _ in range(8)]
    reps.xeff = [{A: np.full((50, 3), 0.5) for A in sets} for _ in range(8)]
    c = shapley_coefficients(names)["a"]
    s = reps.stats(c)
    q = [sum(w * v[A] for A, w in c.items()) for v in reps.vals]
    assert s["se"] == pytest.approx(np.std(q, ddof=1) / math.sqrt(8)) and s["se_gt"] == 0
    noisy = _Replicates(ref, np.full_like(ref, 1e-2))
    noisy.vals, noisy.xeff = reps.vals, reps.xeff
    assert noisy.stats(c)["se_gt"] == pytest.approx(0, abs=1e-15)          # same images: the GT noise cancels
    assert noisy.stats({frozenset("ab"): 1.0})["se_gt"] > 0                 # ... but not in the total
    noisy.xeff = [{A: np.full((50, 3), 0.5 * len(A)) for A in sets} for _ in range(8)]
    assert noisy.stats(c)["se_gt"] > 0                                       # images that differ: it does not cancel


def test_budget_comparison_explains_the_difference_of_two_configurations(tmp_path):
    # the demo's case at a tiny size: subset 1,16 at order 1 against all layers without a polynomial
    from furprt.errors import ParameterError
    from furprt.reports.budget import error_budget
    from furprt.reports.study import Study
    st = Study(["sphere"], out=tmp_path, subsets="1,16", poly_orders=[1], sh_bands=[2], samples=[8], taus=["planar"],
               gt_spp=32, resolution=[8, 8], progress=False, frames=1)
    cfg = st.configs()[0]
    other = cfg.with_(subset="all", poly_order=-1)
    kw = dict(resolution=[8, 8], replicates=2, groups=2, pixel_samples=1, sh_ladder=False)
    b = error_budget(st, cfg, compare=other, **kw)
    cmp_ = b["comparison"]
    assert cmp_["switched_off"] == ["layer subset", "polynomial order"]
    assert cmp_["mse"] == pytest.approx(b["total_mse"])
    # the difference is the sum of the dividends of the sets with a switched-off approximation (by construction),
    # and the effects alone plus their joint interaction
    assert abs(cmp_["sum_check"]) < 1e-12 and len(cmp_["dividends"]) == 2 ** 6 - 2 ** 4
    assert cmp_["difference"] == pytest.approx(sum(x["value"] for x in cmp_["alone"].values())
                                               + cmp_["joint_interaction"], rel=1e-9, abs=1e-15)
    assert cmp_["is_noise"] == (abs(cmp_["difference"]) < 2 * cmp_["difference_se"])
    # the other configuration's own budget (same seeds) reads the same error as the comparison's
    bo = error_budget(st, other, **kw)
    assert bo["total_mse"] == pytest.approx(cmp_["other_mse"], rel=1e-6, abs=1e-12)
    assert cmp_["difference"] == pytest.approx(b["total_mse"] - bo["total_mse"], rel=1e-6, abs=1e-12)
    # the cheap form run_study uses for the best row: only the subset and the polynomial switched, the rest held
    # on (4 sets per replicate, not 64): the same images, so the same difference and the same split of it
    h = error_budget(st, cfg, compare=other, approximations=("layer subset", "polynomial order"), **kw)
    hc = h["comparison"]
    assert h["evaluations"] == 4 * 2 and h["held_on"] == ["SH truncation", "planar tau", "transfer sampling",
                                                           "vertex interpolation"]
    assert {a["approximation"]: a["status"] for a in h["approximations"]}["planar tau"] == "held on"
    for k in ("mse", "other_mse", "difference", "joint_interaction"):
        assert hc[k] == pytest.approx(cmp_[k], rel=1e-9, abs=1e-15), k
    assert {i: x["value"] for i, x in hc["alone"].items()} == pytest.approx(
        {i: x["value"] for i, x in cmp_["alone"].items()}, rel=1e-9, abs=1e-15)
    assert abs(hc["sum_check"]) < 1e-12 and len(hc["dividends"]) == 3
    # negative control: a configuration that is not this one with approximations off is refused
    with pytest.raises(ParameterError, match="not .* switched off"):
        error_budget(st, cfg, compare=cfg.with_(samples=16), **kw)
    with pytest.raises(ParameterError, match="approximations"):
        error_budget(st, cfg, approximations=("no such thing",), **kw)


def test_fit_time_model_recovers_t0_and_k_and_the_speedup_keeps_them_apart():
    from furprt.reports.speed import fit_time_model
    rng = np.random.default_rng(3)
    t0, k = 1.9, 0.05
    curve = [{"spp": s, "time_s": (t0 + k * s) * (1 + 0.01 * rng.normal()), "error": 0.2 / math.sqrt(s),
              "at_floor": False, "scene_build_s": 3.0} for s in (1, 2, 4, 8, 16, 32, 64)]
    fit = fit_time_model(curve)
    assert fit["t0"] == pytest.approx(t0, rel=0.05) and fit["k"] == pytest.approx(k, rel=0.05)
    assert fit["t0_se"] > 0 and fit["k_se"] > 0
    # a pure per-sample law is read as t0 = 0 (negative control: the fit does not invent a fixed cost)
    flat = fit_time_model([{"spp": s, "time_s": 0.1 * s} for s in (1, 2, 4, 8)])
    assert flat["t0"] == pytest.approx(0, abs=1e-9) and flat["k"] == pytest.approx(0.1)
    # far below the curve the fixed cost is not multiplied: spp = a / e^2 and t = t0 + k spp
    s = speedups(curve, 0.002, {"fixed_view": 0.01, "first_image": 1.0})
    spp = 0.04 / 0.002 ** 2
    assert s["pt_time"]["spp"] == pytest.approx(spp, rel=0.02)
    assert s["pt_time"]["time_s"] == pytest.approx(fit["t0"] + fit["k"] * s["pt_time"]["spp"], rel=1e-9)
    assert s["fixed_view"]["speedup_marginal"] == pytest.approx(fit["k"] * s["pt_time"]["spp"] / 0.01, rel=1e-9)
    assert s["first_image"]["pt_time_s"] == pytest.approx(s["pt_time"]["time_s"] + 3.0)     # the scene's build
    # the old law MSE = c / t on times that hold t0 overstates the path tracer's time
    from furprt.reports.speed import _fit_c
    c, _ = _fit_c(curve)
    assert c / 0.002 ** 2 > 2 * s["pt_time"]["time_s"]


def test_prt_error_is_that_of_what_is_timed():
    from furprt.reports.metrics import Image
    from furprt.reports.speed import _like_with_like, view_errors
    rng = np.random.default_rng(0)
    G, H = 4, 16
    truth = np.full((H, H, 3), 0.5)
    views = truth + 0.02 + rng.normal(scale=0.05, size=(G, H, H, 3))          # bias 0.02, one view's sd 0.05
    img = Image(views.mean(0), views.var(0, ddof=1) / G)
    ref = Image(truth, np.zeros_like(truth))
    e = view_errors(img, ref, G)
    one_view = float(np.sqrt(np.mean([np.mean((v - truth) ** 2) for v in views])))
    assert e["one_view"] == pytest.approx(one_view, rel=0.1)
    assert e["mean_of_views"] == pytest.approx(float(np.sqrt(np.mean((views.mean(0) - truth) ** 2))), rel=1e-9)
    assert e["bias"] < e["mean_of_views"] < e["one_view"]
    curve = [{"spp": 2 ** i, "time_s": 0.1 * 2 ** i, "error": 0.1 / math.sqrt(2 ** i), "at_floor": False}
             for i in range(6)]
    row = {"relight_ms": 2.0, "view_march_s": 0.5, "bake_s": 0.25, "precompute_s": 1.0}
    s = _like_with_like(curve, e, row, G)
    assert s["views_timed"] == s["views_in_error"] == 1 and s["prt_error"] == e["one_view"]
    m = s["mean_of_views"]
    assert m["views_timed"] == m["views_in_error"] == G and m["prt_error"] == e["mean_of_views"]
    assert m["fixed_view"]["prt_time_s"] == pytest.approx(G * s["fixed_view"]["prt_time_s"])
    assert m["first_image"]["prt_time_s"] == pytest.approx(1.0 + G * (0.5 + 0.25 + 0.002))


def test_path_tracer_curve_builds_the_scene_once(monkeypatch):
    from conftest import small
    from furprt.groundtruth import render_groundtruth
    from furprt.groundtruth import scene as gscene
    from furprt.reports.metrics import Image
    sc = small("sphere", **{"camera.resolution": [8, 8]})
    ref = render_groundtruth(sc, "direct", 16)
    builds = []
    real = gscene.build_mitsuba_scene
    monkeypatch.setattr(gscene, "build_mitsuba_scene", lambda *a, **k: builds.append(a[1]) or real(*a, **k))
    curve = path_tracer_curve(sc, Image(ref.mean, ref.variance, ref.variance_lum), 16)
    assert [p["spp"] for p in curve] == [1, 2, 4] and builds == ["direct"]
    assert all(p["scene_build_s"] > 0 for p in curve)
    # negative control: the ground truth's own render (no scene given) does build one
    render_groundtruth(sc, "direct", 2, seed=77, refresh=True)
    assert builds == ["direct", "direct"]


def test_speed_study_times_the_headline_configuration_again_next_to_the_curve(tmp_path, monkeypatch):
    import json
    from furprt.reports import run, speed
    from furprt.reports import study as S
    from furprt.reports.speed import prt_costs
    st = S.Study(["sphere"], out=tmp_path, subsets="1,4,16", poly_orders=[1, 2], sh_bands=[2], samples=[8],
                 taus=["planar"], gt_spp=8, resolution=[8, 8], progress=False, frames=1)
    st.run()
    n_rows = len(st.rows())
    relit = []
    real = speed.relit
    monkeypatch.setattr(speed, "relit", lambda *a, **k: relit.append(a[1].key(*st.context(a[1]))) or real(*a, **k))
    run.run_study(st, budget=False, fig3=False, progress=False)     # the rows resume; only the speed study runs
    doc = json.loads((tmp_path / "speed.json").read_text())["sphere"]
    rows = {r["key"]: r for r in st.rows()}
    same = doc["same_run"]
    assert len(rows) == n_rows and relit == [same["key"]]           # measured again: once, the headline row
    assert same["key"] in rows and same["key"] in doc["rows"]
    assert same["new_view"]["prt_time_s"] != prt_costs(rows[same["key"]])["new_view"]
    t0, t1 = doc["curve_timed"]
    assert t0 <= t1 <= same["prt_timed_at"]                        # measured right after the curve, in this run
    assert all(p["timed_at"] >= rows[same["key"]]["timed_at"] for p in doc["curve"])
    for cost in ("fixed_view", "new_view", "first_image"):
        x = same[cost]
        assert x["prt_time_s"] > 0 and x["speedup"] == pytest.approx(x["pt_time_s"] / x["prt_time_s"])
        build = doc["time_model"]["scene_build_s"] if cost == "first_image" else 0.0      # a first image builds
        assert x["pt_time_s"] == pytest.approx(same["pt_time"]["time_s"] + build)
        assert same["prt_time_drift"][cost] > 0
    assert all(s["prt_timed_at"] == rows[k]["timed_at"] for k, s in doc["rows"].items())
    # the error is that of what is timed: one view, or the mean of the study's groups against their time
    assert same["views_timed"] == same["views_in_error"] == 1
    assert same["mean_of_views"]["views_timed"] == same["mean_of_views"]["views_in_error"] == st.groups
    assert all(s["prt_error"] >= s["prt_error_bias"] for s in doc["rows"].values())


def test_sh_ladder_stops_when_stable_converged_or_at_its_step_limit():
    """The SH ladder's stop rules (each raise re-renders half the sets at every replicate): a stable sign, the
    largest order, sh_max_steps raises, or a raise that no longer changes the share (paired over the replicates)."""
    from furprt.reports.budget import _ladder_stop
    rung = lambda b, reps: {"bands": b, "replicates": list(reps)}
    noisy = [1e-6, -2e-6, 1.5e-6, -0.5e-6]
    assert _ladder_stop([rung(6, noisy)], True, True, 6, 11, 2) == "sign stable"
    assert _ladder_stop([rung(6, noisy)], False, False, 6, 11, 2) == "ladder off"
    assert _ladder_stop([rung(11, noisy)], False, True, 11, 11, 2).startswith("largest order")
    assert _ladder_stop([rung(6, noisy)], False, True, 6, 11, 2) == ""            # one rung: raise
    # the same replicates again, shifted by far less than their paired spread: converged
    same = [x + d for x, d in zip(noisy, [1e-9, -2e-9, 0.5e-9, 1.5e-9])]
    lad = [rung(6, noisy), rung(8, same)]
    assert _ladder_stop(lad, False, True, 8, 11, 2).startswith("converged: 6 -> 8 bands")
    assert abs(lad[-1]["change_from_previous"]) < 2 * lad[-1]["change_se"]
    # a raise that moved every replicate by the same clear amount is not converged: raise again
    moved = [x + 5e-6 + d for x, d in zip(noisy, [1e-8, -2e-8, 0.5e-8, 1.5e-8])]
    assert _ladder_stop([rung(6, noisy), rung(8, moved)], False, True, 8, 11, 2) == ""
    # ... until sh_max_steps raises are spent
    assert _ladder_stop([rung(6, noisy), rung(8, moved), rung(10, moved)], False, True, 10, 11, 2).startswith("2 raises")


def test_the_best_rows_comparison_reaches_the_budget_the_report_and_the_readme(tmp_path):
    """run_study's budget carries the study's best compressed row against its uncompressed twin (the issue's
    demo case: subset 1,16 at order 1 against all layers without a polynomial), measured with only the subset
    and the polynomial switched; the HTML report and the README block show it."""
    import importlib.util
    from pathlib import Path
    from furprt.reports.html.sections import budget_section as _budget_section
    from furprt.reports.run import best_comparison as _best_comparison
    from furprt.reports.study import Study
    st = Study(["sphere"], out=tmp_path, subsets="1,16;all", poly_orders="-1,1", sh_bands=[2], samples=[8],
               taus=["planar"], gt_spp=16, resolution=[8, 8], progress=False, frames=1, seed_replicates=1)
    ok = [r for r in st.run() if r["status"] == "ok"]
    kw = dict(resolution=[8, 8], replicates=2, groups=2, pixel_samples=1)
    best = _best_comparison(st, ok, "sphere", kw)
    compressed = [r for r in ok if r["subset"] != "all" or r["poly_order"] >= 0]
    assert best["row"] == min(compressed, key=lambda r: r["direct_rmse"])["key"]
    c = best["comparison"]
    assert c["other"]["subset"] == "all" and c["other"]["poly_order"] == -1
    assert "planar tau" in best["held_on"] and abs(c["sum_check"]) < 1e-12
    assert c["difference"] == pytest.approx(c["mse"] - c["other_mse"], rel=1e-9, abs=1e-15)
    # no compressed vertex row: nothing to compare
    assert _best_comparison(st, [r for r in ok if r not in compressed], "sphere", kw) is None
    from furprt.reports.budget import error_budget
    from furprt.reports.config import Config
    row = next(r for r in ok if r["key"] == best["row"])
    b = error_budget(st, Config.from_row(row), sh_ladder=False, approximations=("layer subset", "polynomial order"),
                     **kw)
    assert {a["approximation"]: a["status"] for a in b["approximations"]}["SH truncation"] == "held on"
    b["best_comparison"] = best
    html = _budget_section(b)
    assert "best compressed row" in html and best["row"] in html
    spec = importlib.util.spec_from_file_location("readme_figures", Path(__file__).parent.parent / "studies" /
                                                  "readme_figures.py")
    rf = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rf)
    md = rf.budget_block("sphere", b)
    assert "Best compressed row" in md and c["explanation"] in md
