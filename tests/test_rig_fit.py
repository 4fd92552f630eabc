"""``flexlink fit``: model parameters fitted to a closed-loop multi-joint log (rig/fit.py).

- Recovery: a log made by the *nonlinear* arm (``arm_sim.integrate``, another code path
  than the fit's linear replay) with hand-chosen parameters (EI_1 x 0.8, kt_2 x 1.25);
  the fit from the nominal values finds them to the linearisation's error.
- The fit's replay equals ``compare``'s per-sample loop (an independent implementation).
- The real 2DSFL log: the fit raises the deflection fits; a parameter that cannot explain
  the data is rejected with a named reason (exit 3); bad input is named (exit 2).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import flexlink
from flexlink.cli import main
from flexlink.errors import DataError, ParameterError
from flexlink.models.arm_params import TWO_DSFL
from flexlink.models.registry import load_model
from flexlink.rig import compare as cmp
from flexlink.rig.fit import _Replay, fit_replay, parse_free
from flexlink.rig.io import RigLog, load_log

LAB = Path(flexlink.__file__).parent / "rig" / "data" / "2dsfl" / "lqr_full_10deg.mat"
SETS = {"params": "2dsfl", "N": 2}


@pytest.fixture(scope="module")
def lab():
    return load_log(str(LAB), profile="2dsfl")


@pytest.fixture(scope="module")
def first_12s(lab):
    n = int(round(12.0 / lab.dt))
    cols = {k: v[:n] for k, v in lab.columns.items()}
    return RigLog(columns=cols, source="lqr_full_10deg.mat[0:12 s]", meta=lab.meta)


@pytest.fixture(scope="module")
def synthetic(first_12s):
    """The lab's references and gains on a nonlinear arm with EI_1 x 0.8, kt_2 x 1.25."""
    truth = dict(SETS, EI_1=0.8 * TWO_DSFL["EI_1"], kt_2=1.25 * TWO_DSFL["kt_2"])
    m = load_model("arm", truth)
    lin = m.linearize().dense()
    x0, _ = cmp.initial_state(lin, first_12s)
    ctl = first_12s.meta["controller"]
    out = cmp._replay_profile_nonlinear(m.system, lin, first_12s, ctl, x0, None)
    cols = {k: v for k, v in first_12s.columns.items() if not k.startswith("d")}
    for k in (1, 2):
        cols[f"theta_{k}"], cols[f"alpha_{k}"] = out[f"theta_{k}"], out[f"alpha_{k}"]
    return RigLog(columns=cols, source="synthetic", meta=first_12s.meta)


def test_fit_recovers_the_parameters_of_a_nonlinear_arm(synthetic):
    r = fit_replay(synthetic, "arm", SETS, ["EI_1", "kt_2"], starts=1)
    assert r.ok, r.reasons
    assert abs(r.free["EI_1"]["ratio"] - 0.8) < 0.03 * 0.8
    assert abs(r.free["kt_2"]["ratio"] - 1.25) < 0.03 * 1.25
    assert min(r.fit_after.values()) > 95.0 > min(r.fit_before.values())


def test_fit_replay_equals_compares_loop(first_12s):
    """At the start values (every gauge scale 1) the fit's blocked replay is compare's
    per-sample closed loop."""
    lin = load_model("arm", SETS).linearize().dense()
    x0, _ = cmp.initial_state(lin, first_12s)
    ref = cmp._replay_profile_controller(lin, first_12s, first_12s.meta["controller"], x0, None)
    got = _Replay(first_12s, "arm", SETS).run({"sg_1": 1.0}, len(first_12s.t))
    for s in ("theta_1", "alpha_1", "theta_2", "alpha_2"):
        np.testing.assert_allclose(got[s], ref[s], rtol=0, atol=1e-10 * np.abs(ref[s]).max())


