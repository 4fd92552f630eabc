"""The emulated serial-arm rig: the nonlinear ``arm`` with the VirtualRig's non-idealities
on every joint (the 2-DOF Serial Flexible Link when ``params=2dsfl``).

:class:`VirtualArmRig` implements :class:`~flexlink.rig.base.MultiJointRig` (the loop and
its per-joint safety live there) on the nonlinear arm of :mod:`flexlink.models.arm`
integrated by :func:`flexlink.models.arm_sim.integrate` one sample at a time. Per joint k:

- an encoder of ``counts_per_rev_k`` counts per revolution of the joint (``floor``), by
  default ``4096 Kg_k``: the 2DSFL's 4096-count encoders sit on the motor shafts, so the
  lab's joint resolution is ``KE_D_k = 2 pi / (4096 Kg_k)`` (the file's ``KE_D1`` =
  1.534e-5, ``KE_D2`` = 3.068e-5 rad);
- a strain gauge at link k's root reading ``alpha_k / sg_gain_k + sg_offset_k + noise``
  volts (Gaussian, ``sg_noise_k`` V rms, one seed for every draw), saturating at
  ``±sg_range_k``;
- the amplifier: the command (A for the current-commanded 2DSFL) delayed by
  ``delay_samples`` periods and clamped at ``±u_max_k`` (the safety clamp of the loop,
  :class:`~flexlink.rig.base.JointLimits`);
- Coulomb friction ``tau_coulomb_k`` (N m at the joint) on top of the arm's viscous
  ``b_k``, evaluated at the start of each sample and held over it, regularised as
  ``tau_c tanh(theta'_k / v_k)`` with ``v_k = 4 tau_c dt / M_kk`` (``M_kk`` the joint's
  inertia at the pose: below that the explicit friction would chatter).

The controller sees what a rig sees: ``theta_k`` and ``alpha_k`` through the calibration,
their rates from the filtered differentiators of Section 5.5, and the arm's full state
reconstructed from them with link k's static tip-load shape scaled to ``alpha_k``
(``estimator="differentiator"``; :func:`state_from_measurements`). An emulator can also
hand the controller its true state (``estimator="state"``): with that, no noise, no delay,
no friction, no clamp and a fine encoder the run is the nonlinear closed loop of
:func:`flexlink.control.arm.arm_closed_loop` (tested).

Examples
--------
>>> import numpy as np
>>> rig = VirtualArmRig({"params": "2dsfl", "N": 2}, seed=1)
>>> rig.rate_hz, rig.columns[3:5]
(500.0, ('theta_1', 'alpha_1'))
>>> res = rig.run(lambda t, th, al, r: np.zeros(2), t_end=0.02)
>>> res.trip is None, res.n_samples
(True, 11)
"""

from __future__ import annotations

import collections
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import __version__
from ..errors import DesignError, ParameterError, RigError
from .base import CsvLogger, JointLimits, JointReading, MultiJointRig, RunResult

__all__ = [
    "ArmRigParameters",
    "VirtualArmRig",
    "ArmRigDriver",
    "ARM_RIG_FIELDS",
    "split_rig_overrides",
    "state_from_measurements",
    "run_arm_to_dir",
    "ARM_RATE_HZ",
    "ARM_LIMIT_FIELDS",
    "DEFAULT_U_MAX",
    "joint_limits",
]

#: the 2DSFL's sample rate (data README: dt = 0.002 s)
ARM_RATE_HZ = 500.0

#: the default command clamp per drive (A, N m, V); the current's is the 2dsfl profile's imax
DEFAULT_U_MAX = {"current": 1.0, "torque": 10.0, "voltage": 10.0}

#: per-joint rig parameters (``NAME`` sets every joint, ``NAME_k`` joint k) and their meaning
ARM_RIG_FIELDS: dict[str, str] = {
    "counts_per_rev": "encoder counts per joint revolution (default 4096 Kg_k)",
    "encoder_sign": "encoder direction, 1 or -1",
    "sg_gain": "strain-gauge calibration (rad/V, default 1/16.5)",
    "sg_offset": "strain-gauge offset (V, default 0.05)",
    "sg_noise": "strain-gauge noise (V rms, default 0.005)",
    "sg_range": "strain-gauge saturation (±V, default 10)",
    "tau_coulomb": "Coulomb friction at the joint (N m; default 0.1 joint 1, 0.02 others)",
}
#: per-joint safety limits (``NAME`` every joint, ``NAME_k`` joint k): JointLimits fields
ARM_LIMIT_FIELDS: dict[str, str] = {
    "u_max": "amplifier/command clamp (joint's input unit: A for current drive)",
    "tip_trip_deg": "trip on link k's |tip deflection| beyond this (deg)",
    "hub_limit_deg": "trip on joint k's |angle| beyond this (deg)",
}
#: rig parameters that are one number for the whole rig
ARM_RIG_GLOBALS: dict[str, str] = {
    "delay_samples": "actuator delay (control periods, default 1)",
    "rate_hz": "loop rate (Hz, default 500 as the 2DSFL)",
}


