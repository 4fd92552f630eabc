"""Model against experiment (Tables 4.4-4.6, Figs. 4.5-4.7), from the log's own state.

The model starts from the state estimated at the log's first sample: the angles and
deflections measured there and their rates: the log's rate columns ``dtheta``/``dalpha``
when it has them (the 2DSFL structs hold the lab's filtered rates), else what the rig's
differentiator ``s ω_c/(s + ω_c)`` (:class:`~flexlink.rig.experiment.FilteredDifferentiator`)
gives at the first sample, 0 — the estimate the rig's controller started from. (A rate from
the samples after the first reads the acceleration of a step that starts there as a rate:
on the emulated LQR log a quadratic over 25 ms gives θ̇ = 0.97 rad/s for a hub at rest.)
The model state is the least-squares (minimum-norm)
solution of ``[C; C A] x0 = [y0; ẏ0]`` on the hub-angle and deflection outputs, exact for
``lumped``'s four states.

Open loop, the logged input (``applied_voltage``, ``current`` or ``torque`` as the input
kind says) is replayed through the model (zero-order hold on the log's grid, exact
discretisation). Closed loop, the **measured** reference is fed through the controller
around the model: a flexlink controller ``u = K (x_ref − x)`` on the model's own states,
or the controller a profile found in the file (per joint ``u_k = K_k (r_k e_1 − y_k)`` on
``y_k = [θ_k, α_k, θ̇_k, α̇_k]`` of the model). With ``u_max`` (``--vmax``/``--imax``) the
actuator limit is applied sample by sample.

A log whose reference changes several times is split into steps (one per change of the
reference's level), each scored with :func:`flexlink.metrics.step_metrics` from its own
start. The fit of each output is MATLAB ``compare``'s NRMSE fit
``100 (1 − ‖y − ŷ‖ / ‖y − mean(y)‖)`` in percent (100 = perfect, can be negative).

Refused with the reason: an open-loop replay of a closed-loop log (or the reverse); a
model driven by another input kind than the log's; a log without a reference and without
``target``.

Examples
--------
>>> import numpy as np
>>> y = np.sin(np.linspace(0, 6, 50))
>>> nrmse_fit(y, y), round(nrmse_fit(y, np.zeros(50) + y.mean()), 6)
(100.0, 0.0)
>>> t = np.arange(0, 4, 0.01)
>>> r = np.where(t < 1, 0.0, np.where(t < 2.5, 0.5, -0.5))
>>> [(round(float(t[a]), 2), round(float(t[b - 1]), 2), lv) for a, b, _, lv in split_steps(t, r)]
[(0.99, 2.48, 0.5), (2.49, 3.99, -0.5)]
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.linalg as sla

from ..core.linear import LinearModel, as_dense
from ..errors import DataError, DesignError, FlexlinkError
from .experiment import step_metrics_of

__all__ = [
    "nrmse_fit",
    "replay",
    "compare_log",
    "plot_compare",
    "split_steps",
    "initial_state",
    "model_input_kind",
    "log_input_kind",
    "INPUT_KINDS",
    "ReplayDiverged",
]

INPUT_KINDS = ("voltage", "current", "torque")
_INPUT_COLUMN = {"voltage": "applied_voltage", "current": "current", "torque": "torque"}
_UNIT = {"voltage": "V", "current": "A", "torque": "N m"}


class ReplayDiverged(FlexlinkError, ValueError):
    """The model's replay of a log left the finite numbers: nothing to compare (CLI exit 3).

    ``reason`` says when and how; no fit is reported for such a replay.
    """

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(reason)


def _check_finite(sim: dict[str, np.ndarray], t: np.ndarray) -> None:
    """Refuse a replay whose outputs are not finite (an unstable model-controller pair)."""
    for name, y in sim.items():
        y = np.asarray(y)
        if y.dtype.kind != "f" or y.shape[:1] != t.shape[:1]:
            continue
        bad = ~np.isfinite(y.reshape(len(t), -1)).all(axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            raise ReplayDiverged(
                f"the model's replay diverged at t = {float(t[k]):.4g} s ({name} not finite): "
                "the model under this controller is unstable, so no fit describes the log"
            )


#: a replay whose hub angle grows beyond this many times the log's largest |θ| has diverged
DIVERGED_RATIO = 1e3


def _check_bounded(name: str, y: np.ndarray, yhat: np.ndarray, t: np.ndarray) -> None:
    """Refuse a replay that ran away from the log (grew ``DIVERGED_RATIO`` times past it)."""
    scale = DIVERGED_RATIO * max(float(np.nanmax(np.abs(y))), math.radians(1.0))
    over = np.abs(np.asarray(yhat, float)) > scale
    if over.any():
        k = int(np.argmax(over))
        raise ReplayDiverged(
            f"the model's replay diverged: {name} passes {scale:.3g} rad "
            f"({DIVERGED_RATIO:g} times the log's largest value) at t = {float(t[k]):.4g} s; "
            "the model under this controller is unstable, so no fit describes the log"
        )


def nrmse_fit(y: np.ndarray, yhat: np.ndarray) -> float:
    """NRMSE fit in percent, as MATLAB's ``compare``."""
    y = np.asarray(y, float)
    yhat = np.asarray(yhat, float)
    den = float(np.linalg.norm(y - y.mean()))
    if den == 0:
        return math.nan
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den))


