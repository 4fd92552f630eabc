"""The thesis's study end to end: every reproduced figure and table, and what goes beyond.

:func:`run_study` runs the sections in order, collecting numbers in ``study.results``
(what ``results.json`` holds), traces in ``study.traces`` and figures in
``study.figures``; a section hands what a later one needs explicitly, as a typed
result (:class:`OpenLoopInputs`, :class:`Designs`). The words of the report (table
notes, captions) come from :mod:`flexlink.study.prose`. Everything is seeded; no
timestamps enter the results.

Inferred inputs (the thesis does not document them) are fitted here, stated in the
report and stored under ``results["inputs"]``:

- Table 3.2 (``lumped``): ``lumped`` integrates (a zero eigenvalue), so a plain voltage
  step never settles; a voltage *pulse* ``(V, T)`` is fitted to the five printed metrics.
- Table 3.3 (``thesis-rayleigh``): the capsule's spurious ground stiffness gives a finite
  DC gain, so a step of ``80° / G(0)`` (about 10.7 V for N = 1, not Table 4.2's 6 V)
  settles at 80°; the printed rise time = settling time = 0.77 s and zero overshoot
  point to a ramp-and-hold voltage, fitted on the seven-element model.
- Table 4.3 (rig): a voltage pulse fitted on the linear stand-in of the emulated rig
  (``beam``, consistent parameters), then run once on :class:`~flexlink.rig.VirtualRig`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from ..errors import ParameterError
from . import prose
from .figures import FigureSpec, Mark, Panel, Series
from .thesis_data import (
    APPENDIX_II_CTRB_RANK,
    APPENDIX_III_A,
    APPENDIX_III_B,
    APPENDIX_III_C,
    APPENDIX_III_POLES,
    METRICS,
    TABLE_5_1,
    TABLES,
)
from .two_links import sec_two_links

__all__ = ["StudyConfig", "Study", "run_study", "SECTIONS", "OpenLoopInputs", "Designs"]

TARGET_DEG = 80.0
TARGET = math.radians(TARGET_DEG)
KEEP = (*METRICS, "peak_voltage")
#: start of the zoomed tip-deflection figures 5.6 and 5.9 (s): after the voltage ramp
ZOOM_T0 = 1.0


@dataclass(frozen=True)
class StudyConfig:
    """Budget of the study. ``quick()`` is the reduced configuration used by tests.

    Attributes
    ----------
    t_end : float
        Simulation horizon of every step (s), as the thesis's 5 s.
    fit_evals : int
        Nelder-Mead evaluations per inferred input.
    beam_N, am_modes : int
        Discretisation of ``beam`` / ``assumed-modes`` in the comparisons.
    conv_N : tuple of int
        Element counts of the convergence study.
    auto_budget : (int, int, int) or None
        ``n_initial, n_rounds, n_per_round`` of the automatic design; ``None`` (the
        default) uses exactly the search of ``flexlink design lumped --auto``.
    rig : bool
        Run the emulated rig (else its rows are left empty).
    seed : int
        Seed of the emulated rig and the automatic design.
    arm_t_end, arm_dt : float
        "Two links": horizon (s) and sample period (s) of the nonlinear arm's closed loops.
    arm_pose_step_deg : float
        Elbow-angle step of the pose map (deg).
    arm_frame_dt : float
        Simulated time between frames of the arm's animation (s).
    arm_log_window : float
        Seconds of the 2DSFL log shown in its figure (the fits use all of it).
    """

    t_end: float = 5.0
    fit_evals: int = 120
    beam_N: int = 6
    am_modes: int = 4
    conv_N: tuple[int, ...] = (1, 2, 4, 7, 10, 20, 40)
    am_conv: tuple[int, ...] = (1, 2, 3, 4, 6, 8)
    auto_budget: tuple[int, int, int] | None = None
    rig: bool = True
    seed: int = 2024
    quick: bool = False
    arm_t_end: float = 2.0
    arm_dt: float = 2e-3
    arm_pose_step_deg: float = 10.0
    arm_frame_dt: float = 0.04
    arm_log_window: float = 20.0

    @classmethod
    def quick_config(cls) -> StudyConfig:
        """A reduced configuration (a few seconds) for tests."""
        return cls(
            t_end=3.0,
            fit_evals=25,
            beam_N=3,
            am_modes=2,
            conv_N=(1, 2, 4),
            am_conv=(1, 2, 3),
            auto_budget=(16, 1, 8),
            quick=True,
            arm_t_end=1.0,
            arm_pose_step_deg=30.0,
            arm_frame_dt=0.05,
            arm_log_window=6.0,
        )


# ----------------------------------------------------------------------------------
# small helpers
# ----------------------------------------------------------------------------------
def _metrics(t: np.ndarray, theta: np.ndarray, alpha: np.ndarray | None, u: np.ndarray,
             target: float = TARGET) -> dict[str, Any]:  # fmt: skip
    from ..metrics import step_metrics

    with np.errstate(invalid="ignore", divide="ignore"):
        m = step_metrics(t, theta, target=target, alpha=alpha, u=u).to_dict()
    out = {k: m[k] for k in KEEP}
    out["flags"] = list(m.get("flags", []))
    return out


def _eig_list(ev: Any) -> list[list[float]]:
    ev = np.asarray(ev, complex)
    ev = ev[np.lexsort((ev.imag, ev.real))]
    return [[float(z.real), float(z.imag)] for z in ev]


def _trace(t: np.ndarray, theta: np.ndarray, alpha: np.ndarray | None, V: np.ndarray) -> dict:
    return {"t": np.asarray(t), "theta": np.asarray(theta),
            "alpha": None if alpha is None else np.asarray(alpha), "V": np.asarray(V)}  # fmt: skip


def _dense(lin: Any) -> Any:
    return lin.dense() if hasattr(lin, "dense") else lin


def ramp_hold(V: float, T: float) -> Any:
    """Voltage rising linearly to ``V`` over ``T`` s, then held."""
    from ..sim.signals import Ramp

    return Ramp(V / T, 0.0) - Ramp(V / T, T)


def pulse(V: float, T: float) -> Any:
    """``V`` volts from 0 to ``T`` s."""
    from ..sim.signals import Pulse

    return Pulse(V, 0.0, T)


def open_loop(lin: Any, signal: Any, t_end: float) -> dict[str, Any]:
    """Open-loop simulation: trace and metrics."""
    from ..sim.linear import simulate

    r = simulate(lin, signal, t_end=t_end)
    th, al = r.output("theta"), r.output("alpha")
    tr = _trace(r.t, th, al, r.u[:, 0])
    return {"trace": tr, "metrics": _metrics(r.t, th, al, r.u[:, 0])}


def regulated(lin: Any, K: np.ndarray, signal: Any, t_end: float) -> dict[str, Any]:
    """The thesis's Rayleigh loops (Figs. 5.2, 5.4, 5.7): ``u = u_ol(t) - K x``.

    The regulator is the one controller object (``state_feedback`` with the open-loop
    input as a feed-forward reference and no state reference).
    """
    from ..core.linear import as_dense
    from ..sim.closed_loop import simulate_loop, state_feedback
    from ..sim.options import StepOptions

    m, n = lin.n_inputs, lin.n_states
    ctrl = state_feedback(lin, K, ref_states=np.zeros((n, m)), feedforward=np.eye(m),
                          references=list(lin.inputs), kind="regulator")  # fmt: skip
    r = simulate_loop(lin, ctrl, signal, options=StepOptions(t_end=t_end))
    u = r.u[:, 0]
    th, al = r.output("theta"), r.output("alpha")
    A, B = as_dense(lin.A), as_dense(lin.B)
    return {"trace": _trace(r.t, th, al, u), "metrics": _metrics(r.t, th, al, u),
            "closed_loop_eigenvalues": _eig_list(np.linalg.eigvals(A - B @ K))}  # fmt: skip


def tracking(lin: Any, ctrl: Any, t_end: float) -> dict[str, Any]:
    """The tracking loop of Figs. 5.10/5.12, ``u = K (x_ref - x)``, step to 80°."""
    from ..control.simulate import step_response
    from ..sim.options import StepOptions

    res, m = step_response(lin, ctrl, StepOptions.from_deg(TARGET_DEG, t_end=t_end))
    th, al = res.output("theta"), res.output("alpha")
    d = m.to_dict()
    return {"trace": _trace(res.t, th, al, res.u[:, 0]),
            "metrics": {**{k: d[k] for k in KEEP}, "flags": list(d.get("flags", []))}}  # fmt: skip


def _loss(m: dict[str, Any], pub: dict[str, float], magnitude: bool) -> float:
    s = 0.0
    for k, v in pub.items():
        x = m.get(k, math.nan)
        if k == "max_deflection_deg" and magnitude:
            x, v = abs(x), abs(v)
        if x is None or not math.isfinite(x):
            return 1e6
        s += ((x - v) / max(abs(v), 1.0)) ** 2
    return s


def fit_input(lin: Any, family: Callable[[float, float], Any], x0: tuple[float, float],
              pub: dict[str, float], *, t_end: float, evals: int,
              magnitude: bool = True) -> dict[str, Any]:  # fmt: skip
    """Fit the two parameters of an input family to published metrics (Nelder-Mead)."""
    from scipy.optimize import minimize

    def f(p: np.ndarray) -> float:
        if p[0] <= 0 or p[1] <= 1e-3:
            return 1e6
        return _loss(open_loop(lin, family(float(p[0]), float(p[1])), t_end)["metrics"], pub,
                     magnitude)  # fmt: skip

    res = minimize(f, np.asarray(x0, float), method="Nelder-Mead",
                   options={"maxfev": evals, "xatol": 1e-4, "fatol": 1e-6})  # fmt: skip
    V, T = (float(v) for v in res.x)
    return {"V": V, "T": T, "loss": float(res.fun), "evaluations": int(res.nfev)}


# ----------------------------------------------------------------------------------
# the study object
# ----------------------------------------------------------------------------------
@dataclass
class Study:
    """State of one run: configuration, numbers (``results``), traces and figures."""

    config: StudyConfig = field(default_factory=StudyConfig)
    results: dict[str, Any] = field(default_factory=dict)
    traces: dict[str, dict[str, Any]] = field(default_factory=dict)
    figures: list[FigureSpec] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    #: animated SVGs of the report: id -> (caption, SVG text)
    animations: dict[str, tuple[str, str]] = field(default_factory=dict)
    _models: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.results.setdefault("format", "flexlink-reproduce/1")
        self.results.setdefault("config", asdict(self.config))
        for k in ("models", "inputs", "studies", "controllers", "tables", "beyond", "two_links"):
            self.results.setdefault(k, {})

    # -- models -------------------------------------------------------------------
    def model(self, name: str, **over: Any) -> Any:
        """Load (cached) and linearise a bundled model; record its eigenvalues and flags."""
        from ..models.registry import load_model

        key = name + "".join(f",{k}={v}" for k, v in sorted(over.items()))
        if key not in self._models:
            m = load_model(name, over)
            lin = _dense(m.linearize())
            ev = np.linalg.eigvals(np.asarray(lin.A))
            flags = [{"level": d.level, "code": d.code, "message": d.message}
                     for d in m.diagnostics() if d.level in ("flag", "warning", "error")]  # fmt: skip
            entry: dict[str, Any] = {"model": name, "overrides": dict(over),
                                     "n_states": lin.n_states, "states": list(lin.states),
                                     "eigenvalues": _eig_list(ev), "flags": flags}  # fmt: skip
            if np.min(np.abs(ev)) > 1e-9:
                from ..core.linear import as_dense

                G = -as_dense(lin.C) @ np.linalg.solve(as_dense(lin.A), as_dense(lin.B))
                entry["dc_gain_theta_rad_per_V"] = float(G[lin.output_index("theta"), 0])
            else:
                entry["dc_gain_theta_rad_per_V"] = math.inf
            self.results["models"][key] = entry
            self._models[key] = lin
        return self._models[key]

    def study(self, sid: str, data: dict[str, Any], description: str) -> dict[str, Any]:
        """Record a simulated study: metrics in the results, the trace for figures."""
        self.traces[sid] = data["trace"]
        entry = {"description": description, "metrics": data["metrics"]}
        for k, v in data.items():
            if k not in ("trace", "metrics"):
                entry[k] = v
        self.results["studies"][sid] = entry
        return data

    def table(self, tid: str, ours: dict[str, tuple[str, str | None]],
              extra: list[tuple[str, str, str]] | None = None,
              reasons: list[str] | None = None) -> None:  # fmt: skip
        """A thesis table: published rows beside ours (study ids) and the difference.

        ``ours`` maps each published row to ``(kind, study_id)`` (kind ``simulated`` or
        ``emulated rig``); ``extra`` rows ``(label, kind, study_id)`` are ours only.
        The difference is :data:`~flexlink.study.prose.DIFF_DEFINITION`: ours − thesis,
        of the magnitudes for the maximum deflection, the same in every table.
        """
        pub = TABLES[tid]
        rows = []
        for label, values in pub["rows"].items():
            kind, sid = ours[label]
            m = self.results["studies"].get(sid, {}).get("metrics") if sid else None
            row: dict[str, Any] = {"label": label, "kind": kind, "study": sid,
                                   "measured": label in pub["measured"],
                                   "thesis": dict(values), "ours": {}, "diff": {}}  # fmt: skip
            for k in METRICS:
                if m is None:
                    continue
                o = m.get(k, math.nan)
                row["ours"][k] = o
                th = values[k]
                if k == "max_deflection_deg":
                    row["diff"][k] = abs(o) - abs(th)
                else:
                    row["diff"][k] = o - th
            if m is not None:
                row["ours"]["peak_voltage"] = m.get("peak_voltage", math.nan)
            rows.append(row)
        ex = []
        for label, kind, sid in extra or []:
            m = self.results["studies"].get(sid, {}).get("metrics")
            if m is not None:
                ex.append({"label": label, "kind": kind, "study": sid,
                           "ours": {k: m.get(k, math.nan) for k in KEEP}})  # fmt: skip
        self.results["tables"][tid] = {"caption": pub["caption"], "rows": rows, "extra_rows": ex,
                                       "reasons": list(reasons or []),
                                       "diff_definition": prose.DIFF_DEFINITION}  # fmt: skip

    def figure(self, fid: str, caption: str, panels: list[Panel], ncols: int = 2) -> None:
        self.figures.append(FigureSpec(fid, caption, panels, ncols))


#: one curve of a figure: study id, legend label, model (its colour), variant (style)
Item = tuple[str, str, str, int]


@dataclass(frozen=True)
class OpenLoopInputs:
    """What Chapter 3 hands on: the inferred open-loop inputs (signals) per model."""

    lumped: Any
    ray1: Any
    ray7: Any


@dataclass(frozen=True)
class Designs:
    """What Chapter 5 hands on: the thesis's controllers the later sections reuse."""

    rayleigh_lqr_K: np.ndarray  # Appendix V on thesis-rayleigh N = 1
    lumped_lqr: Any  # Appendix VI on lumped (StateFeedback)