def test_fit_on_the_lab_log_raises_the_deflection_fits(lab):
    r = fit_replay(lab, "arm", SETS, ["EI_1", "EI_2", "kt_1", "kt_2", "sg_1", "sg_2"],
                   starts=1, t_end=40.0)  # fmt: skip
    assert r.ok, r.reasons
    for s in ("alpha_1", "alpha_2"):
        assert r.fit_after[s] > r.fit_before[s] + 20.0
    assert r.cost_after < 0.5 * r.cost_before
    assert r.window[1] == pytest.approx(40.0, abs=lab.dt)


def test_a_parameter_that_cannot_explain_the_log_is_rejected(lab, capsys):
    """The hub friction of joint 1 alone cannot make the model's deflections the lab's:
    the fit says so (exit 3, named) and prints no parameter table."""
    argv = ["fit", str(LAB), "arm", "--profile", "2dsfl", "--set", "params=2dsfl",
            "--set", "N=2", "--free", "b_1", "--starts", "1", "--t-end", "20"]  # fmt: skip
    assert main(argv) == 3
    out = capsys.readouterr().out
    assert "not a valid fit" in out and "fit_below_min: alpha_1" in out
    assert "parameter " not in out
    assert main([*argv, "--json"]) == 3
    d = json.loads(capsys.readouterr().out)
    assert d["ok"] is False and d["parameters"] is None
    assert d["reasons"][0].startswith("fit_below_min")
    assert set(d["best_attempt"]) == {"b_1"}
    assert set(d["fit_after"]) == {"theta_1", "alpha_1", "theta_2", "alpha_2"}


def test_fit_cli_json_shape(capsys):
    argv = ["fit", str(LAB), "arm", "--profile", "2dsfl", "--set", "params=2dsfl",
            "--set", "N=2", "--free", "EI_1", "--free", "sg_1=1.5", "--bound", "sg_1=0.5:4",
            "--starts", "1", "--t-end", "20", "--min-fit", "0", "--json"]  # fmt: skip
    rc = main(argv)
    d = json.loads(capsys.readouterr().out)
    assert rc == (0 if d["ok"] else 3)
    p = d["best_attempt"]["sg_1"]
    assert (
        p["start"] == 1.5 and p["lower"] == pytest.approx(0.5) and p["upper"] == pytest.approx(4.0)
    )
    assert {"value", "ratio", "relative_std"} <= set(p)
    assert set(d) >= {"model", "ok", "reasons", "parameters", "fit_before", "fit_after",
                      "cost_before", "cost_after", "window_s", "starts", "nfev",
                      "correlation_max"}  # fmt: skip


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--free", "EI_9"], "'EI_9' is not a parameter of 'arm'"),
        (["--free", "J_stator_2"], "needs a start value > 0 (--free J_stator_2=VALUE)"),
        (["--free", "EI_1", "--bound", "EI_1=5"], "--bound 'EI_1=5': write NAME=LOWER:UPPER"),
        (["--free", "EI_1", "--bound", "EI_1=3:5"], "outside its bounds"),
        (["--free", "EI_1", "--free", "EI_1"], "--free EI_1: given twice"),
        ([], "name at least one free parameter"),
    ],
)
def test_fit_bad_input_is_named(capsys, extra, message):
    argv = ["fit", str(LAB), "arm", "--profile", "2dsfl", "--set", "params=2dsfl", *extra]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_fit_needs_a_multi_joint_log_with_its_controller(first_12s):
    single = first_12s.joint(1)
    with pytest.raises(DataError, match="multi-joint log") as info:
        fit_replay(single, "arm", SETS, ["EI_1"])
    assert isinstance(info.value, ValueError)
    bare = RigLog(columns=first_12s.columns, source="no gains", meta={})
    with pytest.raises(Exception, match="no per-joint gains"):
        fit_replay(bare, "arm", SETS, ["EI_1"])


def test_parse_free():
    assert parse_free(["EI_1", "sg_2=1.2"]) == {"EI_1": None, "sg_2": 1.2}
    with pytest.raises(ParameterError, match="not a number"):
        parse_free(["EI_1=x"])


