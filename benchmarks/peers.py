"""flexlink side by side with the peers a user would pick instead (issue 15, item 5).

Run:  .venv/bin/python benchmarks/peers.py [--quick] [--json] [--repeat N] [--only PARTS]

One run times the same work in flexlink and in each peer and prints the ratio
``peer time / flexlink time`` (above 1: flexlink is faster), by wall and by CPU
time (``time.process_time``; on a loaded machine the CPU ratio is the steadier one),
with a check that both produced the same answer:

- python-control 0.10: ``step_response`` of the LQR closed loop of ``lumped``
  (thesis Q = diag(150,1,1,3), R = 1) and of ``beam`` N = 50 (202 states, Q = I, R = 1),
  80° step, 5 s on the 1 ms grid, against ``simulate_closed_loop`` (which also builds the
  closed loop from K); and ``control.lqr`` against ``flexlink.control.lqr`` on both.
- python-control, in bulk: ``bench_montecarlo.py``'s comparison (the ``flexlink
  montecarlo lumped ... --json`` command from the shell, start-up included, against a
  loop of ``step_response`` + ``step_info`` on the same perturbed loops).
- scipy.signal: ``lsim`` (continuous model, step input held on the grid) and ``dlsim``
  (after ``cont2discrete``, included in its time) on the same closed loops and grid.
- BondGraphTools 0.4.6 (optional): deriving the equations of the (I, C, R) chain of
  ``benchmarks/bench_engine.py`` for N = 10, 20, 50 stages (build + constitutive
  relations; flexlink: build, flatten, causality, A, B, C, D), after checking that
  both give the same eigenvalues.
- Exudyn 1.13 (optional): the arm — De Luca's two-link arm, 2 s of torque pulses, 8
  elements per link — in flexlink's nonlinear simulator and in Exudyn's ANCF cables,
  as ``benchmarks/bench_arm.py``'s ``peer_row`` times them (issue 10).

flexlink's times are first calls: its discretisation and eigen-decomposition caches
are cleared before every run (a repeated step with the same matrices is faster still;
see ``bench_sim.py``). Each time is the best of ``--repeat`` runs (default 3; 1 for
the slow BondGraphTools derivations). ``--quick`` runs one repeat, the N = 10 chain
only, and skips ``beam``.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.util
import io
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
TARGET = np.deg2rad(80.0)
T_END, DT = 5.0, 1e-3


# -- helpers -----------------------------------------------------------------------------
def best(fn: Callable[[], Any], repeat: int, setup: Callable[[], None] | None = None):
    """``(result, best wall s, best CPU s)`` over ``repeat`` calls (``setup`` untimed)."""
    walls, cpus, out = [], [], None
    for _ in range(max(1, repeat)):
        if setup is not None:
            setup()
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return out, min(walls), min(cpus)


def row(task: str, peer: str, flex: tuple, other: tuple, check: str, **extra: Any) -> dict:
    """One line of the table from the two ``best`` results."""
    fw, fc = flex[1], flex[2]
    pw, pc = other[1], other[2]
    return {
        "task": task,
        "peer": peer,
        "flexlink_s": fw,
        "flexlink_cpu_s": fc,
        "peer_s": pw,
        "peer_cpu_s": pc,
        "ratio": pw / fw if fw > 0 else float("inf"),
        "ratio_cpu": pc / fc if fc > 0 else float("inf"),
        "check": check,
        **extra,
    }


def skipped(task: str, peer: str, why: str) -> dict:
    return {"task": task, "peer": peer, "skipped": why}


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """Largest difference relative to the reference's peak, column by column."""
    a = np.asarray(a, float).reshape(len(a), -1)
    b = np.asarray(b, float).reshape(len(b), -1)
    peak = np.maximum(np.abs(b).max(axis=0), 1e-300)
    return float(np.max(np.abs(a - b).max(axis=0) / peak))


