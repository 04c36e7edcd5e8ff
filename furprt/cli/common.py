"""What every ``furprt`` command shares: its common options, the scene and output arguments,
``--set`` overrides, and the summary it prints (``--json`` or text). The commands' modules
(``furprt.cli.render``, ``study``, ...) import this module, never the package's ``__init__``
(which imports them: no circle).
"""
from __future__ import annotations

import argparse
import inspect
import json
import math
import os
import sys

from ..errors import ParameterError

__all__ = ["command_parser", "method_settings_args", "method_config", "scene_args", "common_args", "load_scene_args", "emit", "json_safe", "warn_data_dir", "out_arg", "resolution_arg",
           "parse_resolution", "overrides_of", "check_override_keys"]


def _version() -> str:
    from .. import __version__
    return f"furprt {__version__}"


def command_parser(sub, name: str, fn, *, help: str) -> argparse.ArgumentParser:
    """Add the subcommand ``name`` that runs ``fn``; its ``--help`` description is ``fn``'s docstring
    (the text above its Parameters section, without the reST markup), so that it is written once.

    Parameters
    ----------
    sub : the subparsers (``ArgumentParser.add_subparsers()``).
    name : the command's name.
    fn : the handler, ``fn(args) -> int``.
    help : the one line of ``furprt --help``.

    Returns
    -------
    argparse.ArgumentParser
        The command's parser (its ``fn`` default set), to add arguments to.

    Examples
    --------
    >>> def cmd_x(args):
    ...     '''``furprt x``: does x.
    ...
    ...     Parameters
    ...     ----------
    ...     args : argparse.Namespace
    ...     '''
    >>> p = command_parser(argparse.ArgumentParser().add_subparsers(), "x", cmd_x, help="x")
    >>> p.description, p.get_default("fn") is cmd_x
    ("'furprt x': does x.", True)
    """
    doc = (inspect.getdoc(fn) or "").split("\nParameters\n")[0].strip()
    p = sub.add_parser(name, help=help, description=doc.replace("``", "'"))
    p.set_defaults(fn=fn)
    return p


def common_args(p: argparse.ArgumentParser, *, quiet: bool = True):
    """``--json``, ``--version`` (and ``--quiet``) on a (sub)command.

    Parameters
    ----------
    p : argparse.ArgumentParser
    quiet : bool
        Also ``--quiet`` (no progress bars).
    """
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout (errors too)")
    if quiet:
        p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--version", action="version", version=_version())


def scene_args(p: argparse.ArgumentParser, *, many: bool = False):
    """SCENE, ``--set``, ``--envmap``, ``--mesh``, plus :func:`common_args`.

    Parameters
    ----------
    p : argparse.ArgumentParser
    many : bool
        One or more scenes (``study``) instead of one.
    """
    if many:
        p.add_argument("scene", nargs="+", help="scene names (see `furprt scenes`) or paths to TOML files")
    else:
        p.add_argument("scene", help="scene name (see `furprt scenes`) or path to a TOML file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scene value (repeatable); VALUE is TOML, strings may be bare: "
                        "--set fur.alpha=20 --set camera.resolution=[32,32] --set fur.pattern=uniform")
    p.add_argument("--envmap", metavar="PATH_OR_KEY",
                   help="shortcut for --set lighting.kind=envmap --set lighting.path=PATH_OR_KEY")
    p.add_argument("--mesh", metavar="PATH_OR_KEY", help="shortcut for --set mesh.kind=file --set mesh.path=PATH_OR_KEY")
    common_args(p)


def out_arg(p: argparse.ArgumentParser, *, metavar: str, help: str, folder: bool, default="out",
            dest: str = "output"):
    """``-o/--out``: the one spelling of a command's output (file or folder). The old long
    spelling ``--output`` still works (a hidden alias, for scripts).

    Parameters
    ----------
    p : the (sub)command's parser.
    metavar, help : as for ``add_argument``.
    folder : whether the output is a folder (else a file, written with siblings in its folder).
    default : the folder written when the option is not given (or ``f(args)`` giving it).
    dest : the attribute of the parsed arguments.

    The command's ``writes`` default lists the output, which :func:`main` checks for
    writability before the command does any work.
    """
    p.add_argument("-o", "--out", dest=dest, metavar=metavar, help=help)
    p.add_argument("--output", dest=dest, metavar=metavar, help=argparse.SUPPRESS)

    def writes(args):
        v = getattr(args, dest)
        if v:
            return [(v, folder, "-o/--out")]
        return [(default(args) if callable(default) else default, True, "output folder")]
    p.set_defaults(writes=writes)


