"""The words of the report, apart from the computations.

Every function here takes numbers computed by :mod:`flexlink.study.run` and returns
text: the "why the numbers differ" notes of each thesis table, the figure captions
that depend on a run, model labels and the findings of the summary. Nothing here
computes a result.

Examples
--------
>>> model_label("beam", {"N": 6, "params": "consistent", "zeta": 0.03})
'beam (N = 6, consistent set, ζ = 0.03)'
>>> model_label("lumped", {})
'lumped'
"""

from __future__ import annotations

import math
from typing import Any

__all__ = [
    "model_label",
    "DIFF_DEFINITION",
    "MARKS_NOTE",
    "reasons_3_2",
    "reasons_3_3",
    "REASONS_3_4",
    "reasons_4_3",
    "REASONS_4_4",
    "REASONS_4_5_4_6",
    "reasons_5_2",
    "reasons_5_3",
    "REASONS_5_4",
    "REASONS_5_5",
    "REASONS_5_6",
    "CONFIG_FIELDS",
    "two_links_notes",
    "two_links_findings",
    "CAPTIONS",
    "caption",
    "findings",
]

#: how the "difference" rows of every table are defined (stated in their header)
DIFF_DEFINITION = (
    "difference = ours − thesis, signed; for the maximum deflection, of the magnitudes "
    "(|α|ours − |α|thesis), because the thesis prints most deflections without a sign"
)

#: how the thesis's printed values and Table 5.1 appear in the figures
MARKS_NOTE = (
    "The thesis prints metrics, not traces: where it printed a settling time, it is "
    "drawn as a dotted vertical line in the model's colour, and its maximum deflection "
    "as a dotted horizontal line (at ± the value when it printed no sign). Table 5.1's "
    "limits are dashed red: 80° + 3 % overshoot, the 1 s settling time and |α| = 10°."
)

_PARAM_WORDS = {"params": lambda v: f"{v} set", "zeta": lambda v: f"ζ = {v:g}"}


def model_label(name: str, over: dict[str, Any]) -> str:
    """A readable name for a bundled model with overrides (no Python reprs)."""
    parts = []
    for k, v in over.items():
        f = _PARAM_WORDS.get(k)
        parts.append(f(v) if f else f"{k} = {v}")
    return name + (f" ({', '.join(parts)})" if parts else "")


def reasons_3_2(*, V: float, T: float, loss: float, theta6_deg: float) -> list[str]:
    return [
        "lumped integrates (a zero eigenvalue: a free hub driven by a motor), so a plain "
        f"voltage step never settles (6 V: the hub passes {theta6_deg:.0f}° at 5 s); the "
        f"thesis does not state its input. We infer a voltage pulse of {V:.3f} V for "
        f"{T:.3f} s, fitted to the printed metrics (residual {loss:.3g}).",
        "Steady-state error 9.03 % with the hub beyond 80° (Fig. 3.4a): final value "
        "87.2°; overshoot and settling are relative to the final value, as stepinfo.",
        "The thesis quotes the deflection as a range (6.10° to −6.11°): compared by "
        "magnitude. A pulse gives two swings of almost equal size (one when it starts, "
        "one when it stops); the sign of a maximum is the sign of the larger swing, and "
        "of the first when they differ by less than 0.1 %.",
    ]


def reasons_3_3(*, g1: float, v80: float, theta6_deg: float, V7: float, T7: float) -> list[str]:
    return [
        "The Rayleigh capsule acts on absolute port rotations and drops the transverse "
        "degrees of freedom: a spurious stiffness to ground gives a finite DC gain "
        f"({g1:.4f} rad/V for N = 1), so the open-loop hub 'settles'. 80° needs "
        f"{v80:.2f} V (N = 1), not Table 4.2's 6 V (6 V gives {theta6_deg:.1f}°).",
        "Rise time = settling time (0.77 s) is impossible for a monotone response under "
        "stepinfo's definitions (settling needs 98 % of the step, rise ends at 90 %): the "
        "thesis's numbers were probably read off its plot. A ramp-and-hold voltage "
        f"(N = 7: {V7:.1f} V reached in {T7:.3f} s) is the closest we find.",
        "The model's α is the thesis's: the sum of the elements' port-2 rotations "
        "(absolute rotations, not the deflection relative to the hub), which is why its "
        "magnitude differs from a physical tip deflection.",
        "Appendix III implies k = 0.00768 V s/rad (Table 3.1 rounds to 0.0077), "
        "L_a = 0.18 mH and J = 0.0019 kg m² at port 2; efficiency is folded into the "
        "gear ratio (motor speed 43.47 × hub speed instead of 70).",
    ]