def model_input_kind(lin: LinearModel) -> str:
    """``voltage``, ``current`` or ``torque`` from the model's roles or input names."""
    roles = lin.roles or {}
    if roles.get("input_kind") in INPUT_KINDS:
        return str(roles["input_kind"])
    name = str(lin.inputs[0]).lower()
    if name.startswith(("i", "current")):
        return "current"
    if name.startswith(("tau", "torque", "t_")):
        return "torque"
    return "voltage"


def log_input_kind(log: Any) -> str:
    """The log's input kind: its profile's ``input_kind``, else voltage (flexlink's rigs)."""
    meta = log.meta or {}
    rig = meta.get("rig_metadata") or {}
    return str(rig.get("input_kind") or meta.get("input_kind") or "voltage")


def _closed_loop_reason(log: Any) -> str | None:
    from .identify import _closed_loop_reason as why

    return why(log)


def split_steps(
    t: np.ndarray, ref: np.ndarray, *, min_plateau_s: float = 0.05, rel_tol: float = 1e-3
) -> list[tuple[int, int, float, float]]:
    """Steps of a reference: ``(i0, i1, from, to)`` per change of its level.

    A plateau is a run of samples where the reference changes by less than ``rel_tol``
    of its range per sample, lasting ``min_plateau_s`` or more. A step starts where the
    reference leaves a plateau (the log's first sample if it starts moving) and ends where
    it leaves the next one (the log's end for the last step).
    """
    r = np.asarray(ref, float)
    n = len(r)
    span = float(np.ptp(r)) if n else 0.0
    if n < 3 or span == 0:
        return []
    dt = float(np.median(np.diff(t)))
    still = np.abs(np.diff(r)) <= rel_tol * span
    edges = np.flatnonzero(np.diff(np.r_[0, still.astype(np.int8), 0]))
    plateaus = [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)
                if (b - a) * dt >= min_plateau_s]  # fmt: skip
    if not plateaus:
        return []
    levels = [float(np.median(r[a : b + 1])) for a, b in plateaus]
    steps = []
    start, level = 0, float(r[0])
    if plateaus[0][0] == 0:
        start, level = plateaus[0][1], levels[0]
        plateaus, levels = plateaus[1:], levels[1:]
    for j, ((_a, b), lv) in enumerate(zip(plateaus, levels, strict=True)):
        if abs(lv - level) <= 10 * rel_tol * span:
            start = b
            continue
        end = b if j + 1 < len(plateaus) else n
        steps.append((start, end, level, lv))
        start, level = b, lv
    return steps


