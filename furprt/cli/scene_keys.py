"""Which command reads which scene key: the table behind ``furprt keys`` and the refusal of a
``--set`` that the running command would ignore.

The schema (:data:`furprt.model.spec.SCHEMA`) says what a key means; this table, a CLI
concern, says which of the commands that take a scene read it.
"""
from __future__ import annotations

from ..errors import SpecError

__all__ = ["SCENE_COMMANDS", "readers", "reads", "check_overrides_read"]


#: The commands that take a scene, and which of them read each key (as their default; an explicit
#: flag overrides it). ``render:points`` = only ``render --transfer-at points``; ``precompute:bounces`` =
#: only ``precompute`` with bounces (``--bounces N`` or ``prt.bounces`` > 0: the albedos inside the bounced term). ``--set`` of a key the
#: running command does not read is refused (see :func:`check_overrides_read`).
SCENE_COMMANDS = ("gt", "precompute", "render", "study", "tune")
_IMAGE = ("gt", "render", "study", "tune")
_SECTION_READERS = {
    "scene": SCENE_COMMANDS, "mesh": SCENE_COMMANDS, "fur": SCENE_COMMANDS,
    "materials": _IMAGE + ("precompute:bounces",), "lighting": _IMAGE, "camera": _IMAGE,
    "groundtruth": ("gt", "study", "tune"),
    "prt": ("study", "tune"),
}
_KEY_READERS = {
    "scene.description": (),
    "groundtruth.mode": ("gt",),
    "prt.sh_bands": ("precompute", "render:points", "study", "tune"),
    "prt.samples": ("precompute", "render:points", "study", "tune"),
    "prt.tau": ("precompute", "render:points", "study", "tune"),
    "prt.seed": ("precompute", "render:points", "study", "tune"),
    "prt.subset": ("precompute", "study", "tune"),
    "prt.poly_order": ("precompute", "study", "tune"),
    "prt.bounces": ("precompute", "render", "study"),
    "prt.bounces": ("precompute", "render", "study"),
    "prt.transfer_at": ("render", "study", "tune"),
    "prt.pixel_samples": ("render", "study", "tune"),
    "prt.window": ("render", "study", "tune"),
}
_NOT_READ_WHY = {
    "scene.description": "it is shown by `furprt scenes`; no command's output depends on it",
    "groundtruth.mode": "study and tune compare with both modes (study --modes chooses)",
}


def readers(key: str) -> tuple[str, ...]:
    """The commands that read a scene key.

    Parameters
    ----------
    key : str
        ``'section.key'``.

    Returns
    -------
    tuple of str
        Command names; ``render:points`` means only ``render --transfer-at points``.

    Examples
    --------
    >>> readers("prt.poly_order"), readers("camera.fov")
    (('precompute', 'study', 'tune'), ('gt', 'render', 'study', 'tune'))
    """
    sec = key.partition(".")[0]
    return _KEY_READERS.get(key, _SECTION_READERS.get(sec, ()))


def reads(command: str, key: str, *, transfer_at: str = "vertices", bounces: int = 0) -> bool:
    """Whether a command reads a scene key.

    Parameters
    ----------
    command : str
        One of :data:`SCENE_COMMANDS`.
    key : str
        ``'section.key'``.
    transfer_at : str
        The render mode (``render`` reads the transfer's keys only in ``'points'``).
    bounces : int
        The bounce passes of ``precompute`` (it reads ``materials.*`` only with bounces).

    Returns
    -------
    bool

    Examples
    --------
    >>> reads("render", "prt.samples"), reads("render", "prt.samples", transfer_at="points")
    (False, True)
    """
    r = readers(key)
    return (command in r or (command == "render" and transfer_at == "points" and "render:points" in r)
            or (command == "precompute" and bounces > 0 and "precompute:bounces" in r))


def check_overrides_read(command: str, keys, *, transfer_at: str = "vertices", bounces: int = 0) -> None:
    """Refuse overrides of keys a command does not read.

    Parameters
    ----------
    command : str
        The running command.
    keys : iterable of str
        The overridden ``'section.key'`` names.
    transfer_at : str
        The render mode (see :func:`reads`).
    bounces : int
        The bounce passes of ``precompute`` (see :func:`reads`).

    Raises
    ------
    SpecError
        Naming the key, why the command ignores it, and the commands that read it (exit 2).

    Examples
    --------
    >>> check_overrides_read("gt", ["fur.alpha"])
    >>> check_overrides_read("gt", ["prt.samples"])
    Traceback (most recent call last):
    ...
    furprt.errors.SpecError: override 'prt.samples': `furprt gt` does not read it; it is read by: precompute, render --transfer-at points, study, tune
    """
    for key in keys:
        if not reads(command, key, transfer_at=transfer_at, bounces=bounces):
            who = ", ".join(r.replace("render:points", "render --transfer-at points")
                            .replace("precompute:bounces", "precompute --bounces N (N > 0)") for r in readers(key)) or "none"
            why = _NOT_READ_WHY.get(key, "")
            raise SpecError(f"override {key!r}: `furprt {command}` does not read it"
                            + (f" ({why})" if why else "") + f"; it is read by: {who}")
