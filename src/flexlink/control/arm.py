"""Joint-angle control of the nonlinear ``arm``: MIMO LQR and decentralised joint PD.

Both controllers track joint angles given by name (``{"theta_1": 30deg, ...}``, SI
inside) and run sampled, with the command held over each step, on the *nonlinear* arm
(:func:`flexlink.models.arm_sim.integrate`), from the pose of the parameter set.

- :class:`ArmLQR`: full-state LQR designed on the arm linearised at the *target* pose and
  discretised (exact ZOH) at the sample period (``python-control``'s ``dlqr``, weights
  ``Q dt``, ``R dt``): a continuous design sampled at 1 kHz destabilises the FE's stiff
  modes. ``u = u* - K (x - x*)`` with the target equilibrium ``(x*, u*)`` (gravity's
  holding inputs ``u*`` included).
- :class:`ArmJointPD`: one PD per driven joint on its own angle and rate (the
  decentralised baseline): joint torque ``Kp (theta* - theta) - Kd theta'`` converted to
  the joint's input unit.

Examples
--------
>>> import numpy as np
>>> c = ArmLQR({"N": 2}, {"theta_1": np.deg2rad(30), "theta_2": np.deg2rad(-20)})
>>> c.outputs, c.K.shape
(('tau_1', 'tau_2'), (2, 20))
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import DesignError
from ..metrics import StepMetrics, step_metrics
from ..sim.controller import Controller

__all__ = ["ArmLQR", "ArmJointPD", "ArmClosedLoop", "arm_closed_loop"]


def _target_model(sets: Mapping[str, Any], targets: Mapping[str, float]):
    from ..models.registry import load_model

    base = load_model("arm", dict(sets))
    cfg = base.cfg
    over = dict(sets)
    for name, value in targets.items():
        head, _, k = name.rpartition("_")
        if head != "theta" or not k.isdigit() or not 1 <= int(k) <= cfg.n_links:
            raise DesignError(
                f"--target {name}: not a joint angle of the arm (theta_1 ... theta_{cfg.n_links})"
            )
        jk = cfg.joints[int(k) - 1]
        if jk.joint != "driven":
            raise DesignError(f"--target {name}: joint {k} is {jk.joint}, not driven")
        over[f"q_{k}"] = float(value)
    return base, load_model("arm", over)


class ArmLQR(Controller):
    """Full-state LQR about the target pose (see module docstring).

    Parameters
    ----------
    sets : mapping
        The arm's ``--set`` values.
    targets : mapping
        ``theta_k`` (rad) of driven joints; the others keep their pose.
    Q, R : array_like, optional
        Weights on the state deviation and the inputs. Default (Bryson-like):
        ``Q = C^T diag(q) C`` on the outputs ``theta_k`` (1/(1 deg)^2) and ``alpha_k``
        (1/(1 deg)^2), plus ``1e-4`` on every state; ``R = I`` per input unit.
    dt : float, default 1e-3
        Sample period (s).
    """

    kind = "lqr"

    def __init__(
        self,
        sets: Mapping[str, Any],
        targets: Mapping[str, float],
        *,
        Q: Any = None,  # noqa: N803
        R: Any = None,  # noqa: N803
        dt: float = 1e-3,
    ):
        import control

        base, model = _target_model(sets, targets)
        lin = model.linearize()
        A, B, C = (np.asarray(getattr(lin, k), float) for k in "ABC")
        if B.shape[1] == 0:
            raise DesignError("the arm has no driven joint: nothing to control")
        n_free = sum(1 for j in model.cfg.joints if j.joint == "free")
        if n_free:
            raise DesignError(
                "LQR needs every moving joint driven: a free joint is an uncontrollable "
                "rigid mode (set joint_k = driven or locked)"
            )
        if Q is None:
            w = np.zeros(C.shape[0])
            for i, nm in enumerate(lin.outputs):
                if nm.startswith(("theta_", "alpha_")):
                    w[i] = 1.0 / np.deg2rad(1.0) ** 2
            Q = C.T @ (w[:, None] * C) + 1e-4 * np.eye(A.shape[0])
        if R is None:
            R = np.eye(B.shape[1])
        from ..sim.linear import discretize

        Phi, G = discretize(A, B, dt)[:2]
        try:
            K, _, E = control.dlqr(Phi, G, Q * dt, R * dt)
        except Exception as exc:  # python-control raises several types
            raise DesignError(f"LQR design failed on the linearised arm: {exc}") from exc
        op = lin.meta["operating_point"]
        self.K = np.asarray(K, float)
        self.closed_loop_poles = np.asarray(E)
        self.x_star = np.asarray(op["x0"], float)
        self.u_star = np.asarray(op["u0"], float)
        self.inputs = tuple(lin.states)
        self.outputs = tuple(lin.inputs)
        self.references = tuple(sorted(targets))
        self.dt = dt
        self.model = base
        self.targets = dict(targets)

    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:  # noqa: D102
        return None

    def step(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:  # noqa: D102
        return self.u_star - self.K @ (np.asarray(y, float) - self.x_star)

    def assumptions(self) -> dict[str, Any]:  # noqa: D102
        return {"feedback": "full state", "sensors": list(self.inputs), "estimator": None}

    def to_dict(self) -> dict[str, Any]:  # noqa: D102
        return {**super().to_dict(), "K": self.K.tolist(), "targets": self.targets}


class ArmJointPD(Controller):
    """Decentralised PD per driven joint (the baseline).

    Gains default to a rigid joint loop of bandwidth ``omega_c`` and damping 0.7 on the
    joint's own inertia ``M_kk`` at the target pose: ``Kp = M_kk omega_c^2``,
    ``Kd = 1.4 M_kk omega_c``; ``omega_c`` defaults to 0.3 times the lowest natural
    frequency of the arm with its joints locked.
    """

    kind = "pd"

    def __init__(
        self,
        sets: Mapping[str, Any],
        targets: Mapping[str, float],
        *,
        omega_c: float | None = None,
        Kp: Any = None,  # noqa: N803
        Kd: Any = None,  # noqa: N803
        dt: float = 1e-3,
    ):
        from ..models.registry import load_model

        base, model = _target_model(sets, targets)
        s = model.system
        if omega_c is None:
            locked = dict(sets, joint="locked")
            ev = np.linalg.eigvals(np.asarray(load_model("arm", locked).linearize().A))
            ev = ev[ev.imag > 1e-9]
            omega_c = 0.3 * float(np.min(np.abs(ev)))
        x0, u0 = s.static_equilibrium()
        M = s.mass_matrix(x0)
        names = s.state_names()
        self.joint_cols = []
        gains = []
        for k in s.input_joint:
            col = names.index(f"theta_{k + 1}")
            self.joint_cols.append(col)
            jk = s.cfg.joints[k]
            gains.append(
                {"torque": 1.0, "current": jk.torque_gain, "voltage": jk.torque_gain / jk.Rm}[
                    jk.drive
                ]
            )
        Mkk = np.array([M[c, c] for c in self.joint_cols])
        self.Kp = np.asarray(Kp, float) if Kp is not None else Mkk * omega_c**2
        self.Kd = np.asarray(Kd, float) if Kd is not None else 1.4 * Mkk * omega_c
        self.gain = np.array(gains)
        self.nq = s.nq
        self.theta_star = np.array([x0[c] for c in self.joint_cols])
        self.u_star = u0
        self.inputs = tuple(names)
        self.outputs = tuple(s.inputs)
        self.references = tuple(sorted(targets))
        self.dt = dt
        self.model = base
        self.omega_c = omega_c
        self.targets = dict(targets)

    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:  # noqa: D102
        return None

    def step(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:  # noqa: D102
        y = np.asarray(y, float)
        th = y[self.joint_cols]
        thd = y[[self.nq + c for c in self.joint_cols]]
        tau = self.Kp * (self.theta_star - th) - self.Kd * thd
        return self.u_star + tau / self.gain

    def to_dict(self) -> dict[str, Any]:  # noqa: D102
        return {**super().to_dict(), "Kp": self.Kp.tolist(), "Kd": self.Kd.tolist()}


@dataclass
class ArmClosedLoop:
    """A closed-loop run: time, outputs by name, inputs, per-joint step metrics."""

    t: np.ndarray
    outputs: dict[str, np.ndarray]
    u: np.ndarray
    metrics: dict[str, StepMetrics]
    message: str | None


def arm_closed_loop(controller: ArmLQR | ArmJointPD, *, t_end: float, dt: float) -> ArmClosedLoop:
    """Run ``controller`` on the nonlinear arm from the set's pose to its targets.

    The simulation step equals the controller's sample period ``dt``. Step metrics per
    tracked joint (``theta_k`` against its target, with link k's ``alpha_k`` and the
    joint's input).
    """
    from ..models.arm_sim import integrate

    s = controller.model.system
    t = np.arange(int(round(t_end / dt)) + 1) * dt
    res = integrate(
        s, t, np.zeros((t.size, len(s.inputs))), s.initial_state(), controller=controller
    )
    Y = np.array([s.outputs(x) for x in res.x])
    names = s.output_names()
    outs = {nm: Y[:, i] for i, nm in enumerate(names)}
    metrics = {}
    for name, target in controller.targets.items():
        k = int(name.rpartition("_")[2])
        j = s.inputs.index(next(nm for nm in s.inputs if nm.endswith(f"_{k}")))
        metrics[name] = step_metrics(
            res.t, outs[name], target=float(target), alpha=outs[f"alpha_{k}"], u=res.u[:, j]
        )
    return ArmClosedLoop(res.t, outs, res.u, metrics, res.message)
