"""The CLI for CI systems: exit codes, JSON errors, --version everywhere, the internal-error log,
study --envmap/--mesh, file modes under a umask, and Mitsuba's variant left alone by furprt."""
import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import furprt.cli as cli
from conftest import ROOT
from furprt.cli import main


def _sub(*args, env=None, cwd=None, code=None):
    e = dict(os.environ, **(env or {}))
    cmd = [sys.executable, "-c", code] if code else [sys.executable, "-m", "furprt.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd or ROOT, env=e, timeout=300)


def _subcommands():
    p = cli.build_parser()
    return sorted(p._subparsers._group_actions[0].choices)


def test_version_on_every_subcommand(capsys):
    from furprt import __version__
    cmds = _subcommands()
    assert {"scenes", "gt", "precompute", "render", "study", "tune", "report", "demo", "check", "data",
            "cache"} <= set(cmds)
    for c in [None] + cmds:
        assert main(([c] if c else []) + ["--version"]) == 0, c
        assert capsys.readouterr().out.strip() == f"furprt {__version__}", c
    r = _sub("data", "--version")                 # the real entry point too
    assert r.returncode == 0 and r.stdout.strip() == f"furprt {__version__}"


def test_usage_errors_exit_2_and_are_json_under_json(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["gt", "sphere", "--no-such-option"]) == 2
    assert "unrecognized arguments" in capsys.readouterr().err
    assert main(["gt", "sphere", "--no-such-option", "--json"]) == 2
    err = json.loads(capsys.readouterr().out)
    assert set(err) == {"error", "kind", "hint"} and err["kind"] == "usage" and "--no-such-option" in err["error"]
    assert main(["no-such-command"]) == 2


def test_bad_input_exit_2_with_json_error_objects(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["precompute", "nosuchscene", "--json"]) == 2
    err = json.loads(capsys.readouterr().out)
    assert set(err) == {"error", "kind", "hint"} and err["kind"] == "spec" and "built-in scenes: " in err["error"]
    assert main(["gt", "sphere", "--envmap", "no-such-key", "--json"]) == 2
    err = json.loads(capsys.readouterr().out)
    assert "no-such-key" in err["error"] and "kerner-parking-lot" in err["error"]      # names the valid keys
    assert main(["data", "fetch", "no-such-key"]) == 2
    e = capsys.readouterr().err
    assert "data key 'no-such-key' is not in the registry; known keys: kerner-parking-lot, openexr-orientation, " \
           "stanford-bunny" in e and "hint:" in e
    assert main(["precompute", "sphere", "--set", "fur.alpha=-3", "--json"]) == 2
    assert "fur.alpha" in json.loads(capsys.readouterr().out)["error"]


def test_furprt_data_env_and_missing_data_offline(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)                      # nothing may land in the source tree
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("FURPRT_DATA", str(empty))
    monkeypatch.setenv("FURPRT_OFFLINE", "1")
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cache"))
    assert main(["scenes", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["sphere"]["ready"] and rows["sphere"]["data_missing"] == []
    assert rows["plane-121"]["data_missing"] == ["kerner-parking-lot"] and not rows["plane-121"]["ready"]
    assert set(rows["bunny-1000"]["data_missing"]) == {"stanford-bunny", "kerner-parking-lot"}
    assert main(["scenes"]) == 0
    assert "plane-121" in (out := capsys.readouterr().out) and "[data missing: kerner-parking-lot" in out
    assert main(["data", "--json"]) == 0
    assert {r["where"] for r in json.loads(capsys.readouterr().out)} == {"missing"}
    assert main(["data", "--check"]) == 1                                       # nothing found
    capsys.readouterr()
    # data missing while offline: exit 3, naming the key, the URL and FURPRT_DATA
    for cmd in (["data", "fetch", "kerner-parking-lot"],
                ["gt", "plane-121", "--spp", "1", "--set", "camera.resolution=[8,8]", "--quiet"]):
        assert main(cmd + ["--json"]) == 3, cmd
        err = json.loads(capsys.readouterr().out)
        assert err["kind"] == "data" and "'kerner-parking-lot'" in err["error"] and str(empty) in err["error"]
        assert "https://raw.githubusercontent.com/" in err["error"] and "FURPRT_DATA" in err["hint"]
    # FURPRT_DATA that is not a folder (or does not exist): exit 2 for every command that needs a
    # data file; the listings list, mark what is unavailable and warn (how a user finds the problem)
    f = tmp_path / "file"
    f.write_text("x")
    for bad in (f, tmp_path / "none"):
        monkeypatch.setenv("FURPRT_DATA", str(bad))
        for cmd in (["data", "fetch"], ["gt", "plane-121", "--spp", "1"]):
            assert main(cmd + ["--json"]) == 2, cmd
            assert "is not a folder" in json.loads(capsys.readouterr().out)["error"]
        assert main(["scenes", "--json"]) == 0
        cap = capsys.readouterr()
        rows = {r["name"]: r for r in json.loads(cap.out)}
        assert rows["sphere"]["ready"] and not rows["bunny-1000"]["ready"]
        assert "is not a folder" in rows["bunny-1000"]["data"]["mesh.path"]["where"]
        assert "warning: FURPRT_DATA=" in cap.err and "is not a folder" in cap.err
        assert main(["scenes"]) == 0
        assert "[data unavailable: stanford-bunny, kerner-parking-lot (see the warning)]" in capsys.readouterr().out
        assert main(["data", "--json"]) == 0
        cap = capsys.readouterr()
        assert all(r["where"] in ("invalid", "cache") for r in json.loads(cap.out)) and "is not a folder" in cap.err


def test_no_usable_llvm_or_variant_exits_3(tmp_path):
    r = _sub("precompute", "sphere", "--samples", "4", env={"DRJIT_LIBLLVM_PATH": "/nonexistent/libLLVM.so"},
             cwd=tmp_path)
    assert r.returncode == 3, r.stderr
    assert "DRJIT_LIBLLVM_PATH='/nonexistent/libLLVM.so' does not exist" in r.stderr and "Traceback" not in r.stderr
    r = _sub("precompute", "sphere", "--samples", "4", "--json", env={"FURPRT_VARIANT": "scalar_rgb"}, cwd=tmp_path)
    assert r.returncode == 3 and json.loads(r.stdout)["kind"] == "environment", r.stderr
    assert "FURPRT_VARIANT='scalar_rgb'" in r.stderr and not list(tmp_path.iterdir())


def test_internal_error_exit_70_with_log(monkeypatch, tmp_path, capsys):
    import furprt.cli.data as cdata
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cache"))

    def boom(args):
        raise RuntimeError("boom in cmd_data")
    monkeypatch.setattr(cdata, "cmd_data", boom)
    assert main(["data"]) == 70
    err = capsys.readouterr().err
    assert "internal error: RuntimeError: boom in cmd_data" in err and "Traceback" not in err
    log = Path(err.split("the traceback is in ")[1].split()[0])
    assert log.parent == tmp_path / "cache" / "logs" and log.is_file()
    text = log.read_text()
    assert "Traceback (most recent call last)" in text and "RuntimeError: boom in cmd_data" in text
    assert "furprt data" in text.splitlines()[0]
    assert [p.name for p in log.parent.iterdir() if p.name.startswith(".")] == []     # written atomically
    assert main(["data", "--json"]) == 70
    j = json.loads(capsys.readouterr().out)
    assert set(j) == {"error", "kind", "hint"} and j["kind"] == "internal" and "boom" in j["error"]
    assert Path(j["hint"].split("the traceback is in ")[1]).is_file()


def _own_inputs(folder: Path):
    """A 3x3-vertex plane facing +y and a small lat-long EXR: a user's own files, not registry keys."""
    from furprt.io import write_exr
    n = 3
    v = [(x / (n - 1) * 2 - 1, 0, z / (n - 1) * 2 - 1) for z in range(n) for x in range(n)]
    f = []
    for z in range(n - 1):
        for x in range(n - 1):
            a = z * n + x + 1
            f += [(a, a + n, a + 1), (a + 1, a + n, a + n + 1)]
    obj = folder / "grid.obj"
    obj.write_text("".join(f"v {a} {b} {c}\n" for a, b, c in v) + "".join(f"f {a} {b} {c}\n" for a, b, c in f))
    exr = folder / "env.exr"
    write_exr(exr, np.random.default_rng(1).uniform(0.2, 3, (8, 16, 3)).astype(np.float32))
    return obj, exr


def test_study_envmap_and_mesh_and_umask_modes(tmp_path, monkeypatch, capsys):
    from furprt.model.spec import load_scene
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cache"))
    obj, exr = _own_inputs(tmp_path)
    monkeypatch.chdir(tmp_path)                      # relative paths are relative to the working folder
    out = tmp_path / "study"
    old = os.umask(0o002)
    try:
        rc = main(["study", "plane-121", "--mesh", "grid.obj", "--envmap", "env.exr", "--subsets", "1,16",
                   "--poly-orders", "1", "--sh-bands", "2", "--samples", "8", "--gt-spp", "4", "--resolution", "8x8",
                   "--no-speed", "--no-budget", "-o", str(out), "--quiet", "--json"])
    finally:
        os.umask(old)
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["rows"] == 1 and s["ok"] == 1
    ov = json.loads((out / "study.json").read_text())["overrides"]
    assert ov == {"mesh.kind": "file", "mesh.path": str(obj), "lighting.kind": "envmap", "lighting.path": str(exr)}
    row = json.loads((out / "results.json").read_text())
    row = row[0] if isinstance(row, list) else row["rows"][0]
    want = load_scene("plane-121", dict(ov, **{"fur.alpha": row["alpha"], "camera.resolution": [8, 8]})).hash()
    assert row["scene_hash"] == want != load_scene("plane-121", {"fur.alpha": row["alpha"],
                                                                 "camera.resolution": [8, 8]}).hash()
    # every output has the mode a plain open() gives under the umask (0o002 -> 0o664), folders 0o775
    files = [p for p in out.rglob("*") if p.is_file()]
    assert len(files) >= 5 and not [p for p in files if p.name.startswith(".")]
    assert {p.name: oct(stat.S_IMODE(p.stat().st_mode)) for p in files} == {p.name: "0o664" for p in files}
    assert {oct(stat.S_IMODE(p.stat().st_mode)) for p in [out, *out.rglob("*")] if p.is_dir()} == {"0o775"}


def test_io_writers_follow_umask(tmp_path):
    from furprt.imaging import save_png
    from furprt.io import atomic_write_json, atomic_write_npz, atomic_write_text, file_mode, write_exr
    a = np.zeros((4, 4, 3), np.float32)
    for mask, want in ((0o022, 0o644), (0o077, 0o600), (0o002, 0o664)):
        old = os.umask(mask)
        try:
            assert file_mode() == want
            d = tmp_path / oct(mask)
            ps = [atomic_write_text(d / "a.txt", "x"), atomic_write_json(d / "a.json", {}),
                  atomic_write_npz(d / "a.npz", x=a), write_exr(d / "a.exr", a)]
            save_png(d / "a.png", a)
            ps.append(d / "a.png")
        finally:
            os.umask(old)
        assert {p.name: stat.S_IMODE(p.stat().st_mode) for p in ps} == {p.name: want for p in ps}, oct(mask)


_VARIANT_USER = """
import mitsuba as mi
mi.set_variant("scalar_rgb")
import furprt
s = furprt.load_scene("plane-121", {"camera.resolution": [8, 8]})
s.hash(); furprt.scene_names()
assert mi.variant() == "scalar_rgb", mi.variant()
from furprt.errors import EnvironmentProblem
try:
    import furprt.jit                 # furprt refuses to compute on it, and leaves it as it is
except EnvironmentProblem as e:
    assert "scalar_rgb" in str(e) and "set_variant" in str(e)
else:
    raise AssertionError("furprt.jit accepted scalar_rgb")
assert mi.variant() == "scalar_rgb"
print("ok")
"""

_VARIANT_NONE = """
import sys
import furprt
assert "mitsuba" not in sys.modules and "drjit" not in sys.modules
s = furprt.load_scene("sphere", {"fur.alpha": 3})
s.hash(); s.data_keys()
import mitsuba as mi
assert mi.variant() is None, mi.variant()
furprt.set_variant("llvm_ad_rgb")                 # the explicit way
assert mi.variant() == "llvm_ad_rgb"
print("ok")
"""


@pytest.mark.parametrize("code", [_VARIANT_USER, _VARIANT_NONE], ids=["user-variant-kept", "none-set"])
def test_import_furprt_leaves_mitsuba_variant_alone(code, tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "FURPRT_VARIANT"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env,
                       timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


def test_set_variant_refuses_bad_names_and_late_changes():
    import furprt
    from furprt.errors import EnvironmentProblem, ParameterError
    with pytest.raises(ParameterError, match="'scalar_rgb': furprt runs on llvm_ad_rgb, cuda_ad_rgb"):
        furprt.set_variant("scalar_rgb")
    from furprt.jit import VARIANT
    furprt.set_variant(VARIANT)                    # the variant in use: accepted
    other = "cuda_ad_rgb" if VARIANT == "llvm_ad_rgb" else "llvm_ad_rgb"
    with pytest.raises(EnvironmentProblem, match="before the first computation"):
        furprt.set_variant(other)


def test_cache_info_and_clear_keep_data(tmp_path, monkeypatch, capsys):
    root = tmp_path / "cache"
    monkeypatch.setenv("FURPRT_CACHE", str(root))
    for k in ("groundtruth", "data"):
        (root / k).mkdir(parents=True)
        (root / k / "f").write_bytes(b"12345")
    assert main(["cache", "info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["root"] == str(root) and info["entries"]["groundtruth"] == {"bytes": 5, "items": 1}
    assert main(["cache", "clear", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["cleared"] == ["groundtruth"]
    assert not (root / "groundtruth").exists() and (root / "data" / "f").exists()
    assert main(["cache", "clear", "--all"]) == 0 and not (root / "data").exists()


def test_json_output_is_strict_json_with_non_finite_figures_as_null(capsys):
    """--json writes strict JSON: an infinite or undefined figure is null, numpy values are plain numbers.

    Negative control: the summary handed to ``emit`` does hold inf, nan and numpy scalars, so the
    plain ``json.dumps`` would have written the non-standard tokens ``Infinity`` and ``NaN`` (and
    numpy's as strings such as ``"nan"``)."""
    import argparse
    import numpy as np
    from furprt.cli.common import emit
    summary = {"speedup": float("inf"), "ratio": float("nan"), "ratio32": np.float32("nan"), "rmse": np.float32(0.25),
               "rows": [np.int64(3), (1.0, -float("inf"))], "image": np.zeros(2)}
    assert "Infinity" in json.dumps(summary, default=str) and "NaN" in json.dumps(summary, default=str)
    emit(argparse.Namespace(json=True), summary, "human")
    out = capsys.readouterr().out
    assert "Infinity" not in out and "NaN" not in out
    parsed = json.loads(out, parse_constant=lambda c: pytest.fail(f"non-standard JSON token {c}"))
    assert parsed == {"speedup": None, "ratio": None, "ratio32": None, "rmse": 0.25, "rows": [3, [1.0, None]], "image": [0.0, 0.0]}
    emit(argparse.Namespace(json=False), summary, "human")
    assert capsys.readouterr().out == "human\n"
