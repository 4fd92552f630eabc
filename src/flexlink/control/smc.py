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
4. the law is Gao's discrete reaching law with a boundary layer (Gao, Wang & Homaifa,
   IEEE Trans. Ind. Electron. 42(2), 1995), written on the ZOH-discretised plant
   ``x̃⁺ = Φ x̃ + Γ ũ`` at the controller period ``T`` so that, at the samples,
   ``σ_{k+1} = σ_k − T η sat(σ_k / φ)`` holds exactly::

       u_k = u_s + (S Γ)⁻¹ [ S x̃_k − S Φ x̃_k − S_θ T η sat(σ_k / φ) ]

   (the equivalent control of the continuous design, ``−S A x̃``, is badly wrong at
   1 kHz on plants with a fast motor pole: ``lumped`` has one at −849 rad/s).

The boundary layer ``|σ| ≤ φ`` replaces the switching ``sign(σ)`` by a linear law
inside the layer, so the command is continuous (chattering bounded: inside the layer
``σ`` decays geometrically by ``1 − T η / φ`` per sample, without switching). Outside
the layer ``|σ|`` falls by ``T η`` per sample, so it reaches the layer after
``t_r = (|σ(0)| − φ) / η`` (:meth:`SlidingMode.reaching_time`, rounded up to a sample).
The layer width ``φ`` is ``boundary_layer_deg`` (a hub-angle error); the design checks
``T η / φ < 1`` and the stability of the sliding motion at the sample rate.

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
        """Predicted time to reach the boundary layer from ``x0``: ``(|σ₀| − φ)/η`` (≥ 0)."""
        return max(0.0, (abs(self.surface(x0, r)) - self.phi) / self.eta)

    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:
        self.s_history = []
        self._r = None

    def step(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        x = np.asarray(y, float).ravel()
        s = self.surface(x, float(np.asarray(r).ravel()[0]))
        self.s_history.append(s)
        xt = x - self._xs
        sat = min(max(s / self.phi, -1.0), 1.0)
        v = self.S_minus_SPhi @ xt - self.s_theta * self.dt * self.eta * sat
        u = self._us[0] + v / self.SG
        return np.array([float(u)])

    def assumptions(self) -> dict[str, Any]:
        return {
            "feedback": "full state",
            "sensors": list(self.inputs),
            "estimator": None,
            "boundary_layer": {"phi": self.phi, "width_deg": self.boundary_layer_deg},
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "dt": self.dt,
            "S": self.S.tolist(),
            "eta": self.eta,
            "phi": self.phi,
            "boundary_layer_deg": self.boundary_layer_deg,
            "states": list(self.inputs),
            "assumptions": self.assumptions(),
        }


def sliding_mode(
    plant: LinearModel,
    *,
    Q: Any = None,
    eta: float | None = None,
    boundary_layer_deg: float = 5.0,
    rate_hz: float = 1000.0,
    target_deg: float = 80.0,
    vmax: float = 10.0,
) -> SlidingMode:
    """Design a :class:`SlidingMode` controller on ``plant``.

    Parameters
    ----------
    Q : weight, optional
        Weight of the sliding surface (``"diag(...)"``, number or matrix); default the
        Bryson weights of :func:`flexlink.control.mpc.default_weights`.
    eta : float, optional
        Reaching rate of ``σ`` (rad/s). Default 3.5 times the target per second.
    boundary_layer_deg : float, default 5
        Width ``φ`` of the boundary layer as a hub-angle error (deg).
    rate_hz : float, default 1000
        Controller rate, Hz.
    target_deg, vmax : float
        Used for the default weights and ``eta``.

    """
    from .lqr import parse_weight
    from .mpc import default_weights

    plant = plant.dense()
    if plant.n_inputs != 1:
        raise DesignError("sliding_mode supports single-input plants")
    if not (math.isfinite(boundary_layer_deg) and boundary_layer_deg > 0):
        raise DesignError(f"boundary_layer_deg must be > 0, got {boundary_layer_deg}")
    if Q is None:
        Qm, _ = default_weights(
            plant, target=math.radians(target_deg), vmax=vmax, alpha_max=math.radians(10.0)
        )
    else:
        Qm = parse_weight(Q, plant.n_states, name="Q")
    A, B = as_dense(plant.A), as_dense(plant.B)
    S = sliding_surface(A, B, Qm)
    eta = 3.5 * abs(math.radians(target_deg)) if eta is None else float(eta)
    if not (math.isfinite(eta) and eta > 0):
        raise DesignError(f"eta must be > 0, got {eta}")
    phi = math.radians(boundary_layer_deg)
    c = SlidingMode(
        plant, S, eta=eta, phi=phi, rate_hz=rate_hz, boundary_layer_deg=boundary_layer_deg
    )
    if c.dt * eta / c.phi >= 1.0:
        raise DesignError(
            f"boundary layer too thin for {rate_hz:g} Hz: T·eta/phi = {c.dt * eta / c.phi:.3g} "
            "must be < 1 (widen --boundary-layer or lower eta)"
        )
    return c


def _hub_direction(plant: LinearModel) -> np.ndarray:
    """The steady state per rad of hub angle (``x_s`` for ``r = 1``)."""
    from .simulate import hub_output

    C = as_dense(plant.C)
    xs, _ = steady_target(
        as_dense(plant.A), as_dense(plant.B), C[plant.outputs.index(hub_output(plant))], 1.0
    )
    return xs
