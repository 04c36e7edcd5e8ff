"""``--cluster ADDRESS`` of ``furprt study``, ``furprt gt`` and ``furprt check`` (Dask, :mod:`furprt.reports.cluster`)."""
from __future__ import annotations

import argparse
from contextlib import contextmanager

__all__ = ["cluster_args", "cluster_client"]


def cluster_args(p: argparse.ArgumentParser, what: str) -> None:
    """``--cluster ADDRESS`` and ``--cluster-timeout S`` on a (sub)command; ``what`` says what runs there.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The (sub)command's parser.
    what : str
        What runs on the cluster, for the help text (e.g. "the study's configurations").
    """
    p.add_argument("--cluster", metavar="ADDRESS",
                   help=f"run {what} on Dask: local:N (N worker processes on this machine) or the address of a "
                        "running scheduler, tcp://HOST:PORT (dask-jobqueue, dask-kubernetes, `dask scheduler`); "
                        "needs furprt[cluster]. An address that does not answer is exit 3")
    p.add_argument("--cluster-timeout", type=float, default=20.0, metavar="S",
                   help="seconds to wait for the scheduler and its first worker (default: %(default)s)")


@contextmanager
def cluster_client(args):
    """The Dask client of ``args.cluster`` (None without it), closed afterwards.

    Parameters
    ----------
    args : argparse.Namespace
        Its ``cluster``, ``cluster_timeout`` and ``quiet``.

    Yields
    ------
    distributed.Client or None
        Connected (:func:`furprt.reports.cluster.connect`; an address that does not answer raises), or
        None without ``--cluster``.
    """
    if not getattr(args, "cluster", None):
        yield None
        return
    from ..reports.cluster import connect
    client = connect(args.cluster, timeout=args.cluster_timeout, progress=not getattr(args, "quiet", False))
    try:
        yield client
    finally:
        client.close()
