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

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..core.linear import LinearModel, as_dense
from ..errors import DesignError
from ..sim.controller import Controller

__all__ = [
    "run_sampled",
    "steady_target",
    "measurement_selector",
    "DiscreteLTI",
    "step_of",
    "sample_ratio",
    "sampled_loop_eigenvalues",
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

    def closed_loop_eigenvalues(self, plant: LinearModel) -> np.ndarray:
        """Equivalent continuous eigenvalues ``ln(z)/T`` of the sampled loop with ``plant``."""
        n_r = len(self.references)
        M = measurement_selector(plant, self.inputs)
        return sampled_loop_eigenvalues(
            plant, self.dt, self.D[:, n_r:] @ M, Ac=self.A, Bc=self.B[:, n_r:] @ M, Cc=self.C
        )


def sampled_loop_eigenvalues(
    plant: LinearModel,
    dt: float,
    K: np.ndarray,
    *,
    Ac: Any = None,
    Bc: Any = None,
    Cc: Any = None,
) -> np.ndarray:
    """Eigenvalues of the ZOH loop ``x⁺ = Φx + Γu``, ``x_c⁺ = A_c x_c + B_c x``,
    ``u = K x + C_c x_c`` (reference zero), as equivalent continuous eigenvalues
    ``s = ln(z)/T`` sorted by real part (``z = 0`` gives ``-inf``).

    Examples
    --------
    >>> from flexlink.core.linear import LinearModel
    >>> p = LinearModel(np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)))
    >>> np.round(sampled_loop_eigenvalues(p, 0.1, np.array([[-5.0]])).real, 4)   # z = 0.5
    array([-6.9315])
    """
    from ..sim.linear import discretize

    Phi, G = (np.asarray(a) for a in discretize(as_dense(plant.A), as_dense(plant.B), dt))
    K = np.atleast_2d(np.asarray(K, float))
    top = Phi + G @ K
    if Ac is not None and np.size(Ac):
        Ac, Bc, Cc = (np.atleast_2d(np.asarray(a, float)) for a in (Ac, Bc, Cc))
        top = np.block([[top, G @ Cc], [Bc, Ac]])
    z = np.linalg.eigvals(top).astype(complex)
    with np.errstate(divide="ignore"):
        s = np.where(np.abs(z) > 0, np.log(np.where(z == 0, 1, z)) / dt, -np.inf)
    return s[np.lexsort((s.imag, s.real))]


class _Timed(Controller):
    """Delegates to ``inner`` and records the wall time of every :meth:`step`."""

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.inputs, self.references, self.outputs = inner.inputs, inner.references, inner.outputs
        self.dt, self.kind = inner.dt, inner.kind
        self.times: list[float] = []

    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:
        self.times = []
        self.inner.reset(y0, r0)

    def step(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        u = self.inner.step(t, y, r)
        self.times.append(time.perf_counter() - t0)
        return u

    def assumptions(self) -> dict[str, Any]:
        return self.inner.assumptions()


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
    """Run ``controller`` on ``plant`` for a step of ``target`` rad (``flexlink.sim``'s loop).

    :func:`flexlink.sim.closed_loop.simulate_loop` runs the controller every
    ``controller.dt`` against the ZOH-discretised plant (command held, clipped to
    ``±vmax``, delayed by ``delay``). This adds to ``meta``: ``"time_per_sample_s"``
    (median and max wall time of :meth:`Controller.step`) and ``"clamped_samples"``
    (controller samples whose command exceeded ``vmax``).
    """
    from ..sim.closed_loop import LinearController, simulate_loop
    from ..sim.options import StepOptions

    o = StepOptions(target=float(target), t_end=t_end, dt=dt, vmax=vmax, delay=delay)
    timed = controller if isinstance(controller, LinearController) else _Timed(controller)
    t0 = time.perf_counter()
    res = simulate_loop(plant, timed, options=o, x0=x0)
    wall = time.perf_counter() - t0
    period = controller.dt if controller.dt is not None else dt
    ratio = sample_ratio(period, dt)
    tt = np.asarray(getattr(timed, "times", []))
    if tt.size == 0:  # a linear controller: time its step() on the recorded measurements
        tt = _replay_times(controller, res, ratio, wall)
    ucmd = np.column_stack(
        [res.extra[k] for k in res.extra if k == "u_cmd" or k.startswith("u_cmd")]
    )
    clamped = 0 if vmax is None else int(np.sum(np.any(np.abs(ucmd[::ratio]) > vmax, axis=1)))
    res.meta.update(
        {
            "sample_rate": 1.0 / period,
            "clamped_samples": clamped,
            "time_per_sample_s": {"median": float(np.median(tt)), "max": float(np.max(tt))},
        }
    )
    return res


def _replay_times(c: Any, res: Any, ratio: int, wall: float) -> np.ndarray:
    """Wall time of ``c.step`` replayed on the run's measurements ``[x; y]`` (a linear
    controller is run by the simulator's own loop, which cannot be timed per sample)."""
    if c.n_c and c.dt is None:
        return np.array([wall / max(1, res.t.size)])
    c.reset(np.r_[res.x[0], res.y[0]], np.atleast_1d(res.extra["r"][0]))
    out = []
    for k in range(0, res.t.size, ratio):
        v = np.r_[res.x[k], res.y[k]]
        r = np.atleast_1d(res.extra["r"][k])
        t0 = time.perf_counter()
        c.step(float(res.t[k]), v, r)
        out.append(time.perf_counter() - t0)
    return np.asarray(out)


def step_of(plant: LinearModel, controller: Controller, options: Any = None) -> tuple[Any, Any]:
    """``(SimResult, StepMetrics)`` of the step in ``options`` (a :class:`StepOptions`)."""
    from ..sim.options import StepOptions
    from .simulate import metrics_of

    o = options if options is not None else StepOptions()
    if o.sample_rate is not None:
        raise DesignError(f"a {controller.kind!r} controller runs at its own rate; no sample_rate")
    res = run_sampled(
        plant, controller, o.target, t_end=o.t_end, dt=o.dt, vmax=o.vmax, delay=o.delay
    )
    return res, metrics_of(res, plant, o.target)
