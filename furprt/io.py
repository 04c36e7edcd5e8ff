"""Atomic file writes and checked reads (npz, JSON, EXR through the OpenEXR package, Radiance
``.hdr`` and ``.pfm`` through Mitsuba's bitmap reader after their headers are checked here).

Every write goes to a temporary file in the destination folder and is renamed over the
target, so a reader never sees a half-written file and an interrupted write leaves the old
file (or none). Damaged files raise :class:`~furprt.errors.InputError` naming the file.
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from .errors import InputError

__all__ = ["sha256_file", "file_digest", "arrays_digest", "file_mode", "atomic_write_bytes", "atomic_write_text", "atomic_write_json", "atomic_write_npz",
           "load_npz_checked", "read_exr", "write_exr", "read_exr_header", "check_writable", "read_radiance_image",
           "image_format", "RADIANCE_FORMATS"]


def sha256_file(path) -> str:
    """SHA-256 (hex) of a file's bytes, read now.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    str
        64 hex digits.

    Examples
    --------
    >>> import os, tempfile
    >>> p = atomic_write_bytes(os.path.join(tempfile.mkdtemp(), "e"), b"")
    >>> sha256_file(p)[:16]
    'e3b0c44298fc1c14'
    """
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


_DIGESTS: dict = {}


def file_digest(path) -> str:
    """SHA-256 of a file's bytes, memoised by path, size and modification time.

    Parameters
    ----------
    path : str or path-like
        A file; its digest is kept for the life of the process, keyed by its size and time.

    Returns
    -------
    str
        As :func:`sha256_file` (read again only when the file's size or time changes).

    Examples
    --------
    >>> import tempfile
    >>> p = atomic_write_bytes(Path(tempfile.mkdtemp()) / "e", b"x")
    >>> file_digest(p) == sha256_file(p) == file_digest(p)
    True
    """
    path = str(path)
    st = os.stat(path)
    k = (path, st.st_size, st.st_mtime_ns)
    if k not in _DIGESTS:
        _DIGESTS[k] = sha256_file(path)
    return _DIGESTS[k]


def _umask() -> int:
    """The process's umask, read without changing it where the system allows (Linux)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    m = os.umask(0o022)                 # elsewhere: the classic read-by-setting (restored at once)
    os.umask(m)
    return m


def file_mode() -> int:
    """The mode a plain ``open(path, "w")`` would give a new file: ``0o666 & ~umask``.

    Returns
    -------
    int

    Examples
    --------
    >>> file_mode() & ~0o666
    0
    """
    return 0o666 & ~_umask()


def _tmp_for(path: Path):
    """A temporary file beside ``path``, with the mode a plain ``open`` would give (0666 & ~umask).

    ``tempfile.mkstemp`` creates files readable by their owner only; an output renamed from it
    would keep that mode, so the user's umask is applied here instead.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".tmp", dir=path.parent)
    os.fchmod(fd, file_mode())
    return fd, tmp


def _replace_from_tmp(path: Path, fill) -> Path:
    """``fill(fd, tmp)`` writes a temporary file beside ``path`` (and closes ``fd``), which is then
    renamed over ``path``; on any error the temporary file is removed and ``path`` is untouched."""
    fd, tmp = _tmp_for(path)
    try:
        fill(fd, tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _atomic(path, write) -> Path:
    """Write ``path`` atomically: ``write(fh)`` fills a temporary file beside it, which is fsynced and
    renamed over ``path``; on any error the temporary file is removed and ``path`` is untouched."""
    def fill(fd, tmp):
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
    return _replace_from_tmp(Path(path), fill)


def check_writable(path, *, folder: bool, what: str = "output", error=InputError, hint: str | None = None) -> Path:
    """Check, before any work, that ``path`` can be written; nothing is left behind.

    The nearest existing folder on the way to ``path`` must be a folder in which a file can be
    created: a temporary file is created there and removed at once (the only test that holds
    for root, read-only mounts and pseudo file systems alike). Folders that do not exist yet
    are not created.

    Parameters
    ----------
    path : str or path-like
        The output: a folder (``folder=True``, created when written) or a file (written
        atomically through a temporary file beside it, so its folder must be writable).
    folder : bool
        Whether ``path`` names a folder.
    what : str
        How the message names the output (e.g. ``"--out"``).
    error : type
        The :class:`~furprt.errors.FurprtError` subclass raised (``InputError``, exit 2; an
        output of the environment such as the cache raises ``EnvironmentProblem``, exit 3).
    hint : str, optional
        What to do about it (default: give ``what`` a writable path).

    Returns
    -------
    pathlib.Path
        ``path`` made absolute.

    Raises
    ------
    InputError (or ``error``)
        Naming ``path`` and why it cannot be written (a file where a folder is needed, a folder
        where a file is needed, no permission, a read-only or pseudo file system).

    Examples
    --------
    >>> import tempfile
    >>> d = tempfile.mkdtemp()
    >>> check_writable(d + "/new/sub", folder=True).name
    'sub'
    >>> check_writable("/proc/nope", folder=True)
    Traceback (most recent call last):
    ...
    furprt.errors.InputError: output /proc/nope: cannot be written: cannot create a file in /proc (No such file or directory)
    """
    p = Path(os.path.abspath(os.path.expanduser(str(path))))
    hint = hint or (f"give {what} a path you can write to" if what.startswith("-")
                    else "choose a folder you can write to with -o/--out")
    if p.exists() and folder != p.is_dir():
        kind = "is a file, expected a folder" if folder else "is a folder, expected a file name"
        raise error(f"{what} {p}: {kind}", hint=hint)
    probe = p if folder and p.is_dir() else p.parent
    while not probe.exists():
        probe = probe.parent
    problem = _cannot_create_in(probe)
    if problem:
        raise error(f"{what} {p}: cannot be written: {problem}", hint=hint)
    return p


def _cannot_create_in(folder: Path) -> str | None:
    """Why no file can be created in the existing path ``folder`` (None: one was created and removed)."""
    if not folder.is_dir():
        return f"{folder} is a file, not a folder"
    try:
        fd, tmp = tempfile.mkstemp(prefix=".furprt-probe-", dir=folder)
    except OSError as e:
        return f"cannot create a file in {folder} ({e.strerror})"
    os.close(fd)
    os.unlink(tmp)
    return None


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (a temporary file beside it, then a rename).

    Parameters
    ----------
    path : str or path-like
    data : bytes

    Returns
    -------
    pathlib.Path
        ``path``.

    Examples
    --------
    >>> import os, tempfile
    >>> p = atomic_write_bytes(os.path.join(tempfile.mkdtemp(), "b.bin"), b"abc")
    >>> p.read_bytes()
    b'abc'
    """
    return _atomic(path, lambda fh: fh.write(data))


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns ``path`` (:func:`atomic_write_bytes`).

    Parameters
    ----------
    path : str or path-like
    text : str

    Returns
    -------
    pathlib.Path
        ``path``, written whole or not at all.
    """
    return atomic_write_bytes(path, text.encode())


def atomic_write_json(path, obj) -> Path:
    """Write ``obj`` as indented JSON with sorted keys to ``path`` atomically; returns ``path``.

    Parameters
    ----------
    path : str or path-like
    obj : JSON-able
        Values JSON cannot hold are written as their ``str``.

    Returns
    -------
    pathlib.Path
        ``path``.

    Examples
    --------
    >>> import os, tempfile
    >>> atomic_write_json(os.path.join(tempfile.mkdtemp(), "a.json"), {"b": 1, "a": 2}).read_text().split()
    ['{', '"a":', '2,', '"b":', '1', '}']
    """
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")


def arrays_digest(arrays: dict) -> str:
    """SHA-256 (hex) of named arrays: each name, dtype, shape and bytes, in sorted name order (what
    :func:`atomic_write_npz` stores as ``__digest__`` and :func:`load_npz_checked` verifies).

    Parameters
    ----------
    arrays : dict of name -> array_like

    Returns
    -------
    str
        The hex digest; equal for arrays of equal names, dtypes, shapes and bytes.

    Examples
    --------
    >>> a = {"x": np.arange(3)}
    >>> arrays_digest(a) == arrays_digest(dict(a)), arrays_digest(a) == arrays_digest({"x": np.arange(3.0)})
    (True, False)
    """
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(k.encode()); h.update(str(a.dtype).encode()); h.update(str(a.shape).encode()); h.update(a.tobytes())
    return h.hexdigest()


def atomic_write_npz(path, **arrays) -> Path:
    """Write an npz with a SHA-256 of its arrays inside (key ``__digest__``) for later checks, atomically.

    Parameters
    ----------
    path : str or path-like
    **arrays : array_like
        The arrays, by name.

    Returns
    -------
    pathlib.Path
        ``path``, whose ``__digest__`` is :func:`arrays_digest` of ``arrays``.

    Examples
    --------
    >>> import tempfile
    >>> p = atomic_write_npz(Path(tempfile.mkdtemp()) / "a.npz", x=np.arange(3))
    >>> load_npz_checked(p, ("x",))["x"].tolist(), str(np.load(p)["__digest__"]) == arrays_digest({"x": np.arange(3)})
    ([0, 1, 2], True)
    """
    path = Path(path)
    digest = arrays_digest(arrays)
    return _atomic(path, lambda fh: np.savez(fh, __digest__=np.array(digest), **arrays))


def load_npz_checked(path, required=(), *, strict=False):
    """Load an npz written by :func:`atomic_write_npz` and verify its digest.

    Parameters
    ----------
    path : str or path-like
    required : sequence of str
        Arrays that must be present.
    strict : bool
        Raise instead of returning None.

    Returns
    -------
    dict or None
        The arrays, or None when the file is missing or corrupt (a cache miss), unless
        ``strict``.

    Raises
    ------
    InputError
        With ``strict``: a missing, damaged or incomplete file (naming it).

    Examples
    --------
    >>> import os, tempfile
    >>> p = atomic_write_npz(os.path.join(tempfile.mkdtemp(), "a.npz"), x=np.arange(3))
    >>> load_npz_checked(p, ("y",)) is None
    True
    """
    path = Path(path)
    if not path.is_file():
        if strict:
            raise InputError(f"{path}: file not found")
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
        digest = str(d.pop("__digest__"))
        if arrays_digest(d) != digest:
            raise ValueError("checksum mismatch")
        missing = [k for k in required if k not in d]
        if missing:
            raise ValueError(f"missing arrays {missing}")
        return d
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        if strict:
            raise InputError(f"{path}: damaged or not a furprt file ({e})") from None
        return None


# ---------------------------------------------------------------------------- EXR

def read_toml(path, what: str = "file") -> dict:
    """A TOML file as a dict; a missing or invalid file is a SpecError naming it.

    Parameters
    ----------
    path : str, path-like or importlib.resources Traversable
    what : str
        How the message names the file (``"scene file"``).

    Returns
    -------
    dict

    Examples
    --------
    >>> import os, tempfile
    >>> read_toml(atomic_write_text(os.path.join(tempfile.mkdtemp(), "a.toml"), "[fur]" + chr(10) + "alpha = 5"))
    {'fur': {'alpha': 5}}
    """
    import tomllib
    from .errors import SpecError
    p = Path(path) if not hasattr(path, "read_text") else path
    if not p.is_file():
        raise SpecError(f"{p}: {what} not found")
    try:
        return tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise SpecError(f"{p}: not valid TOML: {e}") from None


def read_exr_header(path) -> dict:
    """The header of an EXR file (its attributes, ``furprt.*`` metadata included), pixels unread.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    dict
    """
    import OpenEXR
    with OpenEXR.File(str(path), header_only=True) as f:
        return dict(f.header())


def read_exr(path, *, allow_nonfinite: bool = False, allow_negative: bool = False) -> tuple[np.ndarray, dict]:
    """Read an RGB(A) EXR with the OpenEXR package; return float32 (H, W, 3) and the header.

    Never hands the file to Mitsuba's own loader (which can crash or hang on damaged files).

    Parameters
    ----------
    path : str or path-like
    allow_nonfinite, allow_negative : bool
        Accept NaN / Inf and negative values.

    Returns
    -------
    tuple
        ``(float32 array (H, W, 3), header dict)``; a Y file gives R = G = B.

    Raises
    ------
    InputError
        Naming the file when it is damaged, has no RGB channels, or holds non-finite or
        negative values (unless allowed).

    Examples
    --------
    >>> import os, tempfile
    >>> p = write_exr(os.path.join(tempfile.mkdtemp(), "n.exr"), -np.ones((1, 1, 3)))
    >>> read_exr(p)
    Traceback (most recent call last):
    ...
    furprt.errors.InputError: ...negative...
    """
    path = str(path)
    if not os.path.isfile(path):
        raise InputError(f"{path}: file not found")
    with open(path, "rb") as fh:
        magic = fh.read(4)
    if magic != b"\x76\x2f\x31\x01":
        raise InputError(f"{path}: not an OpenEXR file (bad magic number)")
    rgb, header = _exr_pixels(path)
    if rgb.ndim != 3 or rgb.shape[-1] != 3 or rgb.shape[0] < 1 or rgb.shape[1] < 1:
        raise InputError(f"{path}: unexpected image shape {rgb.shape}")
    _check_values(path, rgb, allow_nonfinite, allow_negative)
    return rgb, header


def _exr_pixels(path: str):
    """``(rgb, header)`` of an EXR file through the OpenEXR package (R, G, B; or Y as grey; or
    one RGB(A) channel), every failure an InputError naming the file."""
    import OpenEXR
    try:
        # the header alone first (fast): a deep or implausibly large file is refused before any pixel
        # is decoded (a damaged deep file's sample tables can take half a minute to fail)
        with OpenEXR.File(path, header_only=True) as f:
            _check_exr_header(path, dict(f.header()))
        with OpenEXR.File(path, separate_channels=True) as f:
            header = dict(f.header())
            ch = f.channels()
            names = list(ch.keys())
            _check_exr_header(path, header)
            def get(n):
                return np.asarray(ch[n].pixels, dtype=np.float32)
            if all(n in ch for n in "RGB"):
                rgb = np.stack([get("R"), get("G"), get("B")], -1)
            elif "Y" in ch:
                y = get("Y"); rgb = np.stack([y, y, y], -1)
            elif len(names) == 1 and np.asarray(ch[names[0]].pixels).ndim == 3:
                rgb = np.asarray(ch[names[0]].pixels, np.float32)[..., :3]
            else:
                raise InputError(f"{path}: expected R, G, B (or Y) channels, found {names}")
    except InputError:
        raise
    except Exception as e:   # OpenEXR raises RuntimeError, ValueError, TypeError on damaged files
        raise InputError(f"{path}: damaged or unreadable EXR ({type(e).__name__}: {e})") from None
    return rgb, header


def _check_exr_header(path: str, header: dict) -> None:
    """Refuse (InputError naming the file) a deep EXR (no flat pixels to read) or a data window of no
    pixels or more than 2**28."""
    kind = str(header.get("type", ""))
    if "deep" in kind.lower():
        raise InputError(f"{path}: a deep EXR ({kind}); expected a flat scanline or tiled image")
    dw = header.get("dataWindow")
    if dw is not None:
        (x0, y0), (x1, y1) = np.asarray(dw[0]), np.asarray(dw[1])
        npx = (int(x1) - int(x0) + 1) * (int(y1) - int(y0) + 1)
        if npx <= 0 or npx > 1 << 28:
            raise InputError(f"{path}: implausible data window {dw}")


def _check_values(path, rgb, allow_nonfinite: bool, allow_negative: bool) -> None:
    bad = ~np.isfinite(rgb)
    if bad.any() and not allow_nonfinite:
        raise InputError(f"{path}: {int(bad.sum())} non-finite values (NaN or Inf); expected finite radiance "
                         f"(set lighting.clamp = true to clamp them to 0)")
    neg = rgb < 0
    if neg.any() and not allow_negative:
        raise InputError(f"{path}: {int(neg.sum())} negative values (min {float(np.nanmin(rgb)):.4g}); expected "
                         f"non-negative radiance (set lighting.clamp = true to clamp them to 0)")


#: The radiance image formats :func:`read_radiance_image` reads, by the file's first bytes.
RADIANCE_FORMATS = {"exr": "OpenEXR", "hdr": "Radiance RGBE (.hdr)", "pfm": "portable float map (.pfm)"}
_MAX_PIXELS = 1 << 28


def image_format(path) -> str | None:
    """``'exr'``, ``'hdr'`` or ``'pfm'`` from a file's first bytes (never its name), or None.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    str or None

    Examples
    --------
    >>> import os, tempfile
    >>> image_format(atomic_write_bytes(os.path.join(tempfile.mkdtemp(), "x.exr"), b"#?RADIANCE"))
    'hdr'
    """
    with open(path, "rb") as fh:
        head = fh.read(11)
    if head[:4] == b"\x76\x2f\x31\x01":
        return "exr"
    if head.startswith((b"#?RADIANCE", b"#?RGBE")):
        return "hdr"
    if head[:3] in (b"PF\n", b"Pf\n", b"PF\r", b"Pf\r", b"PF ", b"Pf "):
        return "pfm"
    return None


def _hdr_size(path: str, data: bytes) -> tuple[int, int]:
    """(height, width) from a Radiance header; InputError if it is damaged or not ``-Y H +X W``."""
    import re
    end = data.find(b"\n\n")
    if end < 0:
        raise InputError(f"{path}: damaged Radiance .hdr (no end of header within {len(data)} bytes)")
    lines = data[:end].split(b"\n")
    fmt = [ln for ln in lines if ln.startswith(b"FORMAT=")]
    if fmt and fmt[0].strip() != b"FORMAT=32-bit_rle_rgbe":
        raise InputError(f"{path}: Radiance .hdr {fmt[0].decode('latin-1')!r}; expected FORMAT=32-bit_rle_rgbe")
    nl = data.find(b"\n", end + 2)
    res = data[end + 2:nl if nl >= 0 else len(data)].decode("latin-1").strip()
    m = re.fullmatch(r"-Y (\d{1,9}) \+X (\d{1,9})", res)
    if not m:
        raise InputError(f"{path}: damaged or unsupported Radiance .hdr: resolution line {res[:40]!r}; expected "
                         f"'-Y HEIGHT +X WIDTH' (rows top to bottom)")
    return int(m.group(1)), int(m.group(2))


def _pfm_size(path: str, data: bytes, file_size: int) -> tuple[int, int, int]:
    """(height, width, channels) from a PFM header, checked against the file's size."""
    import re
    m = re.match(rb"P([Ff])\s+(\d{1,9})\s+(\d{1,9})\s+([-+0-9.eE]+)\s", data)
    if not m:
        raise InputError(f"{path}: damaged .pfm header; expected 'PF' or 'Pf', width, height and scale")
    ch = 3 if m.group(1) == b"F" else 1
    W, H = int(m.group(2)), int(m.group(3))
    need = m.end() + W * H * ch * 4
    if W >= 1 and H >= 1 and W * H <= _MAX_PIXELS and file_size < need:
        raise InputError(f"{path}: truncated .pfm: {file_size} bytes, a {W} x {H} map needs {need}")
    return H, W, ch


def read_radiance_image(path, *, allow_nonfinite: bool = False, allow_negative: bool = False) -> np.ndarray:
    """A linear RGB image (H, W, 3) float32 from an OpenEXR, Radiance ``.hdr`` or ``.pfm`` file.

    The format is told by the file's first bytes, not its name. EXR goes through
    :func:`read_exr`; ``.hdr`` (RGBE, 8 bits of mantissa per channel under a shared exponent)
    and ``.pfm`` (float32, rows stored bottom to top) go through Mitsuba's ``mi.Bitmap``, the
    reader Mitsuba's own ``envmap`` uses, after their headers are checked here (size, a
    resolution Mitsuba can hold, a file long enough for it), so a damaged file is an
    InputError naming it rather than a crash or an allocation of gigabytes. A one-channel map
    (PFM ``Pf``) is grey: R = G = B.

    Parameters
    ----------
    path : str or path-like
    allow_nonfinite, allow_negative : bool
        Accept NaN / Inf and negative values (else an InputError says how many).

    Returns
    -------
    numpy.ndarray, (H, W, 3) float32, row 0 at the top.

    Raises
    ------
    InputError
        Missing, unknown format, damaged, or values out of range (the message names the file).

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from furprt.jit import mi
    >>> a = np.array([[[1.0, 2.0, 3.0], [0.5, 0.25, 4.0]]], np.float32)
    >>> p = os.path.join(tempfile.mkdtemp(), "m.pfm")
    >>> mi.Bitmap(a).write(p)
    >>> bool(np.array_equal(read_radiance_image(p), a))
    True
    """
    path = str(path)
    if not os.path.isfile(path):
        raise InputError(f"{path}: file not found")
    fmt = image_format(path)
    if fmt is None:
        raise InputError(f"{path}: not a radiance image: expected OpenEXR, Radiance .hdr (#?RADIANCE / #?RGBE) or "
                         f".pfm (PF / Pf) by its first bytes")
    if fmt == "exr":
        return read_exr(path, allow_nonfinite=allow_nonfinite, allow_negative=allow_negative)[0]
    H, W, ch = _radiance_size(path, fmt)
    rgb = _read_bitmap(path, fmt, (H, W, ch))
    rgb = np.repeat(rgb, 3, -1) if rgb.shape[-1] == 1 else np.ascontiguousarray(rgb[..., :3])
    _check_values(path, rgb, allow_nonfinite, allow_negative)
    return rgb


def _radiance_size(path: str, fmt: str) -> tuple[int, int, int]:
    """``(H, W, channels)`` from the header of a ``.hdr`` or ``.pfm`` file, checked: a plausible
    size, and a file long enough for it (Mitsuba allocates the whole image before it reads a byte)."""
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
    if fmt == "hdr":
        H, W = _hdr_size(path, head)
        ch = 3
    else:
        H, W, ch = _pfm_size(path, head, size)
    if H < 1 or W < 1 or H * W > _MAX_PIXELS:
        raise InputError(f"{path}: implausible image size {W} x {H} in its {RADIANCE_FORMATS[fmt]} header")
    if fmt == "hdr":
        # the fewest bytes RGBE pixels take: flat (4 a pixel), or per scanline a 4-byte mark and, per channel,
        # at least one 2-byte run per 127 pixels; Mitsuba allocates the whole image before it reads a byte
        need = H * (4 + 8 * -(-W // 127)) if 8 <= W <= 0x7FFF else 4 * W * H
        if size - head.find(b"\n", head.find(b"\n\n") + 2) - 1 < need:
            raise InputError(f"{path}: truncated Radiance .hdr: {size} bytes, too few for {W} x {H} RGBE pixels")
    return H, W, ch


def _read_bitmap(path: str, fmt: str, shape: tuple[int, int, int]) -> np.ndarray:
    """The pixels of a ``.hdr`` or ``.pfm`` file through ``mi.Bitmap`` (H, W, 1 | 3 | 4), checked
    against the header's ``shape``."""
    H, W, ch = shape
    from .jit import mi
    try:
        bmp = mi.Bitmap(path)
        rgb = np.array(bmp, dtype=np.float32, copy=True)
    except Exception as e:     # Mitsuba raises RuntimeError (damaged data), MemoryError
        msg = " ".join(str(e).split())
        raise InputError(f"{path}: damaged or unreadable {RADIANCE_FORMATS[fmt]} ({type(e).__name__}: {msg})") from None
    if rgb.ndim == 2:
        rgb = rgb[..., None]
    if rgb.shape[:2] != (H, W) or rgb.shape[-1] not in (1, 3, 4) or (fmt == "pfm" and rgb.shape[-1] != ch):
        raise InputError(f"{path}: {RADIANCE_FORMATS[fmt]} read as {rgb.shape}; its header says {W} x {H} x {ch}")
    return rgb


def write_exr(path, channels: dict[str, np.ndarray] | np.ndarray, metadata: dict | None = None, *,
              half: bool = False) -> Path:
    """Write float32 channels with metadata to an EXR file, atomically (ZIP compression).

    Parameters
    ----------
    path : str or path-like
    channels : dict or numpy.ndarray
        ``{name: (H, W) array}``; an (H, W, 3) array means R, G, B, an (H, W) one Y.
    metadata : dict, optional
        Header attributes ``furprt.KEY``: strings as they are, anything else as JSON.
    half : bool
        Store the channels as half floats (what an HDR viewer needs, half the size).

    Returns
    -------
    pathlib.Path
        ``path``.

    Examples
    --------
    >>> import os, tempfile
    >>> p = write_exr(os.path.join(tempfile.mkdtemp(), "a.exr"), np.ones((2, 3, 3)), {"spp": 4})
    >>> img, head = read_exr(p)
    >>> img.shape, head["furprt.spp"]
    ((2, 3, 3), '4')
    """
    import OpenEXR
    path = Path(path)
    if isinstance(channels, np.ndarray):
        a = np.asarray(channels, np.float32)
        if a.ndim == 2:
            channels = {"Y": a}
        else:
            channels = {n: a[..., i] for i, n in enumerate("RGB")}
    dtype = np.float16 if half else np.float32
    chans = {k: OpenEXR.Channel(np.ascontiguousarray(v, dtype=dtype)) for k, v in channels.items()}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for k, v in (metadata or {}).items():
        header[f"furprt.{k}"] = v if isinstance(v, str) else json.dumps(v, sort_keys=True, default=str)
    def fill(fd, tmp):
        os.close(fd)
        with OpenEXR.File(header, chans) as f:
            f.write(tmp)
    return _replace_from_tmp(path, fill)