def _thesis_marks(rows: list[tuple[str, str, str]]) -> tuple[list[Mark], list[Mark]]:
    """Thesis values drawn on the (θ, α) panels for published rows ``(table, row, model)``:
    the settling time as a vertical line, the maximum deflection as a horizontal one
    (± when the thesis printed no sign)."""
    th, al = [], []
    for tid, row, model in rows:
        v = TABLES[tid]["rows"][row]
        lab = f"thesis, Table {tid}" + ("" if len(rows) == 1 else f" ({model})")
        th.append(Mark("thesis", lab, x=v["settling_time"], model=model))
        a = v["max_deflection_deg"]
        al += [Mark("thesis", lab, y=a, model=model)]
        if a > 0:
            al.append(Mark("thesis", lab, y=-a, model=model))
    return th, al


def _limit_marks() -> tuple[list[Mark], list[Mark]]:
    lab = "Table 5.1 limit"
    over = TARGET_DEG * (1 + TABLE_5_1["overshoot_pct"] / 100)
    amax = TABLE_5_1["max_deflection_deg"]
    return (
        [Mark("limit", lab, y=over), Mark("limit", lab, x=TABLE_5_1["settling_time"])],
        [Mark("limit", lab, y=amax), Mark("limit", lab, y=-amax)],
    )


