"""The emulated two-link rig (issue 10 item 6): ``run-experiment --model arm`` on the
nonlinear 2DSFL arm with per-joint sensors, actuator non-idealities and safety."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import scipy.io as sio

import flexlink
from flexlink.cli import main
from flexlink.control.arm import ArmLQR, arm_closed_loop
from flexlink.rig.arm_rig import ArmRigDriver, ArmRigParameters, VirtualArmRig, joint_limits

LAB = Path(flexlink.__file__).parent / "rig" / "data" / "2dsfl" / "lqr_full_10deg.mat"
SETS = {"params": "2dsfl", "N": 3}


def _run(tmp_path, *extra, name="run"):
    out = tmp_path / name
    # the LQR's default (Bryson) weights: about 1 A for these steps, within the 2 A clamp
    rc = main(["run-experiment", "--rig", "virtual", "--set", "params=2dsfl", "--set", "N=3",
               "--model", "arm", "--lqr", "--target", "theta_1=20deg",
               "--target", "theta_2=-10deg", "--out", str(out), "--json", *extra])  # fmt: skip
    return rc, out


def test_cli_run_writes_per_joint_columns_at_500_hz(tmp_path, capsys):
    rc, out = _run(tmp_path, "--t-end", "0.3")
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert res["rate_hz"] == 500.0 and res["trip"] is None
    assert set(res["outputs"]) == {"theta_1", "theta_2"}
    assert set(res["links"]) == {"alpha_1", "alpha_2"}
    log = pd.read_csv(out / "log.csv")
    for c in ("theta_1", "alpha_1", "theta_2", "alpha_2", "current_1", "current_2",
              "command_1", "command_2", "reference_1", "reference_2"):  # fmt: skip
        assert c in log.columns
    assert len(log) == 151
    assert np.allclose(np.diff(log["t"]), 0.002)  # the lab's dt (data README)
    assert log["reference_1"].iloc[0] == pytest.approx(math.radians(20))
    assert log["reference_2"].iloc[0] == pytest.approx(math.radians(-10))
    pq = pd.read_parquet(out / "log.parquet")
    assert list(pq.columns) == list(log.columns)
    assert np.allclose(pq.to_numpy(float), log.to_numpy(float), equal_nan=True)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "completed" and meta["rate_hz"] == 500.0
    assert meta["input_kind"] == "current"
    # the arm moves towards its targets (both joints, opposite directions)
    assert log["theta_1"].iloc[-1] > math.radians(5) and log["theta_2"].iloc[-1] < math.radians(-2)
    # compare cannot replay the full-state controller of an emulated-arm log: it says so
    assert main(["compare", str(out), "arm", "--set", "params=2dsfl", "--closed-loop"]) == 2
    assert "emulated arm" in capsys.readouterr().err


def test_encoder_quantum_is_the_labs_count_step():
    """theta_k is floor(counts) times 2 pi / (4096 Kg_k): the lab's own KE_D1, KE_D2
    (read from the file here) are that step; the true angle lies within one step above."""
    lab = sio.loadmat(LAB)
    steps = [float(lab["KE_D1"][0, 0]), float(lab["KE_D2"][0, 0])]
    rig = VirtualArmRig(SETS, seed=3)
    seen = []

    def prog(t, th, al, r):
        y = rig.outputs()
        seen.append((th.copy(), np.array([y["theta_1"], y["theta_2"]])))
        return np.array([0.3, -0.1])

    rig.run(prog, 0.2)
    meas = np.array([m for m, _ in seen])
    true = np.array([tr for _, tr in seen])
    for k in range(2):
        q = meas[:, k] / steps[k]
        assert np.allclose(q, np.round(q), atol=1e-6)  # whole counts of the lab's step
        err = true[:, k] - meas[:, k]
        assert np.all(err >= -1e-12) and np.all(err < steps[k] * (1 + 1e-6))
        assert np.ptp(meas[:, k]) > 10 * steps[k]  # it moved over many counts


def test_noise_is_seeded():
    def run(seed):
        rig = VirtualArmRig(SETS, seed=seed)
        return rig.run(lambda t, th, al, r: np.zeros(2), 0.02).columns["sg_volts_2"]

    a, b, c = run(1), run(1), run(2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.std(a) == pytest.approx(0.005, rel=0.5)  # the default 5 mV rms


def test_link_2_tip_trip_leaves_a_complete_log(tmp_path, capsys):
    """Link 2's limit at 1 deg (link 1 keeps 30): the LQR's kick deflects link 2 past it;
    the run stops on that sample with both currents at 0 and every row logged."""
    rc, out = _run(tmp_path, "--t-end", "1.0", "--set", "tip_trip_deg_2=1")
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    trip = res["trip"]
    assert trip["limit"] == "tip_deflection" and trip["joint"] == 2
    log = pd.read_csv(out / "log.csv")
    assert len(log) == res["n_samples"] < 501
    last = log.iloc[-1]
    assert last["trip_tip_2"] == 1 and last["trip_tip_1"] == 0
    assert abs(last["alpha_2"]) > math.radians(1) and last["current_1"] == last["current_2"] == 0
    assert np.all(np.abs(log["alpha_2"].iloc[:-1]) <= math.radians(1))
    assert trip["time"] == pytest.approx(last["t"])
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "tripped" and meta["result"]["trip"]["joint"] == 2


def test_watchdog_trips_when_the_controller_is_silent():
    rig = VirtualArmRig(SETS, limits=joint_limits(2), watchdog_samples=5)
    res = rig.run(lambda t, th, al, r: None, 1.0)
    assert res.trip.limit == "watchdog" and res.n_samples == 5


def test_ideal_rig_equals_the_nonlinear_closed_loop():
    """No noise, delay, friction or clamp, a 2^45-count encoder and the true state fed
    back: the rig's loop (sensors, calibration, hold, safety) reproduces
    control/arm.py's closed-loop simulation of the same LQR."""
    tg = {"theta_1": math.radians(20), "theta_2": math.radians(-10)}
    c = ArmLQR(SETS, tg, dt=2e-3)
    ref = arm_closed_loop(c, t_end=0.4, dt=2e-3)
    p = ArmRigParameters.from_overrides(
        c.model.cfg, {"counts_per_rev": 2**45, "sg_noise": 0, "delay_samples": 0,
                      "tau_coulomb": 0, "sg_range": 1e9},
    )  # fmt: skip
    rig = VirtualArmRig(SETS, p, limits=joint_limits(2, u_max=1e9, tip_trip_deg=90))
    res = rig.run(ArmRigDriver(c, rig, estimator="state"), 0.4)
    assert res.trip is None and res.n_clamped == 0
    for k in (1, 2):
        assert np.max(np.abs(res.columns[f"theta_{k}"] - ref.outputs[f"theta_{k}"])) < 1e-7
        assert np.max(np.abs(res.columns[f"alpha_{k}"] - ref.outputs[f"alpha_{k}"])) < 1e-7
        assert np.max(np.abs(res.columns[f"current_{k}"] - ref.u[:, k - 1])) < 1e-5


