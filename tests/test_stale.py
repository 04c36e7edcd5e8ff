"""Alpha is an argument, never read from a shared geometry; stale inputs are refused.

* An alpha sweep: the alpha = 40 row of a ``0,40`` study equals the same configuration run
  alone (the camera views are shared between alphas; their compositing weights must be the
  row's own alpha, not the first alpha's).
"""
import math

import numpy as np
import pytest



def _study(out, alphas):
    from furprt.reports.study import Study, run_study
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
