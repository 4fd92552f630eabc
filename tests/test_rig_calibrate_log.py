"""calibrate on recorded data: the strain-gauge zero from a span at rest.

Reference: the emulated rig's true gauge offset, 0.05 V (RigParameters.sg_offset), which the
shipped LQR log was recorded with while flexlink assumed 0 V.
"""

import json
import pathlib

import pytest

from flexlink.cli import main
from flexlink.rig.plant import RigParameters
from flexlink.rig.reference import reference_dir, reference_path

LQR = str(pathlib.Path(reference_dir()) / "2dsfl" / "lqr_full_10deg.mat")


def test_gauge_offset_recovered_from_a_recorded_log(tmp_path, capsys):
    out = tmp_path / "cal.json"
    assert main(["calibrate", "--log", reference_path("lqr"), "--out", str(out), "--json"]) == 0
    doc = json.loads(out.read_text())
    assert doc["calibration"]["sg_offset"] == pytest.approx(RigParameters().sg_offset, rel=0.01)
    assert doc["rig"] == "recorded log"


def test_raw_source_with_profile_reports_offsets_in_rad(tmp_path, capsys):
    out = tmp_path / "cal.json"
    assert main(["calibrate", "--log", LQR, "--profile", "2dsfl", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "alpha_1 offset at rest" in text and "sg_offset kept" in text
    assert json.loads(out.read_text())["calibration"]["sg_offset"] == 0.0


def test_no_rest_span_exits_2(tmp_path, capsys):
    assert main(["calibrate", "--log", reference_path("free_vibration"), "--out",
                 str(tmp_path / "c.json")]) == 2  # fmt: skip
    assert "no rest span" in capsys.readouterr().err
    assert not (tmp_path / "c.json").exists()
