"""The controller bench for the ``arm`` (issue 12 item 5): joint PD, LQR, LQG and MPC.

Every controller is designed on the arm of the parameter set at its target pose and
run, sampled at ``dt``, on the *nonlinear* arm for the same joint-angle steps: on the
design plant and on perturbed plants (every link's bending stiffness ``EI_k`` (or
``E_k``) times 0.7 and 1.3; 25 g and 50 g added to the payload). Each row holds the
per-joint step metrics and Table 5.1 applied per joint and per link (as ``flexlink step
arm --json``) and, in the bench's common shape, ``metrics`` (the worst joint of each
metric: the longest settling time, the largest overshoot and error, the largest
``|alpha_k|`` over the links, the largest input peak), ``specs`` (each Table 5.1 spec
on those, ``{"value", "limit", "pass", "margin"}``, plus ``peak_input`` against each
input's limit), ``worst_case`` (the same over the perturbed plants) and
``time_per_sample_s`` (median wall time of one controller sample).

Input limits (``peak_input``): 10 V for a voltage drive (Table 5.1), 1 A for a current
drive (the 2DSFL profile's amplifier limit), 5 N m for a torque drive; the MPC enforces
them, the other controllers are only judged against them.

Examples
--------
>>> b = bench_arm({"N": 2, "zeta": 0.02, "J_stator_2": 0.01}, {"theta_1": 0.2},
...               include=["pd"], t_end=0.05, perturb=False)
>>> [r["name"] for r in b["controllers"]], sorted(b["controllers"][0]["specs"])[:2]
(['joint PD'], ['max_deflection_deg', 'overshoot_pct'])
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import DesignError
from .arm import _controller, _input_scale, arm_closed_loop, step_tables

__all__ = [
    "ARM_BENCH_KINDS",
    "ARM_PERTURBATIONS",
    "bench_arm",
    "bench_arm_csv_rows",
    "bench_arm_text",
    "flatten_tables",
    "pop_runs",
]

#: controller keys in bench order -> display name
ARM_BENCH_KINDS: dict[str, str] = {"pd": "joint PD", "lqr": "LQR", "lqg": "LQG", "mpc": "MPC"}

#: the perturbed plants: (label, what, factor or added mass in kg)
ARM_PERTURBATIONS: tuple[tuple[str, str, float], ...] = (
    ("stiffness x 0.7", "stiffness", 0.7),
    ("stiffness x 1.3", "stiffness", 1.3),
    ("payload +25 g", "payload_mass", 0.025),
    ("payload +50 g", "payload_mass", 0.050),
)

_WORST_KEYS = ("settling_time", "overshoot_pct", "steady_state_error_pct")


def _perturbed_sets(sets: Mapping[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    from ..models.registry import load_model

    base = load_model("arm", dict(sets))
    cfg = base.cfg
    out = []
    for label, what, f in ARM_PERTURBATIONS:
        over = dict(sets)
        if what == "stiffness":
            for k, link in enumerate(cfg.links, start=1):
                if link.form == "section":
                    over[f"EI_{k}"] = link.EI * f
                    over.pop("EI", None)
                else:  # geometry and material: scale Young's modulus
                    vals = cfg.values
                    over[f"E_{k}"] = float(vals.get(f"E_{k}", vals.get("E"))) * f
                    over.pop("E", None)
        else:
            over["payload_mass"] = float(cfg.payload_mass) + f
        out.append((label, over))
    return out


def _summary(c: Any, run: Any, specs: Any) -> dict[str, Any]:
    """One run's per-joint tables and the worst-joint metrics and specs."""
    s = c.model.system
    limits = getattr(c, "u_max", None)
    if limits is None:
        limits = [_input_scale(s.cfg.joints[k]) for k in s.input_joint]
    outputs, links, inputs, _ = step_tables(c, run, specs, input_limits=limits)
    return flatten_tables(outputs, links, inputs, specs, run.message)


