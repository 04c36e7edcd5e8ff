"""A study folder holds one study: a rerun resumes, other row settings are refused, --new starts afresh,
--extend adds a grown sweep, study.json keeps the history; a study with nothing measured exits 1."""
import json

import pytest

from furprt.cli import main

BASE = ["study", "sphere", "--subsets", "1,16", "--sh-bands", "1", "--samples", "8", "--modes", "direct",
        "--no-speed", "--no-budget", "--quiet", "--json"]


def _run(capsys, out, *args):
    rc = main([*BASE, "-o", str(out), *args])
    o = capsys.readouterr()
    return rc, o.out, o.err


def _lines(out):
    return [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]


def _history(out):
    return json.loads((out / "study.json").read_text())["history"]


def test_rerun_resumes_refuses_other_settings_extends_and_starts_afresh(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "s"
    first = ["--poly-orders", "0", "--gt-spp", "4", "--resolution", "16x16"]
    rc, so, se = _run(capsys, out, *first)
    assert rc == 0, se
    assert json.loads(so)["ok"] == 1 and len(_lines(out)) == 1
    # the same settings again: resumes, nothing measured twice
    rc, so, se = _run(capsys, out, *first)
    assert rc == 0, se
    assert json.loads(so)["measured_now"] == 0 and len(_lines(out)) == 1
    assert [h["measured"] for h in _history(out)] == [1, 0] and [h["how"] for h in _history(out)] == ["first", "resume"]
    before = (out / "study.json").read_text(), (out / "results.jsonl").read_text()
    # other ground-truth spp, other resolution: refused (exit 2), naming the setting, old and new value
    for args, named in ((["--poly-orders", "0", "--gt-spp", "8", "--resolution", "16x16"],
                         "gt_spp (sphere): 4 in the folder, 8 now"),
                        (["--poly-orders", "0", "--gt-spp", "4", "--resolution", "12x12"],
                         "resolution (sphere): 16x16 in the folder, 12x12 now"),
                        (["--poly-orders", "0", "--gt-spp", "8", "--resolution", "12x12"],
                         "gt_spp (sphere): 4 in the folder, 8 now; resolution (sphere): 16x16 in the folder, 12x12 now")):
        rc, so, se = _run(capsys, out, *args)
        err = json.loads(so)
        assert rc == 2 and named in err["error"], (rc, so, se)
        assert "--new" in err["hint"] and "--extend" in err["hint"]
        for other in ("gt_spp", "resolution"):        # and names only what differs
            assert (other in named) == (other in err["error"]), (other, err["error"])
    # a grown sweep: refused without --extend (naming the new value), added with it
    rc, so, se = _run(capsys, out, "--poly-orders", "0,1", "--gt-spp", "4", "--resolution", "16x16")
    err = json.loads(so)
    assert rc == 2 and "poly_order 1" in err["error"] and "--extend" in err["hint"], so
    assert ((out / "study.json").read_text(), (out / "results.jsonl").read_text()) == before   # refusals write nothing
    rc, so, se = _run(capsys, out, "--poly-orders", "0,1", "--gt-spp", "4", "--resolution", "16x16", "--extend")
    assert rc == 0, se
    s = json.loads(so)
    assert s["rows"] == 2 and s["measured_now"] == 1
    rows = _lines(out)
    assert sorted(r["poly_order"] for r in rows) == [0, 1] and len({r["key"] for r in rows}) == 2
    doc = json.loads((out / "study.json").read_text())
    assert doc["sweep"]["poly_order"] == [0, 1] and doc["settings"]["gt_spp"] == {"sphere": 4}
    # a sweep within the folder's: resumes, reports its own rows
    rc, so, se = _run(capsys, out, "--poly-orders", "1", "--gt-spp", "4", "--resolution", "16x16")
    assert rc == 0 and json.loads(so)["rows"] == 1 and len(_lines(out)) == 2, se
    hist = _history(out)
    assert [h["how"] for h in hist] == ["first", "resume", "extend", "resume"]      # one entry per run
    for h in hist:
        assert h["started"] and h["finished"] and h["commit"] and h["versions"]["furprt"] and h["run"]["gt_spp"] == 4
    # --new: the old folder moved aside whole, the new one holds the new study only
    rc, so, se = _run(capsys, out, "--poly-orders", "0", "--gt-spp", "8", "--resolution", "16x16", "--new")
    assert rc == 0, se
    rows = _lines(out)
    assert len(rows) == 1 and rows[0]["gt_spp"] == 8
    old = [p for p in tmp_path.iterdir() if p.name.startswith("s.replaced-")]
    assert len(old) == 1 and len(_lines(old[0])) == 2 and len(_history(old[0])) == 4
    hist = _history(out)
    assert len(hist) == 1 and hist[0]["how"] == "new" and hist[0]["replaced"] == str(old[0])
    # --new and --extend exclude each other
    rc, so, se = _run(capsys, out, "--poly-orders", "0", "--new", "--extend")
    assert rc == 2 and "not allowed with argument" in so + se


def test_folder_of_an_older_furprt_is_checked_against_its_rows(tmp_path, capsys, monkeypatch):
    """A study.json without settings (written before): the rows' gt_spp and resolution are compared."""
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "s"
    args = ["--poly-orders", "0", "--gt-spp", "4", "--resolution", "16x16"]
    assert _run(capsys, out, *args)[0] == 0
    doc = json.loads((out / "study.json").read_text())
    legacy = {k: v for k, v in doc.items() if k not in ("settings", "configurations", "sweep", "history")}
    (out / "study.json").write_text(json.dumps(legacy))
    rc, so, _ = _run(capsys, out, "--poly-orders", "0", "--gt-spp", "8", "--resolution", "16x16")
    assert rc == 2 and "gt_spp (sphere): 4 in the folder, 8 now" in json.loads(so)["error"]
    rc, so, se = _run(capsys, out, *args)
    assert rc == 0 and json.loads(so)["measured_now"] == 0 and len(_lines(out)) == 1, se


def test_study_with_nothing_measured_exits_1_naming_the_reasons(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cache"))
    rc = main([*BASE[:-1], "-o", str(tmp_path / "bad"), "--poly-orders", "2,3", "--gt-spp", "4",
               "--resolution", "16x16"])
    so = capsys.readouterr().out
    assert rc == 1, so
    assert "0 of 2 configurations measured: 2 invalid (1: poly_order = 2 needs at least 3 layers" in so, so
    assert "1: poly_order = 3 needs at least 4 layers" in so
    # the Python API returns normally, with the reasons by count
    from furprt.reports.run import run_study
    from furprt.reports.study import Study
    st = Study(["sphere"], out=tmp_path / "bad", subsets="1,16", poly_orders=[2, 3], sh_bands=[1], samples=[8],
               gt_spp=4, resolution=[16, 16], modes=["direct"], progress=False)
    info = run_study(st, speed=False, budget=False, fig3=False, progress=False)
    assert info["ok"] == 0 and info["invalid"] == 2 and sum(info["reasons"].values()) == 2
    # negative control: one valid configuration among them and the exit is 0
    rc = main([*BASE, "-o", str(tmp_path / "good"), "--poly-orders", "1,2", "--gt-spp", "4", "--resolution", "16x16"])
    s = json.loads(capsys.readouterr().out)
    assert rc == 0 and s["ok"] == 1 and s["invalid"] == 1


def test_new_and_extend_exclude_each_other_in_the_api(tmp_path):
    from furprt.errors import ParameterError
    from furprt.reports.study import Study
    with pytest.raises(ParameterError, match="give one of them"):
        Study(["sphere"], out=tmp_path, new=True, extend=True, progress=False)


def test_a_study_of_a_toml_path_resumes_and_still_refuses_other_overrides(tmp_path, capsys, monkeypatch):
    """A scene given as a TOML path (its name has dots) resumes; the old check read its per-scene
    overrides as an older furprt's study-wide dict and refused every rerun."""
    import shutil
    from pathlib import Path
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cache"))
    toml = tmp_path / "my.sphere.toml"
    shutil.copy(Path(__file__).parents[1] / "scenes" / "sphere.toml", toml)
    out = tmp_path / "s"
    args = ["study", str(toml), "--subsets", "all", "--poly-orders", "-1", "--sh-bands", "1", "--samples", "8",
            "--modes", "direct", "--no-speed", "--no-budget", "--quiet", "--json", "--gt-spp", "4",
            "--resolution", "8x8", "-o", str(out)]
    assert main(args) == 0, capsys.readouterr().err
    capsys.readouterr()
    assert main(args) == 0, capsys.readouterr()          # the rerun resumes
    assert json.loads(capsys.readouterr().out)["measured_now"] == 0
    rc = main([*args, "--set", "fur.alpha=5"])           # negative control: another override is refused
    err = json.loads(capsys.readouterr().out)
    assert rc == 2 and "overrides" in err["error"] and "fur.alpha" in err["error"], err
