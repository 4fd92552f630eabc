"""The lab's 2DSFL LQR run replayed through ``arm`` (issue 10 item 7).

``flexlink compare lqr_full_10deg.mat arm --profile 2dsfl --set params=2dsfl --closed-loop``
closes the lab's recorded gains (K1, K2 on [theta, alpha, theta', alpha'] per stage,
current-commanded) around the linearised arm and feeds the measured reference signals.
"""

from __future__ import annotations

import copy
import json
import math

import pytest

from flexlink.cli import main
from flexlink.models.registry import load_model
from flexlink.rig.compare import ReplayDiverged, compare_log, nrmse_fit
from flexlink.rig.io import load_log


@pytest.fixture(scope="module")
def lab():
    from pathlib import Path

    import flexlink

    path = Path(flexlink.__file__).parent / "rig" / "data" / "2dsfl" / "lqr_full_10deg.mat"
    return load_log(str(path), profile="2dsfl")


@pytest.fixture(scope="module")
def lin():
    return load_model("arm", {"params": "2dsfl"}).linearize().dense()


@pytest.fixture(scope="module")
def replayed(lab, lin):
    return compare_log(lab, lin, controller=lab.meta["controller"])


def test_cli_prints_a_fit_per_joint_output(capsys):
    from pathlib import Path

    import flexlink

    path = Path(flexlink.__file__).parent / "rig" / "data" / "2dsfl" / "lqr_full_10deg.mat"
    # --replay linear keeps this fast; the default nonlinear replay: test_rig_arm_compare.py
    rc = main(["compare", str(path), "arm", "--profile", "2dsfl", "--set", "params=2dsfl",
               "--closed-loop", "--json", "--replay", "linear"])  # fmt: skip
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["fit"]) == {"theta_1", "theta_2", "alpha_1", "alpha_2"}
    assert all(math.isfinite(v) for v in out["fit"].values())
    assert out["mode"] == "closed-loop" and out["input_kind"] == "current"
    # the replay starts from the log's first sample (the lab's arm at rest, straight)
    assert out["initial_state"]["theta_1"] == 0.0


def test_the_lab_gains_track_on_the_arm(replayed):
    """Joint angles: the lab's gains make the arm track the measured square waves (±25°,
    ±10°); a model with the wrong current-to-torque gain, inertia or a wrong alpha sign
    would not. Fits measured: theta_1 96.6 %, theta_2 87.7 %; bounds well below."""
    fit = replayed["fit"]
    assert fit["theta_1"] > 90.0
    assert fit["theta_2"] > 75.0


def test_alpha_has_the_arms_sign_convention(lab, lin, replayed):
    """alpha_k = w_tip_k / L_k, positive on the side of increasing theta_k, matches the
    lab's strain-gauge angle: the simulated deflection predicts the measured one better
    than its mean (fit > 0; measured 15 % and 22 %), the negated one far worse, and the
    lab's gains with the alpha gains negated destabilise the arm."""
    sim = replayed["_sim"]
    for k in (1, 2):
        al = lab.col("alpha", k)
        assert replayed["fit"][f"alpha_{k}"] > 5.0
        assert nrmse_fit(al, -sim[f"alpha_{k}"]) < -20.0
    flipped = copy.deepcopy(lab.meta["controller"])
    for s in flipped["stages"]:
        s["K"] = [s["K"][0], -s["K"][1], s["K"][2], -s["K"][3]]
    # the flipped loop runs away: refused with a named reason, never scored
    with pytest.warns(RuntimeWarning), pytest.raises(ReplayDiverged, match="diverged"):
        compare_log(lab, lin, controller=flipped)
