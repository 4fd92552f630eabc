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

where ``x̂ = x`` without an observer, and ``x̂ = C_o x̂_o`` with
``dx̂_o/dt = A_o x̂_o + B_o [u; y_meas]`` with one.

:func:`simulate_loop` runs plant + controller. With a continuous controller and no
delay, saturation or sampling the loop is linear and is simulated exactly (the
closed-loop matrix, with ``r`` as input, discretised by ZOH on the grid). Otherwise
it steps sample by sample: the plant ZOH-discretised at ``dt``, the controller
evaluated on the grid (every step, or every ``1/sample_rate`` with the command
held), the command clipped to ``±vmax``, then delayed by a whole number of steps.

Examples
--------
>>> import numpy as np
>>> from flexlink.bondgraph.linear import LinearModel
>>> plant = LinearModel(np.array([[0.0, 1.0], [0.0, -1.0]]), np.array([[0.0], [1.0]]),
...                     np.eye(2), np.zeros((2, 1)), states=["theta", "omega"],
...                     outputs=["theta", "omega"], roles={"hub_angle": "theta"})
>>> res = simulate_closed_loop(plant, [[4.0, 2.0]], reference=1.0, t_end=10.0)
>>> round(float(res.output("theta")[-1]), 4), float(res.u[0, 0])
(1.0, 4.0)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..bondgraph.linear import LinearModel, as_dense
from ..errors import ShapeError
from .linear import (
    SimulationError,
    _eval_input,
    _x0,
    delay_samples,
    discretize,
    propagate,
    time_grid,
)
from .results import SimResult
from .signals import Signal, Step

