"""The data registry: real meshes and environment maps by name, fetched and verified.

Scenes name their data files by a registry key (``mesh.path = "stanford-bunny"``), never by
a path outside the project. A key is looked up, in this order:

1. ``FURPRT_DATA`` (a folder; the project's CI and tests point it at the shared data folder beside the repository):
   the file as ``FURPRT_DATA/<subdir>/<filename>`` or ``FURPRT_DATA/<filename>``;
2. the user's cache folder (``<cache>/data/<filename>``, see :func:`furprt.cache.cache_root`);
3. downloaded from its canonical public URL with `pooch <https://www.fatiando.org/pooch>`_
   into the cache folder, and verified against its SHA-256 before it is used (a file whose
   hash does not match is deleted, never used).

Set ``FURPRT_OFFLINE=1`` to forbid downloads, ``FURPRT_DATA_URL`` to fetch from a mirror
(the file name is appended to it). A file found in ``FURPRT_DATA`` or the cache is verified
too: a wrong hash in ``FURPRT_DATA`` is an error naming the file; a damaged copy in the cache is
deleted and fetched again.

>>> from furprt.data import REGISTRY
>>> sorted(REGISTRY)
['kerner-parking-lot', 'openexr-orientation', 'stanford-bunny']
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from .errors import DataUnavailableError, InputError

__all__ = ["DataFile", "REGISTRY", "is_key", "entry", "locate", "fetch", "status", "data_dir", "data_dir_problem", "data_cache_dir", "url_of"]


@dataclass(frozen=True)
class DataFile:
    """One registry entry: a file by key, where it lives in ``FURPRT_DATA``, where it comes from.

    Parameters
    ----------
    key : str
        The registry key a scene names (``mesh.path = "stanford-bunny"``).
    filename : str
    subdir : str
        Its folder inside ``FURPRT_DATA`` (``meshes``, ``envmaps``).
    url : str
        Where it is downloaded from (``FURPRT_DATA_URL`` can name a mirror).
    sha256 : str
        The file's SHA-256: every copy used is verified against it.
    licence, description : str

    Examples
    --------
    >>> d = REGISTRY["stanford-bunny"]
    >>> d.subdir, d.filename, len(d.sha256)
    ('meshes', 'stanford-bunny.obj', 64)
    """
    key: str
    filename: str
    subdir: str            # folder inside FURPRT_DATA (meshes/, envmaps/)
    url: str
    sha256: str
    licence: str
    description: str


_OPENEXR = ("BSD-3-Clause, OpenEXR sample images, Industrial Light & Magic "
            "(https://github.com/AcademySoftwareFoundation/openexr-images)")
REGISTRY: dict[str, DataFile] = {d.key: d for d in (
    DataFile("stanford-bunny", "stanford-bunny.obj", "meshes",
             "https://raw.githubusercontent.com/alecjacobson/common-3d-test-models/master/data/stanford-bunny.obj",
             "1eb35d1e21ce99e5ce911353b6be278990713448dd9e8f5c9387f9de39b32205",
             "Stanford 3D Scanning Repository: free for research use, credit the Stanford Computer Graphics "
             "Laboratory (via alecjacobson/common-3d-test-models)",
             "Stanford Bunny, 34,834 vertices, 69,451 faces, no UVs"),
    DataFile("kerner-parking-lot", "KernerEnvLatLong.exr", "envmaps",
             "https://raw.githubusercontent.com/AcademySoftwareFoundation/openexr-images/main/MultiResolution/"
             "KernerEnvLatLong.exr",
             "ce51d01973fbbe5388b335c83cc1dba3d0d8127207985f3d02501a05ba32af6d", _OPENEXR,
             "parking lot, lat-long 1024x512, half RGBA, peak about 1.7e3"),
    DataFile("openexr-orientation", "OrientationLatLong.exr", "envmaps",
             "https://raw.githubusercontent.com/AcademySoftwareFoundation/openexr-images/main/MultiResolution/"
             "OrientationLatLong.exr",
             "89d355540e7fa5e849daa6e979d6dbff813c42dd6e9195e187a81fc09d869158", _OPENEXR,
             "lat-long map marking the +x/+y/+z axes"),
)}


def is_key(value) -> bool:
    """Whether ``value`` names a registry entry (a scene's data field may hold a key or a path).

    Parameters
    ----------
    value : object
        A scene field's value, e.g. ``mesh.path``.

    Returns
    -------
    bool
        True for a registry key, False for anything else (a path, a number, None).

    Examples
    --------
    >>> from furprt.data import is_key
    >>> is_key("stanford-bunny"), is_key("meshes/own.obj")
    (True, False)
    """
    return isinstance(value, str) and value in REGISTRY


def entry(key: str) -> DataFile:
    """The registry entry of ``key``.

    Parameters
    ----------
    key : str
        A registry key (``furprt data`` lists them).

    Returns
    -------
    DataFile
        File name, folder inside ``FURPRT_DATA``, canonical URL, SHA-256, licence.

    Raises
    ------
    InputError
        ``key`` is not in the registry (the message lists the valid keys; exit 2).

    Examples
    --------
    >>> from furprt.data import entry
    >>> entry("kerner-parking-lot").filename
    'KernerEnvLatLong.exr'
    >>> entry("bunny")
    Traceback (most recent call last):
    ...
    furprt.errors.InputError: data key 'bunny' is not in the registry; known keys: kerner-parking-lot, openexr-orientation, stanford-bunny
    """
    if key not in REGISTRY:
        raise InputError(f"data key {key!r} is not in the registry; known keys: {', '.join(sorted(REGISTRY))}",
                         hint="`furprt data` lists the registry; a scene field may also hold a file path")
    return REGISTRY[key]


def data_dir() -> Path | None:
    """The ``FURPRT_DATA`` folder.

    Returns
    -------
    pathlib.Path or None
        The folder (``~`` expanded), or None when ``FURPRT_DATA`` is unset or empty.

    Raises
    ------
    InputError
        ``FURPRT_DATA`` is set but is not a folder (exit 2).

    Examples
    --------
    >>> import os
    >>> from furprt.data import data_dir
    >>> data_dir() is None or data_dir().is_dir()
    True
    """
    v = os.environ.get("FURPRT_DATA")
    if not v:
        return None
    p = Path(os.path.expanduser(v))
    if not p.is_dir():
        raise InputError(f"FURPRT_DATA={v!r} is not a folder",
                         hint="point FURPRT_DATA at a folder of data files (as meshes/ and envmaps/ or flat), "
                              "or unset it to use the cache folder and downloads")
    return p


def data_dir_problem() -> str | None:
    """Why ``FURPRT_DATA`` cannot be used, for listings that report it instead of failing.

    Returns
    -------
    str or None
        The error of :func:`data_dir` with its hint, or None when ``FURPRT_DATA`` is unset or a
        folder.

    Examples
    --------
    >>> import os
    >>> from furprt.data import data_dir_problem
    >>> old = os.environ.pop("FURPRT_DATA", None)
    >>> os.environ["FURPRT_DATA"] = "/no/such/folder"
    >>> data_dir_problem().startswith("FURPRT_DATA='/no/such/folder' is not a folder")
    True
    >>> _ = os.environ.pop("FURPRT_DATA") if old is None else os.environ.update(FURPRT_DATA=old)
    """
    try:
        data_dir()
    except InputError as e:
        return f"{e} ({e.hint})" if getattr(e, "hint", None) else str(e)
    return None


def data_cache_dir() -> Path:
    """Where downloaded data files are kept.

    Returns
    -------
    pathlib.Path
        ``<cache>/data``, with ``<cache>`` from :func:`furprt.cache.cache_root` (``FURPRT_CACHE``
        or the user's cache folder). The folder may not exist yet.

    Examples
    --------
    >>> from furprt.data import data_cache_dir
    >>> data_cache_dir().name
    'data'
    """
    from .cache import cache_root
    return cache_root() / "data"


def _matches(path: Path, d: DataFile) -> bool:
    from .io import file_digest
    return file_digest(path) == d.sha256


def _umask_mode(path) -> None:
    from .io import file_mode
    os.chmod(path, file_mode())


def locate(key: str) -> tuple[Path | None, str]:
    """Where the verified file of ``key`` is on this machine; never downloads.

    Looks in ``FURPRT_DATA`` (``<subdir>/<filename>``, then ``<filename>``), then in the cache
    folder. A cached file whose SHA-256 does not match (damaged) is deleted and counts as missing.

    Parameters
    ----------
    key : str
        A registry key.

    Returns
    -------
    path : pathlib.Path or None
        The file, verified against its SHA-256; None when it is missing.
    where : str
        ``'FURPRT_DATA'``, ``'cache'`` or ``'missing'``.

    Raises
    ------
    InputError
        Unknown key; ``FURPRT_DATA`` not a folder; a file in ``FURPRT_DATA`` whose SHA-256 does
        not match the registry (named, never used).

    Examples
    --------
    >>> from furprt.data import locate
    >>> path, where = locate("stanford-bunny")
    >>> where in ("FURPRT_DATA", "cache", "missing") and (path is None) == (where == "missing")
    True
    """
    d = entry(key)
    root = data_dir()
    if root is not None:
        for p in (root / d.subdir / d.filename, root / d.filename):
            if p.is_file():
                if not _matches(p, d):
                    from .io import file_digest
                    raise InputError(f"{p}: SHA-256 {file_digest(p)} does not match the registry's {d.sha256} for "
                                     f"data key {key!r}",
                                     hint=f"replace it with the file from {d.url}, or remove it from FURPRT_DATA")
                return p, "FURPRT_DATA"
    p = data_cache_dir() / d.filename
    if p.is_file():
        if _matches(p, d):
            return p, "cache"
        p.unlink(missing_ok=True)        # a damaged cached copy: never used, fetched again
    return None, "missing"


def _offline() -> bool:
    return os.environ.get("FURPRT_OFFLINE", "").strip().lower() not in ("", "0", "false", "no")


def url_of(d: DataFile) -> str:
    """The URL a registry file is downloaded from.

    Parameters
    ----------
    d : DataFile
        A registry entry (:func:`entry`).

    Returns
    -------
    str
        ``FURPRT_DATA_URL`` + ``/<filename>`` when that mirror base URL is set, else the
        entry's canonical URL.

    Examples
    --------
    >>> import os
    >>> from furprt.data import entry, url_of
    >>> os.environ["FURPRT_DATA_URL"] = "http://mirror.example/furprt/"
    >>> url_of(entry("stanford-bunny"))
    'http://mirror.example/furprt/stanford-bunny.obj'
    >>> del os.environ["FURPRT_DATA_URL"]
    >>> url_of(entry("stanford-bunny")).startswith("https://raw.githubusercontent.com/")
    True
    """
    base = os.environ.get("FURPRT_DATA_URL")
    return (base.rstrip("/") + "/" + d.filename) if base else d.url


def fetch(key: str, *, progress: bool = False) -> Path:
    """The verified local file of ``key``, downloaded into the cache folder if needed.

    Parameters
    ----------
    key : str
        A registry key.
    progress : bool, optional
        Show a progress bar while downloading (keyword only; default False).

    Returns
    -------
    pathlib.Path
        The file in ``FURPRT_DATA`` or the cache folder; its SHA-256 matches the registry's.

    Raises
    ------
    InputError
        Unknown key, ``FURPRT_DATA`` not a folder, a file there with a wrong hash, or a
        downloaded file whose SHA-256 does not match (it is deleted, never used); exit 2.
    DataUnavailableError
        The file is missing and downloads are off (``FURPRT_OFFLINE``) or failed; the message
        names the key, the URL and ``FURPRT_DATA`` (exit 3).

    Examples
    --------
    >>> from furprt.data import fetch
    >>> fetch("stanford-bunny").name                 # doctest: +SKIP
    'stanford-bunny.obj'
    >>> fetch("bunny")
    Traceback (most recent call last):
    ...
    furprt.errors.InputError: data key 'bunny' is not in the registry; known keys: ...
    """
    path, _ = locate(key)
    if path is not None:
        return path
    d = entry(key)
    url = url_of(d)
    where = os.environ.get("FURPRT_DATA")
    msg = (f"data file {d.filename!r} (key {key!r}) is not present in FURPRT_DATA "
           f"({where if where else 'unset'}) nor in the cache {data_cache_dir()}")
    hint = (f"put {d.subdir}/{d.filename} into FURPRT_DATA, or run `furprt data fetch {key}` where {url} "
            f"can be reached")
    if _offline():
        raise DataUnavailableError(f"{msg}, and downloads are disabled (FURPRT_OFFLINE is set); its URL is {url}",
                                   hint=hint)
    got = _download(key, d, url, progress=progress, unavailable=(msg, hint))
    _umask_mode(got)                 # pooch writes through a private (0600) temporary file
    return got


def _download(key: str, d, url: str, *, progress: bool, unavailable: tuple[str, str]) -> Path:
    """Download ``d`` from ``url`` into the cache folder with pooch and verify it; ``unavailable``
    is the (message, hint) of a failed download (DataUnavailableError)."""
    msg, hint = unavailable
    import pooch
    if not progress:
        pooch.get_logger().setLevel("WARNING")
    folder = data_cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    try:
        got = Path(pooch.retrieve(url, known_hash=f"sha256:{d.sha256}", fname=d.filename, path=folder,
                                  progressbar=progress))
    except ValueError as e:          # pooch: hash mismatch (its temporary file is already removed)
        (folder / d.filename).unlink(missing_ok=True)
        raise InputError(f"the file downloaded from {url} for data key {key!r} does not match the registry's SHA-256 "
                         f"{d.sha256}; it was deleted ({e})",
                         hint="the server sends a different file: check FURPRT_DATA_URL (a mirror) or the "
                              "registry entry") from None
    except Exception as e:           # requests' connection and HTTP errors
        raise DataUnavailableError(f"{msg}; the download from {url} failed ({type(e).__name__}: {e})",
                                   hint=hint) from None
    if not _matches(got, d):         # never trust a file that is not verified here
        got.unlink(missing_ok=True)
        raise InputError(f"{got}: downloaded from {url} but its SHA-256 does not match the registry's; deleted")
    return got


def status() -> list[dict]:
    """Every registry file with where it was found on this machine; never downloads.

    Returns
    -------
    list of dict
        One dict per key, sorted by key: ``key``, ``file``, ``where`` (``'FURPRT_DATA'``,
        ``'cache'``, ``'missing'`` or ``'invalid'``), ``path`` (or None), ``url`` (canonical),
        ``download_url`` (``FURPRT_DATA_URL`` applied), ``sha256``, ``licence``,
        ``description``, and ``error`` when ``where`` is ``'invalid'``.

    A ``FURPRT_DATA`` that is not a folder does not stop the listing (it is how a user finds
    the problem): every key not in the cache is then ``'invalid'`` with that error.

    Examples
    --------
    >>> from furprt.data import status
    >>> [(r["key"], r["file"]) for r in status()]          # doctest: +NORMALIZE_WHITESPACE
    [('kerner-parking-lot', 'KernerEnvLatLong.exr'), ('openexr-orientation', 'OrientationLatLong.exr'),
     ('stanford-bunny', 'stanford-bunny.obj')]
    """
    out = []
    for key, d in sorted(REGISTRY.items()):
        try:
            path, where = locate(key)
            err = None
        except InputError as e:
            path, where, err = None, "invalid", str(e)
        out.append({"key": key, "file": d.filename, "where": where, "path": str(path) if path else None,
                    "url": d.url, "download_url": url_of(d), "sha256": d.sha256, "licence": d.licence,
                    "description": d.description, **({"error": err} if err else {})})
    return out
