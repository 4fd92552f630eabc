"""The report's section "Two links" (issue 10 item 8): the serial ``arm`` model.

:func:`sec_two_links` runs, on the study object of :mod:`flexlink.study.run`:

1. **Modes against an independent reference.** De Luca & Siciliano's arm
   (``params=deluca``, 8 elements per link) with its joints locked, free and mixed,
   linearised at the straight pose; the first four natural frequencies against the exact
   Euler-Bernoulli frequency equation of the chain
   (:mod:`flexlink.models.arm_reference`, transfer matrices, independent of the FE code).
2. **Pose map.** The first two natural frequencies against the elbow angle
   (:func:`flexlink.models.arm.pose_map`), joints driven without feedback (pins) and
   locked.
3. **LQR against decentralised joint PD** on the *nonlinear* arm
   (:func:`flexlink.control.arm.arm_step`, exactly ``flexlink step arm --lqr|--pid``),
   a joint-angle step, Table 5.1 per joint and per link.
4. **The real 2DSFL log** replayed closed loop with the lab's gains: exactly
   ``flexlink compare LOG arm --profile 2dsfl --set params=2dsfl --closed-loop --replay
   linear --json`` (the linearised arm: ``compare``'s default nonlinear replay takes about
   25 s of CPU for the 102 s log, beyond the report's budget).
5. An animation of the deflected arm under both controllers
   (:mod:`flexlink.study.animation`).

Numbers go to ``results["two_links"]``, traces to ``study.traces``, figures to
``study.figures`` and the animation to ``study.animations``.

Examples
--------
>>> md = modes_against_reference()
>>> md["passed"], md["tolerance"], [c["joints"] for c in md["cases"]][:2]
(True, 0.0001, [['locked', 'locked'], ['free', 'free']])
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from . import prose
from .figures import Mark, Panel, Series
from .thesis_data import TABLE_5_1

if TYPE_CHECKING:  # pragma: no cover
    from .run import Study

__all__ = [
    "sec_two_links",
    "DELUCA_SETS",
    "CONTROL_SETS",
    "TARGETS_DEG",
    "LOG_2DSFL",
    "COMPARE_COMMAND",
    "MODE_CASES",
    "MODES_RTOL",
    "modes_against_reference",
    "compare_2dsfl",
]

#: the arm of the mode and pose studies: De Luca & Siciliano's, as the set defines it
DELUCA_SETS: dict[str, Any] = {"params": "deluca"}
#: the arm of the control study: De Luca's with 2 % modal damping and an elbow stator
#: inertia (with J_stator_2 = 0 both sampled loops blow up within 10 ms; docs/arm.md)
CONTROL_SETS: dict[str, Any] = {"params": "deluca", "zeta": 0.02, "J_stator_2": 0.01}
TARGETS_DEG: dict[str, float] = {"theta_1": 30.0, "theta_2": -20.0}
#: the lab's LQR run (inside the package: flexlink.rig's data)
LOG_2DSFL = "data/2dsfl/lqr_full_10deg.mat"
COMPARE_COMMAND = (
    "flexlink compare src/flexlink/rig/data/2dsfl/lqr_full_10deg.mat arm --profile 2dsfl "
    "--set params=2dsfl --closed-loop --replay linear --json"
)
#: joint kinds of the mode study (joint 1, joint 2)
MODE_CASES: tuple[tuple[str, str], ...] = (
    ("locked", "locked"),
    ("free", "free"),
    ("free", "locked"),
    ("locked", "free"),
)
#: the agreement the tests hold the model to (relative, first four frequencies, N = 8)
MODES_RTOL = 1e-4
N_MODES = 4


def _flexible(lin: Any, n: int) -> list[float]:
    ev = np.linalg.eigvals(np.asarray(lin.A))
    scale = float(np.max(np.abs(ev)))
    ev = ev[ev.imag > 1e-7 * scale]
    return [float(w) for w in np.sort(np.abs(ev))[:n]]


def modes_against_reference() -> dict[str, Any]:
    """FE frequencies of De Luca's arm against the exact chain, per joint case."""
    from ..models.arm_reference import deluca_chain, reference_frequencies
    from ..models.registry import load_model

    cases = []
    N = None
    for kinds in MODE_CASES:
        sets = {**DELUCA_SETS, "joint_1": kinds[0], "joint_2": kinds[1]}
        model = load_model("arm", sets)
        N = model.cfg.links[0].N
        fe = _flexible(model.linearize(), N_MODES)
        links, joints, payload = deluca_chain(list(kinds))
        ref = reference_frequencies(links, joints, payload, N_MODES, 1.3 * fe[-1]).tolist()
        rel = [f / r - 1.0 for f, r in zip(fe, ref, strict=True)]
        cases.append({"joints": list(kinds), "fe_rad_s": fe, "exact_rad_s": ref,
                      "rel_err": rel, "max_abs_rel_err": max(abs(e) for e in rel)})  # fmt: skip
    return {"sets": dict(DELUCA_SETS), "elements_per_link": N, "n_modes": N_MODES,
            "tolerance": MODES_RTOL, "cases": cases,
            "passed": all(c["max_abs_rel_err"] <= MODES_RTOL for c in cases)}  # fmt: skip


