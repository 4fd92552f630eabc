"""run-experiment and compare end to end (CLI)."""

import json
import math

import pandas as pd
import pytest

from flexlink.cli import main
from flexlink.rig.reference import reference_path


def test_thesis_lqr_runs_5s_without_trip(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["run-experiment", "--rig", "virtual", "--lqr", "--Q", "diag(150,1,1,3)",
               "--R", "1", "--target-deg", "80", "--t-end", "5", "--out", str(out), "--json"])  # fmt: skip
    assert rc == 0
    r = json.loads(capsys.readouterr().out)
    assert r["trip"] is None
    assert set(["rise_time", "settling_time", "overshoot_pct", "steady_state_error_pct",
                "max_deflection_deg", "peak_voltage"]) <= set(r)  # fmt: skip
    assert r["peak_voltage"] == pytest.approx(10.0)  # the ~17 V request is clamped
    assert r["n_clamped"] > 0
    df = pd.read_csv(out / "log.csv")
    assert len(df) == 5001
    assert pd.read_parquet(out / "log.parquet").shape == df.shape
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "completed" and meta["rig"] == "virtual"
    assert meta["controller"]["K"][0][0] == pytest.approx(12.247, rel=1e-3)
    assert "flexlink_version" in meta and "seed" in meta and "parameters" in meta
    assert abs(df["theta"].iloc[-1] - math.radians(80)) < math.radians(80) * 0.03


def test_free_vibration_rings_at_clamped_frequency(tmp_path, capsys):
    out = tmp_path / "fv"
    assert main(["run-experiment", "--free-vibration", "4", "--t-end", "2", "--out", str(out)]) == 0
    df = pd.read_csv(out / "log.csv")
    assert (df["encoder_counts"] == 0).all()
    assert df["alpha"].iloc[0] == pytest.approx(math.radians(4), abs=math.radians(0.3))


def test_out_dir_with_foreign_files_is_refused(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["run-experiment", "--voltage-step", "1", "--t-end", "0.1",
                 "--out", str(tmp_path)]) == 2  # fmt: skip
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_compare_closed_loop_json_and_plot(tmp_path, capsys):
    png = tmp_path / "c.png"
    assert main(["compare", reference_path("lqr"), "lumped", "--closed-loop", "--json",
                 "--plot", str(png)]) == 0  # fmt: skip
    r = json.loads(capsys.readouterr().out)
    assert r["mode"] == "closed-loop"
    assert set(r["metrics"]) == {"experiment", "model"}
    assert r["fit"]["theta_nrmse_pct"] > 80
    # the lumped model predicts the unclamped ~17 V kick and |alpha| ~ 12.6 deg (issue 4)
    assert r["metrics"]["model"]["peak_voltage"] == pytest.approx(17.1, rel=0.02)
    assert png.stat().st_size > 1000


def test_compare_open_loop_with_lqr_options(capsys):
    # issue 11: a log without a reference needs --target (the final angle is not a target)
    assert main(["compare", reference_path("voltage_step"), "lumped", "--json"]) == 2
    assert "--target" in capsys.readouterr().err
    assert main(["compare", reference_path("voltage_step"), "lumped", "--json",
                 "--target", "60"]) == 0  # fmt: skip
    r = json.loads(capsys.readouterr().out)
    assert r["mode"] == "open-loop" and "alpha_nrmse_pct" in r["fit"]
