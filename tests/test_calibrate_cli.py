"""``furprt calibrate``'s options of the library's fit (issue 21 item 2): --schedule, --solve-albedos, --betas,
--pixel-samples, --start, --view, and ``furprt data bandlimited`` (the well-posed recovery's light), each handed
to the library as given (the CLI's fit is the library's, bit for bit), recorded in calibration.json, and bad
input refused with exit 2 naming the value, before anything is written."""
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
ALBEDO = [0.45, 0.30, 0.18]                                   # plane-121's root fur albedo
START = {"fur.alpha": 10.0, "materials.fur_albedo": [0.7 * x for x in ALBEDO]}
ABOVE = {"camera.origin": [0.0, 2.2, 0.3]}                    # the well-posed recovery's second camera


def _close(a: dict, b: dict) -> bool:
    """Same keys, each value (a number or an RGB list) within 1e-6."""
    return a.keys() == b.keys() and all(np.allclose(a[k], b[k], rtol=0, atol=1e-6) for k in a)


def _study():
    sys.path.insert(0, str(ROOT / "studies"))
    import calibration
    return calibration


@pytest.fixture(scope="module")
def light(tmp_path_factory):
    """The band-limited light, written by the CLI."""
    from furprt.cli import main
    path = tmp_path_factory.mktemp("light") / "bl.exr"
    assert main(["data", "bandlimited", "-o", str(path)]) == 0
    return path


def _argv(light, out, *extra, betas="0.5,0.5", view=True):
    """The well-posed recovery's command at 10x10, 16 spp, 2 view groups of 2 sub-pixel samples (not the
    scene's 4: the flag must be read), 3 steps."""
    return (["calibrate", "plane-121", "--fit", "fur.alpha,materials.fur_albedo", "--set", "mesh.size=8.0",
             "--set", "mesh.resolution=41", "--envmap", str(light), "--set", "fur.alpha=40", "--resolution", "10x10",
             "--start", "fur.alpha=10", "--start", f"materials.fur_albedo={START['materials.fur_albedo']}",
             "--spp", "16", "--groups", "2", "--pixel-samples", "2", "--samples", "4", "--sh-bands", "3",
             "--transfer-at", "points", "--subset", "all", "--tau", "planar", "--solve-albedos",
             "--schedule", "cosine", "--betas", betas, "--steps", "3", "--lr", "0.2", "--quiet", "-o", str(out)]
            + (["--view", "camera.origin=[0.0,2.2,0.3]"] if view else []) + list(extra))


def _cli(argv) -> dict:
    from furprt.cli import main
    assert main(argv) == 0
    return json.loads((Path(argv[argv.index("-o") + 1]) / "calibration.json").read_text())


@pytest.fixture(scope="module")
def cli_fit(light, tmp_path_factory):
    return _cli(_argv(light, tmp_path_factory.mktemp("cal") / "o"))