REASONS_3_4 = ["Rows as in Tables 3.2 and 3.3 (same inferred inputs; see there)."]


def reasons_4_3(*, V: float, T: float, T_rig: float) -> list[str]:
    return [
        "The thesis's rig and its raw traces are not available: the row 'Flexible "
        "manipulator' shows the emulated rig (VirtualRig: consistent parameter set, "
        "Coulomb friction, backlash, encoder quantisation, strain-gauge noise, 1 ms delay), "
        "labelled as emulated, beside the thesis's measurement.",
        "The rig's input is not documented beyond 'a step' and Table 4.2's 6 V; a hub that "
        "integrates cannot settle under a step, so we fit a voltage pulse "
        f"({V:.3f} V for {T:.3f} s) on the rig's linear stand-in (beam, consistent set), "
        "then correct the width on the rig once so that the final angle matches the "
        f"printed 2.11 % ({T_rig:.3f} s).",
    ]


REASONS_4_4 = [
    "The rig row is the run of Table 4.3, the model rows repeat Tables 3.2/3.3 (the thesis "
    "does the same); see those tables for why each differs.",
    "The extra rows replay the emulated rig's logged voltage through each model; the fit "
    "of each replay is in the table after Table 4.6.",
]
REASONS_4_5_4_6 = ["Same rows and reasons as Tables 4.3 and 4.4."]


def reasons_5_2(*, hub_gain: float, reach_pct: float) -> list[str]:
    return [
        "The thesis's Rayleigh loops (Figs. 5.2, 5.4, 5.7) feed the states back at the "
        "'effort sum junction where the motor voltage is applied': u = V_ol(t) − K x, with "
        "the open-loop voltage of Table 3.3 still applied. That is why the rise time stays "
        "0.77 s 'in both models'. We simulate that structure (N = 1 gains mapped to N = 7: "
        "hub gain on the hub, deflection gain on every port-2 rotation).",
        "In the tracking loop u = K (x_ref − x) of Figs. 5.10/5.12 the Appendix V gains "
        f"give a hub gain of only {hub_gain:.3f} V/rad: the hub reaches {reach_pct:.1f} % "
        "of 80° (spurious ground stiffness).",
    ]


def reasons_5_3(*, alpha_deg: float, peak_v: float) -> list[str]:
    return [
        "Same model (Appendix I), same weights, same loop: our simulation gives |α| = "
        f"{abs(alpha_deg):.1f}° (outside Table 5.1's 10°) and a peak voltage of "
        f"{peak_v:.1f} V at the step (outside 10 V); the thesis reports neither the voltage "
        "nor a violation. Its 'high gain observers' are not specified; with exact states "
        "the loop is faster than printed.",
    ]


REASONS_5_4 = ["Same run as Table 4.3 (emulated rig)."]
REASONS_5_5 = [
    "Emulated rig (VirtualRig, seed fixed): the lumped LQR gains with states from the "
    "encoder and strain gauge (filtered differentiators, ω_c = 200 rad/s); the amplifier "
    "clamps the 17 V kick to 10 V (Table 5.1 limit), so the emulated rig is slower than "
    "the model.",
]
REASONS_5_6 = ["Same rows and reasons as Tables 5.2, 5.3 and 5.5."]

