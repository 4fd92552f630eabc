"""identify finds free-decay windows itself and never lies (issue 11).

References: synthetic damped sinusoids with chosen omega_n/zeta; on the real 2DSFL log the
README's values measured outside the project (link 1 about 12.3-12.7 rad/s, link 2 about
12.5-12.9 rad/s, zeta a few percent) and an estimate written here independently of the
fitter (Prony's linear prediction).
"""

import json
import math
import pathlib

import numpy as np
import pandas as pd
import pytest

from flexlink.cli import main
from flexlink.rig.identify import NotIdentifiable, identify_log, model_link_inertia
from flexlink.rig.io import load_log
from flexlink.rig.reference import reference_dir, reference_path

LQR = str(pathlib.Path(reference_dir()) / "2dsfl" / "lqr_full_10deg.mat")


def independent_estimate(t, y, dec=5):
    """omega_n, zeta by Prony's method: x[k] = a1 x[k-1] + a2 x[k-2] + c by linear least
    squares (decimated to 100 Hz), the poles from the roots (no nonlinear fit)."""
    x = np.asarray(y)[::dec]
    dt = (t[1] - t[0]) * dec
    A = np.column_stack([x[1:-1], x[:-2], np.ones(len(x) - 2)])
    (a1, a2, _), *_ = np.linalg.lstsq(A, x[2:], rcond=None)
    s = np.log(np.roots([1, -a1, -a2]).astype(complex)[0]) / dt
    return abs(s), -s.real / abs(s)


def _closed_loop_like(tmp_path, wn=12.5, zeta=0.02, grow=False, noise=2e-5, seed=0):
    """Hub moves, is held while the link rings down, moves again, ... (500 Hz)."""
    rng = np.random.default_rng(seed)
    dt = 0.002
    t = np.arange(0, 12, dt)
    theta = np.zeros_like(t)
    alpha = np.zeros_like(t)
    wd = wn * math.sqrt(1 - zeta**2)
    for t0, t1, th0, th1 in ((0, 1, 0.0, 0.4), (5, 6, 0.4, -0.2)):
        m = (t >= t0) & (t < t1)
        s = (t[m] - t0) / (t1 - t0)
        theta[m] = th0 + (th1 - th0) * (10 * s**3 - 15 * s**4 + 6 * s**5)
        alpha[m] = -0.02 * np.sin(2 * math.pi * s) * np.sign(th1 - th0)
        theta[t >= t1] = th1
        h = (t >= t1) & (t < t1 + 4)
        tau = t[h] - t1
        sgn = 1 if grow else -1
        alpha[h] = 0.01 * np.exp(sgn * zeta * wn * tau) * np.sin(wd * tau) + 0.001
    alpha += noise * rng.standard_normal(len(t))
    p = tmp_path / "cl.csv"
    pd.DataFrame({"t": t, "theta": theta, "alpha": alpha}).to_csv(p, index=False)
    return p


