"""CLI: flexlink design / step / montecarlo (JSON contracts)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg as sla

from flexlink.cli import main


def _run(capsys, argv, rc=0):
    code = main(argv)
    out = capsys.readouterr()
    assert code == rc, out.err
    return out


def test_design_lqr_json(capsys, refs):
    out = _run(
        capsys, ["design", "lumped", "--lqr", "--Q", "diag(150,1,1,3)", "--R", "1", "--json"]
    )
    d = json.loads(out.out)
    A, B = refs.lumped_AB()
    K = B.T @ sla.solve_continuous_are(A, B, np.diag([150.0, 1, 1, 3]), np.eye(1))
    assert np.allclose(d["K"], K, rtol=1e-8)
    assert d["controllable"] is True and d["observable"] is True
    assert d["states"] == ["theta", "alpha", "theta_dot", "alpha_dot"]
    ev = np.array([complex(*p) for p in d["closed_loop_eigenvalues"]])
    assert np.allclose(np.sort_complex(ev), np.sort_complex(np.linalg.eigvals(A - B @ K)))


def test_design_place_with_equals_and_complex(capsys):
    out = _run(capsys, ["design", "lumped", "--place=-10,-8+23j,-8-23j,-900", "--json"])
    d = json.loads(out.out)
    ev = np.sort_complex([complex(*p) for p in d["closed_loop_eigenvalues"]])
    assert np.allclose(ev, np.sort_complex([-10, -8 + 23j, -8 - 23j, -900]), rtol=1e-7)
    assert "-8+23j" in d["poles"]
    assert np.array(d["K"]).shape == (1, 4)


def test_design_auto_json_and_reuse_in_step(capsys, tmp_path):
    out = _run(capsys, ["design", "lumped", "--auto", "--json"])
    d = json.loads(out.out)
    assert np.array(d["K"]).shape == (1, 4)
    assert {"Q", "R", "specs"} <= set(d)
    assert d["specs"]["passed"] is True
    assert d["specs"]["table"]["settling_time"]["value"] <= 0.5
    f = tmp_path / "design.json"
    f.write_text(out.out)
    out2 = _run(capsys, ["step", "lumped", "--design", str(f), "--json"])
    s = json.loads(out2.out)
    assert s["settling_time"] == pytest.approx(d["metrics"]["settling_time"], abs=1e-3)
    assert abs(s["max_deflection_deg"]) <= 9.5 and s["peak_voltage"] <= 9.5


def test_step_thesis_lqr_reports_violations(capsys, tmp_path):
    png = tmp_path / "s.png"
    csv = tmp_path / "s.csv"
    out = _run(
        capsys,
        [
            "step",
            "lumped",
            "--lqr",
            "--Q",
            "diag(150,1,1,3)",
            "--R",
            "1",
            "--target-deg",
            "80",
            "--t-end",
            "5",
            "--json",
            "--plot",
            str(png),
            "--csv",
            str(csv),
        ],
    )
    d = json.loads(out.out)
    for k in (
        "rise_time",
        "settling_time",
        "overshoot_pct",
        "steady_state_error_pct",
        "max_deflection_deg",
        "peak_voltage",
        "specs",
    ):
        assert k in d
    assert d["max_deflection_deg"] == pytest.approx(-12.6, abs=0.1)
    assert d["peak_voltage"] == pytest.approx(17.1, abs=0.1)
    assert d["specs"]["table"]["max_deflection_deg"]["passed"] is False
    assert d["specs"]["table"]["peak_voltage"]["passed"] is False
    assert d["specs"]["passed"] is False
    assert png.stat().st_size > 1000
    assert csv.read_text().count("\n") >= 5001


def test_step_options_and_open_loop(capsys):
    out = _run(
        capsys,
        [
            "step",
            "lumped",
            "--lqr",
            "--Q",
            "diag(150,1,1,3)",
            "--vmax",
            "10",
            "--delay",
            "0.002",
            "--sample-rate",
            "1000",
            "--json",
        ],
    )
    d = json.loads(out.out)
    assert d["peak_voltage"] <= 10.0 + 1e-12
    out = _run(capsys, ["step", "lumped", "--voltage", "1", "--t-end", "1", "--json"])
    assert "settling_time" in json.loads(out.out)
    err = _run(capsys, ["step", "lumped"], rc=2)
    assert "controller" in err.err


def test_design_bad_input_exit_2(capsys):
    for argv, msg in [
        (["design", "lumped", "--lqr", "--Q", "diag(1,2)"], "4 x 4"),
        (["design", "lumped", "--place=-1,-2"], "poles given"),
        (["design", "lumped", "--place=-1,-2,-3,os"], "not a number"),
        (["design", "lumped", "--Q", "diag(1,1,1,1)"], "--lqr"),
        (["step", "lumped", "--design", "/nonexistent.json"], "no such file"),
    ]:
        err = _run(capsys, argv, rc=2)
        assert msg in err.err, err.err
        assert "Traceback" not in err.err


def test_montecarlo_json(capsys):
    out = _run(
        capsys,
        [
            "montecarlo",
            "lumped",
            "--lqr",
            "--Q",
            "diag(150,1,1,3)",
            "--n",
            "30",
            "--perturb",
            "0.3",
            "--seed",
            "1",
            "--params",
            "Ks,Js",
            "--json",
        ],
    )
    d = json.loads(out.out)
    assert d["n"] == 30
    for k in ("settling_time", "max_deflection_deg", "peak_voltage"):
        assert set(d[k]) >= {"mean", "min", "p5", "p50", "p95", "max"}
    assert 0.0 <= d["fraction_meeting_specs"] <= 1.0
    err = _run(
        capsys,
        ["montecarlo", "lumped", "--lqr", "--n", "3", "--scheduler", "tcp://127.0.0.1:1"],
        rc=2,
    )
    assert "dask" in err.err