#: figure captions (``str.format`` fields filled from the run by :func:`caption`)
CAPTIONS: dict[str, str] = {
    "fig3_4": "Fig. 3.4 — lumped model, inferred voltage pulse, and the same pulse on beam "
    "and assumed-modes (which coincide: assumed-modes dashed over beam)",
    "fig3_10": "Fig. 3.10 — Rayleigh model, one element: step of {v80:.2f} V (80° / DC gain) "
    "and the fitted ramp-and-hold",
    "fig3_12": "Fig. 3.12 — Rayleigh model, seven elements, fitted ramp-and-hold",
    "fig4_4": "Fig. 4.4 — emulated rig, open loop (inferred voltage pulse)",
    "fig4_5": "Fig. 4.5 — lumped model against the emulated rig: the rig's logged voltage "
    "replayed, and Table 3.2's input",
    "fig4_6": "Fig. 4.6 — Rayleigh (N = 7: Table 3.3's input and the rig's voltage) and beam "
    "(rig's voltage) against the emulated rig",
    "fig4_7": "Fig. 4.7 — every model against the emulated rig, each driven by the rig's "
    "logged voltage",
    "fig5_3": "Fig. 5.3 — Rayleigh N = 1: Appendix III pole placement (u = V − K x) against "
    "the uncontrolled model",
    "fig5_5": "Fig. 5.5 — Rayleigh N = 7 with the N = 1 placement gains mapped",
    "fig5_6": "Fig. 5.6 — tip deflection of Rayleigh N = 7 with placement, zoomed on "
    "t ≥ {t0:g} s (after the voltage ramp)",
    "fig5_8": "Fig. 5.8 — Rayleigh N = 7: Appendix V LQR against uncontrolled",
    "fig5_9": "Fig. 5.9 — tip deflection of the LQR Rayleigh model, zoomed on t ≥ {t0:g} s "
    "(after the voltage ramp)",
    "fig5_11": "Fig. 5.11 — lumped model with the Appendix VI LQR (tracking loop)",
    "fig5_13": "Fig. 5.13 — emulated rig with the lumped LQR gains",
    "fig5_14": "Fig. 5.14 — LQR: Rayleigh model, lumped model and emulated rig",
    "fig_auto": "Beyond: automatic design, ZV shaping and LQG on lumped; the auto design and "
    "LQG on the emulated rig (colour: model; line style and marker: controller)",
    "fig_rayleigh_rig": "Beyond (future work 4): Rayleigh-model LQR gains on the emulated rig",
    "fig_convergence": "Beyond (future work 1): convergence in the number of elements",
    "fig_arm_pose": "Two links: the first two natural frequencies of De Luca's arm against the "
    "elbow angle (8 elements per link), joints driven without feedback and locked; diamonds: "
    "the exact chain at the straight pose",
    "fig_arm_control": "Two links: LQR against decentralised joint PD on the nonlinear arm "
    "(De Luca's, ζ = 0.02, J_stator_2 = 0.01 kg m²), step from the straight pose to θ₁ = 30°, "
    "θ₂ = −20° (colour: model; line style and marker: controller)",
    "fig_arm_2dsfl": "Two links: the real 2DSFL log (lab's LQR run) against the arm replayed "
    "closed loop with the lab's gains and the measured references, first {window:g} s of "
    "102 s (every second sample shown)",
    "anim_arm": "Two links: the deflected arm under LQR (left) and joint PD (right), to scale "
    "(deflections not exaggerated), a frame every {frame_dt:g} s of simulated time played in "
    "real time; dashed: the target pose; faint: the payload's path; the dot on the bar is "
    "the time. Click to pause",
}


def caption(fid: str, **numbers: Any) -> str:
    """The caption of figure ``fid`` with the run's ``numbers`` filled in."""
    return CAPTIONS[fid].format(**numbers)


