"""Safety inside the loop: clamp, trips, watchdog, e-stop, logs after a trip or crash."""

import math
import os

import numpy as np
import pandas as pd
import pytest

from flexlink.errors import RigError
from flexlink.rig.backends import NIDAQRig
from flexlink.rig.base import CsvLogger, SafetyLimits
from flexlink.rig.virtual import VirtualRig


def test_voltage_is_clamped_and_logged():
    r = VirtualRig(seed=0).run(lambda t, th, al, rd: 15.0, t_end=0.05)
    assert r.trip is None
    assert np.all(r.columns["applied_voltage"] == 10.0)
    assert np.all(r.columns["command"] == 15.0)
    assert np.all(r.columns["clamped"] == 1)
    assert r.n_clamped == r.n_samples


def test_tip_trip_leaves_zero_volts_and_reports():
    rig = VirtualRig(seed=0, limits=SafetyLimits(tip_trip_deg=3.0))
    r = rig.run(lambda t, th, al, rd: 10.0, t_end=2.0)
    assert r.trip is not None and r.trip.limit == "tip_deflection"
    assert abs(r.trip.value) > math.radians(3.0)
    assert r.columns["applied_voltage"][-1] == 0.0
    assert r.columns["trip_tip"][-1] == 1
    assert rig._volts == 0.0
    assert r.n_samples < 2001


def test_hub_limit_trip():
    rig = VirtualRig(seed=0, limits=SafetyLimits(hub_min_deg=-20, hub_max_deg=20))
    r = rig.run(lambda t, th, al, rd: 3.0, t_end=3.0)
    assert r.trip.limit == "hub_angle"
    assert r.trip.value > math.radians(20)
    assert r.trip.threshold == pytest.approx(math.radians(20))


def test_watchdog_trips_when_controller_goes_silent():
    rig = VirtualRig(seed=0, limits=SafetyLimits(watchdog_samples=4))
    r = rig.run(lambda t, th, al, rd: 1.0 if t < 0.01 else None, t_end=1.0)
    assert r.trip.limit == "watchdog"
    assert r.trip.sample == 10 + 3
    assert r.columns["applied_voltage"][-1] == 0.0


def test_emergency_stop():
    rig = VirtualRig(seed=0)

    def ctl(t, th, al, rd):
        if t >= 0.02:
            rig.emergency_stop()
        return 2.0

    r = rig.run(ctl, t_end=1.0)
    assert r.trip.limit == "estop"
    assert r.trip.time == pytest.approx(0.02)


def test_csv_readable_after_trip_and_after_crash(tmp_path):
    rig = VirtualRig(seed=0, limits=SafetyLimits(tip_trip_deg=3.0))
    p = str(tmp_path / "trip.csv")
    r = rig.run(lambda t, th, al, rd: 10.0, t_end=2.0, logger=CsvLogger(p))
    df = pd.read_csv(p)
    assert len(df) == r.n_samples and df["trip_tip"].iloc[-1] == 1

    def crash(t, th, al, rd):
        if t > 0.0495:
            raise ZeroDivisionError("controller bug")
        return 1.0

    p2 = str(tmp_path / "crash.csv")
    rig2 = VirtualRig(seed=0)
    with pytest.raises(ZeroDivisionError):
        rig2.run(crash, t_end=1.0, logger=CsvLogger(p2))
    df2 = pd.read_csv(p2)
    assert len(df2) == 50 and os.path.getsize(p2) > 0
    assert rig2._volts == 0.0


def test_nidaq_skeleton_refuses_without_vendor_library():
    with pytest.raises(RigError, match="nidaqmx"):
        NIDAQRig("Dev1")


def test_paced_run_accounts_deadlines():
    rig = VirtualRig(seed=0, paced=True)
    r = rig.run(lambda t, th, al, rd: 0.0, t_end=0.05)
    assert r.wall_time >= 0.045
    assert r.deadline_misses >= 0 and r.worst_lateness >= 0