def test_synthetic_windows_recover_omega_and_zeta(tmp_path, capsys):
    p = _closed_loop_like(tmp_path)
    assert main(["identify", str(p), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["kind"] == "free-vibration"
    assert {"omega_n", "zeta", "omega_n_spread", "zeta_spread", "windows", "rejected"} <= set(r)
    assert len(r["windows"]) == 2
    starts = sorted(w["t_start"] for w in r["windows"])
    assert 1.0 <= starts[0] < 1.3 and 6.0 <= starts[1] < 6.3
    for w in r["windows"]:
        assert set(w) >= {"t_start", "t_end", "omega_n", "zeta", "r2", "peaks"}
        assert w["omega_n"] == pytest.approx(12.5, rel=2e-3)
        assert w["zeta"] == pytest.approx(0.02, rel=0.03)
        assert w["peaks"] >= 3 and w["r2"] > 0.99
    assert r["omega_n"] == pytest.approx(12.5, rel=2e-3)


def test_growing_oscillation_is_not_identifiable(tmp_path, capsys):
    p = _closed_loop_like(tmp_path, grow=True)
    assert main(["identify", str(p), "--json"]) == 3
    out = capsys.readouterr()
    assert out.out == ""
    assert out.err.startswith("not identifiable: ") and "growing peaks" in out.err


def test_noise_only_and_moving_hub_are_not_identifiable(tmp_path, capsys):
    t = np.arange(0, 5, 0.002)
    rng = np.random.default_rng(1)
    pd.DataFrame({"t": t, "theta": 0.3 * np.sin(2 * t),
                  "alpha": 1e-3 * np.sin(12 * t) + 1e-5 * rng.standard_normal(len(t))}
                 ).to_csv(tmp_path / "m.csv", index=False)  # fmt: skip
    assert main(["identify", str(tmp_path / "m.csv")]) == 3
    assert "no free-decay window" in capsys.readouterr().err
    pd.DataFrame({"t": t, "theta": 0 * t, "alpha": 1e-5 * rng.standard_normal(len(t))}).to_csv(
        tmp_path / "n.csv", index=False)  # fmt: skip
    assert main(["identify", str(tmp_path / "n.csv")]) == 3


def test_closed_loop_log_refused_as_voltage_test(capsys):
    assert main(["identify", reference_path("lqr"), "--kind", "voltage"]) == 3
    err = capsys.readouterr().err
    assert err.startswith("not identifiable:") and "closed loop" in err
    assert main(["identify", LQR, "--profile", "2dsfl", "--kind", "voltage"]) == 3
    assert "closed-loop rig" in capsys.readouterr().err


def test_emulated_lqr_log_is_not_mistaken_for_free_vibration(capsys):
    """The LQR damps the link through hub motions below one encoder count: refused."""
    assert main(["identify", reference_path("lqr")]) == 3
    assert "no free-decay window" in capsys.readouterr().err


def test_held_hub_reference_log_still_identifies():
    r = identify_log(load_log(reference_path("free_vibration")))
    assert len(r["windows"]) == 1 and r["rejected"] == []


# ---------------------------------------------------------------- the real 2DSFL log


@pytest.fixture(scope="module")
def lab():
    return load_log(LQR, profile="2dsfl")


def test_2dsfl_link1(lab):
    r = identify_log(lab, link=1)
    assert len(r["windows"]) >= 10
    ind = []
    for w in r["windows"]:
        m = (lab.t >= w["t_start"]) & (lab.t <= w["t_end"])
        wn, z = independent_estimate(lab.t[m], lab.columns["alpha_1"][m])
        ind.append((wn, z))
        assert w["omega_n"] == pytest.approx(wn, rel=0.01)
    wn_i = float(np.median([a for a, _ in ind]))
    z_i = float(np.median([b for _, b in ind]))
    assert r["omega_n"] == pytest.approx(wn_i, rel=0.01)
    assert r["zeta"] == pytest.approx(z_i, rel=0.35)
    # README (measured outside the project): about 12.3-12.7 rad/s, zeta a few percent.
    # These windows give 12.0-12.2 rad/s (docs/rig.md); the band is the README's +-3 %.
    assert 11.9 < r["omega_n"] < 13.1
    assert 0.005 < r["zeta"] < 0.06
    assert r["omega_n_spread"] < 0.2


def test_2dsfl_link2_is_refused_with_reasons(lab):
    """Hub 2 moves with its link (default hold); held loosely, the single-mode fit explains
    only 98.5 % of the variance (two components: Prony gives 12.6-12.7 rad/s where the fit
    gives 12.2): refused rather than reported."""
    with pytest.raises(NotIdentifiable, match="quality gates|no free-decay window"):
        identify_log(lab, link=2)
    with pytest.raises(NotIdentifiable) as ei:
        identify_log(lab, link=2, hold_ratio=0.5)
    assert any("fit r2" in x["reason"] and "below 0.99" in x["reason"] for x in ei.value.rejected)


def test_34_segments_never_crash_never_negative(lab):
    """Windows cut every 3 s: each is identified (zeta >= 0) or refused with a reason."""
    answered = refused = 0
    for k in range(34):
        try:
            r = identify_log(lab, link=1 + k % 2, t_start=3.0 * k, t_end=3.0 * k + 3.0)
        except NotIdentifiable as exc:
            assert exc.reason
            refused += 1
            continue
        answered += 1
        assert r["zeta"] >= 0 and all(w["r2"] >= 0.9 and w["peaks"] >= 3 for w in r["windows"])
    assert answered >= 5 and refused >= 5


# ---------------------------------------------------------------- stiffness, frequency response


def test_stiffness_from_a_model(tmp_path, capsys):
    p = _closed_loop_like(tmp_path)
    assert main(["identify", str(p), "--model", "beam", "--set", "payload_mass=0.1", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    J = 0.065 * 0.42**2 / 3 + 0.1 * 0.42**2  # m L^2/3 + m_p L^2, by hand
    assert r["J_s"] == pytest.approx(J, rel=1e-9)
    assert r["K_s"] == pytest.approx(J * r["omega_n"] ** 2, rel=1e-9)

    class TwoLinks:  # the hook the serial `arm` model implements
        name = "fake-arm"

        def link_inertia(self, k):
            return {1: 0.17, 2: 0.0064}[k]

    assert model_link_inertia(TwoLinks(), 2)[0] == 0.0064


def _frf(w, modes):
    s = 1j * w
    return sum(g * wn**2 / (s**2 + 2 * z * wn * s + wn**2) for g, wn, z in modes)


def test_frequency_response_first_resonance(tmp_path, capsys):
    w = np.linspace(1, 80, 800)
    H = _frf(w, [(1.0, 12.5, 0.02), (0.3, 45.0, 0.03)])
    pd.DataFrame({"omega": w, "magnitude": 20 * np.log10(np.abs(H)),
                  "phase": np.degrees(np.angle(H))}).to_csv(tmp_path / "frf.csv", index=False)  # fmt: skip
    assert main(["identify", str(tmp_path / "frf.csv"), "--kind", "frequency-response",
                 "--units", "magnitude=dB", "--json"]) == 0  # fmt: skip
    r = json.loads(capsys.readouterr().out)
    assert r["omega_n"] == pytest.approx(12.5, rel=2e-3)
    assert r["zeta"] == pytest.approx(0.02, rel=0.05)
    H = 1 / (1 + 1j * w / 5)  # no resonance
    pd.DataFrame({"omega": w, "magnitude": np.abs(H), "phase": np.degrees(np.angle(H))}).to_csv(
        tmp_path / "lp.csv", index=False)  # fmt: skip
    assert main(["identify", str(tmp_path / "lp.csv"), "--kind", "frequency-response"]) == 3
    assert "no peak" in capsys.readouterr().err