#: the study's configuration, explained (rendered as a table in the report)
CONFIG_FIELDS: dict[str, str] = {
    "t_end": "simulation horizon of every step (s)",
    "fit_evals": "Nelder-Mead evaluations per inferred input",
    "beam_N": "elements of beam in the comparisons",
    "am_modes": "modes of assumed-modes in the comparisons",
    "conv_N": "element counts of the convergence study",
    "am_conv": "mode counts of the convergence study",
    "auto_budget": "automatic design: n_initial, n_rounds, n_per_round (none: the "
    "defaults of flexlink design --auto)",
    "rig": "emulated rig run",
    "seed": "seed of the emulated rig",
    "quick": "reduced configuration (tests)",
    "arm_t_end": "two links: horizon of the arm's closed loops (s)",
    "arm_dt": "two links: sample period of the arm's closed loops (s); the integrator's "
    "internal step is at most 1 ms",
    "arm_pose_step_deg": "two links: elbow-angle step of the pose map (deg)",
    "arm_frame_dt": "two links: simulated time between animation frames (s)",
    "arm_log_window": "two links: seconds of the 2DSFL log in its figure (the fits use all)",
}


def findings(R: dict[str, Any]) -> list[str]:
    """Plain-language findings about the thesis, with numbers from the results ``R``."""
    st = R["studies"]
    out = []
    ap = R.get("appendix_III")
    if ap:
        out.append(
            f"Appendix III is reproduced by the bond graph of Fig. 3.9 (largest "
            f"relative difference {ap['max_rel_err_A']:.1e}), with k = 0.00768 V s/rad "
            "(Table 3.1 prints 0.0077), L_a = 0.18 mH and 0.0019 kg m² at port 2."
        )
    g = R["models"].get("thesis-rayleigh,N=1", {}).get("dc_gain_theta_rad_per_V")
    v80 = R.get("rayleigh_voltage_for_80deg", {}).get("N=1")
    if g and v80:
        out.append(
            f"The Rayleigh capsule ties the link to ground: finite DC gain {g:.4f} rad/V "
            f"(a motor on a free hub integrates), so 80° needs {v80:.2f} V, not 6 V."
        )
    cr = R.get("controllability", {}).get("thesis-rayleigh N=1")
    if cr:
        out.append(
            f"Controllability: numpy's matrix_rank of the raw controllability matrix "
            f"says {cr['numpy_matrix_rank_raw']}, the balanced PBH test says "
            f"{cr['ctrb']['rank']} (the thesis's tool: 5)."
        )
    m = st.get("lumped_lqr", {}).get("metrics")
    if m:
        out.append(
            f"The thesis's LQR on lumped (Q = diag(150, 1, 1, 3)) gives |α| = "
            f"{abs(m['max_deflection_deg']):.1f}° and {m['peak_voltage']:.1f} V at the "
            "step: outside Table 5.1 (10°, 10 V), though Table 5.3 reports 9.99°."
        )
    c = R["controllers"].get("auto_lumped")
    if c:
        ma = st["lumped_auto"]["metrics"]
        out.append(
            "The automatic LQR search (exactly flexlink design lumped --auto) meets every "
            f"Table 5.1 spec with a 5 % margin: settling {ma['settling_time']:.3f} s, |α| = "
            f"{abs(ma['max_deflection_deg']):.1f}°, {ma['peak_voltage']:.1f} V "
            f"(feasible: {c['feasible']})."
        )
    sh = R["beyond"].get("input_shaping")
    if sh:
        out.append(
            f"A ZV shaper on the thesis's LQR reduces |α| from "
            f"{abs(sh['unshaped']['max_deflection_deg']):.1f}° to "
            f"{abs(sh['shaped']['max_deflection_deg']):.1f}° and the peak voltage from "
            f"{sh['unshaped']['peak_voltage']:.1f} V to {sh['shaped']['peak_voltage']:.1f} V."
        )
    rr = st.get("rig_rayleigh_lqr", {}).get("metrics")
    if rr:
        out.append(
            f"The Rayleigh-model LQR gains on the emulated rig (future work 4) leave a "
            f"{rr['steady_state_error_pct']:.0f} % steady-state error: they do not transfer."
        )
    conv = R["beyond"].get("convergence")
    if conv and conv["beam"]:
        last = conv["beam"][-1]
        ex = conv["euler_bernoulli_clamped_rad_s"][0]
        out.append(
            f"beam (clamped) converges to Euler-Bernoulli: ω₁ = {last['omega'][0]:.3f} "
            f"rad/s at N = {last['N']} vs {ex:.3f} rad/s; Table 3.1's link as described "
            "has 27.75 rad/s, not 18.5 rad/s."
        )
    out.extend(two_links_findings(R.get("two_links", {})))
    out.append(
        "Rows measured on the thesis's rig are compared with an emulated rig; its "
        "numbers describe our emulator, not the thesis's hardware."
    )
    return out


