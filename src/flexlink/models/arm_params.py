"""Parameters of the ``arm`` model: names with a 1-based link/joint suffix, and named sets.

A parameter of link or joint ``k`` is written ``NAME_k`` (``L_2``, ``joint_1``); the name
without suffix sets every ``k``. Values are looked up in this order: the user's ``NAME_k``,
the user's ``NAME``, the named set's ``NAME_k``, the set's ``NAME``, the default.

A link is described either by its section (``EI_k``, ``rhoA_k``, plus ``rhoI_k``, ``kGA_k``
for the thicker theories) or by geometry and material (``width_k``, ``thickness_k``,
``E_k``, ``rho_k``, ``G_k``); the user giving both for one link is an error. A user's
description replaces the set's for that link.

Named sets (``params``):

- ``deluca``: the two-link arm of De Luca & Siciliano, "Closed-form dynamic model of planar
  multilink lightweight robots", IEEE Trans. SMC 21(4), 1991, Section V: L = 0.5 m,
  rhoA = 0.2 kg/m, EI = 1 N m^2 on both links, J_rotor = 0.1 kg m^2 on both joints (their
  hub inertias), the elbow hub (second servo) 1 kg, payload 0.1 kg and 5e-4 kg m^2,
  torque-driven.
- ``2dsfl``: the Quanser 2-DOF Serial Flexible Link with the setup variables of the lab's
  run ``lqr_full_10deg.mat`` (see :data:`TWO_DSFL` for every value and how it follows).
- ``thesis``: one link, the thesis's Table 3.1 link on the SRV02 servo, voltage-driven
  (``arm`` with ``n_links = 1`` then equals ``beam``).

Examples
--------
>>> cfg = resolve_arm({"params": "deluca", "joint_2": "free", "q_2": "0.3"})
>>> cfg.n_links, cfg.joints[1].joint, cfg.joints[1].q, cfg.links[0].EI
(2, 'free', 0.3, 1.0)
>>> resolve_arm({"q_3": 0.1})
Traceback (most recent call last):
...
flexlink.errors.ParameterError: parameter 'q_3': joint 3 does not exist (n_links = 2)
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..bondgraph.params import Parameter, ParameterSet
from ..errors import ParameterError
from .fe import THEORIES
from .params_sets import TABLE_3_1, TABLE_3_1_LINK

__all__ = [
    "ArmConfig",
    "LinkConfig",
    "JointConfig",
    "PARAMETER_SETS",
    "DELUCA",
    "TWO_DSFL",
    "THESIS",
    "arm_parameters",
    "resolve_arm",
    "GLOBAL_NAMES",
    "LINK_NAMES",
    "JOINT_NAMES",
    "MAX_LINKS",
]

MAX_LINKS = 6
_POS = dict(low=0.0, low_inclusive=False)
_NONNEG = dict(low=0.0)
_RHO_THESIS = TABLE_3_1_LINK["m"] / (
    TABLE_3_1_LINK["L"] * TABLE_3_1_LINK["width"] * TABLE_3_1_LINK["thickness"]
)

#: De Luca & Siciliano (1991), Section V (two-link arm).
DELUCA: dict[str, Any] = {
    "n_links": 2,
    "L": 0.5,
    "rhoA": 0.2,
    "EI": 1.0,
    "J_rotor": 0.1,
    "m_hub": 1.0,
    "J_stator": 0.0,
    "payload_mass": 0.1,
    "payload_inertia": 5e-4,
    "drive": "torque",
    "joint": "driven",
    "b": 0.0,
}

# ---------------------------------------------------------------------------
# Quanser 2DSFL: values recorded in ../shared/data/2dsfl/lqr_full_10deg.mat
# ---------------------------------------------------------------------------
_L1, _L2 = 0.202, 0.20185  # file: L1, L2 (m)
_KS1, _KS2 = 39.957193021017844, 6.857750992455394  # file: Ks1, Ks2 (N m/rad)
_J11, _J12 = 0.06353616, 0.170434272  # file: hub and link-side inertia, stage 1
_J21, _J22 = 0.00301955, 0.006438700964166668  # file: the same, stage 2
_RHOA2 = 3.0 * _J22 / _L2**3  # link 2 uniform with the lab's J22 about joint 2
_M2 = _RHOA2 * _L2
# what the lab's J12 holds beyond link 1 itself and link 2 at the straight pose: the
# second servo (mass at link 1's tip; its rotor inertia J21 is counted separately)
_J_OUTBOARD = _M2 * (_L1**2 + _L1 * _L2 + _L2**2 / 3.0) + _J21
_M_HUB2 = (_J12 - _RHOA2 * _L1**3 / 3.0 - _J_OUTBOARD) / _L1**2

#: the Quanser 2DSFL. From the lab's file: ``L_k`` (L1, L2); ``EI_k = Ks_k L_k / 3`` (a
#: clamped link's tip-load stiffness 3 EI / L equals the lab's torsional ``Ks_k``, which the
#: lab defines on the tip deflection angle); ``J_rotor_k`` = the lab's hub inertias ``J11``,
#: ``J21``; ``b_k`` = the lab's hub viscous coefficients ``B11`` = 4, ``B21`` = 1.5 N m s/rad;
#: ``Kg_k`` (Kg1 = 100, Kg2 = 50) and ``kt_k = Ktg_k / Kg_k`` with the lab's output torque
#: constants ``Ktg1`` = 8.925, ``Ktg2`` = 0.87 N m/A (efficiencies folded in, so
#: ``eta_g = eta_m = 1``); current-driven (the rig's amplifiers are current-commanded).
#: Not in the file, and chosen here: link 2 uniform with ``rhoA_2 = 3 J22 / L2^3`` (all of
#: the lab's J22 distributed along the link, no payload), link 1 of the same ``rhoA``; the
#: second servo's mass ``m_hub_2`` such that the rigid inertia about joint 1 at the
#: straight pose equals the lab's ``J12``; ``zeta_k`` = 0.02 (the measured ring-down has
#: "zeta of a few percent", data README). Quanser's published link geometry was not
#: available offline: the set is in section form (EI, rhoA).
TWO_DSFL: dict[str, Any] = {
    "n_links": 2,
    "L_1": _L1,
    "L_2": _L2,
    "EI_1": _KS1 * _L1 / 3.0,
    "EI_2": _KS2 * _L2 / 3.0,
    "rhoA": _RHOA2,
    "J_rotor_1": _J11,
    "J_rotor_2": _J21,
    "m_hub": _M_HUB2,
    "J_stator": 0.0,
    "payload_mass": 0.0,
    "payload_inertia": 0.0,
    "b_1": 4.0,
    "b_2": 1.5,
    "Kg_1": 100.0,
    "Kg_2": 50.0,
    "kt_1": 8.924999999999999 / 100.0,
    "kt_2": 0.8699999999999999 / 50.0,
    "eta_g": 1.0,
    "eta_m": 1.0,
    "drive": "current",
    "joint": "driven",
    "zeta": 0.02,
}

#: one link: the thesis's Table 3.1 link (geometry form) on the SRV02 (voltage drive).
THESIS: dict[str, Any] = {
    "n_links": 1,
    "L": TABLE_3_1_LINK["L"],
    "width": TABLE_3_1_LINK["width"],
    "thickness": TABLE_3_1_LINK["thickness"],
    "E": TABLE_3_1_LINK["E"],
    "rho": _RHO_THESIS,
    "J_rotor": TABLE_3_1["Jeq"],
    "m_hub": 0.0,
    "J_stator": 0.0,
    "payload_mass": 0.0,
    "payload_inertia": 0.0,
    "drive": "voltage",
    "joint": "driven",
    "b": TABLE_3_1["Req"],
}

PARAMETER_SETS: dict[str, dict[str, Any]] = {
    "deluca": DELUCA,
    "2dsfl": TWO_DSFL,
    "thesis": THESIS,
}

_SECTION = ("EI", "rhoA", "rhoI", "kGA")
_GEOMETRY = ("width", "thickness", "E", "rho", "G")


def _global_parameters() -> list[Parameter]:
    return [
        Parameter(
            "params",
            "deluca",
            "",
            "named parameter set: deluca (De Luca & Siciliano 1991, two links, torque), "
            "2dsfl (Quanser 2DSFL from the lab's file, current), thesis (one Table 3.1 link "
            "on the SRV02, voltage); explicit --set values win",
            kind="choice",
            choices=tuple(PARAMETER_SETS),
        ),
        Parameter(
            "n_links",
            2,
            "",
            "number of links (default: the set's)",
            kind="integer",
            low=1,
            high=MAX_LINKS,
        ),
        Parameter(
            "discretisation",
            "fe",
            "",
            "fe (N_k finite elements per link) or assumed-modes (n_modes_k clamped-free modes)",
            kind="choice",
            choices=("fe", "assumed-modes"),
        ),
        Parameter(
            "theory",
            "euler-bernoulli",
            "",
            "beam theory of every link (assumed-modes: euler-bernoulli or rayleigh)",
            kind="choice",
            choices=THEORIES,
        ),
        Parameter(
            "plane",
            "horizontal",
            "",
            "horizontal (no gravity) or vertical (gravity -y, the straight arm along +x)",
            kind="choice",
            choices=("horizontal", "vertical"),
        ),
        Parameter("gravity", 9.81, "m/s^2", "gravity in a vertical plane", **_NONNEG),
        Parameter("payload_mass", 0.0, "kg", "payload mass at the last link's tip", **_NONNEG),
        Parameter("payload_inertia", 0.0, "kg m^2", "payload inertia about its centre", **_NONNEG),
    ]


def _link_parameters() -> list[Parameter]:
    return [
        Parameter("L", 0.5, "m", "link length", **_POS),
        Parameter("EI", 1.0, "N m^2", "bending stiffness (section form)", **_POS),
        Parameter("rhoA", 0.2, "kg/m", "mass per length (section form)", **_POS),
        Parameter(
            "rhoI", 0.0, "kg m", "rotary inertia per length (section form; rayleigh)", **_NONNEG
        ),
        Parameter(
            "kGA", 0.0, "N", "shear stiffness kappa G A (section form; timoshenko)", **_NONNEG
        ),
        Parameter("width", TABLE_3_1_LINK["width"], "m", "section width (geometry form)", **_POS),
        Parameter(
            "thickness",
            TABLE_3_1_LINK["thickness"],
            "m",
            "section thickness (geometry form)",
            **_POS,
        ),
        Parameter("E", TABLE_3_1_LINK["E"], "Pa", "Young's modulus (geometry form)", **_POS),
        Parameter("rho", _RHO_THESIS, "kg/m^3", "density (geometry form)", **_POS),
        Parameter("G", 70e9, "Pa", "shear modulus (geometry form; timoshenko)", **_POS),
        Parameter("shear_factor", 5.0 / 6.0, "", "shear correction factor (rectangle 5/6)", **_POS),
        Parameter(
            "zeta", 0.0, "", "modal damping ratio of the link's clamped modes", low=0.0, high=1.0
        ),
        Parameter("N", 8, "", "finite elements on the link", kind="integer", low=1, high=200),
        Parameter(
            "rigid",
            "false",
            "",
            "true: the link is rigid (no elastic coordinates; its mass, first moment and "
            "inertia with the point masses it carries kept exactly)",
            kind="choice",
            choices=("false", "true"),
        ),
        Parameter("n_modes", 4, "", "assumed modes on the link", kind="integer", low=1, high=30),
    ]


def _joint_parameters() -> list[Parameter]:
    return [
        Parameter(
            "J_rotor",
            0.1,
            "kg m^2",
            "inertia turning with link k's root (hub and reflected rotor)",
            **_NONNEG,
        ),
        Parameter(
            "m_hub", 0.0, "kg", "mass of joint k's servo at link k-1's tip (k > 1)", **_NONNEG
        ),
        Parameter(
            "J_stator", 0.0, "kg m^2", "joint k's housing, rigid on link k-1's tip", **_NONNEG
        ),
        Parameter(
            "joint",
            "driven",
            "",
            "driven (input acts), free (frictionless pin, no input) or locked (angle held at "
            "q_k; at the base: the root clamped)",
            kind="choice",
            choices=("driven", "free", "locked"),
        ),
        Parameter(
            "drive",
            "torque",
            "",
            "torque (input tau_k, N m), current (current_k, A) or voltage (voltage_k, V)",
            kind="choice",
            choices=("torque", "current", "voltage"),
        ),
        Parameter("b", 0.0, "N m s/rad", "viscous friction at the joint", **_NONNEG),
        Parameter("kt", TABLE_3_1["kt"], "N m/A", "motor torque constant", **_POS),
        Parameter("Kg", TABLE_3_1["Kg"], "", "gear ratio", **_POS),
        Parameter("eta_g", TABLE_3_1["eta_g"], "", "gearbox efficiency", high=1.0, **_POS),
        Parameter("eta_m", TABLE_3_1["eta_m"], "", "motor efficiency", high=1.0, **_POS),
        Parameter("Rm", TABLE_3_1["Rm"], "ohm", "armature resistance (voltage drive)", **_POS),
        Parameter("La", 0.0, "H", "armature inductance (voltage drive; 0: none)", **_NONNEG),
        Parameter("km", TABLE_3_1["km"], "V s/rad", "back-emf constant (voltage drive)", **_POS),
        Parameter(
            "q",
            0.0,
            "rad",
            "joint angle of the pose: the point of linearisation and the initial state",
        ),
    ]


GLOBAL_NAMES = tuple(p.name for p in _global_parameters())
LINK_NAMES = tuple(p.name for p in _link_parameters())
JOINT_NAMES = tuple(p.name for p in _joint_parameters())


def arm_parameters() -> ParameterSet:
    """The parameters (base names; ``NAME_k`` sets link/joint ``k`` only)."""
    out = []
    for p in _global_parameters():
        out.append(p)
    for p in _link_parameters():
        out.append(dataclasses.replace(p, description=f"link k: {p.description} (NAME_k)"))
    for p in _joint_parameters():
        out.append(dataclasses.replace(p, description=f"joint k: {p.description} (NAME_k)"))
    return ParameterSet(out)


_PARAMS = {p.name: p for p in (*_global_parameters(), *_link_parameters(), *_joint_parameters())}
_SUFFIX = re.compile(r"^(?P<base>.+)_(?P<k>[0-9]+)$")


@dataclass(frozen=True)
class LinkConfig:
    """Link ``k``'s resolved values (section form: ``EI``, ``rhoA``, ``rhoI``, ``kGA``)."""

    L: float
    EI: float
    rhoA: float
    rhoI: float
    kGA: float
    zeta: float
    N: int
    n_modes: int
    form: str
    rigid: bool = False


