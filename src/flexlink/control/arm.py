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

__all__ = [
    "ArmLQR",
    "ArmJointPD",
    "ArmClosedLoop",
    "arm_closed_loop",
    "parse_joint_targets",
    "arm_step",
    "arm_design",
]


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
    """A closed-loop run: time, outputs by name, inputs, per-joint step metrics; ``x`` the
    nonlinear arm's states on the same grid (``system.state_names()``), for drawing it."""

    t: np.ndarray
    outputs: dict[str, np.ndarray]
    u: np.ndarray
    metrics: dict[str, StepMetrics]
    message: str | None
    x: np.ndarray | None = None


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
    return ArmClosedLoop(res.t, outs, res.u, metrics, res.message, x=res.x)


_UNITS = {"torque": "N m", "current": "A", "voltage": "V"}


def parse_joint_targets(items: Any) -> dict[str, float]:
    """``["theta_1=30deg", "theta_2=-0.35rad"]`` -> ``{"theta_1": 0.5236, ...}`` (rad).

    The unit is required (``deg`` or ``rad``): the CLI's joint targets are not guessed.

    Examples
    --------
    >>> {k: round(v, 6) for k, v in parse_joint_targets(["theta_1=30deg", "theta_2=-0.1rad"]).items()}
    {'theta_1': 0.523599, 'theta_2': -0.1}
    """
    out: dict[str, float] = {}
    for item in items or []:
        name, eq, val = str(item).partition("=")
        name, val = name.strip(), val.strip().lower()
        if not eq or not name:
            raise DesignError(f"--target {item!r}: expected NAME=VALUE, e.g. theta_1=30deg")
        for unit, scale in (("deg", np.pi / 180.0), ("rad", 1.0)):
            if val.endswith(unit):
                try:
                    v = float(val[: -len(unit)]) * scale
                except ValueError as exc:
                    raise DesignError(f"--target {item!r}: {val!r} is not an angle") from exc
                break
        else:
            raise DesignError(
                f"--target {item!r}: give the unit, e.g. {name}=30deg or {name}=0.52rad"
            )
        if not np.isfinite(v):
            raise DesignError(f"--target {item!r}: not finite")
        if name in out:
            raise DesignError(f"--target {name} given twice")
        out[name] = v
    return out


def _controller(
    sets: Mapping[str, Any],
    targets: Mapping[str, float],
    kind: str,
    *,
    dt: float,
    R: float | None = None,  # noqa: N803
    Kp: float | None = None,  # noqa: N803
    Kd: float | None = None,  # noqa: N803
) -> ArmLQR | ArmJointPD:
    if kind == "lqr":
        if Kp is not None or Kd is not None:
            raise DesignError("--kp/--kd go with --pid (the joint PD), not --lqr")
        n_in = len(_target_model(sets, targets)[0].system.inputs)
        Rm = None if R is None else float(R) * np.eye(n_in)
        return ArmLQR(sets, targets, R=Rm, dt=dt)
    if kind == "pd":
        if R is not None:
            raise DesignError("--R goes with --lqr")
        return ArmJointPD(sets, targets, Kp=Kp, Kd=Kd, dt=dt)
    raise DesignError(f"arm: controller {kind!r} is not available (use --lqr or --pid)")


def arm_design(
    sets: Mapping[str, Any],
    targets: Mapping[str, float],
    kind: str = "lqr",
    *,
    dt: float = 1e-3,
    R: float | None = None,  # noqa: N803
    Kp: float | None = None,  # noqa: N803
    Kd: float | None = None,  # noqa: N803
) -> dict[str, Any]:
    """The ``flexlink design arm --json`` object: gains, states, closed-loop poles.

    For the LQR: the discrete closed-loop poles of the arm linearised at the target
    pose (``closed_loop_poles_z``) and their continuous equivalents ``log(z)/dt``
    (``closed_loop_eigenvalues``, ``[re, im]`` pairs); ``stable`` is ``max |z| < 1``.
    """
    c = _controller(sets, targets, kind, dt=dt, R=R, Kp=Kp, Kd=Kd)
    d: dict[str, Any] = {
        "kind": c.kind,
        "model": "arm",
        "targets_deg": {k: float(np.rad2deg(v)) for k, v in sorted(targets.items())},
        "inputs": list(c.outputs),
        "dt": dt,
        "controller": c.to_dict(),
    }
    if isinstance(c, ArmLQR):
        z = np.asarray(c.closed_loop_poles, complex)
        s = np.log(z) / dt
        order = np.argsort(np.abs(s))
        d["K"] = c.K.tolist()
        d["states"] = list(c.inputs)
        d["closed_loop_poles_z"] = [[float(p.real), float(p.imag)] for p in z[order]]
        d["closed_loop_eigenvalues"] = [[float(p.real), float(p.imag)] for p in s[order]]
        d["stable"] = bool(np.max(np.abs(z)) < 1.0)
    else:
        d["Kp"] = c.Kp.tolist()
        d["Kd"] = c.Kd.tolist()
        d["omega_c"] = float(c.omega_c)
        d["joints"] = [f"theta_{int(nm.rpartition('_')[2])}" for nm in c.outputs]
    return d