@dataclass(frozen=True)
class ArmRigParameters:
    """The sensor and actuator values of every joint (tuples, joint 1 first)."""

    counts_per_rev: tuple[float, ...]
    encoder_sign: tuple[float, ...]
    sg_gain: tuple[float, ...]
    sg_offset: tuple[float, ...]
    sg_noise: tuple[float, ...]
    sg_range: tuple[float, ...]
    tau_coulomb: tuple[float, ...]
    delay_samples: int = 1
    rate_hz: float = ARM_RATE_HZ

    @classmethod
    def defaults(cls, cfg: Any) -> dict[str, list[float]]:
        """Per-joint default values for the resolved arm ``cfg``."""
        n = cfg.n_links
        return {
            "counts_per_rev": [4096.0 * cfg.joints[k].Kg for k in range(n)],
            "encoder_sign": [1.0] * n,
            "sg_gain": [1.0 / 16.5] * n,
            "sg_offset": [0.05] * n,
            "sg_noise": [0.005] * n,
            "sg_range": [10.0] * n,
            "tau_coulomb": [0.1 if k == 0 else 0.02 for k in range(n)],
        }

    @classmethod
    def from_overrides(
        cls, cfg: Any, overrides: Mapping[str, Any] | None = None
    ) -> ArmRigParameters:
        """Build from ``--set`` values (``NAME`` for every joint, ``NAME_k`` for joint k).

        Raises
        ------
        ParameterError
            Naming a joint that does not exist or a bad value.
        """
        n = cfg.n_links
        vals = cls.defaults(cfg)
        glob: dict[str, Any] = {"delay_samples": 1, "rate_hz": ARM_RATE_HZ}
        # names without a joint suffix first, so NAME_k overrides NAME
        items = (overrides or {}).items()
        for name, raw in sorted(items, key=lambda kv: _joint_of(kv[0])[1] is not None):
            head, k = _joint_of(name)
            try:
                v = float(raw)
            except (TypeError, ValueError) as exc:
                raise ParameterError(f"rig parameter {name}={raw!r} is not a number") from exc
            if not math.isfinite(v):
                raise ParameterError(f"rig parameter {name}={raw!r} is not finite")
            if head in ARM_RIG_GLOBALS and k is None:
                glob[head] = v
                continue
            if head in ARM_LIMIT_FIELDS:
                continue  # joint_limits
            if head not in ARM_RIG_FIELDS:
                raise ParameterError(f"unknown rig parameter {name!r}")
            if k is not None and not 1 <= k <= n:
                raise ParameterError(
                    f"rig parameter {name!r}: joint {k} does not exist (n_links = {n})"
                )
            for j in range(n) if k is None else [k - 1]:
                vals[head][j] = v
        p = cls(**{f: tuple(v) for f, v in vals.items()},
                delay_samples=int(glob["delay_samples"]), rate_hz=float(glob["rate_hz"]))  # fmt: skip
        p.validate()
        return p

    def validate(self) -> None:
        """Raise :class:`ParameterError` naming the first non-physical value."""
        for name in ("counts_per_rev", "sg_gain", "sg_range"):
            for k, v in enumerate(getattr(self, name), 1):
                if not v > 0:
                    raise ParameterError(f"rig parameter {name}_{k}={v} must be > 0")
        for name in ("sg_noise", "tau_coulomb"):
            for k, v in enumerate(getattr(self, name), 1):
                if v < 0:
                    raise ParameterError(f"rig parameter {name}_{k}={v} must be >= 0")
        for k, v in enumerate(self.encoder_sign, 1):
            if v not in (1.0, -1.0):
                raise ParameterError(f"rig parameter encoder_sign_{k}={v} must be 1 or -1")
        if self.delay_samples < 0:
            raise ParameterError(f"rig parameter delay_samples={self.delay_samples} must be >= 0")
        if not self.rate_hz > 0:
            raise ParameterError(f"rig parameter rate_hz={self.rate_hz} must be > 0")

    def to_dict(self) -> dict[str, Any]:
        return {f: (list(v) if isinstance(v, tuple) else v) for f, v in self.__dict__.items()}