def _out_rows(lin: LinearModel, names: list[str]) -> np.ndarray:
    C = as_dense(lin.C)
    rows = []
    for nm in names:
        try:
            rows.append(C[lin.output_index(nm)])
        except Exception as exc:  # noqa: BLE001 - LinearModel raises ModelError/KeyError
            raise DataError(
                f"model {lin.name!r} has no output {nm!r} (outputs: {', '.join(lin.outputs)})"
            ) from exc
    return np.asarray(rows)


def _output_names(lin: LinearModel, joints: list[int], multi: bool) -> list[tuple[str, str]]:
    """(theta output, alpha output) per joint."""
    if not multi:
        roles = lin.roles or {}
        return [
            (roles.get("hub_angle_output", "theta"), roles.get("tip_deflection_output", "alpha"))
        ]
    return [(f"theta_{k}", f"alpha_{k}") for k in joints]


def initial_state(lin: LinearModel, log: Any) -> tuple[np.ndarray, dict[str, Any]]:
    """Model state at the log's first sample (module docstring) and what it was fitted to."""
    A = as_dense(lin.A)
    multi = bool(getattr(log, "multi_joint", False))
    joints = log.joints if multi else [1]
    names = _output_names(lin, joints, multi)
    rows, y0, used = [], [], {}
    for k, (th_o, al_o) in zip(joints, names, strict=True):
        Cy = _out_rows(lin, [th_o, al_o])
        for j, c in enumerate(("theta", "alpha")):
            col = log.col(c, k)
            rate = log.col("d" + c, k)
            v = float(col[0])
            dv = float(rate[0]) if rate is not None else 0.0  # the rig's differentiator starts at 0
            rows += [Cy[j], Cy[j] @ A]
            y0 += [v, dv]
            key = f"{c}_{k}" if multi else c
            used[key] = v
            used[f"d{key}"] = dv
            used[f"d{key}_source"] = "log column" if rate is not None else "rig differentiator"
    M = np.asarray(rows)
    x0, *_ = np.linalg.lstsq(M, np.asarray(y0), rcond=None)
    resid = float(np.max(np.abs(M @ x0 - np.asarray(y0)))) if y0 else 0.0
    return x0, {"measured": used, "residual": resid}


def _zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = A.shape[0], B.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A
    aug[:n, n:] = B
    E = sla.expm(aug * dt)
    return E[:n, :n], E[:n, n:]