def flatten_tables(
    outputs: Mapping[str, Any],
    links: Mapping[str, Any],
    inputs: Mapping[str, Any],
    specs: Any,
    message: str | None = None,
) -> dict[str, Any]:
    """The bench's flat ``metrics`` and ``specs`` (worst joint, worst link, the input
    nearest its limit) from ``step arm``'s per-joint tables (``inputs`` with limits)."""
    from .specs import Specs

    metrics: dict[str, Any] = {}
    for key in _WORST_KEYS:
        vals = [outputs[j][key] for j in outputs]
        vals = [math.inf if v is None or not math.isfinite(v) else abs(v) for v in vals]
        metrics[key] = max(vals) if vals else math.nan
    a = [links[k]["max_deflection_deg"] for k in links]
    metrics["max_deflection_deg"] = a[int(np.argmax(np.abs(a)))] if a else math.nan
    frac = [inputs[nm]["peak"] / inputs[nm]["limit"] for nm in inputs]
    j = int(np.argmax(frac))
    names = list(inputs)
    metrics["peak_input"] = inputs[names[j]]["peak"]
    metrics["peak_input_name"] = names[j]
    metrics["peak_input_fraction"] = float(frac[j])
    # Table 5.1's peak_voltage applies to voltage drives only: the input limits replace it
    table = Specs(**{**specs.to_dict(), "peak_voltage": None}).check(metrics).to_dict()["table"]
    spec_d = {
        n: {"value": r["value"], "limit": r["limit"], "pass": r["passed"], "margin": r["margin"]}
        for n, r in table.items()
    }
    spec_d["peak_input"] = {
        "value": float(frac[j]),
        "limit": 1.0,
        "pass": bool(frac[j] <= 1.0 + 1e-9),
        "margin": float(1.0 - frac[j]),
        "input": names[j],
        "unit": inputs[names[j]]["unit"],
    }
    ok = message is None and all(v["pass"] for v in spec_d.values())
    return {"metrics": metrics, "specs": spec_d, "passed": bool(ok), "joints": dict(outputs),
            "links": dict(links), "inputs": dict(inputs), "message": message}  # fmt: skip


def _worst(cases: list[dict[str, Any]]) -> dict[str, Any]:
    wc: dict[str, Any] = {}
    ok = True
    for name in cases[0]["specs"]:
        worst, where, lim = -math.inf, None, cases[0]["specs"][name]["limit"]
        for c in cases:
            v = c["specs"][name]["value"]
            mag = math.inf if v is None or not math.isfinite(v) else abs(v)
            if mag > worst:
                worst, where = mag, c["label"]
        p = bool(worst <= lim)
        ok &= p
        wc[name] = {"value": worst, "limit": lim, "pass": p, "case": where}
    wc["passed"] = bool(ok and all(c["message"] is None for c in cases))
    return wc


def bench_arm(
    sets: Mapping[str, Any],
    targets: Mapping[str, float],
    *,
    specs: Any = None,
    t_end: float = 3.0,
    dt: float = 1e-3,
    include: Sequence[str] | None = None,
    perturb: bool = True,
    rig_run: Any = None,
    keep_runs: bool = False,
) -> dict[str, Any]:
    """Run the arm bench; return the ``bench-controllers arm --json`` object.

    ``{"controllers": [{"name", "kind", "metrics", "specs", "passed", "worst_case",
    "time_per_sample_s", "joints", "links", "inputs", "cases", "assumptions", ...}],
    "model": "arm", "targets_deg", "initial_deg", "perturbations", "skipped", "rig"}``. A
    controller that cannot be designed is listed in ``skipped`` with the reason.
    ``rig_run(key)``, when given, runs controller ``key`` on an emulated rig and returns
    its row's ``"rig"`` entry (the rig layer provides it: this layer does not import it).
    ``keep_runs`` adds each row's nominal :class:`~flexlink.control.arm.ArmClosedLoop`
    as ``"run"`` (time series, not JSON: :func:`pop_runs` takes them out for a figure).
    """
    from ..models.registry import load_model
    from .specs import Specs

    specs = specs if specs is not None else Specs()
    keys = list(ARM_BENCH_KINDS) if include is None else list(include)
    bad = [k for k in keys if k not in ARM_BENCH_KINDS]
    if bad:
        raise DesignError(f"unknown arm bench controller(s) {bad}; known: {list(ARM_BENCH_KINDS)}")
    if not targets:
        raise DesignError("give the joint targets: --target theta_1=30deg [--target theta_2=...]")
    plants = (
        [(lab, load_model("arm", over)) for lab, over in _perturbed_sets(sets)] if perturb else []
    )
    rows, skipped = [], {}
    for key in keys:
        try:
            c = _controller(sets, targets, key, dt=dt)
        except DesignError as exc:
            skipped[key] = str(exc)
            continue
        run = arm_closed_loop(c, t_end=t_end, dt=dt)
        nominal = {"label": "nominal", **_summary(c, run, specs)}
        mpc_stats = None
        if c.kind == "mpc":  # of the nominal run (the perturbed runs reset them)
            mpc_stats = (c.solve_time_stats(), int(c.clamped_samples), int(c.softened_samples))
        cases = []
        for label, plant in plants:
            pr = arm_closed_loop(c, t_end=t_end, dt=dt, plant=plant)
            cases.append({"label": label, **_summary(c, pr, specs)})
        row = {
            "name": ARM_BENCH_KINDS[key],
            "kind": c.kind,
            "metrics": nominal["metrics"],
            "specs": nominal["specs"],
            "passed": nominal["passed"],
            "worst_case": _worst([nominal, *cases]),
            "time_per_sample_s": run.time_per_sample(),
            "time_per_sample_max_s": float(np.max(run.controller_times)),
            "joints": nominal["joints"],
            "links": nominal["links"],
            "inputs": nominal["inputs"],
            "message": nominal["message"],
            "assumptions": c.assumptions(),
            "cases": [
                {
                    k: v
                    for k, v in cc.items()
                    if k in ("label", "metrics", "specs", "passed", "message")
                }
                for cc in cases
            ],  # fmt: skip
        }
        if mpc_stats is not None:
            row["solve_time_s"], row["clamped_samples"], row["softened_samples"] = mpc_stats
        if rig_run is not None:
            row["rig"] = rig_run(key)
        if keep_runs:
            row["run"] = run
        rows.append(row)
    return {
        "controllers": rows,
        "model": "arm",
        "targets_deg": {k: float(np.rad2deg(v)) for k, v in sorted(targets.items())},
        "initial_deg": _initial_deg(sets, targets),
        "t_end": float(t_end),
        "dt": float(dt),
        "spec_limits": specs.to_dict(),
        "perturbations": [p[0] for p in plants],
        "skipped": skipped,
        "rig": "virtual" if rig_run is not None else None,
    }