def _theta_alpha_panels(study: Study, items: list[Item], *,
                        thesis: list[tuple[str, str, str]] | None = None, limits: bool = False,
                        zoom: tuple[float, float] | None = None) -> list[Panel]:  # fmt: skip
    """Panels (a) hub angle and (b) tip deflection for the traces ``items``, with the
    thesis's printed values of the rows ``thesis`` and, with ``limits``, Table 5.1."""
    th, al = [], []
    for sid, label, model, variant in items:
        tr = study.traces.get(sid)
        if tr is None:
            continue
        th.append(Series(label, tr["t"], np.rad2deg(tr["theta"]), model=model, variant=variant))
        if tr["alpha"] is not None:
            al.append(Series(label, tr["t"], np.rad2deg(tr["alpha"]), model=model,
                             variant=variant))  # fmt: skip
    mth = [Mark("guide", "80° target", y=TARGET_DEG)]
    mal: list[Mark] = []
    if limits:
        lt, la = _limit_marks()
        mth += lt
        mal += la
    if thesis:
        tt, ta = _thesis_marks(thesis)
        mth += tt
        mal += ta
    return [
        Panel(th, "hub angle θ (deg)", title="(a) angle turned by the hub", marks=mth),
        Panel(
            al,
            "tip deflection α (deg)",
            title="(b) tip deflection" + (f" (zoom: t ≥ {zoom[0]:g} s)" if zoom else ""),
            marks=[] if zoom else mal,
            xlim=zoom,
        ),  # fmt: skip
    ]


# ----------------------------------------------------------------------------------
# sections
# ----------------------------------------------------------------------------------
def sec_models(s: Study) -> None:
    """Models: Appendix III reproduced; eigenvalues and flags of every model."""
    cfg = s.config
    r1 = s.model("thesis-rayleigh", N=1)
    A, B, C = (np.asarray(r1.A), np.asarray(r1.B), np.asarray(r1.C)[:4])
    At, Bt, Ct = (np.asarray(x) for x in (APPENDIX_III_A, APPENDIX_III_B, APPENDIX_III_C))

    def relerr(X: np.ndarray, Y: np.ndarray) -> float:
        mask = np.abs(Y) > 0
        e = np.abs(X[mask] - Y[mask]) / np.abs(Y[mask])
        z = np.abs(X[~mask]).max() if (~mask).any() else 0.0
        return float(max(e.max(), z))

    s.results["appendix_III"] = {
        "states": list(r1.states),
        "A": A.tolist(), "B": B.tolist(), "C": C.tolist(),
        "A_thesis": APPENDIX_III_A, "B_thesis": APPENDIX_III_B, "C_thesis": APPENDIX_III_C,
        "max_rel_err_A": relerr(A, At), "max_rel_err_B": relerr(B, Bt),
        "max_rel_err_C": relerr(C, Ct),
    }  # fmt: skip
    s.model("thesis-rayleigh", N=7)
    s.model("thesis-rayleigh", N=7, omega_scaling="literal")
    s.model("lumped")
    s.model("beam", N=cfg.beam_N)
    s.model("beam", N=cfg.beam_N, params="consistent", zeta=0.03)
    s.model("assumed-modes", n_modes=cfg.am_modes)
    s.model("assumed-modes", n_modes=cfg.am_modes, params="consistent", zeta=0.03)
    g1 = s.results["models"]["thesis-rayleigh,N=1"]["dc_gain_theta_rad_per_V"]
    s.results["rayleigh_voltage_for_80deg"] = {"N=1": TARGET / g1}


def sec_ch3(s: Study) -> OpenLoopInputs:
    """Chapter 3: Figs. 3.4, 3.10, 3.12; Tables 3.2-3.4 with inferred inputs."""
    from ..sim.signals import Step

    cfg = s.config
    lum = s.model("lumped")
    fit = fit_input(lum, pulse, (1.0, 1.0), TABLES["3.2"]["rows"]["Lumped parameter model"],
                    t_end=cfg.t_end, evals=cfg.fit_evals)  # fmt: skip
    s.results["inputs"]["table_3_2"] = {"model": "lumped", "family": "voltage pulse (V, T)", **fit}
    sig_l = pulse(fit["V"], fit["T"])
    s.study(
        "lumped_ol",
        open_loop(lum, sig_l, cfg.t_end),
        f"lumped, voltage pulse {fit['V']:.3f} V for {fit['T']:.3f} s (fitted to Table 3.2)",
    )
    s.study(
        "lumped_step6",
        open_loop(lum, Step(6.0), cfg.t_end),
        "lumped, 6 V step (Table 4.2's voltage): the hub integrates, never settles",
    )
    for name, over, label in [
        ("beam", {"N": cfg.beam_N}, "beam_ol"),
        ("beam", {"N": cfg.beam_N, "params": "consistent", "zeta": 0.03}, "beamc_ol"),
        ("assumed-modes", {"n_modes": cfg.am_modes}, "am_ol"),
    ]:
        s.study(
            label,
            open_loop(s.model(name, **over), sig_l, cfg.t_end),
            f"{prose.model_label(name, over)}, the same pulse as Table 3.2",
        )
    # Rayleigh, single element: the DC-implied step and Table 4.2's 6 V
    r1 = s.model("thesis-rayleigh", N=1)
    v80 = s.results["rayleigh_voltage_for_80deg"]["N=1"]
    s.study(
        "ray1_step",
        open_loop(r1, Step(v80), cfg.t_end),
        f"thesis-rayleigh N = 1, step of {v80:.3f} V (80° / DC gain)",
    )
    s.study(
        "ray1_step6",
        open_loop(r1, Step(6.0), cfg.t_end),
        "thesis-rayleigh N = 1, 6 V step (Table 4.2)",
    )
    g1 = s.results["models"]["thesis-rayleigh,N=1"]["dc_gain_theta_rad_per_V"]
    r7 = s.model("thesis-rayleigh", N=7)
    g7 = s.results["models"]["thesis-rayleigh,N=7"]["dc_gain_theta_rad_per_V"]
    s.results["rayleigh_voltage_for_80deg"]["N=7"] = TARGET / g7
    pub33 = TABLES["3.3"]["rows"]["Rayleigh beam model using bond graph"]
    fit7 = fit_input(r7, ramp_hold, (TARGET / g7, 0.9), pub33, t_end=cfg.t_end,
                     evals=cfg.fit_evals)  # fmt: skip
    s.results["inputs"]["table_3_3"] = {"model": "thesis-rayleigh N=7",
                                        "family": "ramp-and-hold voltage (V, T)", **fit7}  # fmt: skip
    sig_r7 = ramp_hold(fit7["V"], fit7["T"])
    s.study(
        "ray7_ol",
        open_loop(r7, sig_r7, cfg.t_end),
        f"thesis-rayleigh N = 7, voltage ramp to {fit7['V']:.1f} V over {fit7['T']:.3f} s "
        "then held (fitted to Table 3.3)",
    )
    fit1 = fit_input(r1, ramp_hold, (v80, 0.9), pub33, t_end=cfg.t_end, evals=cfg.fit_evals)
    s.results["inputs"]["table_3_3_N1"] = {"model": "thesis-rayleigh N=1",
                                           "family": "ramp-and-hold voltage (V, T)", **fit1}  # fmt: skip
    s.study(
        "ray1_ol",
        open_loop(r1, ramp_hold(fit1["V"], fit1["T"]), cfg.t_end),
        f"thesis-rayleigh N = 1, ramp to {fit1['V']:.2f} V over {fit1['T']:.3f} s (fitted)",
    )
    final6 = {k: float(np.rad2deg(s.traces[k]["theta"][-1])) for k in ("lumped_step6",
                                                                       "ray1_step6")}  # fmt: skip
    s.table("3.2", {"Lumped parameter model": ("simulated", "lumped_ol")},
            extra=[("lumped, 6 V step (Table 4.2 voltage)", "simulated", "lumped_step6"),
                   ("beam (Table 3.1 as printed), same pulse", "simulated", "beam_ol"),
                   ("beam (consistent set, ζ = 0.03), same pulse", "simulated", "beamc_ol"),
                   ("assumed-modes (Table 3.1), same pulse", "simulated", "am_ol")],
            reasons=prose.reasons_3_2(V=fit["V"], T=fit["T"], loss=fit["loss"],
                                      theta6_deg=final6["lumped_step6"]))  # fmt: skip
    s.table("3.3", {"Rayleigh beam model using bond graph": ("simulated", "ray7_ol")},
            extra=[("thesis-rayleigh N = 1, fitted ramp-and-hold", "simulated", "ray1_ol"),
                   (f"thesis-rayleigh N = 1, {v80:.2f} V step", "simulated", "ray1_step"),
                   ("thesis-rayleigh N = 1, 6 V step", "simulated", "ray1_step6")],
            reasons=prose.reasons_3_3(g1=g1, v80=v80, theta6_deg=final6["ray1_step6"],
                                      V7=fit7["V"], T7=fit7["T"]))  # fmt: skip
    s.table("3.4", {"Lumped parameter model": ("simulated", "lumped_ol"),
                    "Rayleigh beam model using bond graph": ("simulated", "ray7_ol")},
            extra=[("beam (consistent set), same pulse as lumped", "simulated", "beamc_ol"),
                   ("assumed-modes (Table 3.1), same pulse", "simulated", "am_ol")],
            reasons=prose.REASONS_3_4)  # fmt: skip
    s.figure("fig3_4", prose.caption("fig3_4"),
             _theta_alpha_panels(s, [("lumped_ol", "lumped", "lumped", 0),
                                     ("beam_ol", f"beam N={cfg.beam_N}", "beam", 0),
                                     ("am_ol", f"assumed-modes n={cfg.am_modes}",
                                      "assumed-modes", 1)],
                                 thesis=[("3.2", "Lumped parameter model", "lumped")]))  # fmt: skip
    s.figure("fig3_10", prose.caption("fig3_10", v80=v80),
             _theta_alpha_panels(s, [("ray1_step", f"{v80:.2f} V step", "thesis-rayleigh", 0),
                                     ("ray1_ol", "ramp-and-hold (fitted)", "thesis-rayleigh",
                                      1)]))  # fmt: skip
    s.figure(
        "fig3_12",
        prose.caption("fig3_12"),
        _theta_alpha_panels(
            s,
            [("ray7_ol", "thesis-rayleigh N=7", "thesis-rayleigh", 0)],
            thesis=[("3.3", "Rayleigh beam model using bond graph", "thesis-rayleigh")],
        ),
    )
    return OpenLoopInputs(lumped=sig_l, ray1=Step(v80), ray7=sig_r7)


