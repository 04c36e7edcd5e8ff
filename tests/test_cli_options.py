"""One way to say each thing on the command line, and exit codes that mean what the README says
(issue 23): -o/--out on every command that writes, checked before any work; a late OSError on
the user's output is exit 2 (the environment's: 3), never an internal error; --resolution WxH on
every command that renders; the --set hint for a bare comma list; JUnit durations; a Study of
a Scene object."""
import errno
import json
import re
import time
import xml.etree.ElementTree as ET

import pytest

import furprt.cli as cli
from furprt.cli import main
from furprt.cli import render as cli_render
from furprt.cli import study as cli_study
from furprt.cli import check as cli_check
from furprt.cli import data as cli_data
from furprt.errors import ParameterError

#: command line -> the cmd_* function that does its work
WRITERS = {
    "gt": (["gt", "sphere"], cli_render, "cmd_gt"),
    "precompute": (["precompute", "sphere"], cli_render, "cmd_precompute"),
    "render": (["render", "sphere", "--transfer-at", "points"], cli_render, "cmd_render"),
    "study": (["study", "sphere"], cli_study, "cmd_study"),
    "tune": (["tune", "sphere", "--max", "rmse=1"], cli_study, "cmd_tune"),
    "report": (["report", "results"], cli_study, "cmd_report"),
    "demo": (["demo"], cli_study, "cmd_demo"),
    "check": (["check"], cli_check, "cmd_check"),
    "data": (["data", "bandlimited"], cli_data, "cmd_data"),
}
FILE_OUTPUT = {"precompute", "render", "data"}        # -o names a file (else a folder)


def _spy(monkeypatch, name):
    """Replace the command's work by a recorder; returns the list of calls."""
    _, mod, fn = WRITERS[name]
    calls = []
    monkeypatch.setattr(mod, fn, lambda args: calls.append(args))
    return calls