@dataclass(frozen=True)
class JointConfig:
    """Joint ``k``'s resolved values."""

    joint: str
    drive: str
    J_rotor: float
    m_hub: float
    J_stator: float
    b: float
    kt: float
    Kg: float
    eta_g: float
    eta_m: float
    Rm: float
    La: float
    km: float
    q: float

    @property
    def input_name_base(self) -> str:
        return {"torque": "tau", "current": "current", "voltage": "voltage"}[self.drive]

    @property
    def torque_gain(self) -> float:
        """Joint torque per unit of the current through the gears: ``eta_g eta_m Kg kt``."""
        return self.eta_g * self.eta_m * self.Kg * self.kt


@dataclass(frozen=True)
class ArmConfig:
    """The resolved arm: global values, links and joints (index 0 is link/joint 1)."""

    n_links: int
    discretisation: str
    theory: str
    plane: str
    gravity: float
    payload_mass: float
    payload_inertia: float
    params: str
    links: tuple[LinkConfig, ...]
    joints: tuple[JointConfig, ...]
    values: dict[str, Any]

    @property
    def g(self) -> float:
        """Gravity acting (0 in a horizontal plane)."""
        return self.gravity if self.plane == "vertical" else 0.0


def _split(overrides: Mapping[str, Any]) -> tuple[dict[str, Any], dict[tuple[str, int], Any]]:
    plain: dict[str, Any] = {}
    indexed: dict[tuple[str, int], Any] = {}
    for name, value in overrides.items():
        if name in _PARAMS:
            plain[name] = value
            continue
        m = _SUFFIX.match(name)
        if m and m.group("base") in (*LINK_NAMES, *JOINT_NAMES):
            k = int(m.group("k"))
            if k < 1:
                raise ParameterError(f"parameter {name!r}: link and joint numbers start at 1")
            indexed[(m.group("base"), k)] = value
            continue
        if m and m.group("base") in GLOBAL_NAMES:
            raise ParameterError(f"parameter {name!r}: {m.group('base')!r} takes no suffix _k")
        raise ParameterError(
            f"unknown parameter {name!r}; arm parameters: {', '.join(GLOBAL_NAMES)}, and per "
            f"link/joint k (NAME or NAME_k): {', '.join(LINK_NAMES + JOINT_NAMES)}"
        )
    return plain, indexed


