"""``calibrate`` (issue 21 item 2): recovery of alpha and the fur albedo from a ground truth rendered at
other values, its negative control, the CLI's bad input (exit 2) and the results folder's report."""
import json

import numpy as np
import pytest

from conftest import needs_data, small
from furprt.errors import FurprtError, InputError, ParameterError


# -- bad input: refused before any rendering -------------------------------------------------

@pytest.mark.parametrize("argv, match, names", [
    (["--fit", "fur.layers"], "not differentiable", "fur.layers"),
    (["--fit", "fur.nope"], "not in scene", "fur.nope"),
    (["--fit", "lighting.sh[0]"], "not fitted by calibrate", "lighting.sh[0]"),
    (["--fit", " , "], "empty", "fit"),
    (["--fit", "fur.alpha,fur.alpha"], "named twice", "fur.alpha"),
    (["--fit", "fur.alpha", "--steps", "0"], "expected an integer >= 1", "steps = 0"),
    (["--fit", "fur.alpha", "--lr", "-1"], "expected a finite number > 0", "lr = -1"),
    (["--fit", "fur.alpha", "--against", "both"], "expected one of", "'both'"),
    (["--fit", "fur.alpha", "--reference", "/nonexistent/mean.exr"], "no such file", "/nonexistent/mean.exr"),
])
def test_bad_input_is_a_clear_error_exit_2(argv, match, names, capsys, tmp_path, monkeypatch):
    import furprt.reports.calibrate as C
    from furprt.cli import main
    monkeypatch.setattr(C, "_Method", None)          # any work past the checks would fail otherwise
    rc = main(["calibrate", "plane-121", "--resolution", "4x4", "--json", "-o", str(tmp_path / "o")] + argv)
    out = capsys.readouterr().out
    assert rc == 2, out
    err = json.loads(out.strip().splitlines()[-1])["error"]
    assert match in err and names in err, err


def test_reference_of_the_wrong_size_names_both_sizes(tmp_path, capsys, monkeypatch):
    import furprt.reports.calibrate as C
    from furprt.cli import main
    from furprt.io import write_exr
    monkeypatch.setattr(C, "_Method", None)
    write_exr(tmp_path / "m.exr", np.ones((5, 4, 3), np.float32))
    rc = main(["calibrate", "plane-121", "--fit", "fur.alpha", "--resolution", "4x4", "--json",
               "--reference", str(tmp_path / "m.exr"), "-o", str(tmp_path / "o")])
    err = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["error"]
    assert rc == 2 and "(5, 4, 3)" in err and "(4, 4, 3)" in err and "4x4" in err, err
    s = small("plane-121", **{"camera.resolution": [4, 4]})
    with pytest.raises(InputError, match="negative"):
        C.calibrate(s, "fur.alpha", reference=(np.ones((4, 4, 3)), -np.ones((4, 4, 3))))
    assert issubclass(ParameterError, FurprtError)
    no_tip = small("plane-121", **{"materials.fur_albedo": [[0.5, 0.4, 0.3]] * 16, "materials.fur_albedo_tip": None})
    with pytest.raises(ParameterError, match="fur_albedo_tip.*not in scene"):
        C.calibrate(no_tip, "materials.fur_albedo_tip")
    with pytest.raises(ParameterError, match="one fur albedo per layer"):
        C.calibrate(no_tip, ["materials.fur_albedo"])


def test_cli_writes_the_results_folder_and_report_shows_it(tmp_path, capsys):
    from furprt.cli import main
    from furprt.io import read_exr
    needs_data("kerner-parking-lot")                            # plane-121's environment map
    out = tmp_path / "cal"
    rc = main(["calibrate", "plane-121", "--fit", "fur.alpha,materials.fur_albedo", "--resolution", "6x6",
               "--spp", "8", "--groups", "2", "--sh-bands", "2", "--samples", "8", "--steps", "2", "--json",
               "--quiet", "-o", str(out)])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert set(s["values"]) == {"fur.alpha", "materials.fur_albedo"} and len(s["values"]["materials.fur_albedo"]) == 3
    doc = json.loads((out / "calibration.json").read_text())
    assert doc["kind"] == "calibration" and len(doc["loss"]) == len(doc["trajectory"]) == doc["steps_run"] + 1
    assert doc["trajectory"][0]["fur.alpha"] == pytest.approx(25.0, rel=1e-6)      # the scene's value is the start
    assert doc["trajectory"][1]["fur.alpha"] != doc["trajectory"][0]["fur.alpha"]  # Adam moved it
    for k in ("before", "after", "reference", "before-variance", "after-variance", "reference-variance"):
        img, _ = read_exr(out / f"{k}.exr")
        assert img.shape == (6, 6, 3) and np.all(np.isfinite(img))
    rc = main(["report", str(out), "-o", str(tmp_path / "rep")])
    assert rc == 0
    page = (tmp_path / "rep" / "index.html").read_text()
    assert 'id="calibration"' in page and "<svg" in page and page.count("data:image/png") == 3
    assert "fur.alpha" in page and "Trajectory" in page
