"""Exceptions raised by flexlink.

Every exception is a :class:`FlexlinkError` and also subclasses the builtin that
matches its meaning (``ValueError`` for bad input, ``RuntimeError`` for a rig that
fails at run time), so callers can catch either.
"""

from __future__ import annotations

__all__ = [
    "FlexlinkError",
    "ModelError",
    "ModelFileError",
    "ParameterError",
    "ConnectionError_",
    "CausalityError",
    "UnknownModelError",
    "ShapeError",
    "DesignError",
    "DataError",
    "RigError",
    "OutputDirError",
    "UsageError",
]


class FlexlinkError(Exception):
    """Base class of every flexlink error."""


class ModelError(FlexlinkError, ValueError):
    """A model (file, graph or parameters) is invalid.

    Parameters
    ----------
    message : str
        What is wrong, naming the element or parameter.
    file : str, optional
        The model file, if the error comes from one.
    line : int, optional
        The 1-based line in ``file``.
    """

    def __init__(self, message: str, *, file: str | None = None, line: int | None = None):
        self.file = file
        self.line = line
        self.detail = message
        where = ""
        if file is not None:
            where = f"{file}:{line}: " if line is not None else f"{file}: "
        super().__init__(where + message)


class ModelFileError(ModelError):
    """A model file cannot be read or parsed."""


class ParameterError(ModelError):
    """A parameter is undefined, of the wrong type, out of range or not a valid choice."""


class ConnectionError_(ModelError):  # noqa: N801 - avoid shadowing the builtin ConnectionError
    """Ports are dangling, doubly connected, or bonds name unknown elements."""


class CausalityError(ModelError):
    """Causality cannot be assigned (a conflict, or derivative causality that cannot be removed)."""


class UnknownModelError(ModelError):
    """No bundled model or file has that name."""


class ShapeError(FlexlinkError, ValueError):
    """A matrix has the wrong shape."""


class DesignError(FlexlinkError, ValueError):
    """A controller cannot be designed as asked (uncontrollable, bad weights or poles)."""


class DataError(FlexlinkError, ValueError):
    """A data log is malformed (missing columns, bad time base, NaN, ...)."""


class RigError(FlexlinkError, RuntimeError):
    """A rig failed or is unavailable at run time."""


class OutputDirError(FlexlinkError, ValueError):
    """An output directory cannot be used (it holds files flexlink did not write)."""


class UsageError(FlexlinkError, ValueError):
    """A command-line option or an output path cannot be used (exit status 2)."""
