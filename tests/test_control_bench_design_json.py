"""``flexlink design lumped --KIND --json`` for the sampled kinds: every key has a value or
is named in ``not_applicable``; the MPC's closed-loop eigenvalues are those of
python-control's discrete LQR with the same weights."""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest

from flexlink.cli import main


def _nulls(o, path=""):
    if o is None:
        yield path.lstrip(".")
    elif isinstance(o, dict):
        for k, v in o.items():
            yield from _nulls(v, f"{path}.{k}")
    elif isinstance(o, list):
        for i, v in enumerate(o):
            yield from _nulls(v, f"{path}[{i}]")


@pytest.mark.parametrize(
    "argv",
    [
        ["--pid", "--kp", "4", "--kd", "0.1", "--k-alpha", "-8"],
        ["--mpc", "--horizon", "20"],
        ["--hinf"],
        ["--smc"],
    ],  # fmt: skip
)
def test_every_null_is_documented(argv, capsys):
    rc = main(["design", "lumped", *argv, "--json"])
    assert rc in (0, 1)
    d = json.loads(capsys.readouterr().out)
    na = d["not_applicable"]
    missing = [p for p in _nulls(d) if p not in na]
    assert missing == []
    for k in ("K", "Q", "R", "closed_loop_eigenvalues", "poles", "log_weights"):
        assert k in d and (d[k] is not None or k in na)
    assert d["closed_loop_eigenvalues"]  # every kind has its linear loop


def test_mpc_closed_loop_eigenvalues_are_the_dlqr_loop(capsys):
    from flexlink.models.registry import load_model
    from flexlink.sim.linear import discretize

    assert main(["design", "lumped", "--mpc", "--horizon", "20", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    lin = load_model("lumped").linearize().dense()
    Q, R = np.asarray(d["Q"]), np.asarray(d["R"])
    Phi, G = (np.asarray(a) for a in discretize(np.asarray(lin.A), np.asarray(lin.B), 1e-3))
    K, _, E = control.dlqr(Phi, G, Q, R)
    np.testing.assert_allclose(np.asarray(d["K"]), K, rtol=1e-6, atol=1e-9)
    s = np.log(np.asarray(E, complex)) / 1e-3
    got = np.array([complex(a, b) for a, b in d["closed_loop_eigenvalues"]])
    np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(s), rtol=1e-6)
    assert math.isfinite(abs(got).max())
