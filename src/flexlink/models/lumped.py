"""``lumped``: the thesis's two-degree-of-freedom lumped-parameter model (Section 3.1).

The equations are derived here with SymPy from the Lagrangian of Eqs. 3.10-3.24,

``L = 1/2 Jeq theta'^2 + 1/2 Js (theta' + alpha')^2 - 1/2 Ks alpha^2``,

with generalised forces ``Q_theta = tau - Req theta'`` and ``Q_alpha = 0`` (R_s = 0), and
the motor torque of Eq. 3.9 folded in as Appendix I does:
``tau = eta_g Kg eta_m kt (V - Kg km theta') / Rm``.

Derive once, then run fast numeric code: the derivation's inputs are written as
parameter-free text (:data:`DERIVATION`); the numeric code generated from it
(:func:`generated_source`) ships as ``_lumped_generated.py`` and is used whenever its
key, the SHA-256 of that text, matches. If the derivation changes, the code is
generated again once and kept in the user cache directory
(``$XDG_CACHE_HOME/flexlink``, else ``~/.cache/flexlink``); building ``lumped`` never
imports SymPy otherwise.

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
from ..bondgraph.params import Parameter, ParameterSet
from ..core.linear import LinearModel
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

__all__ = [
    "SPEC",
    "LumpedModel",
    "lumped_equations",
    "numeric_functions",
    "generated_source",
    "derivation_key",
    "DERIVATION",
    "PARAM_ORDER",
]

#: parameter symbols of the derivation, in the order of the lambdified functions
PARAM_ORDER = ("Ks", "Jeq", "Js", "Req", "Rm", "kt", "km", "Kg", "eta_g", "eta_m")


#: the derivation's inputs, parameter-free (the cache key of the generated code is their hash)
DERIVATION: dict[str, str] = {
    # Eqs. 3.12, 3.15, 3.16
    "lagrangian": "Jeq*thd**2/2 + Js*(thd + ald)**2/2 - Ks*al**2/2",
    # Eq. 3.9 (motor through gears; efficiencies reduce torque)
    "torque": "eta_g*Kg*eta_m*kt*(V - Kg*km*thd)/Rm",
    # Eqs. 3.7-3.8 (R_s = 0): generalised forces on theta and alpha
    "Q_theta": "tau - Req*thd",
    "Q_alpha": "0",
    "parameters": ",".join(PARAM_ORDER),
    "states": "theta,alpha,theta_dot,alpha_dot",
    "generator": "flexlink lumped v1",
}


def derivation_key() -> str:
    """SHA-256 of :data:`DERIVATION` (what the generated numeric code depends on)."""
    import hashlib
    import json

    return hashlib.sha256(json.dumps(DERIVATION, sort_keys=True).encode()).hexdigest()


@functools.lru_cache(maxsize=1)
def lumped_equations() -> dict[str, Any]:
    """Derive the lumped model symbolically (SymPy, cached) from :data:`DERIVATION`.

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
    V = sp.Symbol("V")
    th = sp.Function("theta")(t)
    al = sp.Function("alpha")(t)
    thd, ald = th.diff(t), al.diff(t)
    names = {**syms, "V": V, "th": th, "al": al, "thd": thd, "ald": ald}
    # our own constant text (not user input), parsed with the symbols above
    lag = sp.sympify(DERIVATION["lagrangian"], locals=names)
    tau = sp.sympify(DERIVATION["torque"], locals=names)
    Q = {
        th: sp.sympify(DERIVATION["Q_theta"], locals={**names, "tau": tau}),
        al: sp.sympify(DERIVATION["Q_alpha"], locals=names),
    }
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


def generated_source() -> str:
    """Python source of ``A_fn``/``B_fn`` generated from :func:`lumped_equations`."""
    import sympy as sp

    eq = lumped_equations()
    params = ", ".join(PARAM_ORDER)

    def rows(M: Any) -> str:
        lines = []
        for i in range(M.shape[0]):
            cells = ", ".join(sp.pycode(M[i, j]) for j in range(M.shape[1]))
            lines.append(f"        [{cells}],")
        return "\n".join(lines)

    return (
        '"""Numeric code generated by flexlink.models.lumped.generated_source(); do not edit."""\n\n'
        f'KEY = "{derivation_key()}"\n\n\n'
        f"def A_fn({params}):\n    return [\n{rows(eq['A'])}\n    ]\n\n\n"
        f"def B_fn({params}):\n    return [\n{rows(eq['B'])}\n    ]\n"
    )