def _pose_map(step_deg: float) -> dict[str, Any]:
    from ..models.arm import pose_map
    from ..models.arm_reference import deluca_chain, reference_frequencies

    angles = np.deg2rad(np.arange(0.0, 180.0 + 1e-9, step_deg))
    free = pose_map(DELUCA_SETS, angles=angles)
    locked = pose_map({**DELUCA_SETS, "joint": "locked"}, angles=angles)
    exact = {}
    for key, kinds in (("free", ["free", "free"]), ("locked", ["locked", "locked"])):
        links, joints, payload = deluca_chain(kinds)
        exact[key] = reference_frequencies(links, joints, payload, 2, 30.0).tolist()
    return {"joint": 2, "angle_deg": free["angle_deg"], "free": free["omega"],
            "locked": locked["omega"], "exact_straight": exact}  # fmt: skip


def _control(s: Study) -> dict[str, Any]:
    from ..control.arm import arm_design, arm_step

    cfg = s.config
    targets = {k: float(np.deg2rad(v)) for k, v in TARGETS_DEG.items()}
    out: dict[str, Any] = {"sets": dict(CONTROL_SETS), "targets_deg": dict(TARGETS_DEG),
                           "t_end": cfg.arm_t_end, "dt": cfg.arm_dt,
                           "simulation": "nonlinear"}  # fmt: skip
    for kind in ("lqr", "pd"):
        d, run = arm_step(CONTROL_SETS, targets, kind, t_end=cfg.arm_t_end, dt=cfg.arm_dt)
        keep = {k: d[k] for k in ("kind", "outputs", "links", "inputs", "passed", "message")}
        if kind == "lqr":
            des = arm_design(CONTROL_SETS, targets, "lqr", dt=cfg.arm_dt)
            keep["stable"] = des["stable"]
            keep["closed_loop_slowest"] = des["closed_loop_eigenvalues"][:4]
        else:
            keep["Kp"], keep["Kd"] = d["controller"]["Kp"], d["controller"]["Kd"]
        out[kind] = keep
        tr: dict[str, Any] = {"t": run.t, "u": run.u, "x": run.x}
        for nm in ("theta_1", "theta_2", "alpha_1", "alpha_2", "x_tip", "y_tip"):
            tr[nm] = run.outputs[nm]
        s.traces[f"arm_{kind}"] = tr
    return out


