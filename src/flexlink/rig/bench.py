"""One bench for every controller: the same step on the design model, on perturbed plants
and on the emulated rig, judged against the specs (Table 5.1).

:func:`bench_controllers` designs each applicable controller on the model (LQR by
:func:`~flexlink.control.auto.auto_design`, pole placement, PD, PD + α, PID, MPC, H∞,
H2, sliding mode), runs the 80° step sample by sample at the controller rate, and
collects per controller: the step metrics (the keys of ``flexlink step --json``), the
spec table with margins, the worst case over the perturbations (link stiffness ×0.7 and
×1.3, payload 0, 25, 50 g), the peak and RMS voltage and the computation time per
sample; optionally the same step on :class:`~flexlink.rig.virtual.VirtualRig` (the
full-state controllers then read a steady-state Kalman estimate from θ and α).
:func:`plot_bench` overlays the controllers' θ, α and V with the spec limits as bands.

Pole placement has no spec-driven rule of its own here: it places the poles of the
automatic LQR loop with the least-damped pair moved to damping 0.7 at the same
natural frequency (so it is the LQR loop with a better-damped flexible mode).

Examples
--------
>>> b = bench_controllers("lumped", include=["pd"], t_end=2.0)
>>> row = b.rows[0]
>>> row.name, row.kind, sorted(row.specs_dict())[:2]
('PD', 'pid', ['max_deflection_deg', 'overshoot_pct'])
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..control._sampled import run_sampled
from ..control.specs import Specs, SpecTable
from ..core.linear import LinearModel, as_dense
from ..errors import DesignError
from ..sim.controller import Controller

__all__ = [
    "BenchRow",
    "BenchResult",
    "bench_controllers",
    "plot_bench",
    "plot_arm_bench",
    "BENCH_KINDS",
    "state_feedback_controller",
    "KalmanWrapped",
    "PERTURBATIONS",
    "rig_ready",
    "monte_carlo_sampled",
]

#: controller keys in bench order -> display name
BENCH_KINDS: dict[str, str] = {
    "lqr": "LQR",
    "place": "pole placement",
    "pd": "PD",
    "pd-alpha": "PD+alpha",
    "pid": "PID",
    "mpc": "MPC",
    "hinf": "H-inf",
    "h2": "H2",
    "smc": "SMC",
}

#: the perturbed plants: (label, parameter overrides relative to nominal)
PERTURBATIONS: tuple[tuple[str, str, float], ...] = (
    ("stiffness x 0.7", "stiffness", 0.7),
    ("stiffness x 1.3", "stiffness", 1.3),
    ("payload 0 g", "payload_mass", 0.0),
    ("payload 25 g", "payload_mass", 0.025),
    ("payload 50 g", "payload_mass", 0.050),
)


def state_feedback_controller(sf: Any, plant: LinearModel, *, rate_hz: float, kind: str) -> Any:
    """A :class:`~flexlink.control.controller.StateFeedback` design (LQR, pole placement) as
    the loop's runnable :class:`~flexlink.sim.closed_loop.LinearController`, discretised
    (ZOH) at ``rate_hz``."""
    return sf.controller(plant).discretize(1.0 / rate_hz).replace(kind=kind)


class KalmanWrapped(Controller):
    """A full-state controller fed by a steady-state Kalman filter on θ and α.

    ``x̂⁻`` predicted with the design model's ZOH matrices and the applied (clipped)
    input; corrected with the measurement each sample (current-estimator form).
    """

    def __init__(
        self,
        inner: Controller,
        plant: LinearModel,
        *,
        measured: Sequence[str],
        vmax: float | None = None,
        process_noise: float = 1.0,
        measurement_noise: float = 1e-6,
    ) -> None:
        import scipy.linalg

        from ..control._sampled import measurement_selector
        from ..sim.linear import discretize

        self.inner = inner
        self.dt = inner.dt
        self.kind = inner.kind
        self.inputs = tuple(measured)
        self.references = inner.references
        self.outputs = inner.outputs
        A, B = as_dense(plant.A), as_dense(plant.B)
        Phi, G = (np.asarray(a) for a in discretize(A, B, float(inner.dt)))
        C = measurement_selector(plant, measured)
        Qn = process_noise * G @ G.T + 1e-12 * np.eye(A.shape[0])
        Rn = measurement_noise * np.eye(C.shape[0])
        P = scipy.linalg.solve_discrete_are(Phi.T, C.T, Qn, Rn)
        self.L = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rn)
        self.Phi, self.G, self.C = Phi, G, C
        self.C_out = as_dense(plant.C)
        from ..sim.closed_loop import LinearController

        self._stack_y = isinstance(inner, LinearController)  # it reads [x; y_out]
        self.vmax = vmax
        self._x = np.zeros(A.shape[0])

    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:
        self._x = np.zeros(self.Phi.shape[0])
        v = np.r_[self._x, self.C_out @ self._x] if self._stack_y else self._x
        self.inner.reset(v, r0)

    def step(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        y = np.asarray(y, float).ravel()
        xh = self._x + self.L @ (y - self.C @ self._x)
        v = np.r_[xh, self.C_out @ xh] if self._stack_y else xh
        u = np.asarray(self.inner.step(t, v, r), float).ravel()
        ua = u if self.vmax is None else np.clip(u, -self.vmax, self.vmax)
        self._x = self.Phi @ xh + self.G @ ua
        return u

    def assumptions(self) -> dict[str, Any]:
        d = dict(self.inner.assumptions())
        d.update(
            feedback="estimated state",
            sensors=list(self.inputs),
            estimator="steady-state Kalman filter on the design model",
        )
        return d


@dataclass
class BenchRow:
    """One controller on the bench."""

    name: str
    kind: str
    controller: Controller
    metrics: dict[str, Any]
    specs: SpecTable
    worst_case: dict[str, Any]
    time_per_sample_s: float
    time_per_sample_max_s: float
    peak_voltage: float
    rms_voltage: float
    cases: list[dict[str, Any]] = field(default_factory=list)
    rig: dict[str, Any] | None = None
    result: Any = None  # nominal SimResult
    design: dict[str, Any] = field(default_factory=dict)

    def specs_dict(self) -> dict[str, dict[str, Any]]:
        """``{spec: {"value", "limit", "pass", "margin"}}``."""
        return {
            r.name: {"value": r.value, "limit": r.limit, "pass": r.passed, "margin": r.margin}
            for r in self.specs.rows
        }

    def to_dict(self) -> dict[str, Any]:
        d = {
            "name": self.name,
            "kind": self.kind,
            "metrics": dict(self.metrics),
            "specs": self.specs_dict(),
            "passed": self.specs.passed,
            "worst_case": self.worst_case,
            "time_per_sample_s": self.time_per_sample_s,
            "time_per_sample_max_s": self.time_per_sample_max_s,
            "peak_voltage": self.peak_voltage,
            "rms_voltage": self.rms_voltage,
            "assumptions": self.controller.assumptions(),
            "cases": self.cases,
            "design": self.design,
        }
        if self.rig is not None:
            d["rig"] = self.rig
        return d


@dataclass
class BenchResult:
    """All rows plus the setting (model, target, specs)."""

    model: str
    target_deg: float
    t_end: float
    specs: Specs
    rows: list[BenchRow]
    skipped: dict[str, str] = field(default_factory=dict)
    perturbations: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "controllers": [r.to_dict() for r in self.rows],
            "model": self.model,
            "target_deg": self.target_deg,
            "t_end": self.t_end,
            "spec_limits": self.specs.to_dict(),
            "perturbations": list(self.perturbations),
            "skipped": dict(self.skipped),
        }

    def to_text(self) -> str:
        """The bench table (one line per controller)."""
        names = list(self.specs.limits())
        short = {
            "settling_time": "Ts s",
            "overshoot_pct": "OS %",
            "steady_state_error_pct": "ess %",
            "max_deflection_deg": "|a| deg",
            "peak_voltage": "|V| V",
        }
        hdr = f"{'controller':<16}" + "".join(f"{short.get(n, n):>10}" for n in names)
        hdr += f"{'pass':>6}{'worst':>7}{'Vrms':>7}{'t/sample':>10}" + (
            "  rig" if any(r.rig for r in self.rows) else ""
        )
        lines = [hdr]
        for r in self.rows:
            cells = ""
            for n in names:
                row = r.specs[n]
                mark = "" if row.passed else "*"
                cells += f"{abs(row.value):>9.3g}{mark or ' '}"
            wc = "pass" if r.worst_case.get("passed") else "FAIL"
            line = (
                f"{r.name:<16}{cells}{('yes' if r.specs.passed else 'no'):>6}{wc:>7}"
                f"{r.rms_voltage:>7.2f}{1e6 * r.time_per_sample_s:>8.0f}us"
            )
            if r.rig is not None:
                line += "  " + ("pass" if r.rig.get("passed") else "FAIL")
            lines.append(line)
        lines.append("* = spec not met; worst = every spec met on every perturbed plant")
        for k, why in self.skipped.items():
            lines.append(f"skipped {k}: {why}")
        return "\n".join(lines)

    def to_csv_rows(self) -> list[dict[str, Any]]:
        out = []
        for r in self.rows:
            d: dict[str, Any] = {"name": r.name, "kind": r.kind}
            for n, row in r.specs_dict().items():
                d[n] = row["value"]
                d[f"{n}_pass"] = row["pass"]
                d[f"{n}_margin"] = row["margin"]
                w = r.worst_case.get(n, {})
                d[f"{n}_worst"] = w.get("value")
            d["worst_case_pass"] = r.worst_case.get("passed")
            d["peak_voltage"] = r.peak_voltage
            d["rms_voltage"] = r.rms_voltage
            d["time_per_sample_s"] = r.time_per_sample_s
            if r.rig is not None:
                d["rig_pass"] = r.rig.get("passed")
            out.append(d)
        return out


# -- designs --------------------------------------------------------------------------------
def _design(
    key: str,
    lin: LinearModel,
    specs: Specs,
    *,
    target_deg: float,
    rate_hz: float,
    seed: int,
    uncertain: Sequence[LinearModel] | None = None,
    mpc_horizon: int = 50,
) -> tuple[Controller, dict[str, Any]]:
    vmax = specs.peak_voltage or 10.0
    amax = specs.max_deflection_deg or 10.0
    if key in ("lqr", "place"):
        from ..control.auto import auto_design, dominant_mode
        from ..sim.options import StepOptions

        res = auto_design(lin, specs, options=StepOptions.from_deg(target_deg), seed=seed)
        if key == "lqr":
            return state_feedback_controller(res.controller, lin, rate_hz=rate_hz, kind="lqr"), {
                "feasible": res.feasible,
                "Q_diag": np.diag(res.Q).tolist(),
            }
        from ..control.controller import StateFeedback
        from ..control.place import place

        ev = np.array(res.poles, complex)
        mode = dominant_mode(ev)
        if mode is not None:
            w, z = mode
            k = int(np.argmin(np.where(ev.imag > 1e-9, -ev.real / np.abs(ev), np.inf)))
            zn = max(z, 0.7)
            p = complex(-zn * w, w * math.sqrt(1 - zn**2))
            j = int(np.argmin(np.abs(ev - np.conj(ev[k]))))
            ev[k], ev[j] = p, np.conj(p)
        pr = place(lin, poles=ev)
        sf = StateFeedback(pr.K, lin.states, res.controller.ref_state, kind="place")
        return state_feedback_controller(sf, lin, rate_hz=rate_hz, kind="place"), {
            "poles": [[float(e.real), float(e.imag)] for e in ev]
        }
    if key in ("pd", "pd-alpha", "pid"):
        from ..control.pid import tune_pid

        r = tune_pid(lin, specs, form=key, target_deg=target_deg, rate_hz=rate_hz, seed=seed)
        return r.controller, {"pid": r.controller.gains(), "feasible": r.feasible}
    if key == "mpc":
        from ..control.mpc import mpc

        c = mpc(
            lin,
            horizon=mpc_horizon,
            vmax=vmax,
            alpha_max_deg=amax,
            rate_hz=rate_hz,
            target_deg=target_deg,
        )
        return c, {"horizon": c.horizon}
    if key in ("hinf", "h2"):
        from ..control.hinf import h2, hinf

        f = hinf if key == "hinf" else h2
        d = f(
            lin,
            rate_hz=rate_hz,
            settling_time=specs.settling_time or 1.0,
            vmax=vmax,
            alpha_max_deg=amax,
        )
        return d.controller, d.to_dict()
    if key == "smc":
        from ..control.smc import sliding_mode

        # the reaching gain is chosen against the bench's own perturbed plants
        c = sliding_mode(
            lin,
            rate_hz=rate_hz,
            target_deg=target_deg,
            vmax=vmax,
            uncertain="default" if uncertain is None else list(uncertain),
        )
        return c, {"eta": c.eta, "phi": c.phi, "q": c.q, "gain_design": c.design}
    raise DesignError(f"unknown bench controller {key!r}; known: {list(BENCH_KINDS)}")


# -- running ------------------------------------------------------------------------------
def _metrics(res: Any, lin: LinearModel, target: float) -> dict[str, Any]:
    from ..control.simulate import metrics_of

    return metrics_of(res, lin, target).to_dict()


def _perturbed_models(
    model: str, overrides: Mapping[str, Any]
) -> list[tuple[str, LinearModel | None, str | None]]:
    from ..control.robust import STIFFNESS_PARAMETERS
    from ..models.registry import get_spec, load_model

    spec = get_spec(model)
    vals = spec.parameters.resolve(dict(overrides))
    stiff = next((p for p in STIFFNESS_PARAMETERS if p in spec.parameters), None)
    out = []
    for label, what, f in PERTURBATIONS:
        if what == "stiffness":
            if stiff is None:
                out.append((label, None, "no stiffness parameter"))
                continue
            ov = {stiff: float(vals[stiff]) * f}
        else:
            if "payload_mass" not in spec.parameters:
                out.append((label, None, "no payload_mass parameter"))
                continue
            ov = {"payload_mass": f}
        out.append((label, load_model(model, {**dict(overrides), **ov}).linearize().dense(), None))
    return out


def _worst(cases: list[dict[str, Any]], specs: Specs) -> dict[str, Any]:
    wc: dict[str, Any] = {}
    ok_all = True
    for name, limit in specs.limits().items():
        worst, where = -math.inf, None
        for c in cases:
            v = c["metrics"].get(name) if c.get("metrics") else None
            mag = math.inf if v is None or not math.isfinite(v) else abs(v)
            if mag > worst:
                worst, where = mag, c["label"]
        passed = bool(worst <= limit)
        ok_all &= passed
        wc[name] = {"value": worst, "limit": limit, "pass": passed, "case": where}
    wc["passed"] = bool(ok_all and all(c.get("stable", True) for c in cases))
    return wc


def _rig_run(
    c: Controller, lin: LinearModel, target: float, t_end: float, vmax: float, seed: int
) -> dict[str, Any]:
    from ..control.simulate import deflection_output, hub_output
    from .experiment import step_metrics_of
    from .virtual import VirtualRig

    th, al = hub_output(lin), deflection_output(lin)
    meas = (th, al)
    run_c = c
    if c.assumptions().get("feedback") == "full state":
        run_c = KalmanWrapped(c, lin, measured=meas, vmax=vmax)
    rig = VirtualRig(seed=seed, rate_hz=1.0 / c.dt)
    run_c.reset(np.zeros(len(run_c.inputs)), np.array([target]))

    def law(t: float, theta: float, alpha: float, reading: Any) -> float:
        y = np.array([theta, alpha])[: len(run_c.inputs)]
        return float(run_c.step(t, y, np.array([target]))[0])

    res = rig.run(law, t_end, reference=lambda t: target)
    cols = res.columns
    m = step_metrics_of(cols["t"], cols["theta"], cols["alpha"], cols["applied_voltage"], target)
    out = {
        "metrics": m,
        "trip": None if res.trip is None else res.trip.to_dict(),
        "n_clamped": int(res.n_clamped),
        "estimator": run_c.assumptions().get("estimator"),
    }
    return out


def bench_controllers(
    model: str = "lumped",
    overrides: Mapping[str, Any] | None = None,
    *,
    specs: Specs | None = None,
    target_deg: float = 80.0,
    t_end: float = 3.0,
    dt: float = 1e-3,
    rate_hz: float = 1000.0,
    include: Sequence[str] | None = None,
    perturb: bool = True,
    rig: str | None = None,
    seed: int = 0,
    mpc_horizon: int = 50,
) -> BenchResult:
    """Design and run every controller of :data:`BENCH_KINDS` (or ``include``) on ``model``.

    Parameters
    ----------
    model : str
        Bundled model name or file; ``overrides`` are its ``--set`` values.
    specs : Specs, default Table 5.1
    target_deg, t_end, dt : float
        The step, its horizon and the simulation grid.
    rate_hz : float, default 1000
        Rate of every controller.
    include : sequence of str, optional
        Keys of :data:`BENCH_KINDS` to run (default all).
    perturb : bool, default True
        Also run the perturbed plants (:data:`PERTURBATIONS`).
    rig : {"virtual"} or None
        Also run each controller on the emulated rig.
    seed : int
        Seed of the automatic designs and of the rig's noise.
    mpc_horizon : int, default 50
        Horizon of the MPC (samples).

    Returns
    -------
    BenchResult
        A controller that cannot be designed on this model is listed in ``skipped``
        with the reason (never silently dropped).
    """
    from ..models.registry import load_model

    specs = specs or Specs()
    keys = list(BENCH_KINDS) if include is None else list(include)
    bad = [k for k in keys if k not in BENCH_KINDS]
    if bad:
        raise DesignError(f"unknown bench controller(s) {bad}; known: {list(BENCH_KINDS)}")
    if rig not in (None, "virtual"):
        raise DesignError(f"--rig must be 'virtual', got {rig!r}")
    overrides = dict(overrides or {})
    lin = load_model(model, overrides).linearize().dense()
    if lin.n_inputs != 1:
        raise DesignError(
            f"bench-controllers needs a single-input model; {model!r} has {lin.n_inputs}"
        )
    target = math.radians(target_deg)
    vmax = specs.peak_voltage or 10.0
    pert = _perturbed_models(model, overrides) if perturb else []
    rows: list[BenchRow] = []
    skipped: dict[str, str] = {}
    for key in keys:
        try:
            c, info = _design(
                key,
                lin,
                specs,
                target_deg=target_deg,
                rate_hz=rate_hz,
                seed=seed,
                uncertain=[p for _, p, _ in pert if p is not None] if pert else None,
                mpc_horizon=mpc_horizon,
            )
        except DesignError as exc:
            skipped[key] = str(exc)
            continue
        t0 = time.perf_counter()
        res = run_sampled(lin, c, target, t_end=t_end, dt=dt, vmax=vmax)
        info["run_wall_time_s"] = time.perf_counter() - t0
        md = _metrics(res, lin, target)
        tps = res.meta["time_per_sample_s"]
        u = res.u[:, 0]
        cases = []
        for label, plin, why in pert:
            if plin is None:
                cases.append({"label": label, "skipped": why})
                continue
            try:
                pr = run_sampled(plin, c, target, t_end=t_end, dt=dt, vmax=vmax)
                pm = _metrics(pr, plin, target)
                stable = bool(np.all(np.isfinite(pr.x)) and np.max(np.abs(pr.x)) < 1e6)
            except DesignError as exc:
                pm, stable = {}, False
                cases.append({"label": label, "metrics": pm, "stable": stable, "error": str(exc)})
                continue
            cases.append({"label": label, "metrics": pm, "stable": stable})
        rig_d = None
        if rig == "virtual":
            rig_d = _rig_run(c, lin, target, t_end, vmax, seed)
            rig_d["passed"] = specs.check(rig_d["metrics"]).passed
            rig_d["specs"] = specs.check(rig_d["metrics"]).to_dict()
        wc_cases = [{"label": "nominal", "metrics": md, "stable": True}] + [
            cc for cc in cases if "metrics" in cc
        ]
        rows.append(
            BenchRow(
                name=BENCH_KINDS[key],
                kind=c.kind,
                controller=c,
                metrics=md,
                specs=specs.check(md),
                worst_case=_worst(wc_cases, specs),
                time_per_sample_s=float(tps["median"]),
                time_per_sample_max_s=float(tps["max"]),
                peak_voltage=float(np.max(np.abs(u))),
                rms_voltage=float(np.sqrt(np.mean(u**2))),
                cases=cases,
                rig=rig_d,
                result=res,
                design=info,
            )
        )
    return BenchResult(
        model=model,
        target_deg=target_deg,
        t_end=t_end,
        specs=specs,
        rows=rows,
        skipped=skipped,
        perturbations=[p[0] for p in pert],
    )


# -- figure ---------------------------------------------------------------------------------
def plot_bench(bench: BenchResult, path: str | None = None, *, fig: Any = None) -> Any:
    """Overlay every controller's nominal θ, α and V; spec limits drawn as bands.

    θ: the settling band (±2 % of the target after the settling-time limit) and the
    overshoot limit; α: ``±max_deflection_deg``; V: ``±peak_voltage``. Returns the
    matplotlib figure (also written to ``path`` as PNG when given).
    """
    import matplotlib

    if path is not None:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = bench.specs
    if fig is None:
        fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    else:
        ax = fig.subplots(3, 1, sharex=True)
    tg = bench.target_deg
    te = bench.t_end
    band = dict(color="tab:green", alpha=0.12, lw=0)
    if s.settling_time:
        ax[0].fill_between(
            [s.settling_time, te], tg * 0.98, tg * 1.02, label="settling band", **band
        )
    if s.overshoot_pct:
        ax[0].axhline(
            tg * (1 + s.overshoot_pct / 100),
            color="tab:red",
            ls=":",
            lw=0.8,
            label="overshoot limit",
        )
    if s.max_deflection_deg:
        a = s.max_deflection_deg
        ax[1].fill_between([0, te], -a, a, label="|α| limit", **band)
    if s.peak_voltage:
        v = s.peak_voltage
        ax[2].fill_between([0, te], -v, v, label="|V| limit", **band)
    for r in bench.rows:
        res = r.result
        th = res.output(_role_output(res, "hub_angle_output", "theta"))
        ax[0].plot(res.t, np.degrees(th), lw=1.0, label=r.name)
        a_name = _role_output(res, "tip_deflection_output", "alpha")
        if a_name:
            ax[1].plot(res.t, np.degrees(res.output(a_name)), lw=0.9)
        ax[2].plot(res.t, res.u[:, 0], lw=0.9)
    ax[0].set_ylabel("hub angle θ (deg)")
    ax[1].set_ylabel("tip deflection α (deg)")
    ax[2].set_ylabel("voltage V (V)")
    ax[2].set_xlabel("time (s)")
    ax[0].legend(fontsize=7, ncol=3, loc="lower right")
    for x in ax:
        x.grid(True, lw=0.4)
    ax[0].set_title(f"{bench.model}: {tg:g}° step, every controller at its rate")
    fig.tight_layout()
    if path is not None:
        from .._io import atomic_write

        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110), suffix=".png")
    return fig


def plot_arm_bench(
    bench: Mapping[str, Any], runs: Mapping[str, Any], path: str | None = None
) -> Any:
    """The arm bench's figure: every controller's nominal joint angles ``theta_k``, link
    errors (``theta_k`` minus its target, in % of the step, where the ±2 % settling band
    after the settling-time limit is visible), link deflections ``alpha_k`` and inputs
    (as a fraction of each input's limit), with the spec bands (settling band,
    ``±max_deflection_deg``, ``±1`` of the input limit) and the overshoot limits.

    ``bench`` is a :func:`~flexlink.control.arm_bench.bench_arm` object, ``runs`` its
    :func:`~flexlink.control.arm_bench.pop_runs`. Returns the matplotlib figure (also
    written to ``path`` as PNG when given). Colour: the controller; line style: the joint.
    """
    import matplotlib

    if path is not None:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lim = bench["spec_limits"]
    te = bench["t_end"]
    fig, ax = plt.subplots(4, 1, figsize=(8, 10.5), sharex=True)
    band = dict(color="tab:green", alpha=0.12, lw=0)
    styles = ("-", "--", ":", "-.")
    targets = dict(sorted(bench["targets_deg"].items()))
    steps = {k: v - bench["initial_deg"][k] for k, v in targets.items()}
    for j, (name, tg) in enumerate(targets.items()):  # (a): the angles, with the overshoot
        if lim.get("overshoot_pct"):
            ax[0].axhline(tg + steps[name] * lim["overshoot_pct"] / 100, color="tab:red",
                          ls=":", lw=0.8, label="overshoot limit" if j == 0 else None)  # fmt: skip
    # (b): the error as a percentage of each step, where the 2 % band is visible
    if lim.get("settling_time"):
        ax[1].fill_between([lim["settling_time"], te], -2.0, 2.0, label="settling band", **band)
    if lim.get("overshoot_pct"):
        ax[1].axhline(lim["overshoot_pct"], color="tab:red", ls=":", lw=0.8,
                      label="overshoot limit")  # fmt: skip
    ax[1].set_ylim(-10.0, 10.0)
    if lim.get("max_deflection_deg"):
        a = lim["max_deflection_deg"]
        ax[2].fill_between([0, te], -a, a, label="|α| limit", **band)
    ax[3].fill_between([0, te], -1.0, 1.0, label="input limit", **band)
    for i, r in enumerate(bench["controllers"]):
        run = runs.get(r["name"])
        if run is None:
            continue
        color = f"C{i}"
        for nm, y in sorted(run.outputs.items()):
            kind, _, k = nm.partition("_")
            if kind not in ("theta", "alpha") or not k.isdigit():
                continue
            ls = styles[(int(k) - 1) % len(styles)]
            if kind == "alpha":
                ax[2].plot(run.t, np.degrees(y), color=color, ls=ls, lw=1.0)
                continue
            ax[0].plot(run.t, np.degrees(y), color=color, ls=ls, lw=1.0,
                       label=f"{r['name']} {nm}")  # fmt: skip
            if nm in steps and steps[nm] != 0:
                e = 100.0 * (np.degrees(y) - targets[nm]) / steps[nm]
                ax[1].plot(run.t, e, color=color, ls=ls, lw=1.0)
        for jj, (nm, row) in enumerate(r["inputs"].items()):
            ax[3].plot(run.t, run.u[:, jj] / row["limit"], color=color,
                       ls=styles[jj % len(styles)], lw=0.9,
                       label=f"{r['name']} {nm} / {row['limit']:g} {row['unit']}")  # fmt: skip
    ax[0].set_ylabel("joint angle θ_k (deg)")
    ax[1].set_ylabel("(θ_k − target) / step (%)")
    ax[2].set_ylabel("link deflection α_k (deg)")
    ax[3].set_ylabel("input / its limit")
    ax[3].set_xlabel("time (s)")
    for x in ax:
        x.grid(True, lw=0.4)
        x.legend(fontsize=6.5, ncol=3, loc="best")
    what = ", ".join(f"{k} {bench['initial_deg'][k]:g}° → {v:g}°" for k, v in targets.items())
    ax[0].set_title(f"arm: {what}, nonlinear arm, every controller at {1 / bench['dt']:g} Hz")
    fig.tight_layout()
    if path is not None:
        from .._io import atomic_write

        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110), suffix=".png")
    return fig


def _role_output(res: Any, role: str, default: str) -> str | None:
    name = (res.roles or {}).get(role, default)
    return name if name in res.outputs else None


# -- the sampled controllers elsewhere: the rig, Monte Carlo ---------------------------------
def rig_ready(c: Controller, plant: LinearModel, *, v_max: float = 10.0) -> Controller:
    """``c`` as the rig runs it: reading the rig's ``theta`` and ``alpha`` only.

    Output-feedback controllers (PID family, H∞/H2) already do; full-state ones (MPC,
    sliding mode, LQR) get a steady-state Kalman filter on the design model
    (:class:`KalmanWrapped`, which knows the clamp ``±v_max``).
    """
    from ..control.simulate import deflection_output, hub_output

    if c.assumptions().get("feedback") == "full state":
        return KalmanWrapped(
            c, plant, measured=(hub_output(plant), deflection_output(plant)), vmax=v_max
        )
    return c


def monte_carlo_sampled(
    model: str,
    controller: Controller,
    *,
    n: int = 100,
    perturb: float = 0.3,
    seed: int = 0,
    params: Sequence[str] | None = None,
    base_overrides: Mapping[str, Any] | None = None,
    specs: Specs | None = None,
    options: Any = None,
) -> Any:
    """Monte Carlo of a sampled controller (PID, MPC, H∞, SMC): the parameter draws of
    :func:`flexlink.control.montecarlo.sample_parameters`, each sample's step run by
    :func:`flexlink.sim.closed_loop.simulate_loop` one after the other (``backend
    "sampled"``; no batching: the controllers are not linear maps)."""
    from ..control.montecarlo import MonteCarloResult, sample_parameters, summarize
    from ..control.simulate import metrics_of
    from ..metrics import SUMMARY_KEYS
    from ..models.registry import load_model
    from ..sim.options import StepOptions

    specs = specs or Specs()
    o = options if options is not None else StepOptions()
    names, values = sample_parameters(
        model, n, perturb=perturb, seed=seed, params=params, base_overrides=base_overrides
    )
    rows, passed = [], []
    for row in values:
        over = {**dict(base_overrides or {}), **dict(zip(names, map(float, row), strict=True))}
        plin = load_model(model, over).linearize().dense()
        try:
            res = run_sampled(plin, controller, o.target, t_end=o.t_end, dt=o.dt, vmax=o.vmax,
                              delay=o.delay)  # fmt: skip
            md = metrics_of(res, plin, o.target).to_dict()
        except (DesignError, ValueError):  # a diverging sample: every metric NaN
            md = {k: math.nan for k in SUMMARY_KEYS}
        rows.append([float(md[k]) for k in SUMMARY_KEYS])
        passed.append(specs.check({k: md[k] for k in SUMMARY_KEYS}).passed)
    M = np.asarray(rows)
    metrics = {k: M[:, j] for j, k in enumerate(SUMMARY_KEYS)}
    ok = np.asarray(passed, bool)
    return MonteCarloResult(
        n=n,
        distribution={k: summarize(v) for k, v in metrics.items()},
        fraction_meeting_specs=float(ok.mean()),
        parameters=names,
        perturb=perturb,
        seed=seed,
        samples=values,
        metrics=metrics,
        passed=ok,
        backend="sampled",
    )
