"""Calibration on VirtualRig recovers the emulator's offset and gain; files are used."""

import json

import numpy as np
import pytest

from flexlink.cli import main
from flexlink.errors import DataError
from flexlink.rig.base import Calibration
from flexlink.rig.io import load_log
from flexlink.rig.plant import RigParameters
from flexlink.rig.reference import reference_path


def test_calibrate_cli_recovers_offset_and_gain(tmp_path):
    out = tmp_path / "cal.json"
    assert main(["calibrate", "--rig", "virtual", "--set", "sg_offset=0.12",
                 "--set", "encoder_sign=-1", "--out", str(out)]) == 0  # fmt: skip
    cal = Calibration.load(str(out))
    assert cal.sg_offset == pytest.approx(0.12, abs=2e-3)
    assert cal.sg_gain == pytest.approx(RigParameters().sg_gain, rel=0.01)
    assert cal.counts_per_rev == 4096 and cal.encoder_sign == -1


def test_calibration_used_by_import(tmp_path):
    cal = {"calibration": {"counts_per_rev": 4096, "encoder_sign": 1, "sg_offset": 0.05,
                           "sg_gain": 1 / 16.5}}  # fmt: skip
    p = tmp_path / "c.json"
    p.write_text(json.dumps(cal))
    raw = load_log(reference_path("free_vibration"))
    calib = load_log(reference_path("free_vibration"), calibration=Calibration.load(str(p)))
    # the uncalibrated log carries the gauge offset (0.05 V = 0.17 deg) that calibration removes
    assert np.mean(raw.alpha[-500:]) - np.mean(calib.alpha[-500:]) == pytest.approx(
        0.05 / 16.5, rel=1e-6
    )


def test_bad_calibration_file(tmp_path):
    p = tmp_path / "c.json"
    p.write_text('{"counts_per_rev": 4096}')
    with pytest.raises(DataError, match="c.json: missing key 'encoder_sign'"):
        Calibration.load(str(p))
