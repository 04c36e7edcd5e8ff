"""furprt as a package: the wheel's contents, a wheel install's layout working from another folder,
the architecture contracts (import-linter) on that layout, and the public API's docstrings."""
import doctest
import inspect
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from conftest import ROOT

_SOURCES = {"furprt": "furprt", "groundtruth": "furprt/groundtruth", "reports": "furprt/reports",
            "scenes": "furprt/scenes"}


def _source_files():
    """Every file the wheel must carry, as {wheel path: source path}."""
    out = {}
    for src, dst in _SOURCES.items():
        for p in sorted((ROOT / src).rglob("*")):
            if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc":
                rel = p.relative_to(ROOT / src).as_posix()
                if src == "furprt" and rel.split("/")[0] in ("groundtruth", "reports", "scenes"):
                    continue
                out[f"{dst}/{rel}"] = p
    return out


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    """A wheel built from a copy of the source (the tree itself is never written to)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in list(_SOURCES) + ["pyproject.toml", "README.md"]:
        p = ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(p, src / name)
    r = subprocess.run([sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(tmp / "dist"),
                        str(src)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    (whl,) = (tmp / "dist").glob("furprt-*.whl")
    return whl


def _unpack(whl, folder: Path) -> Path:
    with zipfile.ZipFile(whl) as z:
        z.extractall(folder)
    return folder


def test_wheel_carries_every_module_and_the_package_data(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        entry_points = z.read(next(n for n in names if n.endswith(".dist-info/entry_points.txt"))).decode()
    want = _source_files()
    assert sorted(set(want) - names) == []
    for p in ("furprt/reports/thresholds.toml", "furprt/reports/assets/report.css", "furprt/reports/assets/report.js",
              "furprt/scenes/sphere.toml", "furprt/scenes/plane-121.toml", "furprt/scenes/bunny-1000.toml",
              "furprt/groundtruth/bsdf.py", "furprt/reports/ci.py", "furprt/cli/__init__.py",
              "furprt/reports/thresholds.baseline.json"):
        assert p in names, p
    import tomllib
    from conftest import ROOT
    for c in tomllib.loads((ROOT / "reports" / "thresholds.toml").read_text())["check"]:   # the baseline images
        assert f"furprt/reports/thresholds.baseline/{c['name']}.npz" in names, c["name"]
    assert not [n for n in names if n.startswith(("tests/", "groundtruth/", "reports/", "scenes/", "studies/"))]
    assert re.search(r"^furprt\s*=\s*furprt\.cli:main$", entry_points, re.M)


def _run_unpacked(site: Path, cwd: Path, *args, code=None):
    env = dict(os.environ, PYTHONPATH=str(site))
    cmd = [sys.executable, "-c", code] if code else [sys.executable, "-m", "furprt", *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, env=env, timeout=120)


_WHEEL_LAYOUT = """
import furprt, furprt.groundtruth, furprt.reports, sys
from importlib.resources import files
from pathlib import Path
site = Path(sys.argv[1])
for m in (furprt, furprt.groundtruth, furprt.reports):
    assert Path(m.__file__).is_relative_to(site), m.__file__
names = furprt.scene_names()
assert names == ["bunny-1000", "plane-121", "sphere"], names
for n in names:
    furprt.load_scene(n)