def replay(
    lin: LinearModel, t: np.ndarray, V: np.ndarray | None = None, *,
    controller: Any = None, reference: np.ndarray | None = None,
    x0: np.ndarray | None = None, u_max: float | None = None,
) -> dict[str, np.ndarray]:  # fmt: skip
    """Simulate ``lin`` on the grid ``t``: open loop on ``V`` (the logged input), or closed
    loop on ``reference`` through a flexlink ``controller`` (``u = K (x_ref − x)``).

    Returns ``theta``, ``alpha`` (the model's hub-angle and deflection outputs), ``V`` (the
    model's input, whatever its kind) and ``X`` (the states).
    """
    A = as_dense(lin.A)
    B = as_dense(lin.B)
    n = A.shape[0]
    dt = float(np.median(np.diff(t)))
    roles = lin.roles or {}
    C2 = _out_rows(lin, [roles.get("hub_angle_output", "theta"),
                         roles.get("tip_deflection_output", "alpha")])  # fmt: skip
    D = as_dense(lin.D)
    D2 = np.asarray([D[lin.output_index(roles.get(k, d))] for k, d in
                     (("hub_angle_output", "theta"), ("tip_deflection_output", "alpha"))])  # fmt: skip
    x = np.zeros(n) if x0 is None else np.asarray(x0, float).copy()
    X = np.zeros((len(t), n))
    if controller is None:
        if V is None:
            raise DataError("open-loop replay needs the logged input column (applied_voltage)")
        Ad, Bd = _zoh(A, B[:, :1], dt)
        u = np.asarray(V, float)
        for k in range(len(t)):
            X[k] = x
            x = Ad @ x + Bd[:, 0] * u[k]
    else:
        if list(controller.states) != list(lin.states):
            raise DesignError(
                f"controller states {list(controller.states)} are not the model's {list(lin.states)}"
            )
        if reference is None:
            raise DataError("closed-loop replay needs the logged 'reference' column")
        K = np.atleast_2d(np.asarray(controller.K, float))
        e = np.zeros(n)
        e[list(lin.states).index(controller.ref_state)] = getattr(controller, "Nbar", 1.0)
        r = np.asarray(reference, float)
        # a diverging replay overflows here; it is detected and refused by the caller
        with np.errstate(over="ignore", invalid="ignore"):
            if u_max is None:  # exact discretisation of the continuous loop
                Ad, Bd = _zoh(A - B @ K, (B @ K @ e)[:, None], dt)
                for k in range(len(t)):
                    X[k] = x
                    x = Ad @ x + Bd[:, 0] * r[k]
                u = (r[:, None] * e[None, :] - X) @ K[0]
            else:  # sampled loop with the actuator limit
                Ad, Bd = _zoh(A, B[:, :1], dt)
                u = np.zeros(len(t))
                for k in range(len(t)):
                    X[k] = x
                    u[k] = float(np.clip(K[0] @ (r[k] * e - x), -u_max, u_max))
                    x = Ad @ x + Bd[:, 0] * u[k]
    Y = X @ C2.T + np.outer(u, D2[:, 0])
    return {"theta": Y[:, 0], "alpha": Y[:, 1], "V": u, "X": X}


def _replay_profile_controller(
    lin: LinearModel, log: Any, ctl: dict[str, Any], x0: np.ndarray, u_max: float | None
) -> dict[str, Any]:
    """Closed loop with the per-joint gains a profile found: ``u_k = K_k (r_k e1 − y_k)``."""
    A = as_dense(lin.A)
    B = as_dense(lin.B)
    multi = bool(getattr(log, "multi_joint", False))
    joints = log.joints if multi else [1]
    stages = {int(s.get("joint", 1)): s for s in ctl.get("stages", [])}
    missing = [k for k in joints if k not in stages]
    if missing:
        raise DesignError(f"the recorded controller has no stage for joint(s) {missing}")
    if B.shape[1] != len(joints):
        raise DesignError(
            f"model {lin.name!r} has {B.shape[1]} input(s) ({', '.join(lin.inputs)}) for a "
            f"{len(joints)}-joint log"
        )
    names = _output_names(lin, joints, multi)
    Ms, Ks, refs = [], [], []
    for k, (th_o, al_o) in zip(joints, names, strict=True):
        Cy = _out_rows(lin, [th_o, al_o])
        Ms.append(np.vstack([Cy, Cy @ A]))  # [theta, alpha, theta_dot, alpha_dot]
        Kk = np.asarray(stages[k]["K"], float).reshape(-1)
        if Kk.size != 4:
            raise DesignError(f"stage {k}: K has {Kk.size} gains, expected 4 (theta, alpha, rates)")
        Ks.append(Kk)
        r = log.col("reference", k)
        if r is None:
            raise DataError(f"{log.source}: no reference column for joint {k}")
        refs.append(r)
    dt = log.dt
    Ad, Bd = _zoh(A, B, dt)
    T = len(log.t)
    X = np.zeros((T, A.shape[0]))
    U = np.zeros((T, len(joints)))
    x = x0.copy()
    e1 = np.array([1.0, 0, 0, 0])
    for i in range(T):
        X[i] = x
        for j in range(len(joints)):
            U[i, j] = Ks[j] @ (refs[j][i] * e1 - Ms[j] @ x)
        if u_max is not None:
            np.clip(U[i], -u_max, u_max, out=U[i])
        x = Ad @ x + Bd @ U[i]
    out: dict[str, Any] = {"X": X, "U": U}
    for j, (k, (th_o, al_o)) in enumerate(zip(joints, names, strict=True)):
        Cy = _out_rows(lin, [th_o, al_o])
        out[f"theta_{k}" if multi else "theta"] = X @ Cy[0]
        out[f"alpha_{k}" if multi else "alpha"] = X @ Cy[1]
        out[f"u_{k}" if multi else "V"] = U[:, j]
    return out


