"""Fur length and alpha without recompute (issue 21 item 3): the transfer fitted over a box of
(alpha, fur length) by ``furprt.method.paramfit``.

Small and fast: plane-121, planar tau, 2 SH bands, 64 directions, layers 1,6,11,16 with the layer
polynomial of order 2, the box alpha 15..35 x length 0.09..0.15 at 3 x 3 nodes, order 2.
The validation against the ground truth is ``studies/length_alpha.py`` (the README's block).

The off-node comparison of fit and recompute (same settings, same direction seeds) has two
parts: the **vertex mean** of each layer's coefficients (the transfer with the hair pattern's
per-vertex detail averaged out), relative RMS <= MEAN_TOL; and the **per vertex** transfer,
relative RMS <= VERTEX_TOL (the hair pattern the rays cross moves with the length, so a vertex's
transfer is not a smooth function of it). Measured at OFF: vertex mean 0.13 %, per vertex
1.2 %. Controls that must fail: the recompute at a length 10 % shorter and 10 % longer and at
alpha 10 % higher (vertex mean 0.72 %, 0.81 %, 0.70 %), the fit times a +-5 % checkerboard over
the vertices (zero-mean: vertex mean 0.15 %, per vertex 5.1 %), and the fit scaled by
1 + 1.2 MEAN_TOL. Smallest change seen: a uniform scaling by about 1 + MEAN_TOL - 0.13 %
(0.2 %) on top of the fit's own error; a per-vertex change of about 2.2 % RMS.
"""
import json

import numpy as np
import pytest

from conftest import needs_data
from furprt.cli import main
from furprt.errors import FurprtError, InputError, ParameterError

BOX = "alpha=15:35,length=0.09:0.15"
KW = {"subset": "1,6,11,16", "poly_order": 2, "bands": 2, "samples": 64, "tau": "planar"}
MEAN_TOL = 0.0035
VERTEX_TOL = 0.025
OFF = (20.0, 0.105)          # not a node (nodes: alpha 15, 25, 35; length 0.09, 0.12, 0.15)


def _scene(**ov):
    from furprt.model.spec import load_scene
    return load_scene("plane-121", {"camera.resolution": [16, 16], **ov})


def _direct(scene, alpha, length):
    from furprt.method.precompute import precompute
    return precompute(scene.with_overrides({"fur.length": length}), alpha=alpha, **KW).layers()


@pytest.fixture(scope="module")
def box():
    from furprt.method.paramfit import precompute_box
    return precompute_box(_scene(), BOX, order=2, nodes=3, **KW)


def _rel(x, y):
    return float(np.sqrt(np.mean((x - y) ** 2)) / np.sqrt(np.mean(y ** 2)))


def compare(fit, ref) -> dict:
    """Relative RMS of the vertex means and per vertex, and whether both are within tolerance."""
    m, v = _rel(fit.mean(1), ref.mean(1)), _rel(fit, ref)
    return {"mean": m, "vertex": v, "ok": m <= MEAN_TOL and v <= VERTEX_TOL}


def test_fit_at_a_node_equals_the_direct_transfer(box):
    """3 x 3 nodes, order 2: the fit interpolates; at a corner and at the centre it is the direct transfer
    to float32 precision (relative 1e-5)."""
    fb = box.meta["fit_box"]
    assert fb["condition"] < 10 and fb["relative_residual"] < 1e-6 and box.coeffs.shape == (9, 3, 121, 4)
    for a, ln in ((15.0, 0.09), (25.0, 0.12)):
        d = _direct(_scene(), a, ln)
        f = box.at(a, ln).layers()
        assert np.abs(f - d).max() <= 1e-5 * np.abs(d).max(), (a, ln)


def test_off_node_fit_agrees_with_recompute_and_the_controls_fail(box):
    a, ln = OFF
    s = _scene()
    fit = box.at(a, ln).layers()
    c = compare(fit, _direct(s, a, ln))
    assert c["ok"], c
    controls = {"length x0.9": compare(fit, _direct(s, a, 0.9 * ln)),
                "length x1.1": compare(fit, _direct(s, a, 1.1 * ln)),
                "alpha x1.1": compare(fit, _direct(s, 1.1 * a, ln))}
    ref = _direct(s, a, ln)
    sign = np.where(np.arange(fit.shape[1]) % 2 == 0, 1.05, 0.95)[None, :, None]
    controls["+-5 % checkerboard over vertices"] = compare(fit * sign, ref)
    controls["x(1 + 1.2 MEAN_TOL)"] = compare(fit * (1 + 1.2 * MEAN_TOL), ref)
    failed = {k: v for k, v in controls.items() if not v["ok"]}
    assert failed.keys() == controls.keys(), controls