def sec_ch4(s: Study) -> None:
    """Chapter 4: the emulated rig's open-loop run (Tables 4.3-4.6, Figs. 4.4-4.7)."""
    cfg = s.config
    bc = s.model("beam", N=cfg.beam_N, params="consistent", zeta=0.03)
    pub = TABLES["4.3"]["rows"]["Flexible manipulator"]
    fit = fit_input(bc, pulse, (1.0, 1.0), pub, t_end=cfg.t_end, evals=cfg.fit_evals,
                    magnitude=True)  # fmt: skip
    s.results["inputs"]["table_4_3"] = {"model": "beam params=consistent zeta=0.03 (rig stand-in)",
                                        "family": "voltage pulse (V, T)", **fit}  # fmt: skip
    if cfg.rig:
        from ..rig import VirtualRig
        from ..rig.experiment import VoltagePulse

        # the stand-in misses the rig's Coulomb friction and backlash: correct the pulse
        # width on the rig itself so that the final angle matches the printed error
        # (final ~ V (T - T_stick)); two rig runs
        want = TARGET * (1 - pub["steady_state_error_pct"] / 100)
        rig = VirtualRig(seed=cfg.seed)
        rr = rig.run(VoltagePulse(fit["V"], fit["T"]), cfg.t_end)
        got = float(np.asarray(rr.columns["theta"])[-1])
        if got > 0:
            fit["T_rig"] = fit["T"] * want / got
            rig = VirtualRig(seed=cfg.seed)
            rr = rig.run(VoltagePulse(fit["V"], fit["T_rig"]), cfg.t_end)
        else:
            fit["T_rig"] = fit["T"]
        c = rr.columns
        t, th, al, V = (np.asarray(c[k]) for k in ("t", "theta", "alpha", "applied_voltage"))
        s.study("rig_ol", {"trace": _trace(t, th, al, V), "metrics": _metrics(t, th, al, V),
                           "trip": None if rr.trip is None else str(rr.trip)},
                f"emulated rig (VirtualRig, seed {cfg.seed}), voltage pulse {fit['V']:.3f} V "
                f"for {fit['T_rig']:.3f} s")  # fmt: skip
        from ..rig.compare import nrmse_fit, replay

        for name, over, sid in [
            ("lumped", {}, "lumped_replay"),
            ("beam", {"N": cfg.beam_N, "params": "consistent", "zeta": 0.03}, "beamc_replay"),
            ("assumed-modes", {"n_modes": cfg.am_modes, "params": "consistent", "zeta": 0.03},
             "amc_replay"),
            ("thesis-rayleigh", {"N": 7}, "ray7_replay"),
        ]:  # fmt: skip
            lin = s.model(name, **over)
            sim = replay(lin, t, V)
            s.study(sid, {"trace": _trace(t, sim["theta"], sim["alpha"], sim["V"]),
                          "metrics": _metrics(t, sim["theta"], sim["alpha"], sim["V"]),
                          "fit_theta_nrmse_pct": nrmse_fit(th, sim["theta"]),
                          "fit_alpha_nrmse_pct": nrmse_fit(al, sim["alpha"])},
                    f"{prose.model_label(name, over)}: the emulated rig's logged voltage "
                    "replayed")  # fmt: skip
    rig_row = ("emulated rig", "rig_ol" if cfg.rig else None)
    extra = [
        ("lumped, rig voltage replayed", "simulated", "lumped_replay"),
        ("beam (consistent), rig voltage replayed", "simulated", "beamc_replay"),
        ("assumed-modes (consistent), rig voltage replayed", "simulated", "amc_replay"),
        ("thesis-rayleigh N = 7, rig voltage replayed", "simulated", "ray7_replay"),
    ]
    s.table("4.3", {"Flexible manipulator": rig_row},
            reasons=prose.reasons_4_3(V=fit["V"], T=fit["T"],
                                      T_rig=fit.get("T_rig", fit["T"])))  # fmt: skip
    s.table(
        "4.4",
        {"Lumped parameter model": ("simulated", "lumped_ol"), "Flexible manipulator": rig_row},
        extra=extra[:1],
        reasons=prose.REASONS_4_4,
    )
    s.table(
        "4.5",
        {
            "Rayleigh beam model using bond graph": ("simulated", "ray7_ol"),
            "Flexible manipulator": rig_row,
        },
        extra=extra[3:] + extra[1:3],
        reasons=prose.REASONS_4_5_4_6,
    )
    s.table("4.6", {"Rayleigh beam model using bond graph": ("simulated", "ray7_ol"),
                    "Flexible manipulator": rig_row,
                    "Lumped parameter model": ("simulated", "lumped_ol")},
            extra=extra, reasons=prose.REASONS_4_5_4_6)  # fmt: skip
    rig_th = ("4.3", "Flexible manipulator", "rig")
    s.figure("fig4_4", prose.caption("fig4_4"),
             _theta_alpha_panels(s, [("rig_ol", "emulated rig", "rig", 0)],
                                 thesis=[rig_th]))  # fmt: skip
    s.figure("fig4_5", prose.caption("fig4_5"),
             _theta_alpha_panels(s, [("rig_ol", "emulated rig", "rig", 0),
                                     ("lumped_replay", "lumped, rig voltage replayed", "lumped",
                                      0),
                                     ("lumped_ol", "lumped, Table 3.2 input", "lumped", 1)],
                                 thesis=[rig_th, ("3.2", "Lumped parameter model",
                                                  "lumped")]))  # fmt: skip
    s.figure("fig4_6", prose.caption("fig4_6"),
             _theta_alpha_panels(s, [("rig_ol", "emulated rig", "rig", 0),
                                     ("ray7_ol", "thesis-rayleigh N=7, Table 3.3 input",
                                      "thesis-rayleigh", 0),
                                     ("ray7_replay", "thesis-rayleigh N=7, rig voltage",
                                      "thesis-rayleigh", 1),
                                     ("beamc_replay", "beam (consistent), rig voltage", "beam",
                                      0)],
                                 thesis=[rig_th, ("3.3", "Rayleigh beam model using bond graph",
                                                  "thesis-rayleigh")]))  # fmt: skip
    s.figure("fig4_7", prose.caption("fig4_7"),
             _theta_alpha_panels(s, [("rig_ol", "emulated rig", "rig", 0),
                                     ("lumped_replay", "lumped", "lumped", 0),
                                     ("beamc_replay", "beam (consistent)", "beam", 0),
                                     ("amc_replay", "assumed-modes (consistent)",
                                      "assumed-modes", 1),
                                     ("ray7_replay", "thesis-rayleigh N=7", "thesis-rayleigh",
                                      0)]))  # fmt: skip


