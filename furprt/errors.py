"""Exceptions raised by the harness. Library code raises these; only the CLI exits.

The CLI maps them to exit codes (``EXIT_CODES``): a bad input is 2, a problem of the
environment (no usable LLVM, data missing while offline) is 3; anything else that escapes is
an internal error (70).
"""
__all__ = ["FurprtError", "SpecError", "InputError", "StaleInputError", "ParameterError", "CacheError",
           "EnvironmentProblem",
           "DataUnavailableError", "BoundExceeded", "EXIT_OK", "EXIT_BOUND", "EXIT_INPUT", "EXIT_ENVIRONMENT",
           "EXIT_INTERNAL"]

EXIT_OK = 0
EXIT_BOUND = 1          # a bound was exceeded, or nothing was found
EXIT_INPUT = 2          # bad input: scene, file, key, value
EXIT_ENVIRONMENT = 3    # environment: no usable LLVM, missing data offline
EXIT_INTERNAL = 70      # an unexpected exception (EX_SOFTWARE)


class FurprtError(Exception):
    """Base class of every error the harness reports to a user (exit 2 unless a subclass says).

    Library code raises a subclass; only the CLI turns it into an exit status (``exit_code``)
    and, under ``--json``, an object ``{"error", "kind", "hint"}``.

    Parameters
    ----------
    message : str
        What is wrong, naming the file, key or value and what was expected.
    hint : str, optional
        What to do about it.

    Examples
    --------
    >>> e = SpecError("scene.toml: key 'fur.alpha': expected a value >= 0, got -1.0", hint="use alpha >= 0")
    >>> e.exit_code, e.kind, e.hint
    (2, 'spec', 'use alpha >= 0')
    >>> BoundExceeded("rmse above its bound").exit_code
    1
    """
    exit_code = EXIT_INPUT
    kind = "input"
    hint = ""

    def __init__(self, message: str = "", *, hint: str | None = None):
        super().__init__(message)
        if hint is not None:
            self.hint = hint             # what to do about it (shown by the CLI, and under --json)


class SpecError(FurprtError):
    """A scene file or override is invalid (names the file, the key and what was expected)."""
    kind = "spec"


class InputError(FurprtError):
    """An input file (image, mesh, transfer) is missing, damaged or out of range."""


class StaleInputError(InputError):
    """An input made from other values than the ones it is used with: a transfer computed for
    other scene keys, a CI baseline made from another check definition (names each differing
    key and both values; exit 2).

    Parameters
    ----------
    message : str
        What differs, naming the input.
    hint : str, optional
        What to do about it (as :class:`FurprtError`).
    keys : dict, optional
        ``{key: [recorded value, current value]}``, kept as :attr:`keys` (empty when the input
        records nothing to check).

    Examples
    --------
    >>> StaleInputError("t.npz: made for other keys", keys={"fur.alpha": [25.0, 30.0]}).keys
    {'fur.alpha': [25.0, 30.0]}
    """
    kind = "stale"

    def __init__(self, message: str = "", *, hint: str | None = None, keys: dict | None = None):
        super().__init__(message, hint=hint)
        #: ``{key: [recorded value, current value]}`` (empty when the input records nothing to check)
        self.keys = dict(keys or {})


class ParameterError(FurprtError):
    """A parameter combination is impossible (e.g. a polynomial order the subset cannot fit)."""
    kind = "parameter"


class CacheError(FurprtError):
    """A cache entry could not be written or read back."""
    kind = "cache"


class EnvironmentProblem(FurprtError):
    """The machine lacks something the harness needs (a library, a data file while offline)."""
    exit_code = EXIT_ENVIRONMENT
    kind = "environment"


class DataUnavailableError(EnvironmentProblem):
    """A registry data file is neither present nor downloadable."""
    kind = "data"


class BoundExceeded(FurprtError):
    """A regression bound was exceeded or no configuration met the bounds (exit 1)."""
    exit_code = EXIT_BOUND
    kind = "bound"
