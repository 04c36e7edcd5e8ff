"""Transfer compressions compared at equal bytes: a registry of codecs beside the polynomial.

Every codec takes the transfer computed at a layer subset, ``M`` float (L, V, n) (L layers of the
subset, V vertices, n = bands^2 SH coefficients), and stores a few arrays from which
:meth:`Encoded.decode` reconstructs the transfer of all K layers (float32 (K, V, n)). A spec
string names it (:func:`parse_compress`):

``none``
    the computed layers as float32 (today's uncompressed file; layers between subset layers
    are interpolated linearly).
``poly:P``
    the paper's Legendre polynomial of order P in the layer position, fitted from the subset
    (:func:`furprt.method.compress.fit_layers`); condition figure: the 2-norm condition number
    of the design matrix.
``pca-layers:R``
    a basis of R vectors over the layer axis learned from the computed layers (truncated SVD of
    the (L, V n) matrix after removing its per-layer mean): stores the mean (L), the basis (L, R)
    and the weights (R, V, n). Its error at the computed layers is the Eckart-Young residual
    (stated exactly); condition figure: the ratio of the first to the R-th singular value.
``cpca:CxR``
    clustered PCA after Sloan et al. 2003: the vertices' signals (their L n transfer values) are
    clustered by k-means (:func:`scipy.cluster.vq.kmeans2`, seeded) into C clusters; each cluster
    stores its mean and an R-vector PCA basis over the signal, each vertex its cluster index and R
    weights. (Sloan's iterative re-clustering by reconstruction error is not done: one k-means then
    per-cluster PCA.) Its error is the sum of the clusters' Eckart-Young residuals (stated exactly).
``f16`` / ``u8``
    quantization, alone (of the uncompressed layers) or composed after another codec with ``+``
    (``poly:3+f16``, ``cpca:32x4+u8``): every float array to float16 (relative error <= 2^-11 in
    float16's normal range, above 6.1e-5 in magnitude; absolute <= 2^-25 below it),
    or to 8 bits with a per-vertex scale and offset (float32 each) on every array with a vertex
    axis (absolute error <= half a step, (max - min) / 510 per vertex); arrays without a vertex
    axis (bases, means) stay float32.

The byte count (:attr:`Encoded.nbytes`) is the sum of the stored arrays' bytes: everything the
decoder reads besides the layer geometry (K and the subset) that an uncompressed file needs
too, and the spec string.

References
----------
.. [1] P.-P. Sloan, J. Hall, J. Hart, J. Snyder, "Clustered principal components for
   precomputed radiance transfer", ACM Transactions on Graphics 22(3) (SIGGRAPH 2003) 382-391.
.. [2] C. Eckart, G. Young, "The approximation of one matrix by another of lower rank",
   Psychometrika 1 (1936) 211-218.

Examples
--------
>>> import numpy as np
>>> from furprt.method.codecs import encode
>>> M = np.random.default_rng(0).normal(size=(6, 10, 4)).astype(np.float32)
>>> e = encode(M, (1, 4, 7, 10, 13, 16), 16, "pca-layers:6")
>>> e.nbytes, e.decode().shape
(1128, (16, 10, 4))
"""
from __future__ import annotations

import re
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, ParameterError
from .compress import interpolate_layers

__all__ = ["Encoded", "CODECS", "QUANT", "parse_compress", "check_spec", "encode", "decode_arrays",
           "uncompressed_bytes", "describe", "from_file_arrays"]

#: The base codecs and the syntax of their parameter.
CODECS = {"none": "", "poly": "P (order, >= 0)", "pca-layers": "R (rank, 1..L)",
          "cpca": "CxR (clusters 1..V x rank 1..L*n)"}
#: The quantizations (alone, or after a base codec with '+').
QUANT = ("f16", "u8")
_ARRAY_PREFIX = "c_"