__all__ = [
    "LinearController",
    "IntegralAction",
    "Observer",
    "state_feedback",
    "reference_map",
    "closed_loop_matrices",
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


class LinearController:
    """A linear controller (continuous, or discrete with period ``dt``).

    Parameters
    ----------
    n_ref, n_x, n_y, n_u : int
        Sizes of the reference, plant state, plant output and plant input.
    A, B_r, B_x, B_y, B_u, C, D_r, D_x, D_y : array_like, optional
        The blocks of the equations in the module docstring; omitted blocks are zero.
        ``A`` is ``n_c x n_c`` (``n_c = 0``: a static controller).
    dt : float, optional
        ``None`` (default): continuous time. A number: a discrete controller updated
        every ``dt`` seconds (``simulate_loop`` then needs ``sample_rate = 1/dt``).
    x0 : array_like, optional
        Initial controller state (default zero).
    state_names : sequence of str, optional
        Names of the controller states (for results).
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
        state_names: Sequence[str] | None = None,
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
        if dt is not None and not (math.isfinite(float(dt)) and float(dt) > 0):
            raise SimulationError(f"controller period dt must be > 0, got {dt}")
        self.dt = None if dt is None else float(dt)
        self.x0 = _x0(x0, nc, "controller")
        names = list(state_names) if state_names is not None else [f"xc{i}" for i in range(nc)]
        if len(names) != nc:
            raise ShapeError(f"controller has {nc} states but {len(names)} state names")
        self.state_names = names

    @property
    def is_static(self) -> bool:
        return self.n_c == 0

    def _blocks(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in ("B_r", "B_x", "B_y", "B_u")}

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
            for k in ("B_r", "B_x", "B_y", "B_u")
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
            out = self._copy()
            out.dt = float(dt)
            return out
        Ball = np.hstack([self.B_r, self.B_x, self.B_y, self.B_u])
        Phi, G = discretize(self.A, Ball, dt)
        i = np.cumsum([0, self.n_ref, self.n_x, self.n_y, self.n_u])
        return LinearController(
            n_ref=self.n_ref,
            n_x=self.n_x,
            n_y=self.n_y,
            n_u=self.n_u,
            A=np.array(Phi),
            B_r=G[:, i[0] : i[1]],
            B_x=G[:, i[1] : i[2]],
            B_y=G[:, i[2] : i[3]],
            B_u=G[:, i[3] : i[4]],
            C=self.C,
            D_r=self.D_r,
            D_x=self.D_x,
            D_y=self.D_y,
            dt=dt,
            x0=self.x0,
            state_names=self.state_names,
        )

    def _copy(self) -> LinearController:
        return LinearController(
            n_ref=self.n_ref,
            n_x=self.n_x,
            n_y=self.n_y,
            n_u=self.n_u,
            A=self.A if self.n_c else None,
            C=self.C,
            D_r=self.D_r,
            D_x=self.D_x,
            D_y=self.D_y,
            dt=self.dt,
            x0=self.x0,
            state_names=self.state_names,
            **self._blocks(),
        )

    def __repr__(self) -> str:
        kind = "continuous" if self.dt is None else f"discrete dt={self.dt:g}"
        return (
            f"LinearController({kind}, states={self.n_c}, n_ref={self.n_ref}, n_x={self.n_x}, "
            f"n_y={self.n_y}, n_u={self.n_u})"
        )


@dataclass(frozen=True)
class IntegralAction:
    """Integral of the tracking error of one plant output.

    ``dz/dt = y[output] - r[ref_index]`` and the controller adds ``-gain * z``, so a
    design by LQR on the plant augmented with ``dz/dt = C_j x - r`` gives
    ``K_aug = [K, gain]`` directly.

    Parameters
    ----------
    output : str
        Plant output name or role (e.g. ``"theta"`` or ``"hub_angle_output"``).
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
    """A state observer ``dx̂_o/dt = A x̂_o + B [u; y_meas]``, estimate ``x̂ = C x̂_o``.

    Parameters
    ----------
    A : array_like, shape (n_o, n_o)
    B : array_like, shape (n_o, m + len(outputs))
        Columns: first the plant inputs, then the measured outputs.
    C : array_like, shape (n, n_o), optional
        Map from observer state to the plant-state estimate (default identity; then
        ``n_o`` must equal the number of plant states).
    outputs : sequence of str, optional
        The measured plant outputs (names or roles), default all outputs.
    x0 : array_like, optional
        Initial observer state (default zero).
    dt : float, optional
        ``None``: continuous observer. A number: a discrete observer
        ``x̂_o[k+1] = A x̂_o[k] + B [u[k]; y[k]]`` run at that period.
    """

    A: Any
    B: Any
    C: Any = None
    outputs: Sequence[str] | None = None
    x0: Any = None
    dt: float | None = None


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


def state_feedback(
    plant: LinearModel,
    K: Any,
    *,
    ref_states: Any = "hub_angle",
    feedforward: Any = None,
    integral: IntegralAction | Sequence[IntegralAction] | None = None,
    observer: Observer | None = None,
) -> LinearController:
    """The tracking controller ``u = K (M r - x̂) + N_ff r - K_i z`` as a :class:`LinearController`.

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
        Feed back the estimate instead of the true state.
    """
    n, m, p = plant.n_states, plant.n_inputs, plant.n_outputs
    Kmat = _mat(K, (m, n), "K")
    M = reference_map(plant, ref_states)
    nr = M.shape[1]
    Nff = _mat(feedforward, (m, nr), "feedforward N_ff")
    dims = dict(n_ref=nr, n_x=n, n_y=p, n_u=m)
    ctrls: list[LinearController] = []
    if observer is None:
        ctrls.append(LinearController(D_r=Kmat @ M + Nff, D_x=-Kmat, **dims))
    else:
        Ao = np.asarray(observer.A, dtype=float)
        no = Ao.shape[0] if Ao.ndim == 2 else -1
        if Ao.ndim != 2 or Ao.shape[1] != no:
            raise ShapeError(f"observer A must be square; got shape {Ao.shape}")
        Co = np.eye(n) if observer.C is None else _mat(observer.C, (n, no), "observer C")
        if observer.C is None and no != n:
            raise ShapeError(
                f"observer has {no} states; give C (n x n_o) to map them to {n} states"
            )
        meas = list(plant.outputs) if observer.outputs is None else list(observer.outputs)
        sel = np.zeros((len(meas), p))
        for i, nm in enumerate(meas):
            sel[i, plant.output_index(nm)] = 1.0
        Bo = _mat(observer.B, (no, m + len(meas)), "observer B")
        ctrls.append(
            LinearController(
                A=Ao,
                B_u=Bo[:, :m],
                B_y=Bo[:, m:] @ sel,
                C=-Kmat @ Co,
                D_r=Kmat @ M + Nff,
                x0=observer.x0,
                dt=observer.dt,
                state_names=[f"xhat{i}" for i in range(no)],
                **dims,
            )
        )
    ints = (
        []
        if integral is None
        else ([integral] if isinstance(integral, IntegralAction) else list(integral))
    )
    for ia in ints:
        j = plant.output_index(ia.output)
        if not (0 <= int(ia.ref_index) < nr):
            raise ShapeError(f"integral ref_index {ia.ref_index} out of range for {nr} references")
        By = np.zeros((1, p))
        By[0, j] = 1.0
        Br = np.zeros((1, nr))
        Br[0, int(ia.ref_index)] = -1.0
        ctrls.append(
            LinearController(
                A=np.zeros((1, 1)),
                B_y=By,
                B_r=Br,
                C=-_mat(np.asarray(ia.gain, float).reshape(-1, 1), (m, 1), "integral gain"),
                state_names=[f"z[{plant.outputs[j]}]"],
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
    if controller.dt is not None and controller.n_c:
        raise SimulationError("closed_loop_matrices needs a continuous controller")
    A, B = as_dense(plant.A), as_dense(plant.B)
    C, D = as_dense(plant.C), as_dense(plant.D)
    n, m = B.shape
    nc = controller.n_c
    c = controller
    # algebraic loop u = ... + D_y (C x + D u)
    L = np.eye(m) - c.D_y @ D
    try:
        F = np.linalg.inv(L)
    except np.linalg.LinAlgError:
        raise SimulationError("algebraic loop through the plant's D matrix is singular") from None
    Kx = F @ (c.D_x + c.D_y @ C)
    Kc = F @ c.C
    Kr = F @ c.D_r
    Acl = np.zeros((n + nc, n + nc))
    Acl[:n, :n] = A + B @ Kx
    Acl[:n, n:] = B @ Kc
    Bcl = np.vstack([B @ Kr, np.zeros((nc, Kr.shape[1]))])
    if nc:
        Ybx = C + D @ Kx  # y = Ybx x + Ybc xc + Ybr r
        Acl[n:, :n] = c.B_x + c.B_y @ Ybx + c.B_u @ Kx
        Acl[n:, n:] = c.A + c.B_y @ D @ Kc + c.B_u @ Kc
        Bcl[n:] = c.B_r + c.B_y @ D @ Kr + c.B_u @ Kr
    Ccl = np.vstack([np.hstack([C + D @ Kx, D @ Kc]), np.hstack([Kx, Kc])])
    Dcl = np.vstack([D @ Kr, Kr])
    return Acl, Bcl, Ccl, Dcl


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


def simulate_loop(
    plant: LinearModel,
    controller: LinearController,
    reference: Any = None,
    *,
    t_end: float = 5.0,
    dt: float = 1e-3,
    x0: Any = None,
    delay: float = 0.0,
    vmax: float | None = None,
    sample_rate: float | None = None,
    interp: str = "zoh",
) -> SimResult:
    """Simulate ``plant`` under ``controller`` on the grid ``0, dt, ..., t_end``.

    Parameters
    ----------
    plant : LinearModel
    controller : LinearController
    reference : Signal, float, callable, ndarray or list of signals, optional
        ``r(t)`` with ``controller.n_ref`` channels (default zero).
    t_end, dt : float
        Defaults 5 s and 1 ms; ``t = 0`` is on the grid.
    x0 : array_like, optional
        Initial plant state (default zero; the controller starts at ``controller.x0``).
    delay : float, default 0.0
        Transport delay between the controller and the plant (s, whole steps; the
        delayed command is 0 before it arrives).
    vmax : float, optional
        Actuator saturation: the command is clipped to ``[-vmax, vmax]``.
    sample_rate : float, optional
        Digital control: the controller runs every ``1/sample_rate`` s (a whole
        number of steps) and its command is held (ZOH) in between. ``None``: continuous.
    interp : {"zoh", "foh"}, default "zoh"
        How the reference is interpolated between grid points in the exact linear path.

    Returns
    -------
    SimResult
        ``u`` is the applied plant input; ``extra`` holds ``"r"`` (``"r0"``, ...),
        ``"u_cmd"`` (the command before saturation and delay) and the controller
        states. ``meta["method"]`` is ``"exact"`` or ``"stepped"``.
    """
    t = time_grid(t_end, dt)
    n, m = plant.n_states, plant.n_inputs
    c = controller
    if (c.n_x, c.n_y, c.n_u) != (n, plant.n_outputs, m):
        raise ShapeError(
            f"controller interface (n_x={c.n_x}, n_y={c.n_y}, n_u={c.n_u}) does not match plant "
            f"{plant.name!r} (n={n}, p={plant.n_outputs}, m={m})"
        )
    x0v = _x0(x0, n)
    R = _eval_input(reference, t, c.n_ref, "reference")
    d = delay_samples(delay, dt)
    if vmax is not None and not (math.isfinite(float(vmax)) and float(vmax) > 0):
        raise SimulationError(f"saturation limit vmax must be finite and > 0, got {vmax}")
    exact = d == 0 and vmax is None and sample_rate is None and (c.dt is None or c.n_c == 0)
    rnames = ["r"] if c.n_ref == 1 else [f"r{i}" for i in range(c.n_ref)]
    unames = ["u_cmd"] if m == 1 else [f"u_cmd{i}" for i in range(m)]
    meta: dict[str, Any] = {
        "dt": dt,
        "delay_samples": d,
        "vmax": vmax,
        "sample_rate": sample_rate,
        "loop": "closed",
    }
    if exact:
        Acl, Bcl, Ccl, Dcl = closed_loop_matrices(plant, c)
        X0 = np.r_[x0v, c.x0]
        if interp == "zoh":
            Phi, G0 = discretize(Acl, Bcl, dt)
            XX = propagate(Phi, R[:-1] @ G0.T, X0)
        elif interp == "foh":
            Phi, G0, G1 = discretize(Acl, Bcl, dt, method="foh")
            XX = propagate(Phi, R[:-1] @ G0.T + R[1:] @ G1.T, X0)
        else:
            raise SimulationError(f"interp must be 'zoh' or 'foh', got {interp!r}")
        YU = XX @ Ccl.T + R @ Dcl.T
        p = plant.n_outputs
        Y, U = YU[:, :p], YU[:, p:]
        X, XC = XX[:, :n], XX[:, n:]
        Ucmd = U
        meta["method"] = "exact"
    else:
        X, Y, U, Ucmd, XC = _stepped(plant, c, R, t, x0v, dt, d, vmax, sample_rate)
        meta["method"] = "stepped"
    extra: dict[str, np.ndarray] = {}
    for i, nm in enumerate(rnames):
        extra[nm] = R[:, i]
    for i, nm in enumerate(unames):
        extra[nm] = Ucmd[:, i]
    for i, nm in enumerate(c.state_names):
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


def _stepped(
    plant: LinearModel,
    c: LinearController,
    R: np.ndarray,
    t: np.ndarray,
    x0v: np.ndarray,
    dt: float,
    d: int,
    vmax: float | None,
    sample_rate: float | None,
) -> tuple[np.ndarray, ...]:
    A, B = as_dense(plant.A), as_dense(plant.B)
    C, D = as_dense(plant.C), as_dense(plant.D)
    n, m = B.shape
    T = t.size
    ratio = 1 if sample_rate is None else _sample_ratio(sample_rate, dt)
    if sample_rate is None and c.dt is not None and c.n_c:
        ratio = _sample_ratio(1.0 / c.dt, dt)
    cd = c.discretize(ratio * dt) if c.n_c else c
    Phi, G = discretize(A, B, dt)
    Phi = np.asarray(Phi)
    G = np.asarray(G)
    hasD = bool(np.any(D))
    X = np.empty((T, n))
    Y = np.empty((T, plant.n_outputs))
    U = np.zeros((T, m))
    Ucmd = np.zeros((T, m))
    XC = np.empty((T, c.n_c))
    x = x0v.copy()
    xc = c.x0.copy()
    lim = None if vmax is None else float(vmax)
    u_hold = np.zeros(m)
    u_prev = np.zeros(m)
    sat_hist = np.zeros((T, m))  # saturated command on the grid (before the delay)
    Cc, Dr, Dx, Dy = cd.C, cd.D_r, cd.D_x, cd.D_y
    Ac, Br, Bx, By, Bu = cd.A, cd.B_r, cd.B_x, cd.B_y, cd.B_u
    use_y = bool(np.any(Dy)) or bool(np.any(By))
    for k in range(T):
        X[k] = x
        XC[k] = xc
        y_meas = C @ x + (D @ u_prev if hasD else 0.0) if use_y else None
        if k % ratio == 0:
            cmd = Cc @ xc + Dr @ R[k] + Dx @ x
            if use_y:
                cmd = cmd + Dy @ y_meas
            u_hold = cmd if lim is None else np.clip(cmd, -lim, lim)
            Ucmd[k] = cmd
            if c.n_c:
                w = Br @ R[k] + Bx @ x + Bu @ u_hold
                if use_y:
                    w = w + By @ y_meas
                xc = Ac @ xc + w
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
    t_end: float = 5.0,
    dt: float = 1e-3,
    x0: Any = None,
    delay: float = 0.0,
    vmax: float | None = None,
    sample_rate: float | None = None,
    interp: str = "zoh",
) -> SimResult:
    """Simulate the tracking loop ``u = K (x_ref - x̂) + N_ff r - K_i z`` (Figs. 5.10/5.12).

    Parameters
    ----------
    plant : LinearModel
    K : array_like, shape (m, n)
        State-feedback gain (plant state order).
    reference : Signal, float, callable or ndarray, optional
        The reference ``r(t)``; a number means a step of that size at ``t = 0``
        (e.g. ``np.deg2rad(80)``). Default: ``Step(1.0)`` if ``x_ref`` is an array,
        else zero.
    x_ref : array_like, shape (n,), optional
        A constant state reference applied at ``t = 0`` (``r = Step(1)``,
        ``M = x_ref``); overrides ``ref_states``.
    ref_states : str, sequence of str or array_like, default "hub_angle"
        ``x_ref = M r`` (see :func:`reference_map`): by default θ_ref at the
        hub-angle state and zero elsewhere, found by role whatever the state order.
    feedforward, integral, observer
        See :func:`state_feedback`.
    t_end, dt, x0, delay, vmax, sample_rate, interp
        See :func:`simulate_loop`. With no delay, saturation or sampling the loop is
        simulated exactly (ZOH of the closed loop with the reference as input).

    Returns
    -------
    SimResult
    """
    if x_ref is not None:
        ref_states = np.asarray(x_ref, dtype=float).reshape(-1)
        if reference is None:
            reference = Step(1.0)
    if reference is not None and not isinstance(reference, Signal) and np.ndim(reference) == 0:
        if not callable(reference):
            reference = Step(float(reference))
    ctrl = state_feedback(
        plant,
        K,
        ref_states=ref_states,
        feedforward=feedforward,
        integral=integral,
        observer=observer,
    )
    return simulate_loop(
        plant,
        ctrl,
        reference,
        t_end=t_end,
        dt=dt,
        x0=x0,
        delay=delay,
        vmax=vmax,
        sample_rate=sample_rate,
        interp=interp,
    )