class _StageController:
    """The profile's per-joint gains as a controller of the nonlinear arm's full state:
    ``u_k = K_k (r_k(t) e1 - [theta_k, alpha_k, theta_k', alpha_k'])`` (limit applied)."""

    def __init__(self, rows: np.ndarray, Ks: list[np.ndarray], refs: list[np.ndarray],
                 x_eq: np.ndarray, dt: float, u_max: float | None):  # fmt: skip
        self.rows, self.Ks, self.refs = rows, Ks, refs
        self.x_eq, self.dt, self.u_max = x_eq, dt, u_max
        self.inputs: tuple[str, ...] = ()
        self.outputs: tuple[str, ...] = ()

    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:
        return None

    def step(self, t: float, x: np.ndarray, r: np.ndarray) -> np.ndarray:
        i = min(int(round(t / self.dt)), len(self.refs[0]) - 1)
        y = self.rows @ (x - self.x_eq)
        u = np.array([K @ (ref[i] * np.array([1.0, 0, 0, 0]) - y[4 * j : 4 * j + 4])
                      for j, (K, ref) in enumerate(zip(self.Ks, self.refs, strict=True))])  # fmt: skip
        if self.u_max is not None:
            np.clip(u, -self.u_max, self.u_max, out=u)
        return u


def _replay_profile_nonlinear(
    system: Any, lin: LinearModel, log: Any, ctl: dict[str, Any], x0: np.ndarray,
    u_max: float | None, h_max: float | None = None,
) -> dict[str, Any]:  # fmt: skip
    """The profile's closed loop on the *nonlinear* arm (``system``: an
    :class:`~flexlink.models.arm.ArmSystem`), sampled at the log's rate with the command
    held, from ``x0`` (the linearised model's deviation state at the first sample)."""
    from ..models.arm_sim import integrate

    joints = log.joints
    stages = {int(st.get("joint", 1)): st for st in ctl.get("stages", [])}
    missing = [k for k in joints if k not in stages]
    if missing:
        raise DesignError(f"the recorded controller has no stage for joint(s) {missing}")
    if len(system.inputs) != len(joints):
        raise DesignError(
            f"the arm has {len(system.inputs)} driven joint(s) ({', '.join(system.inputs)}) "
            f"for a {len(joints)}-joint log"
        )
    if list(lin.states) != system.state_names():
        raise DesignError("the linearised arm's states are not the nonlinear arm's")
    A = as_dense(lin.A)
    rows, Ks, refs = [], [], []
    for k in joints:
        Cy = _out_rows(lin, [f"theta_{k}", f"alpha_{k}"])
        rows.append(np.vstack([Cy, Cy @ A]))
        Kk = np.asarray(stages[k]["K"], float).reshape(-1)
        if Kk.size != 4:
            raise DesignError(f"stage {k}: K has {Kk.size} gains, expected 4 (theta, alpha, rates)")
        Ks.append(Kk)
        r = log.col("reference", k)
        if r is None:
            raise DataError(f"{log.source}: no reference column for joint {k}")
        refs.append(np.asarray(r, float))
    x_eq, _ = system.static_equilibrium()
    dt = log.dt
    t = np.arange(len(log.t)) * dt
    c = _StageController(np.vstack(rows), Ks, refs, x_eq, dt, u_max)
    # one midpoint step per log sample (2 ms) is not enough: the FE's fast modes map near
    # z = -1 there and the sampled alpha-rate feedback drives them unstable (measured on the
    # lab's log: the replay blew up at t = 0.27 s); 1 ms steps follow the exact linear loop
    res = integrate(system, t, np.zeros((t.size, len(joints))), x_eq + x0, controller=c,
                    h_max=h_max or min(dt, 1e-3))  # fmt: skip
    if res.message is not None:
        raise ReplayDiverged(f"the nonlinear replay stopped: {res.message}")
    # theta_k and alpha_k = w_tip_k / L_k are linear in the state: no per-sample kinematics
    y_eq = dict(zip(system.output_names(), system.outputs(x_eq), strict=True))
    free = list(system.free)
    out: dict[str, Any] = {"X": res.x - x_eq, "U": res.u}
    for j, k in enumerate(joints):
        b = system.bodies[k - 1]
        r_th = np.zeros(system.nx)
        it = system.i_theta[k - 1]
        if it in free:
            r_th[free.index(it)] = 1.0
        r_al = np.zeros(system.nx)
        r_al[[free.index(i) for i in system.e_idx[k - 1]]] = np.asarray(b.cw, float) / b.L
        out[f"theta_{k}"] = y_eq[f"theta_{k}"] + (res.x - x_eq) @ r_th
        out[f"alpha_{k}"] = y_eq[f"alpha_{k}"] + (res.x - x_eq) @ r_al
        out[f"u_{k}"] = res.u[:, j]
    return out


