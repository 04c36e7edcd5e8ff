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

from ..errors import EXIT_INTERNAL, EXIT_OK, EnvironmentProblem, FurprtError, InputError

__all__ = ["main", "build_parser", "scene_args", "common_args", "load_scene_args", "emit", "warn_data_dir",
           "out_arg", "resolution_arg", "parse_resolution"]


from .common import (_version, check_override_keys, common_args, emit, load_scene_args, out_arg,  # noqa: F401
                     overrides_of, parse_resolution, resolution_arg, scene_args, warn_data_dir)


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
    from . import calibrate, check, compare, data, gradcheck, render, study
    render.add_commands(sub)
    study.add_commands(sub)
    check.add_commands(sub)
    data.add_commands(sub)
    compare.add_commands(sub)
    gradcheck.add_commands(sub)
    calibrate.add_commands(sub)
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
