"""Private helpers of the sampled controllers (PID, MPC, H∞, sliding mode); not public API.

- :func:`run_sampled`: a small sample loop (ZOH plant, controller at its period, command
  saturated and delayed) used by ``flexlink step``/``bench-controllers`` for the
  controllers of issue 12 until the general simulator runs :class:`~flexlink.sim.controller.Controller`
  objects (then it is replaced by that runner; it is not a second simulator for the rest
  of flexlink).
- :func:`steady_target`: the equilibrium ``(x_s, u_s)`` with the hub angle at the target.
- :func:`measurement_selector`: the rows mapping a plant state to the named signals.
- :class:`DiscreteLTI`: a discrete linear controller ``x_c+ = A x_c + B v, u = C x_c + D v``
  on ``v = [r; y]`` as a :class:`~flexlink.sim.controller.Controller`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..bondgraph.linear import LinearModel, as_dense
from ..errors import DesignError
from ..sim.controller import Controller

__all__ = [
    "run_sampled",
    "steady_target",
    "measurement_selector",
    "DiscreteLTI",
    "step_of",
    "sample_ratio",
]


def measurement_selector(plant: LinearModel, names: Sequence[str]) -> np.ndarray:
    """``S`` with ``y_named = S x`` (plant outputs by name, else states by name).

    Raises :class:`DesignError` for a name that is neither (the plants here have ``D = 0``
    for the measured outputs).
    """
    C = as_dense(plant.C)
    S = np.zeros((len(names), plant.n_states))
    for i, nm in enumerate(names):
        if nm in plant.outputs:
            S[i] = C[plant.outputs.index(nm)]
        elif nm in plant.states:
            S[i, plant.states.index(nm)] = 1.0
        else:
            raise DesignError(
                f"controller reads {nm!r}, which model {plant.name!r} has neither as an output "
                f"({plant.outputs}) nor as a state"
            )
    return S


def steady_target(
    A: np.ndarray, B: np.ndarray, c_hub: np.ndarray, r: float, *, discrete: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Equilibrium ``(x_s, u_s)`` with ``c_hub @ x_s = r`` (least squares, minimum norm).

    Continuous: ``A x_s + B u_s = 0``; discrete: ``A x_s + B u_s = x_s``.
    """
    n, m = B.shape
    Ae = A - np.eye(n) if discrete else A
    M = np.block([[Ae, B], [c_hub.reshape(1, -1), np.zeros((1, m))]])
    rhs = np.r_[np.zeros(n), r]
    sol, *_ = np.linalg.lstsq(M, rhs, rcond=None)
    if np.linalg.norm(M @ sol - rhs) > 1e-8 * max(1.0, abs(r)):
        raise DesignError("no equilibrium holds the hub at the target (check the model)")
    return sol[:n], sol[n:]


def sample_ratio(period: float, dt: float) -> int:
    """Whole number of grid steps per controller period (error otherwise)."""
    k = int(round(period / dt))
    if k < 1 or abs(period / dt - k) > 1e-6:
        raise DesignError(
            f"controller period {period:g} s is not a whole number of grid steps dt={dt:g} s"
        )
    return k


