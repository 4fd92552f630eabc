"""``lumped``: the thesis's two-degree-of-freedom lumped-parameter model (Section 3.1).

The equations are derived here with SymPy from the Lagrangian of Eqs. 3.10-3.24,

``L = 1/2 Jeq theta'^2 + 1/2 Js (theta' + alpha')^2 - 1/2 Ks alpha^2``,

with generalised forces ``Q_theta = tau - Req theta'`` and ``Q_alpha = 0`` (R_s = 0), and
the motor torque of Eq. 3.9 folded in as Appendix I does:
``tau = eta_g Kg eta_m kt (V - Kg km theta') / Rm``. The derivation runs once per
process (cached) and is lambdified; building a model for new values is cheap.

States ``theta, alpha, theta_dot, alpha_dot``; input ``V``; outputs ``theta, alpha``.
Note: Eq. 3.25 prints ``+Req/Jeq`` for the friction term of ``theta''``; the derivation
(and Appendix I) give ``-Req/Jeq``, the physical sign (friction opposes motion).

Examples
--------
>>> from flexlink.models.registry import load_model
>>> lin = load_model("lumped").linearize()
>>> lin.states
['theta', 'alpha', 'theta_dot', 'alpha_dot']
>>> round(float(lin.A[2, 1]), 1), round(float(lin.B[2, 0]), 2)
(13319.7, 1319.04)
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from ..bondgraph.diagnostics import Diagnostic
from ..bondgraph.linear import LinearModel
from ..bondgraph.params import Parameter, ParameterSet
from .base import Model, ModelSpec
from .params_sets import (
    OMEGA_TABLE,
    SRV02_J_GEARS,
    TABLE_3_1,
    TABLE_3_1_LINK,
    clamped_first_mode,
    implied_hub_inertia,
    second_moment,
)

__all__ = ["SPEC", "LumpedModel", "lumped_equations", "PARAM_ORDER"]

#: parameter symbols of the derivation, in the order of the lambdified functions
PARAM_ORDER = ("Ks", "Jeq", "Js", "Req", "Rm", "kt", "km", "Kg", "eta_g", "eta_m")


@functools.lru_cache(maxsize=1)
def lumped_equations() -> dict[str, Any]:
    """Derive the lumped model symbolically (SymPy, cached).

    Returns
    -------
    dict
        ``symbols`` (parameter symbols by name), ``V``, ``A`` and ``B`` (SymPy matrices),
        ``eom`` (the two Euler-Lagrange equations with the motor torque substituted) and
        ``A_fn``/``B_fn`` (numeric functions of the parameters in :data:`PARAM_ORDER`).

    Examples
    --------
    >>> eq = lumped_equations()
    >>> eq["A"][2, 2]
    (-Kg**2*eta_g*eta_m*km*kt - Req*Rm)/(Jeq*Rm)
    """
    import sympy as sp

    t = sp.Symbol("t")
    syms = {n: sp.Symbol(n, positive=True) for n in PARAM_ORDER}
    Ks, Jeq, Js, Req = syms["Ks"], syms["Jeq"], syms["Js"], syms["Req"]
    Rm, kt, km, Kg = syms["Rm"], syms["kt"], syms["km"], syms["Kg"]
    eta_g, eta_m = syms["eta_g"], syms["eta_m"]
    V = sp.Symbol("V")
    th = sp.Function("theta")(t)
    al = sp.Function("alpha")(t)
    thd, ald = th.diff(t), al.diff(t)
    # Eqs. 3.12, 3.15, 3.16
    lag = Jeq * thd**2 / 2 + Js * (thd + ald) ** 2 / 2 - Ks * al**2 / 2
    # Eq. 3.9 (motor through gears; efficiencies reduce torque) and Eqs. 3.7-3.8 (R_s = 0)
    tau = eta_g * Kg * eta_m * kt * (V - Kg * km * thd) / Rm
    Q = {th: tau - Req * thd, al: sp.Integer(0)}
    eom = [sp.diff(lag.diff(q.diff(t)), t) - lag.diff(q) - Q[q] for q in (th, al)]
    x1, x2, x3, x4, a3, a4 = sp.symbols("x1 x2 x3 x4 a3 a4")
    rep = [(th.diff(t, 2), a3), (al.diff(t, 2), a4), (thd, x3), (ald, x4), (th, x1), (al, x2)]
    eom_x = [sp.expand(e.subs(rep)) for e in eom]
    sol = sp.solve(eom_x, [a3, a4], dict=True)[0]
    f = sp.Matrix([x3, x4, sp.simplify(sol[a3]), sp.simplify(sol[a4])])
    A = sp.simplify(f.jacobian([x1, x2, x3, x4]))
    B = sp.simplify(f.jacobian([V]))
    args = [syms[n] for n in PARAM_ORDER]
    return {
        "symbols": syms,
        "V": V,
        "eom": eom_x,
        "A": A,
        "B": B,
        "A_fn": sp.lambdify(args, A, "numpy"),
        "B_fn": sp.lambdify(args, B, "numpy"),
    }


class LumpedModel(Model):
    """The ``lumped`` model (see module docstring)."""

    def effective_Js(self) -> float:  # noqa: N802
        """Link inertia about the hub with the tip payload: ``Js + m_p L^2 + J_p``."""
        v = self.values
        return v["Js"] + v["payload_mass"] * v["L"] ** 2 + v["payload_inertia"]

    def _build_linear(self) -> LinearModel:
        eq = lumped_equations()
        vals = dict(self.values)
        vals["Js"] = self.effective_Js()
        args = [float(vals[n]) for n in PARAM_ORDER]
        A = np.asarray(eq["A_fn"](*args), dtype=float)
        B = np.asarray(eq["B_fn"](*args), dtype=float).reshape(4, 1)
        C = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
        return LinearModel(
            A,
            B,
            C,
            np.zeros((2, 1)),
            states=["theta", "alpha", "theta_dot", "alpha_dot"],
            inputs=["V"],
            outputs=["theta", "alpha"],
            name="lumped",
            roles={
                "hub_angle": "theta",
                "tip_deflection": "alpha",
                "hub_angle_output": "theta",
                "tip_deflection_output": "alpha",
            },
        )

    def flags(self) -> list[Diagnostic]:
        v = self.values
        out = []
        Jimp = implied_hub_inertia(Kg=v["Kg"], eta_g=v["eta_g"])
        if v["Jeq"] < 0.5 * Jimp:
            out.append(
                Diagnostic(
                    "flag",
                    "hub-inertia-inconsistent",
                    f"Jeq = {v['Jeq']:.3g} kg m^2 is far below what Kg = {v['Kg']:g} implies: "
                    f"eta_g Kg^2 Jm = {Jimp - SRV02_J_GEARS:.3g} kg m^2 (SRV02 Jm = 4.6e-7) plus gears "
                    f"gives ~{Jimp:.3g} kg m^2 (9.76e-5 is the SRV02's low-gear figure)",
                    {"Jeq": v["Jeq"], "J_implied": Jimp},
                )
            )
        link = TABLE_3_1_LINK
        EI = link["E"] * second_moment(link["width"], link["thickness"])
        w_link = clamped_first_mode(EI=EI, rhoA=link["m"] / link["L"], L=link["L"])
        w_model = math.sqrt(v["Ks"] / self.effective_Js())
        out.append(
            Diagnostic(
                "flag",
                "link-frequency-mismatch",
                f"Ks/Js gives a held-hub frequency of {w_model:.2f} rad/s (Table 3.1: "
                f"Ks = Js omega^2 with omega = {OMEGA_TABLE}), but the link described in "
                f"Table 3.1/Section 4.1 (2 cm x 1 mm steel, E = 180 GPa) has a clamped first "
                f"mode of {w_link:.2f} rad/s",
                {"omega_model": w_model, "omega_link": w_link, "omega_table": OMEGA_TABLE},
            )
        )
        return out


def _parameters() -> ParameterSet:
    pos = dict(low=0.0, low_inclusive=False)
    T = TABLE_3_1
    return ParameterSet(
        [
            Parameter(
                "Ks", T["Ks"], "N m/rad", "link stiffness Ks = Js omega^2 (Table 3.1)", **pos
            ),
            Parameter("Jeq", T["Jeq"], "kg m^2", "hub equivalent inertia (Table 3.1)", **pos),
            Parameter("Js", T["Js"], "kg m^2", "link inertia about the hub (Table 3.1)", **pos),
            Parameter("Req", T["Req"], "N m s/rad", "viscous friction (Table 3.1)", low=0.0),
            Parameter("Rm", T["Rm"], "ohm", "armature resistance (Table 3.1)", **pos),
            Parameter("kt", T["kt"], "N m/A", "motor torque constant (Table 3.1)", **pos),
            Parameter("km", T["km"], "V s/rad", "back-emf constant (Table 3.1)", **pos),
            Parameter("Kg", T["Kg"], "", "gear ratio (Table 3.1)", **pos),
            Parameter("eta_g", T["eta_g"], "", "gearbox efficiency (Table 3.1)", high=1.0, **pos),
            Parameter("eta_m", T["eta_m"], "", "motor efficiency (Table 3.1)", high=1.0, **pos),
            Parameter(
                "payload_mass",
                0.0,
                "kg",
                "tip payload mass at radius L: adds payload_mass*L^2 to Js (Ks unchanged)",
                low=0.0,
            ),
            Parameter("payload_inertia", 0.0, "kg m^2", "tip payload inertia: adds to Js", low=0.0),
            Parameter("L", TABLE_3_1_LINK["L"], "m", "link length (payload radius)", **pos),
        ]
    )


def _build(values: dict[str, Any]) -> Model:
    return LumpedModel("lumped", values, description=SPEC.description)


SPEC = ModelSpec(
    name="lumped",
    description="Thesis lumped-parameter model (Sec. 3.1, Appendix I): hub angle and tip "
    "deflection, derived with SymPy from the Lagrangian, motor of Eq. 3.9 folded in",
    parameters=_parameters(),
    build=_build,
)