def test_planar_transfer_depends_on_alpha_times_length_only_for_the_uniform_pattern():
    """Planar tau on the plane: (alpha, L) and (alpha / 1.5, 1.5 L) give the same transfer for the
    'uniform' pattern (float rounding), not per vertex for 'hairs' (the crossings move across the
    hair lattice); a length change alone is seen in both."""
    from furprt.method.precompute import precompute
    kw = dict(KW, poly_order=-1)
    out = {}
    for pattern in ("uniform", "hairs"):
        s = _scene(**{"fur.pattern": pattern})
        L = s.with_overrides({"fur.length": 0.18})
        T0 = precompute(s, **kw).layers()
        out[pattern] = (_rel(precompute(L, alpha=25.0 / 1.5, **kw).layers(), T0),
                        _rel(precompute(L, alpha=25.0, **kw).layers(), T0))
    assert out["uniform"][0] < 1e-5 and out["uniform"][1] > 0.05, out
    assert out["hairs"][0] > 0.01 and out["hairs"][1] > 0.02, out


def test_box_file_round_trip_and_stale_check(box, tmp_path):
    from furprt.method.paramfit import is_box, load_any
    from furprt.method.precompute import check_current, load_transfer, stale_keys
    p = box.save(tmp_path / "box.npz")
    bt = load_any(p)
    with pytest.raises(InputError, match='fitted over a box'):
        load_transfer(p)                # the plain loader refuses it, naming the reader
    assert is_box(bt) and bt.meta["fit_box"] == json.loads(json.dumps(box.meta["fit_box"]))
    assert np.array_equal(bt.at(*OFF).layers(), box.at(*OFF).layers())
    inside = _scene(**{"fur.alpha": 31.0, "fur.length": 0.1})
    assert stale_keys(bt.meta, inside) == {} and check_current(bt.at(31.0, 0.1).meta, inside) == {}
    assert stale_keys(bt.meta, _scene(**{"fur.length": 0.2})) == {"fur.length": [[0.09, 0.15], 0.2]}
    assert stale_keys(bt.meta, _scene(**{"fur.alpha": 14.0})) == {"fur.alpha": [[15.0, 35.0], 14.0]}
    assert set(stale_keys(bt.meta, _scene(**{"fur.layers": 12}))) == {"fur.layers"}
    with pytest.raises(ParameterError, match="evaluate it at a point"):
        bt.layers()


@pytest.mark.parametrize("text, what", [
    ("alpha=40:10,length=0.05:0.15", "empty range"), ("alpha=10:10,length=0.05:0.15", "empty range"),
    ("alpha=10:40", "no range for length"), ("beta=1:2,alpha=10:40,length=0.05:0.15", "'beta'"),
    ("alpha=a:b,length=0.05:0.15", "two numbers"), ("alpha=10:40,length=0.05", "two numbers")])
def test_bad_fit_box_is_refused_naming_the_value(text, what):
    from furprt.method.paramfit import parse_fit_box
    with pytest.raises(ParameterError, match=what):
        parse_fit_box(text)


def test_box_out_of_schema_range_order_too_high_and_points_outside_are_refused(box):
    from furprt.method.paramfit import check_box_fit, parse_fit_box, precompute_box
    with pytest.raises(FurprtError, match="length"):
        parse_fit_box("alpha=10:40,length=-0.1:0.1")
    with pytest.raises(ParameterError, match="needs at least 4 nodes per parameter, got 3"):
        check_box_fit(3, 3)
    with pytest.raises(ParameterError, match="compress"):
        precompute_box(_scene(), BOX, compress="f16")
    with pytest.raises(ParameterError, match=r"fur.length = 0.2 is outside the fitted range \[0.09, 0.15\]"):
        box.at(25.0, 0.2)
    with pytest.raises(ParameterError, match=r"fur.alpha = 50.0 is outside the fitted range \[15, 35\]"):
        box.at(50.0, 0.1)