def parse_compress(spec: str) -> tuple[str, tuple, str | None]:
    """Parse a compression spec into (base codec, its parameters, quantization or None).

    Parameters
    ----------
    spec : str
        ``none``, ``poly:P``, ``pca-layers:R``, ``cpca:CxR``, optionally followed by ``+f16`` or
        ``+u8``; ``f16`` or ``u8`` alone quantize the uncompressed layers.

    Returns
    -------
    (name, params, quant) : e.g. ``("cpca", (32, 4), None)``.

    Raises
    ------
    ParameterError
        naming the spec and the valid forms.

    Examples
    --------
    >>> parse_compress("poly:3+f16")
    ('poly', (3,), 'f16')
    >>> parse_compress("u8")
    ('none', (), 'u8')
    """
    text = str(spec).strip().lower()
    valid = ("expected one of " + ", ".join(f"{k}:{v.split(' ')[0]}" if v else k for k, v in CODECS.items())
             + ", optionally +f16 or +u8 (or f16 / u8 alone), e.g. poly:3, pca-layers:4, cpca:32x4, poly:3+f16")
    parts = text.split("+")
    quant = None
    if parts[-1] in QUANT:
        quant = parts.pop()
    if len(parts) > 1 or (not parts and quant is None):
        raise ParameterError(f"--compress {spec!r}: {valid}")
    base = parts[0] if parts else "none"
    m = re.fullmatch(r"(none|poly|pca-layers|cpca)(?::(.*))?", base)
    if not m:
        raise ParameterError(f"--compress {spec!r}: unknown method {base.split(':')[0]!r}; {valid}")
    name, arg = m.group(1), m.group(2)
    try:
        if name == "none":
            if arg is not None:
                raise ValueError
            return name, (), quant
        if arg is None:
            raise ValueError
        if name == "cpca":
            c, r = arg.split("x")
            return name, (int(c), int(r)), quant
        return name, (int(arg),), quant
    except ValueError:
        raise ParameterError(f"--compress {spec!r}: {name} takes {CODECS[name] or 'no parameter'}; "
                             f"{valid}") from None


def check_spec(spec: str, L: int, V: int, n: int) -> str:
    """Validate ``spec`` against the data's sizes before anything is computed; the canonical spec.

    Parameters
    ----------
    spec : compression spec (:func:`parse_compress`).
    L, V, n : computed layers, vertices, SH coefficients.

    Returns
    -------
    str, the canonical spec.

    Raises
    ------
    ParameterError
        a rank or cluster count larger than the data allows, or a subset too small for the
        polynomial order, naming the value and the limit.

    Examples
    --------
    >>> check_spec("cpca:500x4", 6, 100, 36)
    Traceback (most recent call last):
    ...
    furprt.errors.ParameterError: cpca:500x4: cluster count must be 1..100 (the vertices)
    """
    name, params, quant = parse_compress(spec)
    if name == "poly" and not 0 <= params[0] <= L - 1:
        raise ParameterError(f"poly:{params[0]}: order must be 0..{L - 1} (needs order + 1 layers in the subset, "
                             f"which has {L}); lower the order or add layers")
    if name == "pca-layers" and not 1 <= params[0] <= L:
        raise ParameterError(f"pca-layers:{params[0]}: rank must be 1..{L} (the computed layers of the subset)")
    if name == "cpca":
        C, r = params
        if not 1 <= C <= V:
            raise ParameterError(f"cpca:{C}x{r}: cluster count must be 1..{V} (the vertices)")
        if not 1 <= r <= L * n:
            raise ParameterError(f"cpca:{C}x{r}: rank must be 1..{L * n} (layers x coefficients of a vertex)")
    return _canonical(name, params, quant)