assert "[[check]]" in (files("furprt.reports") / "thresholds.toml").read_text()
assert (files("furprt.reports") / "assets" / "report.css").read_bytes()
print("ok")
"""


def test_unpacked_wheel_works_from_another_folder_and_misses_package_data_clearly(wheel, tmp_path):
    site = _unpack(wheel, tmp_path / "site")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    r = _run_unpacked(site, elsewhere, "-", code=_WHEEL_LAYOUT.replace("sys.argv[1]", repr(str(site))))
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
    r = _run_unpacked(site, elsewhere, "scenes")
    assert r.returncode == 0 and "sphere" in r.stdout, r.stderr
    # a wheel without its scenes: one clear error, exit 2
    for p in (site / "furprt" / "scenes").glob("*.toml"):
        p.unlink()
    r = _run_unpacked(site, elsewhere, "scenes")
    assert r.returncode == 2 and "furprt.scenes" in r.stderr and "reinstall" in r.stderr and "Traceback" not in r.stderr
    r = _run_unpacked(site, elsewhere, "gt", "sphere")
    assert r.returncode == 2 and "incomplete" in r.stderr


def _lint(site: Path):
    shutil.copy2(ROOT / ".importlinter", site / ".importlinter")
    # import-linter's own entry point, run by this interpreter (not a script whose #! may point elsewhere)
    cmd = [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command as c; "
                                 "sys.argv[0] = 'lint-imports'; sys.exit(c())"]
    return subprocess.run(cmd + ["--no-cache", "--no-logo"], capture_output=True, text=True, cwd=site,
                          env=dict(os.environ, PYTHONPATH=str(site)), timeout=120)


def test_import_contracts_hold_on_the_wheel_layout_and_catch_violations(wheel, tmp_path):
    site = _unpack(wheel, tmp_path / "site")
    r = _lint(site)
    n_contracts = len(re.findall(r"^\[importlinter:contract:", (ROOT / ".importlinter").read_text(), re.M))
    assert n_contracts >= 4 and r.returncode == 0 and f"{n_contracts} kept, 0 broken" in r.stdout, r.stdout + r.stderr
    n_py = len(list(site.rglob("*.py")))
    analyzed = int(re.search(r"Analyzed (\d+) files", r.stdout).group(1))
    assert analyzed == n_py                                   # groundtruth and reports were seen too
    violations = {
        "furprt/method/compress.py": ("from furprt.groundtruth import bsdf", "method and the ground truth"),
        "furprt/groundtruth/integrator.py": ("import furprt.method.relight", "method and the ground truth"),
        "furprt/model/camera.py": ("import furprt.reports.metrics", "shared model imports neither"),
        "furprt/io.py": ("import furprt.cli", "Nothing imports the CLI"),
        "furprt/method/march/analysis.py": ("from furprt.method.march import cells", "marcher's modules"),
        # the circle issue 18 removed: the engine importing the sweep back (hidden in a function or not)
        "furprt/reports/evaluate.py": ("def _f():\n    from furprt.reports import study", "report modules form layers"),
        "furprt/reports/metrics.py": ("from furprt.reports.columns import metric_fields", "report modules form layers"),
        # a circle between two siblings no layers contract names (lighting imports sh)
        "furprt/model/sh.py": ("import furprt.model.lighting", "No import circle anywhere"),
    }
    for i, (mod, (line, contract)) in enumerate(violations.items()):
        bad = shutil.copytree(site, tmp_path / f"bad{i}")
        p = bad / mod
        p.write_text(p.read_text() + f"\n{line}  # a violation\n")
        r = _lint(bad)
        assert r.returncode == 1 and "broken" in r.stdout, (mod, r.stdout + r.stderr)
        assert contract in r.stdout.split("Broken contracts")[1], (mod, r.stdout)   # (chains may break others)


# ---------------------------------------------------------------------------- the public API's docstrings

def _public_api():
    import furprt
    import furprt.data
    import furprt.model.spec
    out = [(f"furprt.{n}", "furprt", n) for n in furprt.__all__ if not n.startswith("__")]
    out += [(f"furprt.data.{n}", "furprt.data", n) for n in furprt.data.__all__
            if inspect.isfunction(getattr(furprt.data, n))]
    out += [(f"furprt.model.spec.{n}", "furprt.model.spec", n) for n in ("load_scene", "scene_names")]
    out += [(f"furprt.reports.ci.{n}", "furprt.reports.ci", n) for n in
            ("write_failure_images", "write_junit", "append_step_summary", "z_map", "safe_name")]
    return out


def _section(doc: str, name: str) -> bool:
    return re.search(rf"^\s*{name}\n\s*-{{{len(name)}}}\s*$", doc, re.M) is not None


def _run_doctests(obj, name, globs=None):
    finder = doctest.DocTestFinder(recurse=inspect.isclass(obj))
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = [t for t in finder.find(obj, name, globs=globs or {}) if t.examples]
    for t in tests:
        runner.run(t)
    return runner.summarize(verbose=False), sum(len(t.examples) for t in tests)


@pytest.mark.parametrize("qual,module,name", [pytest.param(*a, id=a[0]) for a in _public_api()])
def test_public_api_docstrings_have_sections_and_passing_examples(qual, module, name, tmp_path, monkeypatch):
    import importlib
    monkeypatch.chdir(tmp_path)                               # examples never write into the source tree
    obj = getattr(importlib.import_module(module), name)      # fails for an API not written yet
    doc = inspect.getdoc(obj) or ""
    if inspect.isclass(obj):
        need = ["Parameters", "Examples"]
    else:
        params = [p for p in inspect.signature(obj).parameters if p not in ("self", "cls")]
        need = (["Parameters"] if params else []) + ["Returns", "Examples"]
    missing = [s for s in need if not _section(doc, s)]
    assert not missing, f"{qual}: docstring lacks {', '.join(missing)}"
    if inspect.isclass(obj) and hasattr(obj, "dataframe"):
        mdoc = inspect.getdoc(obj.dataframe) or ""
        assert _section(mdoc, "Returns") and _section(mdoc, "Examples"), f"{qual}.dataframe: Returns, Examples"
    (failed, attempted), n = _run_doctests(obj, qual, globs=vars(importlib.import_module(module)).copy())
    assert n > 0, f"{qual}: no runnable example"
    assert failed == 0, f"{qual}: {failed} of {attempted} examples failed (run with -s for the report)"


@pytest.mark.parametrize("module", ["furprt", "furprt.data", "furprt.model.spec", "furprt.reports.ci",
                                    "furprt.cli.common"])
def test_module_doctests(module, tmp_path, monkeypatch):
    import importlib
    monkeypatch.chdir(tmp_path)
    m = importlib.import_module(module)
    res = doctest.testmod(m, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, report=True)
    assert res.attempted > 0 and res.failed == 0, res
