"""The result of a simulation: time, states, outputs and inputs with their names.

Examples
--------
>>> import numpy as np
>>> r = SimResult(t=np.array([0.0, 1.0]), x=np.zeros((2, 1)), y=np.array([[0.0], [2.0]]),
...               u=np.ones((2, 1)), states=["q"], outputs=["theta"], inputs=["V"])
>>> r.output("theta")
array([0., 2.])
>>> list(r.to_dataframe().columns)
['t', 'q', 'theta', 'V']
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._io import atomic_write
from ..errors import FlexlinkError, ShapeError

__all__ = ["SimResult", "SignalNameError", "Deferred"]


class Deferred:
    """A ``(T, n)`` array computed on first use.

    A simulator that can produce the outputs without the states (the modal step path
    of :func:`flexlink.sim.simulate_loop`) passes its states as ``Deferred`` to
    :class:`SimResult`; ``result.x`` computes them the first time it is read.

    Examples
    --------
    >>> import numpy as np
    >>> d = Deferred((2, 1), lambda: np.zeros((2, 1)))
    >>> r = SimResult(t=[0.0, 1.0], x=d, y=np.zeros((2, 1)), u=np.zeros((2, 1)))
    >>> r.x.shape
    (2, 1)
    """

    def __init__(self, shape: tuple[int, int], compute: Any) -> None:
        self.shape = (int(shape[0]), int(shape[1]))
        self._compute = compute

    def __call__(self) -> np.ndarray:
        return np.asarray(self._compute(), dtype=float).reshape(self.shape)


class SignalNameError(FlexlinkError, KeyError, ValueError):
    """A result has no state, output or input of that name."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


def _atomic_write(path: Any, writer: Any, suffix: str) -> None:
    atomic_write(path, writer, suffix=suffix)


