"""The PID family on the hub angle, with optional strain-gauge (tip-deflection) feedback.

The law (continuous, sampled at ``rate_hz`` on the rig)::

    u = kp e + ki ∫e dt − kd θ̇_f − k_alpha α,      e = θ_ref − θ,
    θ̇_f = ω_f (θ − w),   dw/dt = ω_f (θ − w),        ω_f = 2π · derivative_filter_hz

so ``θ̇_f`` is the hub rate through a first-order low-pass filter (a "dirty"
derivative of the encoder angle; the derivative acts on the measurement, not on the
error, so a step of the reference gives no derivative kick). Forms:

- ``"pd"``: collocated PD on the hub angle (``ki = 0``, ``k_alpha = 0``);
- ``"pd-alpha"``: PD plus strain-gauge feedback (``ki = 0``, non-collocated);
- ``"pid"`` and ``"pid-alpha"``: with integral action and anti-windup.

Sampled implementation (period ``T = 1/rate_hz``; the zero-order-hold equivalent of the
continuous law, which is what :meth:`PID.linear_controller` ``.discretize(T)`` gives)::

    u_k = kp e_k + ki z_k − kd ω_f (θ_k − w_k) − k_alpha α_k
    w_{k+1} = a w_k + (1 − a) θ_k,   a = exp(−ω_f T)
    z_{k+1} = z_k + T e_k            (frozen while saturated in the direction of e: anti-windup)

Anti-windup is conditional integration (clamping) at ``|u| ≥ u_max``: the integrator
stops when the command is saturated and the error would drive it further out.

:func:`tune_pid` chooses the gains against :class:`~flexlink.control.specs.Specs`
(Table 5.1 by default) by the same seeded search as :func:`~flexlink.control.auto.auto_design`
(Sobol design in log-gain space, then shrinking Gaussian refinement), every candidate
simulated exactly as the sampled loop (discrete closed loop at the controller's period).

Examples
--------
>>> from flexlink.models.registry import load_model
>>> lin = load_model("lumped").linearize().dense()
>>> c = PID(kp=5.0, kd=0.5, k_alpha=-10.0, theta="theta", alpha="alpha")
>>> c.form, c.inputs, c.dt
('pd-alpha', ('theta', 'alpha'), 0.001)
>>> bool(max(c.closed_loop_eigenvalues(lin).real) < 0)
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.linear import LinearModel, as_dense
from ..errors import DesignError
from ..sim.controller import Controller
from .specs import Specs, SpecTable

__all__ = ["PID", "PIDTuning", "tune_pid", "PID_FORMS"]

#: forms searched by :func:`tune_pid` (``"auto"`` tries them in this order)
PID_FORMS: tuple[str, ...] = ("pd", "pd-alpha", "pid", "pid-alpha")


class PID(Controller):
    """The PID-family law of the module docstring as a discrete-time controller.

    Parameters
    ----------
    kp, ki, kd, k_alpha : float
        Gains (V/rad, V/(rad s), V s/rad, V/rad).
    derivative_filter_hz : float, default 50
        Corner of the first-order filter on the hub rate, Hz.
    rate_hz : float, default 1000
        Sample rate (the rig's), Hz.
    u_max : float or None
        Actuator limit for the anti-windup (``None``: no anti-windup needed).
    theta, alpha : str
        Names of the measured hub angle and tip deflection (plant outputs).
    """

    references = ("theta",)

    def __init__(
        self,
        kp: float,
        kd: float = 0.0,
        ki: float = 0.0,
        k_alpha: float = 0.0,
        *,
        derivative_filter_hz: float = 50.0,
        rate_hz: float = 1000.0,
        u_max: float | None = None,
        theta: str = "theta",
        alpha: str | None = "alpha",
        output: str = "V",
    ) -> None:
        for nm, v in (("kp", kp), ("kd", kd), ("ki", ki), ("k_alpha", k_alpha)):
            if not (isinstance(v, int | float) and math.isfinite(v)):
                raise DesignError(f"PID gain {nm} must be a finite number, got {v!r}")
        for nm, v in (("derivative_filter_hz", derivative_filter_hz), ("rate_hz", rate_hz)):
            if not (math.isfinite(v) and v > 0):
                raise DesignError(f"PID {nm} must be > 0, got {v!r}")
        if derivative_filter_hz >= rate_hz / 2:
            raise DesignError(
                f"derivative_filter_hz = {derivative_filter_hz:g} Hz must be below the Nyquist "
                f"frequency {rate_hz / 2:g} Hz"
            )
        if u_max is not None and not (math.isfinite(u_max) and u_max > 0):
            raise DesignError(f"PID u_max must be > 0, got {u_max!r}")
        if k_alpha and alpha is None:
            raise DesignError("k_alpha != 0 needs a tip-deflection measurement")
        self.kp, self.kd, self.ki, self.k_alpha = float(kp), float(kd), float(ki), float(k_alpha)
        self.derivative_filter_hz = float(derivative_filter_hz)
        self.rate_hz = float(rate_hz)
        self.u_max = None if u_max is None else float(u_max)
        self.theta_name, self.alpha_name = theta, alpha
        self.inputs = (theta,) if alpha is None else (theta, alpha)
        self.references = (theta,)
        self.outputs = (output,)
        self.dt = 1.0 / self.rate_hz
        self.kind = "pid"
        self._w = 0.0
        self._z = 0.0

    @property
    def form(self) -> str:
        base = "pid" if self.ki else "pd"
        return f"{base}-alpha" if self.k_alpha else base

    @property
    def omega_f(self) -> float:
        return 2.0 * math.pi * self.derivative_filter_hz

    def gains(self) -> dict[str, float]:
        """The ``"pid"`` object of ``flexlink design --pid --json``."""
        return {
            "kp": self.kp,
            "ki": self.ki,
            "kd": self.kd,
            "k_alpha": self.k_alpha,
            "derivative_filter_hz": self.derivative_filter_hz,
            "rate_hz": self.rate_hz,
        }

    # -- the Controller contract ------------------------------------------------------
    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:
        self._w = float(np.asarray(y0, float).ravel()[0])  # no derivative kick at t = 0
        self._z = 0.0

    def step(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        y = np.asarray(y, float).ravel()
        th = y[0]
        al = y[1] if self.alpha_name is not None else 0.0
        e = float(np.asarray(r, float).ravel()[0]) - th
        rate = self.omega_f * (th - self._w)
        u = self.kp * e + self.ki * self._z - self.kd * rate - self.k_alpha * al
        a = math.exp(-self.omega_f * self.dt)
        self._w = a * self._w + (1.0 - a) * th
        if self.ki:
            saturated = self.u_max is not None and abs(u) >= self.u_max and u * e > 0
            if not saturated:
                self._z += self.dt * e
        return np.array([u])

    def assumptions(self) -> dict[str, Any]:
        return {
            "feedback": "output",
            "sensors": [f"{self.theta_name} (hub encoder)"]
            + ([f"{self.alpha_name} (strain gauge)"] if self.k_alpha else []),
            "estimator": f"first-order filtered derivative of the hub angle at "
            f"{self.derivative_filter_hz:g} Hz",
            "anti_windup": "conditional integration at u_max"
            if self.ki
            else "none (no integrator)",
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "form": self.form,
            "dt": self.dt,
            "pid": self.gains(),
            "u_max": self.u_max,
            "inputs": list(self.inputs),
            "assumptions": self.assumptions(),
        }

    # -- linear views -----------------------------------------------------------------
    def linear_controller(self, plant: LinearModel) -> Any:
        """The continuous law as a :class:`flexlink.sim.closed_loop.LinearController` on ``plant``.

        States: the derivative filter ``w`` and (if ``ki != 0``) the integral ``z``.
        Saturation and anti-windup are not part of this linear view.
        """
        from ..sim.closed_loop import LinearController

        p = plant.n_outputs
        ith = _output_index(plant, self.theta_name)
        ia = _output_index(plant, self.alpha_name) if self.k_alpha else None
        wf = self.omega_f
        use_i = bool(self.ki)
        nc = 2 if use_i else 1
        A = np.zeros((nc, nc))
        A[0, 0] = -wf
        B_y = np.zeros((nc, p))
        B_y[0, ith] = wf
        B_r = np.zeros((nc, 1))
        C = np.zeros((1, nc))
        C[0, 0] = self.kd * wf
        if use_i:
            B_y[1, ith] = -1.0
            B_r[1, 0] = 1.0
            C[0, 1] = self.ki
        D_y = np.zeros((1, p))
        D_y[0, ith] = -self.kp - self.kd * wf
        if ia is not None:
            D_y[0, ia] -= self.k_alpha
        return LinearController(
            n_ref=1,
            n_x=plant.n_states,
            n_y=p,
            n_u=plant.n_inputs,
            A=A,
            B_r=B_r,
            B_y=B_y,
            C=C,
            D_r=[[self.kp]],
            D_y=D_y,
            state_names=["w"] + (["z"] if use_i else []),
        )

    def closed_loop_eigenvalues(self, plant: LinearModel) -> np.ndarray:
        """Eigenvalues of the continuous closed loop (plant states, then ``w``, ``z``)."""
        from ..sim.closed_loop import closed_loop_matrices

        Acl, *_ = closed_loop_matrices(plant, self.linear_controller(plant))
        ev = np.linalg.eigvals(Acl)
        return ev[np.lexsort((ev.imag, ev.real))]


def _output_index(plant: LinearModel, name: str | None) -> int:
    if name is None or name not in plant.outputs:
        raise DesignError(f"model {plant.name!r} has no output {name!r} (outputs: {plant.outputs})")
    return plant.outputs.index(name)


# -- automatic tuning -----------------------------------------------------------------------
@dataclass
class PIDTuning:
    """Result of :func:`tune_pid`: the controller, its metrics and the spec table."""

    controller: PID
    metrics: dict[str, float]
    specs: SpecTable
    feasible: bool
    form: str
    evaluations: int
    margin: float
    poles: np.ndarray
    tried: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "pid": self.controller.gains(),
            "form": self.form,
            "metrics": dict(self.metrics),
            "specs": self.specs.to_dict(),
            "feasible": self.feasible,
            "evaluations": self.evaluations,
            "margin": self.margin,
            "closed_loop_eigenvalues": [[float(p.real), float(p.imag)] for p in self.poles],
            "tried": list(self.tried),
        }


def _discrete_loop(
    plant: LinearModel, gains: np.ndarray, wf: float, T: float, ith: int, ia: int | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Batched discrete closed loops of the sampled law (plant ZOH at ``T``).

    ``gains``: (B, 4) = kp, ki, kd, k_alpha. Returns ``(Acl, bcl, ccl_u, dcl_u)`` with
    state ``[x; w; z]`` and ``u = ccl_u @ X + dcl_u r``.
    """
    from ..sim.linear import discretize

    A, B = as_dense(plant.A), as_dense(plant.B)
    C = as_dense(plant.C)
    Phi, G = (np.asarray(a) for a in discretize(A, B, T))
    n = A.shape[0]
    nb = gains.shape[0]
    kp, ki, kd, ka = gains.T
    a = math.exp(-wf * T)
    cth = C[ith]
    cal = C[ia] if ia is not None else np.zeros(n)
    # u = kp (r - th) + ki z - kd wf (th - w) - ka al
    Ku_x = -(kp + kd * wf)[:, None] * cth[None, :] - ka[:, None] * cal[None, :]  # (B, n)
    Ku_w = kd * wf
    Ku_z = ki
    Ku_r = kp
    N = n + 2
    Acl = np.zeros((nb, N, N))
    Acl[:, :n, :n] = Phi[None] + G[None, :, 0:1] * Ku_x[:, None, :]
    Acl[:, :n, n] = G[None, :, 0] * Ku_w[:, None]
    Acl[:, :n, n + 1] = G[None, :, 0] * Ku_z[:, None]
    Acl[:, n, :n] = (1 - a) * cth
    Acl[:, n, n] = a
    Acl[:, n + 1, :n] = -T * cth
    Acl[:, n + 1, n + 1] = 1.0
    bcl = np.zeros((nb, N))
    bcl[:, :n] = G[None, :, 0] * Ku_r[:, None]
    bcl[:, n + 1] = T
    cu = np.zeros((nb, N))
    cu[:, :n] = Ku_x
    cu[:, n] = Ku_w
    cu[:, n + 1] = Ku_z
    return Acl, bcl, cu, Ku_r


def _batch_metrics(
    plant: LinearModel,
    gains: np.ndarray,
    wf: float,
    T: float,
    target: float,
    t_end: float,
    ith: int,
    ia: int | None,
) -> dict[str, np.ndarray]:
    """Step metrics of many sampled PID loops at once (grid = controller period)."""
    from ..metrics import step_metrics_batch

    Acl, bcl, cu, du = _discrete_loop(plant, gains, wf, T, ith, ia)
    C = as_dense(plant.C)
    n = plant.n_states
    steps = int(round(t_end / T))
    nb, N = bcl.shape
    X = np.zeros((nb, N))
    TH = np.empty((nb, steps + 1))
    AL = np.empty((nb, steps + 1))
    U = np.empty((nb, steps + 1))
    b = bcl * target
    for k in range(steps + 1):
        TH[:, k] = X[:, :n] @ C[ith]
        AL[:, k] = X[:, :n] @ C[ia] if ia is not None else 0.0
        U[:, k] = np.einsum("bi,bi->b", cu, X) + du * target
        X = np.einsum("bij,bj->bi", Acl, X) + b
        if not np.all(np.isfinite(X)):
            X = np.nan_to_num(X, nan=1e30, posinf=1e30, neginf=-1e30)
    t = np.arange(steps + 1) * T
    bad = ~np.isfinite(TH).all(axis=1) | (np.abs(TH).max(axis=1) > 1e6)
    TH[bad] = np.nan
    return step_metrics_batch(t, TH, target=target, alpha=AL, u=U)


def _score(md: dict[str, float], tight: Specs) -> tuple[bool, float]:
    t2 = tight.check(md)
    if t2.passed:
        return True, float(md["settling_time"])
    viol = sum(
        (min(-r.margin, 1e3) if math.isfinite(r.margin) else 1e3) for r in t2.rows if not r.passed
    )
    return False, 1e3 + viol


_LO = {"kp": -1.0, "ki": -2.0, "kd": -3.0}
_HI = {"kp": 1.5, "ki": 2.0, "kd": 0.5}
_KA = 60.0  # |k_alpha| search range, V/rad


def _search_form(
    plant: LinearModel,
    form: str,
    specs: Specs,
    tight: Specs,
    *,
    wf: float,
    T: float,
    target: float,
    t_end: float,
    ith: int,
    ia: int | None,
    seed: int,
    n_initial: int,
    n_rounds: int,
    n_per_round: int,
) -> tuple[np.ndarray, dict[str, float], bool, float, int]:
    from scipy.stats import qmc

    from ..metrics import METRIC_KEYS

    names = ["kp", "kd"] + (["ki"] if form.startswith("pid") else [])
    use_a = form.endswith("alpha")
    d = len(names) + (1 if use_a else 0)
    lo = np.array([_LO[k] for k in names] + ([-_KA] if use_a else []))
    hi = np.array([_HI[k] for k in names] + ([_KA] if use_a else []))

    def to_gains(Z: np.ndarray) -> np.ndarray:
        g = np.zeros((Z.shape[0], 4))
        for j, nm in enumerate(names):
            g[:, {"kp": 0, "ki": 1, "kd": 2}[nm]] = 10.0 ** Z[:, j]
        if use_a:
            g[:, 3] = Z[:, -1]
        return g

    def evaluate(Z: np.ndarray) -> list[tuple[float, bool, np.ndarray, dict[str, float]]]:
        g = to_gains(Z)
        M = _batch_metrics(plant, g, wf, T, target, t_end, ith, ia)
        out = []
        for b in range(Z.shape[0]):
            md = {k: float(M[k][b]) for k in METRIC_KEYS}
            if not np.isfinite(md["final_value"]):
                continue
            ok, s = _score(md, tight)
            out.append((s, ok, Z[b].copy(), md))
        return out

    sob = qmc.Sobol(d, scramble=True, seed=seed)
    Z0 = lo + (hi - lo) * sob.random_base2(int(math.ceil(math.log2(n_initial))))[:n_initial]
    res = evaluate(Z0)
    evals = Z0.shape[0]
    rng = np.random.default_rng(seed)
    sigma = 0.3 * (hi - lo)
    for _ in range(n_rounds):
        if not res:
            break
        res.sort(key=lambda r: r[0])
        elite = [r[2] for r in res[:4]]
        Z = np.array(
            [
                np.clip(elite[k % len(elite)] + sigma * rng.standard_normal(d), lo, hi)
                for k in range(n_per_round)
            ]
        )
        res.extend(evaluate(Z))
        evals += n_per_round
        sigma = sigma * 0.6
    if not res:
        raise DesignError(f"tune_pid: no {form} candidate gave a bounded response")
    res.sort(key=lambda r: r[0])
    s, ok, z, md = res[0]
    return to_gains(z[None])[0], md, ok, s, evals


def tune_pid(
    plant: LinearModel,
    specs: Specs | None = None,
    *,
    form: str = "auto",
    margin: float = 0.05,
    target_deg: float = 80.0,
    t_end: float = 3.0,
    derivative_filter_hz: float = 50.0,
    rate_hz: float = 1000.0,
    u_max: float | None = None,
    seed: int = 0,
    n_initial: int = 128,
    n_rounds: int = 8,
    n_per_round: int = 48,
) -> PIDTuning:
    """Choose PID-family gains that meet ``specs`` (Table 5.1 by default) with ``margin``.

    Parameters
    ----------
    plant : LinearModel
        Single-input model with a hub-angle output (and a tip-deflection output for the
        ``-alpha`` forms).
    form : {"auto", "pd", "pd-alpha", "pid", "pid-alpha"}
        ``"auto"`` tries ``pd``, ``pd-alpha``, ``pid-alpha`` in that order and returns
        the first that meets the tightened specs (the simplest controller that does),
        else the best found.
    margin : float, default 0.05
        Relative margin required on every spec.
    target_deg, t_end : float
        The evaluation step (the sampled loop, grid = controller period).
    derivative_filter_hz, rate_hz, u_max : float
        Fixed parts of the law (see :class:`PID`).
    seed, n_initial, n_rounds, n_per_round : int
        The seeded search and its budget per form.

    Returns
    -------
    PIDTuning
        ``feasible`` is ``False`` when no candidate met the tightened specs; the best
        candidate is still returned with its spec table (the CLI then exits 1).
    """
    from .simulate import deflection_output, hub_output

    specs = specs or Specs()
    tight = specs.tightened(margin)
    plant = plant.dense()
    if plant.n_inputs != 1:
        raise DesignError("tune_pid supports single-input plants")
    forms = ["pd", "pd-alpha", "pid-alpha"] if form == "auto" else [form]
    for f in forms:
        if f not in PID_FORMS:
            raise DesignError(f"PID form must be 'auto' or one of {PID_FORMS}, got {f!r}")
    th = hub_output(plant)
    al = deflection_output(plant)
    ith = plant.outputs.index(th)
    ia = plant.outputs.index(al) if al else None
    if ia is None and any(f.endswith("alpha") for f in forms):
        if form != "auto":
            raise DesignError(f"form {form!r} needs a tip-deflection output")
        forms = ["pd", "pid"]
    wf = 2 * math.pi * derivative_filter_hz
    T = 1.0 / rate_hz
    target = math.radians(target_deg)
    tried = []
    best = None
    evals = 0
    for f in forms:
        g, md, ok, s, ne = _search_form(
            plant,
            f,
            specs,
            tight,
            wf=wf,
            T=T,
            target=target,
            t_end=t_end,
            ith=ith,
            ia=ia,
            seed=seed,
            n_initial=n_initial,
            n_rounds=n_rounds,
            n_per_round=n_per_round,
        )
        evals += ne
        tried.append({"form": f, "feasible": ok, "score": s})
        if best is None or s < best[3]:
            best = (f, g, md, s, ok)
        if ok:
            best = (f, g, md, s, ok)
            break
    assert best is not None
    f, g, md, s, ok = best
    c = PID(
        kp=float(g[0]),
        ki=float(g[1]),
        kd=float(g[2]),
        k_alpha=float(g[3]),
        derivative_filter_hz=derivative_filter_hz,
        rate_hz=rate_hz,
        u_max=u_max if u_max is not None else specs.peak_voltage,
        theta=th,
        alpha=al,
    )
    return PIDTuning(
        controller=c,
        metrics=md,
        specs=specs.check(md),
        feasible=bool(ok),
        form=f,
        evaluations=evals,
        margin=margin,
        poles=c.closed_loop_eigenvalues(plant),
        tried=tried,
    )