def _joint_of(name: str) -> tuple[str, int | None]:
    head, sep, k = name.rpartition("_")
    if sep and k.isdigit():
        return head, int(k)
    return name, None


def split_rig_overrides(overrides: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """``--set`` values split into the arm's parameters and the rig's (:data:`ARM_RIG_FIELDS`).

    Examples
    --------
    >>> split_rig_overrides({"params": "2dsfl", "sg_noise_2": "0", "delay_samples": 0})
    ({'params': '2dsfl'}, {'sg_noise_2': '0', 'delay_samples': 0})
    """
    arm, rig = {}, {}
    for name, v in overrides.items():
        head = _joint_of(name)[0]
        if head in ARM_RIG_FIELDS or head in ARM_LIMIT_FIELDS or name in ARM_RIG_GLOBALS:
            rig[name] = v
        else:
            arm[name] = v
    return arm, rig


def joint_limits(
    n: int,
    overrides: Mapping[str, Any] | None = None,
    *,
    u_max: float = 1.0,
    tip_trip_deg: float = 30.0,
    hub_limit_deg: float = 180.0,
) -> list[JointLimits]:
    """Per-joint :class:`JointLimits` from defaults and ``--set`` values
    (:data:`ARM_LIMIT_FIELDS`; ``NAME_k`` overrides ``NAME``); other names are ignored.

    Raises
    ------
    ParameterError
        Naming a joint that does not exist or a value that is not a positive number.

    Examples
    --------
    >>> [lim.tip_trip_deg for lim in joint_limits(2, {"tip_trip_deg_2": "5"})]
    [30.0, 5.0]
    """
    vals = {"u_max": [u_max] * n, "tip_trip_deg": [tip_trip_deg] * n,
            "hub_limit_deg": [hub_limit_deg] * n}  # fmt: skip
    items = (overrides or {}).items()
    for name, raw in sorted(items, key=lambda kv: _joint_of(kv[0])[1] is not None):
        head, k = _joint_of(name)
        if head not in ARM_LIMIT_FIELDS:
            continue
        if k is not None and not 1 <= k <= n:
            raise ParameterError(
                f"rig parameter {name!r}: joint {k} does not exist (n_links = {n})"
            )
        try:
            v = float(raw)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"rig parameter {name}={raw!r} is not a number") from exc
        if not v > 0:
            raise ParameterError(f"rig parameter {name}={raw!r} must be > 0")
        for j in range(n) if k is None else [k - 1]:
            vals[head][j] = v
    return [
        JointLimits(u_max=vals["u_max"][j], tip_trip_deg=vals["tip_trip_deg"][j],
                    hub_min_deg=-vals["hub_limit_deg"][j], hub_max_deg=vals["hub_limit_deg"][j])
        for j in range(n)
    ]  # fmt: skip


def _static_shape(body: Any) -> np.ndarray:
    """Link coordinates of the static tip-load shape with unit tip deflection."""
    g = np.linalg.solve(np.asarray(body.Ke, float), np.asarray(body.cw, float))
    return g / float(np.asarray(body.cw) @ g)


def state_from_measurements(system: Any) -> np.ndarray:
    """``P`` with ``x = P [theta; alpha; theta'; alpha']`` (n_links each) for the arm ``system``.

    Joint angles and rates go to their states (locked joints have none); link k's
    elastic coordinates are its static tip-load shape (clamped root, unit tip deflection)
    times ``alpha_k L_k`` (and the rates the same with ``alpha'_k``). Armature currents
    are not reconstructed (0).

    Examples
    --------
    >>> from flexlink.models.registry import load_model
    >>> s = load_model("arm", {"params": "2dsfl", "N": 2}).system
    >>> P = state_from_measurements(s)
    >>> x = P @ np.r_[0.1, -0.2, 0.01, 0.02, 0, 0, 0, 0]
    >>> np.round(s.outputs(x)[[0, 1, 4, 5]], 12)  # theta_1, theta_2, alpha_1, alpha_2
    array([ 0.1 , -0.2 ,  0.01,  0.02])
    """
    n = system.n
    free = list(system.free)
    nq = system.nq
    P = np.zeros((system.nx, 4 * n))
    for k, b in enumerate(system.bodies):
        it = system.i_theta[k]
        if it in free:
            P[free.index(it), k] = 1.0
            P[nq + free.index(it), 2 * n + k] = 1.0
        shape = _static_shape(b) * b.L
        for i, zi in enumerate(system.e_idx[k]):
            P[free.index(zi), n + k] = shape[i]
            P[nq + free.index(zi), 3 * n + k] = shape[i]
    return P


