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

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import DesignError
from ..metrics import StepMetrics, step_metrics
from ..sim.controller import Controller

__all__ = [
    "ArmLQR",
    "ArmLQG",
    "ArmReduction",
    "reduce_arm",
    "arm_weights",
    "ArmJointPD",
    "ArmClosedLoop",
    "arm_closed_loop",
    "parse_joint_targets",
    "arm_step",
    "arm_design",
    "step_tables",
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


@dataclass
class ArmReduction:
    """Modal truncation of the linearised arm (second-order form).

    The arm's linearisation is ``x = [q; q']`` with ``A = [[0, I], [-M⁻¹K, -M⁻¹D]]``.
    The eigenvectors ``Φ`` of ``M⁻¹K`` (real; rigid modes at ``ω = 0`` included) give
    modal coordinates ``η = Φ⁻¹ q``; the modes with ``ω ≤ omega_max`` are kept and the
    design state is ``z = [η_r; η_r'] = T (x − x*)``. ``A_r = [[0, I], [-Ω², -D_r]]``
    with ``D_r`` the Galerkin projection of the damping, ``B_r``, ``C_r = C V``
    (``V`` the kept shapes). A gain ``K_r`` on ``z`` is ``K_r T`` on the full state: the
    closed loop of the full linearisation is then block-triangular in modal
    coordinates, its eigenvalues those of ``A_r − B_r K_r`` and of the truncated modes
    (left as they are: a sampled loop cannot act on modes above its Nyquist rate).
    """

    T: np.ndarray
    V: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    omegas: np.ndarray
    omega_max: float
    n_full: int

    def to_dict(self) -> dict[str, Any]:  # noqa: D102
        return {
            "kept_modes": int(self.omegas.size),
            "omega_n": [float(w) for w in self.omegas],
            "omega_max": float(self.omega_max),
            "design_states": int(self.A.shape[0]),
            "full_states": int(self.n_full),
        }


def reduce_arm(lin: Any, dt: float, omega_max: float | None = None) -> ArmReduction:
    """:class:`ArmReduction` of the arm's linearisation ``lin``.

    ``omega_max`` (rad/s) defaults to half the Nyquist rate ``π / (2 dt)``.

    Examples
    --------
    >>> from flexlink.models.registry import load_model
    >>> r = reduce_arm(load_model("arm", {"N": 2}).linearize(), 1e-3)
    >>> r.A.shape[0] <= 20, r.omegas[:2].tolist()
    (True, [0.0, 0.0])
    """
    A, B, C = (np.asarray(getattr(lin, k), float) for k in "ABC")
    n = A.shape[0]
    nq = n // 2
    if n % 2 or not (np.all(A[:nq, :nq] == 0) and np.allclose(A[:nq, nq:], np.eye(nq))):
        raise DesignError(
            "the arm's linearisation is not in second-order form [q; q'] (a voltage drive "
            "with armature inductance adds states): no modal reduction"
        )
    if omega_max is None:
        omega_max = 0.5 * np.pi / dt
    X = -A[nq:, :nq]
    try:
        w2, Phi = np.linalg.eig(X)
    except np.linalg.LinAlgError as exc:
        raise DesignError(f"modal reduction: the eigenproblem did not converge ({exc})") from exc
    w2, Phi = w2.real, Phi.real
    order = np.argsort(w2)
    w2, Phi = w2[order], Phi[:, order]
    omegas = np.sqrt(np.clip(w2, 0.0, None))
    keep = omegas <= omega_max
    if not np.any(keep):
        raise DesignError(f"modal reduction: no mode below omega_max = {omega_max:g} rad/s")
    Tq = np.linalg.inv(Phi)[keep]
    Vq = Phi[:, keep]
    r = int(keep.sum())
    Dr = Tq @ (-A[nq:, nq:]) @ Vq
    Ar = np.block([[np.zeros((r, r)), np.eye(r)], [-np.diag(omegas[keep] ** 2), -Dr]])
    Br = np.vstack([Tq @ B[:nq], Tq @ B[nq:]])
    Z = np.zeros_like(Tq)
    T = np.block([[Tq, Z], [Z, Tq]])
    V = np.block([[Vq, Z.T], [Z.T, Vq]])
    return ArmReduction(T, V, Ar, Br, C @ V, omegas[keep], float(omega_max), n)


def _input_scale(jk: Any) -> float:
    """Bryson's largest acceptable input of a joint, in its unit (documented defaults)."""
    if jk.drive == "voltage":
        return 10.0  # V: Table 5.1's peak voltage
    if jk.drive == "current":
        return 1.0  # A: the 2DSFL profile's current limit (rig/data/profiles/2dsfl.toml)
    return 5.0  # N m


def arm_weights(
    lin: Any,
    red: ArmReduction,
    cfg: Any,
    *,
    steps: Mapping[str, float] | None = None,
    alpha_deg: float = 10.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Bryson's rule on the reduced arm: ``(Q, R)`` of the design state ``z``.

    Each weight is one over the square of the largest acceptable value:
    ``Q = C_r^T W C_r + 1e-6 I`` with ``W = 1/Δθ_k²`` on each joint angle ``theta_k``
    (``Δθ_k`` the joint's step, ``steps[theta_k]`` in rad, at least 1°; 10° for a joint
    not stepped) and ``1/alpha_deg²`` (Table 5.1's 10°) on each strain-gauge angle
    ``alpha_k``; ``R = diag(1/u_max,k²)`` with ``u_max`` 10 V (voltage drive, Table 5.1),
    1 A (current drive: the 2DSFL profile's amplifier limit) or 5 N m (torque drive).
    """
    steps = dict(steps or {})
    names = list(lin.outputs)
    w = np.zeros(len(names))
    for i, nm in enumerate(names):
        if nm.startswith("theta_"):
            d = max(abs(float(steps.get(nm, np.deg2rad(10.0)))), np.deg2rad(1.0))
            w[i] = 1.0 / d**2
        elif nm.startswith("alpha_"):
            w[i] = 1.0 / np.deg2rad(alpha_deg) ** 2
    Q = red.C.T @ (w[:, None] * red.C) + 1e-6 * np.eye(red.A.shape[0])
    joints = [cfg.joints[int(nm.rpartition("_")[2]) - 1] for nm in lin.inputs]
    R = np.diag([1.0 / _input_scale(j) ** 2 for j in joints])
    return Q, R


def _dlqr(control: Any, Phi: np.ndarray, G: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple:
    """python-control's ``dlqr``; where slycot's solver gives up (it warns about modes
    near the unit circle: undamped, barely weighted FE modes), scipy's
    ``solve_discrete_are``, accepted only if its closed loop is stable."""
    import warnings

    import scipy.linalg as sla

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            K, S, E = control.dlqr(Phi, G, Q, R)
        return np.asarray(K, float), np.asarray(S, float), np.asarray(E)
    except Exception as first:  # python-control / slycot raise several types
        try:
            S = sla.solve_discrete_are(Phi, G, Q, R)
            K = np.linalg.solve(R + G.T @ S @ G, G.T @ S @ Phi)
            E = np.linalg.eigvals(Phi - G @ K)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(f"LQR design failed on the linearised arm: {first}; {exc}") from exc
        if not (np.all(np.isfinite(K)) and np.max(np.abs(E)) < 1.0):
            raise DesignError(f"LQR design failed on the linearised arm: {first}") from first
        return K, S, E


class ArmLQR(Controller):
    """Discrete LQR about the target pose on the modally truncated arm (module docstring).

    Parameters
    ----------
    sets : mapping
        The arm's ``--set`` values.
    targets : mapping
        ``theta_k`` (rad) of driven joints; the others keep their pose.
    Q, R : array_like, optional
        Weights on the design state ``z`` (:class:`ArmReduction`) and the inputs;
        default :func:`arm_weights` (Bryson). ``R`` may be a number ``r``: then
        ``R = r I`` (``--R r``).
    dt : float, default 1e-3
        Sample period (s).
    omega_max : float, optional
        Highest natural frequency kept in the design model (rad/s); default
        ``π / (2 dt)``.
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
        omega_max: float | None = None,
    ):
        import control

        if not (np.isfinite(dt) and dt > 0):
            raise DesignError(f"the sample period dt must be > 0, got {dt}")
        base, model = _target_model(sets, targets)
        lin = model.linearize()
        if np.asarray(lin.B).shape[1] == 0:
            raise DesignError("the arm has no driven joint: nothing to control")
        n_free = sum(1 for j in model.cfg.joints if j.joint == "free")
        if n_free:
            raise DesignError(
                "LQR needs every moving joint driven: a free joint is an uncontrollable "
                "rigid mode (set joint_k = driven or locked)"
            )
        red = reduce_arm(lin, dt, omega_max)
        x_start = base.system.initial_state()
        names = list(lin.states)
        steps = {k: v - x_start[names.index(k)] for k, v in targets.items()}
        Qd, Rd = arm_weights(lin, red, model.cfg, steps=steps)
        if Q is None:
            Q = Qd
        if R is None:
            R = Rd
        elif np.ndim(R) == 0:  # --R r: R = r I, as before the Bryson defaults
            R = float(R) * np.eye(Rd.shape[0])
        Q, R = np.asarray(Q, float), np.asarray(R, float)
        if Q.shape != red.A.shape or R.shape != Rd.shape:
            raise DesignError(
                f"arm LQR weights: Q must be {red.A.shape[0]} x {red.A.shape[0]} (the design "
                f"state) and R {Rd.shape[0]} x {Rd.shape[0]}"
            )
        from ..sim.linear import discretize

        Phi, G = discretize(red.A, red.B, dt)[:2]
        Kr, S, E = _dlqr(control, np.asarray(Phi), np.asarray(G), Q * dt, R * dt)
        op = lin.meta["operating_point"]
        self.reduction = red
        self.Phi, self.G = np.asarray(Phi), np.asarray(G)
        self.Q, self.R = Q, R
        self.S = np.asarray(S, float)
        self.K_design = np.asarray(Kr, float)
        self.K = self.K_design @ red.T
        self.closed_loop_poles = np.asarray(E)
        self.x_star = np.asarray(op["x0"], float)
        self.u_star = np.asarray(op["u0"], float)
        self.lin = lin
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

    def full_plant(self) -> tuple[np.ndarray, np.ndarray]:
        """``(Φ, Γ)``: the *full* linearisation (every FE mode) ZOH-discretised at ``dt``."""
        from ..sim.linear import discretize

        if getattr(self, "_full", None) is None:
            Phi, G = discretize(np.asarray(self.lin.A, float), np.asarray(self.lin.B, float),
                                self.dt)[:2]  # fmt: skip
            self._full = (np.asarray(Phi), np.asarray(G))
        return self._full

    def full_loop_poles(self) -> np.ndarray:
        """Discrete closed-loop poles on the full linearisation (truncated modes and the
        control spillover into them included)."""
        Phi, G = self.full_plant()
        return np.linalg.eigvals(Phi - G @ self.K)

    def assumptions(self) -> dict[str, Any]:  # noqa: D102
        return {
            "feedback": "full state",
            "sensors": list(self.inputs),
            "estimator": None,
            "design_model": self.reduction.to_dict(),
        }

    def to_dict(self) -> dict[str, Any]:  # noqa: D102
        return {**super().to_dict(), "K": self.K.tolist(), "targets": self.targets}


#: standard deviation of a 4096-count encoder's quantisation (rad)
ENCODER_SIGMA = 2 * np.pi / 4096 / np.sqrt(12)
#: standard deviation of a strain-gauge angle: 5 mV of noise on a 16.5 V/rad gauge (rad)
GAUGE_SIGMA = 0.005 / 16.5


class ArmLQG(Controller):
    """LQG for the arm: :class:`ArmLQR`'s gain on one Kalman filter for all joints.

    The filter is the steady-state discrete Kalman filter (current-estimator form, as
    :func:`flexlink.control.observers.discrete_kalman`) of the LQR's design model (the
    modally truncated linearisation at the target pose), in deviations from the target
    equilibrium. Sensors: every link's encoder ``theta_k`` and strain gauge
    ``alpha_k``, read from the nonlinear arm's outputs. Noise: process noise enters
    through the inputs with standard deviation ``input_noise`` (default 5 % of each
    input's Bryson scale: 0.05 A, 0.5 V or 0.25 N m); measurement noise standard
    deviations ``encoder_noise`` (default a 4096-count encoder's quantisation,
    2π/4096/√12 rad) and ``gauge_noise`` (default 5 mV on 16.5 V/rad, 3.0e-4 rad).
    ``state_noise`` (default 0) adds white noise of that standard deviation on every
    design state (a faster filter that trusts the model less). The estimate starts at
    the known initial pose, at rest. Measurements are taken
    noise-free in the simulation (the covariances shape the filter only).
    """

    kind = "lqg"

    def __init__(
        self,
        sets: Mapping[str, Any],
        targets: Mapping[str, float],
        *,
        R: Any = None,  # noqa: N803
        dt: float = 1e-3,
        omega_max: float | None = None,
        input_noise: Any = None,
        encoder_noise: float = ENCODER_SIGMA,
        gauge_noise: float = GAUGE_SIGMA,
        state_noise: float = 0.0,
    ):
        import scipy.linalg as sla

        lqr = ArmLQR(sets, targets, R=R, dt=dt, omega_max=omega_max)
        self.lqr = lqr
        lin, red = lqr.lin, lqr.reduction
        s = lqr.model.system
        names = list(lin.outputs)
        self.sensors = [nm for nm in names if nm.startswith(("theta_", "alpha_"))]
        idx = [names.index(nm) for nm in self.sensors]
        self._sel = np.array([s.output_names().index(nm) for nm in self.sensors], dtype=int)
        Cm = red.C[idx]
        cfg = lqr.model.cfg
        joints = [cfg.joints[int(nm.rpartition("_")[2]) - 1] for nm in lin.inputs]
        if input_noise is None:
            input_noise = [0.05 * _input_scale(j) for j in joints]
        su = np.broadcast_to(np.asarray(input_noise, float), (len(joints),))
        sy = np.array([encoder_noise if nm.startswith("theta_") else gauge_noise
                       for nm in self.sensors])  # fmt: skip
        if not (np.all(su > 0) and np.all(sy > 0) and np.all(np.isfinite(np.r_[su, sy]))):
            raise DesignError("LQG: the noise standard deviations must be finite and > 0")
        Phi, G = lqr.Phi, lqr.G
        r = Phi.shape[0]
        if not (np.isfinite(state_noise) and state_noise >= 0):
            raise DesignError("LQG: state_noise must be finite and >= 0")
        Qn = G @ np.diag(su**2) @ G.T + (state_noise**2 + 1e-12) * np.eye(r)
        Rn = np.diag(sy**2)
        try:
            P = sla.solve_discrete_are(Phi.T, Cm.T, Qn, Rn)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(f"LQG: no stabilising Kalman Riccati solution ({exc})") from exc
        self.M = P @ Cm.T @ np.linalg.inv(Cm @ P @ Cm.T + Rn)
        self.P = P
        self.Cm = Cm
        ev = np.linalg.eigvals((np.eye(r) - self.M @ Cm) @ Phi)
        self.observer_poles = ev[np.argsort(-np.abs(ev))]
        if np.max(np.abs(ev)) >= 1.0:
            raise DesignError("LQG: the Kalman filter is not stable on the design model")
        self.y_star = np.asarray(s.outputs(lqr.x_star), float)[self._sel]
        self.noise = {"input_sigma": su.tolist(), "encoder_sigma_rad": float(encoder_noise),
                      "gauge_sigma_rad": float(gauge_noise)}  # fmt: skip
        self.K = lqr.K
        self.x_star, self.u_star = lqr.x_star, lqr.u_star
        self.closed_loop_poles = lqr.closed_loop_poles
        self.inputs = tuple(lin.states)  # the simulator hands the state; sensors read from it
        self.outputs = lqr.outputs
        self.references = lqr.references
        self.dt = dt
        self.model = lqr.model
        self.targets = lqr.targets
        self._s = s
        self._z = np.zeros(r)

    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:  # noqa: D102
        x0 = np.asarray(y0, float)
        self._z = self.lqr.reduction.T @ (x0 - self.x_star)  # known initial pose, at rest

    def measure(self, x: np.ndarray) -> np.ndarray:
        """The sensors' readings ``[theta_k..., alpha_k...]`` of the nonlinear state ``x``."""
        return np.asarray(self._s.outputs(np.asarray(x, float)), float)[self._sel]

    def update(self, y: np.ndarray) -> np.ndarray:
        """One sample: correct with the readings ``y``, return ``u`` and predict."""
        zp = self._z + self.M @ (np.asarray(y, float) - self.y_star - self.Cm @ self._z)
        du = -self.lqr.K_design @ zp
        self._z = self.lqr.Phi @ zp + self.lqr.G @ du
        return self.u_star + du

    def step(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:  # noqa: D102
        return self.update(self.measure(y))

    def full_loop_poles(self) -> np.ndarray:
        """Discrete poles of the LQG loop on the full linearisation: plant ``x`` (every FE
        mode) and filter prediction ``ẑ⁻``, so observation and control spillover count."""
        Phi, G = self.lqr.full_plant()
        lin = self.lqr.lin
        names = list(lin.outputs)
        Cf = np.asarray(lin.C, float)[[names.index(nm) for nm in self.sensors]]
        Kr, M, Cm = self.lqr.K_design, self.M, self.Cm
        Pr, Gr = self.lqr.Phi, self.lqr.G
        r = Pr.shape[0]
        # ẑ⁺ = (I − M Cm) ẑ⁻ + M Cf x,  u = −Kr ẑ⁺
        Zz, Zx = np.eye(r) - M @ Cm, M @ Cf
        Acl = np.block([[Phi - G @ Kr @ Zx, -G @ Kr @ Zz],
                        [(Pr - Gr @ Kr) @ Zx, (Pr - Gr @ Kr) @ Zz]])  # fmt: skip
        return np.linalg.eigvals(Acl)

    def assumptions(self) -> dict[str, Any]:  # noqa: D102
        return {
            "feedback": "estimated state",
            "sensors": list(self.sensors),
            "estimator": "steady-state discrete Kalman filter on the design model",
            "noise": self.noise,
            "design_model": self.lqr.reduction.to_dict(),
        }

    def to_dict(self) -> dict[str, Any]:  # noqa: D102
        return {**super().to_dict(), "K": self.K.tolist(), "L": self.M.tolist(),
                "targets": self.targets}  # fmt: skip


class ArmJointPD(Controller):
    """Decentralised PD per driven joint (the baseline).

    Gains default to a rigid joint loop of bandwidth ``omega_c`` and damping 0.7 on the
    joint's own inertia ``M_kk`` at the target pose: ``Kp = M_kk omega_c^2``,
    ``Kd = 1.4 M_kk omega_c``; ``omega_c`` defaults to 0.3 times the lowest natural
    frequency of the arm with its joints locked.

    The joint rate is the encoder's backward difference through a first-order low-pass
    filter at ``derivative_filter_hz`` (default 50 Hz, as the single link's PID): the
    raw joint rate of the FE arm carries modes far above the Nyquist rate, which a
    sampled derivative on it destabilises (the 2DSFL set blew up in 0.5 s).
    ``derivative_filter_hz=None`` uses the simulated joint rate itself.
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
        derivative_filter_hz: float | None = 50.0,
    ):
        from ..models.registry import load_model

        if derivative_filter_hz is not None and not derivative_filter_hz > 0:
            raise DesignError(f"derivative_filter_hz must be > 0, got {derivative_filter_hz}")
        self.derivative_filter_hz = derivative_filter_hz
        base, model = _target_model(sets, targets)
        s = model.system
        if omega_c is None and (Kp is None or Kd is None):
            locked = dict(sets, joint="locked")
            ev = np.linalg.eigvals(np.asarray(load_model("arm", locked).linearize().A))
            ev = ev[ev.imag > 1e-9]
            if not ev.size:
                raise DesignError(
                    "joint PD: the arm has no vibration mode to set the default bandwidth "
                    "from (rigid links); give Kp and Kd (--kp, --kd) or omega_c"
                )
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
        self.Kp = _per_joint("Kp", Kp, Mkk.size) if Kp is not None else Mkk * omega_c**2
        self.Kd = _per_joint("Kd", Kd, Mkk.size) if Kd is not None else 1.4 * Mkk * omega_c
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
        self._at_target = model

    def full_loop_poles(self) -> np.ndarray:
        """Discrete poles of the PD loop on the full linearisation at the target pose
        (every FE mode), with the controller's own states.

        Per joint, with ``a = exp(-2 pi f dt)`` and ``b = (1 - a)/dt``: the filtered rate
        ``r_k = a r_(k-1) + b (theta_k - theta_(k-1))`` and ``u_k = -(Kp theta_k + Kd
        r_k)/g`` (deviations; ``g`` the joint's torque per unit input), so the loop's
        state is ``[x, theta_(k-1), r_(k-1)]``; with ``derivative_filter_hz=None`` the
        rate is the state's own joint rate and the loop's state is ``x``.
        """
        from ..sim.linear import discretize

        lin = self._at_target.linearize()
        Phi, G = (np.asarray(M, float) for M in discretize(
            np.asarray(lin.A, float), np.asarray(lin.B, float), self.dt)[:2])  # fmt: skip
        n, m = Phi.shape[0], len(self.joint_cols)
        Ct = np.zeros((m, n))
        Ct[np.arange(m), self.joint_cols] = 1.0
        Kp, Kd = np.diag(self.Kp / self.gain), np.diag(self.Kd / self.gain)
        if self.derivative_filter_hz is None:
            Cd = np.zeros((m, n))
            Cd[np.arange(m), [self.nq + c for c in self.joint_cols]] = 1.0
            return np.linalg.eigvals(Phi - G @ (Kp @ Ct + Kd @ Cd))
        a = float(np.exp(-2 * np.pi * self.derivative_filter_hz * self.dt))
        b = (1.0 - a) / self.dt
        eye, zero = np.eye(m), np.zeros((m, m))
        Acl = np.block([
            [Phi - G @ (Kp + b * Kd) @ Ct, b * G @ Kd, -a * G @ Kd],
            [Ct, zero, zero],
            [b * Ct, -b * eye, a * eye],
        ])  # fmt: skip
        return np.linalg.eigvals(Acl)

    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:  # noqa: D102
        self._prev: np.ndarray | None = None
        self._rate = np.zeros(len(self.joint_cols))

    def step(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:  # noqa: D102
        y = np.asarray(y, float)
        th = y[self.joint_cols]
        if self.derivative_filter_hz is None:
            thd = y[[self.nq + c for c in self.joint_cols]]
        else:
            prev = getattr(self, "_prev", None)
            raw = np.zeros_like(th) if prev is None else (th - prev) / self.dt
            a = np.exp(-2 * np.pi * self.derivative_filter_hz * self.dt)
            self._rate = a * getattr(self, "_rate", np.zeros_like(th)) + (1 - a) * raw
            self._prev = th
            thd = self._rate
        tau = self.Kp * (self.theta_star - th) - self.Kd * thd
        return self.u_star + tau / self.gain

    def assumptions(self) -> dict[str, Any]:  # noqa: D102
        f = self.derivative_filter_hz
        return {
            "feedback": "output",
            "sensors": [f"theta_{int(nm.rpartition('_')[2])}" for nm in self.outputs],
            "estimator": None if f is None else f"backward difference, low-pass {f:g} Hz",
        }

    def to_dict(self) -> dict[str, Any]:  # noqa: D102
        return {**super().to_dict(), "Kp": self.Kp.tolist(), "Kd": self.Kd.tolist(),
                "derivative_filter_hz": self.derivative_filter_hz}  # fmt: skip


def _per_joint(name: str, value: Any, n: int) -> np.ndarray:
    """A gain per driven joint: one number for all, or ``n`` of them."""
    v = np.asarray(value, float)
    if v.ndim == 0:
        return np.full(n, float(v))
    if v.shape != (n,):
        raise DesignError(
            f"joint PD: {name} needs 1 or {n} values (one per driven joint), got {v.size}"
        )
    return v.copy()


@dataclass
class ArmClosedLoop:
    """A closed-loop run: time, outputs by name, inputs, per-joint step metrics; ``x`` the
    nonlinear arm's states on the same grid (``system.state_names()``), for drawing it."""

    t: np.ndarray
    outputs: dict[str, np.ndarray]
    u: np.ndarray
    metrics: dict[str, StepMetrics]
    message: str | None
    controller_times: list[float] | None = None
    x: np.ndarray | None = None

    def time_per_sample(self) -> float:
        """Median wall time of one controller sample (s); NaN without samples."""
        return float(np.median(self.controller_times)) if self.controller_times else float("nan")


class _Timed(Controller):
    """Delegates to a controller and records the wall time of each ``step``."""

    def __init__(self, inner: Controller):
        self.inner = inner
        self.inputs, self.outputs = inner.inputs, inner.outputs
        self.references, self.dt, self.kind = inner.references, inner.dt, inner.kind
        self.times: list[float] = []

    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:  # noqa: D102
        self.times = []
        self.inner.reset(y0, r0)

    def step(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:  # noqa: D102
        t0 = time.perf_counter()
        u = self.inner.step(t, y, r)
        self.times.append(time.perf_counter() - t0)
        return u


def arm_closed_loop(
    controller: Controller, *, t_end: float, dt: float, plant: Any = None
) -> ArmClosedLoop:
    """Run ``controller`` on the nonlinear arm from the set's pose to its targets.

    The simulation step equals the controller's sample period ``dt``. Step metrics per
    tracked joint (``theta_k`` against its target, with link k's ``alpha_k`` and the
    joint's input). ``plant`` (an ``arm`` model, e.g. with perturbed parameters) replaces
    the design's own arm; it must have the same joints, states and inputs.
    """
    from ..models.arm_sim import integrate

    s = (controller.model if plant is None else plant).system
    if plant is not None and (
        list(s.state_names()) != list(controller.model.system.state_names())
        or list(s.inputs) != list(controller.model.system.inputs)
    ):
        raise DesignError("the plant's states or inputs differ from the design's arm")
    t = np.arange(int(round(t_end / dt)) + 1) * dt
    timed = _Timed(controller)
    res = integrate(s, t, np.zeros((t.size, len(s.inputs))), s.initial_state(), controller=timed)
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
    return ArmClosedLoop(res.t, outs, res.u, metrics, res.message, timed.times, x=res.x)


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
    **extra: Any,
) -> Controller:
    if kind != "pd" and (Kp is not None or Kd is not None):
        raise DesignError(f"--kp/--kd go with --pid (the joint PD), not --{kind}")
    if kind != "lqg" and any(extra.get(k) is not None for k in _LQG_OPTS):
        raise DesignError("--input-noise/--encoder-noise-deg/--gauge-noise-deg go with --lqg")
    if kind != "mpc" and any(extra.get(k) is not None for k in _MPC_OPTS):
        raise DesignError("--horizon/--umax/--alpha-max-deg/--soft-penalty go with --mpc")
    if kind == "lqr":
        return ArmLQR(sets, targets, R=R, dt=dt)
    if kind == "lqg":
        kw = {k: extra[k] for k in _LQG_OPTS if extra.get(k) is not None}
        return ArmLQG(sets, targets, R=R, dt=dt, **kw)
    if kind == "mpc":
        from .arm_mpc import ArmMPC

        kw = {k: extra[k] for k in _MPC_OPTS if extra.get(k) is not None}
        return ArmMPC(sets, targets, R=R, dt=dt, **kw)
    if kind == "pd":
        if R is not None:
            raise DesignError("--R goes with --lqr, --lqg or --mpc")
        return ArmJointPD(sets, targets, Kp=Kp, Kd=Kd, dt=dt)
    raise DesignError(
        f"arm: controller {kind!r} is not available (use --lqr, --lqg, --mpc or --pid)"
    )


_LQG_OPTS = ("input_noise", "encoder_noise", "gauge_noise")
_MPC_OPTS = ("horizon", "u_max", "alpha_max", "soft_l1")


def arm_design(
    sets: Mapping[str, Any],
    targets: Mapping[str, float],
    kind: str = "lqr",
    *,
    dt: float = 1e-3,
    R: float | None = None,  # noqa: N803
    Kp: float | None = None,  # noqa: N803
    Kd: float | None = None,  # noqa: N803
    **extra: Any,
) -> dict[str, Any]:
    """The ``flexlink design arm --json`` object: gains, states, closed-loop poles.

    For the LQR, LQG and MPC: the discrete closed-loop poles of the design model (the
    arm linearised at the target pose, modally truncated; ``closed_loop_poles_z``) and
    their continuous equivalents ``log(z)/dt`` (``closed_loop_eigenvalues``, ``[re, im]``
    pairs); ``stable`` is ``max |z| < 1`` there. ``full_linearisation`` checks the loop
    on the *full* linearisation, every FE mode and the spillover into the truncated ones
    included (for the LQG the filter too; for the joint PD its rate filter, see
    :meth:`ArmJointPD.full_loop_poles`): ``max_abs_z`` and ``stable`` (``max |z| < 1 +
    1e-6``: undamped truncated modes stay on the unit circle).
    """
    c = _controller(sets, targets, kind, dt=dt, R=R, Kp=Kp, Kd=Kd, **extra)
    d: dict[str, Any] = {
        "kind": c.kind,
        "model": "arm",
        "targets_deg": {k: float(np.rad2deg(v)) for k, v in sorted(targets.items())},
        "inputs": list(c.outputs),
        "dt": dt,
        "controller": c.to_dict(),
    }
    if not isinstance(c, ArmJointPD):
        z = np.asarray(c.closed_loop_poles, complex)
        s = np.log(z) / dt
        order = np.argsort(np.abs(s))
        d["K"] = c.K.tolist()
        d["states"] = list(c.inputs)
        d["closed_loop_poles_z"] = [[float(p.real), float(p.imag)] for p in z[order]]
        d["closed_loop_eigenvalues"] = [[float(p.real), float(p.imag)] for p in s[order]]
        d["stable"] = bool(np.max(np.abs(z)) < 1.0)
        d["full_linearisation"] = _full_check(
            c.full_loop_poles() if hasattr(c, "full_loop_poles") else c.lqr.full_loop_poles(), dt
        )
        d["design_model"] = c.assumptions()["design_model"]
        d["assumptions"] = c.assumptions()
        if isinstance(c, ArmLQG):
            d["L"] = c.M.tolist()
            ev = np.asarray(c.observer_poles, complex)
            d["observer_poles_z"] = [[float(p.real), float(p.imag)] for p in ev]
            d["sensors"] = list(c.sensors)
            d["noise"] = c.noise
    else:
        d["Kp"] = c.Kp.tolist()
        d["Kd"] = c.Kd.tolist()
        d["omega_c"] = None if c.omega_c is None else float(c.omega_c)  # None: gains given
        d["joints"] = [f"theta_{int(nm.rpartition('_')[2])}" for nm in c.outputs]
        d["derivative_filter_hz"] = c.derivative_filter_hz
        d["full_linearisation"] = _full_check(c.full_loop_poles(), dt)
    return d


def _full_check(z: np.ndarray, dt: float) -> dict[str, Any]:
    """``full_linearisation`` of :func:`arm_design`: the largest ``|z|``, ``stable``
    (``< 1 + 1e-6``) and that pole's continuous equivalent ``log(z)/dt`` (``[re, im]``,
    1/s; its imaginary part is aliased to at most the Nyquist rate ``pi/dt``)."""
    z = np.asarray(z, complex)
    w = z[np.argmax(np.abs(z))]
    s = np.log(w) / dt
    return {"max_abs_z": float(abs(w)), "stable": bool(abs(w) < 1.0 + 1e-6),
            "worst_pole_s": [float(s.real), float(abs(s.imag))]}  # fmt: skip


def step_tables(
    c: Controller, run: ArmClosedLoop, specs: Any, *, input_limits: Any = None
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any], bool]:
    """``(outputs, links, inputs, passed)`` of ``step arm --json`` for one run.

    ``input_limits`` (one per input, in its unit) replaces the default limits (Table
    5.1's ``peak_voltage`` for a voltage drive, the MPC's ``u_max``, else none).
    """
    targets = c.targets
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
        if getattr(c, "u_max", None) is not None:  # the MPC's hard limit
            lim = float(c.u_max[j])
        if input_limits is not None:
            lim = float(input_limits[j])
        peak = float(np.max(np.abs(run.u[:, j]))) if run.u.size else float("nan")
        ok = None if lim is None else bool(peak <= lim)
        passed = passed and ok is not False
        inputs[nm] = {"peak": peak, "unit": _UNITS[drive], "limit": lim, "passed": ok}
    return outputs, links, inputs, bool(passed)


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
    **extra: Any,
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
    c = _controller(sets, targets, kind, dt=dt, R=R, Kp=Kp, Kd=Kd, **extra)
    run = arm_closed_loop(c, t_end=t_end, dt=dt)
    outputs, links, inputs, passed = step_tables(c, run, specs)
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
    if not isinstance(c, ArmJointPD):
        out["K"] = c.K.tolist()
        out["states"] = list(c.inputs)
    out["time_per_sample_s"] = run.time_per_sample()  # median wall time of one sample
    if c.kind == "mpc":
        out["solve_time_s"] = c.solve_time_stats()
        out["clamped_samples"] = int(c.clamped_samples)
        out["softened_samples"] = int(c.softened_samples)
        out["fallback_samples"] = int(c.fallback_samples)
    return out, run
