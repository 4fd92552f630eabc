"""Input and reference signals: small callable classes, vectorised over time.

Every signal is called with a scalar time or an array of times and returns a
``float`` array of the same shape (a scalar signal) or of shape ``t.shape + (k,)``
(a vector signal, :class:`Sampled` with 2-D values). Signals can be added, scaled
and negated, so ``0.5 * Step(1.0) + Ramp(2.0, t0=1.0)`` is a signal too.

Examples
--------
>>> import numpy as np
>>> Step(2.0, t0=1.0)(np.array([0.0, 1.0, 2.0]))
array([0., 2., 2.])
>>> Pulse(1.0, t0=0.5, width=1.0)(np.array([0.0, 0.5, 1.0, 1.5, 2.0]))
array([0., 1., 1., 0., 0.])
>>> Ramp(2.0, t0=1.0)(np.array([0.0, 1.5, 3.0]))
array([0., 1., 4.])
>>> PointToPoint(0.0, 1.0, duration=2.0)(np.array([0.0, 1.0, 2.0, 3.0]))
array([0. , 0.5, 1. , 1. ])
>>> Sampled([0.0, 1.0, 2.0], [0.0, 10.0, 0.0], interp="linear")(np.array([0.5, 1.5]))
array([5., 5.])
>>> (Step(1.0) - Step(1.0, t0=1.0))(np.array([0.0, 0.5, 1.0]))
array([1., 1., 0.])
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import FlexlinkError

__all__ = [
    "Signal",
    "Constant",
    "Step",
    "Pulse",
    "Ramp",
    "PointToPoint",
    "Sampled",
    "FunctionSignal",
    "as_signal",
    "SignalError",
]


class SignalError(FlexlinkError, ValueError):
    """A signal's parameters are invalid (non-finite, negative width, unsorted times...)."""


