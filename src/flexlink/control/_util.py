"""Small helpers shared by the control modules (not public API)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core.linear import LinearModel
from ..errors import DesignError, ShapeError

__all__ = ["system_matrices", "as_gain", "parse_poles", "hub_index", "fmt_complex"]


def system_matrices(model: Any, B: Any = None) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(A, B, states)`` from a system (LinearModel, control/scipy StateSpace) or ``A, B``.

    Validation lives in :func:`flexlink.control._system.split_system`.
    """
    from ._system import split_system

    if B is not None and _is_system(model):
        raise DesignError("a B is given together with a model; the model has its own B")
    ss, _ = split_system("system", (model,) if B is None else (model, B))
    return ss.A, ss.B, list(ss.states)


def _is_system(obj: Any) -> bool:
    from ._system import is_system

    return is_system(obj)


def as_gain(K: Any, m: int, n: int) -> np.ndarray:
    """``K`` as an ``m x n`` float array (a flat vector is accepted for m = 1)."""
    Kd = np.asarray(K, dtype=float)
    if Kd.ndim == 1 and m == 1:
        Kd = Kd.reshape(1, -1)
    if Kd.shape != (m, n):
        raise ShapeError(f"gain K has shape {Kd.shape}; expected ({m}, {n})")
    return Kd


def parse_poles(text: str | Any) -> np.ndarray:
    """Parse ``"p1,p2,..."`` (complex written like ``-8+23j`` or ``-8+23i``) to an array.

    Examples
    --------
    >>> parse_poles("-1, -8+23j, -8-23j")
    array([-1. +0.j, -8.+23.j, -8.-23.j])
    """
    if not isinstance(text, str):
        return np.asarray(text, dtype=complex).ravel()
    items = [s.strip() for s in text.replace(";", ",").split(",")]
    items = [s for s in items if s]
    if not items:
        raise DesignError("--place: no poles given")
    out = []
    for s in items:
        t = s.replace(" ", "").replace("i", "j")
        try:
            # complex() parses a literal only; it never evaluates code
            v = complex(t)
        except ValueError as exc:
            raise DesignError(
                f"--place: {s!r} is not a number (write complex poles like -8+23j)"
            ) from exc
        if not (np.isfinite(v.real) and np.isfinite(v.imag)):
            raise DesignError(f"--place: pole {s!r} is not finite")
        out.append(v)
    return np.asarray(out, dtype=complex)


def hub_index(model: LinearModel) -> int:
    """Index of the hub-angle state (found through ``roles['hub_angle']``)."""
    role = model.roles.get("hub_angle")
    if role is None:
        if "theta" in model.states:
            return model.states.index("theta")
        raise DesignError(
            f"model {model.name!r} has no 'hub_angle' role; cannot place the reference "
            f"(states: {model.states})"
        )
    return model.state_index(role)


def fmt_complex(z: complex, digits: int = 6) -> str:
    """Write a pole like ``-8+23j`` (real poles without ``j``).

    Examples
    --------
    >>> fmt_complex(complex(-8, 23)), fmt_complex(-2.5)
    ('-8+23j', '-2.5')
    """
    z = complex(z)
    re = f"{z.real:.{digits}g}"
    if z.imag == 0:
        return re
    return f"{re}{z.imag:+.{digits}g}j"
