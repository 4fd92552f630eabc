"""Closed-loop simulation: state feedback, reference, feed-forward, integral action, observers.

The general controller is a linear system (:class:`LinearController`) whose inputs
are the reference ``r`` (``n_r``), the plant state ``x`` (``n``, for full-state
feedback), the plant outputs ``y`` (``p``) and the applied plant input ``u``
(``m``, for observers), and whose output is the command::

    dxc/dt = A xc + B_r r + B_x x + B_y y + B_u u      (or xc[k+1] = ... if dt is set)
    u_cmd  = C xc + D_r r + D_x x + D_y y

:func:`state_feedback` builds the thesis's tracking law (Figs. 5.10/5.12) and its
extensions as such a controller::

    u = K (x_ref - x̂) + N_ff r - K_i z,      x_ref = M r,      dz/dt = y_j - r_k

where ``x̂ = x`` without an observer, and ``x̂ = C_est x̂_o + D_est y_meas`` with
``dx̂_o/dt = A_o x̂_o + B_o [u; y_meas]`` (or the discrete update) with one.

A :class:`LinearController` is a :class:`flexlink.sim.controller.Controller`: the
simulator uses its matrices (exact closed loop), and :meth:`LinearController.step`
runs it sample by sample (stepped simulation, the rig). Every design in
:mod:`flexlink.control` becomes one through :func:`state_feedback`.

:func:`simulate_loop` runs plant + controller. With a continuous controller and no
delay, saturation or sampling the loop is linear and is simulated exactly (the
closed-loop matrix, with ``r`` as input, discretised by ZOH on the grid). Otherwise
it steps sample by sample: the plant ZOH-discretised at ``dt``, the controller
evaluated on the grid (every step, or every ``1/sample_rate`` with the command
held), the command clipped to ``±vmax``, then delayed by a whole number of steps.

Examples
--------
>>> import numpy as np
>>> from flexlink.core.linear import LinearModel
>>> plant = LinearModel(np.array([[0.0, 1.0], [0.0, -1.0]]), np.array([[0.0], [1.0]]),
...                     np.eye(2), np.zeros((2, 1)), states=["theta", "omega"],
...                     outputs=["theta", "omega"], roles={"hub_angle": "theta"})
>>> res = simulate_closed_loop(plant, [[4.0, 2.0]], reference=1.0,
...                            options=StepOptions(t_end=10.0))
>>> round(float(res.output("theta")[-1]), 4), float(res.u[0, 0])
(1.0, 4.0)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.linear import LinearModel, as_dense
from ..errors import ShapeError
from .controller import Controller
from .linear import (
    SimulationError,
    _eval_input,
    _x0,
    delay_samples,
    discretize,
    propagate,
    time_grid,
)
from .modal import modal_path
from .options import StepOptions
from .results import SimResult
from .signals import Signal, Step

__all__ = [
    "LinearController",
    "IntegralAction",
    "Observer",
    "state_feedback",
    "reference_map",
    "closed_loop_matrices",
    "closed_loop_arrays",
    "simulate_loop",
    "simulate_closed_loop",
]


def _mat(M: Any, shape: tuple[int, int], name: str) -> np.ndarray:
    if M is None:
        return np.zeros(shape)
    a = np.asarray(as_dense(M) if hasattr(M, "toarray") else M, dtype=float)
    if a.ndim == 1 and (shape[0] == 1 or shape[1] == 1) and a.size == shape[0] * shape[1]:
        a = a.reshape(shape)
    if a.ndim == 0 and shape == (1, 1):
        a = a.reshape(1, 1)
    if a.shape != shape:
        raise ShapeError(f"controller matrix {name} has shape {a.shape}; expected {shape}")
    if not np.all(np.isfinite(a)):
        raise ShapeError(f"controller matrix {name} is not finite")
    return a


class LinearController(Controller):
    """A linear controller (continuous, or discrete with period ``dt``): a :class:`Controller`.

    The measurement vector ``y`` of :meth:`step` is the plant state followed by the
    plant outputs, ``[x; y_out]`` (``n_x + n_y`` entries, named by :attr:`inputs`);
    the command fed back to the controller's own state through ``B_u`` is the command
    clipped to ``±u_limit`` (what an amplifier applies; an observer must know it).

    Parameters
    ----------
    n_ref, n_x, n_y, n_u : int
        Sizes of the reference, plant state, plant output and plant input.
    A, B_r, B_x, B_y, B_u, C, D_r, D_x, D_y : array_like, optional
        The blocks of the equations in the module docstring; omitted blocks are zero.
        ``A`` is ``n_c x n_c`` (``n_c = 0``: a static controller).
    dt : float, optional
        ``None`` (default): continuous time. A number: a discrete controller updated
        every ``dt`` seconds (``simulate_loop`` then runs it at that rate).
    x0 : array_like, optional
        Initial controller state (default zero).
    x0_y : array_like, shape (n_c, n_x + n_y), optional
        Part of the initial state taken from the first measurement:
        ``xc[0] = x0 + x0_y @ y[0]`` (a filtered differentiator starts at the first sample).
    state_names : sequence of str, optional
        Names of the controller states (for results).
    inputs, references, outputs : sequence of str, optional
        Names of the measurements ``[x; y_out]``, the reference channels and the commands.
    u_limit : float, optional
        The clip applied to the command before it enters ``B_u``.
    kind : str, default "linear"

    Examples
    --------
    >>> import numpy as np
    >>> c = LinearController(n_ref=1, n_x=1, n_y=0, n_u=1, A=[[0.0]], B_x=[[1.0]],
    ...                      B_r=[[-1.0]], C=[[-2.0]], D_r=[[1.0]], D_x=[[-1.0]]).discretize(0.1)
    >>> c.reset(np.zeros(1), np.zeros(1))
    >>> [round(float(c.step(0.1 * k, np.array([0.5]), np.array([1.0]))[0]), 9) for k in range(3)]
    [0.5, 0.6, 0.7]
    """

    def __init__(
        self,
        *,
        n_ref: int,
        n_x: int,
        n_y: int,
        n_u: int,
        A: Any = None,
        B_r: Any = None,
        B_x: Any = None,
        B_y: Any = None,
        B_u: Any = None,
        C: Any = None,
        D_r: Any = None,
        D_x: Any = None,
        D_y: Any = None,
        dt: float | None = None,
        x0: Any = None,
        x0_y: Any = None,
        state_names: Sequence[str] | None = None,
        inputs: Sequence[str] | None = None,
        references: Sequence[str] | None = None,
        outputs: Sequence[str] | None = None,
        u_limit: float | None = None,
        kind: str = "linear",
    ) -> None:
        nc = 0 if A is None else int(np.shape(A)[0])
        self.n_ref, self.n_x, self.n_y, self.n_u, self.n_c = n_ref, n_x, n_y, n_u, nc
        self.A = _mat(A, (nc, nc), "A")
        self.B_r = _mat(B_r, (nc, n_ref), "B_r")
        self.B_x = _mat(B_x, (nc, n_x), "B_x")
        self.B_y = _mat(B_y, (nc, n_y), "B_y")
        self.B_u = _mat(B_u, (nc, n_u), "B_u")
        self.C = _mat(C, (n_u, nc), "C")
        self.D_r = _mat(D_r, (n_u, n_ref), "D_r")
        self.D_x = _mat(D_x, (n_u, n_x), "D_x")
        self.D_y = _mat(D_y, (n_u, n_y), "D_y")
        self.x0_y = _mat(x0_y, (nc, n_x + n_y), "x0_y")
        if dt is not None and not (math.isfinite(float(dt)) and float(dt) > 0):
            raise SimulationError(f"controller period dt must be > 0, got {dt}")
        self.dt = None if dt is None else float(dt)
        if u_limit is not None and not (math.isfinite(float(u_limit)) and float(u_limit) > 0):
            raise SimulationError(f"controller u_limit must be finite and > 0, got {u_limit}")
        self.u_limit = None if u_limit is None else float(u_limit)
        self.x0 = _x0(x0, nc, "controller")
        names = list(state_names) if state_names is not None else [f"xc{i}" for i in range(nc)]
        if len(names) != nc:
            raise ShapeError(f"controller has {nc} states but {len(names)} state names")
        self.state_names = names
        self.inputs = _names(inputs, [f"x{i}" for i in range(n_x)] + [f"y{i}" for i in range(n_y)],
                             "inputs")  # fmt: skip
        self.references = _names(references, [f"r{i}" for i in range(n_ref)], "references")
        self.outputs = _names(outputs, [f"u{i}" for i in range(n_u)], "outputs")
        self.kind = str(kind)
        self._xc = self.x0.copy()

    @property
    def is_static(self) -> bool:
        return self.n_c == 0

    # -- the Controller interface ---------------------------------------------------------
    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:
        """Start a run: ``xc = x0 + x0_y @ y0``."""
        y0 = np.asarray(y0, dtype=float).reshape(-1)
        self._xc = self.x0 + (self.x0_y @ y0 if self.n_c and y0.size else 0.0)

    def step(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        """One sample: return ``u = C xc + D_r r + D_x x + D_y y`` and advance ``xc``."""
        if self.n_c and self.dt is None:
            raise SimulationError(
                "a continuous controller with states cannot step; discretize(dt) it first"
            )
        y = np.asarray(y, dtype=float).reshape(-1)
        r = np.asarray(r, dtype=float).reshape(-1)
        xv, yv = y[: self.n_x], y[self.n_x :]
        cmd = self.C @ self._xc + self.D_r @ r + self.D_x @ xv + self.D_y @ yv
        if self.n_c:
            ufb = cmd if self.u_limit is None else np.clip(cmd, -self.u_limit, self.u_limit)
            self._xc = (
                self.A @ self._xc + self.B_r @ r + self.B_x @ xv + self.B_y @ yv + self.B_u @ ufb
            )
        return cmd

    @property
    def state(self) -> np.ndarray:
        """The controller state after the last :meth:`step` (a copy)."""
        return np.array(self._xc, dtype=float)

    def assumptions(self) -> dict[str, Any]:
        full = bool(np.any(self.D_x) or np.any(self.B_x))
        used = [
            nm
            for j, nm in enumerate(self.inputs)
            if np.any(self._in_block()[:, j]) or np.any(self.x0_y[:, j])
        ]
        return {
            "feedback": "full state" if full else "output",
            "sensors": used,
            "estimator": "observer" if self.n_c and np.any(self.B_u) else None,
        }

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": self.kind, "dt": self.dt, "assumptions": self.assumptions()}
        d.update(inputs=list(self.inputs), references=list(self.references),
                 outputs=list(self.outputs), states=list(self.state_names))  # fmt: skip
        for k in ("A", "B_r", "B_x", "B_y", "B_u", "C", "D_r", "D_x", "D_y"):
            d[k] = getattr(self, k).tolist()
        return d

    def _in_block(self) -> np.ndarray:
        return np.vstack(
            [np.hstack([self.B_x, self.B_y]), np.hstack([self.D_x, self.D_y])]
        ).reshape(-1, self.n_x + self.n_y)

    # -- algebra --------------------------------------------------------------------------
    def _blocks(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in ("B_r", "B_x", "B_y", "B_u")}

    def _names_kw(self) -> dict[str, Any]:
        return dict(inputs=self.inputs, references=self.references, outputs=self.outputs,
                    u_limit=self.u_limit, kind=self.kind)  # fmt: skip

    def __add__(self, other: LinearController) -> LinearController:
        """Parallel connection: same inputs, commands added, states stacked."""
        if not isinstance(other, LinearController):
            return NotImplemented
        dims = (self.n_ref, self.n_x, self.n_y, self.n_u)
        if dims != (other.n_ref, other.n_x, other.n_y, other.n_u):
            raise ShapeError(
                f"cannot add controllers with interfaces {dims} and "
                f"{(other.n_ref, other.n_x, other.n_y, other.n_u)}"
            )
        if self.n_c and other.n_c and self.dt != other.dt:
            raise SimulationError(
                f"cannot add a controller with period {self.dt} to one with period {other.dt}; "
                "discretize() the continuous one first"
            )
        dt = self.dt if self.n_c else other.dt
        import scipy.linalg

        kw = {
            k: np.vstack([getattr(self, k), getattr(other, k)])
            for k in ("B_r", "B_x", "B_y", "B_u", "x0_y")
        }
        return LinearController(
            n_ref=self.n_ref,
            n_x=self.n_x,
            n_y=self.n_y,
            n_u=self.n_u,
            A=scipy.linalg.block_diag(self.A, other.A) if self.n_c + other.n_c else None,
            C=np.hstack([self.C, other.C]),
            D_r=self.D_r + other.D_r,
            D_x=self.D_x + other.D_x,
            D_y=self.D_y + other.D_y,
            dt=dt,
            x0=np.r_[self.x0, other.x0],
            state_names=self.state_names + other.state_names,
            **self._names_kw(),
            **kw,
        )

    def discretize(self, dt: float) -> LinearController:
        """The ZOH equivalent with period ``dt`` (inputs held over each period).

        A controller that is already discrete is returned unchanged if its period
        equals ``dt``.
        """
        if self.dt is not None:
            if abs(self.dt - dt) > 1e-9 * dt:
                raise SimulationError(
                    f"controller is discrete with period {self.dt} s; cannot run it every {dt} s"
                )
            return self
        if self.n_c == 0:
            out = self.replace()
            out.dt = float(dt)
            return out
        Ball = np.hstack([self.B_r, self.B_x, self.B_y, self.B_u])
        Phi, G = discretize(self.A, Ball, dt)
        i = np.cumsum([0, self.n_ref, self.n_x, self.n_y, self.n_u])
        return self.replace(
            A=np.array(Phi),
            B_r=G[:, i[0] : i[1]],
            B_x=G[:, i[1] : i[2]],
            B_y=G[:, i[2] : i[3]],
            B_u=G[:, i[3] : i[4]],
            dt=float(dt),
        )

    def replace(self, **kw: Any) -> LinearController:
        """A copy with some blocks or options changed."""
        base: dict[str, Any] = dict(
            n_ref=self.n_ref, n_x=self.n_x, n_y=self.n_y, n_u=self.n_u,
            A=self.A if self.n_c else None, C=self.C, D_r=self.D_r, D_x=self.D_x,
            D_y=self.D_y, dt=self.dt, x0=self.x0, x0_y=self.x0_y,
            state_names=self.state_names, **self._names_kw(), **self._blocks(),
        )  # fmt: skip
        base.update(kw)
        return LinearController(**base)

    def __repr__(self) -> str:
        kind = "continuous" if self.dt is None else f"discrete dt={self.dt:g}"
        return (
            f"LinearController({kind}, states={self.n_c}, n_ref={self.n_ref}, n_x={self.n_x}, "
            f"n_y={self.n_y}, n_u={self.n_u})"
        )


def _names(given: Sequence[str] | None, default: list[str], what: str) -> tuple[str, ...]:
    if given is None:
        return tuple(default)
    out = tuple(str(s) for s in given)
    if len(out) != len(default):
        raise ShapeError(f"controller {what}: {len(out)} names given for {len(default)} signals")
    return out


@dataclass(frozen=True)
class IntegralAction:
    """Integral of the tracking error of one plant output.

    ``dz/dt = y[output] - r[ref_index]`` and the controller adds ``-gain * z``, so a
    design by LQR on the plant augmented with ``dz/dt = C_j x - r`` gives
    ``K_aug = [K, gain]`` directly.

    Parameters
    ----------
    output : str
        Plant output name or role (e.g. ``"theta"`` or ``"hub_angle_output"``), or a
        state name (then the state is integrated).
    gain : array_like
        Shape (m,) or (m, 1).
    ref_index : int, default 0
        Which reference channel the output tracks.
    """

    output: str
    gain: Any
    ref_index: int = 0


@dataclass(frozen=True)
class Observer:
    """A state observer ``x̂_o⁺ = A x̂_o + B [u; y_meas]`` with estimate ``x̂ = C_est x̂_o + D_est y_meas``.

    Continuous (``dt = None``: ``dx̂_o/dt = ...``) or discrete with period ``dt``. The
    design functions :func:`flexlink.control.luenberger`, :func:`flexlink.control.kalman`
    and :func:`flexlink.control.observers.discrete_kalman` return one, with the design
    data (gain ``L``, measurement rows ``C``/``D``, eigenvalues, covariance) attached.

    Parameters
    ----------
    A : array_like, shape (n_o, n_o)
    B : array_like, shape (n_o, m + len(outputs))
        Columns: first the plant inputs, then the measured outputs.
    outputs : sequence of str, optional
        The measured plant outputs (names or roles), default all outputs.
    x0 : array_like, optional
        Initial observer state (default zero).
    dt : float, optional
        ``None``: continuous observer; a number: discrete at that period.
    C_est : array_like, shape (n, n_o), optional
        Map from observer state to the plant-state estimate (default identity; then
        ``n_o`` must equal the number of plant states).
    D_est : array_like, shape (n, len(outputs)), optional
        Direct part of the estimate (a current estimator ``x̂ = x̂⁻ + M (y - C x̂⁻)``).
    x0_y : array_like, shape (n_o, len(outputs)), optional
        Initial state taken from the first measurement, ``x̂_o[0] = x0 + x0_y y_meas[0]``.
    L, C, D : ndarray, optional
        Design data: the observer gain and the measurement rows ``y_meas = C x + D u``.
    eigenvalues : ndarray, optional
        Eigenvalues of the estimation error dynamics.
    kind : str, default "observer"
    P : ndarray, optional
        Error covariance (Kalman filters).
    """

    A: Any
    B: Any
    outputs: Sequence[str] | None = None
    x0: Any = None
    dt: float | None = None
    C_est: Any = None
    D_est: Any = None
    x0_y: Any = None
    L: Any = None
    C: Any = None
    D: Any = None
    eigenvalues: Any = None
    kind: str = "observer"
    P: Any = None


def reference_map(plant: LinearModel, ref_states: Any = "hub_angle") -> np.ndarray:
    """The matrix ``M`` (n x n_r) with ``x_ref = M r``.

    Parameters
    ----------
    plant : LinearModel
    ref_states : str, sequence of str, or array_like
        A state name or role (``"hub_angle"``: the thesis's θ_ref at the hub-angle
        state, zero elsewhere), several names (one reference channel each), or the
        matrix itself (shape (n,) or (n, n_r)).

    Examples
    --------
    >>> import numpy as np
    >>> p = LinearModel(np.zeros((2, 2)), np.ones((2, 1)), np.eye(2), np.zeros((2, 1)),
    ...                 states=["a", "th"], roles={"hub_angle": "th"})
    >>> reference_map(p)[:, 0]
    array([0., 1.])
    """
    n = plant.n_states
    if isinstance(ref_states, str):
        ref_states = [ref_states]
    if isinstance(ref_states, list | tuple) and all(isinstance(s, str) for s in ref_states):
        M = np.zeros((n, len(ref_states)))
        for j, s in enumerate(ref_states):
            M[plant.state_index(s), j] = 1.0
        return M
    M = np.asarray(ref_states, dtype=float)
    if M.ndim == 1:
        M = M.reshape(-1, 1)
    if M.ndim != 2 or M.shape[0] != n:
        raise ShapeError(f"reference map must have {n} rows (one per state); got shape {M.shape}")
    return M


def _reference_names(plant: LinearModel, ref_states: Any, M: np.ndarray) -> list[str]:
    """Name each reference channel after what it drives: the output measuring that state
    (``theta``, ``theta_1``, ...), else the state."""
    if isinstance(ref_states, str):
        ref_states = [ref_states]
    C = as_dense(plant.C)
    names = []
    for j in range(M.shape[1]):
        col = M[:, j]
        nz = np.flatnonzero(col)
        name = f"r{j}"
        if nz.size == 1:
            i = int(nz[0])
            hits = [o for k, o in enumerate(plant.outputs)
                    if np.count_nonzero(C[k]) == 1 and C[k, i] != 0]  # fmt: skip
            name = hits[0] if hits else plant.states[i]
        names.append(name)
    if len(set(names)) != len(names):
        names = [f"r{j}" for j in range(M.shape[1])]
    return names


def state_feedback(
    plant: LinearModel,
    K: Any,
    *,
    ref_states: Any = "hub_angle",
    feedforward: Any = None,
    integral: IntegralAction | Sequence[IntegralAction] | None = None,
    observer: Observer | None = None,
    references: Sequence[str] | None = None,
    kind: str = "state-feedback",
) -> LinearController:
    """The tracking controller ``u = K (M r - x̂) + N_ff r - K_i z`` as a :class:`LinearController`.

    This is the one place where a state-feedback design (gain, reference map,
    feed-forward, integral action, observer) becomes a runnable controller.

    Parameters
    ----------
    plant : LinearModel
    K : array_like, shape (m, n)
        State-feedback gain on the plant's states (in the plant's state order).
    ref_states : see :func:`reference_map`
        Which states the reference drives (default: θ_ref at the hub-angle state).
    feedforward : array_like, shape (m, n_r), optional
        ``N_ff`` (e.g. to remove the steady-state error of the plain tracking loop).
    integral : IntegralAction or sequence, optional
    observer : Observer, optional
        Feed back the estimate instead of the true state. A discrete observer makes the
        whole controller discrete at its period.
    references : sequence of str, optional
        Names of the reference channels (default: the outputs measuring the driven
        states, e.g. ``("theta",)`` or ``("theta_1", "theta_2")``).
    kind : str
        Recorded in :attr:`LinearController.kind`.
    """
    n, m, p = plant.n_states, plant.n_inputs, plant.n_outputs
    Kmat = _mat(K, (m, n), "K")
    M = reference_map(plant, ref_states)
    nr = M.shape[1]
    Nff = _mat(feedforward, (m, nr), "feedforward N_ff")
    names = dict(
        inputs=list(plant.states) + list(plant.outputs),
        references=references if references is not None else _reference_names(plant, ref_states, M),
        outputs=list(plant.inputs),
        kind=kind,
    )
    dims = dict(n_ref=nr, n_x=n, n_y=p, n_u=m, **names)
    ctrls: list[LinearController] = []
    if observer is None:
        ctrls.append(LinearController(D_r=Kmat @ M + Nff, D_x=-Kmat, **dims))
    else:
        ctrls.append(_observer_part(plant, Kmat, M, Nff, observer, dims))
    ints = (
        []
        if integral is None
        else ([integral] if isinstance(integral, IntegralAction) else list(integral))
    )
    for ia in ints:
        By, Bx = np.zeros((1, p)), np.zeros((1, n))
        try:
            j = plant.output_index(ia.output)
            By[0, j] = 1.0
            zname = plant.outputs[j]
        except (KeyError, ValueError) as exc:
            try:
                j = plant.state_index(ia.output)
            except (KeyError, ValueError):
                raise ShapeError(
                    f"integral action: {ia.output!r} is neither an output nor a state of "
                    f"{plant.name!r}"
                ) from exc
            Bx[0, j] = 1.0
            zname = plant.states[j]
        if not (0 <= int(ia.ref_index) < nr):
            raise ShapeError(f"integral ref_index {ia.ref_index} out of range for {nr} references")
        Br = np.zeros((1, nr))
        Br[0, int(ia.ref_index)] = -1.0
        ctrls.append(
            LinearController(
                A=np.zeros((1, 1)),
                B_y=By,
                B_x=Bx,
                B_r=Br,
                C=-_mat(np.asarray(ia.gain, float).reshape(-1, 1), (m, 1), "integral gain"),
                state_names=[f"z[{zname}]"],
                **dims,
            )
        )
    # discrete parts force the continuous ones to be discretised at the same period
    dts = {c.dt for c in ctrls if c.dt is not None and c.n_c}
    if len(dts) > 1:
        raise SimulationError(f"controller parts have different periods {sorted(dts)}")
    if dts:
        Ts = dts.pop()
        ctrls = [c.discretize(Ts) if c.dt is None else c for c in ctrls]
    out = ctrls[0]
    for c in ctrls[1:]:
        out = out + c
    return out


def _observer_part(
    plant: LinearModel,
    Kmat: np.ndarray,
    M: np.ndarray,
    Nff: np.ndarray,
    observer: Observer,
    dims: dict[str, Any],
) -> LinearController:
    """``u = K (M r - x̂) + N_ff r`` with ``x̂ = C_est x̂_o + D_est y_meas``."""
    n, m, p = plant.n_states, plant.n_inputs, plant.n_outputs
    Ao = np.asarray(observer.A, dtype=float)
    no = Ao.shape[0] if Ao.ndim == 2 else -1
    if Ao.ndim != 2 or Ao.shape[1] != no:
        raise ShapeError(f"observer A must be square; got shape {Ao.shape}")
    if observer.C_est is None and no != n:
        raise ShapeError(
            f"observer has {no} states; give C_est (n x n_o) to map them to {n} states"
        )
    Ce = np.eye(n) if observer.C_est is None else _mat(observer.C_est, (n, no), "observer C_est")
    meas = list(plant.outputs) if observer.outputs is None else list(observer.outputs)
    sel = np.zeros((len(meas), p))
    for i, nm in enumerate(meas):
        sel[i, plant.output_index(nm)] = 1.0
    De = _mat(observer.D_est, (n, len(meas)), "observer D_est")
    Bo = _mat(observer.B, (no, m + len(meas)), "observer B")
    X0y = _mat(observer.x0_y, (no, len(meas)), "observer x0_y")
    return LinearController(
        x0_y=np.hstack([np.zeros((no, n)), X0y @ sel]),
        A=Ao,
        B_u=Bo[:, :m],
        B_y=Bo[:, m:] @ sel,
        C=-Kmat @ Ce,
        D_r=Kmat @ M + Nff,
        D_y=-Kmat @ De @ sel,
        x0=observer.x0,
        dt=observer.dt,
        state_names=[f"xhat{i}" for i in range(no)],
        **dims,
    )


def closed_loop_matrices(
    plant: LinearModel, controller: LinearController
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The continuous closed loop with the reference as input.

    Returns ``(A_cl, B_cl, C_cl, D_cl)`` with state ``[x; xc]``, input ``r`` and
    outputs ``[y; u]`` (the plant outputs followed by the plant inputs).

    Raises
    ------
    SimulationError
        If the controller is discrete, or the loop ``u = D_y (C x + D u)`` is singular.
    """
    _check_interface(plant, controller)
    return closed_loop_arrays(
        as_dense(plant.A), as_dense(plant.B), as_dense(plant.C), as_dense(plant.D), controller
    )


