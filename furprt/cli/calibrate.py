"""``furprt calibrate SCENE --fit fur.alpha,materials.fur_albedo [...]``: fit the method's parameters to
the ground truth (or a given image) by gradient descent, into a results folder ``furprt report`` shows."""
from __future__ import annotations

from pathlib import Path

from .common import emit, method_config, method_settings_args, out_arg, overrides_of, parse_resolution, resolution_arg, scene_args

__all__ = ["add_commands", "parse_betas", "parse_start", "view_scenes"]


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
    if args.view and args.reference:
        raise InputError(f"--view {args.view[0]!r} with --reference {args.reference}: a view is fitted to its own "
                         f"ground truth (--against), which a given image is not; give one or the other")
    scene = load_scene(args.scene, overrides_of(args))
    res = parse_resolution(args.resolution)
    betas, start = parse_betas(args.betas), parse_start(args.start)
    targets = [(s, None) for s in view_scenes(scene, args.view, args.fit)]
    ref = load_reference(args.reference, args.reference_variance) if args.reference else None
    c = calibrate(scene, args.fit, against=args.against, reference=ref, steps=args.steps, lr=args.lr, decay=args.decay,
                  seed=args.seed, config=method_config(args), spp=args.spp, groups=args.groups, resolution=res,
                  progress=not args.quiet, targets=targets, schedule=args.schedule, solve_albedos=args.solve_albedos,
                  betas=betas, start=start)
    c.meta["views"] = list(args.view)
    out = Path(args.output or "out/calibrate")
    written = write_calibration(out, c)
    written["html"] = str(atomic_write_text(out / "calibration.html", "<!doctype html><meta charset=utf-8><title>"
                                            f"calibrate {scene.name}</title>{calibration_page(out)}"))
    s = c.summary()
    fmt = lambda v: ", ".join(f"{x:.4g}" for x in v) if isinstance(v, list) else f"{v:.4g}"
    text = "\n".join([f"{k}: {fmt(c.start[k])} -> {fmt(c.values[k])}" for k in c.fit] +
                     [f"loss {s['loss_start']:.3g} -> {s['loss_final']:.3g} +- {s['loss_final_se']:.2g} (floor 0; "
                      f"{s['n_pixels']} object pixels, {1 + len(targets)} target(s)) after {s['steps_run']} steps, "
                      f"{'converged' if c.converged else 'not converged'}; written to {out}"])
    emit(args, {"scene": scene.name, "fit": list(c.fit), "values": c.values, "start": c.start,
                "loss_final": s["loss_final"], "loss_final_se": s["loss_final_se"], "converged": c.converged,
                "steps_run": s["steps_run"], "targets": 1 + len(targets), "written": written}, text)
    return 0


def parse_betas(text: str) -> tuple:
    """``--betas B1,B2``: Adam's two betas, each in [0, 1).

    Parameters
    ----------
    text : str
        ``'0.5,0.5'``.

    Returns
    -------
    (float, float)

    Raises
    ------
    ParameterError
        Not two comma-separated numbers, or one outside [0, 1) (exit 2).

    Examples
    --------
    >>> parse_betas("0.5,0.5")
    (0.5, 0.5)
    """
    from ..errors import ParameterError
    try:
        b = tuple(float(x) for x in str(text).split(","))
    except ValueError:
        b = ()
    if len(b) != 2:
        raise ParameterError(f"--betas {text!r}: expected two numbers B1,B2, each in [0, 1), e.g. 0.5,0.5")
    for x in b:
        if not 0 <= x < 1:
            raise ParameterError(f"--betas {text!r}: {x:g} is outside [0, 1) (each of Adam's betas is in [0, 1))")
    return b


def parse_start(items) -> dict:
    """``--start KEY=VALUE`` (repeatable): the fit's start values, ``--set``'s syntax (VALUE is TOML).

    Parameters
    ----------
    items : list of str

    Returns
    -------
    dict
        Parameter -> value (checked against the fitted parameters and their ranges by ``calibrate``).

    Raises
    ------
    SpecError
        An item without ``=``, or a key named twice (exit 2).

    Examples
    --------
    >>> parse_start(["fur.alpha=10", "materials.fur_albedo=[0.3, 0.2, 0.1]"])
    {'fur.alpha': 10, 'materials.fur_albedo': [0.3, 0.2, 0.1]}
    """
    from ..errors import SpecError
    from ..model.spec import parse_override
    out = {}
    for t in items or ():
        if "=" not in t:
            raise SpecError(f"--start {t!r}: expected KEY=VALUE, e.g. --start fur.alpha=10")
        k, v = parse_override(t)
        if k in out:
            raise SpecError(f"--start {t!r}: {k} named twice")
        out[k] = v
    return out


