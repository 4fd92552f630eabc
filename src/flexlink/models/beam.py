"""``beam``: a physically consistent flexible link of N finite beam elements on a hub.

The link is clamped to a hub at ``x = 0`` and free at ``x = L``. Transverse
displacements ``w`` are *absolute* (inertial frame, small angles), so a rigid rotation
of the hub by ``theta`` is ``w = x theta, psi = theta`` and the rigid-body mode is kept
exactly: the hub node's ``w`` is fixed (the link turns about the hub axis) and its
rotation is the hub angle ``theta``.

Two assembly paths give the same model (tests check the transfer functions agree):

- ``assembly = bondgraph``: element capsules with 4-port I-fields (consistent mass)
  and C-fields (stiffness) on node junctions, through the engine's numeric path
  (:mod:`flexlink.models.beam_bg`). States are the engine's: merged node
  displacements ``el.k.C.q[w2]``, ``el.k.C.q[p2]`` (hub angle ``el.1.C.q[p1]``) and
  generalised momenta ``el.k.M.p[...]``.
- ``assembly = direct``: :func:`flexlink.models.fe.beam_structure` builds ``M, K`` from
  :mod:`flexlink.models.fe` (banded) and :func:`mechanical_linear_model` adds motor,
  gears, modal damping and outputs. States: ``hub.theta`` (unless ``hub=clamped``),
  ``node1.w``, ``node1.psi``, ..., then their velocities (``hub.theta_dot``, ...), then
  ``motor.i`` (armature current, A) when ``La > 0``.
- ``assembly = auto`` (default): the bond graph at every N (the engine eliminates the
  merged inertias in flow coordinates and factorises the banded generalised inertia by
  a banded LU; ``assembly = direct`` gives the same model, to the eigensolver's accuracy).

Examples
--------
>>> from flexlink.models.registry import load_model
>>> lin = load_model("beam", {"N": 4}).linearize()
>>> lin.n_states, lin.inputs, lin.outputs
(18, ['V'], ['theta', 'alpha', 'tip_displacement', 'root_strain'])
>>> lin.roles["hub_angle"], lin.meta["assembly"]
('el.1.C.q[p1]', 'bondgraph')
>>> load_model("beam", {"N": 4, "assembly": "direct"}).linearize().states[:3]
['hub.theta', 'node1.w', 'node1.psi']
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..bondgraph.diagnostics import Diagnostic
from ..bondgraph.params import Parameter, ParameterSet
from ..core.linear import LinearModel
from ..errors import ParameterError
from . import fe
from .base import Model, ModelSpec
from .beam_bg import beam_graph, beam_linear_from_graph
from .params_sets import (
    CONSISTENT,
    OMEGA_TABLE,
    SRV02_J_GEARS,
    TABLE_3_1,
    TABLE_3_1_LINK,
    clamped_first_mode,
    implied_hub_inertia,
    second_moment,
    thickness_for_clamped_mode,
)

__all__ = [
    "SPEC",
    "BeamModel",
    "LinkSpec",
    "mechanical_linear_model",
    "link_parameters",
    "motor_parameters",
    "resolve_link_values",
    "link_flags",
]

_T = TABLE_3_1
_L = TABLE_3_1_LINK
_RHO_DEFAULT = _L["m"] / (_L["L"] * _L["width"] * _L["thickness"])


def link_parameters() -> list[Parameter]:
    """Link, payload, damping and parameter-set parameters shared by ``beam`` and
    ``assumed-modes``."""
    pos = dict(low=0.0, low_inclusive=False)
    return [
        Parameter("L", _L["L"], "m", "link length (Table 3.1)", **pos),
        Parameter("width", _L["width"], "m", "link width (Section 4.1: 2 cm)", **pos),
        Parameter("thickness", _L["thickness"], "m", "link thickness (Section 4.1: 1 mm)", **pos),
        Parameter("E", _L["E"], "Pa", "Young's modulus (steel, 180 GPa as in Section 3.2)", **pos),
        Parameter(
            "m",
            _L["m"],
            "kg",
            "link mass (Table 3.1); setting m determines rho = m/(L width thickness)",
            **pos,
        ),
        Parameter(
            "rho",
            _RHO_DEFAULT,
            "kg/m^3",
            "link density; default follows from m; setting rho determines m "
            "(set m or rho, not both)",
            **pos,
        ),
        Parameter(
            "zeta",
            0.0,
            "",
            "modal damping ratio of every flexible mode (0: undamped, as lumped's R_s = 0)",
            low=0.0,
            high=1.0,
        ),
        Parameter("payload_mass", 0.0, "kg", "tip payload mass at x = L", low=0.0),
        Parameter(
            "payload_inertia", 0.0, "kg m^2", "tip payload inertia about its centre", low=0.0
        ),
        Parameter(
            "hub",
            "motor",
            "",
            "motor: Table 3.1 servo and gears drive the hub; free: hub of inertia J_hub "
            "turning freely (input: hub torque tau); clamped: hub fixed (input: tip force F_tip)",
            kind="choice",
            choices=("motor", "free", "clamped"),
        ),
        Parameter(
            "J_hub",
            _T["Jeq"],
            "kg m^2",
            "hub inertia at the load shaft incl. reflected motor and gears (Table 3.1 J_eqv; "
            "params=consistent: 2.08e-3)",
            low=0.0,
        ),
        Parameter(
            "params",
            "thesis",
            "",
            "thesis: Table 3.1 as printed; consistent: J_hub = 2.08e-3 kg m^2 and E such that "
            "EI = 0.1333 N m^2 (clamped first mode 18.5 rad/s); explicit --set values win",
            kind="choice",
            choices=("thesis", "consistent"),
        ),
    ]


def motor_parameters() -> list[Parameter]:
    """Table 3.1 servo-motor and gear parameters (plus the armature inductance)."""
    pos = dict(low=0.0, low_inclusive=False)
    return [
        Parameter("Rm", _T["Rm"], "ohm", "armature resistance (Table 3.1)", **pos),
        Parameter("kt", _T["kt"], "N m/A", "motor torque constant (Table 3.1)", **pos),
        Parameter("km", _T["km"], "V s/rad", "back-emf constant (Table 3.1)", **pos),
        Parameter(
            "Kg", _T["Kg"], "", "gear ratio: motor speed = Kg x hub speed (Table 3.1)", **pos
        ),
        Parameter(
            "eta_g", _T["eta_g"], "", "gearbox efficiency: torque loss (Table 3.1)", high=1.0, **pos
        ),
        Parameter(
            "eta_m", _T["eta_m"], "", "motor efficiency: torque loss (Table 3.1)", high=1.0, **pos
        ),
        Parameter(
            "Req", _T["Req"], "N m s/rad", "viscous friction at the hub (Table 3.1)", low=0.0
        ),
        Parameter("La", 0.0, "H", "armature inductance (0: current follows voltage)", low=0.0),
    ]


def resolve_link_values(values: Mapping[str, Any], explicit: set[str]) -> dict[str, Any]:
    """Apply ``params=consistent`` and the ``m``/``rho`` rule to resolved values.

    Parameters
    ----------
    values : mapping
        Parameter values after type/range validation (defaults filled in).
    explicit : set of str
        Names the user set explicitly (``--set``); these win over the parameter set.

    Raises
    ------
    ParameterError
        If both ``m`` and ``rho`` are set explicitly.
    """
    out = dict(values)
    if out.get("params") == "consistent":
        for key, val in CONSISTENT.items():
            if key not in explicit:
                out[key] = val
    if "m" in explicit and "rho" in explicit:
        raise ParameterError(
            "parameters 'm' and 'rho' both set: set either the link mass m or the density rho "
            "(the other follows from L, width and thickness)"
        )
    vol = out["L"] * out["width"] * out["thickness"]
    if "rho" in explicit:
        out["m"] = out["rho"] * vol
    else:
        out["rho"] = out["m"] / vol
    return out


def _check_mass_density(values: Mapping[str, Any]) -> None:
    vol = values["L"] * values["width"] * values["thickness"]
    if not math.isclose(values["m"], values["rho"] * vol, rel_tol=1e-9):
        raise ParameterError(
            f"parameters 'm' = {values['m']:g} kg and 'rho' = {values['rho']:g} kg/m^3 disagree "
            f"(rho*L*width*thickness = {values['rho'] * vol:g} kg): set only one of them"
        )


@dataclass(frozen=True)
class LinkSpec(ModelSpec):
    """A :class:`ModelSpec` that applies :func:`resolve_link_values` (knows what was set)."""

    def load(self, overrides: Mapping[str, Any] | None = None) -> Model:
        overrides = dict(overrides or {})
        values = self.parameters.resolve(overrides)
        return self.build(resolve_link_values(values, set(overrides)))


# ---------------------------------------------------------------------------
# second order -> first-order LinearModel (motor, gears, damping, outputs)
# ---------------------------------------------------------------------------
def mechanical_linear_model(
    structure: fe.BeamStructure,
    values: Mapping[str, Any],
    *,
    name: str,
    state_prefix_names: Sequence[str] | None = None,
) -> LinearModel:
    """First-order ``LinearModel`` of a hub-and-link structure with motor and damping.

    ``x = [q, q_dot (, i)]``. With ``hub=motor`` the Table 3.1 servo drives the hub DOF
    through gears of speed ratio ``Kg`` whose losses reduce torque:
    ``tau = eta_g eta_m Kg kt i``, ``La di/dt = V - Rm i - km Kg theta_dot`` (with
    ``La = 0``: ``i = (V - km Kg theta_dot) / Rm``), plus hub friction ``-Req theta_dot``.
    ``hub=free``: input hub torque ``tau``; ``hub=clamped``: input tip force ``F_tip``.
    Outputs: ``theta``, ``alpha = (w(L) - L theta) / L``, ``tip_displacement = w(L) - L theta``
    and ``root_strain = (thickness / 2) kappa(0)``.
    """
    M, K = structure.M, structure.K
    n = M.shape[0]
    dofs = list(state_prefix_names or structure.dofs)
    hub_mode = values["hub"]
    hub = structure.hub
    solver = fe.MassSolver(M)
    Kd = K.toarray() if sp.issparse(K) else np.asarray(K, float)

    # input and hub-damping vectors in the DOF space
    f_in = np.zeros(n)
    c_hub = 0.0
    f_cur = np.zeros(n)  # force per ampere (La > 0)
    use_current = hub_mode == "motor" and values["La"] > 0
    if hub_mode == "motor":
        gain = values["eta_g"] * values["eta_m"] * values["Kg"] * values["kt"]
        if use_current:
            f_cur[hub] = gain
            c_hub = values["Req"]
        else:
            f_in[hub] = gain / values["Rm"]
            c_hub = values["Req"] + gain * values["Kg"] * values["km"] / values["Rm"]
        inputs = ["V"]
    elif hub_mode == "free":
        f_in[hub] = 1.0
        inputs = ["tau"]
    else:
        f_in[:] = structure.tip_w
        inputs = ["F_tip"]

    e_hub = np.zeros(n)
    if hub is not None:
        e_hub[hub] = 1.0
    UTK = solver.solve_UT(Kd)
    MinvK = solver.solve_U(UTK)
    sol = solver.solve(np.column_stack([f_in, e_hub]))
    Minv_f = sol[:, 0]
    Minv_hub = sol[:, 1]

    nx = 2 * n + (1 if use_current else 0)
    A = np.zeros((nx, nx))
    idx = np.arange(n)
    A[idx, n + idx] = 1.0
    A[n : 2 * n, :n] = -MinvK
    if values["zeta"] > 0:
        A[n : 2 * n, n : 2 * n] = -fe.modal_damping_term(
            solver, UTK, values["zeta"], structure.n_rigid
        )
    if hub is not None and c_hub:
        A[n : 2 * n, n + hub] -= c_hub * Minv_hub
    B = np.zeros((nx, 1))
    if use_current:
        A[n : 2 * n, 2 * n] = (
            values["eta_g"] * values["eta_m"] * values["Kg"] * values["kt"] * (Minv_hub)
        )
        La = values["La"]
        A[2 * n, 2 * n] = -values["Rm"] / La
        A[2 * n, n + hub] = -values["km"] * values["Kg"] / La
        B[2 * n, 0] = 1.0 / La
    else:
        B[n : 2 * n, 0] = Minv_f

    L = values["L"]
    theta_row = e_hub
    rel_tip = structure.tip_w - L * theta_row
    C = np.zeros((4, nx))
    C[0, :n] = theta_row
    C[1, :n] = rel_tip / L
    C[2, :n] = rel_tip
    C[3, :n] = 0.5 * values["thickness"] * structure.root_curvature
    states = dofs + [d + "_dot" for d in dofs] + (["motor.i"] if use_current else [])
    roles = {"hub_angle_output": "theta", "tip_deflection_output": "alpha"}
    if hub is not None:
        roles["hub_angle"] = dofs[hub]
    return LinearModel(
        A,
        B,
        C,
        np.zeros((4, 1)),
        states=states,
        inputs=inputs,
        outputs=["theta", "alpha", "tip_displacement", "root_strain"],
        name=name,
        roles=roles,
        meta={"n_rigid": structure.n_rigid, "dofs": dofs, "assembly": "direct"},
    )


# ---------------------------------------------------------------------------
# flags shared with assumed-modes
# ---------------------------------------------------------------------------
def link_flags(values: Mapping[str, Any]) -> list[Diagnostic]:
    """Table 3.1 inconsistencies visible in ``values`` (hub inertia, link frequency)."""
    out: list[Diagnostic] = []
    EI = values["E"] * second_moment(values["width"], values["thickness"])
    rhoA = values["m"] / values["L"]
    w1 = clamped_first_mode(EI=EI, rhoA=rhoA, L=values["L"])
    if abs(w1 - OMEGA_TABLE) > 0.02 * OMEGA_TABLE:
        h = thickness_for_clamped_mode(
            OMEGA_TABLE, E=values["E"], width=values["width"], m=values["m"], L=values["L"]
        )
        out.append(
            Diagnostic(
                "flag",
                "link-frequency-mismatch",
                f"the link as specified (EI = {EI:.4g} N m^2, m = {values['m']:g} kg, "
                f"L = {values['L']:g} m) has a clamped first mode of {w1:.2f} rad/s, not "
                f"Table 3.1's {OMEGA_TABLE} rad/s (a thickness of {h * 1e3:.3f} mm would give "
                "it; --set params=consistent uses EI = 0.1333 N m^2)",
                {"omega_clamped": w1, "omega_table": OMEGA_TABLE, "thickness_for_table": h},
            )
        )
    if values.get("hub") == "motor":
        Jimp = implied_hub_inertia(Kg=values["Kg"], eta_g=values["eta_g"])
        if values["J_hub"] < 0.5 * Jimp:
            out.append(
                Diagnostic(
                    "flag",
                    "hub-inertia-inconsistent",
                    f"J_hub = {values['J_hub']:.3g} kg m^2 is far below what Kg = "
                    f"{values['Kg']:g} implies: eta_g Kg^2 Jm = "
                    f"{Jimp - SRV02_J_GEARS:.3g} kg m^2 (SRV02 Jm = 4.6e-7) plus gears gives "
                    f"~{Jimp:.3g} kg m^2 (9.76e-5 is the SRV02's low-gear figure)",
                    {"J_hub": values["J_hub"], "J_implied": Jimp},
                )
            )
    return out


# ---------------------------------------------------------------------------
# the model
# ---------------------------------------------------------------------------
#: largest N for which ``assembly = auto`` builds the beam through the bond graph (every N)
AUTO_BONDGRAPH_MAX_N = 5000


class BeamModel(Model):
    """The ``beam`` model (see module docstring)."""

    def _build_linear(self) -> LinearModel:
        _check_mass_density(self.values)
        if self.assembly() == "bondgraph":
            return beam_linear_from_graph(self.values)
        return mechanical_linear_model(fe.beam_structure(self.values), self.values, name="beam")

    def assembly(self) -> str:
        """``bondgraph`` or ``direct``: the path that builds the linear model.

        ``auto`` (the default) takes the bond graph (element capsules with 4-port I- and
        C-fields, through the engine's numeric path) up to ``AUTO_BONDGRAPH_MAX_N``
        elements, i.e. at every N the parameter allows (the direct banded assembly gives
        the same eigenvalues and transfer functions; tests check it).
        """
        choice = self.values.get("assembly", "auto")
        if choice == "auto":
            return "bondgraph" if int(self.values["N"]) <= AUTO_BONDGRAPH_MAX_N else "direct"
        return choice

    @property
    def graph(self):  # type: ignore[override]
        """The bond graph of the link (built on demand; None for ``assembly = direct``)."""
        if self.assembly() != "bondgraph":
            return None
        if self._graph is None:
            self._graph = beam_graph(self.values)
        return self._graph

    @graph.setter
    def graph(self, value):  # the base class assigns None
        self._graph = value

    def structure(self) -> fe.BeamStructure:
        """The second-order structure ``(M, K)`` behind the model."""
        return fe.beam_structure(self.values)

    def flags(self) -> list[Diagnostic]:
        return link_flags(self.values)


def _parameters() -> ParameterSet:
    pos = dict(low=0.0, low_inclusive=False)
    return ParameterSet(
        [
            Parameter("N", 10, "", "number of finite elements", kind="integer", low=1, high=5000),
            Parameter(
                "theory",
                "euler-bernoulli",
                "",
                "beam theory: euler-bernoulli, rayleigh (adds rotary inertia) or timoshenko "
                "(adds shear and rotary inertia)",
                kind="choice",
                choices=fe.THEORIES,
            ),
            *link_parameters(),
            Parameter("G", 70e9, "Pa", "shear modulus (timoshenko; steel E/(2(1+0.29)))", **pos),
            Parameter(
                "shear_factor", 5.0 / 6.0, "", "shear correction factor (rectangle: 5/6)", **pos
            ),
            *motor_parameters(),
            Parameter(
                "assembly",
                "auto",
                "",
                "how the linear model is built: bondgraph (element capsules through the "
                "engine), direct (banded M, K assembly), or auto (bondgraph at every N)",
                kind="choice",
                choices=("auto", "bondgraph", "direct"),
            ),
        ]
    )


def _build(values: dict[str, Any]) -> Model:
    _check_mass_density(values)
    return BeamModel("beam", values, description=SPEC.description)


SPEC = LinkSpec(
    name="beam",
    description="Physically consistent flexible link: N finite beam elements "
    "(Euler-Bernoulli/Rayleigh/Timoshenko) on a motor-driven, free or clamped hub",
    parameters=_parameters(),
    build=_build,
)
