"""``furprt calibrate SCENE --fit fur.alpha,materials.fur_albedo [...]``: fit the method's parameters to
the ground truth (or a given image) by gradient descent, into a results folder ``furprt report`` shows."""
from __future__ import annotations

from pathlib import Path

from .common import emit, method_settings_args, out_arg, overrides_of, parse_resolution, resolution_arg, scene_args

__all__ = ["add_commands"]


def cmd_calibrate(args):
    """``furprt calibrate SCENE --fit KEYS``: fit the method's parameters to a ground truth by gradients.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``furprt calibrate --help``).

    Returns
    -------
    int or None
        The exit status (None: 0); bad input raises a FurprtError (exit 2).
    """
    from ..errors import InputError
    from ..io import atomic_write_text
    from ..model.spec import load_scene
    from ..reports.calibrate import calibrate, load_reference, write_calibration
    from ..reports.html.calibration import calibration_page
    if args.reference_variance and not args.reference:
        raise InputError(f"--reference-variance {args.reference_variance}: given without --reference MEAN.exr")
    scene = load_scene(args.scene, overrides_of(args))
    res = parse_resolution(args.resolution)
    ref = load_reference(args.reference, args.reference_variance) if args.reference else None
    config = {k: getattr(args, k) for k in ("sh_bands", "samples", "tau", "transfer_at", "subset", "poly_order")
              if getattr(args, k) is not None}
    c = calibrate(scene, args.fit, against=args.against, reference=ref, steps=args.steps, lr=args.lr, decay=args.decay,
                  seed=args.seed,
                  config=config, spp=args.spp, groups=args.groups, resolution=res, progress=not args.quiet)
    out = Path(args.output or "out/calibrate")
    written = write_calibration(out, c)
    written["html"] = str(atomic_write_text(out / "calibration.html", "<!doctype html><meta charset=utf-8><title>"
                                            f"calibrate {scene.name}</title>{calibration_page(out)}"))
    s = c.summary()
    fmt = lambda v: ", ".join(f"{x:.4g}" for x in v) if isinstance(v, list) else f"{v:.4g}"
    text = "\n".join([f"{k}: {fmt(c.start[k])} -> {fmt(c.values[k])}" for k in c.fit] +
                     [f"loss {s['loss_start']:.3g} -> {s['loss_final']:.3g} +- {s['loss_final_se']:.2g} (floor 0; "
                      f"{s['n_pixels']} object pixels) after {s['steps_run']} steps, "
                      f"{'converged' if c.converged else 'not converged'}; written to {out}"])
    emit(args, {"scene": scene.name, "fit": list(c.fit), "values": c.values, "start": c.start,
                "loss_final": s["loss_final"], "loss_final_se": s["loss_final_se"], "converged": c.converged,
                "steps_run": s["steps_run"], "written": written}, text)
    return 0


def add_commands(sub):
    """Add ``calibrate`` (its --fit, --against, --reference and the optimiser's settings) to ``sub``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers()`` returned.
    """
    p = sub.add_parser("calibrate", help="fit the method's parameters to the ground truth by gradients",
                       description="Fit the method's parameters (the scene's values are the start) to the scene's "
                                   "own ground truth (--against direct or full) or to a given image (--reference) "
                                   "by Adam (mi.ad.Adam) on gradients taken in reverse mode through the method's "
                                   "bake and relight. The loss is the mean over the object pixels (method coverage "
                                   "> 0) and channels of (m - g)^2 - var_m - var_g (noise floor 0); the fit stops "
                                   "when it is within 1 SE of 0 at two steps, or after --steps. Writes "
                                   "calibration.json (values, loss curve, trajectory), before/after/reference EXRs "
                                   "and calibration.html; `furprt report DIR` shows the folder.")
    scene_args(p)
    p.add_argument("--fit", required=True, metavar="NAMES",
                   help="comma-separated: fur.alpha, materials.skin_albedo, materials.fur_albedo, "
                        "materials.fur_albedo_tip, lighting.scale")
    p.add_argument("--against", default="direct", help="the ground truth fitted to: direct (default) or full")
    p.add_argument("--reference", metavar="MEAN.exr", help="fit to this image instead (same size as the method's)")
    p.add_argument("--reference-variance", metavar="VAR.exr", help="the variance of its pixel means (default 0)")
    p.add_argument("--steps", type=int, default=40, help="the most Adam steps (default 40; >= 1)")
    p.add_argument("--lr", type=float, default=0.15, help="Adam's learning rate in log alpha / logit albedo / "
                                                          "log scale (default 0.15)")
    p.add_argument("--decay", type=float, default=0.93, help="the rate of step k is lr * decay^k (default 0.93; "
                                                             "in (0, 1])")
    p.add_argument("--spp", type=int, help="ground-truth samples per pixel (default: the scene's)")
    p.add_argument("--groups", type=int, default=4, help="the method's independent view groups (default 4)")
    p.add_argument("--seed", type=int, default=0, help="seed of both renderers (default 0)")
    method_settings_args(p)
    resolution_arg(p)
    out_arg(p, metavar="DIR", help="output folder (default out/calibrate)", folder=True, default="out/calibrate")
    p.set_defaults(fn=cmd_calibrate)
