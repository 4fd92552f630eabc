"""``thesis-rayleigh``: the thesis's bond graph of Figs. 3.9 (N = 1) and 3.11 (N = 7).

Se (voltage) -> motor electrical 1-junction with I (armature inductance L_a) and
R (armature resistance R_m) -> GY (motor constant k) -> TF (motor efficiency
eta_m) -> TF (K_gn = eta_g K_g) -> hub 1-junction with I (J_eq) and R (R_eq) -> N
Rayleigh-beam capsules (Fig. 3.8: a two-port C-field, Eq. 3.42, and a two-port
R-field, Eq. 3.43, acting on the rotations of the capsule's two ports, with an
inertia lumped at port 2) -> a free tip. Flow detectors give Appendix III's four
outputs (tip, hub, hub, motor speed).

Values (all reproduce Appendix III to its printed digits with N = 1):

- ``k = 0.00768`` V s/rad: Appendix III's ``3420.59 = k * 43.47 / J_eq`` and
  ``1854.72 = 43.47 k / L_a`` imply it; Table 3.1 rounds it to 0.0077.
- ``L_a = 0.18 mH``: ``14444.4 = R_m / L_a`` with R_m = 2.6 ohm.
- ``J_lump = 0.0019`` kg m^2 at port 2: ``526.316 = 1 / J_lump`` (about m L^2 / 6).
- C-field ``m w^2 [[L^2/3, L^2/6], [L^2/6, L^2/3]]`` = [[1.30808, 0.65404], ...]:
  the rotational block of Eq. 3.40 without the transverse degrees of freedom.
- R-field ``m_u`` times the same matrix, ``m_u = 0.002``.
- The two power-conserving TFs (moduli 1/eta_m and 1/K_gn, 20-sim convention
  ``f2 = n f1``) make the motor speed 43.47 times the hub speed
  (Appendix III's ``445389 = 43.47 / J_eq``) instead of the true 70.

For N > 1 each element gets mass m/N and length L/N. With
``omega_scaling = euler-bernoulli`` (default) the element frequency is
``omega_R = omega N^2`` so that every element's stiffness matrix is the
Euler-Bernoulli one of the whole link's EI (the chain then has the same static
stiffness for every N); ``omega_scaling = literal`` keeps ``omega_R = omega`` for
every element, the thesis's literal reading, which makes the chain N^3 times more
flexible as N grows. The lumped inertia ``J_lump`` is split equally over the N
port-2 nodes (``port_inertia = split``), or each port gets its element's own
``(m/N)(L/N)^2/6`` (``port_inertia = element``; for N = 1 that is 0.00191, which
Appendix III rounds to 0.0019). The thesis's "mm" transformer of Section 3.2.5 is a switch with
modulus 1 in operation and is left out (it does not change the equations).

Examples
--------
>>> from flexlink.models.thesis_rayleigh import SPEC
>>> lin = SPEC.load({"N": 1}).linearize()
>>> lin.states
['beam.1.J2.p', 'motor.La.p', 'hub.J.p', 'beam.1.C.q[2]', 'beam.1.C.q[1]']
>>> round(float(lin.A[1, 1]), 1), round(float(lin.A[2, 1]), 2)
(-14444.4, 1854.72)
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from ..bondgraph.diagnostics import Diagnostic
from ..bondgraph.elements import Input
from ..bondgraph.graph import BondGraph, Capsule
from ..bondgraph.params import Parameter, ParameterSet
from ..core.linear import LinearModel, as_dense
from .base import Model, ModelSpec

__all__ = ["SPEC", "rayleigh_capsule", "build_graph", "ThesisRayleigh"]


def rayleigh_capsule() -> Capsule:
    """The Rayleigh-beam capsule of Fig. 3.8 (ports ``p1`` hub side, ``p2`` tip side).

    Parameters of the capsule: ``m`` (element mass), ``l`` (element length),
    ``w`` (element frequency omega_R), ``mu`` (material damping m_u), ``J2``
    (inertia lumped at port 2).
    """
    cap = Capsule(
        "rayleigh", ports=("p1", "p2"), params={"m": 1.0, "l": 1.0, "w": 1.0, "mu": 0.0, "J2": 1.0}
    )
    cap.add("1", "j1")
    cap.add("1", "j2")
    k11 = "m*w**2*l**2/3"
    k12 = "m*w**2*l**2/6"
    cap.add("CF", "C", K=[[k11, k12], [k12, k11]], ports=["1", "2"])
    r11 = "mu*m*w**2*l**2/3"
    r12 = "mu*m*w**2*l**2/6"
    cap.add("RF", "R", R=[[r11, r12], [r12, r11]], ports=["1", "2"])
    cap.add("I", "J2", I="J2")
    cap.bond("j1", "C:1")
    cap.bond("j2", "C:2")
    cap.bond("j1", "R:1")
    cap.bond("j2", "R:2")
    cap.bond("j2", "J2")
    cap.expose("p1", "j1")
    cap.expose("p2", "j2")
    return cap


PARAMETERS = ParameterSet(
    [
        Parameter(
            "N",
            1,
            kind="integer",
            low=1,
            high=100000,
            description="number of Rayleigh-beam capsules in series",
        ),
        Parameter(
            "L", 0.42, unit="m", low=0, low_inclusive=False, description="link length (Table 3.1)"
        ),
        Parameter(
            "m", 0.065, unit="kg", low=0, low_inclusive=False, description="link mass (Table 3.1)"
        ),
        Parameter(
            "omega",
            18.5,
            unit="rad/s",
            low=0,
            low_inclusive=False,
            description="natural frequency omega of Eq. 3.42 (Table 3.1)",
        ),
        Parameter(
            "m_u",
            0.002,
            unit="s",
            low=0,
            description="material damping coefficient of Eq. 3.43 (Section 3.2.5)",
        ),
        Parameter(
            "J_lump",
            0.0019,
            unit="kg m^2",
            low=0,
            low_inclusive=False,
            description="inertia lumped at the capsules' port 2, split over N (Appendix III: 1/526.316)",
        ),
        Parameter(
            "J_eq",
            9.76e-5,
            unit="kg m^2",
            low=0,
            low_inclusive=False,
            description="hub inertia J_eqv (Table 3.1)",
        ),
        Parameter(
            "R_eq",
            0.015,
            unit="N m s/rad",
            low=0,
            description="hub viscous friction R_eqv (Table 3.1)",
        ),
        Parameter(
            "Rm",
            2.6,
            unit="ohm",
            low=0,
            low_inclusive=False,
            description="armature resistance (Table 3.1)",
        ),
        Parameter(
            "La",
            0.18e-3,
            unit="H",
            low=0,
            low_inclusive=False,
            description="armature inductance (Appendix III: R_m/14444.4)",
        ),
        Parameter(
            "k",
            0.00768,
            unit="V s/rad",
            low=0,
            low_inclusive=False,
            description="motor constant k_t = k_m (Appendix III; Table 3.1 rounds to 0.0077)",
        ),
        Parameter(
            "eta_m",
            0.69,
            low=0,
            low_inclusive=False,
            high=1,
            description="motor efficiency, folded into a TF modulus (Table 3.1)",
        ),
        Parameter(
            "eta_g",
            0.9,
            low=0,
            low_inclusive=False,
            high=1,
            description="gearbox efficiency, folded into K_gn (Table 3.1)",
        ),
        Parameter("Kg", 70.0, low=0, low_inclusive=False, description="gear ratio (Table 3.1)"),
        Parameter(
            "omega_scaling",
            "euler-bernoulli",
            kind="choice",
            choices=("euler-bernoulli", "literal"),
            description="element frequency for N > 1: omega_R = omega N^2 (Euler-Bernoulli stiffness of the whole link) or omega_R = omega (thesis's literal reading)",
        ),
        Parameter(
            "port_inertia",
            "split",
            kind="choice",
            choices=("split", "element"),
            description="inertia at each capsule's port 2: split = J_lump/N (the total J_lump of Appendix III kept for every N) or element = (m/N)(L/N)^2/6 from each element's own mass and length (N = 1: 0.00191 against the printed 0.0019)",
        ),
    ]
)


def build_graph(v: dict[str, Any]) -> BondGraph:
    """The bond graph of Fig. 3.9 / 3.11 for parameter values ``v``."""
    N = int(v["N"])
    g = BondGraph("thesis-rayleigh")
    for key in (
        "L",
        "m",
        "omega",
        "m_u",
        "J_lump",
        "J_eq",
        "R_eq",
        "Rm",
        "La",
        "k",
        "eta_m",
        "eta_g",
        "Kg",
    ):
        g.param(key, float(v[key]))
    g.param("N", float(N))
    g.add("Se", "V", effort=Input("V"))
    g.add("1", "motor.elec")
    g.add("I", "motor.La", I="La")
    g.add("R", "motor.Rm", R="Rm")
    g.add("GY", "motor.k", r="k")
    g.add("1", "motor.shaft")
    g.add("TF", "motor.eta_m", n="1/eta_m")
    g.add("TF", "gear.Kgn", n="1/(eta_g*Kg)")
    g.add("1", "hub")
    g.add("I", "hub.J", I="J_eq")
    g.add("R", "hub.R", R="R_eq")
    g.add("1", "tip")
    for a, b in [
        ("V", "motor.elec"),
        ("motor.elec", "motor.La"),
        ("motor.elec", "motor.Rm"),
        ("motor.elec", "motor.k:1"),
        ("motor.k:2", "motor.shaft"),
        ("motor.shaft", "motor.eta_m:1"),
        ("motor.eta_m:2", "gear.Kgn:1"),
        ("gear.Kgn:2", "hub"),
        ("hub", "hub.J"),
        ("hub", "hub.R"),
    ]:
        g.bond(a, b)
    w = "omega*N**2" if v["omega_scaling"] == "euler-bernoulli" else "omega"
    cap = rayleigh_capsule()
    names = g.chain(
        cap,
        "beam",
        N,
        link=("p2", "p1"),
        m="m/N",
        l="L/N",
        w=w,
        mu="m_u",
        J2="J_lump/N" if v["port_inertia"] == "split" else "(m/N)*(L/N)**2/6",
    )
    g.add("1", "port1")
    g.bond("hub", "port1")
    g.bond("port1", f"{names[0]}:p1")
    g.bond(f"{names[-1]}:p2", "tip")
    # flow detectors of Appendix III's four outputs
    g.add("Df", "Df_tip")
    g.add("Df", "Df_port1")
    g.add("Df", "Df_hub")
    g.add("Df", "Df_motor")
    g.bond("tip", "Df_tip")
    g.bond("port1", "Df_port1")
    g.bond("hub", "Df_hub")
    g.bond("motor.shaft", "Df_motor")
    return g


class ThesisRayleigh(Model):
    """The thesis's Rayleigh-beam bond graph, with its modelling choices flagged."""

    def __init__(self, values: dict[str, Any]):
        super().__init__("thesis-rayleigh", values, description=SPEC_DESCRIPTION)
        self.graph = build_graph(values)

    def _build_linear(self) -> LinearModel:
        N = int(self.values["N"])
        lin = self.graph.linearize()
        # states in Appendix III's order: tip momentum, armature flux, hub momentum,
        # then rotations from the tip inwards, hub rotation last
        order = [f"beam.{N}.J2.p"]
        order += [f"beam.{k}.J2.p" for k in range(N - 1, 0, -1)]
        order += ["motor.La.p", "hub.J.p"]
        order += [f"beam.{k}.C.q[2]" for k in range(N, 0, -1)]
        order += ["beam.1.C.q[1]"]
        lin = reorder_states(lin, order)
        C = as_dense(lin.C)
        D = as_dense(lin.D)
        n = lin.n_states
        i_hub = lin.states.index("beam.1.C.q[1]")
        theta = np.zeros((1, n))
        theta[0, i_hub] = 1.0
        # the thesis's deflection: the sum of the elements' port-2 rotations (Section 5.2)
        alpha = np.zeros((1, n))
        for k in range(1, N + 1):
            alpha[0, lin.states.index(f"beam.{k}.C.q[2]")] = 1.0
        outputs = ["tip_speed", "port1_speed", "hub_speed", "motor_speed"]
        order_out = [lin.outputs.index(x) for x in ("Df_tip", "Df_port1", "Df_hub", "Df_motor")]
        C = np.vstack([C[order_out], theta, alpha])
        D = np.vstack([D[order_out], np.zeros((2, D.shape[1]))])
        roles = {
            "hub_angle": "beam.1.C.q[1]",
            "hub_angle_output": "theta",
            "tip_deflection_output": "alpha",
        }
        if N == 1:
            roles["tip_deflection"] = "beam.1.C.q[2]"
        return lin.replace(
            C=C,
            D=D,
            outputs=outputs + ["theta", "alpha"],
            roles=roles,
            name="thesis-rayleigh",
        )

    def flags(self) -> list[Diagnostic]:
        v = self.values
        lin = self.linearize()
        out = []
        if sp.issparse(lin.A):
            import scipy.sparse.linalg as spla

            x = spla.spsolve(sp.csc_matrix(lin.A), as_dense(lin.B)[:, 0])
            G = -(as_dense(lin.C) @ x)[:, None]
            # smallest-magnitude eigenvalue by shift-invert about 0
            ev = spla.eigs(sp.csc_matrix(lin.A), k=1, sigma=0, return_eigenvectors=False)
        else:
            A = as_dense(lin.A)
            ev = np.linalg.eigvals(A)
            G = -as_dense(lin.C) @ np.linalg.solve(A, as_dense(lin.B))
        g_theta = float(G[lin.outputs.index("theta"), 0])
        out.append(
            Diagnostic(
                "flag",
                "spurious-ground-stiffness",
                "the Rayleigh capsule acts on absolute port rotations and drops the transverse "
                "degrees of freedom, which ties the link to ground: no zero eigenvalue "
                f"(smallest |lambda| = {np.min(np.abs(ev)):.4g} 1/s) and a finite DC gain "
                f"voltage -> hub angle of {g_theta:.4g} rad/V, so the open-loop hub 'settles' "
                "(Table 3.3) where a motor driving a free hub integrates; 80 deg needs "
                f"{np.deg2rad(80) / g_theta:.3g} V. The beam and assumed-modes models keep the "
                "rigid-body mode.",
                {"dc_gain_theta": g_theta, "min_abs_eigenvalue": float(np.min(np.abs(ev)))},
            )
        )
        ratio = float(v["eta_m"] * v["eta_g"] * v["Kg"])
        out.append(
            Diagnostic(
                "flag",
                "efficiency-in-ratio",
                f"efficiency folded into TF moduli makes the motor speed {ratio:.4g} times the hub "
                f"speed instead of K_g = {v['Kg']:g} (back-EMF and reflected friction change "
                "with it); the beam model treats losses as losses and keeps the ratio",
                {"speed_ratio": ratio, "Kg": float(v["Kg"])},
            )
        )
        if abs(v["k"] - 0.0077) > 1e-12:
            out.append(
                Diagnostic(
                    "info",
                    "rounded-constant",
                    f"motor constant k = {v['k']:g} (Appendix III); Table 3.1 prints 0.0077",
                    {"k": float(v["k"])},
                )
            )
        return out


