"""A row's columns are exactly the documented ones, and each means what its name says:
``direct_rmse`` is the noise-corrected RMSE, ``direct_rmse_se`` its standard error,
``direct_rmse_raw`` the raw value; rows of the older naming are read under the new names."""
import csv
import json
import math

import numpy as np
import pytest

from furprt.cli import main
from furprt.reports import columns as C
from furprt.reports import metrics as M
from furprt.reports.layout import load_images
from furprt.reports.results import ResultsTable

SETTINGS = dict(subsets="1,16", poly_orders=[0, 5], sh_bands=[1], samples=[8], gt_spp=8, resolution=[16, 16],
                progress=False, frames=1, groups=2)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """Both references, both transfer modes, every metric over the object and the whole frame, and
    an invalid row (order 5 of a 2-layer subset)."""
    from furprt.reports.study import Study
    st = Study(["sphere"], out=tmp_path_factory.mktemp("columns"), transfer_at="vertices,points", whole_frame=True,
               **SETTINGS)
    return st, st.run()


def test_a_study_writes_exactly_the_documented_columns(study):
    st, rows = study
    assert sorted(r["status"][:7] for r in rows) == ["invalid", "invalid", "ok", "ok"]
    assert {r["transfer_at"] for r in rows} == {"vertices", "points"}
    always = C.names(ok=False)
    for r in rows:
        have, doc = set(r), C.row_names(r, whole_frame=True)
        assert have == doc, (r["status"], r["transfer_at"], sorted(have - doc), sorted(doc - have))
        assert always <= have
        assert not [k for k in have if k.endswith("_corrected")]
        assert r["row_format"] == C.ROW_FORMAT
    ok = [r for r in rows if r["status"] == "ok"]
    # negative controls: the same rows do not match the columns of other study settings
    assert set(ok[0]) != C.row_names(ok[0], whole_frame=False)
    assert set(ok[0]) != C.row_names(ok[0], whole_frame=True, refs=["direct"])
    assert set(ok[0]) | {"direct_rmse_corrected"} != C.row_names(ok[0], whole_frame=True)
    # results.csv and the DataFrame carry the same columns
    with open(st.out / "results.csv") as fh:
        header = next(csv.reader(fh))
    union = set().union(*map(set, rows))
    assert set(header) == union
    assert set(st.dataframe().columns) == union


def test_only_the_metrics_computed_are_columns(tmp_path):
    from furprt.reports.study import Study
    st = Study(["sphere"], out=tmp_path, modes=["direct"], metrics=["rmse", "flip"],
               **dict(SETTINGS, poly_orders=[0]))
    (r,) = st.run()
    assert set(r) == C.names(refs=["direct"], metrics=["rmse", "flip"], transfer_at="vertices")
    assert "direct_flip_floor" in r and "direct_flip_raw" not in r and "direct_ssim" not in r
    assert "direct_rmse_frame" in r and "full_rmse" not in r


def _recomputed(row, folder, mode, names, **kw):
    im = load_images(row, folder, mode)
    t = M.Image(im["test"], im["test_var"], im["test_var_lum"])
    g = M.Image(im["reference"], im["ref_var"], im["ref_var_lum"])
    return M.compute(t, g, names, mask=None if kw else im["mask"], **kw)


def test_each_se_belongs_to_the_column_it_is_named_after(study):
    st, rows = study
    ok = [r for r in rows if r["status"] == "ok"]
    for r in ok:
        for mode in ("direct", "full"):
            res = _recomputed(r, st.out, mode, ["rmse", "relmse", "psnr"])
            for name, mv in res.items():
                p = f"{mode}_{name}"
                assert mv.corrected != pytest.approx(mv.value, rel=1e-3)                      # they differ here
                assert r[f"{p}_at_floor"] == mv.at_floor                                    # the floor is the corrected value's
                assert r[p] == pytest.approx(mv.corrected, rel=1e-6)
                assert r[f"{p}_se"] == pytest.approx(mv.se, rel=1e-6)
                assert r[f"{p}_raw"] == pytest.approx(mv.value, rel=1e-6)
                assert r[f"{p}_raw_floor"] == pytest.approx(mv.noise_floor, rel=1e-6)
                assert f"{p}_raw_se" not in r and f"{p}_floor" not in r
            p = f"{mode}_rmse"
            # the SE of the corrected RMSE is the delta method's on the corrected MSE, not on the raw one
            assert r[f"{p}_se"] == pytest.approx(r[f"{p}_mse_se"] / (2 * r[p]), rel=1e-6)
            assert r[f"{p}_se"] > 1.05 * r[f"{p}_mse_se"] / (2 * r[f"{p}_raw"])
            assert r[p] == pytest.approx(math.sqrt(r[f"{p}_mse"]), rel=1e-6)
            fr = _recomputed(r, st.out, mode, ["rmse"], whole_frame=True)["rmse"]
            assert (r[f"{p}_frame"], r[f"{p}_frame_se"], r[f"{p}_frame_raw"]) == pytest.approx(
                (fr.corrected, fr.se, fr.value), rel=1e-6)
            # a metric without a corrected value keeps the plain name for its value
            ss = _recomputed(r, st.out, mode, ["ssim"])["ssim"]
            assert r[f"{mode}_ssim"] == pytest.approx(ss.value, rel=1e-6) and f"{mode}_ssim_raw" not in r