def _metrics(t: np.ndarray, th: np.ndarray, al: np.ndarray, u: np.ndarray, target: float):  # noqa: ANN202
    return step_metrics_of(t - t[0], th, al, u, target)


def compare_log(
    log: Any,
    lin: LinearModel,
    *,
    controller: Any = None,
    target: float | None = None,
    input_kind: str | None = None,
    u_max: float | None = None,
    closed_loop: bool | None = None,
    nonlinear: Any = None,
) -> dict[str, Any]:
    """Replay a log through ``lin`` from the log's own state; metrics, steps, fits, traces.

    Parameters
    ----------
    controller : StateFeedback or dict, optional
        A flexlink controller on ``lin``'s states, or a profile's recorded controller
        (``{"stages": [{"joint", "K", ...}]}``). None: open-loop replay.
    target : float, optional
        Target (rad) of a log without a reference column.
    input_kind : str, optional
        ``voltage``, ``current`` or ``torque``; default the log's (its profile), else voltage.
    u_max : float, optional
        Actuator limit (V or A, the input kind's unit) applied in the replay.
    nonlinear : ArmSystem, optional
        The nonlinear arm ``lin`` linearises: a multi-joint log's profile controller is then
        closed around it (implicit midpoint, one step per log sample, command held) instead
        of around ``lin``; ``replay`` in the result says which.

    Raises
    ------
    DataError
        An open-loop replay of a closed-loop log or the reverse, an input-kind mismatch, a
        log without a reference and without ``target``.
    """
    kind = input_kind or log_input_kind(log)
    if kind not in INPUT_KINDS:
        raise DataError(f"input kind {kind!r}: one of {', '.join(INPUT_KINDS)}")
    mkind = model_input_kind(lin)
    if mkind != kind:
        raise DataError(
            f"{log.source}: the log's input is {kind} ({_UNIT[kind]}) but model {lin.name!r} is "
            f"driven by {mkind} ({_UNIT[mkind]}, input {lin.inputs[0]!r}); use a model with a "
            f"{kind} input or give --input-kind"
        )
    closed = controller is not None
    why = _closed_loop_reason(log)
    if not closed and why is not None:
        raise DataError(
            f"{log.source}: an open-loop replay of a closed-loop log ({why}): the logged input "
            "was computed from the rig's state, so replaying it open loop drifts away from the "
            "log; give the controller (--closed-loop or controller options)"
        )
    multi = bool(getattr(log, "multi_joint", False))
    joints = log.joints if multi else [1]
    has_ref = all(log.col("reference", k) is not None for k in joints)
    if closed and not has_ref:
        raise DataError(
            f"{log.source}: a closed-loop replay needs the logged reference, and the log has no "
            "'reference' column (it looks open loop: replay its input without a controller)"
        )
    if not has_ref and target is None and (log.meta or {}).get("target_deg") is None:
        raise DataError(
            f"{log.source}: no 'reference' column: give --target DEG (the step's target) to "
            "score the step; the final angle is not taken as the target"
        )
    t = log.t - log.t[0]
    x0, x0_info = initial_state(lin, log)
    if closed and isinstance(controller, dict) and nonlinear is not None and multi:
        sim = _replay_profile_nonlinear(nonlinear, lin, log, controller, x0, u_max)
    elif closed and isinstance(controller, dict):
        sim = _replay_profile_controller(lin, log, controller, x0, u_max)
    elif multi:
        raise DataError(
            f"{log.source}: a multi-joint log is replayed closed loop with the controller its "
            "profile recorded (--closed-loop)"
        )  # fmt: skip
    else:
        u_log = log.columns.get(_INPUT_COLUMN[kind])
        if not closed and u_log is None:
            raise DataError(
                f"{log.source}: open-loop replay needs the logged input column "
                f"{_INPUT_COLUMN[kind]!r} ({kind})"
            )
        sim = replay(lin, t, u_log, controller=controller if closed else None,
                     reference=log.columns.get("reference"), x0=x0, u_max=u_max)  # fmt: skip
    _check_finite(sim, t)
    out: dict[str, Any] = {"log": log.source, "model": lin.name,
                           "mode": "closed-loop" if closed else "open-loop"}  # fmt: skip
    fit: dict[str, float] = {}
    steps: list[dict[str, Any]] = []
    metrics: dict[str, Any] = {}
    for k in joints:
        sfx = f"_{k}" if multi else ""
        th, al = log.col("theta", k), log.col("alpha", k)
        sth, sal = sim[f"theta{sfx}"], sim[f"alpha{sfx}"]
        su = sim[f"u{sfx}"] if multi else sim["V"]
        _check_bounded(f"theta{sfx}", th, sth, t)
        fit[f"theta{sfx}"] = nrmse_fit(th, sth)
        fit[f"alpha{sfx}"] = nrmse_fit(al, sal)
        ulog = log.col("current" if kind == "current" else "applied_voltage", k)
        ulog = ulog if ulog is not None else np.full_like(t, np.nan)
        ref = log.col("reference", k)
        if target is not None:
            tgt = float(target)
        elif (log.meta or {}).get("target_deg") is not None and not multi:
            tgt = math.radians(float(log.meta["target_deg"]))
        else:
            tgt = float(ref[-1])
        jsteps = split_steps(log.t, ref) if ref is not None else []
        for i0, i1, r0, r1 in jsteps:
            if i1 - i0 < 3:
                continue
            sl = slice(i0, i1)
            steps.append({
                **({"joint": k} if multi else {}),
                "t_start": float(log.t[i0]), "t_end": float(log.t[i1 - 1]),
                "from_deg": math.degrees(r0), "target_deg": math.degrees(r1),
                "experiment": _metrics(t[sl], th[sl], al[sl], ulog[sl], r1),
                "model": _metrics(t[sl], sth[sl], sal[sl], su[sl], r1),
                "fit": {"theta": nrmse_fit(th[sl], sth[sl]), "alpha": nrmse_fit(al[sl], sal[sl])},
            })  # fmt: skip
        if len(jsteps) > 1:  # today's keys: the first step of a multi-step log
            i0, i1, _, tgt = jsteps[0]
            sl = slice(i0, i1)
        else:
            sl = slice(0, len(t))
        m = {"experiment": _metrics(t[sl], th[sl], al[sl], ulog[sl], tgt),
             "model": _metrics(t[sl], sth[sl], sal[sl], su[sl], tgt), "target_deg": math.degrees(tgt)}  # fmt: skip
        metrics[f"theta{sfx}" if multi else "theta"] = m
    if multi:
        out["target_deg"] = {k: v["target_deg"] for k, v in metrics.items()}
        out["metrics"] = {
            "experiment": {k: v["experiment"] for k, v in metrics.items()},
            "model": {k: v["model"] for k, v in metrics.items()},
        }
    else:
        m = metrics["theta"]
        out["target_deg"] = m["target_deg"]
        out["metrics"] = {"experiment": m["experiment"], "model": m["model"]}
        # the names scripts read before the fit got its per-output keys
        fit["theta_nrmse_pct"] = fit["theta"]
        fit["alpha_nrmse_pct"] = fit["alpha"]
    out["fit"] = fit
    out["steps"] = steps
    out["input_kind"] = kind
    out["u_max"] = u_max
    out["replay"] = "nonlinear" if "U" in sim and nonlinear is not None and multi else "linear"
    out["initial_state"] = x0_info["measured"]
    out["initial_state_residual"] = x0_info["residual"]
    out["_sim"] = sim
    out["_t"] = t
    return out