def clear_caches() -> None:
    from flexlink.sim import clear_cache
    from flexlink.sim.modal import clear_modal_cache

    clear_cache()
    clear_modal_cache()


# -- the plants and their LQR loops -------------------------------------------------------
def plants(quick: bool) -> list[tuple[str, Any, np.ndarray]]:
    from flexlink.models.registry import load_model

    out = [("lumped", load_model("lumped").linearize().dense(), np.diag([150.0, 1, 1, 3]))]
    if not quick:
        beam = load_model("beam", {"N": 50}).linearize().dense()
        out.append(("beam N=50", beam, np.eye(beam.n_states)))
    return out


def closed_loop(lin: Any, K: np.ndarray):
    from flexlink.sim import closed_loop_matrices, state_feedback

    return closed_loop_matrices(lin, state_feedback(lin, K))


def flex_step(lin: Any, K: np.ndarray) -> np.ndarray:
    from flexlink.sim import StepOptions, simulate_closed_loop

    r = simulate_closed_loop(lin, K, reference=TARGET, options=StepOptions(t_end=T_END, dt=DT))
    return np.column_stack([r.y, r.u])


def care_residual(A: np.ndarray, B: np.ndarray, Q: np.ndarray, S: np.ndarray) -> float:
    """``‖Aᵀ S + S A − S B Bᵀ S + Q‖ / ‖Aᵀ S‖`` (max norms; R = 1)."""
    r = A.T @ S + S @ A - S @ B @ B.T @ S + Q
    return float(np.abs(r).max() / max(np.abs(A.T @ S).max(), 1e-300))


# -- python-control ------------------------------------------------------------------------
def python_control_cases(quick: bool, repeat: int) -> list[dict]:
    try:
        import control
    except ImportError as exc:
        return [skipped("step response, LQR", "python-control", f"does not import: {exc}")]
    from flexlink.control.lqr import lqr

    rows = []
    T = np.arange(int(round(T_END / DT)) + 1) * DT
    for name, lin, Q in plants(quick):
        A, B = np.asarray(lin.A), np.asarray(lin.B)
        f = best(lambda lin=lin, Q=Q: lqr(lin, Q, 1.0), repeat)
        p = best(lambda A=A, B=B, Q=Q: control.lqr(A, B, Q, 1.0), repeat)
        Kf, Kp = np.asarray(f[0].K), np.asarray(p[0][0])
        dK = float(np.max(np.abs(Kf - Kp)) / np.max(np.abs(Kp)))
        res = [care_residual(A, B, Q, np.asarray(S)) for S in (f[0].P, p[0][1])]
        check = f"max |dK|/|K| {dK:.1e}; CARE residuals {res[0]:.0e} / {res[1]:.0e}"
        rows.append(row(f"LQR design, {name}", "python-control lqr", f, p, check))
        K = Kf
        Acl, Bcl, Ccl, Dcl = closed_loop(lin, K)
        sys_cl = control.ss(Acl, Bcl * TARGET, Ccl, Dcl * TARGET)
        f = best(lambda lin=lin, K=K: flex_step(lin, K), repeat, clear_caches)
        p = best(lambda s=sys_cl: control.step_response(s, T=T).outputs, repeat)
        yp = np.asarray(p[0]).reshape(Ccl.shape[0], -1).T
        rows.append(
            row(
                f"step response, {name} (5 s, 1 ms, 80°)",
                "python-control step_response",
                f,
                p,
                f"outputs and V agree to {rel_err(f[0], yp):.1e} of peak",
            )
        )
    return rows


def _bench_module(name: str) -> Any:
    """A sibling benchmark script imported as a module."""
    sys.path.insert(0, HERE)
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(HERE)