def _format2(mv, prefix):
    """The row fields as furprt wrote them before the naming rule (row format 2)."""
    out = {prefix: mv.value, f"{prefix}_floor": mv.noise_floor, f"{prefix}_display": mv.display(),
           f"{prefix}_pixels": mv.pixels}
    if mv.corrected is not None:
        out.update({f"{prefix}_corrected": mv.corrected, f"{prefix}_se": mv.se,
                    f"{prefix}_significance": mv.significance, f"{prefix}_at_floor": mv.at_floor,
                    f"{prefix}_upper": mv.upper})
    for k, v in mv.info.items():
        out[f"{prefix}_{k}"] = v
    return out


def test_rows_of_the_older_naming_are_read_under_the_new_names(tmp_path):
    rng = np.random.default_rng(1)
    ref = M.Image(rng.random((12, 12, 3)), np.full((12, 12, 3), 1e-4))
    test = M.Image(ref.mean + 0.05 + rng.normal(size=(12, 12, 3)) * 0.01, np.full((12, 12, 3), 1e-4))
    res = M.compute(test, ref)
    fr = M.compute(test, ref, ["rmse"], whole_frame=True)["rmse"]
    old, new = {"key": "a", "status": "ok"}, {"key": "a", "status": "ok"}
    for name, mv in res.items():
        old.update(_format2(mv, f"direct_{name}"))
        new.update(C.metric_fields(mv, f"direct_{name}"))
    old.update(direct_rmse_frame=fr.value, direct_rmse_frame_corrected=fr.corrected)
    new.update(direct_rmse_frame=fr.corrected, direct_rmse_frame_raw=fr.value)
    assert old["direct_rmse"] != new["direct_rmse"]                     # the names did change meaning
    table = ResultsTable(tmp_path)
    table.append(old)
    (got,) = table.rows()
    assert got == dict(new, row_format=2)
    assert C.upgrade_row(got) is got                                     # a current row passes as it is
    # the exported CSV holds the new names, and the README figures' reader translates an old CSV
    table.export()
    with open(tmp_path / "results.csv") as fh:
        header = next(csv.reader(fh))
    assert "direct_rmse_raw" in header and not [h for h in header if h.endswith("_corrected")]
    import importlib.util
    from pathlib import Path
    spec = importlib.util.spec_from_file_location("readme_figures", Path(__file__).parent.parent / "studies" /
                                                  "readme_figures.py")
    rf = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rf)
    old_csv = tmp_path / "old"
    old_csv.mkdir()
    with open(old_csv / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(old))
        w.writeheader()
        w.writerow(old)
    (r,) = rf._rows(old_csv)
    assert float(r["direct_rmse"]) == pytest.approx(new["direct_rmse"]) and "direct_rmse_corrected" not in r
    assert float(r["direct_rmse_raw_floor"]) == pytest.approx(res["rmse"].noise_floor)


def test_keys_columns_prints_the_table(capsys):
    assert main(["keys", "--columns", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [d["name"] for d in doc] == [c.name for c in C.COLUMNS]
    assert all(d["meaning"] and d["when"] in C.WHEN for d in doc)
    assert len({d["name"] for d in doc}) == len(doc)
    assert main(["keys", "--columns", "--markdown"]) == 0
    md = capsys.readouterr().out
    assert md.startswith("| column | meaning | unit | over | present |")
    assert "| `{ref}_rmse_se` | standard error of {ref}_rmse " in md and "`direct_rmse_corrected`" not in md
    assert main(["keys", "--columns"]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0].startswith("column") and "{ref}_rmse_raw_floor" in text
    assert main(["keys", "--markdown"]) == 0                              # without --columns: the scene keys
    assert "{ref}_rmse" not in capsys.readouterr().out


def test_the_check_reads_the_same_measurement_as_from_the_older_naming():
    """`furprt check` and its stored baseline (reports/thresholds.baseline.json) keep their fields
    (value = raw, corrected, se, se_sq, ...): read from a row of the new naming they are what the
    check read from a format-2 row, at and above the noise floor."""
    from furprt.reports import check as K

    def measured_format2(row, key):          # reports/check.py's _measured before the naming rule
        name = key.split("_", 1)[1]
        corr, se = row.get(f"{key}_corrected"), row.get(f"{key}_se")
        best = corr if corr is not None else row[key]
        return {"value": row[key], "corrected": best, "se": se, "se_sq": row[f"{key}_mse_se"] if name == "rmse" else se,
                "best": best, "mse_corrected": row.get(f"{key}_mse_corrected"), "noise_floor": row.get(f"{key}_floor"),
                "floor_se": row.get(f"{key}_floor_se"), "display": row.get(f"{key}_display", f"{row[key]:.4g}"),
                "at_floor": bool(row.get(f"{key}_at_floor", False))}
    rng = np.random.default_rng(2)
    seen_floor = set()
    for bias in (0.05, 0.0):
        ref = M.Image(rng.random((12, 12, 3)), np.full((12, 12, 3), 1e-4))
        test = M.Image(ref.mean + bias + rng.normal(size=(12, 12, 3)) * 0.01, np.full((12, 12, 3), 1e-4))
        old, new = {}, {}
        for n, mv in M.compute(test, ref).items():
            old.update(_format2(mv, f"direct_{n}"))
            new.update(C.metric_fields(mv, f"direct_{n}"))
        for n in M.METRICS:
            a, b = measured_format2(old, f"direct_{n}"), K._measured(new, f"direct_{n}")
            assert a.keys() == b.keys()
            for k in a:
                assert a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]), (bias, n, k, a[k], b[k])
            seen_floor.add(b["at_floor"])
            if n in M.CORRECTED:
                assert b["value"] != b["corrected"]                  # raw and corrected are told apart
    assert seen_floor == {True, False}


def test_module_examples_pass():
    import doctest
    res = doctest.testmod(C, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.attempted >= 6 and res.failed == 0, res
