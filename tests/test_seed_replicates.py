"""Every ± of a study holds the transfer's own sampling (issue 17, item 2): a configuration is
relit at N transfer seeds with the same view, each metric with a standard error gets its seed SD
and a total standard error, and claims ("at the floor", "differ", "within X %") are judged
against the total.

The configuration is a coarse sphere (6 latitude rings) at 24x24 with 1 transfer direction and a
64 spp ground truth, so that several pixels share each vertex's transfer, as at full size, and the
transfer's sampling dominates the pixels' noise (seed SD of the RMSE 2.2x its pixel SE, measured;
the issue measured 1.5-2.3x at CI size). With the pixel SE taken from the per-pixel terms' spread
(which holds part of the transfer's error as pixel scatter), 16x16 at the default 11 rings read
only 1.3x. Measured: about 25 s for the module on the loaded 2-core machine
(eight 1-row studies, the ground truth rendered once and cached)."""
import json
import math

import numpy as np
import pytest

from furprt.errors import ParameterError
from furprt.reports import columns as C
from furprt.reports.results import certified, compare_rows, display
from furprt.reports.study import Study

MESH = {"mesh.resolution": 6}
KW = dict(subsets="1,16", poly_orders=[1], sh_bands=[2], samples=[1], gt_spp=64, resolution=[24, 24], progress=False,
          frames=1, modes=["direct"], metrics=["rmse", "relmse", "psnr", "ssim"])
SEEDS = (0, 1, 2, 3)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """{(base seed, replicates): row}: the same configuration at transfer seeds 0..3, measured with
    one seed (the pixel SE alone) and with 3 (seeds b, b+1, b+2)."""
    out = {}
    for n in (1, 3):
        for b in SEEDS:
            st = Study(["sphere"], out=tmp_path_factory.mktemp(f"s{b}n{n}"), overrides={"prt.seed": b, **MESH},
                       seed_replicates=n, **KW)
            (row,) = st.run()
            assert row["status"] == "ok" and row["seed"] == b and row["seed_replicates"] == n
            out[b, n] = row
    return out


def test_seed_sd_is_the_spread_of_separate_runs_and_the_total_holds_it(runs):
    r = runs[0, 3]
    for p in ("direct_rmse", "direct_relmse", "direct_psnr"):
        # separate studies at seeds 0, 1, 2 (one seed each) read the values the replicates spread over
        sep = [runs[b, 1][p] for b in (0, 1, 2)]
        assert r[p] == runs[0, 1][p]                                 # the row's value is the base seed's
        assert r[f"{p}_seed_sd"] == pytest.approx(float(np.std(sep, ddof=1)), rel=1e-9, abs=1e-15)
        assert r[f"{p}_seed_sd"] > 0                                 # the seeds do differ
        assert r[f"{p}_total_se"] == pytest.approx(math.hypot(r[f"{p}_se"], r[f"{p}_seed_sd"]), rel=1e-12)
        assert r[f"{p}_total_se"] >= r[f"{p}_se"]
        assert r[f"{p}_se"] == runs[0, 1][f"{p}_se"]                 # same view, same ground truth: same pixels
        # one seed: not estimated, and said so
        assert math.isnan(runs[0, 1][f"{p}_seed_sd"]) and math.isnan(runs[0, 1][f"{p}_total_se"])
        assert runs[0, 1][f"{p}_total_display"].endswith("(transfer seed not sampled)")
        assert runs[0, 1][f"{p}_total_at_floor"] == runs[0, 1][f"{p}_at_floor"]
    sep = [runs[b, 1]["direct_rmse_mse"] for b in (0, 1, 2)]
    assert r["direct_rmse_mse_seed_sd"] == pytest.approx(float(np.std(sep, ddof=1)), rel=1e-9)
    assert r["direct_rmse_mse_total_se"] == pytest.approx(math.hypot(r["direct_rmse_mse_se"],
                                                                     r["direct_rmse_mse_seed_sd"]), rel=1e-12)
    # here the transfer's sampling dominates the pixels' noise (what the issue measured)
    assert r["direct_rmse_seed_sd"] > 1.5 * r["direct_rmse_se"]
    assert display(r, "direct_rmse") == f"{r['direct_rmse']:.4g} ± {r['direct_rmse_total_se']:.2g}"
    assert not r["direct_rmse_total_at_floor"] and certified(r, "direct_rmse") == r["direct_rmse"]
    # a metric without a standard error is measured at the base seed only: no seed columns
    assert "direct_ssim_seed_sd" not in r and "direct_ssim_total_se" not in r


def test_rows_have_exactly_the_documented_columns(runs):
    for r in runs.values():
        assert set(r) == C.row_names(r, refs=["direct"], metrics=KW["metrics"]), \
            sorted(set(r) ^ C.row_names(r, refs=["direct"], metrics=KW["metrics"]))