def arm_step(
    sets: Mapping[str, Any],
    targets: Mapping[str, float],
    kind: str = "lqr",
    *,
    t_end: float = 5.0,
    dt: float = 1e-3,
    specs: Any = None,
    R: float | None = None,  # noqa: N803
    Kp: float | None = None,  # noqa: N803
    Kd: float | None = None,  # noqa: N803
) -> tuple[dict[str, Any], ArmClosedLoop]:
    """The ``flexlink step arm --json`` object and the run behind it.

    The closed loop runs on the nonlinear arm (:func:`arm_closed_loop`). Table 5.1
    (``specs``, :class:`flexlink.control.specs.Specs`) is applied per joint and per link:
    ``outputs[theta_k]`` holds joint k's step metrics (``max_deflection_deg`` of link k's
    ``alpha_k``, ``peak_voltage`` the peak of joint k's input in its unit) and their spec
    table (``peak_voltage`` checked only for a voltage drive: Table 5.1's limit is in V);
    ``links[alpha_k]`` the largest ``|alpha_k|`` of every link against
    ``max_deflection_deg``; ``inputs[u_k]`` the peak ``|u_k|`` with its unit and limit
    (``null`` when the set gives none).
    """
    from .specs import Specs

    if not targets:
        raise DesignError("give the joint targets: --target theta_1=30deg [--target theta_2=...]")
    specs = specs if specs is not None else Specs()
    c = _controller(sets, targets, kind, dt=dt, R=R, Kp=Kp, Kd=Kd)
    run = arm_closed_loop(c, t_end=t_end, dt=dt)
    s = c.model.system
    outputs: dict[str, Any] = {}
    passed = run.message is None
    for name in sorted(run.metrics):
        k = int(name.rpartition("_")[2])
        jk = s.cfg.joints[k - 1]
        md = run.metrics[name].to_dict()
        sp = specs if jk.drive == "voltage" else specs.with_overrides(peak_voltage=None)
        table = sp.check(md).to_dict()
        passed = passed and table["passed"]
        unit = _UNITS[jk.drive]
        outputs[name] = {**md, "input_unit": unit, "target_deg": float(np.rad2deg(targets[name])),
                         "specs": table}  # fmt: skip
    links: dict[str, Any] = {}
    lim_a = specs.max_deflection_deg
    for k in range(1, s.n + 1):
        a = run.outputs[f"alpha_{k}"]
        peak = float(np.rad2deg(a[np.argmax(np.abs(a))])) if a.size else float("nan")
        ok = None if lim_a is None else bool(abs(peak) <= lim_a)
        passed = passed and ok is not False
        links[f"alpha_{k}"] = {"max_deflection_deg": peak, "limit_deg": lim_a, "passed": ok}
    inputs: dict[str, Any] = {}
    for j, (nm, k) in enumerate(zip(s.inputs, s.input_joint, strict=True)):
        drive = s.cfg.joints[k].drive
        lim = specs.peak_voltage if drive == "voltage" else None
        peak = float(np.max(np.abs(run.u[:, j]))) if run.u.size else float("nan")
        ok = None if lim is None else bool(peak <= lim)
        passed = passed and ok is not False
        inputs[nm] = {"peak": peak, "unit": _UNITS[drive], "limit": lim, "passed": ok}
    out: dict[str, Any] = {
        "kind": c.kind,
        "model": "arm",
        "simulation": "nonlinear",
        "t_end": float(run.t[-1]) if run.t.size else 0.0,
        "dt": dt,
        "targets_deg": {k: float(np.rad2deg(v)) for k, v in sorted(targets.items())},
        "outputs": outputs,
        "links": links,
        "inputs": inputs,
        "passed": bool(passed),
        "message": run.message,
        "controller": c.to_dict(),
    }
    if isinstance(c, ArmLQR):
        out["K"] = c.K.tolist()
        out["states"] = list(c.inputs)
    return out, run