def closed_loop_arrays(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, controller: LinearController
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`closed_loop_matrices` of plant matrices, one system ``(n, n)`` or a stack
    ``(N, n, n)`` (then every result has the leading batch axis: many plants, one
    controller, the batch and Monte Carlo path)."""
    c = controller
    if c.dt is not None and c.n_c:
        raise SimulationError("closed_loop_matrices needs a continuous controller")
    A, B, C, D = (np.asarray(M, dtype=float) for M in (A, B, C, D))
    lead = A.shape[:-2]
    n, m = B.shape[-2:]
    p = C.shape[-2]
    nc = c.n_c
    # algebraic loop u = ... + D_y (C x + D u)
    L = np.eye(m) - c.D_y @ D
    try:
        F = np.linalg.inv(L)
    except np.linalg.LinAlgError as exc:
        raise SimulationError("algebraic loop through the plant's D matrix is singular") from exc
    Kx = F @ (c.D_x + c.D_y @ C)
    Kc = F @ c.C
    Kr = F @ c.D_r
    nr = c.n_ref
    Acl = np.zeros(lead + (n + nc, n + nc))
    Acl[..., :n, :n] = A + B @ Kx
    Acl[..., :n, n:] = B @ Kc
    Bcl = np.zeros(lead + (n + nc, nr))
    Bcl[..., :n, :] = B @ Kr
    if nc:
        Ybx = C + D @ Kx  # y = Ybx x + Ybc xc + Ybr r
        Acl[..., n:, :n] = c.B_x + c.B_y @ Ybx + c.B_u @ Kx
        Acl[..., n:, n:] = c.A + c.B_y @ D @ Kc + c.B_u @ Kc
        Bcl[..., n:, :] = c.B_r + c.B_y @ D @ Kr + c.B_u @ Kr
    Ccl = np.zeros(lead + (p + m, n + nc))
    Ccl[..., :p, :n] = C + D @ Kx
    Ccl[..., :p, n:] = D @ Kc
    Ccl[..., p:, :n] = Kx
    Ccl[..., p:, n:] = Kc
    Dcl = np.zeros(lead + (p + m, nr))
    Dcl[..., :p, :] = D @ Kr
    Dcl[..., p:, :] = Kr
    return Acl, Bcl, Ccl, Dcl


def _check_interface(plant: LinearModel, c: LinearController) -> None:
    n, m = plant.n_states, plant.n_inputs
    if (c.n_x, c.n_y, c.n_u) != (n, plant.n_outputs, m):
        raise ShapeError(
            f"controller interface (n_x={c.n_x}, n_y={c.n_y}, n_u={c.n_u}) does not match plant "
            f"{plant.name!r} (n={n}, p={plant.n_outputs}, m={m})"
        )


def _sample_ratio(sample_rate: float, dt: float) -> int:
    fs = float(sample_rate)
    if not (math.isfinite(fs) and fs > 0):
        raise SimulationError(f"sample_rate must be finite and > 0 Hz, got {sample_rate}")
    r = 1.0 / (fs * dt)
    k = int(round(r))
    if k < 1 or abs(r - k) > 1e-6:
        raise SimulationError(
            f"controller period 1/{fs:g} Hz is not a whole number of time steps dt={dt:g} s"
        )
    return k


def _reference_samples(reference: Any, t: np.ndarray, c: Controller, target: float) -> np.ndarray:
    """The reference on the grid, ``(T, n_ref)``: default a step of ``target`` on every
    channel; a dict maps reference names (``{"theta_1": Step(0.5), ...}``) to signals."""
    nr = len(c.references)
    if reference is None:
        reference = Step(float(target)) if nr == 1 else [Step(float(target))] * nr
    elif isinstance(reference, dict):
        unknown = sorted(set(reference) - set(c.references))
        if unknown:
            raise SimulationError(
                f"reference names {unknown} are not among the controller's {list(c.references)}"
            )
        chans = [reference.get(nm, 0.0) for nm in c.references]
        reference = chans[0] if nr == 1 else chans
    if not isinstance(reference, Signal) and not callable(reference) and np.ndim(reference) == 0:
        reference = Step(float(reference))
    return _eval_input(reference, t, nr, "reference")


def _measurement_map(plant: LinearModel, c: Controller) -> tuple[np.ndarray, np.ndarray]:
    """``(Sx, Sy)`` with the controller's measurement vector ``Sx x + Sy y``."""
    n, p = plant.n_states, plant.n_outputs
    if isinstance(c, LinearController):
        _check_interface(plant, c)
        return np.vstack([np.eye(n), np.zeros((p, n))]), np.vstack([np.zeros((n, p)), np.eye(p)])
    k = len(c.inputs)
    Sx, Sy = np.zeros((k, n)), np.zeros((k, p))
    for i, nm in enumerate(c.inputs):
        try:
            Sy[i, plant.output_index(nm)] = 1.0
        except (KeyError, ValueError):
            try:
                Sx[i, plant.state_index(nm)] = 1.0
            except (KeyError, ValueError) as exc:
                raise ShapeError(
                    f"controller input {nm!r} is neither an output nor a state of {plant.name!r}"
                ) from exc
    if len(c.outputs) != plant.n_inputs:
        raise ShapeError(
            f"controller drives {len(c.outputs)} inputs but {plant.name!r} has {plant.n_inputs}"
        )
    return Sx, Sy


def simulate_loop(
    plant: LinearModel,
    controller: Controller,
    reference: Any = None,
    *,
    options: StepOptions | None = None,
    x0: Any = None,
    interp: str = "zoh",
    propagation: str = "auto",
) -> SimResult:
    """Simulate ``plant`` under ``controller`` on the grid ``0, dt, ..., t_end``.

    Parameters
    ----------
    plant : LinearModel
    controller : Controller
        A :class:`LinearController` (continuous or discrete) or any :class:`Controller`
        (run by its :meth:`~Controller.step` at its period ``dt``, else at
        ``options.sample_rate``, else on every grid step).
    reference : Signal, float, callable, ndarray, list or dict of signals, optional
        ``r(t)`` with one channel per ``controller.references`` (a dict names them);
        default a step of ``options.target`` at ``t = 0`` on every channel.
    options : StepOptions, optional
        Horizon ``t_end``, grid ``dt``, transport ``delay`` (s, whole steps; the delayed
        command is 0 before it arrives), actuator limit ``vmax`` (the command is clipped
        to ``±vmax``) and ``sample_rate`` (digital control: the controller runs every
        ``1/sample_rate`` s and its command is held in between).
    x0 : array_like, optional
        Initial plant state (default zero; the controller starts at ``controller.x0``).
    interp : {"zoh", "foh"}, default "zoh"
        How the reference is interpolated between grid points in the exact linear path.
    propagation : {"auto", "direct", "modal"}, default "auto"
        How the exact linear path runs. ``"direct"``: the ZOH recursion
        ``X[k+1] = Φ X[k] + G r[k]``, every state on the grid. ``"modal"`` (and
        ``"auto"`` where it applies): with a reference that is piecewise constant on
        the grid with at most 32 changes (a step at ``t = 0``, the default; a few
        steps; no change at all with ``interp="foh"``) and a diagonalisable closed
        loop, the response is a sum of exponentials evaluated for all samples at once
        in modal coordinates (:mod:`flexlink.sim.modal`), only the outputs, command and
        controller states computed; ``result.x`` is computed when first read. The
        eigenvector matrix must have ``cond₁(V) <= 1e6``; otherwise, or for another
        reference, the direct path runs (``"modal"`` then raises). ``meta["propagation"]``
        says which ran, ``meta["modal_cond"]`` the condition number and
        ``meta["modal_fallback"]`` why the modal path was not taken.

    Returns
    -------
    SimResult
        ``u`` is the applied plant input; ``extra`` holds ``"r"`` (``"r0"``, ...),
        ``"u_cmd"`` (the command before saturation and delay) and the controller
        states. ``meta["method"]`` is ``"exact"`` (a continuous linear controller without
        delay, saturation or sampling: the closed-loop matrix discretised by ZOH) or
        ``"stepped"``.
    """
    o = options if options is not None else StepOptions()
    dt = o.dt
    t = time_grid(o.t_end, dt)
    n, m = plant.n_states, plant.n_inputs
    c = controller
    Sx, Sy = _measurement_map(plant, c)
    x0v = _x0(x0, n)
    R = _reference_samples(reference, t, c, o.target)
    d = delay_samples(o.delay, dt)
    vmax, sample_rate = o.vmax, o.sample_rate
    lin = isinstance(c, LinearController)
    exact = lin and d == 0 and vmax is None and sample_rate is None and c.dt is None
    nref = R.shape[1]
    rnames = ["r"] if nref == 1 else [f"r{i}" for i in range(nref)]
    unames = ["u_cmd"] if m == 1 else [f"u_cmd{i}" for i in range(m)]
    meta: dict[str, Any] = {
        "dt": dt,
        "delay_samples": d,
        "vmax": vmax,
        "sample_rate": sample_rate,
        "loop": "closed",
        "references": list(c.references),
    }
    if interp not in ("zoh", "foh"):
        raise SimulationError(f"interp must be 'zoh' or 'foh', got {interp!r}")
    if propagation not in ("auto", "direct", "modal"):
        raise SimulationError(
            f"propagation must be 'auto', 'direct' or 'modal', got {propagation!r}"
        )
    modal = None
    if exact:
        Acl, Bcl, Ccl, Dcl = closed_loop_matrices(plant, c)
        X0 = np.r_[x0v, c.x0]
        if propagation != "direct":
            modal = _modal_loop(Acl, Bcl, Ccl, Dcl, X0, R, t, n, m, meta, propagation, interp)
    if modal is not None:
        X, Y, U, XC = modal
        Ucmd = U
        cnames = c.state_names
        meta["method"] = "exact"
    elif exact:
        if interp == "zoh":
            Phi, G0 = discretize(Acl, Bcl, dt)
            XX = propagate(Phi, R[:-1] @ G0.T, X0)
        else:
            Phi, G0, G1 = discretize(Acl, Bcl, dt, method="foh")
            XX = propagate(Phi, R[:-1] @ G0.T + R[1:] @ G1.T, X0)
        YU = XX @ Ccl.T + R @ Dcl.T
        meta["propagation"] = "direct"
        p = plant.n_outputs
        Y, U = YU[:, :p], YU[:, p:]
        X, XC = XX[:, :n], XX[:, n:]
        Ucmd = U
        cnames = c.state_names
        meta["method"] = "exact"
    else:
        X, Y, U, Ucmd, XC = _stepped(plant, c, Sx, Sy, R, t, x0v, dt, d, vmax, sample_rate)
        cnames = c.state_names if lin else []
        meta["method"] = "stepped"
    extra: dict[str, np.ndarray] = {}
    for i, nm in enumerate(rnames):
        extra[nm] = R[:, i]
    for i, nm in enumerate(unames):
        extra[nm] = Ucmd[:, i]
    for i, nm in enumerate(cnames):
        extra[nm] = XC[:, i]
    return SimResult(
        t=t,
        x=X,
        y=Y,
        u=U,
        states=plant.states,
        outputs=plant.outputs,
        inputs=plant.inputs,
        extra=extra,
        roles=plant.roles,
        meta=meta,
    )


def _modal_loop(
    Acl: np.ndarray,
    Bcl: np.ndarray,
    Ccl: np.ndarray,
    Dcl: np.ndarray,
    X0: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    n: int,
    m: int,
    meta: dict[str, Any],
    propagation: str,
    interp: str = "zoh",
) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray] | None:
    """The exact loop in modal coordinates, or ``None`` (with the reason in ``meta``)."""
    ntot = Acl.shape[0]
    rows = np.vstack([Ccl, np.eye(ntot)[n:]])  # [y; u; xc]
    drows = np.vstack([Dcl, np.zeros((ntot - n, Dcl.shape[1]))])
    got = modal_path(Acl, Bcl, rows, drows, X0, R, t, meta, propagation, interp)
    if got is None:
        return None
    out, states = got
    q = Ccl.shape[0]  # plant outputs, then plant inputs
    return states(n), out[:, : q - m], out[:, q - m : q], out[:, q:]


