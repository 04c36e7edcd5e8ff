"""Alpha is an argument, never read from a shared geometry; stale inputs are refused.

* An alpha sweep: the alpha = 40 row of a ``0,40`` study equals the same configuration run
  alone (the camera views are shared between alphas; their compositing weights must be the
  row's own alpha, not the first alpha's).
"""
import math

import numpy as np
import pytest



def _study(out, alphas):
    from furprt.reports.run import run_study
    from furprt.reports.study import Study
    st = Study(["sphere"], out=out, subsets="1,4,16", poly_orders=[1], sh_bands=[2], samples=[8], taus=["planar"],
               alphas=alphas, gt_spp=4, resolution=[16, 16], modes=["direct"], progress=False, frames=1,
               metrics=["rmse"])
    run_study(st, speed=False, budget=False, fig3=False, progress=False)
    return st, {r["alpha"]: r for r in st.rows()}


def test_alpha_sweep_row_equals_the_same_configuration_run_alone(tmp_path):
    from furprt.reports import layout
    _, sweep = _study(tmp_path / "sweep", "0,40")
    _, alone = _study(tmp_path / "alone", [40])
    assert set(sweep) == {0.0, 40.0} and set(alone) == {40.0}
    a, b = sweep[40.0], alone[40.0]
    assert a["status"] == b["status"] == "ok" and a["key"] == b["key"]
    # every measurement against the ground truth (the 'direct_*' fields: values, floors, pixel counts)
    fields = sorted(k for k in a if k.startswith("direct_") and isinstance(a[k], (int, float)))
    assert len(fields) >= 4, fields
    for k in fields:
        assert a[k] == pytest.approx(b[k], rel=1e-6, abs=1e-12, nan_ok=True), k
    ia = layout.load_image(layout.config_image(tmp_path / "sweep", a["key"]))
    ib = layout.load_image(layout.config_image(tmp_path / "alone", b["key"]))
    np.testing.assert_allclose(ia.mean, ib.mean, rtol=1e-6, atol=1e-9)
    # negative control: alpha changes the image (so equal rows are not equal by accident)
    assert not math.isclose(sweep[0.0]["direct_rmse"], a["direct_rmse"], rel_tol=1e-3)


# ----------------------------------------------------------------- transfers checked against their scene
_RENDER = ["--set", "camera.resolution=[16,16]", "--quiet", "--json"]


@pytest.fixture(scope="module")
def transfer(tmp_path_factory):
    """A sphere transfer at the scene's alpha (25), with its own settings (not the scene's [prt])."""
    from furprt.cli import main
    p = tmp_path_factory.mktemp("tr") / "t.npz"
    assert main(["precompute", "sphere", "--samples", "8", "--sh-bands", "2", "--tau", "planar", "-o", str(p),
                 "--quiet"]) == 0
    return p


def _render(capsys, tmp_path, transfer, *extra):
    import json
    from furprt.cli import main
    capsys.readouterr()
    rc = main(["render", "sphere", "--transfer", str(transfer), "-o", str(tmp_path / "r.exr"), *_RENDER, *extra])
    cap = capsys.readouterr()
    return rc, json.loads(cap.out), cap.err


def test_precompute_records_the_scene_keys_and_alpha_it_was_made_from():
    from furprt.method.precompute import precompute, stale_keys
    from furprt.model.spec import load_scene
    s = load_scene("plane-121", {"prt.subset": "all"})
    td = precompute(s, samples=4, bands=1, tau="planar", poly_order=-1, alpha=5.0)
    dep = td.meta["depends"]
    assert dep["fur.alpha"] == 5.0 == td.meta["alpha"] and dep["mesh.kind"] == s.mesh.kind
    assert dep["fur.layers"] == s.fur.layers and not any(k.startswith(("prt.", "camera.")) for k in dep)
    assert td.meta["scene_hash"] == s.with_overrides({"fur.alpha": 5.0}).hash(("mesh", "fur"))
    assert stale_keys(td.meta, s) == {"fur.alpha": [5.0, s.fur.alpha]}
    assert stale_keys(td.meta, s.with_overrides({"fur.alpha": 5.0, "lighting.scale": 3.0})) == {}
    assert stale_keys({k: v for k, v in td.meta.items() if k != "depends"}, s) is None


def test_render_refuses_a_stale_transfer_naming_each_key_and_both_values(transfer, tmp_path, capsys):
    rc, out, err = _render(capsys, tmp_path, transfer, "--set", "fur.alpha=5")
    assert rc == 2 and out["kind"] == "stale"
    assert "fur.alpha = 25.0 in the transfer, 5.0 in the scene" in out["error"] and "--allow-stale" in out["hint"]
    assert not (tmp_path / "r.exr").exists()                         # nothing written
    rc, out, _ = _render(capsys, tmp_path, transfer, "--set", "fur.alpha=5", "--set", "fur.length=0.1")
    assert rc == 2 and "fur.alpha = 25.0" in out["error"] and "fur.length = 0.12 in the transfer, 0.1 in the scene" \
        in out["error"]


