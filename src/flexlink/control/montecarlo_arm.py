"""Monte Carlo of the ``arm``'s joint-angle step on the *nonlinear* arm, and the per-joint
metrics with Table 5.1 applied per joint and per link.

One controller (:class:`~flexlink.control.arm.ArmLQR`, :class:`~flexlink.control.arm.ArmLQG`,
the MPC or :class:`~flexlink.control.arm.ArmJointPD`) is designed on the nominal arm; each sample
draws the arm's physical parameters uniformly within ``±perturb`` of their nominal
(resolved) values, link by link and joint by joint, and runs the closed loop on the
perturbed nonlinear arm (:func:`flexlink.models.arm_sim.integrate`, the controller sampled
every ``dt``) from the set's pose. There is no vectorised path: every sample is one
nonlinear run (docs/rig.md gives the measured cost), so the arm's Monte Carlo is for tens to
hundreds of samples.

:func:`arm_joint_metrics` is the per-joint table both this and ``run-experiment`` on the
emulated arm print: ``outputs[theta_k]`` joint k's step metrics (link k's ``alpha_k`` as
the deflection, joint k's input as the peak "voltage", checked against Table 5.1 only for
a voltage drive), ``links[alpha_k]`` the largest ``|alpha_k|`` against
``max_deflection_deg``, ``inputs[u_k]`` the peak input against its limit.

Examples
--------
>>> import numpy as np
>>> r = arm_monte_carlo({"params": "2dsfl", "N": 2}, {"theta_1": np.deg2rad(10)}, n=2,
...                     t_end=0.2, dt=2e-3, params=["EI", "J_rotor"])
>>> r["n"], r["parameters"]
(2, ['EI_1', 'EI_2', 'J_rotor_1', 'J_rotor_2'])
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import DesignError
from ..metrics import step_metrics
from .montecarlo import summarize
from .specs import Specs

__all__ = ["arm_joint_metrics", "arm_monte_carlo", "arm_nominal_parameters", "ARM_MC_PARAMETERS"]

_UNITS = {"torque": "N m", "current": "A", "voltage": "V"}

#: the arm's physical parameters a Monte Carlo perturbs (per link/joint ``_k``)
ARM_MC_PARAMETERS = ("EI", "rhoA", "J_rotor", "m_hub", "b", "kt", "zeta", "payload_mass",
                     "payload_inertia")  # fmt: skip


def arm_joint_metrics(
    t: np.ndarray,
    theta: Mapping[int, np.ndarray],
    alpha: Mapping[int, np.ndarray],
    u: Mapping[int, np.ndarray],
    targets: Mapping[str, float],
    drives: Mapping[int, str],
    specs: Specs | None = None,
    u_limits: Mapping[int, float] | None = None,
) -> dict[str, Any]:
    """Per-joint step metrics and Table 5.1 per joint and per link (module docstring).

    ``theta``, ``alpha``, ``u`` are keyed by joint number k (1-based); ``targets`` by
    ``theta_k``; ``drives[k]`` is joint k's drive (``u`` of joints without a drive may be
    missing); ``u_limits[k]`` an input limit in the joint's unit (default: Table 5.1's
    ``peak_voltage`` for a voltage drive, none otherwise).
    """
    specs = specs if specs is not None else Specs()
    t = np.asarray(t, float)
    outputs: dict[str, Any] = {}
    passed = True
    for name in sorted(targets):
        k = int(name.rpartition("_")[2])
        uk = u.get(k, np.zeros_like(t))
        with np.errstate(invalid="ignore", divide="ignore"):
            md = step_metrics(t, np.asarray(theta[k], float), target=float(targets[name]),
                              alpha=np.asarray(alpha[k], float), u=np.asarray(uk, float)).to_dict()  # fmt: skip
        drive = drives.get(k, "torque")
        sp = specs if drive == "voltage" else specs.with_overrides(peak_voltage=None)
        table = sp.check(md).to_dict()
        passed = passed and table["passed"]
        outputs[name] = {**md, "input_unit": _UNITS[drive],
                         "target_deg": float(np.rad2deg(targets[name])), "specs": table}  # fmt: skip
    links: dict[str, Any] = {}
    lim_a = specs.max_deflection_deg
    for k in sorted(alpha):
        a = np.asarray(alpha[k], float)
        peak = float(np.rad2deg(a[np.argmax(np.abs(a))])) if a.size else float("nan")
        ok = None if lim_a is None else bool(abs(peak) <= lim_a)
        passed = passed and ok is not False
        links[f"alpha_{k}"] = {"max_deflection_deg": peak, "limit_deg": lim_a, "passed": ok}
    inputs: dict[str, Any] = {}
    for k in sorted(u):
        drive = drives.get(k, "torque")
        lim = (u_limits or {}).get(k, specs.peak_voltage if drive == "voltage" else None)
        uk = np.asarray(u[k], float)
        peak = float(np.max(np.abs(uk))) if uk.size else float("nan")
        ok = None if lim is None or not np.isfinite(lim) else bool(peak <= lim * (1 + 1e-12))
        passed = passed and ok is not False
        inputs[f"u_{k}"] = {"peak": peak, "unit": _UNITS[drive], "limit": lim, "passed": ok}
    return {"outputs": outputs, "links": links, "inputs": inputs, "passed": bool(passed)}


def arm_nominal_parameters(
    sets: Mapping[str, Any], params: Sequence[str] | None = None
) -> dict[str, float]:
    """The resolved nominal values to perturb: ``{"EI_1": ..., "J_rotor_2": ...}``.

    ``params`` names bases (``EI``: every link) or single ones (``EI_2``); default
    :data:`ARM_MC_PARAMETERS` where they are non-zero. ``m_hub_1`` does not exist (joint
    1's servo sits on the ground).

    Raises
    ------
    DesignError
        Naming a parameter the arm does not have, or a joint that does not exist.
    """
    from ..models.arm_params import resolve_arm

    cfg = resolve_arm(dict(sets))
    n = cfg.n_links
    vals: dict[str, float] = {}
    for k in range(1, n + 1):
        lk, jk = cfg.links[k - 1], cfg.joints[k - 1]
        vals[f"EI_{k}"] = lk.EI
        vals[f"rhoA_{k}"] = lk.rhoA
        vals[f"zeta_{k}"] = lk.zeta
        vals[f"J_rotor_{k}"] = jk.J_rotor
        if k > 1:
            vals[f"m_hub_{k}"] = jk.m_hub
        vals[f"b_{k}"] = jk.b
        if jk.joint == "driven" and jk.drive != "torque":
            vals[f"kt_{k}"] = jk.kt
    vals["payload_mass"] = cfg.payload_mass
    vals["payload_inertia"] = cfg.payload_inertia
    if params is None:
        return {k: v for k, v in vals.items() if v != 0}
    out: dict[str, float] = {}
    for p in params:
        head, _, k = p.rpartition("_")
        if p in vals:
            out[p] = vals[p]
        elif p in ARM_MC_PARAMETERS and any(nm.rpartition("_")[0] == p for nm in vals):
            out.update({nm: v for nm, v in vals.items() if nm.rpartition("_")[0] == p})
        elif head in ARM_MC_PARAMETERS and k.isdigit():
            raise DesignError(f"--params {p}: joint/link {k} has no {head} (n_links = {n})")
        else:
            raise DesignError(
                f"--params {p}: not a perturbable arm parameter; choose from "
                f"{', '.join(ARM_MC_PARAMETERS)} (or NAME_k)"
            )
    return out


def arm_monte_carlo(
    sets: Mapping[str, Any],
    targets: Mapping[str, float],
    kind: str = "lqr",
    *,
    n: int = 20,
    perturb: float = 0.3,
    seed: int = 0,
    params: Sequence[str] | None = None,
    t_end: float = 3.0,
    dt: float = 1e-3,
    specs: Specs | None = None,
    R: float | None = None,  # noqa: N803
    Kp: float | None = None,  # noqa: N803
    Kd: float | None = None,  # noqa: N803
    **design: Any,
) -> dict[str, Any]:
    """``flexlink montecarlo arm --json``'s object (module docstring).

    ``kind`` is ``lqr``, ``lqg``, ``mpc`` or ``pd`` (:func:`flexlink.control.arm.arm_design`'s),
    ``design`` their further options (e.g. the LQG's noise levels).

    Keys: ``n``, per tracked joint ``outputs[theta_k][metric]`` the distribution
    (:func:`~flexlink.control.montecarlo.summarize`) and ``fraction_meeting_specs``;
    ``links[alpha_k]`` the distribution of the peak deflection (deg) and its pass
    fraction; ``inputs[u_k]`` the peak input's; ``fraction_meeting_specs`` (every joint,
    link and input of a sample passing), ``n_blown_up`` (runs that stopped: failed),
    ``parameters``, ``perturb``, ``seed``, ``simulation`` = ``"nonlinear"``.
    """
    from ..models.arm_sim import integrate
    from ..models.registry import load_model
    from .arm import _controller

    if not targets:
        raise DesignError("give the joint targets: --target theta_1=30deg [--target theta_2=...]")
    if not (n >= 1 and perturb >= 0):
        raise DesignError(f"n must be >= 1 and perturb >= 0, got n={n}, perturb={perturb}")
    specs = specs if specs is not None else Specs()
    c = _controller(sets, targets, kind, dt=dt, R=R, Kp=Kp, Kd=Kd, **design)
    nominal = arm_nominal_parameters(sets, params)
    names = list(nominal)
    rng = np.random.default_rng(seed)
    draws = np.array([nominal[k] for k in names]) * (
        1 + perturb * rng.uniform(-1, 1, (n, len(names)))
    )
    tgrid = np.arange(int(round(t_end / dt)) + 1) * dt
    per: list[dict[str, Any]] = []
    blown = 0
    for row in draws:
        over = {**dict(sets), **{nm: float(v) for nm, v in zip(names, row, strict=True)}}
        s = load_model("arm", over).system
        res = integrate(s, tgrid, np.zeros((tgrid.size, len(s.inputs))), s.initial_state(),
                        controller=c)  # fmt: skip
        Y = np.array([s.outputs(x) for x in res.x])
        on = s.output_names()
        th = {k: Y[:, on.index(f"theta_{k}")] for k in range(1, s.n + 1)}
        al = {k: Y[:, on.index(f"alpha_{k}")] for k in range(1, s.n + 1)}
        u = {k + 1: res.u[:, j] for j, k in enumerate(s.input_joint)}
        drives = {k + 1: j.drive for k, j in enumerate(s.cfg.joints)}
        m = arm_joint_metrics(res.t, th, al, u, targets, drives, specs)
        if res.message is not None:
            blown += 1
            m["passed"] = False
        per.append(m)
    out: dict[str, Any] = {"n": n, "simulation": "nonlinear", "kind": c.kind,
                           "targets_deg": {k: float(np.rad2deg(v)) for k, v in sorted(targets.items())},
                           "outputs": {}, "links": {}, "inputs": {}}  # fmt: skip
    for name in per[0]["outputs"]:
        keys = [k for k, v in per[0]["outputs"][name].items() if isinstance(v, int | float) and
                not isinstance(v, bool) and k != "target_deg"]  # fmt: skip
        d = {k: summarize([p["outputs"][name][k] for p in per]) for k in keys}
        d["fraction_meeting_specs"] = float(
            np.mean([p["outputs"][name]["specs"]["passed"] for p in per])
        )
        out["outputs"][name] = d
    for name in per[0]["links"]:
        out["links"][name] = {
            "max_deflection_deg": summarize([abs(p["links"][name]["max_deflection_deg"]) for p in per]),
            "limit_deg": per[0]["links"][name]["limit_deg"],
            "fraction_passed": float(np.mean([p["links"][name]["passed"] is not False for p in per])),
        }  # fmt: skip
    for name in per[0]["inputs"]:
        out["inputs"][name] = {
            "peak": summarize([p["inputs"][name]["peak"] for p in per]),
            "unit": per[0]["inputs"][name]["unit"],
            "limit": per[0]["inputs"][name]["limit"],
        }
    out["fraction_meeting_specs"] = float(np.mean([p["passed"] for p in per]))
    out["n_blown_up"] = blown
    out["parameters"] = names
    out["nominal"] = nominal
    out["perturb"] = perturb
    out["seed"] = seed
    out["t_end"] = float(tgrid[-1])
    out["dt"] = dt
    return out
