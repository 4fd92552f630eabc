"""The ``arm`` model: equivalence with ``beam``, linearisation, energy, CLI, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexlink.cli import main
from flexlink.errors import ParameterError
from flexlink.models.arm_sim import integrate
from flexlink.models.registry import load_model


def _fd_jacobian(sysm, x0, u0, h=1e-6):
    J = np.zeros((x0.size, x0.size))
    for j in range(x0.size):
        xp, xm = x0.copy(), x0.copy()
        xp[j] += h
        xm[j] -= h
        J[:, j] = (sysm.rhs(0.0, xp, u0) - sysm.rhs(0.0, xm, u0)) / (2 * h)
    return J


def _tf_exact(lin, outs: list[int], s: complex, dps: int = 30) -> np.ndarray:
    """``C (sI - A)^-1 B`` of the double-precision matrices, solved in 30-digit arithmetic.

    A dense double solve of ``sI - A`` loses up to ~1e-9 here (``sI - A`` has condition
    numbers of 1e7 ... 1e18: the momentum/velocity states are scaled ~1e9 apart and the top
    FE mode is at 3e4 rad/s), which would hide the models' own agreement (docs/arm.md).
    """
    import mpmath as mp

    d = lin.dense() if hasattr(lin, "dense") else lin
    A, B, C = (np.asarray(getattr(d, k)) for k in "ABC")
    with mp.workdps(dps):
        S = mp.eye(A.shape[0]) * mp.mpc(s) - mp.matrix(A.tolist())
        x = mp.lu_solve(S, mp.matrix(B[:, 0].tolist()))
        return np.array([complex(mp.fsum(C[r, k] * x[k] for k in range(A.shape[0]))) for r in outs])


@pytest.mark.parametrize("theory", ["euler-bernoulli", "rayleigh", "timoshenko"])
def test_one_link_arm_equals_beam(theory):
    # beam's default: the Table 3.1 link on the SRV02 with voltage drive (La = 0); beam is
    # the bond-graph assembly in absolute coordinates (momenta and hub-frame-free w), arm
    # the floating frame (relative w, velocities): different states, same physics
    arm = load_model("arm", {"params": "thesis", "N": 8, "theory": theory}).linearize()
    beam = load_model("beam", {"N": 8, "theory": theory}).linearize()
    ea = np.sort_complex(np.linalg.eigvals(np.asarray(arm.A)))
    eb = np.sort_complex(np.linalg.eigvals(np.asarray(beam.dense().A)))
    # every natural frequency to 1e-9 relative (measured: 2.5e-11 worst); the rigid-body
    # pole is 0 in arm and up to 7e-11 in beam (absolute)
    big = np.abs(eb) > 1e-6
    assert np.all(np.abs(ea[~big]) < 1e-9) and np.count_nonzero(~big) == 1
    np.testing.assert_allclose(ea[big], eb[big], rtol=1e-9, atol=0)
    ia, ib = arm.outputs.index("theta_1"), beam.outputs.index("theta")
    ja, jb = arm.outputs.index("alpha_1"), beam.outputs.index("alpha")
    # the transfer functions of the two state-space models to 1e-9 (measured: 5.7e-10
    # worst, timoshenko at 0.3 rad/s, next to beam's slightly non-zero rigid pole)
    for w in (0.3, 3.0, 30.0, 300.0):
        ga = _tf_exact(arm, [ia, ja], 1j * w)
        gb = _tf_exact(beam, [ib, jb], 1j * w)
        assert np.all(np.abs(ga - gb) <= 1e-9 * np.abs(gb)), (w, np.abs(ga - gb) / np.abs(gb))


@pytest.mark.parametrize(
    "sets",
    [
        {},
        {"q_1": "0.3", "q_2": "1.2", "joint_1": "free"},
        {"n_links": 3, "q_2": "-0.7", "q_3": "2.0", "N": 3, "joint_2": "locked"},
        {"q_2": "0.9", "discretisation": "assumed-modes", "n_modes": 3},
        {"params": "2dsfl", "q_2": "0.5", "La": "1e-3", "drive": "voltage"},
    ],
)
def test_linearisation_equals_finite_difference_jacobian(sets):
    model = load_model("arm", sets)
    lin = model.linearize()
    s = model.system
    op = lin.meta["operating_point"]
    J = _fd_jacobian(s, np.array(op["x0"]), np.array(op["u0"]))
    A = np.asarray(lin.A)
    assert np.max(np.abs(J - A)) <= 1e-6 * np.max(np.abs(A))
    # input matrix by differences in u
    x0, u0 = np.array(op["x0"]), np.array(op["u0"])
    for j in range(len(u0)):
        up, um = u0.copy(), u0.copy()
        up[j] += 1e-4
        um[j] -= 1e-4
        col = (s.rhs(0, x0, up) - s.rhs(0, x0, um)) / 2e-4
        np.testing.assert_allclose(col, np.asarray(lin.B)[:, j], atol=1e-6 * np.abs(col).max())


def test_vertical_plane_pose_is_an_equilibrium_with_holding_torques():
    # De Luca's links (EI = 1) would sag by ~1.5 rad under gravity: a stiffer pair
    model = load_model("arm", {"plane": "vertical", "q_1": "0.4", "q_2": "-0.8", "EI": 100})
    op = model.linearize().meta["operating_point"]
    assert op["equilibrium"]
    # holding torques support the arm's weight: joint 1 carries more than joint 2
    tau1, tau2 = op["u0"]
    assert tau1 > tau2 > 0
    # the rigid-arm estimate of joint 1's torque: links, elbow and payload masses
    g, c1, c12 = 9.81, np.cos(0.4), np.cos(-0.4)
    rigid = g * (0.1 * 0.25 * c1 + 1.0 * 0.5 * c1 + 0.1 * (0.5 * c1 + 0.25 * c12))
    rigid += g * 0.1 * (0.5 * c1 + 0.5 * c12)
    assert abs(tau1 - rigid) < 0.05 * rigid  # the links sag a little


@pytest.mark.parametrize(
    "sets",
    [
        {"q_2": "0.5"},
        # vertical: swinging about the hanging pose (a fast swing through the top has an
        # O(h^2) energy error of ~1e-5 at h = 1e-3; docs/arm.md)
        {"q_1": str(-np.pi / 2), "plane": "vertical", "EI": 10},
    ],
)
def test_free_undamped_motion_conserves_energy(sets):
    model = load_model("arm", {"joint": "free", "N": 2, **sets})
    s = model.system
    t = np.arange(0.0, 10.0 + 1e-9, 1e-3)
    x0 = s.initial_state({"dtheta_1": 1.0, "dtheta_2": -2.0})
    res = integrate(s, t, np.zeros((t.size, 0)), x0)
    assert res.message is None
    E = np.array([s.energy(x) for x in res.x[::50]])
    assert np.max(np.abs(E - E[0])) <= 1e-6 * abs(E[0])


def test_simulate_cli_json_and_bad_input(capsys, tmp_path):
    rc = main(
        [
            "simulate",
            "arm",
            "--set",
            "N=2",
            "--input",
            "tau_1=0.5*window(t, 0, 0.1) - 0.5*window(t, 0.1, 0.2)",
            "--t-end",
            "0.3",
            "--dt",
            "0.01",
            "--out",
            str(tmp_path / "r.csv"),
            "--json",
        ]
    )
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) >= {"t", "outputs", "energy"}
    assert len(data["t"]) == 31 and len(data["energy"]) == 31
    assert set(data["outputs"]) >= {"theta_1", "theta_2", "w_tip_1", "alpha_2", "x_tip", "y_tip"}
    assert data["outputs"]["theta_1"][-1] > 0  # positive torque turns counter-clockwise
    assert data["outputs"]["x_tip"][0] == pytest.approx(1.0)
    import pandas as pd

    df = pd.read_csv(tmp_path / "r.csv")
    assert list(df.columns[:3]) == ["t", "theta_1", "theta_2"] and len(df) == 31
    for argv, word in [
        (["--set", "joint_2=locked", "--input", "tau_2=1"], "tau_2"),
        (["--set", "joint_1=free", "--input", "tau_1=1"], "tau_1"),
        (["--input", "tau_3=1"], "tau_3"),
        (["--x0", "theta_4=1"], "theta_4"),
        (["--set", "q_3=0.1"], "q_3"),
        (["--set", "L_1=0"], "L_1"),
        (["--set", "EI_2=-1"], "EI_2"),
        (["--set", "rhoA=0"], "rhoA"),
        (["--set", "m_hub_2=-1"], "m_hub_2"),
        (["--set", "EI_1=1", "--set", "thickness_1=0.002"], "thickness_1"),
        (["--input", "tau_1=sin(u)"], "u"),
    ]:
        rc = main(["simulate", "arm", *argv, "--t-end", "0.1", "--dt", "0.01"])
        err = capsys.readouterr().err
        assert rc == 2 and word in err and "Traceback" not in err, (argv, err)


def test_simulate_linear_model_is_exact_zoh(capsys):
    rc = main(
        [
            "simulate",
            "lumped",
            "--input",
            "V=step(t, 0.05)",
            "--t-end",
            "0.2",
            "--dt",
            "0.01",
            "--json",
        ]
    )
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["energy"] is None
    lin = load_model("lumped").linearize()
    from scipy.signal import cont2discrete

    A, B, C = (np.asarray(lin.dense().__dict__[k]) for k in "ABC")
    Ad, Bd, *_ = cont2discrete((A, B, C, np.zeros((C.shape[0], 1))), 0.01, method="zoh")
    x = np.zeros(A.shape[0])
    th = []
    for k in range(21):
        th.append((C @ x)[lin.outputs.index("theta")])
        x = Ad @ x + Bd[:, 0] * (1.0 if k * 0.01 >= 0.05 else 0.0)
    np.testing.assert_allclose(data["outputs"]["theta"], th, rtol=1e-9, atol=1e-12)


def test_blow_up_stops_with_message_and_keeps_results():
    s = load_model("arm", {"N": 2}).system
    t = np.arange(0.0, 0.05 + 1e-12, 0.01)
    u = np.zeros((t.size, 2))
    u[3:, 0] = np.inf  # a non-finite torque from t = 0.03
    res = integrate(s, t, u, s.initial_state())
    assert res.message is not None and "t = 0.03" in res.message
    assert res.x.shape[0] == 4 and np.all(np.isfinite(res.x))


def test_modes_and_linearize_cli_shapes(capsys):
    assert main(["modes", "arm", "--set", "joint_1=free", "--set", "N=3", "--json"]) == 0
    modes = json.loads(capsys.readouterr().out)["modes"]
    assert modes[0]["omega_n"] == 0.0 and set(modes[0]) == {"omega_n", "zeta", "eigenvalue"}
    assert main(["linearize", "arm", "--set", "n_links=3", "--set", "N=2", "--json"]) == 0
    lin = json.loads(capsys.readouterr().out)
    assert lin["inputs"] == ["tau_1", "tau_2", "tau_3"]
    assert "theta_3" in lin["outputs"] and "x_tip" in lin["outputs"]


def test_parameter_resolution_rules():
    cfg = load_model("arm", {"params": "2dsfl"}).cfg
    assert cfg.links[0].EI == pytest.approx(39.957193021017844 * 0.202 / 3)
    assert cfg.joints[0].drive == "current" and cfg.joints[1].Kg == 50
    # a suffix wins over the plain name, the user's form over the set's
    cfg = load_model("arm", {"joint": "free", "joint_2": "locked", "width_2": 0.02}).cfg
    assert [j.joint for j in cfg.joints] == ["free", "locked"]
    assert cfg.links[1].form == "geometry" and cfg.links[0].form == "section"
    with pytest.raises(ParameterError, match="n_links_2"):
        load_model("arm", {"n_links_2": 1})
    with pytest.raises(ParameterError, match="rhoI_1"):
        load_model("arm", {"theory": "rayleigh"})


def test_link_inertia_by_hand_and_against_the_labs_J12():
    from flexlink.models.registry import load_model

    m = load_model("arm", {"params": "deluca"})
    L, rhoA, Jr, mh, mp, Jp = 0.5, 0.2, 0.1, 1.0, 0.1, 5e-4
    # link 2 about joint 2: the rod plus the payload (joint 2's rotor excluded)
    assert m.link_inertia(2) == pytest.approx(rhoA * L**3 / 3 + mp * L**2 + Jp, rel=1e-12)
    # link 1 about joint 1: rod 1, elbow hub and rotor at L, rod 2 by parallel axes, payload
    rod2 = rhoA * L * ((1.5 * L) ** 2 + L**2 / 12)
    hand = rhoA * L**3 / 3 + mh * L**2 + Jr + rod2 + mp * (2 * L) ** 2 + Jp
    assert m.link_inertia(1) == pytest.approx(hand, rel=1e-12)
    # the 2dsfl set's masses were derived from the lab's inertias (docs/arm.md): its J about
    # joint 1 must give back the lab's setup variable J12 = 0.17043427 kg m^2 (the file)
    assert load_model("arm", {"params": "2dsfl"}).link_inertia(1) == pytest.approx(
        0.17043427, rel=1e-6
    )
    with pytest.raises(ValueError, match="link 3 does not exist"):
        m.link_inertia(3)