def montecarlo_case(quick: bool) -> list[dict]:
    """bench_montecarlo.py's comparison: the CLI from the shell vs a python-control loop."""
    task = "Monte Carlo, lumped LQR ±30 %, 5 s at 1 ms"
    try:
        import control  # noqa: F401
    except ImportError as exc:
        return [skipped(task, "python-control", f"does not import: {exc}")]
    mc = _bench_module("bench_montecarlo")
    n, ref = (1000, 10) if quick else (10_000, 40)
    wall, cpu, _ = mc.shell(n)
    pw, pc = mc.python_control_loop(n, ref)
    return [
        row(
            f"{task}, n = {n} (`flexlink montecarlo ... --json` from the shell)",
            f"python-control step_response + step_info loop ({ref} timed, scaled to n)",
            (None, wall, cpu),
            (None, pw, pc),
            "bench_montecarlo.py's comparison (metrics on both sides)",
        )
    ]


# -- scipy.signal --------------------------------------------------------------------------
def scipy_cases(quick: bool, repeat: int) -> list[dict]:
    import scipy.signal as ss

    from flexlink.control.lqr import lqr

    rows = []
    T = np.arange(int(round(T_END / DT)) + 1) * DT
    U = np.full(T.size, TARGET)
    for name, lin, Q in plants(quick):
        K = np.asarray(lqr(lin, Q, 1.0).K)
        Acl, Bcl, Ccl, Dcl = closed_loop(lin, K)
        f = best(lambda lin=lin, K=K: flex_step(lin, K), repeat, clear_caches)
        sys_cl = (Acl, Bcl, Ccl, Dcl)
        p = best(lambda s=sys_cl: ss.lsim(s, U, T, interp=False)[1], repeat)
        rows.append(
            row(
                f"step response, {name}",
                "scipy.signal.lsim",
                f,
                p,
                f"agree to {rel_err(f[0], p[0]):.1e} of peak",
            )
        )

        def dl(Acl=Acl, Bcl=Bcl, Ccl=Ccl, Dcl=Dcl):
            d = ss.cont2discrete((Acl, Bcl, Ccl, Dcl), DT, method="zoh")
            return ss.dlsim(d, U, T)[1]

        p = best(dl, repeat)
        rows.append(
            row(
                f"step response, {name}",
                "scipy.signal cont2discrete + dlsim",
                f,
                p,
                f"agree to {rel_err(f[0], p[0]):.1e} of peak",
            )
        )
    return rows


# -- BondGraphTools ------------------------------------------------------------------------
def _import_bgt():
    # BondGraphTools prints a warning about scikit.odes on import: keep stdout clean
    with contextlib.redirect_stdout(io.StringIO()):
        import BondGraphTools as bgt
    return bgt


def bgt_chain(bgt: Any, n: int) -> Any:
    """bench_engine's chain in BondGraphTools: Se -> n x [1(I, R) -> 0(C)] -> R load."""
    m = bgt.new(name=f"icr{n}")
    u = bgt.new("Se", name="u")
    bgt.add(m, u)
    prev = u
    for k in range(n):
        s = bgt.new("1", name=f"s{k}")
        inertia = bgt.new("I", name=f"I{k}", value=1.0)
        res = bgt.new("R", name=f"R{k}", value=0.1)
        p = bgt.new("0", name=f"p{k}")
        cap = bgt.new("C", name=f"C{k}", value=1.0)
        bgt.add(m, s, inertia, res, p, cap)
        bgt.connect(prev, s)
        bgt.connect(s, inertia)
        bgt.connect(s, res)
        bgt.connect(s, p)
        bgt.connect(p, cap)
        prev = p
    load = bgt.new("R", name="load", value=1.0)
    bgt.add(m, load)
    bgt.connect(prev, load)
    return m