def _input_gain(jk: Any) -> float:
    """Joint torque per unit of the joint's input."""
    return {"torque": 1.0, "current": jk.torque_gain, "voltage": jk.torque_gain / jk.Rm}[jk.drive]


class VirtualArmRig(MultiJointRig):
    """The emulated serial arm (module docstring).

    Parameters
    ----------
    sets : mapping
        The arm's parameters (``--set`` values of ``flexlink ... arm``), e.g.
        ``{"params": "2dsfl"}``.
    params : ArmRigParameters, optional
        Sensor and actuator values (default :meth:`ArmRigParameters.defaults`).
    seed : int
        Seed of every random draw (strain-gauge noise).
    paced : bool
        Wait for real time between samples.
    limits : sequence of JointLimits, optional
        Per joint; default ``u_max`` :data:`DEFAULT_U_MAX` (1 A for a current drive: the
        ``2dsfl`` import profile's ``imax``, itself an assumption above the log's largest
        command, 0.77 A), tip trip 30°,
        hub range ±180°.
    watchdog_samples : int
    x0 : mapping, optional
        Initial joint angles or rates (``theta_k``, ``dtheta_k``), as ``simulate --x0``.
    """

    name = "virtual-arm"

    def __init__(
        self,
        sets: Mapping[str, Any] | None = None,
        params: ArmRigParameters | None = None,
        *,
        seed: int = 0,
        paced: bool = False,
        limits: Any = None,
        watchdog_samples: int = 5,
        x0: Mapping[str, float] | None = None,
    ):
        from ..models.registry import load_model

        self.sets = dict(sets or {})
        self.model = load_model("arm", self.sets)
        s = self.model.system
        self.system = s
        cfg = s.cfg
        self.params = params or ArmRigParameters.from_overrides(cfg)
        n = cfg.n_links
        if len(self.params.counts_per_rev) != n:
            raise RigError(f"rig parameters for {len(self.params.counts_per_rev)} joints, "
                           f"the arm has {n}")  # fmt: skip
        drives = {j.drive for j in cfg.joints if j.joint == "driven"}
        input_name = {"current": "current", "torque": "torque", "voltage": "voltage"}[
            drives.pop() if len(drives) == 1 else "current"
        ]
        if limits is None:
            umax = DEFAULT_U_MAX[input_name]
            limits = [JointLimits(u_max=umax) for _ in range(n)]
        p = self.params
        super().__init__(n, rate_hz=p.rate_hz, limits=limits, watchdog_samples=watchdog_samples,
                         counts_per_rev=p.counts_per_rev, encoder_sign=p.encoder_sign,
                         sg_gain=p.sg_gain, sg_offset=p.sg_offset, input_name=input_name)  # fmt: skip
        self.seed = int(seed)
        self._paced = bool(paced)
        self.x0_spec = dict(x0 or {})
        self._x_init = s.initial_state(self.x0_spec)
        # joint k's input index (None: not driven), torque gain, friction regularisation
        self._in_idx = [s.input_joint.index(k) if k in s.input_joint else None for k in range(n)]
        self._gain = np.array([_input_gain(j) if j.joint == "driven" else 1.0 for j in cfg.joints])
        M = s.mass_matrix(self._x_init)
        free = list(s.free)
        self._theta_col = [free.index(s.i_theta[k]) if s.i_theta[k] in free else None
                           for k in range(n)]  # fmt: skip
        self._v_eps = np.array([
            4.0 * p.tau_coulomb[k] * self.dt / M[c, c] if c is not None and p.tau_coulomb[k] else 1.0
            for k, c in enumerate(self._theta_col)
        ])  # fmt: skip
        self.open()

    @property
    def paced(self) -> bool:
        return self._paced

    def open(self) -> None:
        """Reset the arm to its initial state, the RNG to the seed, the actuator to 0."""
        self.x = self._x_init.copy()
        self.t = 0.0
        self._rng = np.random.default_rng(self.seed)
        self._cmd = np.zeros(self.n_joints)
        self._queue = collections.deque([np.zeros(self.n_joints)] * self.params.delay_samples)
        self.message: str | None = None

    def close(self) -> None:
        self._cmd = np.zeros(self.n_joints)

    def outputs(self) -> dict[str, float]:
        """The arm's true outputs now (``theta_k``, ``alpha_k``, ``x_tip``, ...)."""
        s = self.system
        return dict(zip(s.output_names(), map(float, s.outputs(self.x)), strict=True))

    def true_state(self) -> np.ndarray:
        """The arm's true state (for ``estimator="state"``, tests and documentation)."""
        return self.x.copy()

    def read(self) -> JointReading:
        s = self.system
        p = self.params
        y = s.outputs(self.x)
        n = self.n_joints
        th, al = y[:n], y[2 * n : 3 * n]
        counts = [math.floor(p.encoder_sign[k] * th[k] * p.counts_per_rev[k] / (2 * math.pi) + 1e-9)
                  for k in range(n)]  # fmt: skip
        volts = []
        for k in range(n):
            v = al[k] / p.sg_gain[k] + p.sg_offset[k]
            if p.sg_noise[k] > 0:
                v += p.sg_noise[k] * float(self._rng.standard_normal())
            volts.append(min(max(v, -p.sg_range[k]), p.sg_range[k]))
        return JointReading(tuple(int(c) for c in counts), tuple(float(v) for v in volts))

    def write(self, commands: np.ndarray) -> None:
        self._cmd = np.asarray(commands, float).copy()

    def wait_next_sample(self, k: int) -> float:
        """Advance the arm one period with the (delayed) commands and friction; pace if asked."""
        from ..models.arm_sim import integrate

        if self.params.delay_samples:
            self._queue.append(self._cmd.copy())
            cmd = self._queue.popleft()
        else:
            cmd = self._cmd
        s = self.system
        u = np.zeros(len(s.inputs))
        nq = s.nq
        for j, i in enumerate(self._in_idx):
            if i is None:
                continue
            u[i] = cmd[j]
            tc = self.params.tau_coulomb[j]
            c = self._theta_col[j]
            if tc and c is not None:
                u[i] -= tc * math.tanh(self.x[nq + c] / self._v_eps[j]) / self._gain[j]
        tt = np.array([self.t, self.t + self.dt])
        res = integrate(s, tt, np.vstack([u, u]), self.x)
        if res.message is not None:  # the log keeps every row up to here; meta.json: crashed
            self.message = res.message
            raise RigError(f"the emulated arm: {res.message}")
        self.x = res.x[-1]
        self.t += self.dt
        return super().wait_next_sample(k) if self._paced else 0.0

    def metadata(self) -> dict[str, Any]:
        d = super().metadata()
        d.update({
            "emulated": True,
            "seed": self.seed,
            "paced": self._paced,
            "model": "arm",
            "model_set": self.sets,
            "x0": self.x0_spec,
            "parameters": self.params.to_dict(),
            "plant": "flexlink.models.arm (nonlinear serial flexible arm, implicit midpoint)",
        })  # fmt: skip
        return d


