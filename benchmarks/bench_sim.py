"""Benchmark of flexlink.sim / flexlink.metrics (issue 4, Performance).

Run:  .venv/bin/python benchmarks/bench_sim.py [--n 10000] [--pc-sample 40] [--big-only]

1. Monte Carlo: N closed-loop steps of `lumped` (thesis LQR, Q = diag(150,1,1,3), R = 1;
   the nine Table 3.1 parameters drawn uniformly within +-30 %), 5 s on the 1 ms grid,
   metrics included, with the batch path (`closed_loop_arrays` + `batch_step` +
   `step_metrics_batch`, what `flexlink montecarlo` runs); against a loop of
   python-control `step_response` calls (a subsample timed and extrapolated).
2. One closed-loop step (5 s, 1 ms) of `beam` N=50 (or a 200-state stand-in if that
   model is unavailable), model building and controller design excluded: the LQR
   (Q = I, R = 1, what `flexlink step beam --set N=50 --lqr` designs) and a collocated PD,
   each by the modal path (`propagation="auto"`, issue 15) and the direct ZOH recursion
   (`propagation="direct"`), with the eigen-decomposition / discretisation cached
   (a repeated step) and without; simulation plus `metrics_from_result`. The maximum
   difference between the two paths is printed beside.
"""

from __future__ import annotations

import argparse
import os
import time

import control
import numpy as np

from flexlink.core.linear import LinearModel
from flexlink.metrics import metrics_from_result, step_metrics_batch
from flexlink.sim import StepOptions, batch_step, closed_loop_arrays, simulate_closed_loop
from flexlink.sim.closed_loop import state_feedback

NOMINAL = dict(
    Ks=1.3, Jeq=9.76e-5, Js=0.0038274, Req=0.015, Rm=2.6, kt=0.0077, km=0.0077, Kg=70.0,
    eta_g=0.9, eta_m=0.69,
)  # fmt: skip