def _controller_entry(lin: Any, K: np.ndarray, **extra: Any) -> dict[str, Any]:
    from ..core.linear import as_dense

    A, B = as_dense(lin.A), as_dense(lin.B)
    return {"model": lin.name, "states": list(lin.states), "K": np.asarray(K).tolist(),
            "closed_loop_eigenvalues": _eig_list(np.linalg.eigvals(A - B @ K)), **extra}  # fmt: skip


def _spec_table(metrics: dict[str, Any]) -> dict[str, Any]:
    from ..control.specs import Specs

    return Specs().check(metrics).to_dict()


def sec_ch5(s: Study, inputs: OpenLoopInputs) -> Designs:
    """Chapter 5: controllability, placement, LQR on both models and on the emulated rig."""
    cfg = s.config
    from ..control.analysis import controllability, observability
    from ..control.controller import StateFeedback
    from ..control.lqr import lqr
    from ..control.mapping import map_gains, thesis_mapping_spec
    from ..control.place import place
    from ..control.robust import loop_margins

    r1 = s.model("thesis-rayleigh", N=1)
    r7 = s.model("thesis-rayleigh", N=7)
    lum = s.model("lumped")
    cr = controllability(r1).to_dict()
    s.results["controllability"] = {
        "thesis-rayleigh N=1": {"ctrb": cr, "obsv": observability(r1).to_dict(),
                                "numpy_matrix_rank_raw": int(cr["raw_rank"]),
                                "thesis_rank": APPENDIX_II_CTRB_RANK},
        "lumped": {"ctrb": controllability(lum).to_dict(), "obsv": observability(lum).to_dict()},
    }  # fmt: skip
    # --- pole placement (Appendix III) on N = 1, mapped to N = 7
    pr = place(r1, poles=np.array(APPENDIX_III_POLES))
    Kp = np.asarray(pr.K)
    spec = thesis_mapping_spec(r1.states, r7.states, source_roles=r1.roles,
                               target_roles=r7.roles)  # fmt: skip
    Kp7 = np.asarray(map_gains(Kp, r1.states, r7.states, spec).K)
    s.study(
        "ray1_place",
        regulated(r1, Kp, inputs.ray1, cfg.t_end),
        "thesis-rayleigh N = 1, Appendix III placement, u = V_step - K x",
    )
    s.study(
        "ray7_place",
        regulated(r7, Kp7, inputs.ray7, cfg.t_end),
        "thesis-rayleigh N = 7, the N = 1 placement gains mapped (Section 5.2), u = V_ol(t) - K x",
    )
    pl_track = tracking(r1, StateFeedback(K=Kp, states=list(r1.states),
                                          ref_state=r1.roles["hub_angle"], kind="place"),
                        cfg.t_end)  # fmt: skip
    s.study(
        "ray1_place_track",
        pl_track,
        "N = 1 placement gains in the tracking loop u = K (x_ref - x) of Figs. 5.10/5.12",
    )
    s.results["controllers"]["place_appendix_III"] = _controller_entry(
        r1, Kp, requested_poles=_eig_list(np.array(APPENDIX_III_POLES)),
        max_relative_pole_error=float(pr.max_relative_error), mapped_to_N7=Kp7.tolist(),
        N7_closed_loop_stable=bool(np.max(np.linalg.eigvals(
            np.asarray(r7.A) - np.asarray(r7.B) @ Kp7).real) < 0))  # fmt: skip
    # --- LQR on the Rayleigh model: Appendix IV (identity) and V
    for cid, Q in (("lqr_appendix_IV", "diag(1,1,1,1,1)"),
                   ("lqr_appendix_V", "diag(1,1,1,2.5,0.001)")):  # fmt: skip
        res = lqr(r1, Q=Q, R=1.0)
        K = np.asarray(res.K)
        K7 = np.asarray(map_gains(K, r1.states, r7.states, spec).K)
        s.results["controllers"][cid] = _controller_entry(
            r1, K, Q=Q, R=1.0, mapped_to_N7=K7.tolist()
        )
        if cid == "lqr_appendix_V":
            s.study(
                "ray7_lqr",
                regulated(r7, K7, inputs.ray7, cfg.t_end),
                "thesis-rayleigh N = 7, Appendix V LQR gains mapped, u = V_ol(t) - K x",
            )
            s.study(
                "ray1_lqr",
                regulated(r1, K, inputs.ray1, cfg.t_end),
                "thesis-rayleigh N = 1, Appendix V LQR, u = V_step - K x",
            )
            ctrl = StateFeedback(K=K, states=list(r1.states), ref_state=r1.roles["hub_angle"],
                                 kind="lqr")  # fmt: skip
            s.study(
                "ray1_lqr_track",
                tracking(r1, ctrl, cfg.t_end),
                "Appendix V gains in the tracking loop u = K (x_ref - x)",
            )
            ray_K = K
    # --- LQR on lumped (Appendix VI), Table 5.3
    res = lqr(lum, Q="diag(150,1,1,3)", R=1.0)
    ctrl_l = StateFeedback(K=np.asarray(res.K), states=list(lum.states), ref_state="theta",
                           kind="lqr", info={"Q": "diag(150,1,1,3)", "R": 1.0})  # fmt: skip
    d = s.study(
        "lumped_lqr",
        tracking(lum, ctrl_l, cfg.t_end),
        "lumped, Appendix VI LQR Q = diag(150, 1, 1, 3), tracking loop",
    )
    s.results["controllers"]["lqr_appendix_VI"] = _controller_entry(
        lum, ctrl_l.K, Q="diag(150,1,1,3)", R=1.0, specs=_spec_table(d["metrics"]),
        margins=loop_margins(lum, K=ctrl_l.K).to_dict())  # fmt: skip
    # --- on the emulated rig (Section 5.5)
    if cfg.rig:
        _rig_closed(
            s,
            ctrl_l,
            lum,
            "rig_lqr",
            "emulated rig, the lumped LQR gains (Section 5.5), "
            "states from encoder and strain gauge by filtered differentiation",
        )
    rig_row = ("emulated rig", "rig_lqr" if cfg.rig else None)
    rr = s.results["studies"]["ray1_lqr_track"]["metrics"]
    reasons_r = prose.reasons_5_2(
        hub_gain=s.results["controllers"]["lqr_appendix_V"]["K"][0][4],
        reach_pct=100 - rr["steady_state_error_pct"],
    )
    s.table("5.2", {"Rayleigh beam model (LQR)": ("simulated", "ray7_lqr")},
            extra=[("N = 1, Appendix V, u = V_step − K x", "simulated", "ray1_lqr"),
                   ("N = 1, Appendix V, tracking loop", "simulated", "ray1_lqr_track")],
            reasons=reasons_r)  # fmt: skip
    reasons_l = prose.reasons_5_3(
        alpha_deg=d["metrics"]["max_deflection_deg"], peak_v=d["metrics"]["peak_voltage"]
    )
    s.table("5.3", {"Lumped parameter model (LQR)": ("simulated", "lumped_lqr")}, reasons=reasons_l)
    s.table(
        "5.4",
        {"Flexible manipulator": ("emulated rig", "rig_ol" if cfg.rig else None)},
        reasons=prose.REASONS_5_4,
    )
    s.table("5.5", {"Single link flexible manipulator (LQR)": rig_row}, reasons=prose.REASONS_5_5)
    s.table("5.6", {"Rayleigh beam model (LQR)": ("simulated", "ray7_lqr"),
                    "Single link flexible manipulator (LQR)": rig_row,
                    "Lumped parameter model (LQR)": ("simulated", "lumped_lqr")},
            reasons=prose.REASONS_5_6)  # fmt: skip
    # figures (Table 5.1's limits on every closed loop)
    R, L = "thesis-rayleigh", "lumped"
    ray_th = ("5.2", "Rayleigh beam model (LQR)", R)
    lum_th = ("5.3", "Lumped parameter model (LQR)", L)
    rig_th = ("5.5", "Single link flexible manipulator (LQR)", "rig")
    s.figure("fig5_3", prose.caption("fig5_3"),
             _theta_alpha_panels(s, [("ray1_step", "uncontrolled", R, 1),
                                     ("ray1_place", "pole placement", R, 0)],
                                 limits=True))  # fmt: skip
    s.figure("fig5_5", prose.caption("fig5_5"),
             _theta_alpha_panels(s, [("ray7_ol", "uncontrolled", R, 1),
                                     ("ray7_place", "pole placement (mapped gains)", R, 0)],
                                 limits=True))  # fmt: skip
    s.figure("fig5_6", prose.caption("fig5_6", t0=ZOOM_T0),
             _theta_alpha_panels(s, [("ray7_place", "pole placement (mapped gains)", R, 0)],
                                 zoom=(ZOOM_T0, cfg.t_end))[1:], ncols=1)  # fmt: skip
    s.figure("fig5_8", prose.caption("fig5_8"),
             _theta_alpha_panels(s, [("ray7_ol", "uncontrolled", R, 1), ("ray7_lqr", "LQR", R, 0)],
                                 thesis=[ray_th], limits=True))  # fmt: skip
    s.figure("fig5_9", prose.caption("fig5_9", t0=ZOOM_T0),
             _theta_alpha_panels(s, [("ray7_lqr", "LQR", R, 0)],
                                 zoom=(ZOOM_T0, cfg.t_end))[1:], ncols=1)  # fmt: skip
    s.figure("fig5_11", prose.caption("fig5_11"),
             _theta_alpha_panels(s, [("lumped_ol", "uncontrolled (Table 3.2 input)", L, 1),
                                     ("lumped_lqr", "LQR", L, 0)],
                                 thesis=[lum_th], limits=True))  # fmt: skip
    s.figure("fig5_13", prose.caption("fig5_13"),
             _theta_alpha_panels(s, [("lumped_lqr", "lumped model (LQR)", L, 0),
                                     ("rig_lqr", "emulated rig (LQR)", "rig", 0)],
                                 thesis=[rig_th], limits=True))  # fmt: skip
    s.figure("fig5_14", prose.caption("fig5_14"),
             _theta_alpha_panels(s, [("ray7_lqr", "Rayleigh N=7 (LQR)", R, 0),
                                     ("lumped_lqr", "lumped (LQR)", L, 0),
                                     ("rig_lqr", "emulated rig (LQR)", "rig", 0)],
                                 thesis=[ray_th, lum_th, rig_th], limits=True))  # fmt: skip
    return Designs(rayleigh_lqr_K=ray_K, lumped_lqr=ctrl_l)