def bgt_state_matrix(model: Any) -> np.ndarray:
    """``A`` of BondGraphTools' implicit relations ``dx_i - f_i(x, u) = 0``."""
    import sympy as sp

    rels = model.constitutive_relations
    nx, nu = len(model.state_vars), len(model.control_vars)
    syms = {s.name: s for r in rels for s in r.free_symbols}

    def get(name: str) -> Any:
        return syms.get(name, sp.Symbol(name))

    dx = [get(f"dx_{i}") for i in range(nx)]
    x = [get(f"x_{i}") for i in range(nx)]
    u = [get(f"u_{i}") for i in range(nu)]
    M, _ = sp.linear_eq_to_matrix(rels, dx + x + u)
    M = np.array(M.tolist(), dtype=float)
    return -np.linalg.solve(M[:, :nx], M[:, nx : 2 * nx])


def flex_chain(n: int) -> Any:
    icr_chain = _bench_module("bench_engine").icr_chain
    from flexlink.bondgraph.causality import assign_causality
    from flexlink.bondgraph.equations import linearize_flat

    flat = icr_chain(n).flatten()
    return linearize_flat(flat, assign_causality(flat))


def bondgraphtools_cases(sizes: list[int], repeat: int) -> list[dict]:
    try:
        bgt = _import_bgt()
    except Exception as exc:  # noqa: BLE001 - any import failure means: skip this peer
        return [skipped("(I, C, R) chain", "BondGraphTools", f"does not import: {exc}")]
    ver = getattr(bgt, "version", "?")
    rows = []
    for n in sizes:
        f = best(lambda n=n: flex_chain(n), repeat)

        def derive(n: int = n) -> Any:
            m = bgt_chain(bgt, n)
            m.constitutive_relations  # noqa: B018 - the derivation is this property
            return m

        p = best(derive, 1)
        t0 = time.perf_counter()
        A_bgt = bgt_state_matrix(p[0])
        t_extract = time.perf_counter() - t0
        ef = np.sort_complex(np.linalg.eigvals(np.asarray(f[0].dense().A)))
        ep = np.sort_complex(np.linalg.eigvals(A_bgt))
        same = ef.shape == ep.shape and np.allclose(ef, ep, rtol=1e-9, atol=1e-12)
        err = float(np.max(np.abs(ef - ep)) / np.max(np.abs(ep))) if ef.shape == ep.shape else 1.0
        check = (
            f"same {ef.size} eigenvalues (to {err:.0e})"
            if same
            else f"eigenvalues DIFFER ({ef.size} vs {ep.size}, err {err:.1e})"
        )
        rows.append(
            row(
                f"derive (I, C, R) chain, N = {n} ({ef.size} states)",
                f"BondGraphTools {ver}",
                f,
                p,
                check,
                peer_matrix_extraction_s=round(t_extract, 4),
            )
        )
    return rows


# -- Exudyn (the arm) ----------------------------------------------------------------------
def exudyn_cases(repeat: int = 3) -> list[dict]:
    """The arm case of ``bench_arm.py`` (issue 10): its ``peer_row``, timed in this run."""
    task = "arm, De Luca 2 s of torque pulses, 8 elements per link, h = 1 ms"
    if importlib.util.find_spec("exudyn") is None:
        return [skipped(task, "Exudyn", "exudyn does not import (optional peer)")]
    try:
        bench_arm = _bench_module("bench_arm")
    except Exception as exc:  # noqa: BLE001 - report, do not fail the whole table
        return [skipped(task, "Exudyn", f"benchmarks/bench_arm.py does not import: {exc}")]
    fn = getattr(bench_arm, "peer_row", None)
    if fn is None:
        return [skipped(task, "Exudyn", "bench_arm.py has no peer_row() for the Exudyn case yet")]
    try:
        res = fn(repeat)
    except Exception as exc:  # noqa: BLE001
        return [skipped(task, "Exudyn", f"bench_arm.peer_row() failed: {exc}")]
    if res.get("skipped"):
        return [skipped(task, res.get("peer", "Exudyn"), f"bench_arm.py: {res['skipped']}")]
    return [
        row(
            f"arm: {res.get('work', task)} (nonlinear)",
            res.get("peer", "Exudyn"),
            (None, res["flexlink_seconds"], res["flexlink_cpu_seconds"]),
            (None, res["peer_seconds"], res["peer_cpu_seconds"]),
            "timing only; the two models' agreement: bench_arm.py (docs/arm.md)",
        )
    ]