def test_cli_fit_box_then_render_inside_and_outside(tmp_path, capsys):
    """``precompute --fit-box`` then ``render --alpha --length`` (8 x 8): inside the box it relights
    (the JSON says the transfer is current and records the point); outside, or with a bad box or
    order, exit 2 naming the value."""
    t = str(tmp_path / "box.npz")
    pre = ["precompute", "plane-121", "--subset", "1,6,11,16", "--poly-order", "2", "--sh-bands", "2",
           "--samples", "16", "--tau", "planar", "--json", "--quiet"]
    assert main(pre + ["--fit-box", BOX, "-o", t]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["fit_box"]["order"] == 2 and s["fit_box"]["nodes"] == 3
    needs_data("kerner-parking-lot")                            # the render lights plane-121 by its map
    ren = ["render", "plane-121", "--transfer", t, "--resolution", "8x8", "--json", "--quiet"]
    assert main(ren + ["--alpha", "20", "--length", "0.1", "-o", str(tmp_path / "a.exr")]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["transfer_check"] == "current" and r["alpha"] == 20.0 and r["transfer_settings"]["alpha"] == 20.0
    assert r["fit_box_at"] == {"fur.alpha": 20.0, "fur.length": 0.1}
    assert main(ren + ["--length", "0.2", "-o", str(tmp_path / "b.exr")]) == 2
    err = json.loads(capsys.readouterr().out)["error"]
    assert "fur.length = 0.2" in err and "[0.09, 0.15]" in err, err
    assert main(pre + ["--fit-box", "alpha=30:10,length=0.09:0.15", "-o", t]) == 2
    assert "alpha = 30:10: empty range" in json.loads(capsys.readouterr().out)["error"]
    assert main(pre + ["--fit-box", BOX, "--fit-order", "3", "-o", t]) == 2
    assert "needs at least 4 nodes" in json.loads(capsys.readouterr().out)["error"]


def test_paramfit_module_examples_pass(tmp_path, monkeypatch):
    import doctest
    import furprt.method.paramfit as m
    monkeypatch.chdir(tmp_path)
    res = doctest.testmod(m, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.attempted >= 5 and res.failed == 0, res
    from furprt.method import precompute                      # in_box lives with the transfer file's meta
    runner = doctest.DocTestRunner()
    for t in doctest.DocTestFinder().find(precompute.in_box, "in_box", globs=vars(precompute)):
        runner.run(t)
    assert tuple(runner.summarize(verbose=False)) == (0, 2)   # its two examples ran and passed


def test_study_code_path_small(monkeypatch):
    """studies/length_alpha.py's code path at 8 x 8 (one configuration, one point off the box's nodes):
    the row is complete, the fit image differs from the recompute's less than the control's (same
    view), and the README block renders."""
    import importlib.util
    from conftest import ROOT
    needs_data("kerner-parking-lot")                            # the study lights plane-121 by its map
    spec = importlib.util.spec_from_file_location("length_alpha_study", ROOT / "studies" / "length_alpha.py")
    st = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(st)
    monkeypatch.setattr(st, "POINTS", ((1.0, 1.0),))
    cfg = {"resolution": 8, "groups": 2, "pixel_samples": 4, "samples": 16, "bands": 2, "spp": 16}
    c = st.config_rows("plane-121", "planar", cfg)
    (r,) = c["rows"]
    assert (r["alpha"], r["length"]) == (25.0, 0.12) and c["condition"] < 10
    assert np.isfinite(r["fit"]["rmse"]) and np.isfinite(r["recompute"]["rmse"]) and r["fit"]["pixels"] > 0
    assert 0 < r["image_fit_vs_recompute"] < r["image_control_vs_recompute"], r
    doc = {"box": st.BOX, "ratio": st.RATIO, "settings": cfg, "configs": [c], "time_s": 0, "region": "r",
           "reference": "gt", "command": "c", "commit": "x", "date": "d", "machine": "m",
           "product": [{"pattern": "hairs", "same_product_vertex": 0.1, "same_product_mean": 0.1,
                        "length_only_vertex": 0.1, "length_only_mean": 0.1}]}
    assert "| plane-121, planar | 25 | 0.12 |" in st.markdown(doc)


def test_least_squares_fit_with_more_nodes_than_the_order_needs():
    """4 x 4 nodes, order 2: a least-squares fit (residual > 0, recorded), still close to the node values."""
    from furprt.method.paramfit import precompute_box
    kw = {"subset": "1,16", "poly_order": -1, "bands": 1, "samples": 16, "tau": "planar"}
    bt = precompute_box(_scene(), BOX, order=2, nodes=4, **kw)
    fb = bt.meta["fit_box"]
    assert len(fb["points"]) == 16 and fb["points"][0] == [15.0, 0.09] and fb["points"][-1] == [35.0, 0.15]
    assert 0 < fb["relative_residual"] < 0.02 and 1 < fb["condition"] < 10, fb
    assert bt.coeffs.shape == (9, 2, 121, 1)