def _rig_closed(
    s: Study, ctrl: Any, lin: Any, sid: str, description: str, *, kalman: bool = False
) -> None:
    from ..rig import VirtualRig
    from ..rig.experiment import reference_of, rig_controller

    rig = VirtualRig(seed=s.config.seed)
    fb = rig_controller(ctrl, lin, rig.dt, estimator="kalman" if kalman else "differentiator")
    rr = rig.run(fb, s.config.t_end, reference=reference_of(ctrl, TARGET))
    c = rr.columns
    t, th, al, V = (np.asarray(c[k]) for k in ("t", "theta", "alpha", "applied_voltage"))
    s.study(sid, {"trace": _trace(t, th, al, V), "metrics": _metrics(t, th, al, V),
                  "trip": None if rr.trip is None else str(rr.trip),
                  "n_clamped": int(rr.n_clamped)}, description)  # fmt: skip


#: the closed loops compared in the "beyond" section's table (study ids)
BEYOND_LOOPS = ("lumped_lqr", "lumped_lqr_zv", "lumped_auto", "lumped_lqg", "rig_auto", "rig_lqg",
                "rig_rayleigh_lqr", "rig_lqr")  # fmt: skip


def auto_design_lumped(lum: Any, cfg: StudyConfig) -> Any:
    """The study's automatic design: exactly ``flexlink design lumped --auto`` (the same
    defaults and seed 0) unless ``cfg.auto_budget`` sets a smaller search (tests)."""
    from ..control.auto import auto_design
    from ..sim.options import StepOptions

    keys = ("n_initial", "n_rounds", "n_per_round")
    budget = {} if cfg.auto_budget is None else dict(zip(keys, cfg.auto_budget, strict=True))
    opts = StepOptions.from_deg(TARGET_DEG, t_end=max(cfg.t_end, 2.0))  # as the CLI
    return auto_design(lum, seed=0, options=opts, **budget)


def sec_beyond(s: Study, designs: Designs) -> None:
    """Beyond the thesis: auto design, shaping, LQG, robustness, Rayleigh gains on the rig."""
    cfg = s.config
    from ..control.controller import StateFeedback
    from ..control.observers import kalman
    from ..control.robust import loop_margins, payload_sweep, stiffness_sweep
    from ..control.shaping import zv
    from ..control.simulate import step_response
    from ..sim.options import StepOptions

    lum = s.model("lumped")
    b = s.results["beyond"]
    ad = auto_design_lumped(lum, cfg)
    ctrl = ad.controller
    d = s.study(
        "lumped_auto",
        tracking(lum, ctrl, cfg.t_end),
        "lumped, automatic spec-meeting LQR design (flexlink design lumped --auto: 5 % "
        "margin on Table 5.1)",
    )
    s.results["controllers"]["auto_lumped"] = _controller_entry(
        lum, ctrl.K, Q=np.asarray(ad.Q).tolist(), R=np.asarray(ad.R).tolist(),
        feasible=bool(ad.feasible), evaluations=int(ad.evaluations),
        specs=_spec_table(d["metrics"]), margins=loop_margins(lum, K=ctrl.K).to_dict())  # fmt: skip
    # input shaping on the thesis LQR: ZV on the least-damped closed-loop mode
    ctrl_l = designs.lumped_lqr
    ev = ctrl_l.closed_loop_eigenvalues(lum)
    osc = [z for z in ev if z.imag > 1e-6]
    z0 = min(osc, key=lambda z: -z.real / abs(z))
    wn, zeta = abs(z0), -z0.real / abs(z0)
    sh = zv(wn, zeta)
    shaped = replace(ctrl_l, shaper=sh)
    ds = s.study(
        "lumped_lqr_zv",
        tracking(lum, shaped, cfg.t_end),
        f"thesis LQR with a ZV shaper (ω_n = {wn:.2f} rad/s, ζ = {zeta:.3f})",
    )
    b["input_shaping"] = {"shaper": sh.to_dict(), "unshaped": s.results["studies"]["lumped_lqr"]
                          ["metrics"], "shaped": ds["metrics"]}  # fmt: skip
    # LQG: Kalman filter from the rig's two sensors (theta, alpha) with the auto design
    obs = kalman(lum, outputs=["theta", "alpha"], process_noise=1.0, measurement_noise=1e-6)
    r, _ = step_response(lum, ctrl, StepOptions(target=TARGET, t_end=cfg.t_end), observer=obs)
    th, al, V = r.output("theta"), r.output("alpha"), r.u[:, 0]
    dq = s.study("lumped_lqg", {"trace": _trace(r.t, th, al, V), "metrics": _metrics(r.t, th, al,
                                                                                    V)},
                 "auto design with a steady-state Kalman filter on θ and α (LQG)")  # fmt: skip
    b["lqg"] = {"observer_eigenvalues": _eig_list(obs.eigenvalues), "metrics": dq["metrics"],
                "L": np.asarray(obs.L).tolist()}  # fmt: skip
    if cfg.rig:
        _rig_closed(s, ctrl, lum, "rig_auto", "emulated rig, the automatic design")
        _rig_closed(s, ctrl, lum, "rig_lqg", "emulated rig, the automatic design with a Kalman "
                    "filter on the encoder and strain gauge (LQG)", kalman=True)  # fmt: skip
        b["lqg"]["rig"] = s.results["studies"]["rig_lqg"]["metrics"]
    # robustness
    rob: dict[str, Any] = {}
    for label, fn, kw in (("stiffness", stiffness_sweep, {"factors": (0.7, 1.0, 1.3)}),
                          ("payload", payload_sweep, {"masses": (0.0, 0.025, 0.05)})):  # fmt: skip
        cases = fn("lumped", ctrl, options=StepOptions(t_end=cfg.t_end), **kw)
        rob[label] = [{"label": c.label, "stable": c.stable, "metrics": {k: c.metrics.get(k)
                       for k in KEEP}, "passed": bool(c.specs.get("passed", False))
                       if isinstance(c.specs, dict) else None,
                       "closed_loop_eigenvalues": _eig_list(c.eigenvalues)} for c in cases]  # fmt: skip
    b["robustness"] = rob
    # the Rayleigh-model gains on the emulated rig (future work item 4)
    if cfg.rig:
        Kr = designs.rayleigh_lqr_K[0]
        r1 = s.model("thesis-rayleigh", N=1)
        st = r1.states
        J2, Jeq = 0.0019, 9.76e-5
        Km = np.array([[Kr[st.index("beam.1.C.q[1]")], Kr[st.index("beam.1.C.q[2]")],
                        Kr[st.index("hub.J.p")] * Jeq, Kr[st.index("beam.1.J2.p")] * J2]])  # fmt: skip
        rc = StateFeedback(K=Km, states=["theta", "alpha", "theta_dot", "alpha_dot"],
                           ref_state="theta", kind="rayleigh-mapped")  # fmt: skip
        _rig_closed(
            s,
            rc,
            lum,
            "rig_rayleigh_lqr",
            "emulated rig with the Appendix V Rayleigh "
            "gains (flux gain dropped, momenta as inertia x rate)",
        )
        b["rayleigh_gains_on_rig"] = {"K_rig": Km.tolist(), "metrics":
                                      s.results["studies"]["rig_rayleigh_lqr"]["metrics"]}  # fmt: skip
    # Table 5.1 verdict of every closed loop compared in this section
    for sid in BEYOND_LOOPS:
        entry = s.results["studies"].get(sid)
        if entry is not None:
            entry["table_5_1_passed"] = bool(_spec_table(entry["metrics"])["passed"])
    s.figure("fig_auto", prose.caption("fig_auto"),
             _theta_alpha_panels(s, [("lumped_lqr", "lumped: thesis LQR", "lumped", 0),
                                     ("lumped_lqr_zv", "lumped: thesis LQR + ZV shaper",
                                      "lumped", 1),
                                     ("lumped_auto", "lumped: auto design", "lumped", 2),
                                     ("lumped_lqg", "lumped: auto design + Kalman (LQG)",
                                      "lumped", 3),
                                     ("rig_auto", "emulated rig: auto design", "rig", 2),
                                     ("rig_lqg", "emulated rig: LQG", "rig", 3)],
                                 limits=True))  # fmt: skip
    s.figure("fig_rayleigh_rig", prose.caption("fig_rayleigh_rig"),
             _theta_alpha_panels(s, [("rig_rayleigh_lqr", "emulated rig, Rayleigh gains", "rig",
                                      1),
                                     ("rig_lqr", "emulated rig, lumped gains", "rig", 0)],
                                 limits=True))  # fmt: skip