def parse_resolution(text):
    """The one parser of ``--resolution WxH``: ``'32x24'`` -> ``[32, 24]`` (None -> None).

    Parameters
    ----------
    text : str or None
        ``WxH`` with sizes in 1..8192.

    Returns
    -------
    list of int or None
        ``[W, H]``, the value of ``camera.resolution``.

    Raises
    ------
    ParameterError
        Not of the form WxH, or a size out of range (exit 2).

    Examples
    --------
    >>> parse_resolution("32x24"), parse_resolution(None)
    ([32, 24], None)
    """
    if not text:
        return None
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        eg = text.replace(",", "x") if "," in text else "256x256"
        raise ParameterError(f"--resolution {text!r}: expected WxH, e.g. {eg}") from None
    if not (1 <= w <= 8192 and 1 <= h <= 8192):
        raise ParameterError(f"--resolution {text!r}: expected sizes in 1..8192")
    return [w, h]


def resolution_arg(p: argparse.ArgumentParser, *, dest: str = "resolution"):
    """``--resolution WxH`` (parsed by :func:`parse_resolution`, it sets ``camera.resolution``).

    Parameters
    ----------
    p : argparse.ArgumentParser
    dest : str
        The attribute of the parsed arguments.
    """
    p.add_argument("--resolution", dest=dest, metavar="WxH",
                   help="image size, sets camera.resolution (default: the scene's camera)")


def overrides_of(args) -> dict:
    """The scene overrides of ``--set``, ``--envmap`` and ``--mesh`` as a dict.

    A file path given for a data field (``--mesh own.obj``, ``--set lighting.path=x.exr``) is
    made absolute here, relative to the working folder, so the overrides a study records
    still name the same file when it is resumed or reported from another folder; a registry
    key stays a key.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed by a parser with :func:`scene_args`.

    Returns
    -------
    dict
        ``{'section.key': value}``.

    Examples
    --------
    >>> from furprt.cli import build_parser
    >>> a = build_parser().parse_args(["gt", "sphere", "--set", "fur.alpha=5", "--resolution", "8x8"])
    >>> overrides_of(a)
    {'fur.alpha': 5, 'camera.resolution': [8, 8]}
    """
    from ..data import is_key
    from ..model.spec import SCHEMA, parse_override
    ov = dict(parse_override(o) for o in args.overrides)
    if getattr(args, "envmap", None):
        ov["lighting.kind"] = "envmap"
        ov["lighting.path"] = args.envmap
    if getattr(args, "mesh", None):
        ov["mesh.kind"] = "file"
        ov["mesh.path"] = args.mesh
    if getattr(args, "scene_resolution", None):    # gt, render: --resolution is camera.resolution
        ov["camera.resolution"] = parse_resolution(args.scene_resolution)
    for k, v in ov.items():
        sec, _, key = k.partition(".")
        f = SCHEMA.get(sec, {}).get(key)
        if f is not None and f.kind == "data" and isinstance(v, str) and v and not is_key(v):
            ov[k] = os.path.abspath(os.path.expanduser(v))     # absolute, as the user spelled it (links kept)
    return ov


def load_scene_args(args, name=None):
    """The scene of ``args`` (or ``name``) with the command line's overrides applied; an override
    of a key the running command does not read is refused.

    Parameters
    ----------
    args : argparse.Namespace
    name : str, optional
        A scene instead of ``args.scene``.

    Returns
    -------
    furprt.model.spec.Scene

    Examples
    --------
    >>> from furprt.cli import build_parser
    >>> load_scene_args(build_parser().parse_args(["gt", "sphere", "--set", "fur.alpha=5"])).fur.alpha
    5.0
    """
    from ..model.spec import load_scene
    ov = overrides_of(args)
    scene = load_scene(name or args.scene, ov)
    check_override_keys(args, ov, scene)
    return scene


def check_override_keys(args, ov: dict, scene=None) -> None:
    """Refuse ``--set`` keys the running command does not read (:func:`furprt.cli.scene_keys.check_overrides_read`).

    Parameters
    ----------
    args : argparse.Namespace
    ov : dict
        The overrides (:func:`overrides_of`).
    scene : furprt.model.spec.Scene, optional
        Its ``prt.transfer_at`` decides what ``render`` reads when no flag does.
    """
    from .scene_keys import check_overrides_read
    mode = (getattr(args, "transfer_at", None) or ov.get("prt.transfer_at")
            or (scene.prt.transfer_at if scene is not None else "vertices"))
    nb = getattr(args, "bounces", None)
    nb = nb if nb is not None else ov.get("prt.bounces", scene.prt.bounces if scene is not None else 0)
    check_overrides_read(args.command, ov, transfer_at=mode, bounces=int(nb) if isinstance(nb, int) else 0)


