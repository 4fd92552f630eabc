"""The thesis's study end to end (``flexlink reproduce``): a self-contained HTML report,
``results.json`` and figures.

Python use::

    from flexlink.study import reproduce, StudyConfig
    study = reproduce("results", config=StudyConfig.quick_config(), force=True)

Modules: :mod:`~flexlink.study.thesis_data` (published values),
:mod:`~flexlink.study.run` (the sections), :mod:`~flexlink.study.figures`,
:mod:`~flexlink.study.report` (HTML, JSON), :mod:`~flexlink.study.output`
(manifest and atomic publishing).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

from .run import Study, StudyConfig, run_study

__all__ = ["reproduce", "findings", "StudyConfig", "Study", "run_study"]


def findings(study: Study) -> list[str]:
    """Plain-language findings about the thesis, with numbers from this run."""
    R = study.results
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
            f"An automatic LQR search meets every Table 5.1 spec with a 5 % margin: "
            f"settling {ma['settling_time']:.2f} s, |α| = "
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
    out.append(
        "Rows measured on the thesis's rig are compared with an emulated rig; its "
        "numbers describe our emulator, not the thesis's hardware."
    )
    return out


def reproduce(out: str = "results", *, config: StudyConfig | None = None, force: bool = False,
              progress: Callable[[str, int, int], None] | None = None) -> Study:  # fmt: skip
    """Run the study and write ``out/report.html``, ``results.json``, ``figures/``.

    Raises
    ------
    OutputDirError
        If ``out`` holds files this command did not write and ``force`` is false
        (checked before any work is done).
    """
    from .figures import render
    from .output import StagedOutput, check_out_dir
    from .report import render_html, results_json

    check_out_dir(out, force=force)
    t0 = time.perf_counter()
    study = run_study(config, progress=progress)
    if progress is not None:
        progress("figures and report", len(study.timings), len(study.timings) + 1)
    with StagedOutput(out, force=force) as staged:
        pngs: dict[str, bytes] = {}
        for spec in study.figures:
            png, svg = render(spec)
            pngs[spec.fid] = png
            staged.write_bytes(f"figures/{spec.fid}.png", png)
            staged.write_bytes(f"figures/{spec.fid}.svg", svg)
        staged.write_text("results.json", results_json(study.results))
        study.findings = findings(study)  # type: ignore[attr-defined]
        staged.write_text("report.html", render_html(study, pngs, study.findings))
        meta: dict[str, Any] = {
            "note": "run metadata (not part of results.json, which is deterministic)",
            "timings_s": {**study.timings, "total": time.perf_counter() - t0},
            "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        staged.write_text("run-meta.json", json.dumps(meta, indent=1) + "\n")
    study.timings["total"] = time.perf_counter() - t0
    return study
