"""Automatic LQR design against :class:`~flexlink.control.specs.Specs` (no "many trials").

The search is over the logarithms of the diagonal LQR weights on the hub angle, the
tip deflection and their rates (each state's weight normalised Bryson-style: the hub
angle by the target, the deflection by its limit, the rates by target / settling
limit through the kinematic row of ``A``; ``R = 1 / V_max²``), plus one weight for
all remaining states, and optionally an integral weight and input shaping on/off.
Only ``Q/R`` matters to the LQR gain, so ``R`` is fixed and the search runs over
``Q``.

Each candidate is simulated (the tracking loop of Figs. 5.10/5.12, step at t = 0 on
the 1 ms grid) and scored: a candidate is *feasible* when it meets every spec
tightened by ``margin`` (default 5 %); among feasible ones the settling time is
minimised, otherwise the summed relative violation. The search is a scrambled
Sobol design followed by shrinking Gaussian refinement around the best points,
seeded and deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.linear import LinearModel, as_dense
from ..errors import DesignError
from ..metrics import SUMMARY_KEYS
from ..sim.options import StepOptions
from ._util import hub_index
from .controller import StateFeedback, lqr_integral
from .lqr import lqr
from .shaping import make_shaper
from .specs import Specs, SpecTable

__all__ = ["AutoDesign", "auto_design", "weight_roles", "dominant_mode"]


@dataclass
class AutoDesign:
    """Result of :func:`auto_design`.

    Attributes
    ----------
    controller : StateFeedback
    Q, R : ndarray
    log_weights : dict of str to float
        The searched log10 weights (normalised units) by role.
    metrics : dict
        Step metrics of the chosen design.
    specs : SpecTable
        Against the *untightened* specs (margins are relative to them).
    feasible : bool
        ``True`` when every spec tightened by ``margin`` is met.
    poles : ndarray of complex
        Closed-loop eigenvalues.
    evaluations : int
    margin : float
    """

    controller: StateFeedback
    Q: np.ndarray
    R: np.ndarray
    log_weights: dict[str, float]
    metrics: dict[str, float]
    specs: SpecTable
    feasible: bool
    poles: np.ndarray
    evaluations: int
    margin: float
    history: list[dict[str, Any]] = field(default_factory=list, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {
            "K": self.controller.K.tolist(),
            "Q": self.Q.tolist(),
            "R": self.R.tolist(),
            "log_weights": dict(self.log_weights),
            "metrics": dict(self.metrics),
            "specs": self.specs.to_dict(),
            "feasible": self.feasible,
            "closed_loop_eigenvalues": [[p.real, p.imag] for p in self.poles],
            "evaluations": self.evaluations,
            "margin": self.margin,
            "controller": self.controller.to_dict(),
        }


def _rate_of(A: np.ndarray, i: int) -> tuple[int, float] | None:
    """``(j, c)`` if ``d x_i / dt = c x_j`` (the kinematic row of a position state)."""
    row = A[i]
    nz = np.nonzero(np.abs(row) > 1e-12 * max(1.0, np.abs(row).max()))[0]
    if nz.size == 1 and nz[0] != i:
        return int(nz[0]), float(row[nz[0]])
    return None


def weight_roles(plant: LinearModel, target: float, specs: Specs) -> dict[str, Any]:
    """The searched weights: role → (state indices, normalising magnitude)."""
    A = as_dense(plant.A)
    n = A.shape[0]
    ts = specs.settling_time or 1.0
    out: dict[str, Any] = {}
    ih = hub_index(plant)
    out["hub_angle"] = ([ih], abs(target))
    used = {ih}
    r = _rate_of(A, ih)
    if r is not None and r[0] not in used:
        out["hub_rate"] = ([r[0]], abs(target / ts / r[1]))
        used.add(r[0])
    tip = plant.roles.get("tip_deflection")
    if tip and tip in plant.states:
        it = plant.state_index(tip)
        if it not in used:
            amax = math.radians(specs.max_deflection_deg or 10.0)
            out["deflection"] = ([it], amax)
            used.add(it)
            r = _rate_of(A, it)
            if r is not None and r[0] not in used:
                out["deflection_rate"] = ([r[0]], abs(amax * 2 * math.pi / ts / r[1]))
                used.add(r[0])
    rest = [j for j in range(n) if j not in used]
    if rest:
        out["other"] = (rest, 1.0)
    return out


def dominant_mode(eigenvalues: Any) -> tuple[float, float] | None:
    """``(ω_n, ζ)`` of the least-damped complex pair, or ``None``."""
    ev = np.asarray(eigenvalues, complex)
    cpx = ev[ev.imag > 1e-9]
    if cpx.size == 0:
        return None
    w = np.abs(cpx)
    z = -cpx.real / w
    k = int(np.argmin(z))
    return float(w[k]), float(min(max(z[k], 0.0), 0.99))


def _score(table: SpecTable, tight: Specs, metrics: dict[str, float]) -> tuple[bool, float]:
    t2 = tight.check(metrics)
    if t2.passed:
        return True, float(metrics["settling_time"])
    viol = 0.0
    for row in t2.rows:
        if not row.passed:
            viol += min(-row.margin, 1e3) if math.isfinite(row.margin) else 1e3
    return False, 1e3 + viol


def auto_design(
    plant: LinearModel,
    specs: Specs | None = None,
    *,
    margin: float = 0.05,
    options: StepOptions | None = None,
    shaping: bool | str = False,
    integral: bool = False,
    seed: int = 0,
    n_initial: int = 128,
    n_rounds: int = 6,
    n_per_round: int = 32,
    bounds: tuple[float, float] = (-4.0, 4.0),
) -> AutoDesign:
    """Search LQR weights (and shaping, integral action) to meet ``specs``.

    Parameters
    ----------
    plant : LinearModel
    specs : Specs, default Table 5.1
    margin : float, default 0.05
        Required relative margin on every spec (5 %: |α| ≤ 9.5°, |V| ≤ 9.5 V ...).
    options : StepOptions, optional
        The step (target in rad), horizon and grid of the evaluation (default 80°, 5 s,
        1 ms).
    shaping : bool or {"zv", "zvd", "ei"}
        ``True`` (= ``"zv"``): also try a shaper on the closed loop's least-damped
        mode, per candidate, and keep whichever is better.
    integral : bool
        Add integral action on the hub-angle error (weight searched too).
    seed : int
        Seed of the Sobol scrambling and the refinement.
    n_initial, n_rounds, n_per_round : int
        Search budget: the number of evaluations is about
        ``n_initial + n_rounds * n_per_round`` (doubled with shaping).
    bounds : (float, float)
        Range of the log10 normalised weights.
    """
    from scipy.stats import qmc

    from ._system import as_linear_model

    plant = as_linear_model(plant, fn="auto_design")  # also a control/scipy StateSpace
    specs = specs or Specs()
    tight = specs.tightened(margin)
    opts = options if options is not None else StepOptions()
    target = opts.target
    plant = plant.dense()
    if plant.n_inputs != 1:
        raise DesignError("auto_design supports single-input plants")
    roles = weight_roles(plant, target, specs)
    names = list(roles)
    if integral:
        names.append("integral")
    d = len(names)
    vmax = specs.peak_voltage or 10.0
    R = np.array([[1.0 / vmax**2]])
    shaper_kind = None
    if shaping:
        shaper_kind = "zv" if shaping is True else str(shaping)
        make_shaper(shaper_kind, 1.0, 0.0)  # validates the name
    ref_state = plant.states[hub_index(plant)]
    from .batch import closed_loop_metrics

    evals = 0
    history: list[dict[str, Any]] = []

    def build(z: np.ndarray) -> tuple[StateFeedback, np.ndarray] | None:
        qd = np.zeros(plant.n_states)
        for k, nm in enumerate(names):
            if nm == "integral":
                continue
            idx, mag = roles[nm]
            qd[idx] = 10.0 ** z[k] / mag**2
        Q = np.diag(qd)
        try:
            if integral:
                qi = (
                    10.0 ** z[names.index("integral")]
                    / (target * (specs.settling_time or 1.0)) ** 2
                )
                c = lqr_integral(plant, Q, R, q_integral=qi)
            else:
                res = lqr(plant, Q=Q, R=R)
                c = StateFeedback(res.K, plant.states, ref_state, kind="auto")
        except DesignError:
            return None
        return c, Q

    def evaluate_many(Z: np.ndarray) -> list[tuple[float, dict[str, Any]]]:
        """Build, simulate (one batch per shaping variant) and score candidates."""
        nonlocal evals
        cands = []
        for z in Z:
            built = build(z)
            if built is None:
                continue
            c, Q = built
            poles = c.closed_loop_eigenvalues(plant)
            if np.max(poles.real) >= 0:
                continue
            cands.append((z, c, Q, poles))
        variants: list[list[tuple[Any, ...]]] = [[(z, c, Q, p) for z, c, Q, p in cands]]
        if shaper_kind:
            from dataclasses import replace

            shaped = []
            for z, c, Q, p in cands:
                mode = dominant_mode(p)
                if mode is not None:
                    shaped.append((z, replace(c, shaper=make_shaper(shaper_kind, *mode)), Q, p))
            variants.append(shaped)
        best: dict[int, tuple[float, dict[str, Any]]] = {}
        for group in variants:
            if not group:
                continue
            ks = list(range(len(group)))
            if ks:  # one batch per group (unshaped, shaped)
                M = closed_loop_metrics(plant, [group[k][1] for k in ks], opts)
                evals += len(ks)
                for k in ks:
                    z, c, Q, p = group[k]
                    md = {name: float(M[name][k]) for name in SUMMARY_KEYS}
                    if not all(np.isfinite(v) or name == "settling_time" for name, v in md.items()):
                        continue
                    table = specs.check(md)
                    ok, s = _score(table, tight, md)
                    rec = dict(
                        z=np.asarray(z).copy(),
                        controller=c,
                        Q=Q,
                        metrics=md,
                        table=table,
                        ok=ok,
                        score=s,
                        poles=p,
                    )
                    key = id(z)
                    if key not in best or s < best[key][0]:
                        best[key] = (s, rec)
        return list(best.values())

    lo, hi = bounds
    sob = qmc.Sobol(d, scramble=True, seed=seed)
    m_pow = max(1, int(math.ceil(math.log2(max(2, n_initial)))))
    Z0 = lo + (hi - lo) * sob.random_base2(m_pow)[:n_initial]
    results = evaluate_many(list(Z0))
    history.extend({"z": r[1]["z"].tolist(), "score": r[0]} for r in results)
    if not results:
        raise DesignError("auto_design: no candidate gave a stable closed loop")
    rng = np.random.default_rng(seed)
    sigma = 0.6
    for _ in range(n_rounds):
        results.sort(key=lambda sr: sr[0])
        elite = [sr[1]["z"] for sr in results[:4]]
        Z = [
            np.clip(elite[k % len(elite)] + sigma * rng.standard_normal(d), lo - 2, hi + 2)
            for k in range(n_per_round)
        ]
        new = evaluate_many(Z)
        history.extend({"z": r[1]["z"].tolist(), "score": r[0]} for r in new)
        results.extend(new)
        sigma *= 0.6
    results.sort(key=lambda sr: sr[0])
    best = results[0][1]
    c = best["controller"]
    c.info = {
        **c.info,
        "method": "auto",
        "Q": best["Q"].tolist(),
        "R": R.tolist(),
        "seed": seed,
        "margin": margin,
    }
    return AutoDesign(
        controller=c,
        Q=best["Q"],
        R=R,
        log_weights={nm: float(v) for nm, v in zip(names, best["z"], strict=True)},
        metrics=best["metrics"],
        specs=best["table"],
        feasible=bool(best["ok"]),
        poles=best["poles"],
        evaluations=evals,
        margin=margin,
        history=history,
    )