def _listing(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.mark.parametrize("name", sorted(WRITERS))
def test_unwritable_output_is_exit_2_before_any_work(name, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    calls = _spy(monkeypatch, name)
    argv = WRITERS[name][0]
    leaf = "x.out" if name in FILE_OUTPUT else "x"
    before = _listing(tmp_path)
    for bad, why in (("/proc/nope/" + leaf, "cannot create a file in /proc"),
                     (str(tmp_path / "afile" / leaf), "afile is a file, not a folder")):
        assert main(argv + ["-o", bad, "--json"]) == 2, bad
        assert calls == []                                          # refused before the command's work
        err = json.loads(capsys.readouterr().out)
        assert err["kind"] == "input" and bad in err["error"] and why in err["error"], err
    # a folder where a file is needed, and a file where a folder is needed
    wrong = tmp_path if name in FILE_OUTPUT else tmp_path / "afile"
    assert main(argv + ["-o", str(wrong)]) == 2
    assert ("is a folder, expected a file" if name in FILE_OUTPUT else "is a file, expected a folder") \
        in capsys.readouterr().err
    assert calls == [] and _listing(tmp_path) == before              # no work, nothing written
    # negative control: a writable output (not yet existing, two levels deep) runs the command
    good = tmp_path / "new" / "sub" / leaf
    assert main(argv + ["-o", str(good)]) == 0
    assert len(calls) == 1 and _listing(tmp_path) == before          # the check itself leaves nothing


def test_check_junit_and_baseline_and_default_output_folder_checked_first(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    calls = _spy(monkeypatch, "check")
    assert main(["check", "--junit", "/proc/nope/j.xml"]) == 2
    assert "--junit /proc/nope/j.xml" in capsys.readouterr().err
    assert main(["check", "--update-baseline", "--baseline", "/proc/nope/b.json"]) == 2
    assert "--baseline /proc/nope/b.json" in capsys.readouterr().err
    assert main(["check", "--baseline", "/proc/nope/b.json"]) == 0          # only read without --update-baseline
    assert len(calls) == 1
    # the default output folder (out/ in the working folder) is checked too
    gt = _spy(monkeypatch, "gt")
    (tmp_path / "out").write_text("a file where the default folder would be")
    assert main(["gt", "sphere"]) == 2 and gt == []
    assert f"output folder {tmp_path / 'out'}: is a file, expected a folder" in capsys.readouterr().err


def _raise(exc):
    def fn(args):
        raise exc
    return fn


def test_late_oserror_on_the_users_output_is_exit_2_not_internal(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "res"
    for target in (out / "mean.exr", out / ".mean.exr.123.tmp", out):
        monkeypatch.setattr(cli_render, "cmd_gt", _raise(PermissionError(errno.EACCES, "Permission denied",
                                                                          str(target))))
        assert main(["gt", "sphere", "-o", str(out), "--json"]) == 2, target
        err = json.loads(capsys.readouterr().out)
        assert err["kind"] == "input" and str(target) in err["error"] and "Permission denied" in err["error"]
        assert "internal" not in err["error"] and "bug" not in err["hint"]
    # a file output: its siblings (render's coverage EXR) are the user's too
    monkeypatch.setattr(cli_render, "cmd_render", _raise(OSError(errno.EIO, "I/O error", str(out / "a.coverage.exr"))))
    assert main(["render", "sphere", "--transfer-at", "points", "-o", str(out / "a.exr")]) == 2
    assert str(out / "a.coverage.exr") in capsys.readouterr().err
    # the environment: a full disk, an unwritable cache (exit 3)
    monkeypatch.setattr(cli_render, "cmd_gt", _raise(OSError(errno.ENOSPC, "No space left on device", "/var/x")))
    assert main(["gt", "sphere", "-o", str(out)]) == 3
    assert "No space left on device" in capsys.readouterr().err
    monkeypatch.setattr(cli_render, "cmd_gt", _raise(PermissionError(errno.EACCES, "Permission denied",
                                                                      str(tmp_path / "cache" / "groundtruth" / "k"))))
    assert main(["gt", "sphere", "-o", str(out), "--json"]) == 3
    assert json.loads(capsys.readouterr().out)["kind"] == "environment"
    # negative control: an OSError elsewhere is still an internal error (exit 70, with its log)
    monkeypatch.setattr(cli_render, "cmd_gt", _raise(PermissionError(errno.EACCES, "Permission denied",
                                                                      "/elsewhere/file")))
    assert main(["gt", "sphere", "-o", str(out)]) == 70
    assert "internal error" in capsys.readouterr().err


def test_data_fetch_into_an_unwritable_cache_is_exit_3_before_download(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "cachefile").write_text("x")
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cachefile"))     # a file: no cache folder can be made
    monkeypatch.setenv("FURPRT_DATA", str(tmp_path))                    # nothing there: a download would be needed
    import furprt.data as data
    monkeypatch.setattr(data, "fetch", lambda *a, **k: pytest.fail("fetch called"))
    assert main(["data", "fetch", "stanford-bunny", "--json"]) == 3
    err = json.loads(capsys.readouterr().out)
    assert err["kind"] == "environment" and "cachefile" in err["error"] and "FURPRT_CACHE" in err["hint"]


def test_set_help_says_toml_and_a_bare_comma_list_gets_the_fix(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    p = cli.build_parser()
    sub = p._subparsers._group_actions[0].choices
    for c in ("gt", "precompute", "render", "study", "tune"):
        h = " ".join(sub[c].format_help().split())
        assert "VALUE is TOML" in h and "camera.resolution=[32,32]" in h, c
    # the real command: the scene is loaded (and refused) before anything is rendered
    assert main(["gt", "sphere", "--set", "camera.resolution=32,32", "--json"]) == 2
    err = json.loads(capsys.readouterr().out)
    assert "camera.resolution" in err["error"] and "'32,32'" in err["error"]
    assert "--set camera.resolution=[32,32]" in err["hint"] and "TOML" in err["hint"]
    assert main(["gt", "sphere", "--set", "materials.fur_albedo=0.2,0.3,0.4"]) == 2
    assert "--set materials.fur_albedo=[0.2,0.3,0.4]" in capsys.readouterr().err
    # negative control: the bracketed list (and a bare string) are accepted
    a = p.parse_args(["gt", "sphere", "--set", "camera.resolution=[32,32]", "--set", "fur.pattern=uniform"])
    sc = cli.load_scene_args(a)
    assert sc.camera.resolution == [32, 32] and sc.fur.pattern == "uniform"
    assert main(["gt", "sphere", "--set", "fur.alpha=abc"]) == 2                  # no list hint for a non-list key
    assert "brackets" not in capsys.readouterr().err


@pytest.mark.parametrize("name", sorted(WRITERS))
def test_o_and_out_and_old_output_spelling_parse_alike(name):
    p = cli.build_parser()
    argv = WRITERS[name][0]
    dest = {"gt": "out", "check": "out"}.get(name, "output")
    vals = {flag: getattr(p.parse_args(argv + [flag, "somewhere"]), dest) for flag in ("-o", "--out", "--output")}
    assert vals == {"-o": "somewhere", "--out": "somewhere", "--output": "somewhere"}
    assert getattr(p.parse_args(argv), dest) is None
    h = p._subparsers._group_actions[0].choices[name].format_help()
    assert "-o" in h and "--out" in h and "--output" not in h                 # one spelling shown


def test_resolution_on_every_rendering_command():
    p = cli.build_parser()
    for argv in (["gt", "sphere"], ["render", "sphere", "--transfer-at", "points"]):
        a = p.parse_args(argv + ["--resolution", "24x16"])
        assert cli.overrides_of(a)["camera.resolution"] == [24, 16]
        assert cli.load_scene_args(a).camera.resolution == [24, 16]
        assert "camera.resolution" not in cli.overrides_of(p.parse_args(argv))
    for argv in (["study", "sphere"], ["tune", "sphere"], ["demo"]):
        assert cli.parse_resolution(p.parse_args(argv + ["--resolution", "24x16"]).resolution) == [24, 16]
    with pytest.raises(SystemExit):                                            # precompute does not read the camera
        p.parse_args(["precompute", "sphere", "--resolution", "8x8"])
    for bad, eg in (("32,32", "e.g. 32x32"), ("0x8", "1..8192"), ("big", "e.g. 256x256")):
        with pytest.raises(ParameterError, match=eg):
            cli.parse_resolution(bad)


def test_demo_resolution_and_deprecated_res(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    import furprt.reports.study as rs
    from furprt.errors import BoundExceeded
    got = []

    def fake(scenes, **kw):
        got.append(kw["resolution"])
        raise BoundExceeded("stop here")              # no rendering: only what demo hands the study
    monkeypatch.setattr(rs, "Study", fake)
    assert main(["demo", "--resolution", "12x10", "--quiet"]) == 1
    assert got == [[12, 10]] and "deprecated" not in capsys.readouterr().err
    assert main(["demo", "--res", "12", "--quiet"]) == 1
    assert got[-1] == [12, 12] and "--res is deprecated; use --resolution 12x12" in capsys.readouterr().err
    assert main(["demo", "--res", "12", "--resolution", "12x12"]) == 2
    h = cli.build_parser()._subparsers._group_actions[0].choices["demo"].format_help()
    assert "--resolution" in h and not re.search(r"--res\b", h)          # hidden


def test_demo_new_starts_afresh(tmp_path, monkeypatch):
    """demo --new hands new=True to its study (which moves an earlier demo aside); without it, new=False."""
    monkeypatch.chdir(tmp_path)
    import furprt.reports.study as rs
    from furprt.errors import BoundExceeded
    got = []

    def fake(scenes, **kw):
        got.append(kw["new"])
        raise BoundExceeded("stop here")
    monkeypatch.setattr(rs, "Study", fake)
    assert main(["demo", "--quiet"]) == 1 and main(["demo", "--new", "--quiet"]) == 1
    assert got == [False, True]


def test_junit_records_each_checks_measured_duration(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    p = tmp_path / "t.toml"
    p.write_text('[[check]]\nname = "tiny"\nscene = "sphere"\nset = { "camera.resolution" = [8, 8] }\ngt_spp = 4\n'
                 'config = { subset = "1,16", poly_order = 0, sh_bands = 1, samples = 4 }\n'
                 'bounds = { direct_ssim = 0.0 }\n'
                 '[[check]]\nname = "no-data"\nscene = "plane-121"\ngt_spp = 4\n'
                 'config = { subset = "1,16", poly_order = 0, sh_bands = 1, samples = 4 }\n'
                 'bounds = { direct_ssim = 0.0 }\n')
    monkeypatch.setenv("FURPRT_DATA", str(tmp_path))            # plane-121's envmap is not there: skipped
    monkeypatch.setenv("FURPRT_OFFLINE", "1")
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cache"))
    t0 = time.perf_counter()
    assert main(["check", "--thresholds", str(p), "--junit", "j.xml", "--quiet"]) == 0
    wall = time.perf_counter() - t0
    root = ET.parse(tmp_path / "j.xml").getroot()
    cases = {c.get("name"): c for c in root.iter("testcase")}
    assert cases["no-data"].find("skipped") is not None
    t = float(cases["tiny"].get("time"))
    assert 0.01 < t <= wall                                     # measured: it rendered a ground truth and a study
    assert float(cases["no-data"].get("time")) < t
    total = float(root.find("testsuite").get("time"))
    assert total == pytest.approx(sum(float(c.get("time")) for c in cases.values()), abs=2e-3)


def test_study_of_a_scene_object(tmp_path):
    import furprt
    ov = {"fur.alpha": 10, "camera.resolution": [8, 8]}
    sc = furprt.load_scene("sphere", ov)
    kw = dict(subsets="1,16", poly_orders=[1], sh_bands=[1], samples=[8], gt_spp=4, modes=["direct"], progress=False,
              groups=2, metrics=["rmse"])
    st = furprt.Study(sc, out=tmp_path / "s", **kw)
    rows = st.run()
    assert [r["status"] for r in rows] == ["ok"] and rows[0]["scene"] == "sphere"
    assert rows[0]["resolution"] == "8x8"
    meta = json.loads((tmp_path / "s" / "study.json").read_text())
    src = meta["scene_sources"]["sphere"]
    assert src["source"] == "sphere" and src["overrides"] == {"fur.alpha": 10.0, "camera.resolution": [8, 8]}
    assert src["scene"]["fur"]["alpha"] == 10.0 and src["hash"] == sc.hash()
    im = furprt.load_images(rows[0])
    assert im["test"].shape == (8, 8, 3)
    # the same scene by name with the recorded overrides is the same study: it resumes, nothing is measured again
    again = furprt.Study(["sphere"], out=tmp_path / "s", overrides=src["overrides"], **kw)
    assert [c.key(*again.context(c)) for c in again.configs()] == [rows[0]["key"]]
    assert len(again.run()) == 1
    # the study's own settings apply on top of the object (and make other rows)
    other = furprt.Study([sc], out=tmp_path / "s6", resolution=[6, 6], **kw)
    base = other.base_scene("sphere")
    assert base.fur.alpha == 10.0 and base.camera.resolution == [6, 6]
    assert [c.key(*other.context(c)) for c in other.configs()] != [rows[0]["key"]]
    # refused: two different scenes of one name, a name and an object of it, a non-scene
    with pytest.raises(ParameterError, match="two different scenes named 'sphere'"):
        furprt.Study([sc, furprt.load_scene("sphere")], out=tmp_path / "x", **kw)
    with pytest.raises(ParameterError, match="both by name and as a scene object"):
        furprt.Study([sc, "sphere"], out=tmp_path / "x", **kw)
    with pytest.raises(ParameterError, match="expected a scene name"):
        furprt.Study([42], out=tmp_path / "x", **kw)