@pytest.mark.parametrize(
    "extra, word",
    [
        (["--target", "theta_3=10deg"], "theta_3"),
        (["--set", "joint_2=locked", "--target", "theta_2=10deg"], "theta_2"),
        (["--set", "u_max_3=1", "--target", "theta_1=10deg"], "u_max_3"),
        (["--target", "theta_1=10deg", "--vmax", "5"], "--vmax"),
    ],
)
def test_bad_input_exits_2_naming_the_parameter(tmp_path, capsys, extra, word):
    out = tmp_path / "bad"
    rc = main(["run-experiment", "--set", "params=2dsfl", "--model", "arm", "--pid",
               "--out", str(out), *extra])  # fmt: skip
    assert rc == 2
    assert word in capsys.readouterr().err
    assert not out.exists()


def test_lqg_runs_on_the_readings(tmp_path, capsys):
    """--lqg: the arm's Kalman filter (control/arm.py) takes the encoder and strain-gauge
    readings themselves (quantised, noisy), not a reconstructed state."""
    from flexlink.control.arm import ArmLQG

    tg = {"theta_1": math.radians(20), "theta_2": math.radians(-10)}
    rig = VirtualArmRig(SETS, seed=0)
    c = ArmLQG(SETS, tg, dt=rig.dt)
    d = ArmRigDriver(c, rig)
    assert d.own_filter
    ref = np.array([tg["theta_1"], tg["theta_2"]])
    res = rig.run(d, 0.6, reference=lambda t: ref)
    assert res.trip is None
    assert res.columns["theta_1"][-1] > math.radians(10)
    assert res.columns["theta_2"][-1] < math.radians(-4)
