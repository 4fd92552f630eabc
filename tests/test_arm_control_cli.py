"""``flexlink design arm`` / ``flexlink step arm``: MIMO LQR and joint PD from the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexlink.cli import main
from flexlink.control.arm import parse_joint_targets
from flexlink.errors import DesignError

# as tests/test_arm_control.py: De Luca's arm, 2 elements per link, damping, elbow stator
SETS = ["--set", "N=2", "--set", "zeta=0.02", "--set", "J_stator_2=0.01"]
TARGETS = ["--target", "theta_1=30deg", "--target", "theta_2=-20deg"]


def _json(capsys, argv, rc=0):
    assert main(argv) == rc
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def lqr_step():
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["step", "arm", "--lqr", *SETS, *TARGETS, "--t-end", "4", "--json"])
    assert rc == 0
    return json.loads(buf.getvalue())


def test_step_lqr_reaches_both_targets_on_the_nonlinear_arm(lqr_step):
    out = lqr_step
    assert out["simulation"] == "nonlinear" and out["message"] is None
    assert set(out["outputs"]) == {"theta_1", "theta_2"}
    assert set(out["links"]) == {"alpha_1", "alpha_2"}
    assert set(out["inputs"]) == {"tau_1", "tau_2"}
    for name, deg in (("theta_1", 30.0), ("theta_2", -20.0)):
        m = out["outputs"][name]
        # the LQR is designed about the target equilibrium: it holds the joint there
        assert abs(np.rad2deg(m["final_value"]) - deg) < 0.01 * abs(deg)
        assert m["target_deg"] == pytest.approx(deg)
        assert set(m["specs"]["table"]) == {
            "settling_time",
            "overshoot_pct",
            "steady_state_error_pct",
            "max_deflection_deg",
        }  # fmt: skip  (torque drive: Table 5.1's voltage limit does not apply)


def test_step_applies_table_5_1_per_link(lqr_step):
    out = lqr_step
    for k in (1, 2):
        link = out["links"][f"alpha_{k}"]
        assert link["limit_deg"] == 10.0
        assert link["passed"] == (abs(link["max_deflection_deg"]) <= 10.0)
        # joint k's row reads link k's deflection
        row = out["outputs"][f"theta_{k}"]["specs"]["table"]["max_deflection_deg"]
        assert row["value"] == pytest.approx(link["max_deflection_deg"])
    expect = all(m["specs"]["passed"] for m in out["outputs"].values()) and all(
        a["passed"] for a in out["links"].values()
    )
    assert out["passed"] == expect
    # torque drives: the set gives no limit, so the input row is reported, not judged
    assert all(u["limit"] is None and u["unit"] == "N m" for u in out["inputs"].values())


def test_step_pid_is_the_joint_pd_baseline(capsys):
    out = _json(capsys, ["step", "arm", "--pid", *SETS, *TARGETS, "--t-end", "1", "--json"])
    assert out["kind"] == "pd" and out["message"] is None
    # a joint PD on each joint's own angle moves both joints towards their targets
    for name, deg in (("theta_1", 30.0), ("theta_2", -20.0)):
        assert 0 < np.rad2deg(out["outputs"][name]["final_value"]) / deg < 1.0


def test_design_lqr_gives_a_stable_mimo_gain(capsys):
    d = _json(capsys, ["design", "arm", "--lqr", *SETS, *TARGETS, "--json"])
    assert d["stable"] is True
    assert np.shape(d["K"]) == (2, len(d["states"]))
    assert d["inputs"] == ["tau_1", "tau_2"]
    # continuous equivalents of the discrete poles are all in the left half plane
    assert max(re for re, _ in d["closed_loop_eigenvalues"]) < 0


@pytest.mark.parametrize(
    "argv,word",
    [
        (["step", "arm", "--lqr", "--target", "theta_1=30"], "give the unit"),
        (["step", "arm", "--lqr", "--target", "theta_3=30deg"], "theta_3"),
        (["step", "arm", "--place=-1,-2", "--target", "theta_1=30deg"], "--place"),
        (["step", "arm", "--target", "theta_1=30deg"], "--lqr or --pid"),
        (["step", "lumped", "--lqr", "--target", "theta_1=30deg"], "for the arm model"),
    ],
)
def test_bad_arm_options_exit_2(argv, word, capsys):
    assert main(argv) == 2
    assert word in capsys.readouterr().err


def test_parse_joint_targets():
    assert parse_joint_targets(["theta_2=-0.5rad"]) == {"theta_2": -0.5}
    assert parse_joint_targets(["theta_1=90deg"])["theta_1"] == pytest.approx(np.pi / 2)
    with pytest.raises(DesignError, match="twice"):
        parse_joint_targets(["theta_1=1deg", "theta_1=2deg"])


def test_without_joint_targets_step_arm_keeps_its_single_loop_shape(capsys):
    # the existing contract: step arm --lqr (no --target theta_k=...) is the generic
    # single-loop step on the linearisation, with the single-link JSON keys
    out = _json(capsys, ["step", "arm", "--lqr", *SETS, "--t-end", "1", "--json"])
    assert "settling_time" in out and "outputs" not in out


def test_design_joint_targets_are_for_the_arm(capsys):
    assert main(["design", "lumped", "--lqr", "--target", "theta_1=1deg"]) == 2
    assert "for the arm model" in capsys.readouterr().err


def test_design_pid_checks_the_sampled_loop_on_the_full_linearisation(capsys):
    """De Luca's arm as published: the joint PD's sampled loop is unstable on the full
    linearisation (link 1's bare tip rotation), said before any run (exit 1); with the
    elbow stator inertia it is stable (exit 0)."""
    d = _json(capsys, ["design", "arm", "--pid", *TARGETS, "--json"], rc=1)
    full = d["full_linearisation"]
    assert full["stable"] is False and full["max_abs_z"] > 1.1
    assert full["worst_pole_s"][0] > 0 and full["worst_pole_s"][1] <= np.pi / d["dt"] + 1e-9
    assert main(["design", "arm", "--pid", *TARGETS]) == 1
    assert "UNSTABLE on the full linearisation" in capsys.readouterr().out
    d = _json(capsys, ["design", "arm", "--pid", *SETS, *TARGETS, "--json"])
    assert d["full_linearisation"]["stable"] is True


def test_design_pid_on_rigid_links_needs_gains(capsys):
    rigid = ["--set", "n_links=1", "--set", "rigid=true", "--target", "theta_1=30deg"]
    assert main(["design", "arm", "--pid", *rigid]) == 2
    assert "give Kp and Kd (--kp, --kd)" in capsys.readouterr().err
    d = _json(capsys, ["design", "arm", "--pid", *rigid, "--kp", "4", "--kd", "1", "--json"])
    assert d["Kp"] == [4.0] and d["omega_c"] is None and d["full_linearisation"]["stable"]


def test_bench_says_which_run_blew_up_instead_of_printing_its_numbers(capsys):
    argv = ["bench-controllers", "arm", "--only", "pd", "--no-perturb", "--t-end", "0.1"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("joint PD"))
    assert "blew up at t = 0.0" in line and "e+" not in line