def _finite(name: str, value: float, *, positive: bool = False, nonneg: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise SignalError(f"signal parameter {name!r} must be a number, got {value!r}") from exc
    if not np.isfinite(v):
        raise SignalError(f"signal parameter {name!r} must be finite, got {v}")
    if positive and v <= 0:
        raise SignalError(f"signal parameter {name!r} must be > 0, got {v}")
    if nonneg and v < 0:
        raise SignalError(f"signal parameter {name!r} must be >= 0, got {v}")
    return v


class Signal(ABC):
    """Base class: a function of time ``s(t)``, vectorised over ``t``.

    Subclasses implement :meth:`_eval` on a float array. ``breakpoints`` lists
    the times where the signal is discontinuous (used by variable-step solvers).
    """

    #: number of channels (1 for scalar signals)
    width: int = 1

    def __call__(self, t: Any) -> np.ndarray:
        tt = np.asarray(t, dtype=float)
        return self._eval(tt)

    @abstractmethod
    def _eval(self, t: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        ...

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Times at which the signal jumps (empty for continuous signals)."""
        return ()

    # -- algebra ---------------------------------------------------------------
    def __add__(self, other: Any) -> Signal:
        return _Sum(self, as_signal(other))

    __radd__ = __add__

    def __sub__(self, other: Any) -> Signal:
        return _Sum(self, _Scaled(as_signal(other), -1.0))

    def __rsub__(self, other: Any) -> Signal:
        return _Sum(as_signal(other), _Scaled(self, -1.0))

    def __mul__(self, k: float) -> Signal:
        return _Scaled(self, _finite("scale", k))

    __rmul__ = __mul__

    def __neg__(self) -> Signal:
        return _Scaled(self, -1.0)


@dataclass(frozen=True, eq=False)
class _Sum(Signal):
    a: Signal
    b: Signal

    def _eval(self, t: np.ndarray) -> np.ndarray:
        return self.a(t) + self.b(t)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return tuple(sorted(set(self.a.breakpoints) | set(self.b.breakpoints)))


@dataclass(frozen=True, eq=False)
class _Scaled(Signal):
    s: Signal
    k: float

    def _eval(self, t: np.ndarray) -> np.ndarray:
        return self.k * self.s(t)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return self.s.breakpoints


@dataclass(frozen=True, eq=False)
class Constant(Signal):
    """A constant ``value`` for all times."""

    value: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "value", _finite("value", self.value))

    def _eval(self, t: np.ndarray) -> np.ndarray:
        return np.full(t.shape, self.value)


@dataclass(frozen=True, eq=False)
class Step(Signal):
    """``amplitude`` for ``t >= t0``, 0 before (Simulink's Step block, initial value 0).

    Parameters
    ----------
    amplitude : float
        The final value.
    t0 : float, default 0.0
        The step time; the value at ``t0`` is already ``amplitude``.
    """

    amplitude: float = 1.0
    t0: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", _finite("amplitude", self.amplitude))
        object.__setattr__(self, "t0", _finite("t0", self.t0))

    def _eval(self, t: np.ndarray) -> np.ndarray:
        return np.where(t >= self.t0, self.amplitude, 0.0)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return (self.t0,)


@dataclass(frozen=True, eq=False)
class Pulse(Signal):
    """``amplitude`` for ``t0 <= t < t0 + width``, 0 elsewhere.

    Parameters
    ----------
    amplitude : float
    t0 : float, default 0.0
    width : float, default 1.0
        Pulse duration in seconds (> 0).
    """

    amplitude: float = 1.0
    t0: float = 0.0
    width: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", _finite("amplitude", self.amplitude))
        object.__setattr__(self, "t0", _finite("t0", self.t0))
        object.__setattr__(self, "width", _finite("width", self.width, positive=True))

    def _eval(self, t: np.ndarray) -> np.ndarray:
        return np.where((t >= self.t0) & (t < self.t0 + self.width), self.amplitude, 0.0)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return (self.t0, self.t0 + self.width)


@dataclass(frozen=True, eq=False)
class Ramp(Signal):
    """``slope * (t - t0)`` for ``t >= t0``, 0 before.

    Parameters
    ----------
    slope : float
        Units per second.
    t0 : float, default 0.0
    """

    slope: float = 1.0
    t0: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "slope", _finite("slope", self.slope))
        object.__setattr__(self, "t0", _finite("t0", self.t0))

    def _eval(self, t: np.ndarray) -> np.ndarray:
        return np.where(t >= self.t0, self.slope * (t - self.t0), 0.0)


@dataclass(frozen=True, eq=False)
class PointToPoint(Signal):
    """A smooth move from ``a`` to ``b`` starting at ``t0`` and lasting ``duration``.

    Parameters
    ----------
    a, b : float
        Start and end values (``a`` before ``t0``, ``b`` after ``t0 + duration``).
    duration : float
        Move time in seconds (> 0).
    t0 : float, default 0.0
    profile : {"quintic", "cycloidal", "cubic"}, default "quintic"
        ``quintic``: s = 10τ³ − 15τ⁴ + 6τ⁵ (zero velocity and acceleration at both ends);
        ``cycloidal``: s = τ − sin(2πτ)/(2π) (zero velocity and acceleration at both ends);
        ``cubic``: s = 3τ² − 2τ³ (zero velocity at both ends), with τ = (t − t0)/duration.
    """

    a: float = 0.0
    b: float = 1.0
    duration: float = 1.0
    t0: float = 0.0
    profile: str = "quintic"

    def __post_init__(self) -> None:
        for nm in ("a", "b", "t0"):
            object.__setattr__(self, nm, _finite(nm, getattr(self, nm)))
        object.__setattr__(self, "duration", _finite("duration", self.duration, positive=True))
        if self.profile not in ("quintic", "cycloidal", "cubic"):
            raise SignalError(
                f"PointToPoint profile must be 'quintic', 'cycloidal' or 'cubic', "
                f"got {self.profile!r}"
            )

    def _eval(self, t: np.ndarray) -> np.ndarray:
        tau = np.clip((t - self.t0) / self.duration, 0.0, 1.0)
        if self.profile == "quintic":
            s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
        elif self.profile == "cycloidal":
            s = tau - np.sin(2.0 * np.pi * tau) / (2.0 * np.pi)
        else:
            s = tau**2 * (3.0 - 2.0 * tau)
        return self.a + (self.b - self.a) * s


class Sampled(Signal):
    """A signal given by samples ``(times, values)``.

    Parameters
    ----------
    times : sequence of float
        Strictly increasing sample times.
    values : array_like
        Shape ``(len(times),)`` for a scalar signal or ``(len(times), k)`` for a vector.
    interp : {"zoh", "linear"}, default "zoh"
        ``zoh`` holds each sample until the next one; ``linear`` interpolates.
        Before the first sample the first value is used, after the last the last one.
    """

    def __init__(self, times: Sequence[float], values: Any, *, interp: str = "zoh") -> None:
        tt = np.asarray(times, dtype=float)
        vv = np.asarray(values, dtype=float)
        if tt.ndim != 1 or tt.size == 0:
            raise SignalError("Sampled times must be a non-empty 1-D sequence")
        if vv.shape[:1] != tt.shape or vv.ndim > 2:
            raise SignalError(
                f"Sampled values must have shape ({tt.size},) or ({tt.size}, k); got {vv.shape}"
            )
        if not (np.all(np.isfinite(tt)) and np.all(np.isfinite(vv))):
            raise SignalError("Sampled times and values must be finite (no NaN or inf)")
        if tt.size > 1 and np.any(np.diff(tt) <= 0):
            i = int(np.nonzero(np.diff(tt) <= 0)[0][0]) + 1
            raise SignalError(f"Sampled times must be strictly increasing (sample {i})")
        if interp not in ("zoh", "linear"):
            raise SignalError(f"Sampled interp must be 'zoh' or 'linear', got {interp!r}")
        self.times = tt
        self.values = vv
        self.interp = interp
        self.width = 1 if vv.ndim == 1 else int(vv.shape[1])

    def _eval(self, t: np.ndarray) -> np.ndarray:
        v2 = self.values.reshape(self.times.size, -1)
        flat = t.reshape(-1)
        if self.interp == "zoh":
            idx = np.clip(np.searchsorted(self.times, flat, side="right") - 1, 0, None)
            out = v2[idx]
        else:
            out = np.stack(
                [np.interp(flat, self.times, v2[:, j]) for j in range(v2.shape[1])], axis=-1
            )
        if self.values.ndim == 1:
            return out[:, 0].reshape(t.shape)
        return out.reshape(t.shape + (v2.shape[1],))

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return tuple(self.times.tolist()) if self.interp == "zoh" else ()

    def __repr__(self) -> str:
        return f"Sampled(n={self.times.size}, width={self.width}, interp={self.interp!r})"


class FunctionSignal(Signal):
    """Wrap a Python callable ``f(t)`` (scalar or array ``t``) as a :class:`Signal`.

    The callable is first tried on the whole array; if that fails or returns the
    wrong shape, it is evaluated element by element.
    """

    def __init__(self, f: Callable[[Any], Any]) -> None:
        if not callable(f):
            raise SignalError(f"expected a callable signal, got {type(f).__name__}")
        self.f = f

    def _eval(self, t: np.ndarray) -> np.ndarray:
        try:
            out = np.asarray(self.f(t), dtype=float)
            if out.shape[: t.ndim] == t.shape:
                return out
            if out.ndim == 0:
                return np.broadcast_to(out, t.shape).copy()
        except Exception:  # noqa: BLE001 - fall back to element-wise evaluation
            pass
        flat = [np.asarray(self.f(float(ti)), dtype=float) for ti in t.reshape(-1)]
        return np.asarray(flat, dtype=float).reshape(t.shape + flat[0].shape if flat else t.shape)

    def __repr__(self) -> str:
        return f"FunctionSignal({self.f!r})"


def as_signal(value: Any) -> Signal:
    """Coerce ``value`` to a :class:`Signal`.

    A :class:`Signal` is returned as is, a number becomes :class:`Constant`, a
    callable becomes :class:`FunctionSignal`.

    Examples
    --------
    >>> as_signal(3.0)(0.5)
    array(3.)
    """
    if isinstance(value, Signal):
        return value
    if callable(value):
        return FunctionSignal(value)
    if np.ndim(value) == 0:
        return Constant(_finite("value", value))
    raise SignalError(
        f"cannot use {type(value).__name__} as a signal; give a number, a callable or a Signal"
    )