def view_scenes(scene, views, fit) -> list:
    """``--view 'SECTION.KEY=VALUE[;...]'`` (repeatable): each a variant of ``scene`` (another camera, another
    light) fitted together with it, to its own ground truth: calibrate's ``targets``.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
        The scene with ``--set`` applied (the ground truth's values; ``--start`` is calibrate's).
    views : list of str
        The ``--view`` arguments.
    fit : str
        ``--fit`` (a view may not set a fitted parameter: its value there would be ignored).

    Returns
    -------
    list of furprt.model.spec.Scene

    Raises
    ------
    SpecError
        An empty view, an item without ``=``, a key that is not a scene key or named twice, a value out of
        range (exit 2).
    ParameterError
        A fitted parameter set in a view (exit 2).

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> [s.camera.origin for s in view_scenes(load_scene("plane-121"), ["camera.origin=[0.0,2.2,0.3]"], "fur.alpha")]
    [[0.0, 2.2, 0.3]]
    """
    from ..errors import ParameterError, SpecError
    from ..model.spec import SCHEMA, parse_override
    fitted = {k.strip() for k in str(fit).split(",")}
    out = []
    for text in views or ():
        items = [t for t in text.split(";") if t.strip()]
        if not items:
            raise SpecError(f"--view {text!r}: empty; expected SECTION.KEY=VALUE[;SECTION.KEY=VALUE...]")
        pairs = [parse_override(t) for t in items]
        ov = dict(pairs)
        if len(ov) < len(pairs):
            twice = sorted({k for k, _ in pairs if [q for q, _ in pairs].count(k) > 1})
            raise SpecError(f"--view {text!r}: {', '.join(twice)} named twice; expected each key once per view")
        for k in ov:
            sec, _, key = k.partition(".")
            if key not in SCHEMA.get(sec, {}):
                valid = f"valid keys in [{sec}]: {', '.join(SCHEMA[sec])}" if sec in SCHEMA else \
                    f"valid sections: {', '.join(SCHEMA)}"
                raise SpecError(f"--view {text!r}: {k!r} is not a scene key; {valid}")
            if k in fitted:
                raise ParameterError(f"--view {text!r}: {k} is fitted (--fit), so its value in a view would be "
                                     f"ignored; set its start with --start, its true value with --set")
        try:
            out.append(scene.with_overrides(ov))
        except SpecError as e:
            raise SpecError(f"--view {text!r}: {e}") from None
    return out


def add_commands(sub):
    """Add ``calibrate`` (its --fit, --against, --reference and the optimiser's settings) to ``sub``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers()`` returned.
    """
    p = sub.add_parser("calibrate", help="fit the method's parameters to the ground truth by gradients",
                       description="Fit the method's parameters (the scene's values are the start, unless --start "
                                   "gives them) to the scene's own ground truth (--against direct or full; with "
                                   "--view, several variants' ground truths at once) or to a given image (--reference) "
                                   "by Adam (mi.ad.Adam) on gradients taken in reverse mode through the method's "
                                   "bake and relight. The loss is the mean over the object pixels (method coverage "
                                   "> 0) and channels of (m - g)^2 - var_m - var_g (noise floor 0); the fit stops "
                                   "when it is within 1 SE of 0 at two steps, or after --steps (--schedule cosine: "
                                   "every step run). Writes "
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
    p.add_argument("--schedule", choices=("exponential", "cosine"), default="exponential",
                   help="the learning rate of step k of --steps: exponential, lr * decay^k, stopping once the loss "
                        "is within 1 SE of 0 at two steps (default); cosine, lr * (1 + cos(pi k / steps)) / 2, every "
                        "step run (--decay unused)")
    p.add_argument("--solve-albedos", action="store_true",
                   help="solve the fitted albedos by linear least squares at every iterate (variable projection) "
                        "and let Adam move the other fitted parameters (at least one, not lighting.scale)")
    p.add_argument("--betas", default="0.9,0.999", metavar="B1,B2",
                   help="Adam's beta_1 (momentum) and beta_2 (gradient-size memory), each in [0, 1) "
                        "(default 0.9,0.999; the well-posed recovery: 0.5,0.5)")
    p.add_argument("--start", action="append", default=[], metavar="KEY=VALUE",
                   help="start a fitted parameter here instead of at the scene's value (repeatable; VALUE is TOML, "
                        "as for --set); the ground truth stays at the scene's values (--set), so "
                        "--set fur.alpha=40 --start fur.alpha=10 fits from 10 to a ground truth at 40")
    p.add_argument("--view", action="append", default=[], metavar="SECTION.KEY=VALUE[;...]",
                   help="one more target fitted together with the scene (repeatable): the scene with these "
                        "overrides (e.g. 'camera.origin=[0.0,2.2,0.3]' or 'lighting.path=other.exr'), against its "
                        "own ground truth (--against); the losses are summed, their SEs in quadrature; not with "
                        "--reference, and not setting a fitted parameter")
    method_settings_args(p)
    resolution_arg(p)
    out_arg(p, metavar="DIR", help="output folder (default out/calibrate)", folder=True, default="out/calibrate")
    p.set_defaults(fn=cmd_calibrate)