class DiscreteLTI(Controller):
    """``x_c[k+1] = A x_c[k] + B v[k]``, ``u[k] = C x_c[k] + D v[k]``, ``v = [r; y]``."""

    def __init__(
        self,
        A: Any,
        B: Any,
        C: Any,
        D: Any,
        *,
        dt: float,
        inputs: Sequence[str],
        references: Sequence[str] = ("theta",),
        outputs: Sequence[str] = ("V",),
        kind: str = "lti",
    ) -> None:
        self.A = np.atleast_2d(np.asarray(A, float))
        self.B = np.atleast_2d(np.asarray(B, float))
        self.C = np.atleast_2d(np.asarray(C, float))
        self.D = np.atleast_2d(np.asarray(D, float))
        self.inputs = tuple(inputs)
        self.references = tuple(references)
        self.outputs = tuple(outputs)
        self.dt = float(dt)
        self.kind = kind
        self._x = np.zeros(self.A.shape[0])

    @property
    def order(self) -> int:
        return int(self.A.shape[0])

    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:
        self._x = np.zeros(self.A.shape[0])

    def step(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        v = np.r_[np.asarray(r, float).ravel(), np.asarray(y, float).ravel()]
        u = self.C @ self._x + self.D @ v
        self._x = self.A @ self._x + self.B @ v
        return u


def run_sampled(
    plant: LinearModel,
    controller: Controller,
    target: float,
    *,
    t_end: float = 5.0,
    dt: float = 1e-3,
    vmax: float | None = None,
    delay: float = 0.0,
    x0: Any = None,
) -> Any:
    """Run ``controller`` on the ZOH-discretised ``plant`` for a step of ``target`` rad.

    The controller is called every ``controller.dt`` (a whole number of grid steps) with
    the named measurements; its command is held, clipped to ``±vmax`` and delayed by
    ``delay`` (whole grid steps). ``meta`` holds ``"time_per_sample_s"`` (median and
    max wall time of :meth:`Controller.step`) and ``"clamped_samples"`` (controller
    samples whose command exceeded ``vmax``).
    """
    from ..sim.linear import delay_samples, discretize, time_grid
    from ..sim.results import SimResult

    t = time_grid(t_end, dt)
    A, B = as_dense(plant.A), as_dense(plant.B)
    C, D = as_dense(plant.C), as_dense(plant.D)
    n, m = B.shape
    Phi, G = (np.asarray(a) for a in discretize(A, B, dt))
    period = controller.dt if controller.dt is not None else dt
    ratio = sample_ratio(period, dt)
    d = delay_samples(delay, dt)
    S = measurement_selector(plant, controller.inputs)
    x = np.zeros(n) if x0 is None else np.asarray(x0, float).copy()
    T = t.size
    X, Y = np.empty((T, n)), np.empty((T, plant.n_outputs))
    U, Ucmd = np.zeros((T, m)), np.zeros((T, m))
    r = np.full(len(controller.references) or 1, float(target))
    controller.reset(S @ x, r)
    hold = np.zeros(m)
    cmd = np.zeros(m)
    sat = np.zeros((T, m))
    times: list[float] = []
    clamped = 0
    lim = None if vmax is None else float(vmax)
    for k in range(T):
        X[k] = x
        if k % ratio == 0:
            y = S @ x
            t0 = time.perf_counter()
            cmd = np.asarray(controller.step(float(t[k]), y, r), float).reshape(m)
            times.append(time.perf_counter() - t0)
            if not np.all(np.isfinite(cmd)):
                raise DesignError(f"controller {controller.kind!r} returned {cmd} at t={t[k]:g}")
            hold = cmd
            if lim is not None:
                if np.any(np.abs(cmd) > lim):
                    clamped += 1
                hold = np.clip(cmd, -lim, lim)
        Ucmd[k] = cmd
        sat[k] = hold
        u = sat[k - d] if k >= d else np.zeros(m)
        U[k] = u
        Y[k] = C @ x + D @ u
        x = Phi @ x + G @ u
    tt = np.asarray(times)
    meta = {
        "dt": dt,
        "loop": "closed",
        "method": "sampled",
        "vmax": vmax,
        "sample_rate": 1.0 / period,
        "delay_samples": d,
        "clamped_samples": int(clamped),
        "time_per_sample_s": {
            "median": float(np.median(tt)) if tt.size else math.nan,
            "max": float(np.max(tt)) if tt.size else math.nan,
        },
    }
    extra = {"r": np.full(T, float(target)), "u_cmd": Ucmd[:, 0]}
    if m > 1:
        extra = {"r": extra["r"], **{f"u_cmd{i}": Ucmd[:, i] for i in range(m)}}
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


def step_of(
    plant: LinearModel,
    controller: Controller,
    *,
    target_deg: float = 80.0,
    t_end: float = 5.0,
    dt: float = 1e-3,
    vmax: float | None = None,
    delay: float = 0.0,
) -> tuple[Any, Any]:
    """``(SimResult, StepMetrics)`` of a step of ``target_deg`` (see :func:`run_sampled`)."""
    from .simulate import metrics_of

    target = math.radians(target_deg)
    res = run_sampled(plant, controller, target, t_end=t_end, dt=dt, vmax=vmax, delay=delay)
    return res, metrics_of(res, plant, target)