def test_same_configuration_at_other_seeds_is_not_declared_different_against_the_total(runs):
    """Negative control: with the pixel SE alone (one seed) some seed of the same configuration is
    declared different from seed 0; against the total SE, none is."""
    pixel = [compare_rows(runs[b, 1], runs[0, 1]) for b in SEEDS[1:]]
    total = [compare_rows(runs[b, 3], runs[0, 3]) for b in SEEDS[1:]]
    assert not any(c["total"] for c in pixel) and all(c["total"] for c in total)
    assert any(c["differ"] for c in pixel), pixel                      # the pixel SE alone is fooled
    assert not any(c["differ"] for c in total), total                  # the total SE is not
    for p, t in zip(pixel, total):
        assert p["difference"] == pytest.approx(t["difference"]) and t["se"] > p["se"]
        assert t["within"] > p["within"]                              # "within X %" is wider, honestly
    # a real difference is still one: the same row against twice its error (the seed SD is about 12 %
    # of the RMSE here, so a 20 % change is within the total's noise)
    big = dict(runs[0, 3], direct_rmse=2.0 * runs[0, 3]["direct_rmse"])
    assert compare_rows(big, runs[0, 3])["differ"]


def test_the_total_noise_floor_decides_the_claims():
    """A row whose corrected MSE clears 2 pixel SEs but not 2 total SEs is at the total floor:
    certified (report, tune, stability) then gives its upper limit, not the value."""
    from furprt.reports.metrics import MetricValue
    def mv(q):
        return MetricValue("rmse", math.sqrt(q + 1e-6), 1e-3, corrected=math.sqrt(q), se=1e-7 / (2 * math.sqrt(q)),
                           info={"mse_corrected": q, "mse_se": 1e-7})
    seeds = [mv(3e-7), mv(1e-7), mv(6e-7)]
    f = C.seed_fields("direct_rmse", seeds)
    row = dict(C.metric_fields(seeds[0], "direct_rmse"), **f)
    assert not row["direct_rmse_at_floor"] and row["direct_rmse_total_at_floor"]     # 3 pixel SEs, < 2 total
    assert row["direct_rmse_total_upper"] == pytest.approx(math.sqrt(3e-7 + 2 * f["direct_rmse_mse_total_se"]))
    assert certified(row, "direct_rmse") == row["direct_rmse_total_upper"] > row["direct_rmse"]
    assert display(row, "direct_rmse").startswith("at the noise floor (<")
    assert math.isnan(row["direct_rmse_total_se"])
    # a row without the total columns (measured before replicates) keeps the pixel decision
    old = C.metric_fields(seeds[0], "direct_rmse")
    assert certified(old, "direct_rmse") == old["direct_rmse"]
    # the same spread well below the pixel noise leaves the value
    g = C.seed_fields("direct_rmse", [mv(3e-7), mv(2.99e-7), mv(3.01e-7)])
    assert not g["direct_rmse_total_at_floor"] and g["direct_rmse_total_se"] >= seeds[0].se


def test_seed_replicates_is_a_row_setting(tmp_path, runs):
    kw = dict(KW, overrides={"prt.seed": 0, **MESH})
    st = Study(["sphere"], out=tmp_path, seed_replicates=3, **kw)
    st.run()
    assert st.settings()["seed_replicates"] == 3
    with pytest.raises(ParameterError, match="seed_replicates: 3 in the folder, 2 now"):
        Study(["sphere"], out=tmp_path, seed_replicates=2, **kw)
    assert len(Study(["sphere"], out=tmp_path, seed_replicates=3, **kw).run()) == 1      # same: resumes
    # a folder measured before replicates counts as one seed
    doc = json.loads((tmp_path / "study.json").read_text())
    doc["settings"].pop("seed_replicates")
    (tmp_path / "study.json").write_text(json.dumps(doc))
    with pytest.raises(ParameterError, match="seed_replicates: 1 in the folder, 3 now"):
        Study(["sphere"], out=tmp_path, seed_replicates=3, **kw)
    Study(["sphere"], out=tmp_path, seed_replicates=1, **kw)                              # accepted
    for bad in (0, -1, 1.5, True, "3"):
        with pytest.raises(ParameterError, match="seed_replicates"):
            Study(["sphere"], out=tmp_path / "x", seed_replicates=bad, **kw)


def test_cli_option(tmp_path, capsys):
    from furprt.cli import main
    argv = ["study", "sphere", "--subsets", "1,16", "--poly-orders", "1", "--sh-bands", "1", "--samples", "1",
            "--gt-spp", "64", "--resolution", "16x16", "--modes", "direct", "--metrics", "rmse", "--no-speed",
            "--no-budget", "--quiet", "--json"]
    assert main(argv + ["-o", str(tmp_path / "bad"), "--seed-replicates", "0"]) == 2
    assert "seed_replicates" in capsys.readouterr().err
    assert main(argv + ["-o", str(tmp_path / "ok"), "--seed-replicates", "2"]) == 0
    (r,) = json.loads((tmp_path / "ok" / "results.json").read_text())
    assert r["seed_replicates"] == 2 and r["direct_rmse_seed_sd"] > 0