def _check(name: str, base: str, value: Any) -> Any:
    par = dataclasses.replace(_PARAMS[base], name=name) if name != base else _PARAMS[base]
    if base == "rigid" and isinstance(value, bool):  # Python callers may pass True/False
        value = "true" if value else "false"
    return par.validate(value)


def resolve_arm(overrides: Mapping[str, Any] | None = None) -> ArmConfig:
    """Resolve ``--set`` overrides (strings or numbers) into an :class:`ArmConfig`.

    Raises
    ------
    ParameterError
        Unknown names, values out of range, a link or joint that does not exist, a link
        described by both its section and its geometry, a theory the link cannot take.
    """
    user_plain, user_idx = _split(dict(overrides or {}))
    set_name = _check("params", "params", user_plain.get("params", "deluca"))
    set_plain, set_idx = _split(PARAMETER_SETS[set_name])

    def glob(name: str) -> Any:
        if name in user_plain:
            return _check(name, name, user_plain[name])
        if name in set_plain:
            return _check(name, name, set_plain[name])
        return _PARAMS[name].default

    n = glob("n_links")
    for base, k in user_idx:
        if k > n:
            kind = "link" if base in LINK_NAMES else "joint"
            raise ParameterError(
                f"parameter '{base}_{k}': {kind} {k} does not exist (n_links = {n})"
            )

    def per(base: str, k: int, *, user: bool = True, use_set: bool = True) -> Any:
        name = f"{base}_{k}"
        if user and (base, k) in user_idx:
            return _check(name, base, user_idx[(base, k)])
        if user and base in user_plain:
            return _check(base, base, user_plain[base])
        if use_set and (base, k) in set_idx:
            return _check(name, base, set_idx[(base, k)])
        if use_set and base in set_plain:
            return _check(base, base, set_plain[base])
        return _PARAMS[base].default

    def user_has(base: str, k: int) -> bool:
        return (base, k) in user_idx or base in user_plain

    def set_has(base: str, k: int) -> bool:
        return (base, k) in set_idx or base in set_plain

    theory = glob("theory")
    disc = glob("discretisation")
    if disc == "assumed-modes" and theory == "timoshenko":
        raise ParameterError(
            "parameter 'theory' = 'timoshenko' is not available with discretisation = "
            "assumed-modes (the clamped-free modes are Euler-Bernoulli): use fe"
        )
    links = []
    for k in range(1, n + 1):
        u_sec = [b for b in _SECTION if user_has(b, k)]
        u_geo = [b for b in _GEOMETRY if user_has(b, k)]
        if u_sec and u_geo:
            raise ParameterError(
                f"link {k} is described twice: section properties "
                f"({', '.join(f'{b}_{k}' for b in u_sec)}) and geometry "
                f"({', '.join(f'{b}_{k}' for b in u_geo)}); give one or the other"
            )
        if u_sec:
            form, use_set = "section", not any(set_has(b, k) for b in _GEOMETRY)
        elif u_geo:
            form, use_set = "geometry", not any(set_has(b, k) for b in _SECTION)
        else:
            form = "section" if any(set_has(b, k) for b in _SECTION) else "geometry"
            use_set = True

        def lv(base: str, k: int = k, use_set: bool = use_set) -> Any:
            return per(base, k, use_set=use_set)

        L = per("L", k)
        if form == "section":
            EI, rhoA, rhoI, kGA = lv("EI"), lv("rhoA"), lv("rhoI"), lv("kGA")
        else:
            b, h, E, rho = lv("width"), lv("thickness"), lv("E"), lv("rho")
            A, I = b * h, b * h**3 / 12.0  # noqa: E741
            EI, rhoA, rhoI = E * I, rho * A, rho * I
            kGA = lv("shear_factor") * lv("G") * A
        if theory in ("rayleigh", "timoshenko") and not rhoI > 0:
            raise ParameterError(
                f"parameter 'rhoI_{k}' must be > 0 for theory = {theory!r} (or describe link "
                f"{k} by width_{k}, thickness_{k}, E_{k}, rho_{k})"
            )
        if theory == "timoshenko" and not kGA > 0:
            raise ParameterError(
                f"parameter 'kGA_{k}' must be > 0 for theory = 'timoshenko' (or give G_{k} "
                "with the geometry form)"
            )
        for nm, val in (("EI", EI), ("rhoA", rhoA)):
            if not (math.isfinite(val) and val > 0):
                raise ParameterError(f"parameter '{nm}_{k}' = {val!r} must be finite and > 0")
        links.append(
            LinkConfig(
                L=L,
                EI=EI,
                rhoA=rhoA,
                rhoI=rhoI if theory != "euler-bernoulli" else 0.0,
                kGA=kGA,
                zeta=per("zeta", k),
                N=per("N", k),
                n_modes=per("n_modes", k),
                form=form,
                rigid=per("rigid", k) == "true",
            )
        )
    joints = []
    for k in range(1, n + 1):
        vals = {b: per(b, k) for b in JOINT_NAMES}
        if k == 1:
            vals["m_hub"] = 0.0  # joint 1's servo sits on the ground
            vals["J_stator"] = 0.0
        joints.append(JointConfig(**vals))
    flat: dict[str, Any] = {name: glob(name) for name in GLOBAL_NAMES}
    flat["params"] = set_name
    for k, (lk, jk) in enumerate(zip(links, joints, strict=True), 1):
        for f in dataclasses.fields(lk):
            flat[f"{f.name}_{k}"] = getattr(lk, f.name)
        for f in dataclasses.fields(jk):
            flat[f"{f.name}_{k}"] = getattr(jk, f.name)
    return ArmConfig(
        n_links=n,
        discretisation=disc,
        theory=theory,
        plane=glob("plane"),
        gravity=glob("gravity"),
        payload_mass=glob("payload_mass"),
        payload_inertia=glob("payload_inertia"),
        params=set_name,
        links=tuple(links),
        joints=tuple(joints),
        values=flat,
    )
