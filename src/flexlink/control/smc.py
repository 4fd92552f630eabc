"""Sliding-mode control with a boundary layer (full-state, single input).

Design (Utkin & Young's optimal sliding surface, Edwards & Spurgeon, *Sliding Mode
Control*, 1998, ch. 4):

1. in deviations ``x̃ = x − x_s`` from the equilibrium that holds the hub at the
   reference, transform to the regular form ``z = T x̃`` with ``T B = [0; b₂]`` (an
   orthogonal ``T`` from the QR factorisation of ``B``);
2. on the sliding surface ``s = z₂ + M z₁ = 0`` the reduced dynamics are
   ``ż₁ = (A₁₁ − A₁₂ M) z₁``; ``M`` is the LQR gain of ``(A₁₁, A₁₂)`` for the
   weight ``T Q T'`` (cross term included), i.e. the surface minimises ``∫ x̃'Q x̃ dt``
   on the sliding motion;
3. ``S = [M, 1] T`` scaled so that ``S B = 1``; the surface is measured as a hub-angle
   error, ``σ = S x̃ / S_θ`` (rad; ``S_θ = S x_s`` per rad of reference, so ``σ = −e``
   at rest away from the target);
4. the law is Gao's discrete exponential reaching law with a boundary layer (Gao, Wang
   & Homaifa, IEEE Trans. Ind. Electron. 42(2), 1995), written on the ZOH-discretised
   plant ``x̃⁺ = Φ x̃ + Γ ũ`` at the controller period ``T`` so that, at the samples,
   ``σ_{k+1} = σ_k − T (q σ_k + η sat(σ_k / φ))`` holds exactly on the model::

       u_k = u_s + (S Γ)⁻¹ [ S x̃_k − S Φ x̃_k − S_θ T (q σ_k + η sat(σ_k / φ)) ]

   (the equivalent control of the continuous design, ``−S A x̃``, is badly wrong at
   1 kHz on plants with a fast motor pole: ``lumped`` has one at −849 rad/s).

The boundary layer ``|σ| ≤ φ`` replaces the switching ``sign(σ)`` by a linear law
inside the layer, so the command is continuous (chattering bounded: inside the layer
``σ`` decays geometrically by ``1 − T (q + η/φ)`` per sample, without switching).
Outside the layer ``σ_k + η/q = (1 − qT)^k (σ_0 + η/q)`` (for ``σ > 0``), so it reaches the
layer after ``k_r = ⌈ln((φ + η/q)/(|σ_0| + η/q)) / ln(1 − qT)⌉`` samples, and after
``(|σ_0| − φ)/η`` when ``q = 0`` (:meth:`SlidingMode.reaching_time`).

Robustness (the gain ``q``): on a perturbed plant the σ-dynamics gain the *matched*
disturbance ``d = S (ΔA x̃ + ΔB ũ) / S_θ`` (rad/s), and with ``q = 0`` the reaching law is
marginally stable in σ, so the stiffness 30 % low (``d`` grows with α) made the loop
diverge. Given the uncertain plants (:func:`sliding_mode`'s ``uncertain``; by default
the model's stiffness ×0.7 and ×1.3 and a 50 g payload when it has those parameters),
``q`` is the largest of (a) the matched-uncertainty bound: ``q φ + η ≥ d_max`` with
``d_max = max_p |S (A_p − A)| x_box / |S_θ|`` over the Bryson state box ``x_box = (r,
α_max, r/T_s, 2π α_max/T_s)``, so that the disturbance at its bound cannot push σ out of
the layer, and (b) 1.5 times the smallest ``q`` for which the loop (inside and outside
the layer) is stable on every uncertain plant; capped at ``0.9/T`` (the cap, when it
binds, is reported in ``design``). The layer width ``φ`` is ``boundary_layer_deg`` (a
hub-angle error); the design checks ``T (q + η/φ) < 1`` and the stability of the sliding
motion at the sample rate.

The unmatched part of the uncertainty (the payload's change of the link inertia enters
only the link's row) changes the sliding motion itself, which no reaching gain can
correct: on ``lumped`` the design stays stable with 50 g but overshoots ~24 %.

Examples
--------
>>> from flexlink.models.registry import load_model
>>> lin = load_model("lumped").linearize().dense()
>>> c = sliding_mode(lin)
>>> c.kind, c.assumptions()["feedback"], round(float(c.S @ c.B[:, 0]), 9)   # S B = 1
('smc', 'full state', 1.0)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..core.linear import LinearModel, as_dense
from ..errors import DesignError
from ..sim.controller import Controller
from ._sampled import steady_target

__all__ = ["SlidingMode", "sliding_mode", "sliding_surface"]


def sliding_surface(A: np.ndarray, B: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """The row ``S`` (``S B = 1``) of the optimal sliding surface for weight ``Q``."""
    import control

    n = A.shape[0]
    b = B[:, 0]
    Qr, _ = np.linalg.qr(b.reshape(-1, 1), mode="complete")
    T = Qr.T[::-1]  # last row along B: T B = [0, ..., 0, ±|B|]
    Ab = T @ A @ T.T
    Qb = T @ Q @ T.T
    A11, A12 = Ab[: n - 1, : n - 1], Ab[: n - 1, n - 1 :]
    Q11, Q12, Q22 = Qb[: n - 1, : n - 1], Qb[: n - 1, n - 1 :], Qb[n - 1 :, n - 1 :]
    if Q22[0, 0] <= 0:
        raise DesignError("sliding surface: the weight on the input direction must be positive")
    try:
        M, _, _ = control.lqr(A11, A12, Q11, Q22, Q12)
    except Exception as exc:  # python-control raises ControlArgument / LinAlgError / ValueError
        raise DesignError(
            f"sliding surface: no stabilising LQR of the reduced system: {exc}"
        ) from exc
    S = np.r_[np.asarray(M, float).ravel(), 1.0] @ T
    sb = float(S @ b)
    if abs(sb) < 1e-12:
        raise DesignError("sliding surface: S B = 0")
    return S / sb


class SlidingMode(Controller):
    """The sampled sliding-mode law of the module docstring; build with :func:`sliding_mode`."""

    kind = "smc"

    def __init__(
        self,
        plant: LinearModel,
        S: np.ndarray,
        *,
        eta: float,
        phi: float,
        rate_hz: float,
        boundary_layer_deg: float,
        q: float = 0.0,
    ) -> None:
        from .simulate import hub_output

        self.plant = plant
        self.A = as_dense(plant.A)
        self.B = as_dense(plant.B)
        from ..sim.linear import discretize

        self.S = np.asarray(S, float)
        self.SA = self.S @ self.A
        self.eta = float(eta)
        self.phi = float(phi)
        self.q = float(q)
        self.design: dict[str, Any] = {}
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        Phi, G = (np.asarray(a) for a in discretize(self.A, self.B, self.dt))
        self.Phi, self.G = Phi, G
        self.SG = float(self.S @ G[:, 0])
        if abs(self.SG) < 1e-15:
            raise DesignError("sliding surface: S Gamma = 0 at this sample rate")
        self.S_minus_SPhi = self.S - self.S @ Phi
        self.boundary_layer_deg = float(boundary_layer_deg)
        C = as_dense(plant.C)
        self.c_hub = C[plant.outputs.index(hub_output(plant))]
        self.inputs = tuple(plant.states)
        self.references = ("theta",)
        self.outputs = tuple(plant.inputs)
        self._r: float | None = None
        self._xs = np.zeros(plant.n_states)
        self._us = np.zeros(1)
        self.s_history: list[float] = []
        self.s_theta = float(self.S @ _hub_direction(plant))
        if abs(self.s_theta) < 1e-12:
            raise DesignError("sliding surface does not see the hub angle (S_theta = 0)")
        # sliding motion at the samples: x+ = (Phi - G (S G)^-1 (S Phi - S)) x on S x = 0
        Acl = Phi - np.outer(G[:, 0], -self.S_minus_SPhi) / self.SG
        ev = np.linalg.eigvals(Acl)
        ev = ev[np.argsort(-np.abs(ev))]
        # S is a left eigenvector for the eigenvalue 1 (s itself); the rest is the motion
        if np.sum(np.abs(ev) >= 1.0 - 1e-9) > 1:
            raise DesignError(
                f"sliding motion unstable at {rate_hz:g} Hz (|eig| = {abs(ev[1]):.4g})"
            )
        self.sliding_eigenvalues = ev

    def _set_reference(self, r: float) -> None:
        if self._r is None or r != self._r:
            self._xs, self._us = steady_target(self.A, self.B, self.c_hub, r)
            self._r = r

    def surface(self, x: Any, r: float) -> float:
        """``σ = S (x − x_s) / S_θ`` (rad) for state ``x`` and reference ``r``."""
        self._set_reference(float(r))
        return float(self.S @ (np.asarray(x, float) - self._xs)) / self.s_theta

    def reaching_time(self, x0: Any, r: float) -> float:
        """Predicted time to reach the boundary layer from ``x0`` (module docstring; ≥ 0)."""
        s0 = abs(self.surface(x0, r))
        if s0 <= self.phi:
            return 0.0
        if self.q == 0.0:
            return (s0 - self.phi) / self.eta
        c = self.eta / self.q
        k = math.log((self.phi + c) / (s0 + c)) / math.log(1.0 - self.q * self.dt)
        return math.ceil(k - 1e-9) * self.dt

    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:
        self.s_history = []
        self._r = None

    def step(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        x = np.asarray(y, float).ravel()
        s = self.surface(x, float(np.asarray(r).ravel()[0]))
        self.s_history.append(s)
        xt = x - self._xs
        sat = min(max(s / self.phi, -1.0), 1.0)
        v = self.S_minus_SPhi @ xt - self.s_theta * self.dt * (self.eta * sat + self.q * s)
        u = self._us[0] + v / self.SG
        return np.array([float(u)])

    def layer_gain(self) -> np.ndarray:
        """The linear law inside the boundary layer: ``u = u_s + K x̃`` (1 × n)."""
        T = self.dt
        return ((self.S_minus_SPhi - T * (self.q + self.eta / self.phi) * self.S) / self.SG)[
            None, :
        ]

    def closed_loop_eigenvalues(self, plant: LinearModel) -> np.ndarray:
        """Equivalent continuous eigenvalues ``ln(z)/T`` of the loop inside the boundary
        layer (where the law is linear) on ``plant``."""
        from ._sampled import sampled_loop_eigenvalues

        return sampled_loop_eigenvalues(plant, self.dt, self.layer_gain())

    def assumptions(self) -> dict[str, Any]:
        return {
            "feedback": "full state",
            "sensors": list(self.inputs),
            "estimator": "none (the full state is read)",
            "boundary_layer": {"phi": self.phi, "width_deg": self.boundary_layer_deg},
            "reaching_law": "discrete exponential: s+ = s - T (q s + eta sat(s/phi))",
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "dt": self.dt,
            "S": self.S.tolist(),
            "eta": self.eta,
            "phi": self.phi,
            "q": self.q,
            "design": self.design,
            "boundary_layer_deg": self.boundary_layer_deg,
            "states": list(self.inputs),
            "assumptions": self.assumptions(),
        }


#: default weight of the deflection in the sliding surface, times its Bryson weight
ALPHA_WEIGHT = 30.0


def sliding_mode(
    plant: LinearModel,
    *,
    Q: Any = None,
    eta: float | None = None,
    boundary_layer_deg: float = 5.0,
    rate_hz: float = 1000.0,
    target_deg: float = 80.0,
    vmax: float = 10.0,
    q: float | None = None,
    uncertain: Sequence[LinearModel] | str | None = "default",
) -> SlidingMode:
    """Design a :class:`SlidingMode` controller on ``plant``.

    Parameters
    ----------
    Q : weight, optional
        Weight of the sliding surface (``"diag(...)"``, number or matrix); default the
        Bryson weights of :func:`flexlink.control.mpc.default_weights` with the
        deflection weighted :data:`ALPHA_WEIGHT` (30) times more (with the plain Bryson
        weights the sliding motion on ``lumped`` deflects 13°).
    eta : float, optional
        Constant reaching rate of ``σ`` (rad/s). Default 3.5 times the target per second.
    boundary_layer_deg : float, default 5
        Width ``φ`` of the boundary layer as a hub-angle error (deg).
    rate_hz : float, default 1000
        Controller rate, Hz.
    target_deg, vmax : float
        Used for the default weights, ``eta`` and the matched-uncertainty bound.
    q : float, optional
        Proportional reaching gain (rad/s); default chosen against the uncertainty
        (module docstring). ``q = 0`` is the constant-rate law (not robust).
    uncertain : sequence of LinearModel, "default" or None
        The perturbed plants the gain ``q`` is chosen against; ``"default"``: the
        model reloaded with its stiffness ×0.7 and ×1.3 and a 50 g payload (those it
        has); ``None``: none (then ``q`` only makes the nominal loop stable).

    Examples
    --------
    >>> from flexlink.models.registry import load_model
    >>> c = sliding_mode(load_model("lumped").linearize().dense())
    >>> c.design["robust_stable"], c.q > 0
    (True, True)
    """
    from .lqr import parse_weight
    from .mpc import default_weights
    from .simulate import deflection_output

    plant = plant.dense()
    if plant.n_inputs != 1:
        raise DesignError("sliding_mode supports single-input plants")
    if not (math.isfinite(boundary_layer_deg) and boundary_layer_deg > 0):
        raise DesignError(f"boundary_layer_deg must be > 0, got {boundary_layer_deg}")
    amax = math.radians(10.0)
    if Q is None:
        Qm, _ = default_weights(plant, target=math.radians(target_deg), vmax=vmax, alpha_max=amax)
        a_name = deflection_output(plant)
        if a_name is not None and a_name in plant.outputs:
            ca = as_dense(plant.C)[plant.outputs.index(a_name)]
            Qm = Qm + (ALPHA_WEIGHT - 1.0) * np.outer(ca, ca) / amax**2
    else:
        Qm = parse_weight(Q, plant.n_states, name="Q")
    A, B = as_dense(plant.A), as_dense(plant.B)
    S = sliding_surface(A, B, Qm)
    eta = 3.5 * abs(math.radians(target_deg)) if eta is None else float(eta)
    if not (math.isfinite(eta) and eta > 0):
        raise DesignError(f"eta must be > 0, got {eta}")
    phi = math.radians(boundary_layer_deg)
    T = 1.0 / float(rate_hz)
    if T * eta / phi >= 1.0:
        raise DesignError(
            f"boundary layer too thin for {rate_hz:g} Hz: T·eta/phi = {T * eta / phi:.3g} "
            "must be < 1 (widen --boundary-layer or lower eta)"
        )
    if isinstance(uncertain, str) and uncertain != "default":
        raise DesignError(f"uncertain must be plants, 'default' or None; got {uncertain!r}")
    note = None
    if isinstance(uncertain, str):
        try:
            plants = _uncertain_plants(plant)
        except DesignError as exc:  # the gain is then chosen on the nominal plant only
            plants, note = [], str(exc)
    else:
        plants = list(uncertain or [])

    def make(qv: float) -> SlidingMode:
        return SlidingMode(
            plant,
            S,
            eta=eta,
            phi=phi,
            rate_hz=rate_hz,
            boundary_layer_deg=boundary_layer_deg,
            q=qv,
        )

    if q is not None:
        if not (math.isfinite(q) and q >= 0):
            raise DesignError(f"q must be >= 0, got {q}")
        c = make(float(q))
        c.design = {"q_rule": "given", "uncertain_plants": len(plants)}
    else:
        c = _robust_gain(make, plant, plants, T=T, eta=eta, phi=phi, vmax=vmax,
                         target=math.radians(target_deg))  # fmt: skip
    c.Q = Qm  # the weight of the sliding surface
    if note is not None:
        c.design["uncertainty_note"] = note
        c.design["robust_stable"] = False  # not checked against any perturbed plant
    if T * (c.q + eta / phi) >= 1.0:
        raise DesignError(
            f"reaching law too fast for {rate_hz:g} Hz: T (q + eta/phi) = "
            f"{T * (c.q + eta / phi):.3g} must be < 1"
        )
    return c


def _uncertain_plants(plant: LinearModel) -> list[LinearModel]:
    """The model reloaded with stiffness ×0.7, ×1.3 and a 50 g payload (those it has)."""
    from ..models.registry import load_model
    from .robust import STIFFNESS_PARAMETERS

    params = dict(plant.params or {})
    out = []
    stiff = next((p for p in STIFFNESS_PARAMETERS if isinstance(params.get(p), float)), None)
    try:
        for ov in ([{stiff: params[stiff] * f} for f in (0.7, 1.3)] if stiff else []) + (
            [{"payload_mass": 0.05}] if "payload_mass" in params else []
        ):
            out.append(load_model(plant.name, {**_user_params(params), **ov}).linearize().dense())
    except (KeyError, ValueError, TypeError) as exc:  # not a reloadable bundled model
        raise DesignError(
            f"sliding mode: cannot rebuild {plant.name!r} with perturbed parameters ({exc}); "
            "the gain q was chosen on the nominal plant only (pass uncertain=[...])"
        ) from exc
    return out


def _user_params(params: dict[str, Any]) -> dict[str, Any]:
    """The scalar parameters (the ones ``--set`` gives) of a model's ``params``."""
    return {k: v for k, v in params.items() if isinstance(v, (int, float, str, bool))}