def _initial_deg(sets: Mapping[str, Any], targets: Mapping[str, float]) -> dict[str, float]:
    """The tracked joints' starting angles (deg): the set's pose."""
    from ..models.registry import load_model

    joints = load_model("arm", dict(sets)).cfg.joints
    return {k: float(np.rad2deg(joints[int(k.rpartition("_")[2]) - 1].q)) for k in sorted(targets)}


def pop_runs(b: dict[str, Any]) -> dict[str, Any]:
    """Take the ``"run"`` of every row out of a :func:`bench_arm` object made with
    ``keep_runs=True``: ``{controller name: ArmClosedLoop}`` (``b`` is JSON again)."""
    return {r["name"]: r.pop("run") for r in b["controllers"] if "run" in r}


def bench_arm_csv_rows(b: Mapping[str, Any]) -> list[dict[str, Any]]:
    """``bench.csv`` of the arm bench: one row per controller and plant (``case``:
    ``nominal`` or a perturbation), each spec's value, pass and margin."""
    out = []
    for r in b["controllers"]:
        for case in [{"label": "nominal", **r}, *r["cases"]]:
            d: dict[str, Any] = {"name": r["name"], "kind": r["kind"], "case": case["label"],
                                 "passed": case["passed"]}  # fmt: skip
            for n, row in case["specs"].items():
                d[n] = row["value"]
                d[f"{n}_pass"] = row["pass"]
                d[f"{n}_margin"] = row["margin"]
            d["time_per_sample_s"] = r["time_per_sample_s"]
            if case["label"] == "nominal" and "rig" in r:
                d["rig_pass"] = r["rig"].get("passed")
            out.append(d)
    return out


#: the simulator's message when a run stopped (``arm_sim.integrate``)
_STOPPED = re.compile(r"simulation stopped at t = (\S+) s")


def bench_arm_text(b: Mapping[str, Any]) -> str:
    """The bench table, one line per controller."""
    names = ["settling_time", "overshoot_pct", "steady_state_error_pct", "max_deflection_deg",
             "peak_input"]  # fmt: skip
    short = ["Ts s", "OS %", "ess %", "|a| deg", "|u|/lim"]
    hdr = f"{'controller':<10}" + "".join(f"{h:>10}" for h in short)
    has_rig = any("rig" in r for r in b["controllers"])
    lines = [hdr + f"{'pass':>6}{'worst':>7}{'t/sample':>11}" + ("   rig" if has_rig else "")]
    for r in b["controllers"]:
        cells = ""
        for n in names:
            row = r["specs"].get(n)
            if row is None:
                cells += f"{'-':>10}"
                continue
            cells += f"{abs(row['value']):>9.3g}{' ' if row['pass'] else '*'}"
        stopped = _STOPPED.match(r.get("message") or "")
        if stopped:  # the metrics of a run that blew up are not the controller's
            cells = f"{'blew up at t = ' + stopped.group(1) + ' s':>{10 * len(names)}}"
        wc = "pass" if r["worst_case"].get("passed") else "FAIL"
        line = (f"{r['name']:<10}{cells}{('yes' if r['passed'] else 'no'):>6}{wc:>7}"
                f"{1e6 * r['time_per_sample_s']:>9.0f}us")  # fmt: skip
        if "rig" in r:
            line += "  " + ("pass" if r["rig"].get("passed") else "FAIL")
        lines.append(line)
    lines.append(
        "* = spec not met (worst joint/link); worst = every spec met on every perturbed plant"
    )
    lines.append("perturbed plants: " + (", ".join(b["perturbations"]) or "none"))
    for r in b["controllers"]:
        bad = [c["label"] for c in r["cases"] if c.get("message")]
        if bad:
            lines.append(f"{r['name']} blew up on: " + ", ".join(bad))
    for k, why in b["skipped"].items():
        lines.append(f"skipped {k}: {why}")
    return "\n".join(lines)