@dataclass
class Encoded:
    """A compressed transfer: the arrays to store and what decoding them needs.

    Parameters
    ----------
    spec : the canonical spec string (e.g. ``"cpca:32x4+f16"``).
    K : layers of the decoded transfer.
    layers : the 1-based computed layers (a tuple, increasing).
    shape : (L, V, n) of the encoded transfer.
    arrays : name -> array, everything the decoder reads (counted in :attr:`nbytes`).
    info : figures of the encoding (condition, residuals, stated error bound, timings).

    Examples
    --------
    >>> import numpy as np
    >>> e = encode(np.zeros((2, 5, 4), np.float32), (1, 4), 4, "poly:1+u8")
    >>> sorted(e.arrays), e.nbytes, sorted(e.file_arrays())[0]
    (['coeffs', 'coeffs.offset', 'coeffs.scale'], 80, 'c_coeffs')
    """
    spec: str
    K: int
    layers: tuple
    shape: tuple
    arrays: dict
    info: dict = field(default_factory=dict)

    @property
    def nbytes(self) -> int:
        """Bytes of the stored arrays (everything needed to decode besides K and the subset)."""
        return int(sum(np.asarray(a).nbytes for a in self.arrays.values()))

    def decode(self, layers_only: bool = False) -> np.ndarray:
        """The transfer, float32: all K layers (K, V, n), or (``layers_only``) at the computed layers (L, V, n).

        Parameters
        ----------
        layers_only : decode at the computed layers only.

        Returns
        -------
        float32 (K, V, n) or (L, V, n).

        Examples
        --------
        >>> encode(np.ones((2, 3, 1), np.float32), (1, 3), 3, "none").decode().shape
        (3, 3, 1)
        """
        return decode_arrays(self.spec, self.arrays, self.layers, self.K, self.shape, layers_only=layers_only)

    def file_arrays(self) -> dict:
        """The arrays as stored in a transfer file (prefixed names).

        Returns
        -------
        dict of ``c_NAME`` -> array.

        Examples
        --------
        >>> sorted(encode(np.ones((2, 3, 1), np.float32), (1, 3), 3, "none").file_arrays())
        ['c_layers']
        """
        return {_ARRAY_PREFIX + k: v for k, v in self.arrays.items()}


def _canonical(name, params, quant) -> str:
    s = name if name == "none" else f"{name}:{'x'.join(str(p) for p in params)}"
    return (quant if name == "none" else f"{s}+{quant}") if quant else s


def uncompressed_bytes(K: int, V: int, n: int) -> int:
    """Bytes of all K layers as float32 (the ratio's denominator).

    Parameters
    ----------
    K : number of layers.
    V : number of vertices.
    n : SH coefficients per vertex (bands squared).

    Returns
    -------
    int
        ``4 K V n``.

    Examples
    --------
    >>> uncompressed_bytes(16, 100, 36)
    230400
    """
    return int(K * V * n * 4)


def encode(M, layers, K: int, spec: str, *, seed: int = 0) -> Encoded:
    """Compress the transfer ``M`` (L, V, n) computed at the 1-based ``layers`` of K.

    Parameters
    ----------
    M : array (L, V, n).
    layers : the 1-based computed layers (len L, increasing, in 1..K).
    K : layers of the fur.
    spec : compression spec (:func:`parse_compress`).
    seed : seed of the k-means initialisation (cpca).

    Returns
    -------
    Encoded, with ``info`` holding ``encode_s``, ``error_rms`` and ``error_max`` (the round trip
    at the computed layers, measured), ``bound_rms`` (the round trip's RMS error stated a priori
    where the method has one: the least-squares or Eckart-Young residual, exact; a quantization's
    bound alone), ``bound_max_coeff`` (u8: half a step, the largest over the vertices) or
    ``bound_relative`` (f16: 2^-11), ``condition`` (NaN where none) and ``bytes``.

    Raises
    ------
    ParameterError
        an unknown method, a rank or cluster count larger than the data allows, a subset too
        small for the polynomial order, a layer outside 1..K (naming the value and the limit).

    Examples
    --------
    >>> import numpy as np
    >>> M = np.ones((4, 3, 1), np.float32)
    >>> e = encode(M, (1, 2, 3, 4), 4, "poly:1+f16")
    >>> e.spec, e.nbytes, float(e.decode().max())
    ('poly:1+f16', 12, 1.0)
    """
    name, params, quant = parse_compress(spec)
    M = np.asarray(M, np.float32)
    if M.ndim != 3:
        raise ParameterError(f"transfer of shape {M.shape}: expected (layers, vertices, coefficients)")
    L, V, n = M.shape
    from .compress import check_layers
    layers = check_layers(layers, K)
    if len(layers) != L:
        raise ParameterError(f"transfer has {L} layers but the subset names {len(layers)}")
    check_spec(spec, L, V, n)
    t0 = time.perf_counter()
    arrays, info = _BASE[name](M, layers, K, params, seed)
    if quant:
        arrays, qinfo = _quantize(arrays, quant, _VERTEX_AXIS[name])
        info.update(qinfo)
        info.pop("bound_rms", None)          # the base's bound no longer holds after quantization
        if name == "none":                   # the quantization's own bound is the round trip's
            info["bound_rms"] = (qinfo["bound_max_coeff"] if quant == "u8"
                                 else 2.0 ** -11 * float(np.sqrt(np.mean(M.astype(np.float64) ** 2))))
    info["encode_s"] = time.perf_counter() - t0
    enc = Encoded(_canonical(name, params, quant), int(K), layers, (L, V, n), arrays, info)
    R = enc.decode(layers_only=True).astype(np.float64) - M
    info.update(error_rms=float(np.sqrt(np.mean(R ** 2))), error_max=float(np.max(np.abs(R))),
                signal_rms=float(np.sqrt(np.mean(M.astype(np.float64) ** 2))), bytes=enc.nbytes,
                uncompressed_bytes=uncompressed_bytes(K, V, n))
    info.setdefault("condition", float("nan"))
    return enc