def _pct(v: float) -> str:
    return f"{v:.1f} %"


def two_links_findings(T: dict[str, Any]) -> list[str]:
    """Findings of the "Two links" section (``results["two_links"]``)."""
    out = []
    md = T.get("modes")
    if md:
        worst = max(c["max_abs_rel_err"] for c in md["cases"])
        out.append(
            f"Two links: De Luca's arm with {md['elements_per_link']} elements per link matches "
            f"the exact Euler-Bernoulli chain in its first {md['n_modes']} frequencies to "
            f"{worst:.1e} (relative) in all {len(md['cases'])} locked/free joint cases."
        )
    c = T.get("control")
    if c and "lqr" in c and "pd" in c:
        a_l = max(abs(v["max_deflection_deg"]) for v in c["lqr"]["links"].values())
        a_p = max(abs(v["max_deflection_deg"]) for v in c["pd"]["links"].values())
        th = {k: math.degrees(c[k]["outputs"]["theta_1"]["final_value"]) for k in ("lqr", "pd")}
        verdict = {(True, True): "both meet", (False, False): "neither meets",
                   (True, False): "only the LQR meets", (False, True): "only the PD meets"}[
            (bool(c["lqr"]["passed"]), bool(c["pd"]["passed"]))]  # fmt: skip
        out.append(
            f"On the nonlinear two-link arm the default LQR deflects the links by up to "
            f"{a_l:.1f}° (Table 5.1: 10°); the default joint PD by only {a_p:.1f}°, but after "
            f"{c['t_end']:g} s its θ₁ is at {th['pd']:.1f}° of {c['targets_deg']['theta_1']:g}° "
            f"(LQR {th['lqr']:.1f}°); {verdict} Table 5.1."
        )
    r = T.get("rig_2dsfl")
    if r:
        f = r["fit"]
        th, al = min(f["theta_1"], f["theta_2"]), max(f["alpha_1"], f["alpha_2"])
        verdict = ("the joint angles are predicted, the deflections are not" if th >= 80 and al < 50
                   else "see the section for what limits the fits")  # fmt: skip
        out.append(
            "The real 2DSFL log replayed through the arm with the lab's gains: fit θ₁ "
            f"{_pct(f['theta_1'])}, θ₂ {_pct(f['theta_2'])}, α₁ {_pct(f['alpha_1'])}, "
            f"α₂ {_pct(f['alpha_2'])} (NRMSE, 100 % = perfect): {verdict}."
        )
    return out


def two_links_notes(T: dict[str, Any]) -> dict[str, list[str]]:
    """The explanations of the "Two links" section, with the run's numbers."""
    notes: dict[str, list[str]] = {}
    c = T.get("control", {})
    if c:
        notes["control"] = [
            "Both controllers are exactly flexlink step arm --lqr / --pid with their "
            "defaults (LQR: Bryson's rule, each θ_k weighted by its step, each α_k by 10°, "
            "each torque by 5 N m, designed at the target pose on the arm's modes below half "
            "the Nyquist rate and discretised at the sample period; PD: a rigid joint loop "
            "at 0.3 × the lowest locked-joint frequency, damping 0.7, the joint rate from "
            "the encoder through a 50 Hz filter). Neither is tuned for Table 5.1.",
            "De Luca's elbow has no stator inertia (J_stator_2 = 0): then the elbow torque's "
            "reaction acts on link 1's bare tip rotation, a stiff FE mode (~3 × 10⁴ rad/s) "
            "far above the Nyquist rate (docs/arm.md: at 1 kHz the joint PD blows up at "
            "t = 0.055 s, which flexlink design arm --pid predicts from the full "
            "linearisation, max |z| = 1.28, and the LQG is unstable; the LQR, which "
            "ignores that mode, is not). The control study gives the elbow servo's housing "
            "0.01 kg m² and the links 2 % modal damping.",
            "The inputs are torques (N m): Table 5.1's limit is a voltage (10 V), so |u_k| "
            "is reported with its peak and not judged (no torque limit is defined for this "
            "arm).",
        ]
    r = T.get("rig_2dsfl", {})
    if r:
        notes["rig"] = _rig_notes(r)
    return notes


