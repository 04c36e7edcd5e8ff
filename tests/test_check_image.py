"""Every shipped check compares the method's image with its baseline image: errors of either sign,
zero-mean patterns, a rotated light and another alpha fail; new seeds pass; the detection limit is
at most 1 %. A light turned about +y is no change at all of a horizontal plane with planar tau
(zonal transfer): that is measured instead of asserted caught, and the plane's 5-degree control is a
tilt about +x (``lighting.tilt``) instead. The shipped checks and their shipped baseline
(reports/thresholds.baseline*) are used as they are; one render per check, seed and method override
(``run_checks(memo=...)``)."""
import json

import numpy as np
import pytest

from furprt.errors import ParameterError, StaleInputError
from furprt.reports import check as C
from furprt.reports.metrics import Image

SHIPPED = [c["name"] for c in C.load_thresholds(C.default_thresholds())]
NEW_SEEDS = (101, 102, 103, 104, 105)            # not among the baseline's offsets (0..9)


@pytest.fixture(scope="module")
def memo():
    return {}


def _run(name, memo, **kw):
    (r,) = C.run_checks(only=[name], memo=memo, **kw)
    if r["status"] == "skipped":                      # its scene's data file is absent (a plain clone, offline)
        pytest.skip(f"check {name!r} skipped: {r['reason']}")
    return r


def _image_ok(r):
    return {x["metric"]: x["ok"] for x in r["rows"] if x["kind"] == "image"}


def _scale(f):
    def p(im):
        return Image(im.mean * f, None if im.var is None else im.var * f * f,
                     None if im.var_lum is None else im.var_lum * f * f, im.coverage, im.dof)
    return p


def _checkerboard(a):
    def p(im):
        H, W = im.mean.shape[:2]
        s = np.where(np.add.outer(np.arange(H), np.arange(W)) % 2 == 0, 1 + a, 1 - a)
        return Image(im.mean * s[..., None], None if im.var is None else im.var * s[..., None] ** 2,
                     None if im.var_lum is None else im.var_lum * s ** 2, im.coverage, im.dof)
    return p


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_check_passes_and_its_detection_limit_is_at_most_1_percent(name, memo):
    r = _run(name, memo)
    assert r["status"] == "ok", r["rows"]
    cmp = r["baseline_image"]
    # the run at offset 0 is replicate 0's draw: it is left out of the reference
    assert cmp["reference"] == cmp["replicates"] - 1 >= 4
    assert 0 < cmp["detection_limit"] <= C.DETECTION_LIMIT_MAX, cmp
    assert cmp["ratio_ci"][0] < cmp["ratio"] < cmp["ratio_ci"][1]
    assert cmp["core_ratio_ci"][0] < cmp["core_ratio"] < cmp["core_ratio_ci"][1]
    assert 0 < cmp["core_detection_limit"] and 0 < cmp["core_pixels"] < cmp["pixels"]
    assert any(x["metric"] == "direct_bias" and x["kind"] == "info" for x in r["rows"])


@pytest.mark.parametrize("name", SHIPPED)
@pytest.mark.parametrize("label, perturb", [("x0.98", _scale(0.98)), ("x1.02", _scale(1.02)),
                                            ("checkerboard", _checkerboard(0.03))])
def test_shipped_check_catches_an_injected_image_error(name, label, perturb, memo):
    r = _run(name, memo, perturb=perturb)
    assert r["status"] == "failed", (label, r["rows"])
    ok = _image_ok(r)
    if label == "checkerboard":                       # zero mean: the ratio may pass, the per-pixel z may not
        assert not (ok["image_mean_z2"] and ok["image_z_pass"]), r["baseline_image"]
    else:                                             # either sign is caught by the ratio to the baseline
        assert not ok["image_change"], r["baseline_image"]
        assert np.sign(r["baseline_image"]["ratio"] - 1) == np.sign(float(label[1:]) - 1)


def _rotation_changes_the_light(name):
    (c,) = [c for c in C.load_thresholds(C.default_thresholds()) if c["name"] == name]
    from furprt.model.spec import load_scene
    return load_scene(c["scene"], dict(c.get("set", {}))).lighting.kind != "constant"