class ArmRigDriver:
    """Runs an arm controller on a multi-joint rig: the full-state ones
    (:class:`~flexlink.control.arm.ArmLQR`, :class:`~flexlink.control.arm.ArmJointPD`, the
    MPC) on the estimate below, the LQG (:class:`~flexlink.control.arm.ArmLQG`) on the
    readings themselves (its Kalman filter is the estimator).

    Parameters
    ----------
    controller
        Its ``inputs`` are the arm's state names, ``outputs`` the driven joints' inputs.
    rig : MultiJointRig
    estimator : {"differentiator", "state"}
        ``differentiator``: ``theta_k``, ``alpha_k`` as measured, their rates from
        :class:`~flexlink.control.observers.FilteredDifferentiator` (``omega_c``), the
        state from :func:`state_from_measurements`. ``state``: the emulator's true state
        (:class:`VirtualArmRig` only; the ideal reference run).
    omega_c : float
        Differentiator corner (rad/s).
    """

    def __init__(self, controller: Any, rig: MultiJointRig, *, estimator: str = "differentiator",
                 omega_c: float = 200.0):  # fmt: skip
        from ..control.observers import FilteredDifferentiator

        c = controller
        if c.dt is not None and abs(c.dt - rig.dt) > 1e-9 * rig.dt:
            raise RigError(f"controller runs every {c.dt} s; the rig samples every {rig.dt} s")
        if estimator not in ("differentiator", "state"):
            raise DesignError(f"estimator must be 'differentiator' or 'state', got {estimator!r}")
        if estimator == "state" and not hasattr(rig, "true_state"):
            raise RigError("estimator 'state' needs an emulated rig (it reads the true state)")
        s = c.model.system
        if s.n != rig.n_joints:
            raise RigError(f"controller for {s.n} joints on a {rig.n_joints}-joint rig")
        self.c = c
        self.rig = rig
        self.estimator = estimator
        self.P = state_from_measurements(s)
        self.diff = FilteredDifferentiator(omega_c=omega_c, dt=rig.dt)
        self.out_joint = list(s.input_joint)
        self.n = rig.n_joints
        self.started = False
        self.diff.reset()
        #: a controller with its own estimator fed by the encoders and strain gauges
        #: (:class:`~flexlink.control.arm.ArmLQG`) gets the readings, not a state
        self.own_filter = (estimator != "state" and hasattr(c, "update")
                           and hasattr(c, "sensors"))  # fmt: skip

    def estimate(self, theta: np.ndarray, alpha: np.ndarray) -> np.ndarray:
        """The state the controller gets from this sample."""
        if self.estimator == "state":
            return self.rig.true_state()  # type: ignore[attr-defined]
        z = self.diff.update(np.concatenate([theta, alpha]))  # [theta, alpha, rates]
        return self.P @ z

    def __call__(self, t: float, theta: np.ndarray, alpha: np.ndarray, reading: Any) -> np.ndarray:
        if self.own_filter:  # the LQG: its Kalman filter takes the sensor readings as they are
            if not self.started:
                self.c.reset(self.P @ np.r_[theta, alpha, np.zeros(2 * self.n)], np.zeros(0))
                self.started = True
            y = {**{f"theta_{k + 1}": theta[k] for k in range(self.n)},
                 **{f"alpha_{k + 1}": alpha[k] for k in range(self.n)}}  # fmt: skip
            u = np.asarray(self.c.update(np.array([y[nm] for nm in self.c.sensors])), float)
        else:
            x = self.estimate(theta, alpha)  # the differentiator's first rate is 0
            if not self.started:
                self.c.reset(x, np.zeros(0))
                self.started = True
            u = np.asarray(self.c.step(t, x, np.zeros(0)), float).reshape(-1)
        out = np.zeros(self.n)
        for j, k in enumerate(self.out_joint):
            out[k] = u[j]
        return out