def _stepped(
    plant: LinearModel,
    c: Controller,
    Sx: np.ndarray,
    Sy: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    x0v: np.ndarray,
    dt: float,
    d: int,
    vmax: float | None,
    sample_rate: float | None,
) -> tuple[np.ndarray, ...]:
    """Plant ZOH-discretised on the grid, the controller's :meth:`step` at its rate."""
    A, B = as_dense(plant.A), as_dense(plant.B)
    C, D = as_dense(plant.C), as_dense(plant.D)
    n, m = B.shape
    T = t.size
    lin = isinstance(c, LinearController)
    if sample_rate is not None:
        ratio = _sample_ratio(sample_rate, dt)
    elif c.dt is not None:
        ratio = _sample_ratio(1.0 / c.dt, dt)
    else:
        ratio = 1
    if lin:
        cd = c.discretize(ratio * dt) if c.n_c else c
        if vmax is not None and cd.u_limit is None:
            cd = cd.replace(u_limit=float(vmax))
    else:
        cd = c
    Phi, G = discretize(A, B, dt)
    Phi = np.asarray(Phi)
    G = np.asarray(G)
    nc = cd.n_c if lin else 0
    X = np.empty((T, n))
    Y = np.empty((T, plant.n_outputs))
    U = np.zeros((T, m))
    Ucmd = np.zeros((T, m))
    XC = np.empty((T, nc))
    x = x0v.copy()
    lim = None if vmax is None else float(vmax)
    u_hold = np.zeros(m)
    u_prev = np.zeros(m)
    sat_hist = np.zeros((T, m))  # saturated command on the grid (before the delay)
    hasD = bool(np.any(D))
    use_y = bool(np.any(Sy))
    cd.reset(Sx @ x + (Sy @ (C @ x) if use_y else 0.0), R[0])
    for k in range(T):
        X[k] = x
        if nc:
            XC[k] = cd.state
        if k % ratio == 0:
            meas = Sx @ x
            if use_y:
                meas = meas + Sy @ (C @ x + (D @ u_prev if hasD else 0.0))
            cmd = np.asarray(cd.step(float(t[k]), meas, R[k]), dtype=float).reshape(m)
            if not np.all(np.isfinite(cmd)):
                raise SimulationError(f"controller returned a non-finite command at t={t[k]:g} s")
            u_hold = cmd if lim is None else np.clip(cmd, -lim, lim)
            Ucmd[k] = cmd
        else:
            Ucmd[k] = Ucmd[k - 1]
        sat_hist[k] = u_hold
        u = sat_hist[k - d] if k >= d else np.zeros(m)
        U[k] = u
        u_prev = u
        Y[k] = C @ x + D @ u
        x = Phi @ x + G @ u
    return X, Y, U, Ucmd, XC