def warn_data_dir(problem: str | None) -> None:
    """A listing reports an unusable ``FURPRT_DATA`` on stderr and goes on (a command that needs
    a data file fails on it, exit 2).

    Parameters
    ----------
    problem : str or None
        What is wrong with ``FURPRT_DATA`` (None: nothing, no output).
    """
    if problem:
        print(f"furprt: warning: {problem}", file=sys.stderr)


def emit(args, summary, human: str):
    """Print ``summary`` as JSON under ``--json``, else the human-readable text.

    Parameters
    ----------
    args : argparse.Namespace
    summary : Any
        JSON-able (sorted keys; other objects as ``str``).
    human : str
    """
    if getattr(args, "json", False):
        print(json.dumps(json_safe(summary), indent=2, sort_keys=True, default=str, allow_nan=False))
    else:
        print(human)


def json_safe(value):
    """``value`` with every non-finite float as ``None`` and numpy scalars and arrays as Python values.

    Strict JSON has no NaN or Infinity (``json.dumps`` would write tokens other parsers refuse), so a
    figure that is not a number (an undefined ratio, an infinite bound) is written as ``null``.

    Parameters
    ----------
    value : Any
        Nested dicts, lists and tuples of JSON-able values, numpy scalars or arrays.

    Returns
    -------
    Any
        The same structure, strictly JSON-able (other objects are left for ``default=str``).

    Examples
    --------
    >>> json_safe({"a": float("inf"), "b": [1.5, float("nan")]})
    {'a': None, 'b': [1.5, None]}
    """
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "tolist") and type(value).__module__ == "numpy":
        return json_safe(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


#: The method's settings of :func:`method_settings_args` (``method_settings``' names), with their type and help.
_METHOD_SETTINGS = (("sh_bands", int, "SH bands"), ("samples", int, "transfer directions per point"),
                    ("tau", str, "traced or planar"), ("transfer_at", str, "vertices or points"),
                    ("subset", str, "layer subset, e.g. 1,4,7,10,13,16 or all"),
                    ("poly_order", int, "layer polynomial order (-1: none)"),
                    ("pixel_samples", int, "sub-pixel samples per view, prt.pixel_samples (1..4096)"))


def method_settings_args(p) -> None:
    """Add the method's settings (``--sh-bands``, ``--samples``, ``--tau``, ``--transfer-at``, ``--subset``,
    ``--poly-order``, ``--pixel-samples``; each defaults to the scene's) to the parser ``p`` of ``gradcheck``
    and ``calibrate``; :func:`method_config` reads them back.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The command's parser.
    """
    for k, kind, h in _METHOD_SETTINGS:
        p.add_argument("--" + k.replace("_", "-"), dest=k, type=kind, help=f"the method's {h} (default: the scene's)")


def method_config(args) -> dict:
    """The method's settings given on the command line (:func:`method_settings_args`), as the ``config``
    of :func:`furprt.method.derivative.method_settings` (those not given are left to the scene).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed by a parser with :func:`method_settings_args`.

    Returns
    -------
    dict
        Setting -> value, e.g. ``{'sh_bands': 3, 'pixel_samples': 16}``.

    Raises
    ------
    ParameterError
        ``--pixel-samples`` < 1 (exit 2).

    Examples
    --------
    >>> method_config(argparse.Namespace(sh_bands=3, samples=None, tau=None, transfer_at=None, subset=None,
    ...                                  poly_order=None, pixel_samples=16))
    {'sh_bands': 3, 'pixel_samples': 16}
    """
    from ..model.spec.schema import SCHEMA
    ps, hi = getattr(args, "pixel_samples", None), SCHEMA["prt"]["pixel_samples"].hi   # (the scene key's range)
    if ps is not None and not 1 <= ps <= hi:
        raise ParameterError(f"--pixel-samples {ps}: expected an integer 1..{hi} (the method's sub-pixel samples per "
                             f"view, prt.pixel_samples)")
    return {k: getattr(args, k) for k, _, _ in _METHOD_SETTINGS if getattr(args, k, None) is not None}
