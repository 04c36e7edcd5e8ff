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
               gt_spp=32, resolution=[10, 10], progress=False, frames=1)
    cfg = st.configs()[0]
    b = error_budget(st, cfg, resolution=[10, 10])
    ap = {a["approximation"]: a for a in b["approximations"]}
    assert set(ap) == {"SH truncation", "transfer sampling", "layer subset", "polynomial order", "planar tau",
                       "vertex interpolation"}
    assert all(a["status"] in ("removed", "reduced") for a in ap.values())
    assert ap["SH truncation"]["status"] == "reduced" and "4 bands" in ap["SH truncation"]["off"]
    total = sum(a["shapley"] for a in ap.values()) + b["residual_mse"]
    assert total == pytest.approx(b["total_mse"], rel=1e-9, abs=1e-15) and abs(b["sum_check"]) < 1e-12
    assert b["evaluations"] == 2 ** 6          # 32 sets at S, and S/2 for the 32 with sampling off
    for a in ap.values():
        assert a["interaction"] == pytest.approx(a["shapley"] - a["one_at_a_time"])
    combos = {tuple(c["on"]): c for c in b["combinations"]}
    off = combos[()]["config"]
    assert off["transfer_at"] == "points" and off["subset"] == "all" and off["poly_order"] == -1
    assert off["tau"] == "traced" and off["sh_bands"] == 4
    assert "interreflection" in b and b["interreflection"]["mean_full_over_direct"] > 1


def test_speed_study_times_the_headline_configuration_again_next_to_the_curve(tmp_path, monkeypatch):
    import json
    from furprt.reports import study as S
    from furprt.reports.speed import prt_costs
    st = S.Study(["sphere"], out=tmp_path, subsets="1,4,16", poly_orders=[1, 2], sh_bands=[2], samples=[8],
                 taus=["planar"], gt_spp=8, resolution=[8, 8], progress=False, frames=1)
    st.run()
    n_rows = len(st.rows())
    relit = []
    real = S._relit
    monkeypatch.setattr(S, "_relit", lambda *a, **k: relit.append(a[1].key(*st.context(a[1]))) or real(*a, **k))
    S.run_study(st, budget=False, fig3=False, progress=False)     # the rows resume; only the speed study runs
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
        assert x["prt_time_s"] > 0 and x["speedup"] == pytest.approx(same["pt_time"]["time_s"] / x["prt_time_s"])
        assert same["prt_time_drift"][cost] > 0
    assert all(s["prt_timed_at"] == rows[k]["timed_at"] for k, s in doc["rows"].items())