def simulate_closed_loop(
    plant: LinearModel,
    K: Any,
    *,
    reference: Any = None,
    x_ref: Any = None,
    ref_states: Any = "hub_angle",
    feedforward: Any = None,
    integral: IntegralAction | Sequence[IntegralAction] | None = None,
    observer: Observer | None = None,
    options: StepOptions | None = None,
    x0: Any = None,
    interp: str = "zoh",
    propagation: str = "auto",
) -> SimResult:
    """Simulate the tracking loop ``u = K (x_ref - x̂) + N_ff r - K_i z`` (Figs. 5.10/5.12).

    Builds the controller with :func:`state_feedback` and runs it with
    :func:`simulate_loop`.

    Parameters
    ----------
    plant : LinearModel
    K : array_like, shape (m, n)
        State-feedback gain (plant state order).
    reference : Signal, float, callable, ndarray or dict, optional
        The reference ``r(t)``; a number means a step of that size at ``t = 0``
        (e.g. ``np.deg2rad(80)``). Default: a step of ``options.target``
        (``Step(1.0)`` if ``x_ref`` is given).
    x_ref : array_like, shape (n,), optional
        A constant state reference applied at ``t = 0`` (``r = Step(1)``,
        ``M = x_ref``); overrides ``ref_states``.
    ref_states : str, sequence of str or array_like, default "hub_angle"
        ``x_ref = M r`` (see :func:`reference_map`): by default θ_ref at the
        hub-angle state and zero elsewhere, found by role whatever the state order.
    feedforward, integral, observer
        See :func:`state_feedback`.
    options : StepOptions, optional
        Horizon, grid, delay, saturation, sample rate (see :func:`simulate_loop`).
    x0, interp, propagation
        See :func:`simulate_loop`.

    Returns
    -------
    SimResult
    """
    if x_ref is not None:
        ref_states = np.asarray(x_ref, dtype=float).reshape(-1)
        if reference is None:
            reference = Step(1.0)
    ctrl = state_feedback(
        plant,
        K,
        ref_states=ref_states,
        feedforward=feedforward,
        integral=integral,
        observer=observer,
    )
    return simulate_loop(
        plant, ctrl, reference, options=options, x0=x0, interp=interp, propagation=propagation
    )
