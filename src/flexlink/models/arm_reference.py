"""Exact natural frequencies of a straight serial chain of Euler-Bernoulli links.

An independent reference for the ``arm`` model: it uses numpy and scipy only, never the
finite elements, the assumed modes or :mod:`flexlink.models.arm` (the tests and the
report check the model against it). Along each link the state ``s = [w, w', M, V]``
(``M = EI w''``, ``V = M'``) obeys ``s' = G(omega) s`` with
``G = [[0, 1, 0, 0], [0, 0, 1/EI, 0], [0, 0, 0, 1], [rhoA omega^2, 0, 0, 0]]``, so
``s(L) = expm(G L) s(0)`` (in closed form, :func:`field_matrix`). Point masses and
inertias enter through Hamilton's principle: a point mass ``m`` at a section gives
``V+ - V- = omega^2 m w``, a rigid inertia ``J`` turning with the slope gives
``M+ - M- = -omega^2 J w'``. A locked joint is a rigid section carrying ``m_hub``,
``J_rotor + J_stator``; a free joint is a pin: ``w`` continuous, the slope jumps,
``M- = omega^2 J_stator w'-`` and ``M+ = -omega^2 J_rotor w'+``; at the base ``w = 0``
(and ``w' = 0`` when locked); at the tip ``M = omega^2 J_p w'``, ``V = -omega^2 m_p w``.
Linearised about the straight pose, the floating-frame arm moves transversely only, so
its natural frequencies are exactly the roots of this frequency equation.

A driven joint without feedback linearises as a pin: give it as ``"free"``.

Examples
--------
>>> links, joints, payload = deluca_chain(["locked", "locked"])
>>> w = reference_frequencies(links, joints, payload, 2, 20.0)
>>> [round(float(x), 4) for x in w]
[2.7529, 12.3955]
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.optimize import brentq

from ..errors import ParameterError

__all__ = [
    "DELUCA",
    "deluca_chain",
    "field_matrix",
    "chain_det",
    "reference_frequencies",
]

#: De Luca & Siciliano (IEEE Trans. SMC 21(4), 1991), typed in from the paper: both links
#: L = 0.5 m, rhoA = 0.2 kg/m, EI = 1 N m^2; J_rotor = 0.1 kg m^2 on both joints, an elbow
#: hub of 1 kg, a payload of 0.1 kg and 5e-4 kg m^2 (kept separate from the model's own
#: parameter set, so that the reference does not share its inputs by construction)
DELUCA: dict[str, float] = {
    "L": 0.5,
    "rhoA": 0.2,
    "EI": 1.0,
    "J_rotor": 0.1,
    "m_hub": 1.0,
    "J_stator": 0.0,
    "payload_mass": 0.1,
    "payload_inertia": 5e-4,
}


def deluca_chain(
    kinds: Sequence[str], **over: float
) -> tuple[list[dict[str, float]], list[dict[str, Any]], tuple[float, float]]:
    """``(links, joints, payload)`` of De Luca's arm with one joint kind per link.

    ``kinds[k]`` is ``"locked"`` or ``"free"``; a third or later link repeats the second
    link and joint. ``over`` replaces values of :data:`DELUCA`.
    """
    p = {**DELUCA, **over}
    links = [{"L": p["L"], "EI": p["EI"], "rhoA": p["rhoA"]} for _ in kinds]
    joints: list[dict[str, Any]] = []
    for k, kind in enumerate(kinds):
        if kind not in ("locked", "free"):
            raise ParameterError(f"joint {k + 1}: kind {kind!r}, expected 'locked' or 'free'")
        joints.append({"joint": kind, "J_rotor": p["J_rotor"],
                       "m_hub": 0.0 if k == 0 else p["m_hub"],
                       "J_stator": 0.0 if k == 0 else p["J_stator"]})  # fmt: skip
    return links, joints, (p["payload_mass"], p["payload_inertia"])


def field_matrix(omega: np.ndarray, EI: float, rhoA: float, L: float) -> np.ndarray:  # noqa: N803
    """``expm(G L)`` in closed form for an array of ``omega``: shape ``(n, 4, 4)``.

    With ``beta^4 = rhoA omega^2 / EI`` and ``x = beta L``, the state ``y`` of ``w`` and
    its first three derivatives is carried by ``c0 = (cosh x + cos x)/2``,
    ``c1 = (sinh x + sin x)/(2 beta)``, ``c2 = (cosh x - cos x)/(2 beta^2)``,
    ``c3 = (sinh x - sin x)/(2 beta^3)``; then ``M = EI w''`` and ``V = EI w'''``.
    """
    omega = np.asarray(omega, float)
    b = (rhoA * omega**2 / EI) ** 0.25
    x = b * L
    ch, sh, co, si = np.cosh(x), np.sinh(x), np.cos(x), np.sin(x)
    c0 = 0.5 * (ch + co)
    c1 = 0.5 * (sh + si) / b
    c2 = 0.5 * (ch - co) / b**2
    c3 = 0.5 * (sh - si) / b**3
    b4 = b**4
    rows = [
        [c0, c1, c2, c3],
        [b4 * c3, c0, c1, c2],
        [b4 * c2, b4 * c3, c0, c1],
        [b4 * c1, b4 * c2, b4 * c3, c0],
    ]
    T = np.empty(omega.shape + (4, 4))
    for i in range(4):
        for j in range(4):
            T[..., i, j] = rows[i][j]
    scale = np.array([1.0, 1.0, EI, EI])  # y -> [w, w', M, V]
    return T * scale[:, None] / scale[None, :]


def chain_det(omega: Any, links: list[dict], joints: list[dict], payload: tuple) -> np.ndarray:
    """Frequency determinant of the straight chain (see the module docstring), batched."""
    omega = np.atleast_1d(np.asarray(omega, float))
    w2 = (omega**2)[:, None]
    nw = omega.size
    j1 = joints[0]
    S = np.zeros((nw, 4, 2))
    if j1["joint"] == "locked":
        S[:, 2, 0] = 1.0
    else:
        S[:, 1, 0] = 1.0
        S[:, 2, 0] = -w2[:, 0] * j1["J_rotor"]
    S[:, 3, 1] = 1.0
    conds: list[np.ndarray] = []
    for k, lk in enumerate(links):
        S = field_matrix(omega, lk["EI"], lk["rhoA"], lk["L"]) @ S
        if k == len(links) - 1:
            break
        jn = joints[k + 1]
        m, Js, Jr = jn["m_hub"], jn["J_stator"], jn["J_rotor"]
        if jn["joint"] == "locked":
            S = S.copy()
            S[:, 3] = S[:, 3] + w2 * m * S[:, 0]
            S[:, 2] = S[:, 2] - w2 * (Jr + Js) * S[:, 1]
        else:
            pad = np.zeros((nw, 1))
            conds = [np.concatenate([c, pad], axis=1) for c in conds]
            conds.append(np.concatenate([S[:, 2] - w2 * Js * S[:, 1], pad], axis=1))
            Sn = np.zeros((nw, 4, S.shape[2] + 1))
            Sn[:, 0, :-1] = S[:, 0]
            Sn[:, 3, :-1] = S[:, 3] + w2 * m * S[:, 0]
            Sn[:, 1, -1] = 1.0
            Sn[:, 2, -1] = -w2[:, 0] * Jr
            S = Sn
    mp, Jp = payload
    conds.append(S[:, 2] - w2 * Jp * S[:, 1])
    conds.append(S[:, 3] + w2 * mp * S[:, 0])
    C = np.stack(conds, axis=1)
    C = C / np.linalg.norm(C, axis=1, keepdims=True)  # positive row scaling keeps the roots
    return np.linalg.det(C)


def reference_frequencies(links: list[dict], joints: list[dict], payload: tuple, n: int,
                          w_max: float, *, grid: int = 6000) -> np.ndarray:  # fmt: skip
    """The ``n`` lowest roots (rad/s) of :func:`chain_det` in ``(0.05, w_max]``.

    Sign changes on a uniform grid of ``grid`` points, each refined by Brent's method.

    Raises
    ------
    ParameterError
        Fewer than ``n`` roots below ``w_max``.
    """
    ws = np.linspace(0.05, w_max, grid)
    vals = chain_det(ws, links, joints, payload)

    def f(w: float) -> float:
        return float(chain_det(w, links, joints, payload)[0])

    roots = [
        brentq(f, ws[i], ws[i + 1], xtol=1e-13)
        for i in np.nonzero(np.sign(vals[:-1]) != np.sign(vals[1:]))[0][:n]
    ]
    if len(roots) < n:
        raise ParameterError(f"only {len(roots)} roots of the chain below {w_max} rad/s, asked {n}")
    return np.array(roots)