def compare_2dsfl() -> tuple[dict[str, Any], dict[str, Any]]:
    """The lab's LQR log replayed through ``arm`` (``params=2dsfl``) with the lab's gains.

    Returns the public part of ``compare``'s result (what ``--json`` prints, less the
    per-step list, summarised per joint) and the traces for the figure.
    """
    from importlib import resources

    from ..core.linear import as_dense
    from ..models.registry import load_model
    from ..rig.compare import compare_log, log_input_kind
    from ..rig.io import load_log

    path = resources.files("flexlink.rig").joinpath(LOG_2DSFL)
    log = load_log(str(path), profile="2dsfl")
    lin = load_model("arm", {"params": "2dsfl"}).linearize().dense()
    ctl = log.meta["controller"]
    r = compare_log(log, lin, controller=ctl, input_kind=log_input_kind(log), nonlinear=None)
    steps: dict[str, Any] = {}
    for k in log.joints:
        fs = [st["fit"] for st in r["steps"] if st.get("joint") == k]
        steps[f"joint_{k}"] = {"n_steps": len(fs),
                               "theta_fit_median": float(np.median([f["theta"] for f in fs])),
                               "alpha_fit_median": float(np.median([f["alpha"] for f in fs]))}  # fmt: skip
    # the closed loop of the replay: u_k = K_k (r_k e1 - [C_k; C_k A] x)
    A, B, C = as_dense(lin.A), as_dense(lin.B), as_dense(lin.C)
    Kx = []
    for st in ctl["stages"]:
        k = int(st["joint"])
        Cy = C[[lin.outputs.index(f"theta_{k}"), lin.outputs.index(f"alpha_{k}")]]
        Kx.append(np.asarray(st["K"], float) @ np.vstack([Cy, Cy @ A]))
    ev = np.linalg.eigvals(A - B @ np.array(Kx))
    osc = sorted((z for z in ev if z.imag > 1e-6), key=abs)[:3]
    locked = _flexible(load_model("arm", {"params": "2dsfl", "joint": "locked"}).linearize(), 2)
    res = {
        "command": COMPARE_COMMAND,
        "mode": r["mode"],
        "fit": dict(r["fit"]),
        "steps": steps,
        "input_kind": r["input_kind"],
        "n_samples": int(len(log.t)),
        "duration_s": float(log.t[-1] - log.t[0]),
        "replay": r.get("replay", "linear"),
        "n_states": int(lin.n_states),
        "closed_loop_slowest": [
            {"omega_n": float(abs(z)), "zeta": float(-z.real / abs(z))} for z in osc
        ],  # fmt: skip
        "locked_joints_first_rad_s": locked,
    }
    sim = r["_sim"]
    tr = {"t": np.asarray(r["_t"])}
    for k in log.joints:
        for q in ("theta", "alpha"):
            tr[f"{q}_{k}_log"] = np.asarray(log.col(q, k))
            tr[f"{q}_{k}_sim"] = np.asarray(sim[f"{q}_{k}"])
        tr[f"reference_{k}"] = np.asarray(log.col("reference", k))
    a1 = tr["alpha_1_log"]
    nz = np.flatnonzero(a1 != 0.0)
    res["alpha_1_zero_s"] = float(tr["t"][nz[0]] - tr["t"][0]) if nz.size else float("nan")
    res["max_abs_deg"] = {f"theta_{k}": float(np.rad2deg(np.max(np.abs(tr[f"theta_{k}_log"]))))
                          for k in log.joints}  # fmt: skip
    res["coupling"] = _coupling(tr, [st["t_start"] - float(log.t[0]) for st in r["steps"]
                                     if st.get("joint") == 1])  # fmt: skip
    return res, tr


def _coupling(tr: dict[str, Any], starts: list[float], span: float = 1.5) -> dict[str, Any]:
    """How much joint 1's steps move stage 2 (which holds): log against model."""
    t = tr["t"]
    r2 = tr["reference_2"]
    rows = []
    for t0 in starts:
        w = (t >= t0) & (t < t0 + span)
        if not w.any() or np.ptp(r2[w]) > 1e-9:  # joint 2 moving too: not a clean window
            continue
        rows.append([np.max(np.abs(tr[f"theta_2_{s}"][w] - r2[w])) for s in ("log", "sim")]
                    + [np.max(np.abs(tr[f"alpha_2_{s}"][w])) for s in ("log", "sim")])  # fmt: skip
    med = np.rad2deg(np.median(np.array(rows), axis=0)) if rows else [np.nan] * 4
    keys = ("theta_2_log_deg", "theta_2_sim_deg", "alpha_2_log_deg", "alpha_2_sim_deg")
    return {"window_s": span, "n_windows": len(rows),
            **{k: float(v) for k, v in zip(keys, med, strict=True)}}  # fmt: skip


# ----------------------------------------------------------------------------------
# figures
# ----------------------------------------------------------------------------------
def _pose_figure(s: Study, pm: dict[str, Any]) -> None:
    ang = pm["angle_deg"]
    panels = []
    for i, title in ((0, "(a) first natural frequency"), (1, "(b) second natural frequency")):
        ser = [
            Series("joints driven, no feedback (pins)", ang, [w[i] for w in pm["free"]],
                   model="arm", variant=0),
            Series("joints locked", ang, [w[i] for w in pm["locked"]], model="arm", variant=1),
        ]  # fmt: skip
        marks = [Mark("thesis", "exact chain, straight pose", x=0.0,
                      y=pm["exact_straight"][k][i], model="reference")
                 for k in ("free", "locked")]  # fmt: skip
        panels.append(Panel(ser, f"ω{i + 1} (rad/s)", xlabel="elbow angle q₂ (deg)",
                            title=title, marks=marks, kind="marker",
                            xlim=(-5.0, 185.0)))  # fmt: skip
    s.figure("fig_arm_pose", prose.caption("fig_arm_pose"), panels)


