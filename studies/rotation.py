"""Rigid object rotation without recompute (issue 21 item 4): the method against ground truths
rendered with the rotated mesh, at several angles about a tilted axis.

The method relights the unrotated object's (object-space) transfer under the lighting turned
by the inverse rotation in SH, from the camera moved by the inverse
(``ViewSet(..., object_rotation=...)``); the ground truth rotates the mesh itself
(``render_groundtruth(..., object_rotation=...)``). The scene is the paper's plane (open
boundary in view: the rotation moves its edges through the frame) under a band-limited
(order-2) environment map that is brighter above and towards +x, so that the rotation changes
the lighting the object sees; the transfer is computed at every shading point (all layers,
traced tau), the method with its approximations off, so that its error against the direct
ground truth is its noise-level residual, the same at every angle when the rotation is right.

Each angle's error is the noise-corrected relative MSE (``reports/metrics.py``: the two images'
noise removed, with its standard error) over the object pixels that both images cover fully
(coverage 1: the silhouette and the plane's open edge, whose partly covered pixels have
heavy-tailed noise, are left out; the rotation still moves which pixels those are),
against the direct ground truth at that angle. Controls, relit from the same views: the
lighting turned the wrong way (by R instead of R^-1), the lighting not turned (camera moved
only), the unrotated image, and x0.95, x1.05 and a +-5 % checkerboard of the right image
(x0.97 is listed too: it is at about the smallest uniform change the comparison sees).

    python studies/rotation.py [--quick] [--out benchmarks/results] [--readme README.md]

writes ``rotation.json`` and ``rotation.md`` there (machine, command, commit) and, with
``--readme``, replaces the README's block between ``<!-- figures:rotation -->`` and
``<!-- /figures:rotation -->`` with the table.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import readme_block, run_info  # noqa: E402  (the studies' shared helpers)
#: The tilted axis (45 degrees off +y: the plane's normal swings by 60 to 90 degrees, towards the
#: camera at 90 and to grazing, 70 degrees off the view, at 145; it faces the camera at every angle)
#: and the angles of the issue. An axis near +y would mostly turn the plane in its own plane, which
#: a uniform plane under a smooth light hardly shows.
AXIS = (1.0, 1.0, 0.0)
ANGLES = (30.0, 90.0, 145.0)
#: Image size, view groups x sub-pixel samples, per-point directions, ground-truth spp.
SETTINGS = {"resolution": 24, "groups": 12, "pixel_samples": 4, "samples": 32, "spp": 512}
QUICK = {"resolution": 16, "groups": 8, "pixel_samples": 4, "samples": 16, "spp": 256}
#: The paper's layer subset (plane-121's own; the per-point rows use all layers).
PAPER_SUBSET = [1, 4, 7, 10, 13, 16]
#: A rotated error is "the same" when it is within this many combined standard errors of the unrotated one.
SIGMAS = 3.0


def light_coeffs() -> np.ndarray:
    """SH coefficients (9, 3) of the validations' positive order-2 radiance
    (:func:`furprt.model.lighting.quadratic_light_sh`)."""
    from furprt.model.lighting import quadratic_light_sh
    return quadratic_light_sh()


def make_scene(envmap_path, resolution: int):
    """The plane under the band-limited map, per-point transfer over all layers."""
    from furprt.model.spec import load_scene
    return load_scene("plane-121", {"lighting.kind": "envmap", "lighting.path": str(envmap_path),
                                    "prt.subset": "all", "camera.resolution": [resolution, resolution]})


def _image(mean, var, var_lum, coverage, dof):
    from furprt.reports.metrics import Image
    return Image(mean, var, var_lum, coverage, dof)


def error(x, ref, mask=None) -> dict:
    """Noise-corrected relMSE and RMSE of ``x`` against ``ref`` (metrics.Image) over object pixels
    (or ``mask``)."""
    from furprt.reports.metrics import compute
    m = compute(x, ref, ["relmse", "rmse"], mask=mask)
    return {"relmse": m["relmse"].corrected, "relmse_se": m["relmse"].se, "relmse_raw": m["relmse"].value,
            "relmse_noise_floor": m["relmse"].noise_floor, "rmse": m["rmse"].corrected, "rmse_se": m["rmse"].se,
            "mse": m["rmse"].info["mse_corrected"], "mse_se": m["rmse"].info["mse_se"], "pixels": m["relmse"].pixels}


def interior(x, ref) -> np.ndarray:
    """Pixels every sub-pixel ray of both images hits (coverage 1 in both): the object without its
    silhouette and open edge, whose partly covered pixels carry heavy-tailed noise."""
    return (x.coverage >= 1.0) & (ref.coverage >= 1.0)


def same(e, e0, sigmas: float = SIGMAS) -> tuple[bool, float]:
    """(within ``sigmas`` combined standard errors, the difference in standard errors) of two relMSEs."""
    se = math.hypot(e["relmse_se"], e0["relmse_se"])
    z = (e["relmse"] - e0["relmse"]) / se
    return abs(z) <= sigmas, float(z)


def method_images(scene, g, rotation, cfg, seed: int = 0, layers=None):
    """(ViewSet, BakedSet) of ``scene`` with the object rotated by ``rotation`` ((axis, deg) or None):
    per-point transfer, or the vertex transfer ``layers`` (K, V, n) when given."""
    from furprt.method.estimate import ViewSet
    p = scene.prt
    vs = ViewSet(scene, g, groups=cfg["groups"], pixel_samples=cfg["pixel_samples"], seed=seed,
                 object_rotation=rotation)
    bk = vs.bake(transfer_at="points", bands=3, samples=cfg["samples"], tau="traced", seed=p.seed,
                 alpha=scene.fur.alpha)
    return vs, bk


def vertex_rows(scene, g, angles, axis, cfg, refs) -> list[dict]:
    """The paper's method (vertex transfer: the scene's layer subset, cubic and planar tau, 3 bands,
    256 directions, precomputed once for the unrotated object) at each angle against the same
    rotated ground truths ``refs`` (degrees -> metrics.Image); reported, not asserted: its error
    depends on what the view shows (hair-scale detail, the open edge), which the rotation changes."""
    from furprt.method.estimate import ViewSet
    from furprt.method.precompute import precompute
    from furprt.model.lighting import Lighting
    td = precompute(scene, geometry=g, subset=PAPER_SUBSET, bands=3, samples=256)
    light = Lighting.from_scene(scene).sh(3)
    rows, e0 = [], None
    for deg in (0.0,) + tuple(angles):
        rot = None if deg == 0 else (list(axis), float(deg))
        vs = ViewSet(scene, g, groups=cfg["groups"], pixel_samples=cfg["pixel_samples"], object_rotation=rot)
        bk = vs.bake(td.layers(), alpha=scene.fur.alpha)
        x = relit(bk, vs, light)
        e = error(x, refs[deg], interior(x, refs[deg]))
        e0 = e0 or e
        ok, z = same(e, e0)
        rows.append({"degrees": deg, **e, "same": ok, "z": z, "subset": td.meta["subset"],
                     "poly_order": td.meta["poly_order"], "tau": td.meta["tau"]})
    return rows


def rotation_cost(bands: int = 6, reps: int = 20) -> dict:
    """Median seconds of :func:`object_lighting` (an SH rotation matrix, solved per band, and its
    product) per lighting change, at ``bands`` bands."""
    from furprt.model.rotation import object_lighting, rotation_matrix
    c = np.random.default_rng(0).normal(size=(bands * bands, 3))
    R = rotation_matrix(AXIS, 37.0)
    object_lighting(c, R)
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        object_lighting(c, R)
        ts.append(time.perf_counter() - t)
    return {"bands": bands, "seconds": float(np.median(ts))}


def relit(bk, vs, light, object_light=None):
    """metrics.Image of ``bk`` under world ``light``; ``object_light`` bypasses the set's rotation
    (the controls give the object-space lighting themselves)."""
    if object_light is not None:
        R, bk.R = bk.R, None
        try:
            mean, var, var_lum = bk.relight_stats(object_light)
        finally:
            bk.R = R
    else:
        mean, var, var_lum = bk.relight_stats(light)
    return _image(mean, var, var_lum, vs.coverage, bk_dof(vs))


def bk_dof(vs) -> int:
    return vs.groups - 1


def gt_image(scene, rotation, spp, seed: int = 0):
    from furprt.groundtruth import render_groundtruth
    gt = render_groundtruth(scene, "direct", spp, seed, object_rotation=rotation)
    return _image(gt.mean, gt.variance, gt.variance_lum, gt.coverage, spp - 1), gt


def checkerboard(img, amp: float):
    """``img`` times 1 +- amp in a pixel checkerboard (a zero-mean change)."""
    H, W = img.mean.shape[:2]
    s = np.where((np.add.outer(np.arange(H), np.arange(W)) % 2) == 0, 1 + amp, 1 - amp)[..., None]
    return _image(img.mean * s, img.var * s ** 2, img.var_lum * s[..., 0] ** 2, img.coverage, img.dof)


def scaled(img, k: float):
    return _image(img.mean * k, img.var * k * k, img.var_lum * k * k, img.coverage, img.dof)


def measure(envmap_path, cfg=None, angles=ANGLES, axis=AXIS, progress: bool = False, vertex: bool = False) -> dict:
    """Every angle's error (and the controls') against the rotated ground truth; see the module doc."""
    from furprt.model.geometry import build_geometry
    from furprt.model.lighting import Lighting
    from furprt.model.rotation import object_lighting, rotation_matrix
    cfg = dict(SETTINGS if cfg is None else cfg)
    s = make_scene(envmap_path, cfg["resolution"])
    g = build_geometry(s)
    light = Lighting.from_scene(s).sh(3)
    t0 = time.perf_counter()
    vs0, bk0 = method_images(s, g, None, cfg)
    x0 = relit(bk0, vs0, light)
    r0, _ = gt_image(s, None, cfg["spp"])
    refs = {0.0: r0}
    e0 = error(x0, r0, interior(x0, r0))
    rows = [{"degrees": 0.0, **e0, "same": True, "z": 0.0}]
    controls = []
    for deg in angles:
        rot = (list(axis), float(deg))
        R = rotation_matrix(*rot)
        vs, bk = method_images(s, g, rot, cfg)
        x = relit(bk, vs, light)
        r, _ = gt_image(s, rot, cfg["spp"])
        refs[float(deg)] = r
        mask = interior(x, r)
        e = error(x, r, mask)
        ok, z = same(e, e0)
        rows.append({"degrees": deg, **e, "same": ok, "z": z})
        ctl = {"lighting turned the wrong way (R, not R^-1)": relit(bk, vs, light, object_lighting(light, R.T)),
               "lighting not turned (camera moved only)": relit(bk, vs, light, light),
               "nothing rotated (the unrotated image)": x0,
               "x0.95": scaled(x, 0.95), "x1.05": scaled(x, 1.05), "+-5 % checkerboard": checkerboard(x, 0.05),
               "x0.97 (near the smallest change seen)": scaled(x, 0.97)}
        for name, xc in ctl.items():
            ec = error(xc, r, interior(xc, r))
            okc, zc = same(ec, e0)
            controls.append({"degrees": deg, "control": name, **ec, "same": okc, "z": zc})
        if progress:
            print(f"[rotation] {deg:g} deg: relMSE {e['relmse']:.3g} +- {e['relmse_se']:.2g} "
                  f"(unrotated {e0['relmse']:.3g} +- {e0['relmse_se']:.2g}, {z:+.2f} SE); "
                  f"{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    vrows = vertex_rows(s, g, angles, axis, cfg, refs) if vertex else None
    return {"axis": list(axis), "angles": list(angles), "settings": cfg, "sigmas": SIGMAS, "rows": rows,
            "controls": controls, "vertex_rows": vrows, "rotation_cost": rotation_cost(), "time_s": round(time.perf_counter() - t0, 1),
            "region": "object pixels fully covered in both images (coverage 1: no silhouette or edge pixels)",
            "reference": "direct ground truth (furprt integrator) rendered with the rotated mesh",
            "metric": "relMSE, noise-corrected (both images' variance removed), with its standard error"}


def markdown(doc) -> str:
    """The README block: each angle's error against the unrotated one, and the controls."""
    ax = ", ".join(f"{a:g}" for a in doc["axis"])
    lines = [f"| rotation about ({ax}) | relMSE vs rotated GT | vs unrotated | agrees within {doc['sigmas']:g} SE |",
             "|---|---|---|---|"]
    for r in doc["rows"]:
        lines.append(f"| {r['degrees']:g} deg | {r['relmse']:.3g} ± {r['relmse_se']:.2g} | {r['z']:+.1f} SE | "
                     f"{'yes' if r['same'] else 'NO'} |")
    lines += ["", "| control (each must fail) | angles failing | smallest shift |", "|---|---|---|"]
    for name in dict.fromkeys(c["control"] for c in doc["controls"]):
        cs = [c for c in doc["controls"] if c["control"] == name]
        fail = [f"{c['degrees']:g}" for c in cs if not c["same"]]
        lines.append(f"| {name} | {', '.join(fail) or 'none'} of {len(cs)} | "
                     f"{min(abs(c['z']) for c in cs):.1f} SE |")
    if doc.get("vertex_rows"):
        v0 = doc["vertex_rows"][0]
        lines += ["", f"The paper's method (vertex transfer: layers {v0['subset']}, order {v0['poly_order']}, "
                  f"{v0['tau']} tau, precomputed once, unrotated), same ground truths, reported, not asserted:", "",
                  "| rotation | relMSE vs rotated GT | vs unrotated |", "|---|---|---|"]
        lines += [f"| {r['degrees']:g} deg | {r['relmse']:.3g} ± {r['relmse_se']:.2g} | {r['z']:+.1f} SE |"
                  for r in doc["vertex_rows"]]
    if doc.get("rotation_cost"):
        rc = doc["rotation_cost"]
        lines += ["", f"Turning the lighting (`object_lighting`, {rc['bands']} bands): {1e3 * rc['seconds']:.2f} ms "
                  "per lighting change (median of 20, wall clock on a shared machine), on top of the frame's relight."]
    st = doc["settings"]
    lines += ["", f"_{st['resolution']}x{st['resolution']} pixels, {st['groups']} view groups x "
              f"{st['pixel_samples']} sub-pixel samples, {st['samples']} directions per point, ground truth "
              f"{st['spp']} spp; {doc['region']}; reference: {doc['reference']}; `{doc['command']}` — commit "
              f"{doc['commit']}, {doc['date']}, {doc['machine']}, load average at start "
              f"{', '.join(map(str, doc.get('load_average_at_start', [])))}; {doc['time_s']} s_"]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller images and fewer samples")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"), help="folder for rotation.{json,md}")
    ap.add_argument("--readme", help="replace this README's figures:rotation block with the table")
    a = ap.parse_args(argv)
    from furprt.io import atomic_write_text
    from furprt.model.lighting import write_bandlimited_envmap
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / f"furprt-rotation-{os.getpid()}"
    tmp.mkdir(parents=True, exist_ok=True)
    env = write_bandlimited_envmap(tmp / "bandlimited.exr", light_coeffs(), 128, 256)
    info = run_info("python studies/rotation.py" + (" --quick" if a.quick else ""))
    doc = measure(env, QUICK if a.quick else SETTINGS, progress=True, vertex=True)
    doc.update(info)
    atomic_write_text(out / "rotation.json", json.dumps(doc, indent=1))
    atomic_write_text(out / "rotation.md", markdown(doc) + "\n")
    print(markdown(doc))
    if a.readme:
        readme_block(Path(a.readme), markdown(doc), "rotation")
    return 0


if __name__ == "__main__":
    sys.exit(main())