# ------------------------------------------------------------------------------ base codecs

def _none(M, subset, K, params, seed):
    return {"layers": M.astype(np.float32)}, {"bound_rms": 0.0}


def _poly(M, layers, K, params, seed):
    from .compress import fit_layers
    (order,) = params
    fit = fit_layers(M, layers, K, order)
    return {"coeffs": fit.coeffs}, {"condition": fit.condition, "residual_rms": fit.residual_rms,
                                    "bound_rms": fit.residual_rms}


def _svd_rank(X, r):
    """Truncated SVD of the centred rows of X (m, d): (mean (d,), basis (d, r), weights (m, r), dropped s^2, s)."""
    mean = X.mean(0)
    U, s, Vt = np.linalg.svd(X - mean, full_matrices=False)
    return mean, Vt[:r].T, U[:, :r] * s[:r], float(np.sum(s[r:] ** 2)), s


def _pca_layers(M, subset, K, params, seed):
    (r,) = params
    L, V, n = M.shape
    if not 1 <= r <= L:
        raise ParameterError(f"pca-layers:{r}: rank must be 1..{L} (the computed layers of the subset)")
    X = M.reshape(L, V * n).T.astype(np.float64)             # rows: one (vertex, coefficient); columns: layers
    mean, B, W, dropped, s = _svd_rank(X, r)
    cond = float(s[0] / s[r - 1]) if s[r - 1] > 0 else float("inf")
    return ({"mean": mean.astype(np.float32), "basis": B.astype(np.float32),
             "weights": W.T.reshape(r, V, n).astype(np.float32)},
            {"condition": cond, "bound_rms": float(np.sqrt(dropped / X.size)),
             "energy_kept": float(1 - dropped / max(np.sum(s ** 2), 1e-300))})