def _cache_dir() -> str:
    import os

    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "flexlink")


def _exec_source(text: str, origin: str) -> dict[str, Any]:
    ns: dict[str, Any] = {}
    exec(compile(text, origin, "exec"), ns)  # noqa: S102 - code flexlink generated itself
    return ns


@functools.lru_cache(maxsize=1)
def numeric_functions() -> tuple[Any, Any]:
    """``(A_fn, B_fn)``: the shipped generated code, the user cache, or a fresh derivation."""
    import os

    key = derivation_key()
    try:
        from . import _lumped_generated as gen

        if gen.KEY == key:
            return gen.A_fn, gen.B_fn
    except ImportError:  # pragma: no cover - a partial install
        pass
    path = os.path.join(_cache_dir(), f"lumped-{key[:16]}.py")
    try:
        with open(path, encoding="utf-8") as fh:
            ns = _exec_source(fh.read(), path)
        if ns.get("KEY") == key:
            return ns["A_fn"], ns["B_fn"]
    except (OSError, SyntaxError, ValueError):
        pass
    text = generated_source()
    try:
        from .._io import atomic_write

        os.makedirs(os.path.dirname(path), exist_ok=True)
        atomic_write(path, lambda tmp: open(tmp, "w", encoding="utf-8").write(text))
    except OSError:  # a read-only home: derive again next time
        pass
    ns = _exec_source(text, path)
    return ns["A_fn"], ns["B_fn"]


_C = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])


class LumpedModel(Model):
    """The ``lumped`` model (see module docstring)."""

    def effective_Js(self) -> float:  # noqa: N802
        """Link inertia about the hub with the tip payload: ``Js + m_p L^2 + J_p``."""
        v = self.values
        return v["Js"] + v["payload_mass"] * v["L"] ** 2 + v["payload_inertia"]

    def _build_linear(self) -> LinearModel:
        A_fn, B_fn = numeric_functions()
        vals = dict(self.values)
        vals["Js"] = self.effective_Js()
        args = [float(vals[n]) for n in PARAM_ORDER]
        A = np.asarray(A_fn(*args), dtype=float)
        B = np.asarray(B_fn(*args), dtype=float).reshape(4, 1)
        C = _C.copy()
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

    def linearize_many(self, samples: Any) -> tuple[np.ndarray, ...]:
        """Stacked ``(A, B, C, D)`` for parameter sample arrays: the generated numeric
        functions evaluated once on the arrays (the same expressions as one sample at a
        time, element by element).

        Examples
        --------
        >>> import numpy as np
        >>> from flexlink.models.registry import load_model
        >>> m = load_model("lumped")
        >>> A, B, C, D = m.linearize_many({"Ks": np.array([1.0, 2.0])})
        >>> A.shape, float(A[1, 2, 1]) == float(load_model("lumped", {"Ks": 2.0}).linearize().A[2, 1])
        ((2, 4, 4), True)
        """
        arrs = {k: np.asarray(v, dtype=float).reshape(-1) for k, v in samples.items()}
        unknown = sorted(set(arrs) - set(self.values))
        if unknown:
            raise KeyError(f"lumped has no parameter {unknown[0]!r}")
        sizes = {a.size for a in arrs.values()}
        if len(sizes) > 1:
            raise ValueError(f"parameter sample arrays differ in length: {sorted(sizes)}")
        N = sizes.pop() if sizes else 1
        v = {k: arrs.get(k, self.values[k]) for k in self.values}
        v["Js"] = v["Js"] + v["payload_mass"] * v["L"] ** 2 + v["payload_inertia"]
        A_fn, B_fn = numeric_functions()
        args = [np.broadcast_to(np.asarray(v[n], dtype=float), (N,)) for n in PARAM_ORDER]
        A = np.stack(
            [np.stack([np.broadcast_to(e, (N,)) for e in row], -1) for row in A_fn(*args)], 1
        )
        B = np.stack(
            [np.stack([np.broadcast_to(e, (N,)) for e in row], -1) for row in B_fn(*args)], 1
        )
        C = np.broadcast_to(_C, (N, 2, 4)).copy()
        return A.astype(float), B.astype(float), C, np.zeros((N, 2, 1))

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