def test_cli_fit_is_the_library_fit_bit_for_bit_and_other_flags_change_it(cli_fit, light, tmp_path):
    """The CLI's fit (the new flags, one --view) equals, bit for bit, (a) the direct library call with the same
    arguments and (b) the study's form of it (the start scene, the ground truths given as references).
    Controls: other betas, no --view, and the exponential rate each give other values. (Bit for bit at this
    size; at 32x32 with 16 sub-pixel samples the method's image itself varies from run to run at float32
    rounding, measured up to 1e-8 in a pixel mean, so only the fitted values came out the same there.)"""
    from furprt.groundtruth.render import render_groundtruth
    from furprt.model.spec import load_scene
    from furprt.reports.calibrate import calibrate
    truth = load_scene("plane-121", {"mesh.size": 8.0, "mesh.resolution": 41, "lighting.kind": "envmap",
                                     "lighting.path": str(light), "fur.alpha": 40.0})
    cfg = {"transfer_at": "points", "subset": "all", "tau": "planar", "sh_bands": 3, "samples": 4, "pixel_samples": 2}
    kw = dict(spp=16, groups=2, resolution=[10, 10], steps=3, lr=0.2, schedule="cosine", betas=(0.5, 0.5),
              solve_albedos=True, config=cfg, seed=0)
    fit = "fur.alpha,materials.fur_albedo"
    lib = calibrate(truth, fit, start=START, targets=[(truth.with_overrides(ABOVE), None)], **kw)
    assert cli_fit["values"] == lib.values and cli_fit["loss"] == lib.loss and cli_fit["loss_se"] == lib.loss_se
    refs = [render_groundtruth(s, "direct", 16, 0, resolution=[10, 10]) for s in (truth, truth.with_overrides(ABOVE))]
    refs = [(np.asarray(g.mean, np.float64), np.asarray(g.variance, np.float64)) for g in refs]
    st = truth.with_overrides(START)
    study = calibrate(st, fit, reference=refs[0], targets=[(st.with_overrides(ABOVE), refs[1])], **kw)
    assert study.values == lib.values and study.loss == lib.loss
    assert _close(cli_fit["trajectory"][0], START) and cli_fit["values"]["fur.alpha"] != 10.0
    for extra, kwargs in (({"betas": "0.9,0.999"}, {}), ({"view": False}, {}), ({}, {"args": ("--schedule",
                                                                                             "exponential")})):
        other = _cli(_argv(light, tmp_path / f"o{len(list(tmp_path.iterdir()))}", *kwargs.get("args", ()), **extra))
        assert other["values"]["fur.alpha"] != cli_fit["values"]["fur.alpha"], (extra, kwargs)


def test_calibration_json_records_the_new_settings(cli_fit):
    m = cli_fit["meta"]
    assert m["schedule"] == "cosine" and m["betas"] == [0.5, 0.5] and m["solve_albedos"] is True
    assert m["settings"]["pixel_samples"] == 2 and m["settings"]["transfer_at"] == "points"
    assert m["targets"] == 2 and m["views"] == ["camera.origin=[0.0,2.2,0.3]"]
    assert m["target_overrides"] == [{}, ABOVE]
    assert _close(m["start_given"], START) and _close(m["target_values"], {"fur.alpha": 40.0,
                                                                          "materials.fur_albedo": ALBEDO})
    assert _close(cli_fit["start"], START)


def test_defaults_are_the_library_defaults():
    from furprt.cli import build_parser
    from furprt.cli.calibrate import parse_betas
    a = build_parser().parse_args(["calibrate", "plane-121", "--fit", "fur.alpha"])
    assert (a.schedule, parse_betas(a.betas), a.solve_albedos, a.pixel_samples, a.view, a.start) == \
        ("exponential", (0.9, 0.999), False, None, [], [])


