"""The emulated rig's plant: a rotating flexible link on a geared DC servo, with friction,
gear backlash and amplifier saturation, integrated at a fixed sub-step.

The linear part is the bundled ``beam`` model's finite-element structure (Hermite cubic
Euler-Bernoulli elements, consistent mass, from :mod:`flexlink.models.beam`): the
generalised coordinates are ``q = [theta, w_1, psi_1, ..., w_N, psi_N]`` (hub angle and
absolute nodal transverse displacements and rotations). The hub
carries the gears' own inertia; the motor's rotor, reflected through the gears, is a
separate inertia coupled to the hub through a backlash gap (it merges with the hub while
the gear teeth are in contact). Material damping is a modal damping ratio ``zeta`` on
every clamped link mode. Coulomb friction acts on the hub.

Integration (why not ``solve_ivp``: the model switches between contact and free-play and
friction sticks; an adaptive integrator chatters on both): each sub-step of the control
period uses the exact zero-order-hold discretisation of the linear part in the current
contact mode; the Coulomb friction torque over the sub-step is chosen so that the hub
either slips against ``tau_c`` or comes to rest (velocity-stepping friction), and a contact
event is a plastic impact that conserves generalised momentum.

The motor is not ``beam``'s: the backlash needs the rotor's inertia separated from the
hub, so the plant takes ``beam``'s mass and stiffness matrices with a free hub and adds
the rotor, the gears, friction and the amplifier itself.

Examples
--------
>>> p = RigParameters()
>>> round(p.clamped_frequency_theory(), 2)
18.5
>>> plant = Plant(p)
>>> round(float(plant.clamped_frequencies()[0]), 1)
18.5
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
import scipy.linalg as sla

from ..errors import ParameterError

__all__ = ["RigParameters", "Plant", "BETA1_L"]

#: first root of the clamped-free characteristic equation cos(bL) cosh(bL) = -1
BETA1_L = 1.8751040687119611


@dataclass(frozen=True)
class RigParameters:
    """Every physical and sensor value of the emulated rig (SI units).

    Defaults describe one consistent rig that behaves like the thesis's (docs/rig.md
    gives the source of each value).
    """

    # link (Table 3.1/4.2: L, m; EI from the consistent set: clamped first mode 18.5 rad/s)
    L: float = 0.42
    m: float = 0.065
    EI: float = 0.13332
    zeta: float = 0.03
    n_elements: int = 10
    payload_mass: float = 0.0
    # hub, gears, motor (Table 3.1 motor values; consistent set J_hub = 2.08e-3 in total)
    J_hub: float = 2.08e-3
    J_motor: float = 4.6e-7
    Rm: float = 2.6
    kt: float = 0.0077
    km: float = 0.0077
    Kg: float = 70.0
    eta_g: float = 0.9
    eta_m: float = 0.69
    B_eq: float = 0.015
    tau_coulomb: float = 0.02
    backlash: float = math.radians(0.1)
    V_amp: float = 12.0
    # sensors
    counts_per_rev: int = 4096
    encoder_sign: int = 1
    sg_gain: float = 1.0 / 16.5
    sg_offset: float = 0.05
    sg_noise: float = 0.005
    sg_range: float = 5.0
    tach_gain: float = 0.0
    # timing
    delay_samples: int = 1
    substeps: int = 4

    @classmethod
    def from_overrides(cls, overrides: dict[str, Any] | None = None) -> RigParameters:
        """Build from ``{"name": value}`` (strings accepted, as from ``--set``).

        Raises
        ------
        ParameterError
            Naming an unknown parameter or a bad value.
        """
        known = {f.name: f for f in fields(cls)}
        vals: dict[str, Any] = {}
        for k, v in (overrides or {}).items():
            if k not in known:
                raise ParameterError(
                    f"unknown rig parameter {k!r}; known: {', '.join(sorted(known))}"
                )
            typ = int if known[k].type in ("int", int) else float
            try:
                val = typ(float(v)) if typ is int else float(v)
            except (TypeError, ValueError) as exc:
                raise ParameterError(f"rig parameter {k}={v!r} is not a number") from exc
            if not math.isfinite(val):
                raise ParameterError(f"rig parameter {k}={v!r} is not finite")
            vals[k] = val
        p = cls(**vals)
        p.validate()
        return p

    def validate(self) -> None:
        """Raise :class:`ParameterError` naming the first non-physical value."""
        positive = ["L", "m", "EI", "J_hub", "J_motor", "Rm", "kt", "km", "Kg", "eta_g",
                    "eta_m", "V_amp", "sg_gain", "sg_range"]  # fmt: skip
        for name in positive:
            if not getattr(self, name) > 0:
                raise ParameterError(f"rig parameter {name}={getattr(self, name)} must be > 0")
        for name in [
            "zeta",
            "B_eq",
            "tau_coulomb",
            "backlash",
            "sg_noise",
            "payload_mass",
            "tach_gain",
        ]:
            if getattr(self, name) < 0:
                raise ParameterError(f"rig parameter {name}={getattr(self, name)} must be >= 0")
        if self.n_elements < 1 or self.substeps < 1 or self.counts_per_rev < 1:
            raise ParameterError("rig parameters n_elements, substeps, counts_per_rev must be >= 1")
        if self.delay_samples < 0:
            raise ParameterError(f"rig parameter delay_samples={self.delay_samples} must be >= 0")
        if self.encoder_sign not in (1, -1):
            raise ParameterError(f"rig parameter encoder_sign={self.encoder_sign} must be 1 or -1")
        if self.J_motor_reflected >= self.J_hub:
            raise ParameterError(
                f"rig parameter J_hub={self.J_hub} must exceed the reflected motor inertia "
                f"eta_g*Kg^2*J_motor={self.J_motor_reflected:.4g}"
            )

    def to_dict(self) -> dict[str, Any]:
        """All values, for meta.json."""
        return asdict(self)

    @property
    def J_motor_reflected(self) -> float:
        """Rotor inertia seen at the hub, eta_g Kg^2 J_m (kg m^2)."""
        return self.eta_g * self.Kg**2 * self.J_motor

    @property
    def torque_per_volt(self) -> float:
        """Hub torque per amplifier volt at stall, eta_g Kg eta_m kt / Rm (N m/V)."""
        return self.eta_g * self.Kg * self.eta_m * self.kt / self.Rm

    @property
    def emf_damping(self) -> float:
        """Back-emf damping at the hub, eta_g eta_m Kg^2 kt km / Rm (N m s)."""
        return self.eta_g * self.eta_m * self.Kg**2 * self.kt * self.km / self.Rm

    @property
    def J_link(self) -> float:
        """Link inertia about the hub, m L^2 / 3 (+ payload m_p L^2)."""
        return self.m * self.L**2 / 3 + self.payload_mass * self.L**2

    def clamped_frequency_theory(self) -> float:
        """First clamped-free frequency from Euler-Bernoulli theory (no payload), rad/s."""
        rhoA = self.m / self.L
        return BETA1_L**2 * math.sqrt(self.EI / (rhoA * self.L**4))

    def motor_truth(self) -> dict[str, float]:
        """The rigid-body motor model these values imply (for identification tests).

        ``K_v`` (rad/s per V), ``tau_m`` (s), ``V_coulomb`` (V, Coulomb friction as an
        equivalent voltage).
        """
        b = self.emf_damping + self.B_eq
        return {
            "K_v": self.torque_per_volt / b,
            "tau_m": (self.J_hub + self.J_link) / b,
            "V_coulomb": self.tau_coulomb / self.torque_per_volt,
        }


def _beam_matrices(p: RigParameters) -> tuple[np.ndarray, np.ndarray]:
    """Mass and stiffness of the hub + link from the bundled ``beam`` model.

    DOFs ``q = [theta, w_1, psi_1, ..., w_N, psi_N]`` with *absolute* transverse
    displacements (``beam``'s coordinates; a rigid rotation is ``w = x theta``). The
    hub inertia is the hub side only (``J_hub - J_motor_reflected``): the rotor is a
    separate inertia behind the backlash. ``beam`` takes the link's bending stiffness
    as ``E`` over its 20 mm x 1 mm section, so ``E = EI / I``.
    """
    from ..models.beam import SPEC as BEAM
    from ..models.params_sets import second_moment

    values = BEAM.parameters.defaults()
    E = p.EI / second_moment(values["width"], values["thickness"])
    model = BEAM.load(
        {
            "N": p.n_elements,
            "L": p.L,
            "m": p.m,
            "E": E,
            "hub": "free",
            "J_hub": p.J_hub - p.J_motor_reflected,
            "payload_mass": p.payload_mass,
            "zeta": 0.0,
            "assembly": "direct",
        }
    )
    st = model.structure()
    M = st.M.toarray() if hasattr(st.M, "toarray") else np.asarray(st.M, float)
    K = st.K.toarray() if hasattr(st.K, "toarray") else np.asarray(st.K, float)
    return M, K


def _zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = B.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A
    aug[:n, n:] = B
    E = sla.expm(aug * h)
    return E[:n, :n], E[:n, n:]


class Plant:
    """The nonlinear plant, advanced one control period at a time.

    Parameters
    ----------
    params : RigParameters
    dt : float
        Control period (s); the plant integrates ``params.substeps`` sub-steps per period.
    hub_locked : bool
        Hold the hub at zero (free-vibration test).
    """

    def __init__(self, params: RigParameters, dt: float = 1e-3, *, hub_locked: bool = False):
        params.validate()
        self.p = params
        self.dt = dt
        self.h = dt / params.substeps
        self.hub_locked = hub_locked
        M, K = _beam_matrices(params)
        self.M = M
        self.K = K
        nq = M.shape[0]
        self.nq = nq
        # modal damping on the clamped link modes, acting on the link's motion relative
        # to the hub (w_rel = w - x theta, psi_rel = psi - theta) so that a rigid rotation
        # is not damped: C = T^T C_b T with q_rel = T q
        Mb, Kb = M[1:, 1:], K[1:, 1:]
        w2, Phi = sla.eigh(Kb, Mb)
        w = np.sqrt(np.maximum(w2, 0.0))
        self._omega_clamped = w
        MPhi = Mb @ Phi
        Cb = MPhi @ np.diag(2 * params.zeta * w) @ MPhi.T
        n_el = params.n_elements
        rigid = np.zeros(nq - 1)  # link DOFs of a unit rigid rotation: w = x, psi = 1
        rigid[0::2] = params.L / n_el * np.arange(1, n_el + 1)
        rigid[1::2] = 1.0
        T = np.zeros((nq - 1, nq))
        T[:, 1:] = np.eye(nq - 1)
        T[:, 0] = -rigid
        C = T.T @ Cb @ T
        C[0, 0] += params.B_eq
        self.C = C
        self._rigid = rigid
        Jm = params.J_motor_reflected
        b = params.emf_damping
        G = params.torque_per_volt
        e0 = np.zeros(nq)
        e0[0] = 1.0

        def ss(Mx: np.ndarray, Cx: np.ndarray, Kx: np.ndarray, Bx: np.ndarray):
            Mi = np.linalg.inv(Mx)
            n = Mx.shape[0]
            A = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ Kx, -Mi @ Cx]])
            Bm = np.vstack([np.zeros((n, Bx.shape[1])), Mi @ Bx])
            return A, Bm

        if hub_locked:
            A, Bm = ss(Mb, Cb, Kb, np.zeros((nq - 1, 1)))
            self._locked = _zoh(A, Bm, self.h)[0]
        else:
            # contact: motor inertia merged, inputs [V, tau_friction]
            Mc = M + Jm * np.outer(e0, e0)
            Cc = C + b * np.outer(e0, e0)
            Ac, Bc = ss(Mc, Cc, K, np.column_stack([G * e0, e0]))
            self._Mc = Mc
            self.A_contact = Ac  # continuous-time, teeth in contact (for checks)
            self._contact = _zoh(Ac, Bc, self.h)
            # free play: hub + link with friction input only; motor alone with V input
            Af, Bf = ss(M, C, K, e0[:, None])
            self._free = _zoh(Af, Bf, self.h)
            Am = np.array([[0.0, 1.0], [0.0, -b / Jm]])
            Bmot = np.array([[0.0], [G / Jm]])
            self._motor = _zoh(Am, Bmot, self.h)
        self.reset()

    # -- state ---------------------------------------------------------------------------
    def reset(self, alpha0: float = 0.0) -> None:
        """Rest at theta = 0, gear in contact on the + side; optional initial tip deflection."""
        nq = self.nq
        self.x = np.zeros(2 * nq)
        self.phi = np.zeros(2)  # motor side angle, velocity (reflected to the hub)
        self.contact = 1  # +1 / -1 teeth in contact on that side, 0 free play
        self.phi[0] = self.p.backlash / 2
        if alpha0:
            f = np.zeros(nq - 1)
            f[-2] = 1.0
            w = np.linalg.solve(self.K[1:, 1:], f)
            self.x[1:nq] = w * (alpha0 * self.p.L / w[-2])

    @property
    def theta(self) -> float:
        """Hub angle (rad)."""
        return float(self.x[0])

    @property
    def theta_dot(self) -> float:
        """Hub velocity (rad/s)."""
        return float(self.x[self.nq])

    @property
    def alpha(self) -> float:
        """Tip deflection angle: tip displacement relative to the hub frame / L (rad)."""
        return float((self.x[self.nq - 2] - self.p.L * self.x[0]) / self.p.L)

    def clamped_frequencies(self) -> np.ndarray:
        """Undamped clamped-link frequencies of the finite-element model (rad/s)."""
        return self._omega_clamped.copy()

    # -- integration ---------------------------------------------------------------------
    def step(self, volts: float) -> None:
        """Advance one control period with amplifier input ``volts`` (held)."""
        p = self.p
        V = min(max(volts, -p.V_amp), p.V_amp)
        nq = self.nq
        if self.hub_locked:
            Ad = self._locked
            xb = np.concatenate([self.x[1:nq], self.x[nq + 1 :]])
            for _ in range(p.substeps):
                xb = Ad @ xb
            self.x[1:nq] = xb[: nq - 1]
            self.x[nq + 1 :] = xb[nq - 1 :]
            return
        tc = p.tau_coulomb
        for _ in range(p.substeps):
            if self.contact:
                Ad, Bd = self._contact
                pred = Ad @ self.x + Bd[:, 0] * V
                a = pred[nq]
                bf = Bd[nq, 1]
                tau = -a / bf
                if abs(tau) > tc:
                    tau = -tc if a > 0 else tc
                xn = pred + Bd[:, 1] * tau
                # mesh torque the motor transmits: G V - b w - J_m w_dot
                wdot = (xn[nq] - self.x[nq]) / self.h
                tm = p.torque_per_volt * V - p.emf_damping * xn[nq] - p.J_motor_reflected * wdot
                self.x = xn
                self.phi[1] = xn[nq]
                self.phi[0] = xn[0] + self.contact * p.backlash / 2
                if p.backlash > 0 and tm * self.contact < 0:
                    self.contact = 0
            else:
                Ad, Bd = self._free
                pred = Ad @ self.x
                a = pred[nq]
                bf = Bd[nq, 0]
                tau = -a / bf
                if abs(tau) > tc:
                    tau = -tc if a > 0 else tc
                self.x = pred + Bd[:, 0] * tau
                Am, Bm = self._motor
                self.phi = Am @ self.phi + Bm[:, 0] * V
                gap = self.phi[0] - self.x[0]
                if abs(gap) >= p.backlash / 2:
                    side = 1 if gap > 0 else -1
                    # plastic impact: generalised momentum conserved
                    v = self.x[nq:]
                    mom = self.M @ v
                    mom[0] += p.J_motor_reflected * self.phi[1]
                    self.x[nq:] = np.linalg.solve(self._Mc, mom)
                    self.contact = side
                    self.phi[0] = self.x[0] + side * p.backlash / 2
                    self.phi[1] = self.x[nq]