def run_arm_to_dir(
    rig: MultiJointRig,
    controller: Callable[..., Any],
    t_end: float,
    out: str,
    *,
    meta: dict[str, Any] | None = None,
    reference: Callable[[float], np.ndarray] | None = None,
) -> RunResult:
    """Run on a multi-joint rig and log to ``out/log.csv`` (row by row), ``meta.json``
    (``status`` ``running``, then ``completed``/``tripped``/``crashed``) and ``log.parquet``,
    as :func:`flexlink.rig.experiment.run_to_dir` does for one joint."""
    from ._util import atomic_write, write_json
    from .experiment import prepare_out_dir

    prepare_out_dir(out)
    unit = {"current": "A", "torque": "N m", "voltage": "V"}[rig.input_name]
    units = {"t": "s"}
    for k in range(1, rig.n_joints + 1):
        units.update({f"encoder_counts_{k}": "counts", f"sg_volts_{k}": "V", f"theta_{k}": "rad",
                      f"alpha_{k}": "rad", f"reference_{k}": "rad", f"command_{k}": unit,
                      f"{rig.input_name}_{k}": unit})  # fmt: skip
    base = {"flexlink_version": __version__, "columns": list(rig.columns), "units": units,
            **rig.metadata(), **(meta or {}), "t_end": t_end, "status": "running"}  # fmt: skip
    meta_path = os.path.join(out, "meta.json")
    write_json(meta_path, base)
    logger = CsvLogger(os.path.join(out, "log.csv"), columns=rig.columns)
    try:
        res = rig.run(controller, t_end, logger=logger, reference=reference)
    except BaseException as exc:
        write_json(meta_path, {**base, "status": "crashed", "error": repr(exc)})
        raise
    import pandas as pd

    df = pd.DataFrame({c: res.columns[c] for c in rig.columns})
    atomic_write(os.path.join(out, "log.parquet"), lambda p: df.to_parquet(p, index=False),
                 suffix=".parquet")  # fmt: skip
    write_json(meta_path, {**base, "status": "tripped" if res.trip else "completed",
                           "result": res.to_dict()})  # fmt: skip
    return res
