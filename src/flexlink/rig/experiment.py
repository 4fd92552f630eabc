"""Running experiments on a rig: state estimation, controllers, logging to a directory.

The thesis's rig (Section 5.5) measures the hub angle θ (encoder) and the tip
deflection α (strain gauge) and differentiates both to obtain θ̇ and α̇; the four
estimated states are fed back through the LQR gain designed on the lumped model.
:class:`FilteredDifferentiator` is that derivative (a first-order filtered
differentiator ``s ω_c / (s + ω_c)``, discretised by backward Euler), and
:class:`RigStateFeedback` is the loop ``u = K (x_ref − x̂)``.

Examples
--------
>>> d = FilteredDifferentiator(omega_c=200.0, dt=1e-3)
>>> [round(d(0.001 * k), 3) for k in range(4)]   # a unit ramp: derivative -> 1
[0.0, 0.167, 0.306, 0.421]
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import __version__
from ..errors import DesignError, OutputDirError
from ._util import atomic_write, write_json
from .base import LOG_COLUMNS, CsvLogger, Rig, RunResult, SensorReading

__all__ = [
    "FilteredDifferentiator",
    "KalmanEstimator",
    "RigStateFeedback",
    "VoltageStep",
    "VoltagePulse",
    "ZeroVoltage",
    "state_map_for",
    "step_metrics_of",
    "prepare_out_dir",
    "run_to_dir",
    "OUT_FILES",
]

#: the files run-experiment writes in its output directory
OUT_FILES = ("log.csv", "meta.json", "log.parquet", "compare.png")


class FilteredDifferentiator:
    """``y = s ω_c/(s + ω_c) x`` discretised by backward Euler; the first call returns 0.

    Parameters
    ----------
    omega_c : float
        Filter corner (rad/s); default 200 rad/s, ten times the link's first mode.
    dt : float
        Sample period (s).
    """

    def __init__(self, omega_c: float = 200.0, dt: float = 1e-3):
        if not (omega_c > 0 and dt > 0):
            raise DesignError(f"differentiator needs omega_c > 0 and dt > 0, got {omega_c}, {dt}")
        self.omega_c = float(omega_c)
        self.dt = float(dt)
        self._prev: float | None = None
        self._y = 0.0

    def __call__(self, x: float) -> float:
        if self._prev is None:
            self._prev = x
            return 0.0
        wc, dt = self.omega_c, self.dt
        self._y = (self._y + wc * (x - self._prev)) / (1.0 + wc * dt)
        self._prev = x
        return self._y


def state_map_for(states: Sequence[str], roles: dict[str, Any] | None = None) -> list[str]:
    """Map each controller state to a rig estimate ``theta``, ``alpha``, ``theta_dot``, ``alpha_dot``.

    The rig measures θ and α and differentiates them, so a controller can only use
    states that are (by name or role) the hub angle, the tip deflection, or their
    derivatives (``<name>_dot``).

    Raises
    ------
    DesignError
        Naming a state the rig cannot estimate.
    """
    roles = dict(roles or {})
    names = {"theta": "theta", "alpha": "alpha", "theta_dot": "theta_dot", "alpha_dot": "alpha_dot"}
    hub = roles.get("hub_angle")
    tip = roles.get("tip_deflection")
    if hub:
        names[hub] = "theta"
        names[f"{hub}_dot"] = "theta_dot"
    if tip:
        names[tip] = "alpha"
        names[f"{tip}_dot"] = "alpha_dot"
    out = []
    for s in states:
        if s not in names:
            raise DesignError(
                f"controller state {s!r} cannot be estimated on the rig: the rig measures the "
                "hub angle and tip deflection and differentiates them (Section 5.5); design on "
                "a model whose states are theta, alpha, theta_dot, alpha_dot (e.g. lumped)"
            )
        out.append(names[s])
    return out


class KalmanEstimator:
    """Steady-state Kalman filter on a design model, fed the rig's two sensors.

    ``x̂⁻[k+1] = Φ x̂⁺[k] + Γ u[k]``, ``x̂⁺[k] = x̂⁻[k] + M (y[k] − C x̂⁻[k])`` with
    ``y = [θ, α]`` (the design model's hub-angle and tip-deflection outputs), ``Φ, Γ``
    the exact zero-order-hold discretisation at the loop period and ``M`` the
    steady-state gain of the discrete Riccati equation (``scipy.linalg.solve_discrete_are``).
    Unlike the differentiator it estimates every state of the design model, so a
    controller designed on any model (``beam`` included) can run on the rig.

    Parameters
    ----------
    model : LinearModel
        The design model (input: voltage).
    dt : float
        Loop period (s).
    input_noise : float, default 0.5
        Standard deviation of the unmodelled input disturbance (V): the process noise
        enters through ``B`` (friction, backlash and model error look like torque noise).
    theta_noise, alpha_noise : float
        Measurement noise standard deviations (rad): defaults are the encoder's
        quantisation (2π/4096/√12) and the strain gauge's 5 mV noise times 1/16.5 rad/V.
    """

    def __init__(
        self,
        model: Any,
        dt: float,
        *,
        input_noise: float = 0.5,
        theta_noise: float = 2 * math.pi / 4096 / math.sqrt(12),
        alpha_noise: float = 0.005 / 16.5,
    ):
        import scipy.linalg as sla

        from ..bondgraph.linear import as_dense
        from ..sim import discretize

        lin = model
        A, B = as_dense(lin.A), as_dense(lin.B)
        Cfull = as_dense(lin.C)
        try:
            rows = [lin.output_index("hub_angle_output"), lin.output_index("tip_deflection_output")]
        except Exception as exc:  # noqa: BLE001 - re-raised with the model's name
            raise DesignError(
                f"Kalman estimator: model {lin.name!r} needs hub-angle and tip-deflection "
                f"outputs ({exc})"
            ) from None
        C = Cfull[rows]
        if not (input_noise > 0 and theta_noise > 0 and alpha_noise > 0):
            raise DesignError("Kalman estimator: noise levels must be > 0")
        Phi, Gam = discretize(A, B, dt)[:2]
        n = A.shape[0]
        Qd = Gam @ Gam.T * input_noise**2 + 1e-12 * np.eye(n)
        Rm = np.diag([theta_noise**2, alpha_noise**2])
        try:
            P = sla.solve_discrete_are(Phi.T, C.T, Qd, Rm)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(
                f"Kalman estimator: no stabilising Riccati solution ({exc})"
            ) from None
        self.M = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rm)
        self.Phi, self.Gam, self.C = Phi, Gam[:, 0], C
        self.states = list(lin.states)
        self.x = np.zeros(n)  # prior estimate x̂⁻

    def correct(self, theta: float, alpha: float) -> np.ndarray:
        """Measurement update; return the posterior estimate ``x̂⁺``."""
        y = np.array([theta, alpha])
        self.post = self.x + self.M @ (y - self.C @ self.x)
        return self.post

    def predict(self, u: float) -> None:
        """Time update with the voltage applied during the coming period."""
        self.x = self.Phi @ self.post + self.Gam * u


class RigStateFeedback:
    """Closed loop on the rig: ``u = K (x_ref − x̂) + K_i z`` with estimated states.

    Parameters
    ----------
    controller : object
        A :class:`flexlink.control.StateFeedback` (or anything with ``K``, ``states``,
        ``ref_state``, ``command(x, r, z)`` and optionally ``shaper``/``Ki``).
    target : float
        Step target of the hub angle (rad), applied at t = 0.
    roles : dict, optional
        Roles of the design model (to map its states to the rig's estimates).
    omega_c : float
        Corner of the filtered differentiators (rad/s).
    dt : float
        Loop period (s).
    """

    def __init__(
        self,
        controller: Any,
        target: float,
        *,
        roles: dict[str, Any] | None = None,
        omega_c: float = 200.0,
        dt: float = 1e-3,
        estimator: KalmanEstimator | None = None,
        v_max: float = 10.0,
    ):
        self.controller = controller
        self.target = float(target)
        self.estimator = estimator
        self.v_max = float(v_max)
        if estimator is None:
            self.map = state_map_for(list(controller.states), roles)
        elif list(estimator.states) != list(controller.states):
            raise DesignError(
                "Kalman estimator and controller are on different models: states "
                f"{estimator.states} vs {list(controller.states)}"
            )
        self.dt = dt
        self._dth = FilteredDifferentiator(omega_c, dt)
        self._dal = FilteredDifferentiator(omega_c, dt)
        self._z = 0.0
        self._has_integral = getattr(controller, "Ki", None) is not None
        shaper = getattr(controller, "shaper", None)
        self._shaper = shaper

    def reference(self, t: float) -> float:
        """The (shaped) hub-angle reference at time ``t`` (rad)."""
        if self._shaper is not None and hasattr(self.controller, "reference"):
            return float(np.asarray(self.controller.reference(self.target, np.array([t])))[0])
        return self.target if t >= 0 else 0.0

    def __call__(self, t: float, theta: float, alpha: float, reading: SensorReading) -> float:
        if self.estimator is not None:
            x = self.estimator.correct(theta, alpha)
        else:
            est = {"theta": theta, "alpha": alpha, "theta_dot": self._dth(theta),
                   "alpha_dot": self._dal(alpha)}  # fmt: skip
            x = np.array([est[m] for m in self.map])
        r = self.reference(t)
        z = np.array([self._z]) if self._has_integral else None
        u = float(np.ravel(self.controller.command(x, r, z))[0])
        if self._has_integral:
            self._z += (r - theta) * self.dt
        if self.estimator is not None:  # the rig clamps what it applies; the filter knows
            self.estimator.predict(min(max(u, -self.v_max), self.v_max))
        return u


@dataclass(frozen=True)
class VoltageStep:
    """Open loop: ``V`` volts from t = 0."""

    V: float

    def __call__(self, t: float, theta: float, alpha: float, reading: SensorReading) -> float:
        return self.V


@dataclass(frozen=True)
class VoltagePulse:
    """Open loop: ``V`` volts for ``T`` seconds from t = 0, then 0 V."""

    V: float
    T: float

    def __call__(self, t: float, theta: float, alpha: float, reading: SensorReading) -> float:
        return self.V if t < self.T - 1e-12 else 0.0


@dataclass(frozen=True)
class ZeroVoltage:
    """0 V throughout (free-vibration test)."""

    def __call__(self, t: float, theta: float, alpha: float, reading: SensorReading) -> float:
        return 0.0


def _fallback_step_metrics(
    t: np.ndarray, y: np.ndarray, alpha: np.ndarray, v: np.ndarray, target: float,
    *, settling_band: float = 0.02, rise: tuple[float, float] = (0.1, 0.9),
) -> dict[str, float]:  # fmt: skip
    """stepinfo-style metrics, used only while ``flexlink.metrics`` is not installed."""
    yf = float(y[-1])
    out = {k: math.nan for k in ("rise_time", "settling_time", "overshoot_pct")}
    if abs(yf) > 0:
        s = np.sign(yf)
        lo = np.nonzero(s * y >= rise[0] * abs(yf))[0]
        hi = np.nonzero(s * y >= rise[1] * abs(yf))[0]
        if lo.size and hi.size:
            out["rise_time"] = float(t[hi[0]] - t[lo[0]])
        outside = np.nonzero(np.abs(y - yf) > settling_band * abs(yf))[0]
        out["settling_time"] = (
            float(t[outside[-1] + 1])
            if outside.size and outside[-1] + 1 < len(t)
            else (0.0 if not outside.size else math.inf)
        )  # noqa: E501
        out["overshoot_pct"] = float(max(0.0, (s * (y - yf)).max() / abs(yf) * 100))
    out["steady_state_error_pct"] = (
        float(abs(target - yf) / abs(target) * 100) if target else math.nan
    )
    i = int(np.argmax(np.abs(alpha)))
    out["max_deflection_deg"] = float(np.degrees(alpha[i]))
    out["peak_voltage"] = float(np.max(np.abs(v)))
    return out


METRIC_KEYS = (
    "rise_time",
    "settling_time",
    "overshoot_pct",
    "steady_state_error_pct",
    "max_deflection_deg",
    "peak_voltage",
)


def step_metrics_of(
    t: np.ndarray, theta: np.ndarray, alpha: np.ndarray, volts: np.ndarray, target: float
) -> dict[str, float]:
    """Step metrics of a logged run, with the keys of ``flexlink step``.

    Uses :func:`flexlink.metrics.step_metrics` (the same definitions as ``flexlink step``)
    when it is installed.
    """
    t = np.asarray(t, float)
    theta = np.asarray(theta, float)
    alpha = np.asarray(alpha, float)
    volts = np.asarray(volts, float)
    try:
        from ..metrics import step_metrics  # type: ignore[attr-defined]
    except ImportError:
        step_metrics = None
    if step_metrics is not None:
        try:
            with np.errstate(invalid="ignore", divide="ignore"):
                m = step_metrics(t, theta, target=target, alpha=alpha, u=volts)
            d = m.to_dict()
            return {k: d.get(k, math.nan) for k in METRIC_KEYS}
        except TypeError:  # a different signature: fall back rather than guess
            pass
    return _fallback_step_metrics(t, theta, alpha, volts, target)


def prepare_out_dir(out: str) -> None:
    """Create ``out`` or check that it holds only files flexlink writes there.

    Raises
    ------
    OutputDirError
        If ``out`` is a file, or holds other files (nothing is deleted).
    """
    if os.path.exists(out) and not os.path.isdir(out):
        raise OutputDirError(f"{out}: exists and is not a directory")
    if os.path.isdir(out):
        foreign = sorted(f for f in os.listdir(out) if f not in OUT_FILES and not f.startswith("."))
        if foreign:
            raise OutputDirError(
                f"{out}: directory holds files flexlink did not write ({', '.join(foreign[:5])}); "
                "choose an empty or new directory"
            )
        for f in OUT_FILES:
            if os.path.exists(os.path.join(out, f)):
                os.remove(os.path.join(out, f))
    os.makedirs(out, exist_ok=True)


def run_to_dir(
    rig: Rig,
    controller: Callable[..., float | None],
    t_end: float,
    out: str,
    *,
    meta: dict[str, Any] | None = None,
    reference: Callable[[float], float] | None = None,
    target: float | None = None,
) -> tuple[RunResult, dict[str, float]]:
    """Run ``controller`` on ``rig`` and log to ``out/log.csv``, ``meta.json``, ``log.parquet``.

    ``meta.json`` is written before the run (``"status": "running"``) and replaced at the
    end with the result; the CSV is written row by row, so a trip or crash leaves every
    sample up to that point. Returns the run result and the step metrics (target: the
    given one, else the final hub angle).
    """
    prepare_out_dir(out)
    base = {
        "flexlink_version": __version__,
        "columns": list(LOG_COLUMNS),
        "units": {
            "t": "s",
            "encoder_counts": "counts",
            "sg_volts": "V",
            "tach_volts": "V",
            "theta": "rad",
            "alpha": "rad",
            "reference": "rad",
            "command": "V",
            "applied_voltage": "V",
        },  # fmt: skip
        **rig.metadata(),
        **(meta or {}),
        "t_end": t_end,
        "status": "running",
    }
    meta_path = os.path.join(out, "meta.json")
    write_json(meta_path, base)
    logger = CsvLogger(os.path.join(out, "log.csv"))
    try:
        res = rig.run(controller, t_end, logger=logger, reference=reference)
    except BaseException as exc:
        write_json(meta_path, {**base, "status": "crashed", "error": repr(exc)})
        raise
    cols = res.columns
    tgt = target if target is not None else float(cols["theta"][-1])
    metrics = step_metrics_of(cols["t"], cols["theta"], cols["alpha"], cols["applied_voltage"], tgt)
    import pandas as pd

    df = pd.DataFrame({c: cols[c] for c in LOG_COLUMNS})
    atomic_write(os.path.join(out, "log.parquet"), lambda p: df.to_parquet(p, index=False),
                 suffix=".parquet")  # fmt: skip
    write_json(
        meta_path,
        {
            **base,
            "status": "tripped" if res.trip else "completed",
            "result": res.to_dict(),
            "metrics": metrics,
        },  # fmt: skip
    )
    return res, metrics