def _zonal_plane(name):
    """The check renders a horizontal plane with planar tau: its transfer depends on a direction's elevation
    only (zonal about +y, the normal), and ``lighting.rotation`` turns the light about +y, so a turned light
    gives the same image (up to the transfer's sampling noise): there is no change to catch."""
    (c,) = [c for c in C.load_thresholds(C.default_thresholds()) if c["name"] == name]
    from furprt.model.spec import load_scene
    return load_scene(c["scene"], dict(c.get("set", {}))).mesh.kind == "plane" and \
        C.check_definition(c)["config"]["tau"] == "planar"


def _method_cases():
    for name in SHIPPED:
        for what in ("rotation", "alpha"):
            yield pytest.param(name, what, id=f"{what}-{name}")


@pytest.mark.parametrize("name, what", list(_method_cases()))
def test_shipped_check_catches_a_method_error(name, what, memo):
    """The method's light turned 5 degrees (about +y; on a zonal plane, where that changes nothing, tilted
    5 degrees about +x: measured on plane-paper-config -3.0 % for +5 and +2.8 % for -5 against a 0.78 %
    detection limit), or alpha x1.05, fails the check."""
    if what == "rotation" and not _rotation_changes_the_light(name):
        pytest.skip("a constant light is the same light rotated: nothing to catch")
    (c,) = [c for c in C.load_thresholds(C.default_thresholds()) if c["name"] == name]
    alpha = C.check_definition(c)["config"]["alpha"]
    turn = {"lighting.tilt": 5.0} if _zonal_plane(name) else {"lighting.rotation": 5.0}
    ov = turn if what == "rotation" else {"fur.alpha": 1.05 * alpha}
    r = _run(name, memo, method_overrides=ov)
    cmp = r["baseline_image"]
    print(f"[check] {name}, method {ov}: ratio to the baseline image {100 * (cmp['ratio'] - 1):+.2f} %, "
          f"detection limit {100 * cmp['detection_limit']:.2f} %")
    assert r["status"] == "failed" and not all(_image_ok(r).values()), (what, r["baseline_image"])
    assert r["meta"]["perturbed"]


@pytest.mark.parametrize("name", [n for n in SHIPPED if _zonal_plane(n) and _rotation_changes_the_light(n)])
def test_a_turned_light_leaves_a_zonal_plane_unchanged(name, memo):
    """Why no check of a horizontal plane with planar tau can catch a light turned about +y: the image does
    not change. Paired with the unturned run (same seeds, so only the light differs), the plane check turned
    5 degrees moved by -0.09 % (measured), an eighth of its 0.78 % detection limit and half the seed spread
    of the image mean (0.18 %): the transfer's sampling noise, not zonal, is all that moves. Its rotation
    control is therefore a tilt about +x (test_shipped_check_catches_a_method_error)."""
    base = _run(name, memo)
    (c,) = [c for c in C.load_thresholds(C.default_thresholds()) if c["name"] == name]
    turned = _run(name, memo, method_overrides={"lighting.rotation": 5.0})
    paired = turned["baseline_image"]["ratio"] / base["baseline_image"]["ratio"] - 1
    assert abs(paired) < 0.25 * base["baseline_image"]["detection_limit"], paired
    assert abs(paired) < base["baseline_image"]["seed_sd_ratio"], paired
    assert turned["status"] == "ok", turned["baseline_image"]
    # the same run sees alpha x1.05 (an error the plane does show): the pairing is not blind
    alpha = C.check_definition(c)["config"]["alpha"]
    thick = _run(name, memo, method_overrides={"fur.alpha": 1.05 * alpha})
    assert abs(thick["baseline_image"]["ratio"] / base["baseline_image"]["ratio"] - 1) > 5 * abs(paired)


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_check_passes_five_new_seeds(name, memo):
    for s in NEW_SEEDS:
        r = _run(name, memo, seed=s, gt_seed=0)       # new method noise against the shipped baseline image
        assert r["status"] == "ok", (s, [x for x in r["rows"] if not x["ok"]])
        assert r["baseline_image"]["reference"] == r["baseline_image"]["replicates"]


# ----------------------------------------------------------------- the comparison itself (synthetic, fast)