def test_parameters_that_enter_only_as_a_product_are_unidentifiable(first_12s):
    """The output torque is kt_1 Kg_1 i_1: the two cannot be told apart (a singular
    Jacobian), whatever the fit achieves."""
    r = fit_replay(first_12s, "arm", SETS, ["kt_1", "Kg_1"], starts=1, min_fit=0.0)
    assert not r.ok
    assert r.reasons == [
        "unidentifiable: kt_1, Kg_1 change together without changing the fit (singular Jacobian)"
    ]
    assert r.free["kt_1"]["ratio"] == pytest.approx(r.free["Kg_1"]["ratio"], rel=1e-3)
    assert np.isinf(r.free["kt_1"]["relative_std"])


def test_alpha_filter_reproduces_the_documented_filtered_fits(lab):
    """The logged deflections lag the model's by the file's own low-pass (wcfa = 12.57
    rad/s, zetaf = 0.9): passing the model's alpha_k through it gave 66.3 % and 39.0 %
    (docs/rig.md, measured by another script); the fit's filter gives the same before
    any fitting, and fitting EI_2 then raises alpha_2 while the angles stay."""
    r = fit_replay(lab, "arm", SETS, ["EI_2"], starts=1, alpha_filter=(12.57, 0.9))
    assert r.fit_before["alpha_1"] == pytest.approx(66.3, abs=0.05)
    assert r.fit_before["alpha_2"] == pytest.approx(39.0, abs=0.05)
    assert r.ok, r.reasons
    assert r.fit_after["alpha_2"] > r.fit_before["alpha_2"] + 15.0
    for s in ("theta_1", "theta_2"):
        assert r.fit_after[s] > r.fit_before[s] - 1.0
    assert r.to_dict()["alpha_filter"] == [12.57, 0.9]


def test_alpha_filter_option_is_checked(capsys):
    argv = ["fit", str(LAB), "arm", "--profile", "2dsfl", "--free", "EI_2"]
    assert main([*argv, "--alpha-filter", "12.57"]) == 2
    assert "write WC:ZETA" in capsys.readouterr().err
    assert main([*argv, "--alpha-filter=-1:0.9"]) == 2
    assert "wc > 0 and zeta > 0" in capsys.readouterr().err


def test_filter_in_the_loop_tends_to_the_plain_replay(first_12s):
    """With the filter in the loop (the controller reads the filtered deflections) the
    replay differs from the plain one by the filter's delay 2 zeta / wc: the difference
    falls in proportion to 1/wc (to 5 %) and is below 1e-3 of the peak at 20,000 rad/s."""
    n = len(first_12s.t)
    plain = _Replay(first_12s, "arm", SETS).run({}, n)

    def diff(wc):
        f = _Replay(first_12s, "arm", SETS, (wc, 0.9), True).run({}, n)
        return {s: np.abs(f[s] - plain[s]).max() / np.abs(plain[s]).max() for s in plain}

    d5, d20 = diff(5000.0), diff(20000.0)
    for s in plain:
        assert d20[s] < 1e-3
        assert d5[s] / d20[s] == pytest.approx(4.0, rel=0.05)


def test_filter_in_the_loop_fits_the_lab_log_better(lab, capsys):
    """On the lab's log, link stiffnesses with the filter in the loop fit theta_1 and
    both deflections better than with the filter on the comparison only (theta_2 within
    a point: 88.0 against 88.4 % when measured)."""
    kw = {"starts": 1, "alpha_filter": (12.57, 0.9)}
    outside = fit_replay(lab, "arm", SETS, ["EI_1", "EI_2"], **kw)
    inside = fit_replay(lab, "arm", SETS, ["EI_1", "EI_2"], alpha_filter_in_loop=True, **kw)
    assert outside.ok and inside.ok
    for s in ("theta_1", "alpha_1", "alpha_2"):
        assert inside.fit_after[s] > outside.fit_after[s] + 1.0
    assert inside.fit_after["theta_2"] > outside.fit_after["theta_2"] - 1.0
    assert inside.to_dict()["alpha_filter_in_loop"] is True
    argv = [
        "fit",
        str(LAB),
        "arm",
        "--profile",
        "2dsfl",
        "--free",
        "EI_2",
        "--alpha-filter-in-loop",
    ]
    assert main(argv) == 2
    assert "needs the filter" in capsys.readouterr().err
