"""Calibration against ``full`` carried over to a second environment map (issue 21 item 2's measured
question, ``studies/calibration.py`` at a small size): alpha and the fur albedo fitted against the
``full`` ground truth under the plane's map lower the method's error against ``full`` under another
map; the control, the same change of the values made the other way, must not."""
import numpy as np
import pytest

from conftest import needs_data

#: 16x16, 128 spp, 3 view groups, 32 directions, 4 SH bands, 12 Adam steps (studies/calibration.py's QUICK, fewer steps)
CFG = {"resolution": 16, "spp": 128, "groups": 3, "samples": 32, "sh_bands": 4, "steps": 12, "lr": 0.1}
#: Standard errors by which the error must fall (and by which the control may not)
Z = 3.0


def _study():
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "studies"))
    import calibration
    return calibration


@pytest.fixture(scope="module")
def crossmap():
    """(calibration, {name: (RMSE vs the second map's full, SE)}) for the scene's values, the calibrated
    values and the control, all over the object pixels of the scene's values' image."""
    from furprt.groundtruth.render import render_groundtruth
    from furprt.reports.calibrate import calibrate, method_image
    S = _study()
    needs_data("kerner-parking-lot")
    needs_data(S.SECOND_MAP)
    mcfg, kw = {"samples": CFG["samples"], "sh_bands": CFG["sh_bands"]}, dict(groups=CFG["groups"], seed=0)
    c = calibrate(S._scene(CFG), S.FIT, against="full", spp=CFG["spp"], steps=CFG["steps"], lr=CFG["lr"],
                  config=mcfg, **kw)
    full2 = render_groundtruth(S._scene(CFG, S.SECOND_MAP), "full", CFG["spp"], 0)
    a0, al0 = c.start["fur.alpha"], np.asarray(c.start["materials.fur_albedo"])
    a1, al1 = c.values["fur.alpha"], np.asarray(c.values["materials.fur_albedo"])
    mirror = {"fur.alpha": a0 * a0 / a1, "materials.fur_albedo": np.clip(2 * al0 - al1, 0.01, 0.99).tolist()}
    m0, v0, mask = method_image(S._scene(CFG, S.SECOND_MAP), mcfg, **kw)
    out = {"scene": S.rmse(m0, v0, full2.mean, full2.variance, mask)}
    for name, values in (("calibrated", c.values), ("control", mirror)):
        m, v, _ = method_image(S._scene(CFG, S.SECOND_MAP, values), mcfg, **kw)
        out[name] = S.rmse(m, v, full2.mean, full2.variance, mask)
    return c, out


def _falls(before, after) -> bool:
    """The error falls from ``before`` to ``after`` (each (RMSE, SE)) by more than Z combined SEs."""
    return before[0] - after[0] > Z * float(np.hypot(before[1], after[1]))


@pytest.mark.slow
def test_values_calibrated_against_full_under_one_map_lower_the_error_under_another(crossmap):
    # measured when written: RMSE vs the second map's full 0.0376 +- 0.0018 at the scene's values, 0 +- 0.0069
    # (corrected MSE below 0: within noise of the ground truth) calibrated (alpha 25 -> 13.8), 0.082 for the
    # control; the smallest fall the test sees is Z combined SEs, about 0.021 here (57 % of the error before)
    c, e = crossmap
    assert c.loss[-1] < c.loss[0] and c.values["fur.alpha"] != c.start["fur.alpha"]
    assert _falls(e["scene"], e["calibrated"]), e
    # control: the values changed by as much the other way must not lower the error (the test can fail)
    assert not _falls(e["scene"], e["control"]), e