def _flex_freqs(lin: Any, n: int) -> list[float]:
    ev = np.linalg.eigvals(np.asarray(_dense(lin).A))
    osc = sorted(abs(z) for z in ev if z.imag > 1e-6)
    return [float(w) for w in osc[:n]]


def sec_convergence(s: Study) -> None:
    """Convergence in N: beam (clamped) against Euler-Bernoulli theory, thesis-rayleigh, AM."""
    from ..models.registry import load_model

    cfg = s.config
    L, m, EI = 0.42, 0.065, 180e9 * 0.02 * 0.001**3 / 12
    betas = np.array([1.8751040687, 4.6940911330, 7.8547574382])
    exact = (betas**2 * math.sqrt(EI / (m / L * L**4))).tolist()
    conv: dict[str, Any] = {"euler_bernoulli_clamped_rad_s": exact, "beam": [], "assumed_modes": [],
                            "thesis_rayleigh": [], "thesis_rayleigh_literal": []}  # fmt: skip
    for N in cfg.conv_N:
        lin = load_model("beam", {"N": N, "hub": "clamped"}).linearize()
        conv["beam"].append({"N": N, "omega": _flex_freqs(lin, 3)})
        for key, sc in (("thesis_rayleigh", "euler-bernoulli"), ("thesis_rayleigh_literal",
                                                                  "literal")):  # fmt: skip
            lr = load_model("thesis-rayleigh", {"N": N, "omega_scaling": sc}).linearize()
            conv[key].append({"N": N, "omega": _flex_freqs(lr, 3)})
    for n in cfg.am_conv:
        lin = load_model("assumed-modes", {"n_modes": n, "hub": "clamped"}).linearize()
        conv["assumed_modes"].append({"N": n, "omega": _flex_freqs(lin, 3)})
    s.results["beyond"]["convergence"] = conv

    def rel(rows: list[dict], k: int) -> tuple[list[int], list[float]]:
        xs, ys = [], []
        for r in rows:
            if len(r["omega"]) > k:
                xs.append(r["N"])
                ys.append(max(abs(r["omega"][k] / exact[k] - 1), 1e-12) * 100)
        return xs, ys

    panels = []
    ser = []
    for k in range(3):
        xs, ys = rel(conv["beam"], k)
        ser.append(Series(f"beam mode {k + 1}", xs, ys, model="beam", variant=k))
        xs, ys = rel(conv["assumed_modes"], k)
        ser.append(Series(f"assumed-modes mode {k + 1}", xs, ys, model="assumed-modes",
                          variant=k))  # fmt: skip
    panels.append(
        Panel(
            ser,
            "|ω/ω_EB − 1| (%)",
            xlabel="elements N / modes n",
            logx=True,
            logy=True,
            kind="marker",
            title="(a) clamped link vs Euler-Bernoulli",
        )
    )
    ser2 = []
    for v, (key, lab) in enumerate((("thesis_rayleigh", "thesis-rayleigh ω_R∝N²"),
                                    ("thesis_rayleigh_literal", "thesis-rayleigh ω_R=ω"))):  # fmt: skip
        xs = [r["N"] for r in conv[key] if r["omega"]]
        ys = [r["omega"][0] for r in conv[key] if r["omega"]]
        ser2.append(Series(lab, xs, ys, model="thesis-rayleigh", variant=v))
    xs = [r["N"] for r in conv["beam"]]
    ser2.append(Series("beam (clamped), mode 1", xs, [r["omega"][0] for r in conv["beam"]],
                       model="beam"))  # fmt: skip
    panels.append(Panel(ser2, "lowest oscillatory |λ| (rad/s)", xlabel="elements N", logx=True,
                        logy=True, kind="marker", title="(b) lowest oscillatory mode",
                        marks=[Mark("guide", f"Euler-Bernoulli, clamped: {exact[0]:.2f} rad/s",
                                    y=exact[0])]))  # fmt: skip
    s.figure("fig_convergence", prose.caption("fig_convergence"), panels)


#: the controllers of the report's (reduced) bench, its step horizon (s): half a second
#: past Table 5.1's 1 s settling limit, so that the figure shows the settling band
BENCH_REPORT_KINDS: tuple[str, ...] = ("pd", "mpc", "smc")
BENCH_REPORT_T_END = 1.5
#: the bench figure's magnified θ panel starts here (s)
BENCH_ZOOM_FROM = 0.6
#: the MPC's horizon there (bench default 50: the same step to 1 ms, 3x the time)
BENCH_REPORT_MPC_HORIZON = 20
#: colours (report models) and variants of the bench figure's controllers
_BENCH_STYLE = (("lumped", 0), ("beam", 1), ("assumed-modes", 2), ("thesis-rayleigh", 3),
                ("other", 4), ("rig", 0), ("lumped", 2), ("beam", 3), ("other", 1))  # fmt: skip


