"""The sections of the rotation and interreflection studies (issue 21) in ``furprt report``
(:mod:`furprt.reports.html.studies`), on documents made by hand in the studies' own format: no study
runs here (the studies themselves: tests/test_rotation.py, tests/test_bounces.py).

Agreement: every row of the study's own Markdown tables (its ``markdown(doc)``, the README block) is a
row of the section's tables, cell for cell; control: the section of a document changed by one figure
misses a row.
"""
from __future__ import annotations

import copy
import html
import importlib.util
import json
import re

import pytest

from conftest import ROOT
from furprt.errors import InputError
from furprt.reports.html.studies import (interreflection_section, is_studies_folder, rotation_section,
                                         study_sections)

RUN = {"command": "python studies/x.py --quick", "commit": "abc1234", "date": "2026-12-25 06:00 UTC",
       "machine": "x86_64, 2 cores", "load_average_at_start": [1.0, 1.0, 1.0]}


def _study(name):
    """The study script ``studies/NAME.py`` as a module (its functions; nothing runs)."""
    spec = importlib.util.spec_from_file_location(f"{name}_study_sections", ROOT / "studies" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def rotation_doc() -> dict:
    """A rotation.json in the study's format: its own agreement test (``same``) fills z and the verdicts;
    the 145-degree row does not agree and one control passes at 30 degrees (both must show)."""
    rot = _study("rotation")
    e = lambda v, se: {"relmse": v, "relmse_se": se, "pixels": 200}
    e0 = e(-2.5e-4, 2.1e-4)
    rows = []
    for deg, v, se in ((0.0, -2.5e-4, 2.1e-4), (30.0, -1.3e-4, 1.6e-4), (90.0, 2.1e-4, 2.4e-4), (145.0, 2.2e-3, 2.5e-4)):
        ok, z = rot.same(e(v, se), e0)
        rows.append({"degrees": deg, **e(v, se), "same": ok, "z": z})
    controls = []
    for deg in (30.0, 90.0, 145.0):
        for name, v in (("lighting not turned (camera moved only)", 3e-3), ("x0.97", 1.1e-3 if deg > 30 else -1e-4)):
            ok, z = rot.same(e(v, 2e-4), e0)
            controls.append({"degrees": deg, "control": name, **e(v, 2e-4), "same": ok, "z": z})
    vrows = [{"degrees": d, **e(v, 2e-4), "same": True, "z": z, "subset": [1, 4, 7, 10, 13, 16], "poly_order": 3,
              "tau": "planar"} for d, v, z in ((0.0, 1.1e-3, 0.0), (30.0, 1.3e-3, 0.6), (90.0, 1.4e-3, 0.8), (145.0, 1.6e-3, 1.1))]
    return {"axis": [1.0, 1.0, 0.0], "angles": [30.0, 90.0, 145.0], "sigmas": rot.SIGMAS,
            "settings": dict(rot.QUICK), "rows": rows, "controls": controls, "vertex_rows": vrows,
            "rotation_cost": {"bands": 6, "seconds": 0.00099}, "time_s": 33.2,
            "region": "object pixels fully covered in both images", "reference": "direct ground truth, rotated mesh",
            "metric": "relMSE, noise-corrected", **RUN}


def interreflection_doc() -> dict:
    """An interreflection.json in the study's format (two scenes, N = 0, 1, 2; per-point rows on one,
    one of them with no SE: at the noise floor)."""
    ir = _study("interreflection")
    m = lambda r, se, d, dse: {"rmse": r, "rmse_se": se, "pixels": 200, "mean_diff": d, "mean_diff_se": dse,
                               "ref_mean": 0.07}
    scenes = []
    for name, tau, k in (("plane-121", "planar", 1.0), ("sphere", "traced", 0.05)):
        rows = []
        for n, (r, d, t) in enumerate(((9.8e-3, 8.6e-3, 0.017), (3.9e-3, 1.8e-3, 0.031), (3.7e-3, 1.4e-3, 0.042))):
            rows.append({"bounces": n, "full": m(k * r, k * 4e-4, k * d, k * 2.7e-4),
                         "direct": m(k * 3.6e-3, k * 3e-4, k * 8e-4, k * 3e-4), "precompute_s": t,
                         "cost_ratio": round(t / 0.017, 3)})
        for r in rows:
            r["share_removed"] = 1.0 - abs(r["full"]["mean_diff"]) / abs(rows[0]["full"]["mean_diff"])
            r["share_removed_se"] = r["full"]["mean_diff_se"] / abs(rows[0]["full"]["mean_diff"])
        scenes.append({"scene": name, "tau": tau, "subset": [1, 4, 7], "poly_order": 3, "sh_bands": 3, "rows": rows,
                       "gt_full_over_direct": m(k * 3.6e-3, k * 3e-4, k * 8.4e-3, k * 2.8e-4)})
    scenes[0]["points_rows"] = [{"bounces": n, "full": m(r, se, d, 2.7e-4), "direct": m(r, se, d, 2.7e-4)}
                                for n, r, se, d in ((0, 9.6e-3, 3.5e-4, 8.8e-3), (1, 2.2e-3, float("nan"), 1.25e-3))]
    return {"settings": dict(ir.QUICK), "scenes": scenes, "time_s": 29.2, "region": "object pixels of both images",
            "reference": "full ground truth", "share": "1 - |D_N| / |D_0|", **RUN}


def _text(markup: str) -> str:
    return html.unescape(re.sub(r"<[^>]+>", "", markup))


def missing_rows(markup: str, md: str) -> list:
    """The data rows of ``md``'s tables (not their headers) that no row of the section's tables holds, cell for
    cell (the section may have more columns; an SE of 'nan' is the section's 'at the noise floor')."""
    cell = lambda c: re.sub(r" \(at the noise floor.*\)$", "", _text(c).strip())
    ours = [[cell(c) for c in re.findall(r"<td>(.*?)</td>", tr)] for tr in re.findall(r"<tr>(.*?)</tr>", markup)]
    lines = md.splitlines()
    rows = [x for i, x in enumerate(lines) if x.startswith("| ")
            and not (i + 1 < len(lines) and lines[i + 1].startswith("|---"))]
    want = [[c.strip().replace(" ± nan", "") for c in x.strip().strip("|").split("|")] for x in rows]
    assert len(want) >= 4, "the study's Markdown has no table rows to compare"
    def in_order(w, r):                  # every cell of w in r, in w's order (r may have more columns)
        it = iter(r)
        return all(any(c == x for x in it) for c in w)
    return [w for w in want if not any(in_order(w, r) for r in ours)]


def _write(folder, name, doc):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text(json.dumps(doc))
    return folder


def test_rotation_section_holds_the_studys_table_and_chart(tmp_path):
    doc = rotation_doc()
    page = rotation_section(_write(tmp_path / "a", "rotation.json", doc))
    assert page.startswith('<section id="rotation">') and page.count("<svg") == 1
    md = _study("rotation").markdown(dict(doc, load_average_at_start=[1.0]))
    assert missing_rows(page, md) == []
    text = _text(page)
    for what in (doc["metric"], doc["region"], doc["reference"], doc["command"], doc["commit"], doc["date"],
                 "agrees within 3 SE", "0.99 ms per lighting change"):
        assert what in text
    assert "<b>NO</b>" in page and "90, 145 of 3" in text          # the row that disagrees, the control that passes
    # controls: one figure changed (30 degrees' relMSE, one control's shift), a cell of the study's table is missing
    for change in (lambda d: d["rows"][1].update(relmse=d["rows"][1]["relmse"] * 1.1),
                   lambda d: d["controls"][0].update(z=d["controls"][0]["z"] - 0.5)):
        bad = copy.deepcopy(doc)
        change(bad)
        assert missing_rows(rotation_section(_write(tmp_path / "b", "rotation.json", bad)), md)


def test_interreflection_section_holds_the_studys_table_and_chart(tmp_path):
    doc = interreflection_doc()
    page = interreflection_section(_write(tmp_path / "a", "interreflection.json", doc))
    assert page.startswith('<section id="interreflection">') and page.count("<svg") == 1
    md = _study("interreflection").markdown(doc)
    assert missing_rows(page, md) == []
    text = _text(page)
    for what in (doc["region"], doc["reference"], doc["share"], doc["command"], doc["commit"], doc["date"],
                 "0.0022 (at the noise floor: its MSE within 2 SE of 0; no SE)"):
        assert what in text
    for change in (lambda d: d["scenes"][1]["rows"][2]["full"].update(rmse=d["scenes"][1]["rows"][2]["full"]["rmse"] * 1.1),
                   lambda d: d["scenes"][0]["gt_full_over_direct"].update(mean_diff=9e-3),     # bounce / D_GT moves
                   lambda d: d["scenes"][0]["rows"][1].update(share_removed=0.5)):
        bad = copy.deepcopy(doc)
        change(bad)
        assert missing_rows(interreflection_section(_write(tmp_path / "b", "interreflection.json", bad)), md)
    # control: two columns of the section swapped in every row (RMSE vs full and vs direct) must miss rows
    swapped = re.sub(r"(<tr>(?:<td>.*?</td>){2})(<td>.*?</td>)((?:<td>.*?</td>){4})(<td>.*?</td>)",
                     lambda m: m.group(1) + m.group(4) + m.group(3) + m.group(2), page)
    assert swapped != page and missing_rows(swapped, md)


@pytest.mark.parametrize("name, section", [("rotation", rotation_section), ("interreflection", interreflection_section)])
def test_the_sections_of_the_studies_recorded_outputs_agree_with_their_tables(tmp_path, name, section):
    """The studies' real outputs (benchmarks/results, README-sized runs) give sections holding every row of
    their Markdown tables (NaN SEs and all)."""
    import shutil
    shutil.copy(ROOT / "benchmarks" / "results" / f"{name}.json", tmp_path)
    doc = json.loads((tmp_path / f"{name}.json").read_text())
    page = section(tmp_path)
    assert page.count("<svg") == 1 and missing_rows(page, _study(name).markdown(doc)) == []


def test_no_json_no_section_and_a_damaged_one_is_a_named_error(tmp_path):
    assert rotation_section(tmp_path) == "" and interreflection_section(tmp_path) == "" == study_sections(tmp_path)
    assert not is_studies_folder(tmp_path)
    for name, fn, bad in (("rotation.json", rotation_section, '{"rows": [{}]}'),
                          ("rotation.json", rotation_section, "[1, 2]"),
                          ("interreflection.json", interreflection_section, "not json"),
                          ("interreflection.json", interreflection_section, '{"scenes": [{"rows": [{"bounces": 0}]}]}')):
        d = tmp_path / f"bad{len(bad)}"
        d.mkdir()
        (d / name).write_text(bad)
        with pytest.raises(InputError, match=re.escape(f"{d / name}: not the output of studies/{name[:-5]}.py")):
            fn(d)


def test_furprt_report_of_a_folder_of_the_studies_outputs(tmp_path, capsys):
    """``python studies/NAME.py --out DIR`` then ``furprt report DIR``: the page holds both sections; a damaged
    JSON exits 2 naming it; a folder of a study's results is not taken for one (its own report)."""
    from furprt.cli import main
    d = _write(tmp_path / "st", "rotation.json", rotation_doc())
    _write(d, "interreflection.json", interreflection_doc())
    assert is_studies_folder(d)
    assert main(["report", str(d), "-o", str(tmp_path / "rep")]) == 0
    page = (tmp_path / "rep" / "index.html").read_text()
    assert 'id="rotation"' in page and 'id="interreflection"' in page and page.count("<svg") == 2
    assert json.loads((tmp_path / "rep" / "report.json").read_text())["kind"] == "studies"
    assert (tmp_path / "rep" / "report.css").is_file()
    (d / "rotation.json").write_text('{"axis": [1, 1, 0]}')
    capsys.readouterr()
    assert main(["report", str(d), "-o", str(tmp_path / "rep2")]) == 2
    assert "rotation.json: not the output of studies/rotation.py" in capsys.readouterr().err
    (d / "results.jsonl").write_text("")
    assert not is_studies_folder(d)
