"""``furprt data [fetch|bandlimited]`` and ``furprt cache info|clear``: the data registry and the cache."""
from __future__ import annotations

import shutil

from .common import common_args, emit, out_arg

__all__ = ["add_commands"]


def _table(rows):
    lines = [f"{'key':22s} {'where':12s} {'file':24s} path or URL"]
    for r in rows:
        lines.append(f"{r['key']:22s} {r['where']:12s} {r['file']:24s} {r['path'] or r['url']}")
    return "\n".join(lines)


def cmd_data(args):
    """``furprt data``: list, locate or fetch (and verify) the registry's data files.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``furprt data --help``).

    Returns
    -------
    int or None
        The exit status (None: 0); bad input raises a FurprtError (exit 2).
    """
    from ..data import entry, fetch, status
    if args.action == "bandlimited":
        return _bandlimited(args)
    if args.output:
        from ..errors import ParameterError
        raise ParameterError(f"-o/--out {args.output}: only `furprt data bandlimited` writes a file")
    if args.action == "fetch":
        keys = args.keys or [r["key"] for r in status()]
        for k in keys:
            entry(k)                                   # an unknown key fails before any download
        from ..data import data_cache_dir, locate
        if any(locate(k)[0] is None for k in keys):    # a download goes to the cache: writable? (exit 3)
            from ..errors import EnvironmentProblem
            from ..io import check_writable
            check_writable(data_cache_dir(), folder=True, what="the data cache folder", error=EnvironmentProblem,
                           hint="set FURPRT_CACHE to a folder you can write to")
        for k in keys:
            fetch(k, progress=not args.quiet)
    from .common import warn_data_dir
    from ..data import data_dir_problem
    warn_data_dir(data_dir_problem())
    rows = status()
    if args.keys:
        rows = [r for r in rows if r["key"] in args.keys]
    emit(args, rows, _table(rows))
    if args.action == "list" and args.check and any(r["where"] in ("missing", "invalid") for r in rows):
        return 1


def _bandlimited(args):
    """``furprt data bandlimited [-o FILE.exr]``: write the validations' band-limited light."""
    from ..errors import ParameterError
    from ..model.lighting import write_quadratic_light
    if args.keys:
        raise ParameterError(f"furprt data bandlimited {' '.join(args.keys)}: takes no registry keys "
                             f"(it writes one generated map; -o FILE.exr names it)")
    if args.output and not str(args.output).lower().endswith(".exr"):
        raise ParameterError(f"-o/--out {args.output}: expected a file name ending in .exr (the map is an OpenEXR "
                             f"lat-long image)")
    path = write_quadratic_light(args.output)
    emit(args, {"written": str(path), "height": 128, "width": 256, "sh_bands": 3},
         f"wrote {path} (128 x 256 lat-long; 3 SH bands hold it exactly): use it as --envmap {path}")


def _size(p):
    return sum(f.stat().st_size for f in p.rglob("*") if f.is_file()) if p.is_dir() else 0


def cmd_cache(args):
    """``furprt cache``: the cache folder's entries and sizes; ``clear`` removes them (data files kept).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``furprt cache --help``).

    Returns
    -------
    int or None
        The exit status (None: 0); bad input raises a FurprtError (exit 2).
    """
    from ..cache import cache_root
    root = cache_root()
    kinds = sorted(p.name for p in root.iterdir() if p.is_dir()) if root.is_dir() else []
    if args.action == "clear":
        which = args.kinds or [k for k in kinds if k != "data" or args.all]
        for k in which:
            shutil.rmtree(root / k, ignore_errors=True)
        info = {"root": str(root), "cleared": which}
        emit(args, info, f"cleared {', '.join(which) or 'nothing'} in {root}"
                         + ("" if args.all or "data" in which else " (downloaded data kept; --all removes it)"))
        return
    info = {"root": str(root), "entries": {k: {"bytes": _size(root / k),
                                             "items": sum(1 for _ in (root / k).iterdir())} for k in kinds}}
    lines = [f"cache: {root}"] + [f"  {k:14s} {v['items']:6d} items {v['bytes'] / 1e6:10.1f} MB"
                                  for k, v in info["entries"].items()]
    emit(args, info, "\n".join(lines))


def add_commands(sub):
    """Add ``data`` and ``cache`` to the subparsers ``sub``.

    Parameters
    ----------
    sub : the subparsers of ``furprt``'s parser.
    """
    a = sub.add_parser("data", help="list the registry's data files and where each was found; `data fetch` fetches",
                       description="list (default): the registry's data files and where each was found; fetch: "
                                   "fetch (and verify) them; bandlimited: write the validations' band-limited light "
                                   "(furprt.model.lighting.quadratic_light: a quadratic radiance that 3 SH bands hold "
                                   "exactly, so SH truncation is no approximation under it) as a 128 x 256 lat-long "
                                   "EXR, for --envmap (the well-posed calibration's light, README 'Calibration by "
                                   "gradients').")
    a.add_argument("action", nargs="?", choices=("list", "fetch", "bandlimited"), default="list")
    a.add_argument("keys", nargs="*", help="registry keys (default: all)")
    a.add_argument("--check", action="store_true", help="exit 1 when a file is missing or invalid")
    common_args(a)
    out_arg(a, metavar="FILE.exr", folder=False,
            help="bandlimited: the EXR written (default: bandlimited-order2.exr in the cache's studies folder, "
                 "the studies' own, whose ground truths the cache then finds again)")
    a.set_defaults(fn=cmd_data, writes=lambda args: [(args.output, False, "-o/--out")]
                   if args.action == "bandlimited" and args.output else [])

    a = sub.add_parser("cache", help="the cache folder (FURPRT_CACHE or the user's cache folder): info or clear")
    a.add_argument("action", choices=("info", "clear"))
    a.add_argument("kinds", nargs="*", help="parts to clear (groundtruth, cells, meshes, data, ...; default: all but data)")
    a.add_argument("--all", action="store_true", help="clear downloaded data too")
    common_args(a, quiet=False)
    a.set_defaults(fn=cmd_cache)