def reorder_states(lin: LinearModel, order: list[str]) -> LinearModel:
    """A copy of ``lin`` with its states permuted into ``order`` (every state once)."""
    if sorted(order) != sorted(lin.states):
        missing = sorted(set(lin.states) - set(order))
        extra = sorted(set(order) - set(lin.states))
        raise ValueError(f"state order mismatch: missing {missing}, unknown {extra}")
    pos = {s: i for i, s in enumerate(lin.states)}
    idx = [pos[s] for s in order]
    if sp.issparse(lin.A):  # large models stay sparse
        A = sp.csr_matrix(lin.A)[idx][:, idx]
    else:
        A = as_dense(lin.A)[np.ix_(idx, idx)]
    B = as_dense(lin.B)[idx, :]
    C = as_dense(lin.C)[:, idx]
    return lin.replace(A=A, B=B, C=C, D=as_dense(lin.D), states=list(order))


SPEC_DESCRIPTION = (
    "The thesis's bond graph (Figs. 3.9/3.11): motor, gears, hub and N Rayleigh-beam "
    "capsules; reproduces Appendix III (flagged: spurious ground stiffness)"
)

SPEC = ModelSpec(
    name="thesis-rayleigh",
    description=SPEC_DESCRIPTION,
    parameters=PARAMETERS,
    build=lambda values: ThesisRayleigh(values),
)
