"""compare from the log's own state (issue 11): initial state, measured reference, steps,
refusals, actuator limits, per-output fits, multi-joint logs.

References: logs synthesised here with scipy.integrate.solve_ivp (independent of the replay
code) from a chosen initial state; the lab's own decoupled per-stage models A1, B1, A2, B2 and
LQR gains K1, K2 stored in the 2DSFL file.
"""

import json
import math
import pathlib

import numpy as np
import pandas as pd
import pytest
import scipy.io
import scipy.linalg as sla
from scipy.integrate import solve_ivp

from flexlink.cli import main
from flexlink.core.linear import LinearModel
from flexlink.errors import DataError
from flexlink.models.registry import load_model
from flexlink.rig.compare import compare_log, plot_compare, split_steps
from flexlink.rig.design import thesis_lqr
from flexlink.rig.io import load_log
from flexlink.rig.reference import reference_dir, reference_path

LQR = str(pathlib.Path(reference_dir()) / "2dsfl" / "lqr_full_10deg.mat")


@pytest.fixture(scope="module")
def lumped():
    lin = load_model("lumped").linearize().dense()
    return lin, thesis_lqr(lin)


def _square_log(tmp_path, lin, c, x0_deg=(-25.0, 0, 0, 0)):
    """Closed loop u = K (e r - x) integrated by solve_ivp from x0, square-wave reference."""
    A, B = np.asarray(lin.A), np.asarray(lin.B)
    K = np.atleast_2d(c.K)
    e = np.zeros(4)
    e[0] = c.Nbar
    dt = 1e-3
    t = np.arange(0, 8, dt)
    lv = np.radians([-25.0, 20.0, -10.0, 30.0, 5.0])

    def ref(tt):
        return lv[min(int(tt // 1.6), 4)]

    def f(tt, x):
        u = float(K[0] @ (ref(tt) * e - x))
        return A @ x + B[:, 0] * u

    x0 = np.radians(np.asarray(x0_deg, float))
    sol = solve_ivp(f, (0, t[-1]), x0, t_eval=t, max_step=dt, rtol=1e-9, atol=1e-12)
    X = sol.y.T
    r = np.array([ref(tt) for tt in t])
    u = np.einsum("j,kj->k", K[0], r[:, None] * e[None, :] - X)
    p = tmp_path / "sq.csv"
    pd.DataFrame({"t": t, "theta": X[:, 0], "alpha": X[:, 1], "reference": r,
                  "applied_voltage": u}).to_csv(p, index=False)  # fmt: skip
    return p


def test_starts_from_the_logs_state_and_splits_steps(tmp_path, lumped):
    lin, c = lumped
    log = load_log(str(_square_log(tmp_path, lin, c)))
    r = compare_log(log, lin, controller=c)
    assert r["initial_state"]["theta"] == pytest.approx(math.radians(-25.0))
    # the reference jumps at 1.6, 3.2, 4.8, 6.4 s: four steps, from the log's state at 0
    assert [round(s["t_start"], 2) for s in r["steps"]] == [1.6, 3.2, 4.8, 6.4]
    assert [round(s["target_deg"], 6) for s in r["steps"]] == [20.0, -10.0, 30.0, 5.0]
    assert r["fit"]["theta"] > 99.5 and r["fit"]["alpha"] > 99.0  # ZOH vs continuous reference
    for s in r["steps"]:  # a square wave scored step by step, not as one step
        assert abs(s["experiment"]["overshoot_pct"]) < 50
        assert s["model"]["overshoot_pct"] == pytest.approx(
            s["experiment"]["overshoot_pct"], abs=0.5
        )
    assert r["fit"]["theta_nrmse_pct"] == r["fit"]["theta"]  # the old key stays


def test_square_wave_filtered_reference_of_the_lab():
    log = load_log(LQR, profile="2dsfl")
    steps = split_steps(log.t, log.columns["reference_1"])
    # stage 1: 0 -> -25 deg, then +-25 deg every 5 s up to 102 s
    assert len(steps) == 21
    assert [round(math.degrees(s[3])) for s in steps[:3]] == [-25, 25, -25]


def test_refusals_name_the_reason(tmp_path, lumped, capsys):
    lin, c = lumped
    lg = load_log(reference_path("lqr"))
    with pytest.raises(DataError, match="open-loop replay of a closed-loop log"):
        compare_log(lg, lin)
    vs = load_log(reference_path("voltage_step"))
    with pytest.raises(DataError, match="closed-loop replay needs the logged reference"):
        compare_log(vs, lin, controller=c)
    with pytest.raises(DataError, match="give --target"):
        compare_log(vs, lin)
    assert main(["compare", LQR, "lumped", "--profile", "2dsfl", "--closed-loop"]) == 2
    assert "input is current (A) but model 'lumped' is driven by voltage" in capsys.readouterr().err
    assert main(["compare", reference_path("lqr"), "lumped", "--closed-loop", "--imax", "1"]) == 2
    assert "--imax limits a current input" in capsys.readouterr().err


def test_vmax_applies_the_rigs_clamp(lumped):
    lin, c = lumped
    lg = load_log(reference_path("lqr"))
    free = compare_log(lg, lin, controller=c)
    lim = compare_log(lg, lin, controller=c, u_max=10.0)
    assert free["metrics"]["model"]["peak_voltage"] > 15  # the unclamped kick (issue 13)
    assert lim["metrics"]["model"]["peak_voltage"] == pytest.approx(10.0)
    assert np.max(np.abs(lim["_sim"]["V"])) <= 10.0 + 1e-12
    assert lim["metrics"]["experiment"]["peak_voltage"] == pytest.approx(10.0)  # the rig's clamp


def test_plot_shows_the_input_and_follows_the_suffix(tmp_path, capsys):
    svg = tmp_path / "c.svg"
    assert main(["compare", reference_path("lqr"), "lumped", "--closed-loop", "--vmax", "10",
                 "--plot", str(svg)]) == 0  # fmt: skip
    text = svg.read_text()
    assert "<svg" in text and "voltage (V)" in text
    pdf = tmp_path / "c.pdf"
    assert (
        main(["compare", reference_path("lqr"), "lumped", "--closed-loop", "--plot", str(pdf)]) == 0
    )
    assert pdf.read_bytes()[:4] == b"%PDF"
    assert (
        main(["compare", reference_path("lqr"), "lumped", "--closed-loop", "--plot", "x.jpg"]) == 2
    )


def _lab_model():
    d = scipy.io.loadmat(LQR, squeeze_me=True)
    A = sla.block_diag(d["A1"], d["A2"])
    B = np.zeros((8, 2))
    B[:4, 0], B[4:, 1] = d["B1"], d["B2"]
    C = np.zeros((4, 8))
    C[0, 0] = C[1, 1] = C[2, 4] = C[3, 5] = 1
    states = [f"{s}_{k}" for k in (1, 2) for s in ("theta", "alpha", "dtheta", "dalpha")]
    return LinearModel(A, B, C, np.zeros((4, 2)), states=states, inputs=["i_1", "i_2"],
                       outputs=["theta_1", "alpha_1", "theta_2", "alpha_2"],
                       name="lab-decoupled")  # fmt: skip


def test_multi_joint_replay_with_the_gains_found_in_the_file(tmp_path):
    """The arm-model plumbing, exercised with the lab's own decoupled model and gains."""
    log = load_log(LQR, profile="2dsfl")
    r = compare_log(log, _lab_model(), controller=log.meta["controller"])
    assert set(r["fit"]) == {"theta_1", "alpha_1", "theta_2", "alpha_2"}
    # the hubs track the square waves; the decoupled model misses the links' coupling
    assert r["fit"]["theta_1"] > 90 and r["fit"]["theta_2"] > 75
    assert r["fit"]["alpha_1"] < 50
    assert {s["joint"] for s in r["steps"]} == {1, 2}
    assert r["initial_state"]["dtheta_1_source"] == "log column"
    assert r["input_kind"] == "current"
    lim = compare_log(log, _lab_model(), controller=log.meta["controller"], u_max=0.5)
    assert np.max(np.abs(lim["_sim"]["U"])) <= 0.5 + 1e-12
    plot_compare(r, log, str(tmp_path / "lab.png"))
    assert (tmp_path / "lab.png").stat().st_size > 10_000
    json.dumps({k: v for k, v in r.items() if not k.startswith("_")}, default=float)


def test_a_diverging_replay_is_refused_not_scored(tmp_path, lumped, capsys):
    # positive feedback through the hub angle: the replayed loop is unstable, so a fit of
    # the log by it would be a number that describes nothing (exit 3, a named reason)
    import dataclasses

    from flexlink.cli import main
    from flexlink.rig.compare import ReplayDiverged

    lin, c = lumped
    p = _square_log(tmp_path, lin, c)
    bad = dataclasses.replace(c, K=-np.abs(np.atleast_2d(c.K)) * 5.0)
    ev = np.linalg.eigvals(np.asarray(lin.A) - np.asarray(lin.B) @ np.atleast_2d(bad.K))
    assert ev.real.max() > 0  # independent check that this loop is unstable
    with pytest.raises(ReplayDiverged, match="diverged"):
        compare_log(load_log(str(p)), lin, controller=bad)
    design = tmp_path / "bad.json"
    design.write_text(json.dumps(bad.to_dict()))
    rc = main(["compare", str(p), "lumped", "--design", str(design), "--json"])
    err = capsys.readouterr()
    assert rc == 3 and "not comparable: " in err.err and "diverged" in err.err
    assert err.out == ""
