"""The deflected arm drawn and animated: geometry from the nonlinear arm's states, and an
animated SVG (SMIL, no script, no remote resource) for the report.

Geometry (:func:`arm_shape`). Link ``k`` lies in its floating frame: origin at its root
point ``R_k``, absolute angle ``phi_k`` (the arm's ``Phi z``: joint angles plus the elastic
tip slopes of the links before it). In that frame a point at ``x`` sits at ``(x, w(x))``;
with finite elements ``w`` is the Hermite cubic of each element's nodal ``w`` and slope
``psi`` (exact for the model's Euler-Bernoulli elements), otherwise the cubic of a
tip-loaded cantilever through ``w_tip_k``. ``R_{k+1} = R_k + A(phi_k) (L_k, w_tip_k)``, so the
last point is the payload point ``(x_tip, y_tip)`` of the model's outputs (tested).

Animation (:func:`render_arm_animation`). One panel per run, side by side; every link's
polyline, the joints and the payload point are animated with ``<animate>`` over frames
taken every ``frame_dt`` of simulated time (linear interpolation between frames), the
target pose dashed, the payload's path faint; a marker runs along a time bar. The loop
holds the last frame for ``hold`` s. Drawn to scale (no exaggeration of deflections).

Examples
--------
>>> import numpy as np
>>> from flexlink.models.registry import load_model
>>> s = load_model("arm", {"N": 2}).system
>>> x = s.initial_state({"theta_1": 0.5})
>>> pts = arm_shape(s, x)
>>> [p.shape[1] for p in pts], np.round(pts[-1][-1], 6).tolist()
([2, 2], [0.877583, 0.479426])
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["arm_shape", "AnimatedRun", "render_arm_animation"]


def _hermite(xi: np.ndarray, l: float, w0: float, p0: float, w1: float, p1: float) -> np.ndarray:
    h00 = 2 * xi**3 - 3 * xi**2 + 1
    h10 = xi**3 - 2 * xi**2 + xi
    h01 = -2 * xi**3 + 3 * xi**2
    h11 = xi**3 - xi**2
    return h00 * w0 + h10 * l * p0 + h01 * w1 + h11 * l * p1


def arm_shape(system: Any, x: np.ndarray, *, sub: int = 4) -> list[np.ndarray]:
    """Points ``(n_k, 2)`` (m, base frame) along each link of ``system`` at state ``x``.

    Parameters
    ----------
    system : flexlink.models.arm.ArmSystem
    x : ndarray
        A state (``system.state_names()``).
    sub : int, default 4
        Points per finite element (or 4 N along a link without elements).
    """
    s = system
    z = np.asarray(s.z_pose, float).copy()
    z[s.free] = np.asarray(x, float)[: s.nq]
    phi = s.Phi @ z
    R = np.zeros(2)
    out: list[np.ndarray] = []
    for k, b in enumerate(s.bodies):
        e = z[s.e_idx[k]]
        L = float(b.L)
        wt = float(b.cw @ e)
        if b.names and b.names[0].startswith("node"):
            N = len(b.names) // 2
            l = L / N
            w = np.concatenate([[0.0], e[0::2]])
            p = np.concatenate([[0.0], e[1::2]])
            xi = np.arange(1, sub + 1) / sub
            xs, ws = [0.0], [0.0]
            for i in range(N):
                xs.extend(i * l + xi * l)
                ws.extend(_hermite(xi, l, w[i], p[i], w[i + 1], p[i + 1]))
            xs_a, ws_a = np.array(xs), np.array(ws)
        else:
            xi = np.linspace(0.0, 1.0, 4 * 8 + 1)
            xs_a, ws_a = L * xi, wt * (3 * xi**2 - xi**3) / 2
        c, sn = math.cos(phi[k]), math.sin(phi[k])
        pts = np.column_stack([R[0] + c * xs_a - sn * ws_a, R[1] + sn * xs_a + c * ws_a])
        out.append(pts)
        R = R + np.array([c * L - sn * wt, sn * L + c * wt])
    return out


@dataclass
class AnimatedRun:
    """One panel of the animation: a run's time grid and states on ``system``."""

    label: str
    system: Any
    t: np.ndarray
    x: np.ndarray
    color: str = "#0072B2"