def _control_figure(s: Study) -> None:
    lim = TABLE_5_1["max_deflection_deg"]
    panels = []
    spec = [("theta", "joint angle θ{k} (deg)", "(a) joint 1", "(b) joint 2"),
            ("alpha", "tip deflection α{k} (deg)", "(c) link 1", "(d) link 2"),
            ("u", "joint torque τ{k} (N m)", "(e) joint 1 input", "(f) joint 2 input")]  # fmt: skip
    for q, ylab, t1, t2 in spec:
        for k, title in ((1, t1), (2, t2)):
            ser = []
            for v, (kind, lab) in enumerate((("lqr", "LQR"), ("pd", "joint PD"))):
                tr = s.traces[f"arm_{kind}"]
                y = tr["u"][:, k - 1] if q == "u" else np.rad2deg(tr[f"{q}_{k}"])
                ser.append(Series(lab, tr["t"], y, model="arm", variant=v, width=2.0))
            marks: list[Mark] = []
            if q == "theta":
                marks = [Mark("guide", "target", y=TARGETS_DEG[f"theta_{k}"])]
            elif q == "alpha":
                marks = [Mark("limit", "Table 5.1 limit", y=lim),
                         Mark("limit", "Table 5.1 limit", y=-lim)]  # fmt: skip
            panels.append(Panel(ser, ylab.format(k=k), title=title, marks=marks))
    s.figure("fig_arm_control", prose.caption("fig_arm_control"), panels)


def _rig_figure(s: Study, tr: dict[str, Any], window: float) -> None:
    t = tr["t"]
    sel = t <= window + 1e-9
    sel &= (np.arange(t.size) % 2) == 0  # 250 Hz in the figure (the fits use every sample)
    panels = []
    for q, ylab, letters in (("theta", "joint angle θ{k} (deg)", "ab"),
                             ("alpha", "tip deflection α{k} (deg)", "cd")):  # fmt: skip
        for k, letter in zip((1, 2), letters, strict=True):
            ser = [Series("measured (2DSFL)", t[sel], np.rad2deg(tr[f"{q}_{k}_log"][sel]),
                          model="measured", variant=0, width=2.0),
                   Series("arm (params=2dsfl), lab's gains", t[sel],
                          np.rad2deg(tr[f"{q}_{k}_sim"][sel]), model="arm", variant=0)]  # fmt: skip
            if q == "theta":
                ser.append(Series("reference", t[sel], np.rad2deg(tr[f"reference_{k}"][sel]),
                                  model="reference", variant=2, width=1.0))  # fmt: skip
            name = "joint" if q == "theta" else "link"
            panels.append(Panel(ser, ylab.format(k=k), title=f"({letter}) {name} {k}"))
    s.figure("fig_arm_2dsfl", prose.caption("fig_arm_2dsfl", window=window), panels)


def _animation(s: Study) -> None:
    from ..models.registry import load_model
    from .animation import AnimatedRun, render_arm_animation
    from .figures import MODEL_COLORS

    system = load_model("arm", dict(CONTROL_SETS)).system
    runs = []
    for kind, lab in (("lqr", "LQR"), ("pd", "decentralised joint PD")):
        tr = s.traces[f"arm_{kind}"]
        runs.append(AnimatedRun(lab, system, tr["t"], tr["x"], color=MODEL_COLORS["arm"]))
    target = [np.deg2rad(TARGETS_DEG["theta_1"]), np.deg2rad(TARGETS_DEG["theta_2"])]
    cap = prose.caption("anim_arm", frame_dt=s.config.arm_frame_dt)
    s.animations["anim_arm"] = (cap, render_arm_animation(
        runs, aid="anim_arm", caption=cap, target=target, frame_dt=s.config.arm_frame_dt))  # fmt: skip
    s.results["two_links"]["animation"] = {
        "runs": ["lqr", "pd"], "frame_dt": s.config.arm_frame_dt,
        "frames": int(np.floor(s.config.arm_t_end / s.config.arm_frame_dt + 1e-9)) + 1,
        "scale": "true (deflections not exaggerated)",
    }  # fmt: skip


def sec_two_links(s: Study) -> None:
    """The "Two links" section (see the module docstring)."""
    cfg = s.config
    out = s.results.setdefault("two_links", {})
    out["modes"] = modes_against_reference()
    pm = _pose_map(cfg.arm_pose_step_deg)
    out["pose_map"] = pm
    _pose_figure(s, pm)
    out["control"] = _control(s)
    _control_figure(s)
    _animation(s)
    rig, tr = compare_2dsfl()
    out["rig_2dsfl"] = rig
    s.traces["arm_2dsfl"] = tr
    _rig_figure(s, tr, cfg.arm_log_window)
