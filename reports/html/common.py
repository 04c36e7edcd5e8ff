"""What every part of the report shares: escaping, number formats, assets, image payloads."""
from __future__ import annotations

import base64
import html

import numpy as np

from furprt.imaging import png_bytes

from ..results import display

__all__ = ["E", "asset", "img_payload", "png_uri", "disp", "fmt"]

#: HTML escaping of every user-provided string.
E = html.escape


def asset(name: str) -> bytes:
    """A report asset (package data of ``furprt.reports``).

    Parameters
    ----------
    name : str
        The file's name under ``furprt/reports/assets``.

    Returns
    -------
    bytes

    Raises
    ------
    EnvironmentProblem
        The file is missing from the installation.

    Examples
    --------
    >>> b"furprt" in asset("report.js")
    True
    """
    from importlib.resources import files
    try:
        return (files("furprt.reports") / "assets" / name).read_bytes()
    except (FileNotFoundError, ModuleNotFoundError):
        from furprt.errors import EnvironmentProblem
        raise EnvironmentProblem(f"the report asset {name!r} is missing from this installation of furprt "
                                 f"(package data furprt.reports/assets); reinstall furprt") from None


def img_payload(a, norm):
    """A float image as the JSON payload ``report.js`` draws: size, display scale, base64 float32.

    Parameters
    ----------
    a : (H, W, 3) linear image.
    norm : the scale that maps it to display (1 / its 99th percentile, say).

    Returns
    -------
    dict with ``w``, ``h``, ``norm``, ``data``.

    Examples
    --------
    >>> img_payload(np.zeros((2, 3, 3)), 1.0)["w"]
    3
    """
    a = np.ascontiguousarray(np.nan_to_num(a).astype(np.float32))
    return {"w": int(a.shape[1]), "h": int(a.shape[0]), "norm": float(norm),
            "data": base64.b64encode(a.tobytes()).decode()}


def png_uri(rgb) -> str:
    """A PNG data URI of an 8-bit or [0, 1] float RGB image.

    Parameters
    ----------
    rgb : (H, W, 3) array.

    Returns
    -------
    str

    Examples
    --------
    >>> png_uri(np.zeros((2, 2, 3))).startswith("data:image/png;base64,")
    True
    """
    return "data:image/png;base64," + base64.b64encode(png_bytes(rgb)).decode()


def disp(r, key):
    """A row's metric as text with its uncertainty (:func:`furprt.reports.results.display`), escaped.

    Parameters
    ----------
    r : a result row.
    key : a metric column, e.g. ``direct_rmse``.

    Returns
    -------
    str

    Examples
    --------
    >>> disp({"direct_rmse": 0.5, "direct_rmse_total_display": "0.5 ± 0.1"}, "direct_rmse")
    '0.5 ± 0.1'
    """
    d = display(r, key)
    if d is not None:
        return E(str(d))
    return fmt(r.get(key))


def fmt(v):
    """A cell value as escaped text: 4 significant digits, yes/no, empty for None.

    Parameters
    ----------
    v : any value.

    Returns
    -------
    str

    Examples
    --------
    >>> fmt(0.000123456), fmt(True), fmt(None)
    ('0.0001235', 'yes', '')
    """
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if v != v:
            return "nan"
        return f"{v:.4g}"
    if v is None:
        return ""
    return E(str(v))
