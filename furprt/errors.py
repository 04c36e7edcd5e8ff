"""Exceptions raised by the harness. Library code raises these; only the CLI exits."""
__all__ = ["FurprtError", "SpecError", "InputError", "ParameterError", "CacheError"]


class FurprtError(Exception):
    """Base class of every error the harness reports to a user."""


class SpecError(FurprtError):
    """A scene file or override is invalid (names the file, the key and what was expected)."""


class InputError(FurprtError):
    """An input file (image, mesh, transfer) is missing, damaged or out of range."""


class ParameterError(FurprtError):
    """A parameter combination is impossible (e.g. a polynomial order the subset cannot fit)."""


class CacheError(FurprtError):
    """A cache entry could not be written or read back."""
