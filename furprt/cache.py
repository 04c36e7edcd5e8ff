"""A content-addressed cache of results (folders of files plus a manifest with digests).

``Cache.get_or_make(key, make)``: a hit is verified file by file against the SHA-256 digests in
its manifest; a missing, partial or corrupt entry is rebuilt. An exclusive lock per key
(``fcntl.flock``) makes two processes asking for the same entry at once compute it once and
leave one good copy. Entries are built in a temporary folder and renamed into place.
"""
from __future__ import annotations

import fcntl
import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .io import _umask, sha256_file

__all__ = ["Cache", "sha256_file", "cache_root"]


def cache_root() -> Path:
    """The cache folder: ``FURPRT_CACHE`` if set, else the user's cache folder (platformdirs).

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> import os
    >>> before = os.environ.get("FURPRT_CACHE")
    >>> os.environ["FURPRT_CACHE"] = "/tmp/furprt-example-cache"
    >>> str(cache_root())
    '/tmp/furprt-example-cache'
    >>> _ = os.environ.pop("FURPRT_CACHE") if before is None else os.environ.update(FURPRT_CACHE=before)
    """
    env = os.environ.get("FURPRT_CACHE")
    if env:
        return Path(os.path.expanduser(env))
    import platformdirs
    return Path(platformdirs.user_cache_dir("furprt", appauthor=False))


class Cache:
    """A content-addressed cache of one kind (``groundtruth``, ``transfer``, ...) under
    :func:`cache_root`: an entry is a folder named by its key, with a ``manifest.json`` holding
    the SHA-256 of every file, made in a temporary folder and moved in place (never half-written).

    Parameters
    ----------
    kind : str
        The subfolder of this kind of entry.
    root : pathlib.Path, optional
        The cache folder (default :func:`cache_root`).

    Examples
    --------
    >>> import tempfile
    >>> c = Cache("example", root=tempfile.mkdtemp())
    >>> def make(tmp):
    ...     (tmp / "x.txt").write_text("hello")
    ...     return {"what": "a greeting"}
    >>> folder, man, hit = c.get_or_make("k1", make)
    >>> (folder / "x.txt").read_text(), man["meta"], hit
    ('hello', {'what': 'a greeting'}, False)
    >>> c.get_or_make("k1", make)[2]                      # the second request finds it
    True
    """

    def __init__(self, kind: str, root: Path | None = None):
        self.root = Path(root or cache_root()) / kind
        self.root.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        """The folder of entry ``key`` (whether or not it exists).

        Parameters
        ----------
        key : str
            The entry's content key.

        Returns
        -------
        pathlib.Path
            ``root / key``.
        """
        return self.root / key

    @contextmanager
    def lock(self, key: str):
        """A context holding an exclusive ``flock`` on entry ``key`` (one maker at a time across processes).

        Parameters
        ----------
        key : str
            The entry's content key (the lock file is ``root/.KEY.lock``).

        Yields
        ------
        None
            While the lock is held; it is released on leaving the context (and by the kernel if the holder dies).
        """
        lp = self.root / f".{key}.lock"
        with open(lp, "a+") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    def check(self, key: str) -> dict | None:
        """The manifest of a valid entry, or None (missing, partial or corrupt).

        Parameters
        ----------
        key : str
            As :meth:`path`.

        Returns
        -------
        dict or None
            The entry's ``manifest.json`` when every file it lists has its recorded SHA-256; None otherwise.
        """
        d = self.path(key)
        mf = d / "manifest.json"
        try:
            man = json.loads(mf.read_text())
            for name, digest in man["files"].items():
                if sha256_file(d / name) != digest:
                    return None
            return man
        except (OSError, ValueError, KeyError, TypeError):
            return None

    def get_or_make(self, key: str, make, *, refresh: bool = False) -> tuple[Path, dict, bool]:
        """Return (folder, manifest, hit). ``make(tmpdir) -> meta dict`` writes the files.

        Parameters
        ----------
        key : str
            The entry's content key.
        make : callable
            ``make(tmpdir) -> dict``: writes the entry's files into ``tmpdir`` and returns its metadata
            (stored in the manifest). Called only on a miss, under the entry's lock.
        refresh : bool
            Make the entry again even where a valid one exists.

        Returns
        -------
        (pathlib.Path, dict, bool)
            The entry's folder, its manifest, and whether it was a hit (a valid entry already there).
        """
        with self.lock(key):
            if not refresh:
                man = self.check(key)
                if man is not None:
                    return self.path(key), man, True
            tmp = Path(tempfile.mkdtemp(prefix=f".{key}.", dir=self.root))
            os.chmod(tmp, 0o777 & ~_umask())       # mkdtemp's 0700, as a plain mkdir would make it
            try:
                meta = make(tmp)
                files = {p.name: sha256_file(p) for p in sorted(tmp.iterdir()) if p.is_file()}
                man = {"key": key, "files": files, "meta": meta}
                (tmp / "manifest.json").write_text(json.dumps(man, indent=2, sort_keys=True, default=str))
                dst = self.path(key)
                if dst.exists():
                    old = dst.with_name(f".{key}.old.{os.getpid()}")
                    os.replace(dst, old)
                    os.replace(tmp, dst)
                    shutil.rmtree(old, ignore_errors=True)
                else:
                    os.replace(tmp, dst)
                return dst, man, False
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
