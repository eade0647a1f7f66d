"""The exceptions of the `sac` package.

Every error the package raises is a `SacError`, and also the built-in class a
Python user would catch for its kind: a bad parameter is a `ValueError`, an
unknown model a `LookupError`, a wait that ran out a `TimeoutError`, a server
that went away a `ConnectionError`. Each carries `code` (the wire's error code
name, e.g. "invalid_params", or a model file error's code; None when there is
none) and `field` (the parameter it is about, else None).
"""

from __future__ import annotations

from typing import Optional


class SacError(Exception):
    """Base class of every error this package raises."""

    code: Optional[str]
    field: Optional[str]

    def __init__(self, message: str, code: Optional[str] = None, field: Optional[str] = None):
        super().__init__(message)
        self.code = code
        self.field = field


class ParameterError(SacError, ValueError):
    """A parameter is unknown, has the wrong type or length, or is out of range (`field` names it)."""


class UnknownModel(SacError, LookupError):
    """No model of that name."""


class UnknownPreset(SacError, LookupError):
    """The model has no preset of that name."""


class DimensionError(SacError, ValueError):
    """A state or control has the wrong number of entries, or names a location the model does not have."""


class NonFiniteState(SacError, ValueError):
    """A state or a time is NaN or infinite."""


class StepError(SacError, RuntimeError):
    """A step or the plant failed numerically (diverged), or cannot resolve its plant time."""


class ModelFileError(SacError, ValueError):
    """A model file does not parse or compile; the message gives the line and column, `code` the kind."""


class Rejected(SacError):
    """The server refused a request for a reason without a class of its own (`code` says which)."""


class Timeout(SacError, TimeoutError):
    """No answer came in time."""


class NoServer(SacError, ConnectionError):
    """No sacd server answered in this namespace."""


class ServerGone(SacError, ConnectionError):
    """The server hosting the session went away, or ended the session."""


class ClientError(SacError):
    """Zenoh refused an operation, a reply could not be decoded, the client or session was closed,
    or the client configuration is invalid."""


__all__ = [
    "SacError",
    "ParameterError",
    "UnknownModel",
    "UnknownPreset",
    "DimensionError",
    "NonFiniteState",
    "StepError",
    "ModelFileError",
    "Rejected",
    "Timeout",
    "NoServer",
    "ServerGone",
    "ClientError",
]

# Shown as sac.ParameterError and so on, where users meet them.
for _name in __all__:
    globals()[_name].__module__ = "sac"
del _name
