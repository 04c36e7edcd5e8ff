"""``furprt gradcheck SCENE --param fur.alpha [...]``: the method's derivative image against the
ground truth's (noise-aware figures, EXRs, a report section)."""
from __future__ import annotations

from pathlib import Path

from .common import command_parser, emit, method_config, method_settings_args, out_arg, overrides_of, parse_resolution, resolution_arg, scene_args

__all__ = ["add_commands"]


def cmd_gradcheck(args):
    """``furprt gradcheck SCENE --param NAME``: the method's derivative images against the ground truth's.

    Per pixel over the object pixels (method coverage > 0), the method's derivative of its relit image
    (Dr.Jit forward AD, variance over view groups) against the ground truth's derivative of its direct
    (or full) image (forward AD through the furprt integrator with detached selection probabilities, or
    CRN central differences), with noise-aware figures: z of the mean difference, z of the excess
    squared error, sign agreement where the ground truth is significant, relative L2 error and cosine
    similarity with their standard errors. Writes EXRs of both derivatives, their variances and their
    difference, gradcheck.json and gradcheck.html (the report section with the maps) per parameter.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``furprt gradcheck --help``).

    Returns
    -------
    int
        0, or 1 with ``--strict`` where a parameter's derivatives disagree; bad input raises a
        FurprtError (exit 2).
    """
    from ..io import atomic_write_text
    from ..model.spec import load_scene
    from ..reports.gradcheck import derivative_pngs, gradcheck, gradcheck_section, write_gradcheck
    scene = load_scene(args.scene, overrides_of(args))
    res = parse_resolution(args.resolution)
    out = Path(args.output or "out/gradcheck")
    config = method_config(args)
    results, text = [], []
    for prm in args.param:
        r, md, gd = gradcheck(scene, prm, config, mode=args.mode, spp=args.spp, groups=args.groups,
                              seed=args.seed, estimator=args.estimator, step=args.step, resolution=res,
                              progress=not args.quiet)
        sub = out / prm.replace("[", "-").replace("]", "")
        r["written"] = write_gradcheck(sub, r, md, gd)
        html = gradcheck_section(r, derivative_pngs(md, gd))
        r["written"]["html"] = str(atomic_write_text(sub / "gradcheck.html", f"<!doctype html><meta charset=utf-8>"
                                                                            f"<title>gradcheck {prm}</title>{html}"))
        results.append(r)
        text.append(f"{prm}: {'agree' if r['agree'] else 'DISAGREE'} (z_mean {r['z_mean']:+.2f}, z_l2 {r['z_l2']:+.2f}); "
                    f"sign agreement {r['sign_agreement']:.3f} +- {r['sign_agreement_se']:.3f} over "
                    f"{r['n_significant']} significant values; rel. L2 error {r['rel_l2']:.3f} +- {r['rel_l2_se']:.3f} "
                    f"(smallest visible {r['detectable_rel_l2']:.3f}); cosine {r['cosine']:.4f} +- "
                    f"{r['cosine_se']:.4f}; {r['n_pixels']} object pixels; written to {sub}")
    emit(args, {"scene": scene.name, "results": results, "agree": all(r["agree"] for r in results)}, "\n".join(text))
    return 0 if all(r["agree"] for r in results) or not args.strict else 1


def add_commands(sub):
    """Add ``gradcheck`` (its --param, the ground truth's and the method's settings) to ``sub``.

    Parameters
    ----------
    sub : what ``ArgumentParser.add_subparsers()`` returned.

    Examples
    --------
    >>> from argparse import ArgumentParser
    >>> parser = ArgumentParser()
    >>> add_commands(parser.add_subparsers())
    >>> parser.parse_args(["gradcheck", "plane-121", "--param", "fur.alpha", "--param", "lighting.scale"]).param
    ['fur.alpha', 'lighting.scale']
    """
    p = command_parser(sub, "gradcheck", cmd_gradcheck, help="the method's derivative images against the ground truth's")
    scene_args(p)
    p.add_argument("--param", action="append", required=True, metavar="NAME",
                   help="fur.alpha, materials.skin_albedo, materials.fur_albedo, materials.fur_albedo_tip, "
                        "lighting.scale or lighting.sh[i] (repeatable)")
    p.add_argument("--mode", default="direct", help="the ground truth's image: direct or full (default direct)")
    p.add_argument("--spp", type=int, default=64, help="ground-truth samples per pixel (default 64)")
    p.add_argument("--groups", type=int, default=8, help="the method's independent view groups (default 8)")
    p.add_argument("--estimator", default="ad", help="ground truth: ad (forward AD, default) or crn (central "
                                                     "differences with common random numbers)")
    p.add_argument("--step", type=float, help="the crn estimator's step (default 2%% of alpha, 0.02 for albedos)")
    p.add_argument("--seed", type=int, default=0, help="seed of both renderers (default 0)")
    method_settings_args(p)
    p.add_argument("--strict", action="store_true", help="exit 1 when a parameter's derivatives disagree")
    resolution_arg(p)
    out_arg(p, metavar="DIR", help="output folder (default out/gradcheck)", folder=True, default="out/gradcheck")