def plot_compare(result: dict[str, Any], log: Any, path: str) -> None:
    """Overlay of θ, α (degrees) and the input: experiment grey, model black (Figs. 4.5-4.7).

    The format follows the suffix (png, pdf, svg).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ext = path.rsplit(".", 1)[-1].lower() if "." in path else ""
    if ext not in ("png", "pdf", "svg"):
        raise DataError(f"--plot {path}: choose a .png, .pdf or .svg file")
    t = result["_t"]
    sim = result["_sim"]
    multi = bool(getattr(log, "multi_joint", False))
    joints = log.joints if multi else [1]
    kind = result.get("input_kind", "voltage")
    unit = _UNIT.get(kind, "V")
    fig, ax = plt.subplots(3, len(joints), figsize=(7 * len(joints), 8), sharex=True,
                           squeeze=False)  # fmt: skip
    for j, k in enumerate(joints):
        sfx = f"_{k}" if multi else ""
        a = ax[:, j]
        a[0].plot(t, np.degrees(log.col("theta", k)), color="0.6", lw=2, label="experiment")
        a[0].plot(t, np.degrees(sim[f"theta{sfx}"]), "k", lw=1, label=f"model ({result['model']})")
        ref = log.col("reference", k)
        if ref is not None:
            a[0].plot(t, np.degrees(ref), "k:", lw=0.8, label="reference")
        a[0].set_ylabel(f"hub angle θ{sfx} (deg)")
        a[0].legend(loc="best", fontsize=8)
        a[1].plot(t, np.degrees(log.col("alpha", k)), color="0.6", lw=2)
        a[1].plot(t, np.degrees(sim[f"alpha{sfx}"]), "k", lw=1)
        a[1].set_ylabel(f"tip deflection α{sfx} (deg)")
        ulog = log.col("current" if kind == "current" else "applied_voltage", k)
        if ulog is not None:
            a[2].plot(t, ulog, color="0.6", lw=2)
        a[2].plot(t, sim[f"u{sfx}"] if multi else sim["V"], "k", lw=1)
        if result.get("u_max"):
            for s in (1, -1):
                a[2].axhline(s * result["u_max"], color="k", ls="--", lw=0.7)
        a[2].set_ylabel(f"{kind} ({unit})")
        a[2].set_xlabel("time (s)")
        f = result["fit"]
        a[0].set_title(f"{result['mode']}: fit θ{sfx} {f[f'theta{sfx}']:.1f} %, "
                       f"α{sfx} {f[f'alpha{sfx}']:.1f} %")  # fmt: skip
    fig.tight_layout()
    from .._io import atomic_write

    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100, format=ext), suffix="." + ext)
    finally:
        plt.close(fig)