# -- output --------------------------------------------------------------------------------
def machine() -> dict:
    import control
    import scipy

    return {
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "control": control.__version__,
        "load_average": round(os.getloadavg()[0], 1),
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "default"),
    }


def fmt_s(s: float) -> str:
    return f"{s * 1e3:.1f} ms" if s < 1 else f"{s:.2f} s"


def table(rows: list[dict]) -> str:
    head = ["task", "peer", "flexlink", "peer time", "ratio", "ratio CPU", "check"]
    lines = [head]
    for r in rows:
        if "skipped" in r:
            lines.append([r["task"], r["peer"], "–", "–", "skipped", "", r["skipped"]])
            continue
        lines.append(
            [
                r["task"],
                r["peer"],
                fmt_s(r["flexlink_s"]),
                fmt_s(r["peer_s"]),
                f"{r['ratio']:.1f}×",
                f"{r['ratio_cpu']:.1f}×",
                r["check"],
            ]
        )
    widths = [max(len(str(line[i])) for line in lines) for i in range(len(head))]
    out = []
    for j, line in enumerate(lines):
        out.append("  ".join(str(c).ljust(w) for c, w in zip(line, widths, strict=True)).rstrip())
        if j == 0:
            out.append("  ".join("-" * w for w in widths))
    return "\n".join(out)


PARTS = ("control", "montecarlo", "scipy", "bondgraphtools", "exudyn")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="one repeat, no beam, chain N = 10 only")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeat", type=int, default=None, help="runs per timing (best kept)")
    ap.add_argument("--sizes", default=None, help="BondGraphTools chain sizes (default 10,20,50)")
    ap.add_argument(
        "--only",
        default=None,
        help=f"comma-separated subset of {','.join(PARTS)} (default all)",
    )
    a = ap.parse_args(argv)
    only = PARTS if a.only is None else [p.strip() for p in a.only.split(",")]
    unknown = sorted(set(only) - set(PARTS))
    if unknown:
        ap.error(f"--only: unknown part(s) {unknown}; choose from {list(PARTS)}")
    repeat = a.repeat or (1 if a.quick else 3)
    sizes = [int(s) for s in (a.sizes or ("10" if a.quick else "10,20,50")).split(",")]
    t0 = time.perf_counter()
    rows: list[dict] = []
    parts = {
        "control": lambda: python_control_cases(a.quick, repeat),
        "montecarlo": lambda: montecarlo_case(a.quick),
        "scipy": lambda: scipy_cases(a.quick, repeat),
        "bondgraphtools": lambda: bondgraphtools_cases(sizes, repeat),
        "exudyn": lambda: exudyn_cases(repeat),
    }
    for name in PARTS:
        if name not in only:
            continue
        got = parts[name]()
        rows += got
        for r in got:  # progress on stderr (the BondGraphTools derivations take minutes)
            what = f"skipped: {r['skipped']}" if "skipped" in r else f"ratio {r['ratio']:.1f}"
            print(f"  {r['task']} / {r['peer']}: {what}", file=sys.stderr, flush=True)
    info = machine()
    info["command"] = "benchmarks/peers.py " + " ".join(argv if argv is not None else sys.argv[1:])
    info["total_s"] = round(time.perf_counter() - t0, 1)
    if a.json:
        print(json.dumps({"machine": info, "rows": rows}, indent=2, default=str))
    else:
        print(
            f"flexlink vs peers ({info['cpu']}, {info['cores']} cores, Python {info['python']}, "
            f"load {info['load_average']}; ratio = peer time / flexlink time)"
        )
        print(table(rows))
        print(f"(total {info['total_s']} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