def test_render_allow_stale_warns_and_says_so_in_its_json(transfer, tmp_path, capsys):
    rc, out, err = _render(capsys, tmp_path, transfer, "--set", "fur.alpha=5", "--allow-stale")
    assert rc == 0 and (tmp_path / "r.exr").is_file()
    assert out["stale"] == {"fur.alpha": [25.0, 5.0]} and out["transfer_check"] == "stale"
    assert "warning" in err and "fur.alpha = 25.0 in the transfer, 5.0 in the scene" in err
    assert out["alpha"] == 5.0 and out["transfer_settings"]["alpha"] == 25.0      # composited at the scene's alpha


def test_render_accepts_a_current_transfer_and_reports_its_own_settings(transfer, tmp_path, capsys):
    # camera, lighting and the scene's [prt] defaults (256 samples, 6 bands, traced) are not what a transfer
    # depends on: the transfer's own settings are reported, never compared
    rc, out, err = _render(capsys, tmp_path, transfer, "--set", "lighting.scale=0.1")
    assert rc == 0 and out["stale"] == {} and out["transfer_check"] == "current" and "warning" not in err
    ts = out["transfer_settings"]
    assert (ts["samples"], ts["sh_bands"], ts["tau"], ts["alpha"], ts["subset"]) == (8, 2, "planar", 25.0,
                                                                                     [1, 4, 7, 10, 13, 16])


def test_render_refuses_a_transfer_that_records_no_scene_keys_unless_allowed(transfer, tmp_path, capsys):
    from furprt.method.precompute import load_transfer
    td = load_transfer(transfer)
    del td.meta["depends"]                       # a file written before transfers recorded their scene keys
    old = td.save(tmp_path / "old.npz")
    rc, out, _ = _render(capsys, tmp_path, old)
    assert rc == 2 and out["kind"] == "stale" and "records no scene keys" in out["error"]
    rc, out, err = _render(capsys, tmp_path, old, "--allow-stale")
    assert rc == 0 and out["transfer_check"] == "unchecked" and "used unchecked" in err


# ----------------------------------------------------------------- CI baseline checked against its check
_CHECK = """
[[check]]
name = "tiny"
scene = "sphere"
set = {{ "camera.resolution" = [8, 8] }}
gt_spp = 4
config = {{ subset = "1,4,16", poly_order = 1, sh_bands = 1, samples = {samples}, tau = "planar" }}
metrics = ["direct_rmse"]
"""


def test_check_refuses_a_baseline_entry_of_another_definition(tmp_path, capsys):
    import json
    from furprt.cli import main
    from furprt.errors import StaleInputError
    from furprt.reports import check as C
    th = tmp_path / "t.toml"
    th.write_text(_CHECK.format(samples=4))
    bl = tmp_path / "t.baseline.json"
    (c,) = C.load_thresholds(th)
    prov = dict(C.check_definition(c), seed_offset=0)
    bl.write_text(json.dumps({"format": 1, "checks": {"tiny": {"values": {}, "provenance": prov}}}))
    assert C.stale_entries([c], C.load_baseline(bl)) == {}                  # negative control: current
    th.write_text(_CHECK.format(samples=8))                                 # the check changed since
    with pytest.raises(StaleInputError, match=r"check 'tiny' \(config.samples = 4 in the baseline, 8 now"):
        C.run_checks(th, baseline=bl)
    capsys.readouterr()
    assert main(["check", "--thresholds", str(th), "--baseline", str(bl), "--json"]) == 2
    out = json.loads(capsys.readouterr().out)
    assert out["kind"] == "stale" and "'tiny'" in out["error"] and "config.samples" in out["error"]
    # a legacy entry without 'groups' is compared on the keys it has; a recorded groups that differs is refused
    th.write_text(_CHECK.format(samples=4))
    prov2 = dict(prov, groups=2)
    bl.write_text(json.dumps({"format": 1, "checks": {"tiny": {"values": {}, "provenance": prov2}}}))
    assert C.stale_entries([c], C.load_baseline(bl)) == {"tiny": {"groups": [2, 4]}}
    # the way out: --update-baseline measures the entry again (and records groups)
    assert main(["check", "--thresholds", str(th), "--baseline", str(bl), "--update-baseline", "--baseline-seeds", "1",
                 "--quiet", "--json"]) == 0
    capsys.readouterr()
    new = C.load_baseline(bl)["tiny"]["provenance"]
    assert new["groups"] == 4 and C.stale_entries([c], C.load_baseline(bl)) == {}