def _fmt_pts(P: np.ndarray) -> str:
    return " ".join(f"{a:.1f},{b:.1f}" for a, b in P)


def _esc(s: Any) -> str:
    return html.escape(str(s), quote=True)


def render_arm_animation(runs: Sequence[AnimatedRun], *, aid: str, caption: str,
                         target: Sequence[float] | None = None, frame_dt: float = 0.04,
                         hold: float = 1.0, width: int = 960) -> str:  # fmt: skip
    """The animated SVG (a string) of ``runs`` side by side.

    ``target`` (rad) are the joint angles of the target pose, drawn dashed and rigid.
    """
    n = len(runs)
    pw = width / max(n, 1)
    frames: list[list[list[np.ndarray]]] = []
    times: list[np.ndarray] = []
    for r in runs:
        t = np.asarray(r.t, float)
        tf = np.arange(0.0, t[-1] + 1e-9, frame_dt)
        idx = np.minimum(np.searchsorted(t, tf - 1e-9), t.size - 1)
        frames.append([arm_shape(r.system, r.x[i]) for i in idx])
        times.append(tf)
    # common scale: every frame of every run and the target pose
    allp = [p for fr in frames for shape in fr for p in shape]
    tgt_pts: list[np.ndarray] = []
    if target is not None:
        P, ang = np.zeros(2), 0.0
        tgt_pts.append(P.copy())
        for k, b in enumerate(runs[0].system.bodies):
            ang += float(target[k])
            P = P + b.L * np.array([math.cos(ang), math.sin(ang)])
            tgt_pts.append(P.copy())
        allp.append(np.array(tgt_pts))
    A = np.vstack(allp + [np.zeros((1, 2))])
    lo, hi = A.min(axis=0), A.max(axis=0)
    span = np.maximum(hi - lo, 1e-6)
    top, bar_h, pad = 34.0, 46.0, 22.0
    scale = (pw - 2 * pad) / span[0]
    plot_h = span[1] * scale
    H = math.ceil(top + plot_h + 2 * pad + bar_h)
    T = max(float(tt[-1]) for tt in times)
    dur = T + hold
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" class="fl-anim" id="{aid}-svg" '
        f'width="{width}" height="{H}" viewBox="0 0 {width} {H}" role="img" '
        f'aria-label="{_esc(caption)}" data-duration="{dur:.3f}" data-t-end="{T:.6g}">'
        "<style>text{font-family:'DejaVu Sans','Liberation Sans',Arial,sans-serif;"
        "font-size:12.5px;fill:#1d2125}.fl-title{font-weight:600}</style>"
        f'<rect width="{width}" height="{H}" fill="#ffffff"/>'
    ]
    for j, r in enumerate(runs):
        x0 = j * pw

        def px(P: np.ndarray, x0: float = x0) -> np.ndarray:
            P = np.atleast_2d(P)
            return np.column_stack([x0 + pad + (P[:, 0] - lo[0]) * scale,
                                    top + pad + (hi[1] - P[:, 1]) * scale])  # fmt: skip

        if j:
            out.append(f'<line x1="{x0:.1f}" x2="{x0:.1f}" y1="8" y2="{H - 8}" stroke="#d8dde3"/>')
        out.append(f'<text class="fl-title" x="{x0 + pw / 2:.1f}" y="22" '
                   f'text-anchor="middle">{_esc(r.label)}</text>')  # fmt: skip
        out.append(f'<text class="fl-anim-time" x="{x0 + pw - pad:.1f}" y="22" '
                   'text-anchor="end"></text>')  # fmt: skip
        base = px(np.zeros(2))[0]
        out.append(f'<path d="M{base[0] - 9:.1f},{base[1] + 12:.1f}h18l-9,-12z" fill="#5a6470"/>')
        if tgt_pts:
            out.append(f'<polyline fill="none" stroke="#98a2b3" stroke-width="1.2" '
                       f'stroke-dasharray="5,4" points="{_fmt_pts(px(np.array(tgt_pts)))}"/>')  # fmt: skip
        tip = np.array([fr[-1][-1] for fr in frames[j]])
        out.append(f'<polyline class="fl-anim-path" fill="none" stroke="{r.color}" '
                   f'stroke-opacity="0.3" stroke-width="1" points="{_fmt_pts(px(tip))}"/>')  # fmt: skip
        kt = (times[j] / dur).tolist() + [1.0]
        key = ";".join(f"{v:.4f}" for v in kt)
        n_links = len(frames[j][0])
        for k in range(n_links):
            vals = [_fmt_pts(px(fr[k])) for fr in frames[j]]
            vals.append(vals[-1])
            out.append(
                f'<polyline class="fl-anim-link" data-link="{k + 1}" fill="none" '
                f'stroke="{r.color}" stroke-width="{4 if k == 0 else 3.2}" '
                f'stroke-linecap="round" stroke-linejoin="round" points="{vals[0]}">'
                f'<animate attributeName="points" dur="{dur:.3f}s" repeatCount="indefinite" '
                f'keyTimes="{key}" values="{";".join(vals)}"/></polyline>'
            )
        # joints (root of each link) and the payload point
        for k in range(n_links + 1):
            P = np.array([fr[k][0] if k < n_links else fr[-1][-1] for fr in frames[j]])
            Q = px(P)
            cx = ";".join(f"{v:.1f}" for v in list(Q[:, 0]) + [Q[-1, 0]])
            cy = ";".join(f"{v:.1f}" for v in list(Q[:, 1]) + [Q[-1, 1]])
            rad, fill = (6.5, "#12243a") if k < n_links else (4.5, "#b3261e")
            out.append(
                f'<circle r="{rad}" fill="{fill}" cx="{Q[0, 0]:.1f}" cy="{Q[0, 1]:.1f}">'
                f'<animate attributeName="cx" dur="{dur:.3f}s" repeatCount="indefinite" '
                f'keyTimes="{key}" values="{cx}"/><animate attributeName="cy" '
                f'dur="{dur:.3f}s" repeatCount="indefinite" keyTimes="{key}" values="{cy}"/>'
                "</circle>"
            )
        # time bar
        by = H - bar_h + 18
        bx0, bx1 = x0 + pad + 10, x0 + pw - pad - 10
        out.append(f'<line x1="{bx0:.1f}" x2="{bx1:.1f}" y1="{by:.1f}" y2="{by:.1f}" '
                   'stroke="#555" stroke-width="1"/>')  # fmt: skip
        step = 0.5 if T <= 4 else 1.0
        ticks = np.arange(0.0, T + 1e-9, step)
        for i, tk in enumerate(ticks):
            X = bx0 + (bx1 - bx0) * tk / T
            unit = " s" if i == len(ticks) - 1 else ""
            out.append(f'<line x1="{X:.1f}" x2="{X:.1f}" y1="{by - 4:.1f}" y2="{by + 4:.1f}" '
                       f'stroke="#555"/><text x="{X:.1f}" y="{by + 18:.1f}" '
                       f'text-anchor="middle">{tk:g}{unit}</text>')  # fmt: skip
        xs = [bx0 + (bx1 - bx0) * v / T for v in times[j]] + [bx1]
        out.append(
            f'<circle class="fl-anim-clock" r="5" fill="{r.color}" cx="{bx0:.1f}" cy="{by:.1f}">'
            f'<animate attributeName="cx" dur="{dur:.3f}s" repeatCount="indefinite" '
            f'keyTimes="{key}" values="{";".join(f"{v:.1f}" for v in xs)}"/></circle>'
        )
    out.append("</svg>\n")
    return "".join(out)
