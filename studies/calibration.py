"""Calibration by gradients against the ``full`` ground truth (issue 21 item 2, the measured question).

The method leaves out light scattered more than once in the fur; the ``full`` ground truth has it.
Does a calibrated alpha and fur albedo absorb the missing interreflection, do the calibrated
values carry over to a second environment map, and how does the calibration compare with one
bounce pass (``precompute(scene, bounces=1)``, :mod:`furprt.method.bounce`) at the scene's values?

1. plane-121 under its own map (kerner-parking-lot): the method at the scene's values against
   ``full`` and against ``direct``; then ``calibrate`` (alpha and the fur albedo, root colour)
   against ``full``, and the method at the fitted values against ``full``.
2. The same plane under a second map (openexr-orientation, from the data registry): the method at
   the scene's values and at the values fitted under the first map, each against that map's
   ``full`` ground truth.

Each error is the noise-corrected RMSE over the object pixels (method coverage > 0, all three
channels): sqrt(mean (m - g)^2 - var_m - var_g), both images' noise removed
(:func:`furprt.reports.calibrate.loss_terms`), with its SE by the delta method; "absorbed" is the
share of the mean squared error against ``full`` that the fit removes, 1 - MSE_after / MSE_before.

``--recovery`` (the issue's recovery test: ground truth at alpha 40, start alpha 10 and the root fur
albedo x 0.7) and ``--surface`` (the loss over alpha x albedo) measure it twice: in the paper
configuration (the scene's settings, 16x16) and in the well-posed one (:data:`WELL_POSED`: every
approximation off, so the method converges to the ground truth; two cameras; albedos solved by least
squares at each iterate, Adam on alpha), with the controls (albedo held at x 0.7; a reference x 1.03).

    python studies/calibration.py [--quick] [--recovery | --surface] [--out benchmarks/results] [--readme README.md]

writes ``calibration.json`` and ``calibration.md`` there (machine, command, commit) and, with
``--readme``, replaces the README's block between ``<!-- figures:calibration -->`` and
``<!-- /figures:calibration -->`` with the table.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import readme_block, run_info  # noqa: E402  (the studies' shared helpers)
SECOND_MAP = "openexr-orientation"
#: image size, ground-truth spp, the method's view groups / directions / bands, Adam steps and rate
SETTINGS = {"resolution": 32, "spp": 128, "groups": 3, "samples": 64, "sh_bands": 4, "steps": 25, "lr": 0.15}
QUICK = {"resolution": 16, "spp": 128, "groups": 3, "samples": 32, "sh_bands": 4, "steps": 15, "lr": 0.1}
FIT = ("fur.alpha", "materials.fur_albedo")


def rmse(m, vm, g, vg, mask) -> tuple[float, float]:
    """Noise-corrected RMSE over ``mask`` and its SE (delta method on the MSE's SE)."""
    from furprt.reports.calibrate import loss_terms
    L, se = loss_terms(m, vm, g, vg, mask)
    r = math.sqrt(max(L, 0.0))
    return r, (se / (2 * r) if r > 0 else math.sqrt(se))


def _scene(cfg, envmap=None, values=None):
    from furprt.model.spec import load_scene
    ov = {"camera.resolution": [cfg["resolution"]] * 2}
    if envmap:
        ov["lighting.path"] = envmap
    ov.update(values or {})
    return load_scene("plane-121", ov)


def measure(cfg, progress=False) -> dict:
    """Both parts of the study (module docstring); the figures as a dict."""
    from furprt.groundtruth.render import render_groundtruth
    from furprt.reports.calibrate import calibrate, method_image
    mcfg = {"samples": cfg["samples"], "sh_bands": cfg["sh_bands"]}
    kw = dict(groups=cfg["groups"], seed=0)
    t0 = time.perf_counter()
    out = {"maps": {}}
    s1 = _scene(cfg)
    gts = {m: render_groundtruth(s1, m, cfg["spp"], 0, progress=progress) for m in ("direct", "full")}
    m0, v0, mask = method_image(s1, mcfg, **kw)
    c = calibrate(s1, FIT, against="full", spp=cfg["spp"], steps=cfg["steps"], lr=cfg["lr"], config=mcfg,
                  progress=progress, **kw)
    row = {"map": "kerner-parking-lot (fitted under)"}
    row["before_vs_direct"] = rmse(m0, v0, gts["direct"].mean, gts["direct"].variance, mask)
    row["before_vs_full"] = rmse(m0, v0, gts["full"].mean, gts["full"].variance, mask)
    row["after_vs_full"] = rmse(c.after, c.after_variance, gts["full"].mean, gts["full"].variance, mask)
    row["full_vs_direct"] = rmse(gts["full"].mean, gts["full"].variance, gts["direct"].mean, gts["direct"].variance,
                                 mask)
    out["maps"]["first"] = row
    out["bounces"] = bounce_rows(cfg, gts["full"], mask)
    out["calibration"] = {"start": c.start, "values": c.values, "converged": c.converged,
                          "steps_run": len(c.loss) - 1, "loss": c.loss, "loss_se": c.loss_se}
    s2, s2c = _scene(cfg, SECOND_MAP), _scene(cfg, SECOND_MAP, c.values)
    g2 = {m: render_groundtruth(s2, m, cfg["spp"], 0, progress=progress) for m in ("direct", "full")}
    a0, av0, mask2 = method_image(s2, mcfg, **kw)
    a1, av1, _ = method_image(s2c, mcfg, **kw)
    out["maps"]["second"] = {
        "map": f"{SECOND_MAP} (not fitted under)",
        "before_vs_direct": rmse(a0, av0, g2["direct"].mean, g2["direct"].variance, mask2),
        "before_vs_full": rmse(a0, av0, g2["full"].mean, g2["full"].variance, mask2),
        "after_vs_full": rmse(a1, av1, g2["full"].mean, g2["full"].variance, mask2),
        "full_vs_direct": rmse(g2["full"].mean, g2["full"].variance, g2["direct"].mean, g2["direct"].variance, mask2)}
    for r in out["maps"].values():
        r["absorbed"] = 1.0 - r["after_vs_full"][0] ** 2 / r["before_vs_full"][0] ** 2
    out.update(settings=cfg, fit=list(FIT), time_s=round(time.perf_counter() - t0, 1),
               region="object pixels (method coverage > 0), all channels",
               metric="noise-corrected RMSE, sqrt(mean (m - g)^2 - var_m - var_g), SE by the delta method")
    return out


def bounce_rows(cfg, gt_full, mask) -> list[dict]:
    """The method through the pipeline (``precompute(scene, bounces=N)``, a view set, bake, SH relight) at the
    scene's values with N = 0 and N = 1 bounce passes, each against ``full`` over ``mask`` (noise-corrected RMSE)."""
    from furprt.method.estimate import ViewSet
    from furprt.method.precompute import precompute
    from furprt.model.geometry import build_geometry
    from furprt.model.lighting import Lighting
    s = _scene(cfg, values={"prt.sh_bands": cfg["sh_bands"]})
    g = build_geometry(s)
    vs = ViewSet(s, g, groups=max(cfg["groups"], 2))
    light = Lighting.from_scene(s).sh(s.prt.sh_bands)
    rows = []
    for nb in (0, 1):
        td = precompute(s, geometry=g, samples=cfg["samples"], bounces=nb)
        mean, var, _ = vs.bake(td.layers(), alpha=s.fur.alpha).relight_stats(light)
        rows.append({"bounces": nb, "vs_full": rmse(mean, var, gt_full.mean, gt_full.variance, mask)})
    return rows


#: The well-posed recovery (issue 21 item 2): the method configured so that its image converges to the ground
#: truth (tests/test_convergence.py's configuration: per-point transfer, every layer, no layer polynomial, a light
#: the SH bands hold exactly, planar tau on a plane large enough that no open boundary is in view, where planar
#: tau is exact), so the loss's minimum is at the true values; 32x32, ground truth 2048 spp, 4 view groups of 16
#: sub-pixel samples (the sub-pixel sampling of the hairs is the method's main noise; 8 transfer directions
#: suffice), two cameras (the scene's and one from above) whose valleys of alpha against the albedo differ.
WELL_POSED = {"resolution": 32, "spp": 4096, "groups": 6, "pixel_samples": 16, "samples": 16, "sh_bands": 3,
              "steps": 24, "lr": 0.2, "betas": [0.5, 0.5], "alpha": 40.0, "start_alpha": 10.0, "start_albedo_scale": 0.7}
#: the well-posed recovery's scene changes: plane-121 made large (size 8, the same 0.2 cell) under a band-limited light
BIG_PLANE = {"mesh.size": 8.0, "mesh.resolution": 41}
#: its two cameras: the scene's, and one from above
WELL_POSED_VIEWS = (("the scene's camera", {}), ("camera from above", {"camera.origin": [0.0, 2.2, 0.3]}))


def bandlimited_light(folder=None) -> Path:
    """Write the validations' band-limited light (:func:`furprt.model.lighting.write_quadratic_light`, as
    ``furprt data bandlimited`` does) as a 128 x 256 lat-long map under ``folder`` (default the furprt cache's
    ``studies`` folder: one path, so the ground truths' cache entries, keyed by the path and the file's
    bytes, are found again); the path."""
    from furprt.model.lighting import QUADRATIC_LIGHT_FILE, write_quadratic_light
    return write_quadratic_light(None if folder is None else Path(folder) / QUADRATIC_LIGHT_FILE)


def well_posed_config(cfg=WELL_POSED) -> dict:
    """The method's settings of the well-posed recovery (every approximation off)."""
    return {"transfer_at": "points", "subset": "all", "tau": "planar", "sh_bands": cfg["sh_bands"],
            "samples": cfg["samples"], "pixel_samples": cfg["pixel_samples"]}


def well_posed_scene(cfg, light, view: dict, values=None):
    """plane-121, large, under the band-limited map ``light``, seen by ``view``, at ``values``."""
    from furprt.model.spec import load_scene
    ov = dict(BIG_PLANE, **{"camera.resolution": [cfg["resolution"]] * 2, "lighting.kind": "envmap",
                            "lighting.path": str(light), "fur.alpha": cfg["alpha"]})
    ov.update(view)
    ov.update(values or {})
    return load_scene("plane-121", ov)


def well_posed_fit(cfg, light, gts, fit="fur.alpha,materials.fur_albedo", start=None, scale=1.0, **kw):
    """``calibrate`` over both cameras of :data:`WELL_POSED_VIEWS` against their ground truths ``gts``
    (each times ``scale``), from ``start`` (default alpha 10, root fur albedo x 0.7), the fitted albedos
    solved (variable projection), Adam on alpha with the cosine rate."""
    from furprt.reports.calibrate import calibrate
    true = well_posed_scene(cfg, light, {})
    if start is None:
        start = {"fur.alpha": cfg["start_alpha"],
                 "materials.fur_albedo": [cfg["start_albedo_scale"] * x for x in true.materials.fur_albedo]}
    refs = [(scale * g.mean, scale * scale * g.variance) for g in gts]
    scenes = [well_posed_scene(cfg, light, v, start) for _, v in WELL_POSED_VIEWS]
    solve = any(k.strip().startswith("materials.") for k in fit.split(","))      # (no albedo fitted: none to solve)
    args = dict(dict(steps=cfg["steps"], lr=cfg["lr"], betas=tuple(cfg["betas"]), schedule="cosine", solve_albedos=solve,
                     groups=cfg["groups"],
                     seed=0, config=well_posed_config(cfg)), **kw)
    return calibrate(scenes[0], fit, reference=refs[0], targets=list(zip(scenes[1:], refs[1:])), **args)


def well_posed_ground_truths(cfg, light) -> list:
    """The ground truths (direct) of both cameras at the true values."""
    from furprt.groundtruth.render import render_groundtruth
    return [render_groundtruth(well_posed_scene(cfg, light, v), "direct", cfg["spp"], 0) for _, v in WELL_POSED_VIEWS]


def well_posed_recovery(cfg, light) -> list[dict]:
    """The issue's joint fit in the well-posed configuration, its loss at the true values and its controls
    (alpha alone with the albedo held at x0.7; a reference 3 % brighter, started at the true values)."""
    from furprt.reports.calibrate import loss_terms, method_image
    gts = well_posed_ground_truths(cfg, light)
    L, var = 0.0, 0.0
    for (_, v), g in zip(WELL_POSED_VIEWS, gts):
        m, vm, mask = method_image(well_posed_scene(cfg, light, v), well_posed_config(cfg), groups=cfg["groups"])
        Li, sei = loss_terms(m, vm, g.mean, g.variance, mask)
        L, var = L + Li, var + sei ** 2
    rows = [{"case": "well posed, two cameras: at the true values (no fit)", "values": {"fur.alpha": cfg["alpha"]},
             "loss": L, "loss_se": math.sqrt(var)}]
    for case, kw in (("well posed: alpha + fur albedo from alpha 10, albedo x0.7 (the issue's)", {}),
                     ("well posed: alpha only, albedo held at x0.7 (control)", {"fit": "fur.alpha"}),
                     ("well posed: alpha + fur albedo against the ground truth x1.03, from the true values, "
                      "8 steps (control)", {"scale": 1.03, "start": {"fur.alpha": cfg["alpha"]}, "steps": 8})):
        t0 = time.perf_counter()
        c = well_posed_fit(cfg, light, gts, **kw)
        rows.append({"case": case, "values": c.values, "loss": c.loss[-1], "loss_se": c.loss_se[-1],
                     "steps_run": len(c.loss) - 1, "converged": c.converged, "loss_curve": c.loss,
                     "alpha_curve": [t["fur.alpha"] for t in c.trajectory], "time_s": round(time.perf_counter() - t0, 1)})
    return rows


#: the well-posed loss surface: alpha x (root fur albedo / the true one), each camera alone
WELL_POSED_SURFACE = {"alpha": [26.6, 33, 36, 38, 40, 42, 44, 50], "albedo_scale": [0.7, 0.85, 0.95, 1.0, 1.05, 1.2]}


def well_posed_surface(cfg, light, grid=WELL_POSED_SURFACE) -> dict:
    """The loss (floor 0, with its SE) over alpha x root-albedo scale in the well-posed configuration, each
    camera alone: one method (views built once) relit at every grid point."""
    from furprt.jit import mi
    from furprt.method.derivative import method_settings
    from furprt.reports.calibrate import _check_fit, _Method, loss_terms
    out = {"grid": grid, "views": {}}
    for (name, v), g in zip(WELL_POSED_VIEWS, well_posed_ground_truths(cfg, light)):
        s = well_posed_scene(cfg, light, v)
        st = method_settings(s, well_posed_config(cfg))
        mt = _Method(s, st, groups=cfg["groups"], resolution=None, seed=0, params=_check_fit(s, "materials.fur_albedo", st))
        mask, alb = mt.views.coverage > 0, np.asarray(s.materials.fur_albedo)
        L = []
        for a in grid["alpha"]:
            row = []
            for k in grid["albedo_scale"]:
                ims = np.stack([np.asarray(i, np.float64) for i in mt.images(
                    {"fur.alpha": mi.Float(float(a)), "materials.fur_albedo": mi.Color3f(*[float(x) for x in alb * k])})])
                row.append(list(loss_terms(ims.mean(0), ims.var(0, ddof=1) / len(ims), g.mean, g.variance, mask)))
            L.append(row)
        out["views"][name] = L
    return out


#: the recovery part: plane-121 at 16x16, ground truth (direct) at alpha 40, 256 spp; the method as the test's
RECOVERY = {"resolution": 16, "spp": 256, "groups": 2, "samples": 64, "steps": 40, "lr": 0.15, "alpha": 40.0}


def recovery(cfg=RECOVERY) -> dict:
    """What the recovery of tests/test_calibrate.py reaches, and the issue's joint fit (alpha 10, fur
    albedo x 0.7) and its control (alpha only, albedo held at x 0.7), against a ground truth at alpha 40."""
    from furprt.groundtruth.render import render_groundtruth
    from furprt.reports.calibrate import calibrate, loss_terms, method_image
    mcfg, kw = {"samples": cfg["samples"]}, dict(groups=cfg["groups"], seed=0)
    truth = _scene(cfg, values={"fur.alpha": cfg["alpha"]})
    gt = render_groundtruth(truth, "direct", cfg["spp"], 0)
    m, v, mask = method_image(truth, mcfg, **kw)
    L, se = loss_terms(m, v, gt.mean, gt.variance, mask)
    dark = {"materials.fur_albedo": [0.7 * x for x in truth.materials.fur_albedo]}
    rows = [{"case": "at the true values (no fit)", "values": {"fur.alpha": cfg["alpha"]}, "loss": L, "loss_se": se}]
    for case, fit, ov in (("alpha only, albedos true", "fur.alpha", {}),
                          ("alpha + fur albedo, albedo x0.7 (the issue's)", "fur.alpha,materials.fur_albedo", dark),
                          ("alpha only, albedo held at x0.7 (the issue's control)", "fur.alpha", dark)):
        c = calibrate(_scene(cfg, values=dict({"fur.alpha": 10.0}, **ov)), fit, reference=(gt.mean, gt.variance),
                      steps=cfg["steps"], lr=cfg["lr"], config=mcfg, **kw)
        rows.append({"case": case, "values": c.values, "loss": c.loss[-1], "loss_se": c.loss_se[-1],
                     "steps_run": len(c.loss) - 1, "converged": c.converged})
    for r in rows:
        r["config"] = "paper"
    well = [dict(r, config="well posed") for r in well_posed_recovery(WELL_POSED, bandlimited_light())]
    return {"settings": cfg, "rows": rows + well, "true_fur_albedo": list(truth.materials.fur_albedo),
            "well_posed": WELL_POSED, "well_posed_views": dict(WELL_POSED_VIEWS), "big_plane": BIG_PLANE}


#: the second camera of the two-view fit: grazing (about 12 degrees above the plane), same target
GRAZING = {"camera.origin": [0.0, 0.45, 2.2]}
#: the loss surface: alpha x (root fur albedo / the true one), one view, the recovery's settings
SURFACE = {"alpha": [10, 15, 20, 26.6, 33, 40, 50, 60], "albedo_scale": [0.3, 0.4, 0.5, 0.7, 0.85, 1.0, 1.2]}


def surface(cfg=RECOVERY, grid=SURFACE, views=(("the scene's camera", {}), ("grazing camera", GRAZING))) -> dict:
    """The loss (floor 0, with its SE) of the method against the ground truth at alpha 40 over a grid of
    alpha x root-albedo scale, each view alone: is there a valley (a degenerate direction) and where."""
    from furprt.groundtruth.render import render_groundtruth
    from furprt.reports.calibrate import loss_terms, method_image
    mcfg, kw = {"samples": cfg["samples"]}, dict(groups=cfg["groups"], seed=0)
    out = {"settings": cfg, "grid": grid, "views": {}}
    for name, ov in views:
        truth = _scene(cfg, values=dict(ov, **{"fur.alpha": cfg["alpha"]}))
        gt = render_groundtruth(truth, "direct", cfg["spp"], 0)
        alb, mask = np.asarray(truth.materials.fur_albedo), method_image(truth, mcfg, **kw)[2]
        L = []
        for a in grid["alpha"]:
            row = []
            for k in grid["albedo_scale"]:
                m, v, _ = method_image(_scene(cfg, values=dict(ov, **{"fur.alpha": a, "materials.fur_albedo":
                                                                      (alb * k).tolist()})), mcfg, **kw)
                row.append(list(loss_terms(m, v, gt.mean, gt.variance, mask)))
            L.append(row)
        out["views"][name] = L
    return out


def surface_markdown(doc) -> str:
    """The loss surface as one table per view (loss / its SE; the row minimum in bold): the well-posed
    configuration's first (when measured), then the paper configuration's."""
    lines = []
    if doc.get("well_posed"):
        wp, w = doc["well_posed"], doc["well_posed"]["settings"]
        lines += ["Well posed (every approximation off):", ""] + _surface_tables(wp) + [
            f"_plane-121 made large (size {BIG_PLANE['mesh.size']:g}) at {w['resolution']}x{w['resolution']} under a "
            f"light 3 SH bands hold exactly, ground truth (direct) at alpha {w['alpha']:g} with the true albedos, "
            f"{w['spp']} spp; the method with per-point transfer, every layer, planar tau, {w['groups']} view groups of "
            f"{w['pixel_samples']} sub-pixel samples, {w['samples']} directions; object pixels, all channels_", "",
            "Paper configuration (the scene's settings, for contrast):", ""]
    return "\n".join(lines + _surface_tables(doc) + [_surface_caption(doc)])


def _surface_tables(doc) -> list:
    """One markdown table per view of a surface document."""
    g, lines = doc["grid"], []
    for name, L in doc["views"].items():
        lines += [f"{name}: loss x 1e5 (floor 0; SE about {np.median([[c[1] for c in r] for r in L]) * 1e5:.1f})", "",
                  "| alpha \\ root albedo x | " + " | ".join(f"{k:g}" for k in g["albedo_scale"]) + " |",
                  "|---" * (len(g["albedo_scale"]) + 1) + "|"]
        for a, r in zip(g["alpha"], L):
            best = int(np.argmin([c[0] for c in r]))
            lines.append(f"| {a:g} | " + " | ".join((f"**{c[0] * 1e5:.2f}**" if i == best else f"{c[0] * 1e5:.2f}")
                                                     for i, c in enumerate(r)) + " |")
        lines.append("")
    return lines


def _surface_caption(doc) -> str:
    st = doc["settings"]
    return (f"_plane-121 at {st['resolution']}x{st['resolution']}, ground truth (direct) at alpha {st['alpha']:g} "
                 f"with the true albedos, {st['spp']} spp; the method {st['groups']} view groups, {st['samples']} "
                 f"directions; object pixels (method coverage > 0 at the truth), all channels; `{doc['command']}` — "
                 f"commit {doc['commit']}, {doc['date']}; {doc['time_s']} s_")


def recovery_markdown(doc) -> str:
    """The recovery table (values reached, loss against the method's floor at the true values)."""
    fmt = lambda v: "(" + ", ".join(f"{x:.3f}" for x in v) + ")" if isinstance(v, list) else f"{v:.2f}"
    lines = ["| method | start: alpha 10 | alpha reached | fur albedo (root) reached | max abs albedo error | "
             "loss ± SE (floor 0) |", "|---|---|---|---|---|---|"]
    for r in doc["rows"]:
        alb = r["values"].get("materials.fur_albedo")
        err = f"{np.abs(np.subtract(alb, doc['true_fur_albedo'])).max():.4f}" if alb else "-"
        lines.append(f"| {r.get('config', 'paper')} | {r['case'].replace('well posed: ', '').replace('well posed, ', '')} "
                     f"| {fmt(r['values']['fur.alpha'])} | {fmt(alb) if alb else 'as held'} | {err} "
                     f"| {r['loss']:.3g} ± {r['loss_se']:.2g} ({r['loss'] / r['loss_se']:.1f} SE) |")
    st, w = doc["settings"], doc["well_posed"]
    lines += ["", f"_Paper rows: plane-121 at {st['resolution']}x{st['resolution']}, its map, ground truth (direct) at "
              f"alpha {st['alpha']:g}, {st['spp']} spp; the method at the scene's settings (vertex transfer, 6 layers, "
              f"polynomial, 4 SH bands) with {st['groups']} view groups, {st['samples']} directions; {st['steps']} Adam "
              f"steps at most, lr {st['lr']} x 0.93^k, both parameters moved by Adam. Well-posed rows: plane-121 made "
              f"large (size {doc['big_plane']['mesh.size']:g}) at {w['resolution']}x{w['resolution']} under a light "
              f"3 SH bands hold exactly, ground truth (direct) at alpha {w['alpha']:g}, {w['spp']} spp, both cameras "
              f"({', '.join(doc['well_posed_views'])}; losses summed, SEs in quadrature); the method with per-point "
              f"transfer, every layer, planar tau (exact there), {w['groups']} view groups of {w['pixel_samples']} "
              f"sub-pixel samples, {w['samples']} directions; albedos solved at each iterate, Adam on alpha, "
              f"{w['steps']} steps, lr {w['lr']} cosine. True root albedo {fmt(doc['true_fur_albedo'])}; loss over "
              f"object pixels (method coverage > 0), all channels, floor 0; "
              f"`{doc['command']}` — commit {doc['commit']}, {doc['date']}; {doc['time_s']} s_"]
    return "\n".join(lines)


def markdown(doc) -> str:
    """The README block: the errors before and after calibration under both maps."""
    f = lambda p: f"{p[0]:.4f} ± {p[1]:.4f}"
    cal = doc["calibration"]
    fmt = lambda v: "(" + ", ".join(f"{x:.3f}" for x in v) + ")" if isinstance(v, list) else f"{v:.2f}"
    lines = [f"Fitted against `full` under kerner-parking-lot: " +
             "; ".join(f"`{k}` {fmt(cal['start'][k])} -> {fmt(cal['values'][k])}" for k in doc["fit"]) +
             f" ({cal['steps_run']} Adam steps, {'converged' if cal['converged'] else 'not converged'}).", "",
             "| map | method vs `direct` | method vs `full`, scene values | method vs `full`, calibrated "
             "| `full` vs `direct` | MSE vs `full` absorbed |", "|---|---|---|---|---|---|"]
    for r in doc["maps"].values():
        lines.append(f"| {r['map']} | {f(r['before_vs_direct'])} | {f(r['before_vs_full'])} | {f(r['after_vs_full'])} "
                     f"| {f(r['full_vs_direct'])} | {100 * r['absorbed']:.0f} % |")
    if doc.get("bounces"):
        first, b = doc["maps"]["first"], {r["bounces"]: r["vs_full"] for r in doc["bounces"]}
        lines += ["", "Against `full` under kerner-parking-lot, same pixels and size (the calibration against one bounce "
                  "pass):", "", "| method | RMSE vs `full` |", "|---|---|",
                  f"| (a) N = 0, scene values (calibrate's program) | {f(first['before_vs_full'])} |",
                  f"| (b) N = 0, calibrated alpha + fur albedo | {f(first['after_vs_full'])} |",
                  f"| (c) N = 1, scene values (`precompute(scene, bounces=1)`, view set, bake, relight) | {f(b[1])} |",
                  f"| N = 0 through the same pipeline as (c), for comparison | {f(b[0])} |"]
    st = doc["settings"]
    lines += ["", f"_{st['resolution']}x{st['resolution']} pixels, ground truths {st['spp']} spp, the method "
              f"{st['groups']} view groups, {st['samples']} directions, {st['sh_bands']} SH bands; {doc['metric']}; "
              f"{doc['region']}; `{doc['command']}` — commit {doc['commit']}, {doc['date']}, {doc['machine']}, "
              f"load average at start {', '.join(map(str, doc.get('load_average_at_start', [])))}; "
              f"{doc['time_s']} s_"]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller images and fewer samples")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"), help="folder for calibration.{json,md}")
    ap.add_argument("--readme", help="replace this README's figures:calibration block with the table")
    ap.add_argument("--recovery", action="store_true", help="only the recovery part (calibration-recovery.{json,md}, "
                                                            "README block figures:calibration-recovery)")
    ap.add_argument("--surface", action="store_true", help="only the loss surface over alpha x albedo "
                                                           "(calibration-surface.{json,md}, block figures:calibration-surface)")
    a = ap.parse_args(argv)
    from furprt.io import atomic_write_text
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.surface:
        t0 = time.perf_counter()
        doc = surface()
        doc["well_posed"] = dict(well_posed_surface(WELL_POSED, bandlimited_light()), settings=WELL_POSED)
        doc.update(run_info("python studies/calibration.py --surface"), time_s=round(time.perf_counter() - t0, 1))
        atomic_write_text(out / "calibration-surface.json", json.dumps(doc, indent=1))
        atomic_write_text(out / "calibration-surface.md", surface_markdown(doc) + "\n")
        print(surface_markdown(doc))
        if a.readme:
            readme_block(Path(a.readme), surface_markdown(doc), "calibration-surface")
        return 0
    if a.recovery:
        t0 = time.perf_counter()
        doc = recovery()
        doc.update(run_info("python studies/calibration.py --recovery"), time_s=round(time.perf_counter() - t0, 1))
        atomic_write_text(out / "calibration-recovery.json", json.dumps(doc, indent=1))
        atomic_write_text(out / "calibration-recovery.md", recovery_markdown(doc) + "\n")
        print(recovery_markdown(doc))
        if a.readme:
            readme_block(Path(a.readme), recovery_markdown(doc), "calibration-recovery")
        return 0
    info = run_info("python studies/calibration.py" + (" --quick" if a.quick else ""))
    doc = measure(QUICK if a.quick else SETTINGS, progress=True)
    doc.update(info)
    atomic_write_text(out / "calibration.json", json.dumps(doc, indent=1))
    atomic_write_text(out / "calibration.md", markdown(doc) + "\n")
    print(markdown(doc))
    if a.readme:
        readme_block(Path(a.readme), markdown(doc), "calibration")
    return 0


if __name__ == "__main__":
    sys.exit(main())