def _loop_radius(c: SlidingMode, zoh: Sequence[tuple[np.ndarray, np.ndarray]], qv: float) -> float:
    """Largest |eigenvalue| of the sampled loop, inside and outside the layer, over the
    ZOH plants ``zoh`` (pairs ``(Φ, Γ)``)."""
    T = c.dt
    out = 0.0
    for gain in (qv, qv + c.eta / c.phi):
        K = (c.S_minus_SPhi - T * gain * c.S) / c.SG
        for Phi, G in zoh:
            ev = np.linalg.eigvals(Phi + np.outer(G[:, 0], K))
            out = max(out, float(np.max(np.abs(ev))))
    return out


def _robust_gain(make: Any, plant: LinearModel, plants: list[LinearModel], *, T: float,
                 eta: float, phi: float, vmax: float, target: float) -> SlidingMode:  # fmt: skip
    """Choose ``q`` (module docstring): stability on every plant, then the matched bound."""
    from ..sim.linear import discretize
    from ._sampled import run_sampled

    q_cap = 0.9 * (1.0 / T - eta / phi)
    c = make(0.0)
    every = [
        tuple(np.asarray(a) for a in discretize(as_dense(p.A), as_dense(p.B), T))
        for p in (plant, *plants)
    ]
    grid = np.geomspace(1.0, q_cap, 48)
    q_stab = next((float(g) for g in grid if _loop_radius(c, every, float(g)) < 1.0), None)
    robust = q_stab is not None
    q1 = q_cap if q_stab is None else min(1.5 * q_stab, q_cap)
    # the matched disturbance over the nominal step's state envelope (with q1)
    c1 = make(q1)
    res = run_sampled(plant, c1, target, t_end=3.0, vmax=vmax)
    c1._set_reference(target)
    env = np.max(np.abs(res.x - c1._xs), axis=0)
    u_env = float(np.max(np.abs(res.u)))
    A, B = as_dense(plant.A), as_dense(plant.B)
    d_max = 0.0
    for p in plants:
        dA, dB = as_dense(p.A) - A, as_dense(p.B) - B
        d = (np.abs(c.S @ dA) @ env + abs(float(c.S @ dB[:, 0])) * u_env) / abs(c.s_theta)
        d_max = max(d_max, float(d))
    q_bound = max(0.0, (d_max - eta) / phi)
    qv = min(max(q1, q_bound), q_cap)
    out = make(qv)
    rad = _loop_radius(out, every, qv)
    out.design = {
        "q_rule": "max(1.5 q_stable, (d_max - eta)/phi), capped at 0.9 (1/T - eta/phi)",
        "uncertain_plants": len(plants),
        "q_stable": q_stab,
        "matched_bound_rad_s": d_max,
        "q_bound": q_bound,
        "q_cap": q_cap,
        "capped": bool(qv >= q_cap and max(q1, q_bound) > q_cap),
        "loop_radius": rad,
        "robust_stable": bool(robust and rad < 1.0),
    }
    return out


def _hub_direction(plant: LinearModel) -> np.ndarray:
    """The steady state per rad of hub angle (``x_s`` for ``r = 1``)."""
    from .simulate import hub_output

    C = as_dense(plant.C)
    xs, _ = steady_target(
        as_dense(plant.A), as_dense(plant.B), C[plant.outputs.index(hub_output(plant))], 1.0
    )
    return xs
