"""H∞ and H2 mixed-sensitivity designs (python-control ``hinfsyn``/``h2syn`` on slycot).

The controller reads the hub-angle error ``e = θ_ref − θ`` and the strain-gauge
deflection ``α`` and drives the voltage; the generalized plant weights

.. code-block:: text

    z₁ = W₁(s) e,      W₁(s) = (s/M + ω_b) / (s + ω_b A)     (sensitivity: tracking)
    z₂ = w_u u                                               (control effort)
    z₃ = w_α α                                               (tip deflection)
    y  = [e; α + ε n]                                        (measurements; n: gauge noise)
    u_plant = u + w_d d                                      (d: input disturbance)

with exogenous inputs ``w = [θ_ref, n, d]``. The input disturbance makes the hub's
integrator mode reachable from ``w`` (hinfsyn's rank condition on ``[A − jωI, B₁]``
fails without it on a free hub). Defaults (all options):

============  ==============================  =========================================
weight        default                         meaning
============  ==============================  =========================================
``M``         2                               peak of the sensitivity |S| allowed
``ω_b``       4 / settling-time limit rad/s   sensitivity bandwidth (1 s → 4 rad/s)
``A``         1e-3                            low-frequency error bound (0.1 %)
``w_u``       1.5 / V_max                     voltage weight (V⁻¹)
``w_α``       1 / α_max (rad⁻¹)               deflection weight (10°: 5.73 rad⁻¹)
``ε``         1e-3                            gauge-noise level (regularises D21)
``w_d``       0.1                             input-disturbance level, V
============  ==============================  =========================================

For H2 the sensitivity weight is made strictly proper (``W₁ = ω_b / (s + ω_b A)``),
since ``h2syn`` needs ``D11 = 0``. The continuous controller is reduced by balanced
truncation to ``order`` states when asked (``control.balred``) and discretised at the
controller rate (Tustin), then runs as a
:class:`~flexlink.sim.controller.Controller` sample by sample.

Examples
--------
>>> from flexlink.models.registry import load_model
>>> lin = load_model("lumped").linearize().dense()
>>> d = hinf(lin)
>>> d.kind, d.controller.order <= 5, bool(d.gamma > 0)
('hinf', True, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.linear import LinearModel, as_dense
from ..errors import DesignError
from ._sampled import DiscreteLTI

__all__ = ["HinfWeights", "HinfDesign", "hinf", "h2", "generalized_plant"]


@dataclass(frozen=True)
class HinfWeights:
    """Mixed-sensitivity weights (see the module docstring; ``None``: the default)."""

    M: float = 2.0
    wb: float | None = None
    A: float = 1e-3
    wu: float | None = None
    walpha: float | None = None
    eps: float = 1e-3
    wd: float = 0.1

    def resolved(self, settling_time: float, vmax: float, alpha_max: float) -> dict[str, float]:
        d = {
            "M": self.M,
            "wb": 4.0 / settling_time if self.wb is None else self.wb,
            "A": self.A,
            "wu": 1.5 / vmax if self.wu is None else self.wu,
            "walpha": 1.0 / alpha_max if self.walpha is None else self.walpha,
            "eps": self.eps,
            "wd": self.wd,
        }
        for k, v in d.items():
            if not (math.isfinite(v) and v > 0):
                raise DesignError(f"H-infinity weight {k} must be > 0, got {v!r}")
        return d


def generalized_plant(plant: LinearModel, w: dict[str, float], *, h2: bool = False) -> Any:
    """The generalized plant ``P`` (python-control ``StateSpace``): inputs ``[r, n, d, u]``,
    outputs ``[z₁, z₂, z₃, e, α_meas]``."""
    import control

    from .simulate import deflection_output, hub_output

    A, B = as_dense(plant.A), as_dense(plant.B)
    C = as_dense(plant.C)
    n = A.shape[0]
    a_name = deflection_output(plant)
    if a_name is None:
        raise DesignError(f"model {plant.name!r} has no tip-deflection output for the H-inf design")
    ct = C[plant.outputs.index(hub_output(plant))]
    ca = C[plant.outputs.index(a_name)]
    a = w["wb"] * w["A"]
    cw = w["wb"] - (0.0 if h2 else a / w["M"])
    dw = 0.0 if h2 else 1.0 / w["M"]
    N = n + 1
    Ap = np.zeros((N, N))
    Ap[:n, :n] = A
    Ap[n, :n] = -ct
    Ap[n, n] = -a
    Bp = np.zeros((N, 4))  # r, n, d, u
    Bp[:n, 2] = w["wd"] * B[:, 0]
    Bp[:n, 3] = B[:, 0]
    Bp[n, 0] = 1.0
    Cp = np.zeros((5, N))
    Dp = np.zeros((5, 4))
    Cp[0, :n] = -dw * ct
    Cp[0, n] = cw
    Dp[0, 0] = dw
    Dp[1, 3] = w["wu"]
    Cp[2, :n] = w["walpha"] * ca
    Cp[3, :n] = -ct
    Dp[3, 0] = 1.0
    Cp[4, :n] = ca
    Dp[4, 1] = w["eps"]
    return control.ss(Ap, Bp, Cp, Dp)


@dataclass
class HinfDesign:
    """Result of :func:`hinf` / :func:`h2`.

    Attributes
    ----------
    controller : DiscreteLTI
        The sampled controller (inputs ``[r; θ; α]``).
    K : control.StateSpace
        The continuous controller (inputs ``[e, α]``), after any reduction.
    K_full : control.StateSpace
        The controller as synthesised.
    gamma : float
        H∞: the bound the controller was synthesised for, ``1 %`` above the optimal
        ``info["gamma_optimal"]`` (the weighted closed loop's H∞ norm is below it); H2:
        the H2 norm of the weighted closed loop of the full controller.
    P : control.StateSpace
        The generalized plant.
    weights : dict
    kind : {"hinf", "h2"}
    """

    controller: DiscreteLTI
    K: Any
    K_full: Any
    gamma: float
    P: Any
    weights: dict[str, float]
    kind: str
    info: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "gamma": self.gamma,
            **self.info,
            "weights": dict(self.weights),
            "order_full": int(self.K_full.nstates),
            "order": int(self.K.nstates),
            "rate_hz": 1.0 / self.controller.dt,
        }


class _SampledLTI(DiscreteLTI):
    """The discretised mixed-sensitivity controller with its assumptions."""

    def assumptions(self) -> dict[str, Any]:
        return {
            "feedback": "output",
            "sensors": [f"{self.inputs[0]} (hub encoder)", f"{self.inputs[1]} (strain gauge)"],
            "estimator": f"none (dynamic output feedback of order {self.order})",
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "dt": self.dt,
            "order": self.order,
            "inputs": ["r", *self.inputs],
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "C": self.C.tolist(),
            "D": self.D.tolist(),
            "assumptions": self.assumptions(),
        }


def _design(
    plant: LinearModel,
    *,
    kind: str,
    weights: HinfWeights | None,
    order: int | None,
    rate_hz: float,
    settling_time: float,
    vmax: float,
    alpha_max_deg: float,
) -> HinfDesign:
    import control

    from .simulate import deflection_output, hub_output

    plant = plant.dense()
    if plant.n_inputs != 1:
        raise DesignError(f"{kind} supports single-input plants")
    w = (weights or HinfWeights()).resolved(settling_time, vmax, math.radians(alpha_max_deg))
    P = generalized_plant(plant, w, h2=(kind == "h2"))
    info: dict[str, Any] = {}
    try:
        if kind == "hinf":
            _K, _CL, gam_opt, _rcond = control.hinfsyn(P, 2, 1)
            # the controller at the optimum is ill-conditioned (a pole near -5e8 rad/s and,
            # depending on the machine's rounding, an unstable closed loop): the controller
            # of a bound HINF_SUBOPTIMAL above it instead (SB10AD, no gamma iteration)
            gam = (1.0 + HINF_SUBOPTIMAL) * float(gam_opt)
            K = _hinf_controller(P, gam)
            info["gamma_optimal"] = float(gam_opt)
        else:
            K = control.h2syn(P, 2, 1)
            gam = float("nan")
    except Exception as exc:  # slycot raises SlycotArithmeticError / ValueError
        raise DesignError(f"{kind} synthesis failed for these weights: {exc}") from exc
    K_full = K
    CLf = P.lft(K_full)
    worst = float(np.max(np.linalg.eigvals(np.asarray(CLf.A, float)).real))
    if not worst < 0:
        raise DesignError(
            f"{kind} synthesis returned a controller whose weighted closed loop is unstable "
            f"(an eigenvalue with real part {worst:.3g} rad/s); change the weights"
        )
    if kind == "h2":
        gam = float(control.norm(CLf, p=2))
    K, n_fast = _residualize_fast(K_full, math.pi * rate_hz)
    if order is not None:
        if not (1 <= int(order) <= K.nstates):
            raise DesignError(
                f"--order must be between 1 and {K.nstates} (the controller's order after "
                f"residualizing {n_fast} mode(s) faster than the Nyquist frequency), got {order}"
            )
        if int(order) < K.nstates:
            try:
                K = control.balred(K, int(order), method="truncate")
            except Exception as exc:  # slycot errors
                raise DesignError(f"balanced truncation to order {order} failed: {exc}") from exc
    # python-control's convention: u = K y with y = [e, alpha] (CL = lft(P, K))
    Kd = control.c2d(K, 1.0 / rate_hz, method="tustin")
    Ak, Bk, Ck, Dk = (np.atleast_2d(np.asarray(M, float)) for M in (Kd.A, Kd.B, Kd.C, Kd.D))
    # inputs v = [r, theta, alpha]: e = r - theta
    Tm = np.array([[1.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
    th, al = hub_output(plant), deflection_output(plant)
    ctrl = _SampledLTI(
        Ak,
        Bk @ Tm,
        Ck,
        Dk @ Tm,
        dt=1.0 / rate_hz,
        inputs=(th, al),
        references=(th,),
        outputs=tuple(plant.inputs),
        kind=kind,
    )
    return HinfDesign(
        controller=ctrl,
        K=K,
        K_full=K_full,
        gamma=float(gam),
        P=P,
        weights=w,
        kind=kind,
        info={**info, "residualized_fast_modes": n_fast},
    )


#: the H∞ controller is synthesised for the bound ``(1 + HINF_SUBOPTIMAL) γ_opt``
HINF_SUBOPTIMAL = 0.01


def _hinf_controller(P: Any, gamma: float) -> Any:
    """The central H∞ controller of ``P`` (2 measurements, 1 control) for the bound
    ``gamma`` (SLICOT SB10AD with ``job = 4``: no gamma iteration)."""
    import control
    from slycot import sb10ad

    A, B, C, D = (np.asarray(M, float) for M in (P.A, P.B, P.C, P.D))
    out = sb10ad(A.shape[0], B.shape[1], C.shape[0], 1, 2, gamma, A, B, C, D, job=4)
    return control.ss(out[1], out[2], out[3], out[4])


def _residualize_fast(K: Any, w_max: float) -> tuple[Any, int]:
    """Residualize (DC-matched) the controller modes faster than ``w_max`` rad/s.

    hinfsyn often returns a pole near −1e8 rad/s, which a discretisation at 1 kHz cannot
    represent (Tustin maps it next to z = −1). The fast block is decoupled by an ordered
    real Schur form and a Sylvester equation, then replaced by its static gain.
    """
    import control

    from ._util import split_modes

    A = np.asarray(K.A, float)
    n = A.shape[0]
    if n == 0:
        return K, 0
    m = split_modes(A, w_max)
    k = m.k
    if k == n:
        return K, 0
    Bk, Ck = np.asarray(K.B, float), np.asarray(K.C, float)
    B1, B2 = m.W @ Bk, m.Z2.T @ Bk  # coordinates [x1 + X x2; x2]
    C1, C2 = Ck @ m.V, Ck @ m.Z2 - Ck @ m.V @ m.X
    D = np.asarray(K.D, float) - C2 @ np.linalg.solve(m.A22, B2)
    A11 = m.A11
    return control.ss(A11, B1, C1, D), n - k


def hinf(
    plant: LinearModel,
    *,
    weights: HinfWeights | None = None,
    order: int | None = None,
    rate_hz: float = 1000.0,
    settling_time: float = 1.0,
    vmax: float = 10.0,
    alpha_max_deg: float = 10.0,
) -> HinfDesign:
    """H∞ mixed-sensitivity design (``control.hinfsyn``) on ``plant``.

    Parameters
    ----------
    weights : HinfWeights, optional
        Defaults in the module docstring (from ``settling_time``, ``vmax``, ``alpha_max_deg``).
    order : int, optional
        Reduce the controller to this many states by balanced truncation.
    rate_hz : float, default 1000
        Controller rate (Tustin discretisation), Hz.
    """
    return _design(
        plant,
        kind="hinf",
        weights=weights,
        order=order,
        rate_hz=rate_hz,
        settling_time=settling_time,
        vmax=vmax,
        alpha_max_deg=alpha_max_deg,
    )


def h2(
    plant: LinearModel,
    *,
    weights: HinfWeights | None = None,
    order: int | None = None,
    rate_hz: float = 1000.0,
    settling_time: float = 1.0,
    vmax: float = 10.0,
    alpha_max_deg: float = 10.0,
) -> HinfDesign:
    """H2 design (``control.h2syn``) on the same generalized plant (``W₁`` strictly proper)."""
    return _design(
        plant,
        kind="h2",
        weights=weights,
        order=order,
        rate_hz=rate_hz,
        settling_time=settling_time,
        vmax=vmax,
        alpha_max_deg=alpha_max_deg,
    )
