"""The scene parameters an image can be differentiated by, read once for both renderers.

A parameter is named as its scene key: ``fur.alpha``; ``materials.skin_albedo``,
``materials.fur_albedo``, ``materials.fur_albedo_tip`` (the RGB moved by t (1, 1, 1), so each
channel of the derivative image is the partial derivative by that channel's albedo, the
renderers being channel-separable); ``lighting.scale``; ``lighting.sh[i]`` (SH coefficient i,
0-based in the method's order, moved by t (1, 1, 1) in every channel). The method
(:mod:`furprt.method.derivative`) and the ground truth (:mod:`furprt.groundtruth.derivative`)
both parse a name here, so that they differentiate the same quantity.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

from ..errors import ParameterError

__all__ = ["DiffParam", "parse_param", "check_step", "DIFFERENTIABLE", "fur_basis_weights"]

#: The parameter names (``lighting.sh[i]`` stands for every coefficient index i).
DIFFERENTIABLE = ("fur.alpha", "materials.skin_albedo", "materials.fur_albedo", "materials.fur_albedo_tip",
                  "lighting.scale", "lighting.sh[i]")
_SH = re.compile(r"^lighting\.sh\[(\d+)\]$")


@dataclass(frozen=True)
class DiffParam:
    """A parsed parameter: ``key`` (its name), ``kind`` ('alpha', 'albedo', 'scale' or 'sh'),
    ``index`` (the SH coefficient, else None).

    Parameters
    ----------
    key : str
        The name as given (e.g. ``fur.alpha``, ``lighting.sh[3]``).
    kind : {'alpha', 'albedo', 'scale', 'sh'}
    index : int, optional
        The SH coefficient of kind 'sh'.

    Examples
    --------
    >>> DiffParam("lighting.sh[3]", "sh", 3).label
    'lighting.sh[3]'
    """
    key: str
    kind: str
    index: int | None = None

    @property
    def label(self) -> str:
        """The name shown in tables and reports (the parameter's key, e.g. ``lighting.sh[3]``)."""
        return self.key


def parse_param(scene, name) -> DiffParam:
    """The parameter ``name`` of ``scene``, checked.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
    name : str
        One of :data:`DIFFERENTIABLE` (``lighting.sh[i]`` with a number i).

    Returns
    -------
    DiffParam

    Raises
    ------
    ParameterError
        A scene key that is not differentiable, a name that is not in the scene (unknown, or
        ``fur_albedo_tip`` of a scene without one), or a scene without fur (no layers).

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> parse_param(load_scene("plane-121"), "fur.alpha").kind
    'alpha'
    >>> parse_param(load_scene("plane-121"), "fur.layers")
    Traceback (most recent call last):
    ...
    furprt.errors.ParameterError: parameter 'fur.layers': not differentiable; differentiable parameters: fur.alpha, materials.skin_albedo, materials.fur_albedo, materials.fur_albedo_tip, lighting.scale, lighting.sh[i]
    """
    text = str(name).strip()
    if int(scene.fur.layers) < 2:
        raise ParameterError(f"scene {scene.name!r} has no fur (fur.layers = {scene.fur.layers}): a derivative of "
                             f"the fur image needs at least 2 layers")
    fur = scene.data["fur"]
    if fur.get("pattern") == "uniform" and not float(fur.get("coverage", 1.0)) > 0:
        raise ParameterError(f"scene {scene.name!r} has no fur (fur.pattern 'uniform' with fur.coverage = "
                             f"{fur.get('coverage')}: every shell is transparent): nothing to differentiate by")
    m = _SH.match(text)
    if m:
        return DiffParam(text, "sh", int(m.group(1)))
    if text in ("fur.alpha", "lighting.scale"):
        return DiffParam(text, "alpha" if text == "fur.alpha" else "scale")
    if text in ("materials.skin_albedo", "materials.fur_albedo", "materials.fur_albedo_tip"):
        mat = scene.materials
        if text == "materials.fur_albedo_tip" and mat.fur_albedo_tip is None:
            raise ParameterError(f"parameter {text!r}: not in scene {scene.name!r} (it has no fur_albedo_tip: "
                                 f"its fur albedo is one colour or one per layer)")
        return DiffParam(text, "albedo")
    sec, _, key = text.partition(".")
    if sec in scene.data and key in scene.data[sec]:
        raise ParameterError(f"parameter {text!r}: not differentiable; differentiable parameters: "
                             f"{', '.join(DIFFERENTIABLE)}")
    raise ParameterError(f"parameter {text!r}: not in scene {scene.name!r}; differentiable parameters: "
                         f"{', '.join(DIFFERENTIABLE)}")


def check_step(step, param: DiffParam | None = None) -> float:
    """A central-difference step: a finite number > 0, else a ParameterError naming it.

    Parameters
    ----------
    step : float
    param : DiffParam, optional
        Named in the message.

    Returns
    -------
    float

    Examples
    --------
    >>> check_step(0.5)
    0.5
    """
    try:
        h = float(step)
    except (TypeError, ValueError):
        h = float("nan")
    if not (math.isfinite(h) and h > 0):
        what = f" of {param.key!r}" if param is not None else ""
        raise ParameterError(f"step{what} = {step!r}: expected a finite number > 0")
    return h


def fur_basis_weights(scene, param: DiffParam):
    """Per-layer weights (K,) of the fur albedo that ``param`` moves (0 for the skin's).

    Parameters
    ----------
    scene : furprt.model.spec.Scene
    param : DiffParam
        An 'albedo' parameter.

    Returns
    -------
    (basis name or None, numpy array (K,))
        The method's colour-basis name (``colour_basis``) and the weight of that colour in
        each layer's albedo; (None, zeros) for the skin.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> s = load_scene("plane-121")
    >>> name, w = fur_basis_weights(s, parse_param(s, "materials.fur_albedo_tip"))
    >>> name, round(float(w[-1]), 3)
    ('fur_tip', 1.0)
    """
    import numpy as np
    from .optics import colour_basis
    names, beta, _ = colour_basis(scene)
    K = int(scene.fur.layers)
    if param.key == "materials.skin_albedo":
        return None, np.zeros(K)
    if param.key == "materials.fur_albedo_tip":
        return "fur_tip", np.asarray(beta[names.index("fur_tip")], np.float64)
    if names == ["fur"]:
        return "fur", np.ones(K)
    if "fur_root" in names:
        return "fur_root", np.asarray(beta[names.index("fur_root")], np.float64)
    return "layers", np.ones(K)             # one colour per layer: every layer's moved together
