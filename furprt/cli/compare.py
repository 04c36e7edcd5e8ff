"""``furprt compare A.exr B.exr``: the study's masked, noise-aware metrics for any two images."""
from __future__ import annotations

from .common import command_parser, common_args, emit

__all__ = ["add_commands"]


def cmd_compare(args):
    """``furprt compare A.exr B.exr``: image B against image A (the reference).

    Every metric of a study (RMSE, relMSE, PSNR, SSIM, FLIP, Delta E 2000, z pass fraction) over the
    compared pixels, with noise floors and noise-corrected values where the variances are given, the
    z map, and the mean ratio B/A with its 95% interval. Without --var-a/--var-b the noise is unknown
    and values are raw; with one of them the other image is taken as noise-free.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``furprt compare --help``).

    Returns
    -------
    int or None
        The exit status (None: 0); bad input raises a FurprtError (exit 2).
    """
    from ..reports.compare import compare_images, read_compare_inputs, write_comparison
    x = read_compare_inputs(args.a, args.b, args.var_a, args.var_b, args.mask)
    c = compare_images(x["a"], x["b"], x["var_a"], x["var_b"], x["mask"], names=(args.a, args.b), seed=args.seed)
    s = c.summary()
    text = c.text()
    if args.out:
        s["written"] = write_comparison(c, args.out)
        text += f"\nwritten to {args.out}: " + ", ".join(sorted(s["written"]))
    emit(args, s, text)
    return 0


def add_commands(sub):
    """Add ``compare`` to the subparsers ``sub``.

    Parameters
    ----------
    sub : the subparsers of ``furprt``'s parser.

    Examples
    --------
    >>> import argparse
    >>> p = argparse.ArgumentParser()
    >>> add_commands(p.add_subparsers())
    >>> p.parse_args(["compare", "a.exr", "b.exr", "--var-a", "va.exr"]).var_a
    'va.exr'
    """
    p = command_parser(sub, "compare", cmd_compare, help="compare two images (EXR) with the study's noise-aware metrics")
    p.add_argument("a", metavar="A.exr", help="the reference image (OpenEXR; Radiance .hdr and .pfm also read)")
    p.add_argument("b", metavar="B.exr", help="the image compared against A")
    p.add_argument("--var-a", metavar="VA.exr", help="variance of A's pixel means (squared standard errors)")
    p.add_argument("--var-b", metavar="VB.exr", help="variance of B's pixel means")
    p.add_argument("--mask", metavar="M.exr", help="pixels to compare: where M is non-zero (default: where either "
                                                   "image is non-zero)")
    p.add_argument("-o", "--out", metavar="DIR", help="write index.html (offline view: A/B toggle, exposure, zoom, "
                                                      "difference, z map), compare.json, difference.exr, z.exr")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise draws behind the SSIM/FLIP/Delta E floors")
    common_args(p)
