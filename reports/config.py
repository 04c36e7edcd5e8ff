"""The configuration of the method in one study row: built once from the scene and the sweep.

``Config.from_scene(scene, **sweep)`` takes every unset parameter from the scene's ``[prt]``
section (and ``fur.alpha``): the scene keys are the defaults of every command, and a sweep
value or an explicit flag overrides them. ``Config.from_row(row)`` reads it back from a result
row; ``config.scene_for(base)`` is the one place where a configuration becomes a scene (the
alpha and the ``[prt]`` values applied to the study's base scene).

>>> from furprt.model.spec import load_scene
>>> cfg = Config.from_scene(load_scene("sphere"), poly_order=2)
>>> (cfg.subset, cfg.poly_order, cfg.sh_bands, cfg.tau)
('1,4,7,10,13,16', 2, 6, 'traced')
>>> Config.from_row(cfg.as_dict()) == cfg
True
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, fields, replace

from furprt.errors import ParameterError
from furprt.method import compress as layer_fit
from furprt.model.spec import coerce_value, format_subset, parse_subset


__all__ = ["Config", "PRT_KEYS", "parse_subsets"]

#: The ``[prt]`` keys a Config carries (plus ``fur.alpha``).
PRT_KEYS = ("subset", "poly_order", "sh_bands", "samples", "tau", "transfer_at", "window", "pixel_samples", "seed")


@dataclass(frozen=True)
class Config:
    """One configuration of the method.

    Parameters
    ----------
    scene : the scene as the study names it (built-in name or TOML path).
    subset : "all" or the 1-based layers computed and fitted, e.g. "1,4,7,10,13,16".
    poly_order : order of the layer polynomial; -1 = no polynomial (the computed layers, linearly
        interpolated between subset layers).
    sh_bands : SH bands (bands^2 coefficients).
    samples : transfer directions per point.
    alpha : attenuation coefficient (per unit length in hair).
    tau : "traced" or "planar".
    transfer_at : "vertices" (the method) or "points" (per shading point, approximation off).
    window : SH window ("none", "hanning", "lanczos").
    pixel_samples : sub-pixel samples per pixel and per group of the relighting renderer.
    seed : seed of the transfer's direction samples.
    compress : a transfer compression of :mod:`furprt.method.codecs` (``"pca-layers:4"``,
        ``"cpca:32x4+u8"``, ...) applied to the computed layers instead of the polynomial
        (``poly_order`` is then the codec's order for ``poly:P``, else -1); ``""`` (default) = the
        polynomial of ``poly_order`` as before, and the configuration's key is the one it had
        before this field existed.
    bounces : bounce passes of the interreflected transfer (:mod:`furprt.method.bounce`, the
        scene's ``prt.bounces``); 0 (default) = the direct transfer, and the configuration's key
        is the one it had before this field existed.
    """
    scene: str
    subset: str
    poly_order: int
    sh_bands: int
    samples: int
    alpha: float
    tau: str
    transfer_at: str = "vertices"
    window: str = "none"
    pixel_samples: int = 4
    seed: int = 0
    compress: str = ""
    bounces: int = 0

    # ---------------------------------------------------------------- construction
    @classmethod
    def from_scene(cls, scene, name: str | None = None, *, check: bool = True, **values) -> "Config":
        """The scene's ``[prt]`` defaults (and ``fur.alpha``), with ``values`` overriding them.

        Values are validated as the scene's own keys are (same ranges and choices); a subset
        that cannot determine the polynomial is a ParameterError.

        Parameters
        ----------
        scene : the :class:`~furprt.model.spec.Scene`.
        name : the scene's name in the configuration (default: the name it was loaded by).
        check : refuse a subset that cannot determine the polynomial (:meth:`check_fit`).
        **values : :data:`PRT_KEYS` and ``alpha``; None keeps the scene's.

        Returns
        -------
        Config

        Raises
        ------
        ParameterError
            An unknown key, a value out of its range or choices, or a subset too small for the order.

        Examples
        --------
        >>> from furprt.model.spec import load_scene
        >>> Config.from_scene(load_scene("sphere"), subset="16,1", poly_order=1).subset
        '1,16'
        """
        bad = set(values) - set(PRT_KEYS) - {"alpha", "compress", "bounces"}
        if bad:
            raise ParameterError(f"unknown configuration keys {sorted(bad)}; valid: {', '.join(PRT_KEYS + ('alpha',))}")
        p = scene.data["prt"]
        K = scene.data["fur"]["layers"]
        d = {k: p[k] for k in PRT_KEYS}
        d["alpha"] = scene.data["fur"]["alpha"]
        d["bounces"] = p.get("bounces", 0)
        for k, v in values.items():
            if v is not None:
                d[k] = v
        d["compress"], order = _compress(d.get("compress") or "")
        if order is not None:
            d["poly_order"] = order
        sub = parse_subset(d["subset"], K, where="subset")
        d["subset"] = format_subset(sub)
        for k in ("poly_order", "sh_bands", "samples", "pixel_samples", "seed", "bounces"):
            d[k] = _check_field(k, d[k])
        d["alpha"] = float(_check_field("alpha", d["alpha"], section="fur"))
        for k in ("tau", "transfer_at", "window"):
            _check_field(k, d[k])
        cfg = cls(scene=name or scene.source_name, **d)
        if check:
            cfg.check_fit(K)
        return cfg

    @classmethod
    def from_row(cls, row: dict) -> "Config":
        """The configuration a result row was measured with.

        Parameters
        ----------
        row : a result row (its configuration columns).

        Returns
        -------
        Config

        Examples
        --------
        >>> c = Config("sphere", "all", 1, 2, 8, 0.0, "planar")
        >>> Config.from_row(dict(c.as_dict(), status="ok")) == c
        True
        """
        try:
            return cls(**{f.name: row[f.name] if f.name not in ("compress", "bounces") else
                          (row.get(f.name) or f.default) for f in fields(cls)})
        except KeyError as e:
            raise ParameterError(f"result row {row.get('key', '?')}: missing configuration field {e}") from None

    def with_(self, **changes) -> "Config":
        """This configuration with ``changes`` (field = value) applied.

        Parameters
        ----------
        **changes
            Field names and their new values.

        Returns
        -------
        Config
            A new configuration (this one is frozen).

        Examples
        --------
        >>> Config("s", "all", 1, 2, 8, 0.0, "planar").with_(seed=3).seed
        3
        """
        return replace(self, **changes)

    # ---------------------------------------------------------------- properties
    def layer_numbers(self, K: int) -> tuple[int, ...]:
        """The 1-based layers of the subset (all K for 'all'): the form every consumer takes.

        Parameters
        ----------
        K : int
            The scene's layers.

        Returns
        -------
        tuple of int
            Sorted 1-based layers.

        Examples
        --------
        >>> Config("s", "1,4,16", 3, 2, 8, 0.0, "planar").layer_numbers(16), Config("s", "all", 1, 2, 8, 0.0,
        ...                                                                          "planar").layer_numbers(3)
        ((1, 4, 16), (1, 2, 3))
        """
        return layer_fit.subset_layers(self.subset, K)

    def check_fit(self, K: int) -> None:
        """Refuse a subset that cannot determine the polynomial (:func:`furprt.method.compress.check_fit`),
        or a codec rank the subset cannot hold.

        Parameters
        ----------
        K : int
            The scene's layers.

        Raises
        ------
        ParameterError
            The polynomial order needs more layers than the subset has, or ``pca-layers:R`` has R above them.
        """
        n = len(self.layer_numbers(K))
        if self.compress:
            from furprt.method.codecs import parse_compress
            name, params, _ = parse_compress(self.compress)
            if name == "pca-layers" and params[0] > n:
                raise ParameterError(f"{self.compress}: rank must be 1..{n} (the computed layers of the subset "
                                     f"{self.subset})")
        layer_fit.check_fit(self.poly_order, n, self.subset)

    def as_dict(self) -> dict:
        """The configuration's fields as a dict (a result row's configuration columns).

        Returns
        -------
        dict
        """
        return asdict(self)

    def key(self, *context) -> str:
        """Content key of the configuration (and of any ``context``, e.g. the study's scene and GT settings).

        Parameters
        ----------
        *context : JSON-able values the row's meaning depends on besides the configuration.

        Returns
        -------
        str: :meth:`hash_of` the fields and the context (a study row's ``key``).

        Examples
        --------
        >>> c = Config("sphere", "all", 1, 2, 8, 0.0, "planar")
        >>> len(c.key()), c.key() == c.key("other context")
        (16, False)
        """
        d = asdict(self)
        if not d["compress"]:
            d.pop("compress")                 # the keys of the configurations before compress existed
        if not d["bounces"]:
            d.pop("bounces")                  # ... and before bounces existed
        return self.hash_of(d, list(context))

    @staticmethod
    def hash_of(*parts) -> str:
        """A 16-hex-digit content hash of JSON-able parts.

        Parameters
        ----------
        *parts : JSON-able values (keys sorted; other objects by ``str``).

        Returns
        -------
        str: the first 16 hex digits of the SHA-256 of their JSON.

        Examples
        --------
        >>> Config.hash_of({"b": 1, "a": 2}) == Config.hash_of({"a": 2, "b": 1})
        True
        """
        return hashlib.sha256(json.dumps(list(parts), sort_keys=True, default=str).encode()).hexdigest()[:16]

    def scene_for(self, base):
        """The scene of this configuration: ``base`` with alpha and the ``[prt]`` values applied.

        Parameters
        ----------
        base : the study's scene (its overrides applied).

        Returns
        -------
        Scene: ``base`` with ``fur.alpha`` and every ``prt.*`` key of this configuration.

        Examples
        --------
        >>> from furprt.model.spec import load_scene
        >>> sc = Config("sphere", "1,16", 1, 2, 8, 5.0, "planar").scene_for(load_scene("sphere"))
        >>> sc.prt.subset, sc.fur.alpha
        ([1, 16], 5.0)
        """
        ov = {f"prt.{k}": getattr(self, k) for k in PRT_KEYS}
        ov["prt.subset"] = parse_subset(self.subset, where="subset")
        ov["fur.alpha"] = self.alpha
        ov["prt.bounces"] = self.bounces
        return base.with_overrides(ov)

    def label(self) -> str:
        """A one-line description of the configuration, for tables and plots.

        Returns
        -------
        str
        """
        return ((f"compress {self.compress}, " if self.compress else "")
                + (f"{self.bounces} bounces, " if self.bounces else "")
                + f"subset {self.subset}, order {self.poly_order}, {self.sh_bands} bands, {self.samples} samples, "
                f"tau {self.tau}, alpha {self.alpha:g}, {self.transfer_at}")


def _compress(spec: str):
    """A configuration's compress value: (canonical spec or "", the poly_order it implies or None)."""
    if not spec:
        return "", None
    from furprt.method.codecs import check_spec, parse_compress
    name, params, _ = parse_compress(spec)
    canon = check_spec(spec, 10 ** 9, 10 ** 9, 10 ** 9)       # the syntax; the sizes are checked by check_fit
    return canon, (params[0] if name == "poly" else -1)


def _check_field(k, v, section="prt"):
    """Validate one value against the scene schema's field (range, choices)."""
    return coerce_value(section, k, v, source="configuration")


def parse_subsets(text, K: int | None = None) -> list[str]:
    """'1,4,7,10,13,16;1,6,11,16;all' -> ['1,4,7,10,13,16', '1,6,11,16', 'all'] (each canonical).

    Each item is parsed by the scene schema's subset parser (:func:`furprt.model.spec.parse_subset`).

    Parameters
    ----------
    text : ';'-separated subsets, or a list of them (text or lists of 1-based layers).
    K : number of layers (checks the range when given).

    Returns
    -------
    list of canonical subset texts (sorted layers, or 'all').

    Examples
    --------
    >>> parse_subsets("16,1;all")
    ['1,16', 'all']
    """
    if isinstance(text, (list, tuple)):
        items = list(text)
    else:
        items = [s.strip() for s in str(text).split(";") if s.strip()]
    if not items:
        raise ParameterError(f"subsets {text!r}: expected ';'-separated layer lists or 'all'")
    return [format_subset(parse_subset(s, K, where="subset")) for s in items]