def sec_bench(s: Study) -> None:
    """Controllers on one bench (issue 12): a reduced ``bench-controllers lumped`` — the
    PD, MPC and sliding mode on the nominal plant, 1.5 s — for ``make reproduce``'s time
    budget; the full bench (nine controllers, five perturbed plants, the emulated rig) is
    ``flexlink bench-controllers lumped --rig virtual``. One figure overlays the
    controllers' θ, α and V with the Table 5.1 limits (the edges of the allowed bands)."""
    from ..rig.bench import bench_controllers

    b = bench_controllers("lumped", include=list(BENCH_REPORT_KINDS), t_end=BENCH_REPORT_T_END,
                          perturb=False, seed=s.config.seed,
                          mpc_horizon=BENCH_REPORT_MPC_HORIZON)  # fmt: skip
    rows = []
    th_s, al_s, v_s, zoom_s = [], [], [], []
    for i, r in enumerate(b.rows):
        m = {k: r.metrics.get(k) for k in KEEP}
        m["flags"] = list(r.metrics.get("flags", []))
        rows.append({"name": r.name, "kind": r.kind, "metrics": m, "passed": r.specs.passed,
                     "rms_voltage": r.rms_voltage,
                     "assumptions": r.controller.assumptions()})  # fmt: skip
        model, var = _BENCH_STYLE[i % len(_BENCH_STYLE)]
        res = r.result
        th_s.append(Series(r.name, res.t, np.rad2deg(res.output("theta")), model=model,
                           variant=var))  # fmt: skip
        al_s.append(Series(r.name, res.t, np.rad2deg(res.output("alpha")), model=model,
                           variant=var))  # fmt: skip
        v_s.append(Series(r.name, res.t, res.u[:, 0], model=model, variant=var))
        late = res.t >= BENCH_ZOOM_FROM  # the settling, magnified
        zoom_s.append(Series(r.name, res.t[late], np.rad2deg(res.output("theta"))[late],
                             model=model, variant=var))  # fmt: skip
    s.results["beyond"]["bench"] = {
        "model": "lumped", "target_deg": b.target_deg, "t_end": b.t_end,
        "reduced": "nominal plant only; PD, MPC (horizon 20 instead of 50: the same "
                   "settling time to 1 ms, a third of the time), SMC — make reproduce's time "
                   "budget; the full bench: flexlink bench-controllers lumped --rig virtual",
        "rows": rows, "skipped": dict(b.skipped)}  # fmt: skip
    lt, la = _limit_marks()
    vmax, amax = TABLE_5_1["peak_voltage"], TABLE_5_1["max_deflection_deg"]
    ts, t_end = TABLE_5_1["settling_time"], b.t_end
    band = "Table 5.1: allowed"
    s.figure("fig_bench", "Controllers on one bench (lumped, 80° step, nominal plant): hub "
             "angle, tip deflection and voltage of each controller at 1 kHz. Green bands: "
             "where Table 5.1 allows the curve (θ within the 2 % settling band after the "
             "settling-time limit, |α| and |V| within their limits); red dashed: the "
             f"overshoot and settling-time limits. (b) magnifies (a) from {BENCH_ZOOM_FROM:g} s.",
             [Panel(th_s, "hub angle θ (deg)", title="(a) hub angle",
                    marks=[Mark("band", band, y=0.98 * TARGET_DEG, y2=1.02 * TARGET_DEG,
                                x=ts, x2=t_end),
                           Mark("guide", "80° target", y=TARGET_DEG), *lt]),
              Panel(zoom_s, "hub angle θ (deg)", title="(b) settling into the 2 % band",
                    marks=[Mark("band", band, y=0.98 * TARGET_DEG, y2=1.02 * TARGET_DEG,
                                x=ts, x2=t_end),
                           Mark("guide", "80° target", y=TARGET_DEG), *lt],
                    xlim=(BENCH_ZOOM_FROM, t_end)),
              Panel(al_s, "tip deflection α (deg)", title="(c) tip deflection",
                    marks=[Mark("band", band, y=-amax, y2=amax), *la]),
              Panel(v_s, "voltage V (V)", title="(d) applied voltage",
                    marks=[Mark("band", band, y=-vmax, y2=vmax),
                           Mark("limit", "Table 5.1 limit", y=vmax),
                           Mark("limit", "Table 5.1 limit", y=-vmax)])],
             ncols=2)  # fmt: skip


#: the sections in run order (names shown by the progress display)
SECTIONS: tuple[str, ...] = (
    "models and Appendix III",
    "Chapter 3: open-loop models",
    "Chapter 4: emulated rig",
    "Chapter 5: control",
    "beyond: design, shaping, LQG, robustness",
    "beyond: convergence in N",
    "beyond: controllers on one bench",
    "two links: the serial arm",
)


#: the last sections read nothing but the configuration: with ``jobs > 1`` they run in a
#: second (spawned) process while the others run in this one
INDEPENDENT: tuple[str, ...] = SECTIONS[5:]


def _independent_sections() -> tuple[Callable[[Study], None], ...]:
    return (sec_convergence, sec_bench, sec_two_links)


def run_study(config: StudyConfig | None = None, *,
              progress: Callable[[str, int, int], None] | None = None,
              jobs: int = 1) -> Study:  # fmt: skip
    """Run every section; ``progress(name, i, n)`` is called before each.

    The sections hand their results to the next explicitly: Chapter 3 the inferred
    inputs (:class:`OpenLoopInputs`), Chapter 5 the thesis's controllers
    (:class:`Designs`). With ``jobs > 1`` the sections in :data:`INDEPENDENT` run in a
    second process meanwhile (``multiprocessing`` with ``spawn``) and their results
    are merged in run order: ``results``, figures and traces are those of ``jobs = 1``
    (tested byte for byte) when both processes use the same number of BLAS threads (the
    second inherits this one's environment: set ``OPENBLAS_NUM_THREADS`` before numpy is
    imported, as ``flexlink reproduce`` does; other thread counts change the last digits).
    """
    s = Study(config or StudyConfig())
    n = len(SECTIONS)
    names = iter(enumerate(SECTIONS))

    def section(fn: Callable[..., Any], *args: Any) -> Any:
        i, name = next(names)
        if progress is not None:
            progress(name, i, n)
        t0 = time.perf_counter()
        out = fn(s, *args)
        s.timings[name] = time.perf_counter() - t0
        return out

    if jobs < 1:
        raise ParameterError(f"jobs must be at least 1, got {jobs}")
    pool = _second_process() if jobs > 1 else None
    try:
        late = pool.submit(_run_independent, s.config) if pool is not None else None
        section(sec_models)
        inputs = section(sec_ch3)
        section(sec_ch4)
        designs = section(sec_ch5, inputs)
        section(sec_beyond, designs)
        if late is None:
            for fn in _independent_sections():
                section(fn)
        else:
            for name in INDEPENDENT:  # already running; shown while it finishes
                i, name = next(names)
                if progress is not None:
                    progress(name, i, n)
            _merge_part(s, _result_or_here(late, s.config))
    finally:
        if pool is not None:
            pool.shutdown(wait=True)
    if progress is not None:
        progress("done", n, n)
    return s


def _second_process() -> Any:
    """One spawned worker process (``None`` where processes cannot be started)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    try:
        return ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
    except (OSError, ValueError, NotImplementedError):  # pragma: no cover - no processes
        return None


def _result_or_here(late: Any, config: StudyConfig) -> dict[str, Any]:
    """The second process's part; if that process could not run (it died or could not
    start), the same sections run here instead. An error in a section is raised."""
    from concurrent.futures.process import BrokenProcessPool

    try:
        return late.result()
    except BrokenProcessPool:
        return _run_independent(config)


def _run_independent(config: StudyConfig) -> dict[str, Any]:
    """The :data:`INDEPENDENT` sections on a fresh :class:`Study`: what they added."""
    s = Study(config)
    for name, fn in zip(INDEPENDENT, _independent_sections(), strict=True):
        t0 = time.perf_counter()
        fn(s)
        s.timings[name] = time.perf_counter() - t0
    return {"results": s.results, "traces": s.traces, "figures": s.figures,
            "animations": s.animations, "timings": s.timings}  # fmt: skip


def _merge_part(s: Study, part: dict[str, Any]) -> None:
    """Merge what :func:`_run_independent` added, as if the sections had run here after
    the others: new keys after the existing ones, a model already recorded kept."""
    for key, value in part["results"].items():
        if key in ("format", "config"):
            continue
        mine = s.results.get(key)
        if isinstance(mine, dict) and isinstance(value, dict):
            for k, v in value.items():
                if key == "models" and k in mine:
                    continue  # the same model, recorded where it was first used
                mine[k] = v
        else:
            s.results[key] = value
    s.traces.update(part["traces"])
    s.figures.extend(part["figures"])
    s.animations.update(part["animations"])
    s.timings.update(part["timings"])
