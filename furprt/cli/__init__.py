"""``furprt`` command line (the library raises; only this package exits).

Every command has ``--help``, ``--version``, ``--json`` (a machine-readable summary on stdout,
and under ``--json`` an error is a JSON object ``{"error", "kind", "hint"}``) and ``--quiet``
(no progress bars). Commands on a scene take SCENE (a built-in name or a TOML path),
``--set SECTION.KEY=VALUE`` overrides (values in TOML) and the shortcuts ``--envmap`` and
``--mesh``; every command that renders takes ``--resolution WxH``; every command that writes
takes ``-o/--out`` (checked for writability before any work).

Exit codes: 0 ok; 1 a bound was exceeded or nothing was found; 2 bad input; 3 a problem of
the environment (no usable LLVM, data missing while offline); 70 an internal error (the
traceback goes to a log file whose path is printed); 130 interrupted.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
import traceback
from pathlib import Path

from ..errors import EXIT_INTERNAL, EXIT_OK, EnvironmentProblem, FurprtError, InputError, ParameterError

__all__ = ["main", "build_parser", "scene_args", "common_args", "load_scene_args", "emit", "warn_data_dir",
           "out_arg", "resolution_arg", "parse_resolution"]


def _version() -> str:
    from .. import __version__
    return f"furprt {__version__}"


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
    check_overrides_read(args.command, ov, transfer_at=mode)


def warn_data_dir(problem: str | None) -> None:
    """A listing reports an unusable ``FURPRT_DATA`` on stderr and goes on (a command that needs
    a data file fails on it, exit 2)."""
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
        print(json.dumps(summary, indent=2, sort_keys=True, default=str))
    else:
        print(human)


class _Parser(argparse.ArgumentParser):
    """argparse, with usage errors as a JSON object when ``--json`` is on the command line."""

    def error(self, message):
        argv = getattr(self, "_furprt_argv", None)
        if "--json" in (sys.argv[1:] if argv is None else argv):
            print(json.dumps({"error": f"{self.prog}: {message}", "kind": "usage",
                              "hint": f"see `{self.prog} --help`"}))
            self.exit(2)
        super().error(message)


def build_parser() -> argparse.ArgumentParser:
    """The ``furprt`` argument parser with every command's subparser.

    Returns
    -------
    argparse.ArgumentParser
        Usage errors exit 2 (a JSON object under ``--json``).

    Examples
    --------
    >>> a = build_parser().parse_args(["gt", "sphere", "--spp", "4"])
    >>> a.command, a.scene, a.spp
    ('gt', 'sphere', 4)
    """
    p = _Parser(prog="furprt", description="Validation harness for real-time fur rendering: shells + PRT "
                "(Dr.Jit) against Mitsuba 3 path-traced ground truth.",
                epilog="exit codes: 0 ok, 1 bound exceeded or nothing found, 2 bad input, 3 environment "
                       "(no usable LLVM, missing data offline), 70 internal error")
    p.add_argument("--version", action="version", version=_version())
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    from . import check, compare, data, gradcheck, render, study
    render.add_commands(sub)
    study.add_commands(sub)
    check.add_commands(sub)
    data.add_commands(sub)
    compare.add_commands(sub)
    gradcheck.add_commands(sub)
    return p


def _check_overrides_early(args) -> None:
    """Refuse ``--set`` keys the command does not read before it does any work."""
    from .scene_keys import SCENE_COMMANDS
    if args.command not in SCENE_COMMANDS:
        return
    ov = overrides_of(args)
    if not ov:
        return
    if args.command == "render" and not getattr(args, "transfer_at", None) and "prt.transfer_at" not in ov:
        load_scene_args(args)            # the scene's own prt.transfer_at decides what render reads
        return
    check_override_keys(args, ov)


def _outputs(args) -> list[tuple[Path, bool, str]]:
    """The outputs the command will write, ``(path, is_folder, flag)``, from its ``writes`` default."""
    fn = getattr(args, "writes", None)
    return [(Path(os.path.abspath(os.path.expanduser(str(p)))), folder, flag)
            for p, folder, flag in (fn(args) if fn else []) if p]


def _check_outputs_early(outs) -> None:
    """Refuse an output that cannot be written before the command does any work (exit 2)."""
    from ..io import check_writable
    for path, folder, flag in outs:
        check_writable(path, folder=folder, what=flag)


def _os_error(exc: BaseException, outs) -> FurprtError | None:
    """An OSError on the user's output (exit 2) or of the environment (a full disk, the cache:
    exit 3) as the error to report; None for anything else (an internal error)."""
    import errno
    seen = set()
    e = exc
    while e is not None and not isinstance(e, OSError) and id(e) not in seen:
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    if not isinstance(e, OSError) or isinstance(e, BrokenPipeError):
        return None
    names = [Path(os.path.abspath(str(f))) for f in (e.filename, e.filename2) if f]
    what = f"{names[0]}: {e.strerror or e}" if names else str(e)
    for path, folder, flag in outs:
        root = path if folder else path.parent
        for n in names:
            # the output, a file in its folder, or a folder on the way to it that could not be created
            if n == path or n == root or root in n.parents or (n in root.parents and not n.exists()):
                return InputError(f"cannot write {flag} {path}: {what}",
                                  hint="choose a folder you can write to (-o/--out) or free space there")
    if e.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS):
        return EnvironmentProblem(f"cannot write {what}", hint="free disk space, or write elsewhere")
    try:
        from ..cache import cache_root
        cache = Path(os.path.abspath(cache_root()))
    except Exception:                  # noqa: BLE001 - no cache folder: not a cache error
        return None
    if any(n == cache or cache in n.parents for n in names):
        return EnvironmentProblem(f"the cache folder cannot be written: {what}",
                                  hint="set FURPRT_CACHE to a writable folder")
    return None


def _log_internal(exc: BaseException, argv) -> str:
    """Write the traceback of an internal error to a log file (atomically); returns its path."""
    text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    from .. import __version__
    head = f"furprt {__version__}: furprt {' '.join(argv)}\n\n"
    name = f"furprt-error-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.log"
    folders = []
    try:
        from ..cache import cache_root
        folders.append(cache_root() / "logs")
    except Exception:                  # noqa: BLE001 - the log must be written even if this fails
        pass
    folders.append(Path(os.environ.get("TMPDIR") or "/tmp"))
    for folder in folders:
        try:
            from ..io import atomic_write_text
            return str(atomic_write_text(folder / name, head + text))
        except OSError:
            continue
    return "(no writable folder for the log; traceback follows)\n" + text


def _report_error(as_json: bool, message: str, kind: str, hint: str = ""):
    if as_json:
        print(json.dumps({"error": message, "kind": kind, "hint": hint}))
    print(f"furprt: error: {message}" + (f"\n  hint: {hint}" if hint else ""), file=sys.stderr)


def main(argv=None) -> int:
    """Run the CLI and return its exit code (the ``furprt`` script exits with it).

    Parameters
    ----------
    argv : list of str, optional
        The arguments after ``furprt`` (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        0 ok, 1 bound exceeded or nothing found, 2 bad input, 3 environment, 70 internal error,
        130 interrupted (``--help`` and ``--version`` return 0).

    Examples
    --------
    >>> from furprt.cli import main
    >>> main(["data", "no-such-key"])                              # doctest: +SKIP
    2
    """
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    as_json = "--json" in argv
    outs = []
    try:
        parser = build_parser()
        parser._furprt_argv = argv
        for a in parser._subparsers._group_actions[0].choices.values():
            a._furprt_argv = argv
        args = parser.parse_args(argv)
        _check_overrides_early(args)
        outs = _outputs(args)
        _check_outputs_early(outs)
        rc = args.fn(args)
        return EXIT_OK if rc is None else int(rc)
    except SystemExit as e:            # argparse: --help, --version (0) and usage errors (2)
        return e.code if isinstance(e.code, int) else (EXIT_OK if e.code is None else 2)
    except FurprtError as e:
        _report_error(as_json, str(e), e.kind, e.hint)
        return e.exit_code
    except KeyboardInterrupt:
        print("furprt: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:            # the reader went away (`furprt ... | head`): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except Exception as e:    # an internal error: log the traceback, say where
        fe = _os_error(e, outs)        # ... unless it is the user's output or the environment
        if fe is not None:
            _report_error(as_json, str(fe), fe.kind, fe.hint)
            return fe.exit_code
        log = _log_internal(e, argv)
        _report_error(as_json, f"internal error: {type(e).__name__}: {e}", "internal",
                      f"this is a bug in furprt; the traceback is in {log}")
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