def _cpca(M, subset, K, params, seed):
    from scipy.cluster.vq import kmeans2
    C, r = params
    L, V, n = M.shape
    if not 1 <= C <= V:
        raise ParameterError(f"cpca:{C}x{r}: cluster count must be 1..{V} (the vertices)")
    if not 1 <= r <= L * n:
        raise ParameterError(f"cpca:{C}x{r}: rank must be 1..{L * n} (layers x coefficients of a vertex)")
    X = M.transpose(1, 0, 2).reshape(V, L * n).astype(np.float64)   # one row per vertex
    if C == 1:
        lab = np.zeros(V, np.int64)
    else:
        _, lab = kmeans2(X, C, minit="++", seed=np.random.default_rng(seed))
    means = np.zeros((C, L * n)); bases = np.zeros((C, L * n, r)); W = np.zeros((V, r)); dropped = 0.0
    for c in range(C):
        idx = np.flatnonzero(lab == c)
        if len(idx) == 0:
            continue
        mean, B, Wc, d, _ = _svd_rank(X[idx], r)
        k = B.shape[1]                          # a cluster smaller than r has fewer vectors
        means[c], bases[c, :, :k], W[idx, :k], dropped = mean, B, Wc, dropped + d
    idx_dtype = np.uint8 if C <= 256 else np.uint16 if C <= 65536 else np.uint32
    return ({"means": means.astype(np.float32), "bases": bases.astype(np.float32),
             "weights": W.astype(np.float32), "cluster": lab.astype(idx_dtype)},
            {"bound_rms": float(np.sqrt(dropped / X.size)), "clusters_used": int(len(np.unique(lab)))})


_BASE = {"none": _none, "poly": _poly, "pca-layers": _pca_layers, "cpca": _cpca}
#: per base codec: the vertex axis of each array (None: no vertex axis, not scaled per vertex by u8)
_VERTEX_AXIS = {"none": {"layers": 1}, "poly": {"coeffs": 1},
                "pca-layers": {"mean": None, "basis": None, "weights": 1},
                "cpca": {"means": None, "bases": None, "weights": 0, "cluster": None}}


# ------------------------------------------------------------------------------ quantization

def _quantize(arrays, quant, axes):
    out, bound = {}, 0.0
    for k, a in arrays.items():
        if a.dtype.kind != "f":
            out[k] = a
        elif quant == "f16":
            if np.max(np.abs(a), initial=0.0) > np.finfo(np.float16).max:
                raise ParameterError(f"f16: array {k!r} holds values beyond float16's range (max "
                                     f"{float(np.finfo(np.float16).max):g}); use u8 instead")
            out[k] = a.astype(np.float16)
        elif axes.get(k) is None:
            out[k] = a
        else:
            ax = axes[k]
            other = tuple(i for i in range(a.ndim) if i != ax)
            lo = a.min(axis=other, keepdims=True)
            step = (a.max(axis=other, keepdims=True) - lo) / 255.0
            safe = np.where(step > 0, step, 1.0)
            out[k] = np.clip(np.rint((a - lo) / safe), 0, 255).astype(np.uint8)
            out[k + ".offset"] = lo.reshape(-1).astype(np.float32)
            out[k + ".scale"] = step.reshape(-1).astype(np.float32)
            bound = max(bound, float(np.max(step)) / 2)
    info = {"quant": quant}
    if quant == "f16":
        info["bound_relative"] = 2.0 ** -11
    else:
        info["bound_max_coeff"] = bound
    return out, info


def _dequantize(arrays, quant, axes, where):
    out = {}
    for k, a in arrays.items():
        if k.endswith(".offset") or k.endswith(".scale"):
            continue
        if quant == "u8" and a.dtype == np.uint8 and axes.get(k) is not None:
            ax = axes[k]
            shape = [1] * a.ndim
            shape[ax] = a.shape[ax]
            try:
                lo = arrays[k + ".offset"].reshape(shape)
                st = arrays[k + ".scale"].reshape(shape)
            except (KeyError, ValueError):
                raise InputError(f"{where}: u8 array {k!r} lacks a per-vertex scale and offset of "
                                 f"{a.shape[ax]} values") from None
            out[k] = a.astype(np.float32) * st + lo
        else:
            out[k] = a.astype(np.float32) if a.dtype.kind == "f" else a
    return out


# ------------------------------------------------------------------------------ decoding

