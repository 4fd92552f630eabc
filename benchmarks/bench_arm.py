"""Benchmark and convergence study of the ``arm`` model.

Run from the repository root::

    PYTHONPATH=src .venv/bin/python benchmarks/bench_arm.py            # timings
    PYTHONPATH=src .venv/bin/python benchmarks/bench_arm.py --convergence

Timings (best of ``--repeat`` runs, wall clock and CPU time of the process):

- linearise a 3-link arm (De Luca's links and hubs, 8 elements per link, 102 states):
  ``load_model`` + ``linearize`` (target < 50 ms);
- simulate De Luca's two-link arm nonlinearly for 2 s of torque pulses (8 elements per
  link, output step 1 ms, internal step 1 ms; target < 0.5 s), with the deviation from
  a run at a quarter of the step (``--accuracy``);
- the same 2 s case in Exudyn (:func:`run_exudyn`: ANCF Cable2D links, 8 elements per
  link, hubs, elbow and payload as 2-D rigid bodies, revolute and clamping joints,
  generalised-alpha at h = 1 ms) when ``import exudyn`` works, timed in the same run with
  the ratio printed, and the two models' ``theta_1, theta_2, x_tip, y_tip`` compared at
  full torque and at 1 % torque (where both are linear). Exudyn is an optional peer:
  skipped with a message if it does not import, or with ``--no-exudyn``.

``--convergence`` prints the first four natural frequencies of the straight two-link
De Luca arm (joints free, joints locked) against the exact Euler-Bernoulli chain (the
transfer-matrix reference of ``tests/test_arm_accuracy.py``) for 1 ... 16 finite elements
and 1 ... 8 assumed modes per link.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import time
from pathlib import Path

import numpy as np

from flexlink.models.arm_sim import integrate
from flexlink.models.registry import load_model

ROOT = Path(__file__).resolve().parents[1]


def _best(fn, repeat: int) -> tuple[float, float]:
    """Best wall-clock and best CPU (process) time of ``repeat`` runs (s)."""
    wall = cpu = float("inf")
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def pulses(t: np.ndarray) -> np.ndarray:
    """Bang-bang torque pulses: joint 1 +-0.5 N m, joint 2 +-0.2 N m over the first second."""
    u = np.zeros((t.size, 2))
    on, off = t < 0.5, (t >= 0.5) & (t < 1.0)
    u[on, 0], u[off, 0] = 0.5, -0.5
    u[on, 1], u[off, 1] = 0.2, -0.2
    return u


def bench_linearize(repeat: int) -> dict:
    sets = {"params": "deluca", "n_links": 3, "N": 8}
    n = load_model("arm", sets).linearize().n_states
    wall, cpu = _best(lambda: load_model("arm", sets).linearize(), repeat)
    return {"case": "linearize 3-link, N=8", "states": n, "seconds": wall, "cpu_seconds": cpu}


def bench_simulate(repeat: int, accuracy: bool) -> dict:
    s = load_model("arm", {"params": "deluca", "N": 8}).system
    t = np.arange(0.0, 2.0 + 1e-12, 1e-3)
    u = pulses(t)
    x0 = s.initial_state()
    out = {"case": "simulate De Luca 2 s, N=8, h=1 ms", "states": s.nx}
    out["seconds"], out["cpu_seconds"] = _best(lambda: integrate(s, t, u, x0), repeat)
    if accuracy:
        a = integrate(s, t, u, x0).x
        b = integrate(s, t, u, x0, h_max=2.5e-4).x
        for k, i in (("theta_1", 0), ("theta_2", s.i_theta[1])):
            out[f"max |{k}(h) - {k}(h/4)| (rad)"] = float(np.max(np.abs(a[:, i] - b[:, i])))
    return out


# ---------------------------------------------------------------------------
# the peer: the same arm in Exudyn, ANCF cable elements (optional)
# ---------------------------------------------------------------------------
#: axial stiffness of the ANCF links (N): De Luca's EI = 1 N m^2 and rhoA = 0.2 kg/m as a
#: steel strip (A = rhoA / 7800 = 2.56e-5 m^2, 17 x 1.5 mm) gives EA = 2e11 A = 5.1e6 N;
#: the floating-frame model has no axial strain (EA infinite)
EXUDYN_EA = 2e11 * 0.2 / 7800


def _exudyn_arm(cfg, torque, n_el: int, EA: float):
    """De Luca's arm in Exudyn: two ANCF Cable2D links of ``n_el`` elements each.

    Hub 1 is a 2-D rigid body pinned to the ground (revolute joint) carrying rotor 1's
    inertia; link 1's root node is clamped to it (position and slope direction). The elbow
    is a rigid body with the servo's mass and rotor 2's inertia, pinned to link 1's tip
    node (position only) and clamped to link 2's root; the payload is a rigid body clamped
    to link 2's tip. ``tau_1`` acts on hub 1; ``tau_2`` on the elbow rotor and, reacting, on
    link 1's tip. Returns the system and its sensors (stored internally).
    """
    import exudyn as exu
    from exudyn import itemInterface as ii

    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    ground = mbs.AddObject(ii.ObjectGround(referencePosition=[0.0, 0.0, 0.0]))
    links = cfg.links
    j1, j2 = cfg.joints
    L1, L2 = links[0].L, links[1].L

    def rigid(x: float, m: float, J: float) -> tuple[int, int, int]:
        node = mbs.AddNode(ii.NodeRigidBody2D(referenceCoordinates=[x, 0.0, 0.0]))
        body = mbs.AddObject(ii.ObjectRigidBody2D(nodeNumber=node, mass=m, inertia=J))
        return (
            node,
            body,
            mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=body, localPosition=[0, 0, 0])),
        )

    def cable(x0: float, lk) -> list[int]:
        le = lk.L / n_el
        nodes = [
            mbs.AddNode(ii.NodePoint2DSlope1(referenceCoordinates=[x0 + i * le, 0.0, 1.0, 0.0]))
            for i in range(n_el + 1)
        ]
        for a, b in zip(nodes[:-1], nodes[1:], strict=True):
            mbs.AddObject(
                ii.ObjectANCFCable2D(
                    nodeNumbers=[a, b],
                    length=le,
                    massPerLength=lk.rhoA,
                    bendingStiffness=lk.EI,
                    axialStiffness=EA,
                )
            )
        return nodes

    def joint(node: int, marker: int, rotation: bool) -> int:
        m = mbs.AddMarker(ii.MarkerNodeRigid(nodeNumber=node))
        axes = [1, 1, 0, 0, 0, 1 if rotation else 0]
        mbs.AddObject(ii.ObjectJointGeneric(markerNumbers=[m, marker], constrainedAxes=axes))
        return m

    # hub 1 is pinned at the origin: its mass does not act
    n1, _, m_hub1 = rigid(0.0, 1.0, j1.J_rotor)
    m_ground = mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=ground, localPosition=[0, 0, 0]))
    mbs.AddObject(ii.ObjectJointRevolute2D(markerNumbers=[m_ground, m_hub1]))
    c1 = cable(0.0, links[0])
    joint(c1[0], m_hub1, True)
    n2, _, m_rotor2 = rigid(L1, j2.m_hub, j2.J_rotor)
    m_tip1 = joint(c1[-1], m_rotor2, False)
    c2 = cable(L1, links[1])
    joint(c2[0], m_rotor2, True)
    n3, _, m_pay = rigid(L1 + L2, cfg.payload_mass, cfg.payload_inertia)
    joint(c2[-1], m_pay, True)

    def load(marker: int, k: int, sign: float) -> None:
        def uf(mbs, t, load_vector):  # noqa: ANN001, ARG001
            return [0.0, 0.0, sign * torque(t)[k]]

        mbs.AddLoad(ii.LoadTorqueVector(markerNumber=marker, loadVectorUserFunction=uf))

    load(m_hub1, 0, 1.0)
    load(m_rotor2, 1, 1.0)
    load(m_tip1, 1, -1.0)
    coords = exu.OutputVariableType.Coordinates
    sensors = {
        name: mbs.AddSensor(
            ii.SensorNode(
                nodeNumber=node, outputVariableType=ovt, storeInternal=True, writeToFile=False
            )
        )
        for name, node, ovt in (
            ("hub1", n1, coords),
            ("rotor2", n2, coords),
            ("tip1", c1[-1], coords),
            ("payload", n3, exu.OutputVariableType.Position),
        )
    }
    mbs.Assemble()
    return SC, mbs, sensors


def _pulse_scalar(t: float, scale: float = 1.0) -> tuple[float, float]:
    """:func:`pulses` at one time (Exudyn's load user functions)."""
    if t < 0.5:
        return 0.5 * scale, 0.2 * scale
    if t < 1.0:
        return -0.5 * scale, -0.2 * scale
    return 0.0, 0.0


def run_exudyn(cfg, *, t_end: float = 2.0, h: float = 1e-3, n_el: int = 8,
               scale: float = 1.0, EA: float = EXUDYN_EA) -> dict:  # fmt: skip
    """Solve the Exudyn arm (generalised-alpha, Exudyn's default implicit integrator, step
    ``h``, modified Newton, relative tolerance 1e-6, sparse solver); the solve's wall and CPU time and
    ``theta_1, theta_2, x_tip, y_tip`` on the ``h`` grid (the arm's definitions: theta_2
    relative to link 1's tip tangent, the tip the payload point)."""
    import exudyn as exu

    _, mbs, sensors = _exudyn_arm(cfg, lambda t: _pulse_scalar(t, scale), n_el, EA)
    ss = exu.SimulationSettings()
    ss.timeIntegration.numberOfSteps = int(round(t_end / h))
    ss.timeIntegration.endTime = t_end
    ss.timeIntegration.verboseMode = 0
    ss.timeIntegration.newton.useModifiedNewton = True
    # Exudyn's default 1e-8 fails at 1 % torque (residuals at rounding level of the stiff
    # EA); 1e-6 moves theta_1 by 3e-6 rad at full torque
    ss.timeIntegration.newton.relativeTolerance = 1e-6
    ss.solution.file.write = False
    ss.solution.sensors.writePeriod = h
    ss.show.computationTime = False
    ss.linearSolver.solverType = exu.LinearSolverType.EigenSparse
    t0, c0 = time.perf_counter(), time.process_time()
    mbs.SolveDynamic(ss)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    d = {k: mbs.GetSensorStoredData(v) for k, v in sensors.items()}
    slope = d["tip1"][:, 3:5]  # link 1's tip slope vector less its reference (1, 0)
    tip_angle = np.arctan2(slope[:, 1], 1.0 + slope[:, 0])
    y = np.column_stack(
        [d["hub1"][:, 3], d["rotor2"][:, 3] - tip_angle, d["payload"][:, 1], d["payload"][:, 2]]
    )
    return {"t": d["hub1"][:, 0], "y": y, "seconds": wall, "cpu_seconds": cpu}


COMPARED = ("theta_1", "theta_2", "x_tip", "y_tip")


def _flexlink_outputs(s, t: np.ndarray, scale: float = 1.0, h: float = 1e-3) -> np.ndarray:
    res = integrate(s, t, scale * pulses(t), s.initial_state(), h_max=h)
    names = s.output_names()
    cols = [names.index(k) for k in COMPARED]
    return np.array([s.outputs(x) for x in res.x])[:, cols]


def bench_exudyn(repeat: int, flexlink_cpu: float | None, flexlink_wall: float | None,
                 accuracy: bool) -> dict:  # fmt: skip
    if importlib.util.find_spec("exudyn") is None:
        return {"case": "exudyn", "skipped": "exudyn is not installed (optional peer)"}
    cfg = load_model("arm", {"params": "deluca", "N": 8}).cfg
    s = load_model("arm", {"params": "deluca", "N": 8}).system
    out: dict = {"case": "Exudyn: De Luca 2 s, ANCF Cable2D 8 per link, h=1 ms", "EA": EXUDYN_EA}
    runs = [run_exudyn(cfg) for _ in range(repeat)]
    out["seconds"] = min(r["seconds"] for r in runs)
    out["cpu_seconds"] = min(r["cpu_seconds"] for r in runs)
    if flexlink_cpu:
        out["ratio exudyn/flexlink (CPU)"] = out["cpu_seconds"] / flexlink_cpu
        out["ratio exudyn/flexlink (wall)"] = out["seconds"] / flexlink_wall
    t = np.arange(0.0, 2.0 + 1e-12, 1e-3)
    # the two models' tip trajectories: full pulses (|alpha| ~ 0.3: the geometric
    # nonlinearity ANCF has and the floating frame lacks shows), and at 1 % of the
    # torque, where both are linear and must agree up to discretisation and integrator
    for scale, tag in ((1.0, ""), (0.01, " at 1% torque")):
        ye = runs[0]["y"] if scale == 1.0 else run_exudyn(cfg, scale=scale)["y"]
        yf = _flexlink_outputs(s, t, scale)
        for j, k in enumerate(COMPARED):
            d = float(np.max(np.abs(ye[:, j] - yf[:, j])))
            out[f"max |{k} exudyn - flexlink|{tag}"] = d
            if k != "x_tip":  # x_tip moves only to second order at 1 %
                out[f"max |{k} exudyn - flexlink| / range{tag}"] = d / float(np.ptp(yf[:, j]))
    if accuracy:
        fine = run_exudyn(cfg, h=2.5e-4)["y"][::4]
        for j, k in enumerate(COMPARED[:2]):
            out[f"exudyn max |{k}(h) - {k}(h/4)| (rad)"] = float(
                np.max(np.abs(runs[0]["y"][:, j] - fine[:, j]))
            )
    return out


def peer_row(repeat: int = 3) -> dict:
    """The arm's row of a side-by-side peer table (issue 15, item 5): the De Luca 2 s case
    in flexlink and in Exudyn, timed in this call, with the ratios (peer / flexlink);
    ``{"skipped": reason}`` when Exudyn does not import."""
    work = "De Luca arm, 2 s of torque pulses, 8 elements per link, h = 1 ms"
    if importlib.util.find_spec("exudyn") is None:
        return {"work": work, "peer": "Exudyn", "skipped": "exudyn is not installed"}
    import exudyn

    sim = bench_simulate(repeat, accuracy=False)
    cfg = load_model("arm", {"params": "deluca", "N": 8}).cfg
    runs = [run_exudyn(cfg) for _ in range(repeat)]
    peer_wall = min(r["seconds"] for r in runs)
    peer_cpu = min(r["cpu_seconds"] for r in runs)
    return {
        "work": work,
        "peer": f"Exudyn {exudyn.__version__} (ANCF Cable2D)",
        "flexlink_seconds": sim["seconds"],
        "flexlink_cpu_seconds": sim["cpu_seconds"],
        "peer_seconds": peer_wall,
        "peer_cpu_seconds": peer_cpu,
        "ratio_wall": peer_wall / sim["seconds"],
        "ratio_cpu": peer_cpu / sim["cpu_seconds"],
    }


def _reference():
    spec = importlib.util.spec_from_file_location(
        "arm_ref", ROOT / "tests" / "test_arm_accuracy.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def convergence() -> list[dict]:
    ref = _reference()
    rows = []
    for kinds in (["free", "free"], ["locked", "locked"]):
        links, joints, payload, sets = ref._chain(2, kinds)
        exact = ref.reference_frequencies(links, joints, payload, 4, 200.0)
        rows.append({"joints": kinds[0], "discretisation": "exact", "n": None, "omega": exact})
        for N in (1, 2, 4, 8, 16):
            lin = load_model("arm", {**sets, "N": N}).linearize()
            w = ref.flexible_frequencies(lin, 4)
            rows.append({"joints": kinds[0], "discretisation": "fe", "n": N, "omega": w,
                         "rel_err": np.abs(w - exact) / exact})  # fmt: skip
        for nm in (1, 2, 4, 8):
            lin = load_model(
                "arm", {**sets, "discretisation": "assumed-modes", "n_modes": nm}
            ).linearize()
            w = ref.flexible_frequencies(lin, 4)
            w = np.concatenate([w, np.full(4 - w.size, np.nan)])
            rows.append({"joints": kinds[0], "discretisation": "assumed-modes", "n": nm,
                         "omega": w, "rel_err": np.abs(w - exact) / exact})  # fmt: skip
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--accuracy", action="store_true", help="also the step-size deviation")
    ap.add_argument("--convergence", action="store_true")
    ap.add_argument("--no-exudyn", action="store_true", help="skip the Exudyn peer")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.convergence:
        rows = convergence()
        if args.json:
            print(json.dumps([{k: (v.tolist() if isinstance(v, np.ndarray) else v)
                               for k, v in r.items()} for r in rows]))  # fmt: skip
            return
        for r in rows:
            om = " ".join(f"{x:10.5f}" for x in r["omega"])
            err = " ".join(f"{x:9.1e}" for x in r.get("rel_err", [])) or ""
            print(f"{r['joints']:7s} {r['discretisation']:14s} {str(r['n'] or ''):>3s} {om}  {err}")
        return
    results = [bench_linearize(args.repeat), bench_simulate(args.repeat, args.accuracy)]
    if not args.no_exudyn:
        sim = results[1]
        results.append(bench_exudyn(args.repeat, sim["cpu_seconds"], sim["seconds"], args.accuracy))
    if args.json:
        print(json.dumps(results))
        return
    for r in results:
        print(r)


if __name__ == "__main__":
    main()
