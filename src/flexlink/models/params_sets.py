"""Parameter values: Table 3.1 of the thesis as printed, and a physically consistent set.

The thesis (Table 3.1 / 4.2, Appendix I) describes one rig with values that do not
belong together (see ``docs/models.md``). This module keeps the printed values in one
place, computes what they imply, and defines the ``consistent`` set used by
``beam --set params=consistent``.

Examples
--------
>>> round(clamped_first_mode(EI=TABLE_3_1_LINK["E"] * second_moment(0.02, 0.001),
...                          rhoA=0.065 / 0.42, L=0.42), 2)
27.75
>>> round(implied_hub_inertia(), 5)
0.00208
"""

from __future__ import annotations

import math

__all__ = [
    "TABLE_3_1",
    "TABLE_3_1_LINK",
    "SRV02_JM",
    "SRV02_J_GEARS",
    "BETA1_L",
    "OMEGA_TABLE",
    "CONSISTENT",
    "second_moment",
    "clamped_first_mode",
    "EI_for_clamped_mode",
    "thickness_for_clamped_mode",
    "implied_hub_inertia",
]

#: Table 3.1 / Appendix I values as printed (SI units). ``Ks`` in N m/rad (printed "m/rad"),
#: ``Req`` in N m s/rad (printed "m/(rad/s)"), ``kt`` N m/A, ``km`` V s/rad.
TABLE_3_1: dict[str, float] = {
    "Ks": 1.30,
    "Jeq": 9.76e-5,
    "Js": 3.8274e-3,
    "Req": 0.015,
    "Rm": 2.60,
    "kt": 0.0077,
    "km": 0.0077,
    "Kg": 70.0,
    "eta_g": 0.90,
    "eta_m": 0.69,
}

#: the link as described in Table 3.1 and Section 4.1: a 42 cm x 2 cm x 1 mm steel scale
#: of 0.065 kg, E = 180 GPa (Section 3.2 uses E for the Rayleigh capsule).
TABLE_3_1_LINK: dict[str, float] = {
    "L": 0.42,
    "width": 0.02,
    "thickness": 0.001,
    "E": 180e9,
    "m": 0.065,
}

#: Table 3.1's natural frequency (rad/s), used there for Ks = Js * omega**2 (Eq. 3.28).
OMEGA_TABLE = 18.5

#: first root of the clamped-free frequency equation 1 + cos(x) cosh(x) = 0
BETA1_L = 1.8751040687119611

#: SRV02 motor rotor inertia (kg m^2, rotor with tachometer; Quanser SRV02 data).
SRV02_JM = 4.6e-7
#: gear-train and hub inertia at the load shaft (kg m^2) that brings the high-gear
#: (K_g = 70) equivalent inertia to the SRV02's published ~2.08e-3 kg m^2.
SRV02_J_GEARS = 5.0e-5


def second_moment(width: float, thickness: float) -> float:
    """Area moment of inertia ``b h^3 / 12`` of a rectangular section (m^4)."""
    return width * thickness**3 / 12.0


def clamped_first_mode(*, EI: float, rhoA: float, L: float) -> float:
    """First clamped-free Euler-Bernoulli frequency ``(beta_1 L)^2 sqrt(EI / (rhoA L^4))``."""
    return BETA1_L**2 * math.sqrt(EI / (rhoA * L**4))


def EI_for_clamped_mode(omega: float, *, rhoA: float, L: float) -> float:  # noqa: N802
    """Bending stiffness that gives the clamped-free first frequency ``omega`` (N m^2)."""
    return (omega / BETA1_L**2) ** 2 * rhoA * L**4


def thickness_for_clamped_mode(
    omega: float, *, E: float, width: float, m: float, L: float
) -> float:
    """Thickness giving clamped first mode ``omega`` with E, width, total mass m kept."""
    EI = EI_for_clamped_mode(omega, rhoA=m / L, L=L)
    return (12.0 * EI / (E * width)) ** (1.0 / 3.0)


def implied_hub_inertia(
    *,
    Kg: float = TABLE_3_1["Kg"],
    eta_g: float = TABLE_3_1["eta_g"],
    Jm: float = SRV02_JM,
    J_gears: float = SRV02_J_GEARS,
) -> float:
    """Equivalent hub inertia implied by the gear ratio: ``eta_g Kg^2 Jm + J_gears``."""
    return eta_g * Kg**2 * Jm + J_gears


_RHOA = TABLE_3_1_LINK["m"] / TABLE_3_1_LINK["L"]
_I = second_moment(TABLE_3_1_LINK["width"], TABLE_3_1_LINK["thickness"])

#: the physically consistent set: hub inertia of the high-gear SRV02 (2.08e-3 kg m^2),
#: link mass 0.065 kg, length 0.42 m and cross-section kept, and an effective Young's
#: modulus chosen so that EI (~0.1333 N m^2) gives the clamped first mode 18.5 rad/s.
CONSISTENT: dict[str, float] = {
    "J_hub": 2.08e-3,
    "E": EI_for_clamped_mode(OMEGA_TABLE, rhoA=_RHOA, L=TABLE_3_1_LINK["L"]) / _I,
}