def decode_arrays(spec: str, arrays: dict, layers, K: int, shape, *, layers_only: bool = False,
                  where: str = "compressed transfer") -> np.ndarray:
    """Decode stored ``arrays`` (names without the file prefix) of codec ``spec``.

    Parameters
    ----------
    spec : the codec's canonical spec.
    arrays : name -> array as :attr:`Encoded.arrays`.
    layers : the 1-based computed layers; K : all layers.
    shape : (L, V, n) of the encoded transfer.
    layers_only : decode at the computed layers only (L, V, n) instead of all K layers.
    where : the file named in an error.

    Returns
    -------
    float32 (K, V, n) or (L, V, n).

    Raises
    ------
    InputError
        an array missing or of the wrong shape for ``shape`` (naming it and what was expected).

    Examples
    --------
    >>> import numpy as np
    >>> decode_arrays("none", {"layers": np.ones((2, 1, 1), np.float32)}, (1, 3), 3, (2, 1, 1))[:, 0, 0].tolist()
    [1.0, 1.0, 1.0]
    """
    name, params, quant = parse_compress(spec)
    L, V, n = (int(x) for x in shape)
    a = _dequantize(arrays, quant, _VERTEX_AXIS[name], where)
    want = _expected_shapes(name, params, L, V, n)
    for k, shp in want.items():
        if k not in a:
            raise InputError(f"{where}: codec {spec}: array {k!r} missing")
        if tuple(a[k].shape) != shp:
            raise InputError(f"{where}: codec {spec}: array {k!r} has shape {tuple(a[k].shape)}, expected {shp}")
    if name == "poly":
        from .compress import PolyFit
        fit = PolyFit(params[0], K, tuple(layers), a["coeffs"], float("nan"), float("nan"))
        return fit.evaluate(layers if layers_only else None)
    if name == "none":
        T = a["layers"]
    elif name == "pca-layers":
        T = (a["basis"] @ a["weights"].reshape(params[0], V * n) + a["mean"][:, None]).reshape(L, V, n)
    else:
        lab = a["cluster"].astype(np.int64)
        if lab.size and lab.max() >= params[0]:
            raise InputError(f"{where}: codec {spec}: cluster index {int(lab.max())} >= {params[0]} clusters")
        X = a["means"][lab] + np.einsum("vdr,vr->vd", a["bases"][lab], a["weights"])
        T = X.reshape(V, L, n).transpose(1, 0, 2)
    T = np.ascontiguousarray(T, np.float32)
    return T if layers_only else interpolate_layers(T, layers, K)


def _expected_shapes(name, params, L, V, n) -> dict:
    if name == "none":
        return {"layers": (L, V, n)}
    if name == "poly":
        return {"coeffs": (params[0] + 1, V, n)}
    if name == "pca-layers":
        r = params[0]
        return {"mean": (L,), "basis": (L, r), "weights": (r, V, n)}
    C, r = params
    return {"means": (C, L * n), "bases": (C, L * n, r), "weights": (V, r), "cluster": (V,)}


def from_file_arrays(d: dict) -> dict:
    """The codec arrays of a loaded transfer file (prefix removed).

    Parameters
    ----------
    d : name -> array as loaded from the file.

    Returns
    -------
    dict of the ``c_*`` arrays under their codec names.

    Examples
    --------
    >>> from_file_arrays({"meta": 1, "c_coeffs": 2})
    {'coeffs': 2}
    """
    return {k[len(_ARRAY_PREFIX):]: v for k, v in d.items() if k.startswith(_ARRAY_PREFIX)}


def describe(enc: Encoded) -> str:
    """One line: spec, bytes, ratio to uncompressed, measured and stated error.

    Parameters
    ----------
    enc : an :class:`Encoded` (its ``info`` as :func:`encode` fills it).

    Returns
    -------
    str

    Examples
    --------
    >>> import numpy as np
    >>> describe(encode(np.ones((2, 3, 1), np.float32), (1, 2), 2, "none"))
    'none: 24 bytes (1/1.0 of uncompressed), round trip RMS 0 (bound 0), condition nan'
    """
    i = enc.info
    b = i.get("bound_rms")
    return (f"{enc.spec}: {enc.nbytes} bytes (1/{i['uncompressed_bytes'] / max(enc.nbytes, 1):.1f} of uncompressed), "
            f"round trip RMS {i['error_rms']:.3g}" + (f" (bound {b:.3g})" if b is not None else "")
            + f", condition {i['condition']:.3g}")