def _rig_notes(r: dict[str, Any]) -> list[str]:
    """Why the 2DSFL fits are what they are; every claim follows the run's numbers."""
    out = [
        "The replay runs on the arm linearised at the straight pose (exact ZOH on the "
        f"log's 2 ms grid, {r['n_states']} states: compare --replay linear); compare's "
        "default closes the lab's gains around the nonlinear arm instead, about 25 s of "
        "CPU for this log, beyond the report's 10 s budget. In the log "
        f"|θ₁| ≤ {r['max_abs_deg']['theta_1']:.1f}° and |θ₂| ≤ "
        f"{r['max_abs_deg']['theta_2']:.1f}° (docs/arm.md compares the linearised with "
        "the nonlinear arm over the first 5 s: the fits agree within 1.8 points)."
    ]
    sl, lk = r["closed_loop_slowest"], r["locked_joints_first_rad_s"]
    pairs = " and ".join(f"{p['omega_n']:.1f} rad/s (ζ {p['zeta']:.2f})" for p in sl[:2])
    light = [p for p in sl if p["zeta"] < 0.1 and p["omega_n"] < 40.0]  # near 12.5 rad/s
    out.append(
        "Link 1's ringing: between steps the lab's link 1 rings at about 12.3–12.7 rad/s "
        "with a damping ratio of a few percent (the data's README, measured outside "
        f"flexlink). The replayed closed loop's slowest pairs are {pairs}; with every joint "
        f"locked the arm's first frequency is {lk[0]:.1f} rad/s. "
        + ("No closed-loop pair below 40 rad/s is lightly damped (ζ < 0.1), so the model's α₁ "
           "dies out where the lab's keeps ringing." if not light else
           f"A lightly damped pair at {light[0]['omega_n']:.1f} rad/s remains.")
    )  # fmt: skip
    cp = r.get("coupling", {})
    if cp.get("n_windows"):
        under = cp["theta_2_sim_deg"] < cp["theta_2_log_deg"]
        out.append(
            f"The coupling of stage 1 into stage 2 is {'under' if under else 'over'}-predicted: "
            f"in the {cp['window_s']:g} s after each step of joint 1 (joint 2 holding), the "
            f"largest |θ₂ − r₂| is {cp['theta_2_log_deg']:.2f}° in the log and "
            f"{cp['theta_2_sim_deg']:.2f}° in the model, the largest |α₂| "
            f"{cp['alpha_2_log_deg']:.2f}° and {cp['alpha_2_sim_deg']:.2f}° (medians over "
            f"{cp['n_windows']} steps); the second servo rides on link 1's tip."
        )
    steps = ", ".join(f"joint {k[-1]}: θ {v['theta_fit_median']:.1f} %, α "
                      f"{v['alpha_fit_median']:.1f} %" for k, v in r["steps"].items())  # fmt: skip
    z = r.get("alpha_1_zero_s", 0.0)
    out.append(
        (f"α₁ reads exactly 0 for the log's first {z:.2f} s (the strain-gauge channel starts "
         "late); " if z > 0 else "")
        + "the NRMSE fit of a small signal is sensitive to every offset and phase error; per "
        f"step the median fits are {steps}."
    )  # fmt: skip
    return out