@pytest.mark.parametrize("argv, names", [
    (["--schedule", "linear"], "'linear'"),
    (["--betas", "0.5"], "--betas '0.5'"),
    (["--betas", "a,b"], "--betas 'a,b'"),
    (["--betas", "1.0,0.5"], "1 is outside [0, 1)"),
    (["--betas", "0.5,-0.1"], "-0.1 is outside [0, 1)"),
    (["--pixel-samples", "0"], "--pixel-samples 0: expected an integer 1..4096"),
    (["--pixel-samples", "5000"], "--pixel-samples 5000: expected an integer 1..4096"),
    (["--solve-albedos", "--fit", "fur.alpha"], "solve_albedos with fit = fur.alpha: no albedo is fitted"),
    (["--view", "camera.orign=[0.0,2.2,0.3]"], "'camera.orign' is not a scene key; valid keys in [camera]"),
    (["--view", "nope.x=1"], "'nope.x' is not a scene key; valid sections"),
    (["--view", ";"], "--view ';': empty"),
    (["--view", "camera.fov=30;camera.fov=40"], "camera.fov named twice"),
    (["--view", "camera.fov=-3"], "--view 'camera.fov=-3'"),
    (["--view", "fur.alpha=20"], "fur.alpha is fitted"),
    (["--view", "camera.fov=30", "--reference", "m.exr"], "--view 'camera.fov=30' with --reference m.exr"),
    (["--start", "fur.length=0.1"], "start 'fur.length': not a fitted parameter"),
    (["--start", "fur.alpha=-1"], "start {'fur.alpha': -1}: scene 'plane-121' (with overrides): key 'fur.alpha': "
                                   "expected a value >= 0, got -1.0"),
    (["--start", "fur.alpha"], "--start 'fur.alpha': expected KEY=VALUE"),
    (["--start", "fur.alpha=5", "--start", "fur.alpha=6"], "named twice"),
    (["--solve-albedos", "--fit", "materials.fur_albedo"], "at least one parameter that is not an albedo"),
])
def test_bad_input_exits_2_naming_the_value_and_writes_nothing(argv, names, tmp_path, monkeypatch, capsys):
    import furprt.groundtruth.render as R
    import furprt.reports.calibrate as C
    from furprt.cli import main
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(C, "_Method", None)                  # any work past the checks would fail
    monkeypatch.setattr(R, "render_groundtruth", None)
    if "--reference" in argv:
        from furprt.io import write_exr
        write_exr(tmp_path / "m.exr", np.ones((4, 4, 3), np.float32))
    fit = [] if "--fit" in argv else ["--fit", "fur.alpha,materials.fur_albedo"]
    rc = main(["calibrate", "plane-121", "--resolution", "4x4", "--json", "-o", str(tmp_path / "o")] + fit + argv)
    out = capsys.readouterr().out
    assert rc == 2, out
    err = json.loads(out.strip().splitlines()[-1])["error"]
    assert names in err, err
    assert not (tmp_path / "o").exists()


def test_data_bandlimited_writes_the_studies_light(light, tmp_path, capsys):
    """``furprt data bandlimited -o FILE`` writes the study's band-limited map byte for byte (one owner:
    lighting.write_quadratic_light), whose 3-band SH projection is quadratic_light_sh; given keys, or -o with
    another action, it exits 2 and writes nothing."""
    from furprt.cli import main
    from furprt.model.lighting import Lighting, quadratic_light_sh
    S = _study()
    assert Path(S.bandlimited_light(tmp_path / "st")).read_bytes() == light.read_bytes()
    from furprt.model.spec import load_scene
    sh = Lighting.from_scene(load_scene("plane-121", {"lighting.path": str(light)})).sh(3)
    assert np.abs(sh - quadratic_light_sh()).max() < 2e-3
    from furprt.model.lighting import write_bandlimited_envmap
    off = write_bandlimited_envmap(tmp_path / "off.exr", quadratic_light_sh() * [1.0, 1.0, 1.02])   # control: 2 % bluer
    sh_off = Lighting.from_scene(load_scene("plane-121", {"lighting.path": str(off)})).sh(3)
    assert np.abs(sh_off - quadratic_light_sh()).max() > 2e-3
    assert main(["data", "bandlimited", "--json", "-o", str(tmp_path / "q.exr")]) == 0
    assert json.loads(capsys.readouterr().out)["written"] == str(tmp_path / "q.exr")
    assert (tmp_path / "q.exr").read_bytes() == light.read_bytes()
    for argv, names in ((["data", "bandlimited", "stanford-bunny", "-o", str(tmp_path / "x.exr")], "stanford-bunny"),
                        (["data", "list", "-o", str(tmp_path / "x.exr")], "x.exr"),
                        (["data", "bandlimited", "-o", str(tmp_path / "x.png")], "x.png: expected a file name ending in .exr")):
        assert main(argv + ["--json"]) == 2
        assert names in json.loads(capsys.readouterr().out.strip().splitlines()[-1])["error"]
        assert not (tmp_path / "x.exr").exists() and not (tmp_path / "x.png").exists()
