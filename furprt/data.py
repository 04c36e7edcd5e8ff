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
too: a wrong hash is an error naming the file.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from .errors import DataUnavailableError, InputError

__all__ = ["DataFile", "REGISTRY", "is_key", "entry", "locate", "fetch", "status", "data_dir", "data_cache_dir"]


@dataclass(frozen=True)
class DataFile:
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
    """True when ``value`` names a registry entry."""
    return isinstance(value, str) and value in REGISTRY


def entry(key: str) -> DataFile:
    """The registry entry of ``key``; an unknown key is an error listing the valid ones."""
    if key not in REGISTRY:
        raise InputError(f"data key {key!r} is not in the registry; known keys: {', '.join(sorted(REGISTRY))}")
    return REGISTRY[key]


def data_dir() -> Path | None:
    """The ``FURPRT_DATA`` folder, or None when unset; a value that is not a folder is an error."""
    v = os.environ.get("FURPRT_DATA")
    if not v:
        return None
    p = Path(os.path.expanduser(v))
    if not p.is_dir():
        raise InputError(f"FURPRT_DATA={v!r} is not a folder; point it at a folder of data files or unset it")
    return p


def data_cache_dir() -> Path:
    """Where downloaded data files are kept: ``<cache>/data``."""
    from .cache import cache_root
    return cache_root() / "data"


def _verified(path: Path, d: DataFile) -> Path:
    from .io import file_digest
    got = file_digest(path)
    if got != d.sha256:
        raise InputError(f"{path}: SHA-256 {got} does not match the registry's {d.sha256} for data key "
                         f"{d.key!r}; replace the file (or delete it to download it again)")
    return path


def locate(key: str) -> tuple[Path | None, str]:
    """(path, where) of a present file: where is 'FURPRT_DATA', 'cache' or 'missing'. No download."""
    d = entry(key)
    root = data_dir()
    if root is not None:
        for p in (root / d.subdir / d.filename, root / d.filename):
            if p.is_file():
                return _verified(p, d), "FURPRT_DATA"
    p = data_cache_dir() / d.filename
    if p.is_file():
        return _verified(p, d), "cache"
    return None, "missing"


def _offline() -> bool:
    return os.environ.get("FURPRT_OFFLINE", "").strip().lower() not in ("", "0", "false", "no")


def url_of(d: DataFile) -> str:
    base = os.environ.get("FURPRT_DATA_URL")
    return (base.rstrip("/") + "/" + d.filename) if base else d.url


def fetch(key: str, *, progress: bool = False) -> Path:
    """Path of the verified file of ``key``, downloading it into the cache if needed.

    Raises DataUnavailableError (exit 3) when it is missing and cannot be downloaded, naming
    the key, the URL and ``FURPRT_DATA``.
    """
    path, _ = locate(key)
    if path is not None:
        return path
    d = entry(key)
    url = url_of(d)
    hint = (f"data file {d.filename!r} (key {key!r}) is not present: put it in FURPRT_DATA "
            f"(currently {os.environ.get('FURPRT_DATA') or 'unset'}) or allow a download from {url}")
    if _offline():
        raise DataUnavailableError(hint + " (downloads are disabled: FURPRT_OFFLINE is set)")
    import pooch
    folder = data_cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    try:
        got = pooch.retrieve(url, known_hash=f"sha256:{d.sha256}", fname=d.filename, path=folder,
                             progressbar=progress)
    except ValueError as e:          # pooch: hash mismatch (the downloaded file is removed)
        tmp = folder / d.filename
        if tmp.exists():
            tmp.unlink()
        raise InputError(f"download of {url} for data key {key!r} was refused: {e}") from None
    except Exception as e:           # requests' connection errors, HTTP errors
        raise DataUnavailableError(f"{hint}; the download failed ({type(e).__name__}: {e})") from None
    return _verified(Path(got), d)


def status() -> list[dict]:
    """Every registry file with where it was found (no download)."""
    out = []
    for key, d in sorted(REGISTRY.items()):
        try:
            path, where = locate(key)
            err = None
        except InputError as e:
            path, where, err = None, "invalid", str(e)
        out.append({"key": key, "file": d.filename, "where": where, "path": str(path) if path else None,
                    "url": d.url, "sha256": d.sha256, "licence": d.licence, "description": d.description,
                    **({"error": err} if err else {})})
    return out
