"""Value coercion: how a value of each schema kind is read and checked.

:data:`COERCERS` maps a :class:`~furprt.model.spec.schema.Field`'s ``kind`` to the function that
reads it (one entry per kind, as :data:`furprt.reports.metrics.METRICS` maps a metric name to
its function); :func:`coerce_value` is the dispatcher for one ``section.key``. Every refusal is
a :class:`~furprt.errors.SpecError` naming the source, the key, what was expected and the value.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ...errors import SpecError
from .schema import SCHEMA, Field

__all__ = ["COERCERS", "Where", "coerce", "coerce_value", "parse_subset", "format_subset"]


@dataclass(frozen=True)
class Where:
    """Where a value comes from: the source (file or ``'configuration'``), the key and the folder
    that relative paths are relative to.

    Parameters
    ----------
    source : str
        The scene file, ``"scene 'sphere'"`` or another origin of the value.
    key : str
        ``'section.key'``.
    base_dir : pathlib.Path
        The folder a relative data path is resolved against.

    Examples
    --------
    >>> from pathlib import Path
    >>> str(Where("scene 'sphere'", "fur.alpha", Path(".")))
    "scene 'sphere': key 'fur.alpha'"
    """
    source: str
    key: str
    base_dir: Path

    def __str__(self) -> str:
        return f"{self.source}: key '{self.key}'"


def _number(v, source, key, integer=False):
    """``v`` as a finite float, or an int (an integral float is accepted); SpecError otherwise."""
    where = Where(source, key, Path())
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SpecError(f"{where}: expected {'an integer' if integer else 'a number'}, got {v!r}")
    if integer and not isinstance(v, int):
        if float(v).is_integer():
            return int(v)
        raise SpecError(f"{where}: expected an integer, got {v!r}")
    if not integer and not math.isfinite(float(v)):
        raise SpecError(f"{where}: expected a finite number, got {v!r}")
    return int(v) if integer else float(v)


def _check_range(x, f: Field, where: Where):
    if f.lo is not None and (x < f.lo or (f.lo_open and x == f.lo)):
        raise SpecError(f"{where}: expected a value {'>' if f.lo_open else '>='} {f.lo}"
                        f"{'' if f.hi is None else f' and <= {f.hi}'}, got {x!r}")
    if f.hi is not None and x > f.hi:
        raise SpecError(f"{where}: expected a value <= {f.hi}, got {x!r}")


def _vec(v, n, where: Where, integer=False):
    key = where.key
    if not isinstance(v, (list, tuple)) or len(v) != n:
        hint = None
        if isinstance(v, str) and "," in v:       # `--set camera.resolution=32,32`: a bare comma list is a string
            parts = [x.strip() for x in v.split(",")]
            hint = (f"values are TOML and a list needs brackets: write [{', '.join(parts)}] "
                    f"(--set {key}=[{','.join(parts)}]; in a scene file {key.partition('.')[2]} = [{', '.join(parts)}])")
        raise SpecError(f"{where}: expected a list of {n} numbers, got {v!r}", hint=hint)
    return [_number(x, where.source, key, integer) for x in v]


# ------------------------------------------------------------------ one reader per kind
def _int(f: Field, v, where: Where) -> int:
    x = _number(v, where.source, where.key, integer=True)
    _check_range(x, f, where)
    return x


def _float(f: Field, v, where: Where) -> float:
    x = _number(v, where.source, where.key)
    _check_range(x, f, where)
    return x


def _bool(f: Field, v, where: Where) -> bool:
    if not isinstance(v, bool):
        raise SpecError(f"{where}: expected true or false, got {v!r}")
    return v


def _str(f: Field, v, where: Where) -> str:
    if not isinstance(v, str):
        raise SpecError(f"{where}: expected a string, got {v!r}")
    if f.choices and v not in f.choices:
        raise SpecError(f"{where}: expected one of {', '.join(map(repr, f.choices))}, got {v!r}")
    return v


def _data(f: Field, v, where: Where) -> str:
    """A data registry key as it is, or a file path made absolute (relative to ``where.base_dir``)."""
    if not isinstance(v, str) or not v:
        raise SpecError(f"{where}: expected a data registry key or a file path, got {v!r}")
    from ...data import is_key
    if is_key(v):
        return v
    p = Path(os.path.expanduser(v))
    if not p.is_absolute():
        p = (where.base_dir / p)
    return str(p.resolve())


def _vec3(f: Field, v, where: Where) -> list[float]:
    x = _vec(v, 3, where)
    if f.nonzero and sum(c * c for c in x) == 0:
        raise SpecError(f"{where}: expected a non-zero vector, got {v!r}")
    return x


def _vec2i(f: Field, v, where: Where) -> list[int]:
    x = _vec(v, 2, where, integer=True)
    if not all(1 <= c <= 8192 for c in x):
        raise SpecError(f"{where}: expected two integers in 1..8192, got {v!r}")
    return x


def _rgb(f: Field, v, where: Where) -> list[float]:
    x = _vec(v, 3, where)
    if not all(0 <= c <= 1 for c in x):
        raise SpecError(f"{where}: expected three reflectances in [0, 1], got {v!r}")
    return x


def _rgb_any(f: Field, v, where: Where) -> list[float]:
    x = _vec(v, 3, where)
    if not all(c >= 0 for c in x):
        raise SpecError(f"{where}: expected three non-negative values, got {v!r}")
    return x


def _rgb_or_list(f: Field, v, where: Where):
    """One reflectance, or a list of them (one per layer: the count is checked with the scene)."""
    if isinstance(v, (list, tuple)) and v and isinstance(v[0], (list, tuple)):
        return [coerce(_RGB, c, where) for c in v]
    return _rgb(_RGB, v, where)


_RGB = Field("rgb", None, "one reflectance of an rgb_or_list")


def _intlist(f: Field, v, where: Where):
    return parse_subset(v, None, where=str(where))


#: How a value of each schema kind is read: ``COERCERS[kind](field, value, where)`` returns the
#: value in its canonical form or raises SpecError (a value given as None is handled by
#: :func:`coerce`, before the kind's reader).
COERCERS: dict[str, Callable[[Field, Any, Where], Any]] = {
    "int": _int, "float": _float, "bool": _bool, "str": _str, "data": _data, "vec3": _vec3, "vec2i": _vec2i,
    "rgb": _rgb, "rgb_any": _rgb_any, "rgb_or_list": _rgb_or_list, "intlist": _intlist,
}
_unknown = {f"{s}.{k}": f.kind for s, fs in SCHEMA.items() for k, f in fs.items() if f.kind not in COERCERS}
if _unknown:
    raise TypeError(f"schema keys of a kind without a reader in COERCERS: {_unknown}")


def coerce(f: Field, v, where: Where):
    """Read one value as field ``f``: None for an absent optional key, else ``COERCERS[f.kind]``.

    Parameters
    ----------
    f : Field
        The schema field.
    v : Any
        The value as written (TOML, or a ``--set`` override).
    where : Where
        Its source and key (for the message) and the folder of relative paths.

    Returns
    -------
    Any
        The value in canonical form (float, int, list of floats, absolute path, ...).

    Raises
    ------
    SpecError
        A required value is missing, or the value is of the wrong type or out of range.

    Examples
    --------
    >>> from pathlib import Path
    >>> from furprt.model.spec import SCHEMA
    >>> coerce(SCHEMA["fur"]["layers"], 8.0, Where("f.toml", "fur.layers", Path(".")))
    8
    """
    if v is None:
        if f.optional:
            return None
        raise SpecError(f"{where}: a value is required")
    return COERCERS[f.kind](f, v, where)


def parse_subset(value, K: int | None = None, *, where: str = "subset") -> list[int] | None:
    """The one parser of a layer subset: 1-based layer numbers, sorted; None means all layers.

    Parameters
    ----------
    value : None, str or sequence of int
        ``None``, ``"all"``, ``"1,4,7"`` (``;`` also separates) or a list of integers.
    K : int, optional
        The number of layers: with it, every layer must be in 1..K.
    where : str
        What the message of a refusal names.

    Returns
    -------
    list of int or None
        The sorted layers, or None for all layers.

    Raises
    ------
    SpecError
        Not a list of layers, a repeated layer, or a layer out of range (naming ``where``).

    Examples
    --------
    >>> parse_subset("16,1, 4"), parse_subset("all"), format_subset([1, 4, 16])
    ([1, 4, 16], None, '1,4,16')
    """
    if value is None or (isinstance(value, str) and value.strip().lower() == "all"):
        return None
    if isinstance(value, str):
        try:
            value = [int(s) for s in value.replace(";", ",").split(",") if s.strip()]
        except ValueError:
            raise SpecError(f"{where}: expected a comma-separated list of layer numbers or 'all', got {value!r}") from None
    if not isinstance(value, (list, tuple)) or not value:
        raise SpecError(f"{where}: expected a non-empty list of layer numbers or 'all', got {value!r}")
    sub = [_number(c, where, "subset", integer=True) if not isinstance(c, int) or isinstance(c, bool) else c
           for c in value]
    if len(set(sub)) != len(sub):
        raise SpecError(f"{where}: repeated layers in {sorted(sub)}")
    bad = [x for x in sub if not 1 <= x <= (K or x)]
    if bad:
        rng = f"1..{K}" if K is not None else "from 1"
        raise SpecError(f"{where}: layers are numbered {rng} (1 = skin), got {bad}")
    return sorted(sub)


def format_subset(sub) -> str:
    """Canonical text of a subset.

    Parameters
    ----------
    sub : sequence of int or None
        1-based layers, or None for all layers.

    Returns
    -------
    str
        ``'all'`` or the layers joined by commas, e.g. ``'1,4,7'``.

    Examples
    --------
    >>> format_subset(None), format_subset((1, 4, 7))
    ('all', '1,4,7')
    """
    return "all" if sub is None else ",".join(str(int(x)) for x in sub)


def coerce_value(section: str, key: str, value, source: str = "value"):
    """Validate one value as the schema's ``section.key`` (type, range, choices).

    Parameters
    ----------
    section, key : str
        The schema key, e.g. ``"fur"``, ``"alpha"``.
    value : Any
        The value to check.
    source : str
        What a refusal names as the value's origin.

    Returns
    -------
    Any
        The value in canonical form (a relative data path is made absolute against the working
        folder).

    Raises
    ------
    SpecError
        An unknown key, or a value the key refuses.

    Examples
    --------
    >>> coerce_value("fur", "alpha", 5)
    5.0
    >>> coerce_value("fur", "alpha", -1, source="configuration")
    Traceback (most recent call last):
    ...
    furprt.errors.SpecError: configuration: key 'fur.alpha': expected a value >= 0, got -1.0
    """
    if section not in SCHEMA or key not in SCHEMA[section]:
        raise SpecError(f"{source}: unknown key '{section}.{key}'")
    return coerce(SCHEMA[section][key], value, Where(source, f"{section}.{key}", Path.cwd()))