def _reps(K=6, shape=(12, 12), rel=0.01, shared=0.0, seed=0):
    rng = np.random.default_rng(seed)
    truth = 0.2 + 0.6 * rng.random(shape)
    means = [truth * (1 + shared * rng.normal()) * (1 + rel * rng.normal(size=shape)) for _ in range(K)]
    return {"mean": np.stack([m[..., None] * np.ones(3) for m in means]),
            "var_lum": np.stack([(rel * truth) ** 2 for _ in range(K)]), "mask": np.ones(shape, bool),
            "seed_offsets": np.arange(K)}, truth


def test_the_run_of_a_baseline_seed_is_left_out_of_its_reference():
    reps, _ = _reps()
    same = C.compare_to_baseline(Image(reps["mean"][2]), reps, seed_offset=2)
    assert same["reference"] == 5 and all(same["ok"].values())
    # without leaving it out the run would be compared partly with itself: z shrinks
    new = C.compare_to_baseline(Image(reps["mean"][2]), dict(reps, seed_offsets=np.arange(10, 16)), seed_offset=2)
    assert new["reference"] == 6 and new["mean_z2"] < same["mean_z2"]


def test_the_ratio_uses_the_seed_spread_of_the_image_mean():
    """A shared (all-pixel) error per seed is invisible per pixel; the ratio's SE holds it."""
    flat, _ = _reps(shared=0.0)
    corr, _ = _reps(shared=0.01)
    a = C.compare_to_baseline(Image(flat["mean"][0]), flat, 0)
    b = C.compare_to_baseline(Image(corr["mean"][0]), corr, 0)
    assert b["seed_sd_ratio"] > 5 * a["seed_sd_ratio"] and b["detection_limit"] > 5 * a["detection_limit"]
    t = a["t_3sigma"]
    assert a["detection_limit"] == pytest.approx(t * a["seed_sd_ratio"] * np.sqrt(1 + 1 / 5))
    assert C.compare_to_baseline(Image(flat["mean"][0] * 0.98), flat, 0)["ok"]["ratio"] is False
    assert C.compare_to_baseline(Image(flat["mean"][0] * 1.02), flat, 0)["ok"]["ratio"] is False
    with pytest.raises(ParameterError, match="at least 3"):
        C.compare_to_baseline(Image(flat["mean"][0]), {k: v[:2] if k != "mask" else v for k, v in flat.items()}, 0)


def _result(name, im, offset, perturbed=False):
    meta = {"seed_offset": offset, "check": name}
    if perturbed:
        meta["perturbed"] = True
    return {"check": name, "status": "ok", "measured": {}, "meta": meta, "rows": [],
            "images": {"test": im, "test_var": None, "test_var_lum": np.full(im.shape[:2], 1e-4),
                       "test_mask": np.ones(im.shape[:2], bool)}}


def test_baseline_images_are_written_checked_and_part_of_the_staleness_record(tmp_path):
    reps, _ = _reps(K=4)
    res = [_result("c", reps["mean"][k], k) for k in range(4)]
    bl = tmp_path / "t.baseline.json"
    C.write_baseline(bl, res[:1], replicas=[[r] for r in res[1:]])
    entry = json.loads(bl.read_text())["checks"]["c"]
    f = tmp_path / "t.baseline" / "c.npz"
    assert f.is_file() and entry["image"]["file"] == "t.baseline/c.npz" and entry["image"]["seed_offsets"] == [0, 1, 2, 3]
    d = C.load_baseline_images(bl, "c", entry)
    assert np.allclose(d["mean"], reps["mean"], atol=1e-6) and d["mean"].dtype == np.float32
    chk = {"name": "c", "scene": "sphere", "config": {}}
    # another file under the same name (a re-run elsewhere) no longer matches the entry's digest
    other = tmp_path / "o.baseline.json"
    C.write_baseline(other, [_result("c", reps["mean"][0] * 1.01, 0)], replicas=[[r] for r in res[1:]])
    (tmp_path / "o.baseline" / "c.npz").replace(f)
    with pytest.raises(StaleInputError, match="baseline image of check 'c'"):
        C.load_baseline_images(bl, "c", entry)
    prov_free = {"c": entry}
    assert "image" in C.stale_entries([chk], prov_free, bl)["c"]
    f.unlink()
    assert C.stale_entries([chk], prov_free, bl)["c"]["image"] == [entry["image"]["sha256"], None]
    # an injected error never becomes a baseline
    with pytest.raises(ParameterError, match="injected error"):
        C.write_baseline(bl, [_result("c", reps["mean"][0], 0, perturbed=True)])
