"""Running experiments on a rig: the rig's controller, logging to a directory.

The thesis's rig (Section 5.5) measures the hub angle θ (encoder) and the tip
deflection α (strain gauge) and differentiates both to obtain θ̇ and α̇; the four
estimated states are fed back through the LQR gain designed on the lumped model.
:func:`rig_controller` makes that loop from a design: the design's one controller
object (:meth:`flexlink.control.StateFeedback.controller`) with the estimator as its
observer, discretised at the rig's rate; the rig runs its :meth:`step` every sample.

Examples
--------
>>> import math
>>> from flexlink.rig import VirtualRig
>>> from flexlink.rig.design import design_model, thesis_lqr
>>> lin = design_model("lumped")
>>> design = thesis_lqr(lin)
>>> rig = VirtualRig(seed=0)
>>> ctl = rig_controller(design, lin, rig.dt)
>>> ctl.inputs[-2:], ctl.dt
(('theta', 'alpha'), 0.001)
>>> res = rig.run(ctl, 2.0, reference=reference_of(design, math.radians(80)))
>>> res.trip is None, round(math.degrees(res.columns["theta"][-1]))
(True, 80)
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import __version__
from ..errors import DesignError, OutputDirError
from ..sim.closed_loop import LinearController
from ._util import atomic_write, write_json
from .base import LOG_COLUMNS, CsvLogger, Rig, RunResult, SensorReading

__all__ = [
    "RIG_SENSORS",
    "rig_controller",
    "reference_of",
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


#: the rig's measured signals, the names a rig controller's inputs use
RIG_SENSORS = ("theta", "alpha")


def rig_controller(
    design: Any,
    model: Any,
    dt: float,
    *,
    estimator: str = "differentiator",
    omega_c: float = 200.0,
    v_max: float = 10.0,
) -> LinearController:
    """A state-feedback design as the discrete controller the rig runs at its rate.

    The design (gain, feed-forward, integral action) becomes its controller object with
    an estimator of the design model's states from the rig's two sensors (the encoder's
    θ and the strain gauge's α): the filtered differentiators of Section 5.5
    (:func:`flexlink.control.observers.differentiator_observer`, states θ, α and their
    rates only) or a steady-state discrete Kalman filter on the design model
    (:func:`flexlink.control.observers.discrete_kalman`, any model: LQG). Everything is
    discretised at ``dt``; the estimator knows the clamp ``±v_max`` the rig applies. The
    controller's inputs are named ``"theta"`` and ``"alpha"`` (:data:`RIG_SENSORS`).

    Parameters
    ----------
    design : StateFeedback
    model : LinearModel
        The design model.
    dt : float
        The rig's sample period (s).
    estimator : {"differentiator", "kalman"}
    omega_c : float
        Corner of the filtered differentiators (rad/s).
    v_max : float
        The rig's voltage clamp (V).

    Raises
    ------
    DesignError
        A design on another model, or states the estimator cannot estimate.
    """
    from ..control.observers import differentiator_observer, discrete_kalman

    if list(design.states) != list(model.states):
        raise DesignError(
            "estimator and controller are on different models: states "
            f"{list(model.states)} vs {list(design.states)}"
        )
    if estimator == "kalman":
        obs = discrete_kalman(model, dt)
    elif estimator == "differentiator":
        smap = state_map_for(list(design.states), model.roles)
        hub = model.roles.get("hub_angle_output", "theta")
        tip = model.roles.get("tip_deflection_output", "alpha")
        names = {"theta": hub, "alpha": tip, "theta_dot": f"{hub}_dot", "alpha_dot": f"{tip}_dot"}
        obs = differentiator_observer(
            model, dt, [names[m] for m in smap], omega_c=omega_c, outputs=[hub, tip]
        )
    else:
        raise DesignError(f"estimator must be 'differentiator' or 'kalman', got {estimator!r}")
    ctrl = design.controller(model, observer=obs).discretize(dt)
    rename = {model.roles.get("hub_angle_output", "theta"): "theta",
              model.roles.get("tip_deflection_output", "alpha"): "alpha"}  # fmt: skip
    n = model.n_states
    inputs = list(ctrl.inputs[:n]) + [rename.get(o, o) for o in ctrl.inputs[n:]]
    return ctrl.replace(inputs=inputs, u_limit=float(v_max))


def reference_of(design: Any, target: float) -> Callable[[float], float]:
    """The (shaped) hub-angle reference ``r(t)`` of a design for a step of ``target`` rad."""

    def r(t: float) -> float:
        return float(np.asarray(design.reference(target, np.array([t])))[0])

    return r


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


def step_metrics_of(
    t: np.ndarray, theta: np.ndarray, alpha: np.ndarray, volts: np.ndarray, target: float
) -> dict[str, float]:
    """Step metrics of a logged run, with the keys of ``flexlink step``
    (:data:`flexlink.metrics.SUMMARY_KEYS`, the definitions of :func:`flexlink.metrics.step_metrics`)."""
    from ..metrics import SUMMARY_KEYS, step_metrics

    with np.errstate(invalid="ignore", divide="ignore"):
        m = step_metrics(np.asarray(t, float), np.asarray(theta, float), target=target,
                         alpha=np.asarray(alpha, float), u=np.asarray(volts, float))  # fmt: skip
    d = m.to_dict()
    return {k: d[k] for k in SUMMARY_KEYS}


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