@dataclass(eq=False)
class SimResult:
    """Time histories on a common grid.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Time in seconds.
    x : ndarray, shape (T, n)
        Plant states (SI units).
    y : ndarray, shape (T, p)
        Plant outputs ``C x + D u``.
    u : ndarray, shape (T, m)
        The input applied to the plant (after saturation and delay).
    states, outputs, inputs : list of str
        Column names.
    extra : dict of str to ndarray
        Further named signals of shape (T,), e.g. ``"u_cmd"`` (controller command
        before saturation and delay), ``"r"`` (reference), controller states.
    roles : dict
        The plant's roles map (``hub_angle_output`` ...), so that
        :meth:`output` accepts role names.
    meta : dict
        How the result was produced (``method``, ``dt``, ``delay_samples`` ...).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    states: list[str] = field(default_factory=list)
    outputs: list[str] = field(default_factory=list)
    inputs: list[str] = field(default_factory=list)
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    roles: dict[str, str] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float).reshape(-1)
        T = self.t.size
        xd = self.__dict__["_x"]
        if isinstance(xd, Deferred):
            if xd.shape[0] != T:
                raise ShapeError(f"SimResult deferred states have {xd.shape[0]} rows; expected {T}")
            n_x = xd.shape[1]
        else:
            self.x = np.asarray(xd, dtype=float).reshape(T, -1)
            n_x = self.x.shape[1]
        self.y = np.asarray(self.y, dtype=float).reshape(T, -1)
        self.u = np.asarray(self.u, dtype=float).reshape(T, -1)
        for label, width, names in (
            ("states", n_x, "states"),
            ("outputs", self.y.shape[1], "outputs"),
            ("inputs", self.u.shape[1], "inputs"),
        ):
            nm = list(getattr(self, names)) or [f"{label[0]}{i}" for i in range(width)]
            if len(nm) != width:
                raise ShapeError(f"SimResult {label} has {len(nm)} names for {width} columns")
            setattr(self, names, nm)
        extra = {}
        for k, v in self.extra.items():
            a = np.asarray(v, dtype=float)
            if a.shape[:1] != (T,):
                raise ShapeError(
                    f"SimResult extra signal {k!r} has shape {a.shape}; expected ({T},)"
                )
            extra[str(k)] = a
        self.extra = extra
        self.roles = dict(self.roles)
        self.meta = dict(self.meta)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_x"] = self.x  # a deferred array is computed before pickling
        return state

    # -- accessors ---------------------------------------------------------------
    def _lookup(self, names: Sequence[str], arr: np.ndarray, name: str, kind: str) -> np.ndarray:
        key = self.roles.get(name, name)
        if key in names:
            return arr[:, list(names).index(key)]
        raise SignalNameError(
            f"simulation result has no {kind} {name!r}; {kind}s are {list(names)}"
        )

    def output(self, name: str) -> np.ndarray:
        """The output called ``name`` (or playing role ``name``), shape (T,)."""
        return self._lookup(self.outputs, self.y, name, "output")

    def state(self, name: str) -> np.ndarray:
        """The state called ``name`` (or playing role ``name``), shape (T,)."""
        return self._lookup(self.states, self.x, name, "state")

    def input(self, name: str | None = None) -> np.ndarray:
        """The applied input called ``name`` (default: the first input), shape (T,)."""
        if name is None:
            return self.u[:, 0]
        return self._lookup(self.inputs, self.u, name, "input")

    def signal(self, name: str) -> np.ndarray:
        """Any named signal: an output, a state, an input or an ``extra`` signal."""
        if name in self.extra:
            return self.extra[name]
        for names, arr in ((self.outputs, self.y), (self.states, self.x), (self.inputs, self.u)):
            key = self.roles.get(name, name)
            if key in names:
                return arr[:, names.index(key)]
        raise SignalNameError(
            f"simulation result has no signal {name!r}; outputs {self.outputs}, "
            f"states {self.states}, inputs {self.inputs}, extra {sorted(self.extra)}"
        )

    def __len__(self) -> int:
        return int(self.t.size)

    # -- export ------------------------------------------------------------------
    def columns(self) -> list[str]:
        """Column names of :meth:`to_dataframe`, made unique.

        A state and an output with the same name (``theta`` in ``lumped``) keep the
        plain name for the output and get the prefix ``x.`` for the state; inputs that
        clash get ``u.``, extra signals ``extra.``.
        """
        cols = ["t"]
        used = {"t"}
        taken_outputs = set(self.outputs)
        for nm in self.states:
            c = f"x.{nm}" if nm in taken_outputs or nm in used else nm
            cols.append(c)
            used.add(c)
        for nm in self.outputs:
            c = nm if nm not in used else f"y.{nm}"
            cols.append(c)
            used.add(c)
        for nm in self.inputs:
            c = nm if nm not in used else f"u.{nm}"
            cols.append(c)
            used.add(c)
        for nm in self.extra:
            c = nm if nm not in used else f"extra.{nm}"
            cols.append(c)
            used.add(c)
        return cols

    def to_dataframe(self) -> Any:
        """A pandas ``DataFrame`` with one column per time, state, output, input and extra.

        Column names are those of :meth:`columns`.
        """
        import pandas as pd

        data = np.column_stack(
            [self.t, self.x, self.y, self.u]
            + [v.reshape(len(self), -1) for v in self.extra.values()]
        )
        cols = self.columns()
        if data.shape[1] != len(cols):  # vector-valued extras: expand their names
            cols = cols[: 1 + self.x.shape[1] + self.y.shape[1] + self.u.shape[1]]
            for k, v in self.extra.items():
                w = v.reshape(len(self), -1).shape[1]
                cols += [k] if w == 1 else [f"{k}[{i}]" for i in range(w)]
        return pd.DataFrame(data, columns=cols)

    def to_csv(self, path: Any) -> None:
        """Write :meth:`to_dataframe` as CSV (header, full precision), atomically."""
        df = self.to_dataframe()
        _atomic_write(path, lambda p: df.to_csv(p, index=False, float_format="%.17g"), ".csv")

    def to_parquet(self, path: Any) -> None:
        """Write :meth:`to_dataframe` as Parquet (pyarrow), atomically."""
        df = self.to_dataframe()
        _atomic_write(path, lambda p: df.to_parquet(p, index=False, engine="pyarrow"), ".parquet")

    def __repr__(self) -> str:
        return (
            f"SimResult(T={len(self)}, t=[{self.t[0]:g}, {self.t[-1]:g}], "
            f"states={len(self.states)}, "
            f"outputs={self.outputs}, inputs={self.inputs})"
        )


def _get_x(self: SimResult) -> np.ndarray:
    v = self.__dict__["_x"]
    if isinstance(v, Deferred):
        v = v()
        self.__dict__["_x"] = v
    return v


def _set_x(self: SimResult, value: Any) -> None:
    self.__dict__["_x"] = value


# ``x`` (a dataclass field) is stored behind a property so that it may be Deferred
SimResult.x = property(
    _get_x, _set_x, doc="Plant states, shape (T, n) (computed on first use if deferred)."
)  # type: ignore[assignment]