def lumped_ab(p: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Appendix I's A, B for arrays of parameters (vectorised)."""
    N = np.broadcast(*p.values()).size
    Ks, Jeq, Js, Req, Rm = p["Ks"], p["Jeq"], p["Js"], p["Req"], p["Rm"]
    A = np.zeros((N, 4, 4))
    A[:, 0, 2] = 1.0
    A[:, 1, 3] = 1.0
    A[:, 2, 1] = Ks / Jeq
    A[:, 2, 2] = -Req / Jeq
    A[:, 3, 1] = -Ks * (Jeq + Js) / Jeq / Js
    A[:, 3, 2] = Req / Jeq
    Bo = np.zeros((N, 4, 1))
    Bo[:, 2, 0] = 1 / Jeq
    Bo[:, 3, 0] = -1 / Jeq
    gain = p["eta_g"] * p["Kg"] * p["eta_m"] * p["kt"] / Rm
    back = p["eta_g"] * p["Kg"] ** 2 * p["eta_m"] * p["kt"] * p["km"] / Rm
    A[:, 2, 2] -= Bo[:, 2, 0] * back
    A[:, 3, 2] -= Bo[:, 3, 0] * back
    return A, np.asarray(gain).reshape(-1, 1, 1) * Bo


def bench_montecarlo(n: int, pc_sample: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    A0, B0 = lumped_ab({k: np.array([v]) for k, v in NOMINAL.items()})
    K, _, _ = control.lqr(A0[0], B0[0], np.diag([150.0, 1, 1, 3]), 1.0)
    K = np.asarray(K)
    pert = {k: v * rng.uniform(0.7, 1.3, n) for k, v in NOMINAL.items()}
    As, Bs = lumped_ab(pert)
    C = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    target = np.deg2rad(80.0)

    nominal = LinearModel(A0[0], B0[0], C, np.zeros((2, 1)), states=["theta", "alpha", "td", "ad"],
                          outputs=["theta", "alpha"], roles={"hub_angle": "theta"})  # fmt: skip

    def reduce(t, Y, sl):
        return step_metrics_batch(t, Y[:, :, 0], target=target, alpha=Y[:, :, 1], u=Y[:, :, 2])

    t0 = time.perf_counter()
    ctrl = state_feedback(nominal, K)
    Acl, Bcl, Ccl, Dcl = closed_loop_arrays(As, Bs, C, np.zeros((2, 1)), ctrl)
    res = batch_step(Acl, Bcl, Ccl, Dcl, amplitude=target, t_end=5.0, dt=1e-3, reduce=reduce)
    t_batch = time.perf_counter() - t0

    T = np.arange(5001) * 1e-3
    idx = rng.choice(n, size=min(pc_sample, n), replace=False)
    t0 = time.perf_counter()
    for i in idx:
        sys = control.ss(Acl[i], Bcl[i], Ccl[i], Dcl[i])
        control.step_response(sys * target, T=T)
    per_call = (time.perf_counter() - t0) / len(idx)
    t_pc = per_call * n
    ok = np.isfinite(res["settling_time"])
    print(f"Monte Carlo, lumped, N = {n}, 5 s at 1 ms (5001 samples), +-30 % on 10 parameters")
    print(
        f"  flexlink batch path (one process): {t_batch:.2f} s  ({t_batch / n * 1e3:.3f} ms/case)"
    )
    print(
        f"  python-control step_response loop: {per_call * 1e3:.1f} ms/call x {n} = {t_pc:.1f} s "
        f"(extrapolated from {len(idx)} calls; no metrics)"
    )
    print(f"  speed-up: {t_pc / t_batch:.1f}x")
    print(
        f"  median settling {np.nanmedian(res['settling_time']):.3f} s, "
        f"median |alpha| {np.nanmedian(np.abs(res['max_deflection_deg'])):.2f} deg, "
        f"settled {ok.mean() * 100:.1f} %"
    )


def big_model():
    try:
        from flexlink.models.registry import load_model

        m = load_model("beam", {"N": 50})
        lin = m.linear() if hasattr(m, "linear") else m.linearize()
        return lin.dense(), "beam N=50"
    except Exception as exc:  # noqa: BLE001 - benchmark falls back to a stand-in
        print(f"  (beam N=50 unavailable: {type(exc).__name__}: {exc}; using a stand-in)")
    rng = np.random.default_rng(1)
    n = 200
    # 100 lightly damped modes (chain of masses and springs), one input, theta/alpha outputs
    w = np.linspace(5.0, 5000.0, n // 2)
    A = np.zeros((n, n))
    for i, wi in enumerate(w):
        A[2 * i, 2 * i + 1] = 1.0
        A[2 * i + 1, 2 * i] = -(wi**2)
        A[2 * i + 1, 2 * i + 1] = -2 * 0.02 * wi
    A[0, 0] = 0.0
    A[1, 0] = 0.0
    S = np.linalg.qr(rng.standard_normal((n, n)))[0]
    B = rng.standard_normal((n, 1))
    lin = LinearModel(S @ A @ S.T, S @ B, np.eye(n)[:2] @ S.T, np.zeros((2, 1)),
                      outputs=["theta", "alpha"], roles={"hub_angle": "x0"})  # fmt: skip
    return lin, "200-state stand-in"


def _time_step(lin, K, x_ref, propagation: str, cached: bool, runs: int = 5):
    from flexlink.sim import clear_cache
    from flexlink.sim.modal import clear_modal_cache

    opts = StepOptions(t_end=5.0)
    simulate_closed_loop(lin, K, x_ref=x_ref, options=opts, propagation=propagation)  # warm-up
    times, cpus = [], []
    for _ in range(runs):
        if not cached:
            clear_cache()
            clear_modal_cache()
        c0, t0 = time.process_time(), time.perf_counter()
        r = simulate_closed_loop(lin, K, x_ref=x_ref, options=opts, propagation=propagation)
        metrics_from_result(r, target=np.deg2rad(80))
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return r, min(times), float(np.median(times)), min(cpus)


def _expm_recursion(lin, K, x_ref, n_samples: int, dt: float = 1e-3) -> np.ndarray:  # noqa: N803
    """The outputs of ``x' = (A - B K) x + B K x_ref`` on the grid, by ``scipy.linalg.expm``
    of the augmented matrix and a plain recursion (independent of :mod:`flexlink.sim`)."""
    import scipy.linalg as sla

    A, B = np.asarray(lin.A, float), np.asarray(lin.B, float)
    C, D = np.asarray(lin.C, float), np.asarray(lin.D, float)
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = (A - B @ K) * dt
    M[:n, n] = (B @ K @ x_ref) * dt
    E = sla.expm(M)
    Phi, g = E[:n, :n], E[:n, n]
    x, ys = np.zeros(n), np.empty((n_samples, C.shape[0]))
    for k in range(n_samples):
        ys[k] = C @ x + D @ (K @ (x_ref - x))
        x = Phi @ x + g
    return ys


def bench_big() -> None:
    from flexlink.control.lqr import lqr

    lin, label = big_model()
    n = lin.n_states
    hub = lin.state_index("hub_angle") if "hub_angle" in lin.roles else 0
    A = np.asarray(lin.A.toarray() if hasattr(lin.A, "toarray") else lin.A)
    # collocated PD on the hub (u = kp (theta_ref - theta) - kd dtheta/dt, with
    # dtheta/dt = A[hub, :] x): robustly stable on a stiff beam
    K_pd = (10.0 * np.eye(n)[hub] + 0.5 * A[hub]).reshape(1, n)
    K_lqr = np.asarray(lqr(lin, np.eye(n), 1.0).K)
    x_ref = np.zeros(n)
    x_ref[hub] = np.deg2rad(80)
    print(f"One closed-loop step, {label} ({n} states), 5 s at 1 ms, + metrics:")
    for name, K in (("LQR Q=I R=1", K_lqr), ("collocated PD", K_pd)):
        ev = np.linalg.eigvals(A - np.asarray(lin.B) @ K)
        print(
            f"  {name}: closed-loop max Re(eig) = {ev.real.max():.3g}, max |eig| = {abs(ev).max():.3g}"
        )
        res = {}
        for prop in ("auto", "direct"):
            for cached in (True, False):
                r, best, med, cpu = _time_step(lin, K, x_ref, prop, cached)
                res[prop] = r
                what = "cached" if cached else "cold (incl. eig / expm)"
                path = r.meta.get("propagation")
                print(f"    {prop:>6} -> {path:>6}, {what}: best {best * 1e3:.1f} ms, "
                      f"median {med * 1e3:.1f} ms, best CPU {cpu * 1e3:.1f} ms")  # fmt: skip
        a, d = res["auto"], res["direct"]
        rel = max(
            float(np.max(np.abs(a.y - d.y).max(axis=0) / np.abs(d.y).max(axis=0))),
            float(np.max(np.abs(a.u - d.u)) / np.max(np.abs(d.u))),
        )
        cond = a.meta.get("modal_cond")
        print(f"    modal vs direct: max error relative to each signal's peak {rel:.2g}; "
              f"cond1(V) = {cond:.3g}" + (f"; fallback: {a.meta['modal_fallback']}"
                                          if "modal_fallback" in a.meta else ""))  # fmt: skip
        ref = _expm_recursion(lin, K, x_ref, a.y.shape[0])
        ea, ed = (float(np.max(np.abs(r.y - ref).max(axis=0) / np.abs(ref).max(axis=0)))
                  for r in (a, d))  # fmt: skip
        print(
            f"    against an independent recursion (scipy expm of the continuous loop): "
            f"modal {ea:.2g}, direct {ed:.2g}"
        )
    print(f"  load average {os.getloadavg()[0]:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--pc-sample", type=int, default=40)
    ap.add_argument("--big-only", action="store_true", help="only the beam N=50 step")
    a = ap.parse_args()
    if not a.big_only:
        bench_montecarlo(a.n, a.pc_sample)
    bench_big()


if __name__ == "__main__":
    main()
