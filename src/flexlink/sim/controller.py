"""The one controller interface that the simulator, batches, the rig and the study run.

Every design in flexlink (state feedback with or without observer, integral action
and feed-forward; PID; MPC; H∞; sliding mode; joint PD on an arm) becomes a
:class:`Controller`. It is MIMO from the start: it reads a vector of measurements
``y`` (named by :attr:`Controller.inputs`, plant output names such as ``"theta"``,
``"alpha"``, ``"theta_2"``, or plant state names for full-state feedback), a
vector of references ``r`` (named by :attr:`Controller.references`) and returns the
command ``u`` for the plant inputs named by :attr:`Controller.outputs`.

Two kinds exist:

- linear controllers (:class:`flexlink.sim.closed_loop.LinearController`), which also
  expose their state-space matrices, so that a loop without saturation, delay or
  sampling is simulated exactly (and batched) by closed-loop matrices;
- any other controller, which only implements :meth:`Controller.step` and is run
  sample by sample at its period :attr:`Controller.dt` against the ZOH-discretised
  (or nonlinear) plant.

Contract of :meth:`Controller.step` (discrete time, period ``dt``)::

    u_k = step(t_k, y_k, r_k)      # y_k measured at t_k, u_k applied on [t_k, t_k + dt)

:meth:`Controller.reset` is called once before a run with the initial measurement
and reference; a controller must not keep state between runs otherwise.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

__all__ = ["Controller"]


class Controller(ABC):
    """Abstract base of every runnable controller.

    Attributes
    ----------
    inputs : tuple of str
        Names of the measured signals the controller reads, in the order of ``y``.
    references : tuple of str
        Names of the reference channels, in the order of ``r`` (e.g. ``("theta",)``
        or ``("theta_1", "theta_2")``).
    outputs : tuple of str
        Names of the plant inputs the controller drives, in the order of ``u``.
    dt : float or None
        Sample period in s; ``None`` for a continuous-time (linear) controller.
    kind : str
        The design kind (``"lqr"``, ``"place"``, ``"pid"``, ``"mpc"``, ...).
    """

    inputs: tuple[str, ...] = ()
    references: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    dt: float | None = None
    kind: str = "controller"

    @abstractmethod
    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:
        """Prepare a run that starts with measurement ``y0`` and reference ``r0``."""

    @abstractmethod
    def step(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Return the command ``u`` (shape ``(len(outputs),)``) for one sample."""

    def assumptions(self) -> dict[str, Any]:
        """What the controller assumes: ``{"feedback": "full state" | "output",
        "sensors": [...], "estimator": ... }``."""
        return {"feedback": "output", "sensors": list(self.inputs), "estimator": None}

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able description (kind, gains, rate, assumptions)."""
        return {"kind": self.kind, "dt": self.dt, "assumptions": self.assumptions()}
