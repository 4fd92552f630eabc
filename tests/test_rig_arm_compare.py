"""The lab's 2DSFL LQR run replayed through the *nonlinear* arm (issue 10 item 7):
``compare LOG arm --profile 2dsfl --set params=2dsfl --closed-loop`` closes the lab's gains
around ``models/arm_sim.py`` by default (``--replay linear``: the linearised arm)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import flexlink
from flexlink.cli import main
from flexlink.models.registry import load_model
from flexlink.rig import compare as cmp
from flexlink.rig.io import RigLog, load_log

LAB = Path(flexlink.__file__).parent / "rig" / "data" / "2dsfl" / "lqr_full_10deg.mat"


@pytest.fixture(scope="module")
def first_12s():
    """The log's first 12 s: joint 1's first ±25 deg steps and joint 2's first ±10 deg."""
    lab = load_log(str(LAB), profile="2dsfl")
    n = int(round(12.0 / lab.dt))
    cols = {k: v[:n] for k, v in lab.columns.items()}
    return RigLog(columns=cols, source="lqr_full_10deg.mat[0:12 s]", meta=lab.meta)


@pytest.fixture(scope="module")
def arm4():
    return load_model("arm", {"params": "2dsfl", "N": 4})


def test_nonlinear_replay_tracks_the_measured_log(first_12s, arm4):
    """The measured log is the reference: with the lab's gains the nonlinear arm follows the
    measured joint angles (fits measured on this slice: theta_1 96.2 %, theta_2 88.1 %)
    and lies within a degree of the linearised replay (the motion is +-25 deg)."""
    lin = arm4.linearize().dense()
    ctl = first_12s.meta["controller"]
    nl = cmp.compare_log(first_12s, lin, controller=ctl, nonlinear=arm4.system)
    li = cmp.compare_log(first_12s, lin, controller=ctl)
    assert nl["replay"] == "nonlinear" and li["replay"] == "linear"
    assert set(nl["fit"]) == {"theta_1", "theta_2", "alpha_1", "alpha_2"}
    assert nl["fit"]["theta_1"] > 90.0 and nl["fit"]["theta_2"] > 75.0
    for k in (1, 2):
        d = np.max(np.abs(nl["_sim"][f"theta_{k}"] - li["_sim"][f"theta_{k}"]))
        assert d < math.radians(1.0)
    # not the same computation: the coupling the linearisation drops shows in theta_2
    assert np.max(np.abs(nl["_sim"]["theta_2"] - li["_sim"]["theta_2"])) > math.radians(0.1)


def test_cli_default_is_the_nonlinear_arm(monkeypatch, capsys):
    seen = {}
    real = cmp.compare_log

    def spy(log, lin, **kw):
        seen["nonlinear"] = kw.get("nonlinear")
        n = int(round(2.0 / log.dt))
        short = RigLog(columns={k: v[:n] for k, v in log.columns.items()}, source=log.source,
                       meta=log.meta)  # fmt: skip
        return real(short, lin, **kw)

    monkeypatch.setattr(cmp, "compare_log", spy)
    rc = main(["compare", str(LAB), "arm", "--profile", "2dsfl", "--set", "params=2dsfl",
               "--set", "N=2", "--closed-loop", "--json"])  # fmt: skip
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["replay"] == "nonlinear" and seen["nonlinear"] is not None
    assert set(out["fit"]) == {"theta_1", "theta_2", "alpha_1", "alpha_2"}


def test_replay_nonlinear_refused_for_a_linear_model(capsys):
    rc = main(["compare", str(LAB), "lumped", "--profile", "2dsfl", "--closed-loop",
               "--replay", "nonlinear", "--json"])  # fmt: skip
    assert rc == 2
    assert "--replay" in capsys.readouterr().err
