"""Tests of flexlink.sim: signals, open loop, closed loop, results, batches.

References are independent: analytic solutions, python-control (c2d, forced_response,
step_response), scipy's solve_ivp, and the thesis's Appendix I matrices typed in here.
"""

from __future__ import annotations

import control
import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexlink.core.linear import LinearModel
from flexlink.errors import FlexlinkError, ShapeError
from flexlink.sim import (
    IntegralAction,
    LinearController,
    Observer,
    PointToPoint,
    Pulse,
    Ramp,
    Sampled,
    SignalError,
    SimulationError,
    Step,
    batch_step,
    closed_loop_arrays,
    closed_loop_matrices,
    discretize,
    simulate,
    simulate_closed_loop,
    simulate_loop,
    simulate_nonlinear,
    state_feedback,
)
from flexlink.sim.options import StepOptions

DEG80 = np.deg2rad(80.0)


@pytest.fixture(scope="module")
def lumped(refs) -> LinearModel:
    """`lumped` typed in from the thesis's Appendix I and Table 3.1 (conftest.py)."""
    return refs.lumped_model().replace(name="lumped")


@pytest.fixture(scope="module")
def K_thesis(lumped: LinearModel) -> np.ndarray:
    K, _, _ = control.lqr(lumped.A, lumped.B, np.diag([150.0, 1, 1, 3]), 1.0)
    return np.asarray(K)


# -- signals ---------------------------------------------------------------------------------
def test_signals_values():
    t = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 3.0])
    assert np.array_equal(Step(2.0, t0=1.0)(t), [0, 0, 2, 2, 2, 2])
    assert np.array_equal(Pulse(3.0, t0=0.5, width=1.0)(t), [0, 3, 3, 0, 0, 0])
    assert np.allclose(Ramp(2.0, t0=1.0)(t), [0, 0, 0, 1, 2, 4])
    p = PointToPoint(1.0, 3.0, duration=2.0, t0=1.0)
    assert np.allclose(p(t), [1, 1, 1, 1 + 2 * (10 / 64 - 15 / 256 + 6 / 1024), 2, 3])
    c = PointToPoint(0.0, 1.0, duration=1.0, profile="cycloidal")
    assert np.isclose(c(0.25), 0.25 - 1 / (2 * np.pi))
    s = Sampled([0.0, 1.0, 2.0], [1.0, 2.0, 4.0])
    assert np.array_equal(s(np.array([-1.0, 0.5, 1.0, 1.99, 5.0])), [1, 1, 2, 2, 4])
    sl = Sampled([0.0, 1.0, 2.0], [1.0, 2.0, 4.0], interp="linear")
    assert np.allclose(sl(np.array([0.5, 1.5])), [1.5, 3.0])
    v = Sampled([0.0, 1.0], [[0.0, 1.0], [2.0, 3.0]], interp="linear")
    assert v(np.array([0.5, 1.0])).shape == (2, 2)
    assert np.allclose((2 * Step(1.0) - Step(1.0, t0=1.0))(t), [2, 2, 1, 1, 1, 1])


def test_point_to_point_smooth_ends():
    # quintic and cycloidal: zero velocity and acceleration at both ends (finite differences)
    for prof in ("quintic", "cycloidal"):
        p = PointToPoint(0.0, 1.0, duration=1.0, profile=prof)
        h = 1e-4
        for t0 in (0.0, 1.0):
            v = (p(t0 + h) - p(t0 - h)) / (2 * h)
            a = (p(t0 + h) - 2 * p(t0) + p(t0 - h)) / h**2
            assert abs(v) < 1e-6 and abs(a) < 1e-2


@pytest.mark.parametrize(
    "make",
    [
        lambda: Pulse(1.0, width=0.0),
        lambda: Step(np.nan),
        lambda: PointToPoint(0, 1, duration=-1),
        lambda: PointToPoint(0, 1, duration=1, profile="bang"),
        lambda: Sampled([0.0, 0.0], [1.0, 2.0]),
        lambda: Sampled([0.0, 1.0], [1.0, np.inf]),
        lambda: Sampled([0.0, 1.0], [1.0]),
    ],
)
def test_signal_bad_input(make):
    with pytest.raises(SignalError):
        make()


# -- discretisation and open loop -----------------------------------------------------------
def test_discretize_matches_python_control(lumped):
    for dt in (1e-3, 0.01):
        Phi, G = discretize(lumped.A, lumped.B, dt)
        d = control.c2d(control.ss(lumped.A, lumped.B, lumped.C, lumped.D), dt, method="zoh")
        assert np.allclose(Phi, d.A, rtol=1e-10, atol=1e-12)
        assert np.allclose(G, d.B, rtol=1e-10, atol=1e-14)
    # cached: same object on a second call
    assert discretize(lumped.A, lumped.B, 1e-3)[0] is discretize(lumped.A, lumped.B, 1e-3)[0]


def test_open_loop_step_matches_python_control(lumped):
    r = simulate(lumped, Step(6.0), t_end=2.0)
    T, Y = control.forced_response(lumped.to_control(), T=r.t, U=6.0 * np.ones_like(r.t))
    assert np.allclose(r.y, Y.T, rtol=1e-8, atol=1e-10)
    assert r.t[0] == 0.0 and r.t.size == 2001


def test_foh_exact_for_ramp():
    # double integrator driven by a ramp: x = t^3/6 exactly; FOH is exact for linear inputs
    m = LinearModel(
        *map(np.array, ([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]]))
    )
    r = simulate(m, Ramp(1.0), t_end=1.0, dt=0.1, method="foh")
    assert np.allclose(r.y[:, 0], r.t**3 / 6, atol=1e-13)


def test_solve_ivp_path_agrees(lumped):
    r1 = simulate(lumped, Pulse(5.0, t0=0.1, width=0.2), t_end=1.0)
    r2 = simulate(lumped, Pulse(5.0, t0=0.1, width=0.2), t_end=1.0, method="ivp")
    assert np.allclose(r1.y, r2.y, atol=1e-7)


def test_open_loop_delay_and_saturation(lumped):
    r0 = simulate(lumped, Step(12.0), t_end=1.0, vmax=6.0)
    r1 = simulate(lumped, Step(6.0), t_end=1.0)
    assert np.allclose(r0.y, r1.y)
    rd = simulate(lumped, Step(6.0), t_end=1.0, delay=0.005)
    assert np.allclose(rd.y[5:], r1.y[:-5], atol=1e-14)
    assert np.all(rd.u[:5] == 0)
    with pytest.raises(SimulationError):
        simulate(lumped, Step(6.0), delay=0.0015)


def test_nonlinear_pendulum_energy():
    # undamped pendulum: energy conserved; small-angle period 2 pi
    r = simulate_nonlinear(
        lambda t, x, u: [x[1], -np.sin(x[0])], [0.5, 0.0], None, t_end=10.0, dt=0.01
    )
    E = 0.5 * r.x[:, 1] ** 2 - np.cos(r.x[:, 0])
    assert np.ptp(E) < 1e-6


def test_nonlinear_step_breakpoint():
    # dx/dt = -x + u, u = step at 0.5: exact 1 - exp(-(t-0.5)) after the step
    r = simulate_nonlinear(lambda t, x, u: -x + u, [0.0], Step(1.0, t0=0.5), t_end=2.0, dt=0.1)
    exact = np.where(r.t >= 0.5, 1 - np.exp(-(r.t - 0.5)), 0.0)
    assert np.allclose(r.x[:, 0], exact, atol=1e-7)


def first_order() -> LinearModel:
    one = np.ones((1, 1))
    return LinearModel(
        -one, one, one, 0 * one, states=["x"], outputs=["theta"], roles={"hub_angle": "x"}
    )


# -- closed loop ------------------------------------------------------------------------------
def test_closed_loop_exact_matches_python_control(lumped, K_thesis):
    r = simulate_closed_loop(lumped, K_thesis, reference=DEG80)
    assert r.meta["method"] == "exact"
    Kr = K_thesis[:, [0]]
    cl = control.ss(lumped.A - lumped.B @ K_thesis, lumped.B @ Kr, lumped.C, 0)
    T, Y = control.step_response(cl, T=r.t)
    assert np.allclose(r.y, DEG80 * Y[:, 0, :].T, atol=1e-12)
    # u includes the kick at t = 0
    assert np.isclose(r.u[0, 0], K_thesis[0, 0] * DEG80)
    assert np.isclose(np.abs(r.u).max(), 17.1, atol=0.05)  # the "about 17 V"


def test_reference_found_by_role_any_state_order(lumped, K_thesis):
    perm = [2, 0, 3, 1]
    P = np.eye(4)[perm]
    m2 = LinearModel(
        P @ lumped.A @ P.T,
        P @ lumped.B,
        lumped.C @ P.T,
        lumped.D,
        states=[lumped.states[i] for i in perm],
        inputs=["V"],
        outputs=["theta", "alpha"],
        roles=lumped.roles,
    )
    r1 = simulate_closed_loop(lumped, K_thesis, reference=DEG80)
    r2 = simulate_closed_loop(m2, K_thesis @ P.T, reference=DEG80)
    assert np.allclose(r1.y, r2.y, atol=1e-12)
    r3 = simulate_closed_loop(lumped, K_thesis, x_ref=[DEG80, 0, 0, 0])
    assert np.allclose(r1.y, r3.y, atol=1e-14)


def test_sampled_loop_matches_discrete_python_control(lumped, K_thesis):
    # controller at 1 kHz on the 1 ms grid == the ZOH-discretised closed loop
    r = simulate_closed_loop(
        lumped, K_thesis, reference=DEG80, options=StepOptions(sample_rate=1000.0, t_end=2.0)
    )
    assert r.meta["method"] == "stepped"
    d = control.c2d(lumped.to_control(), 1e-3)
    Ad = d.A - d.B @ K_thesis
    cl = control.ss(Ad, d.B @ K_thesis[:, [0]], lumped.C, 0, 1e-3)
    T, Y = control.forced_response(cl, T=r.t, U=DEG80 * np.ones_like(r.t))
    assert np.allclose(r.y, Y.T, atol=1e-12)
    # 200 Hz: the command is held for 5 samples
    r5 = simulate_closed_loop(
        lumped, K_thesis, reference=DEG80, options=StepOptions(sample_rate=200.0, t_end=0.1)
    )
    u = r5.u[:, 0]
    assert np.all(u[0:5] == u[0]) and np.all(u[5:10] == u[5]) and u[5] != u[0]
    with pytest.raises(SimulationError):
        simulate_closed_loop(
            lumped, K_thesis, reference=DEG80, options=StepOptions(sample_rate=300.0)
        )


def test_delay_equals_augmented_discrete_system(lumped, K_thesis):
    # an integer delay of d samples is a shift register: build it as one discrete system
    d, dt = 3, 1e-3
    r = simulate_closed_loop(
        lumped, K_thesis, reference=DEG80, options=StepOptions(delay=d * dt, t_end=1.0)
    )
    disc = control.c2d(lumped.to_control(), dt)
    n = 4
    N = n + d
    Aa = np.zeros((N, N))
    Ba = np.zeros((N, 1))
    Aa[:n, :n] = disc.A
    Aa[:n, n + d - 1] = disc.B[:, 0]  # the oldest command drives the plant
    # register: s0 <- u_cmd = K (r e1 - x), s_i <- s_{i-1}
    Aa[n, :n] = -K_thesis[0]
    Ba[n, 0] = K_thesis[0, 0]
    for i in range(1, d):
        Aa[n + i, n + i - 1] = 1.0
    Ca = np.hstack([lumped.C, np.zeros((2, d))])
    sysd = control.ss(Aa, Ba, Ca, 0, dt)
    T, Y = control.forced_response(sysd, T=r.t, U=DEG80 * np.ones_like(r.t))
    assert np.allclose(r.y, Y.T, atol=1e-12)


def test_saturation_clips_and_matches_large_limit(lumped, K_thesis):
    r = simulate_closed_loop(
        lumped, K_thesis, reference=DEG80, options=StepOptions(vmax=10.0, t_end=3.0)
    )
    assert np.abs(r.u).max() <= 10.0 + 1e-12
    assert np.isclose(r.u[0, 0], 10.0) and r.extra["u_cmd"][0] > 17
    big = simulate_closed_loop(
        lumped, K_thesis, reference=DEG80, options=StepOptions(vmax=1e6, t_end=3.0)
    )
    s1 = simulate_closed_loop(
        lumped, K_thesis, reference=DEG80, options=StepOptions(sample_rate=1000, t_end=3.0)
    )
    assert np.allclose(big.y, s1.y, atol=1e-14)


def test_integral_action_removes_steady_state_error():
    # first-order plant with a disturbance-like static error: x' = -x + u, K = 1, tracking
    # gives x_ss = r/2; with integral action z' = x - r, u += -Ki z, the error goes to 0
    m = first_order()
    r0 = simulate_closed_loop(m, [[1.0]], reference=1.0, options=StepOptions(t_end=20.0))
    assert np.isclose(r0.y[-1, 0], 0.5, atol=1e-6)
    r2 = simulate_closed_loop(
        m,
        [[1.0]],
        reference=1.0,
        options=StepOptions(t_end=20.0),
        integral=IntegralAction("theta", gain=[2.0]),
    )
    assert np.isclose(r2.y[-1, 0], 1.0, atol=1e-6)
    # the same loop by hand: states [x, z], x' = -x + (1 - x) - 2 z, z' = x - 1
    cl = control.ss([[-2.0, -2.0], [1.0, 0.0]], [[1.0], [-1.0]], [[1.0, 0.0]], 0)
    T, Y = control.step_response(cl, T=r2.t)
    assert np.allclose(r2.y[:, 0], np.asarray(Y).reshape(-1), atol=1e-12)
    # stepped path (saturation far away) agrees up to the ZOH of the controller state
    r3 = simulate_closed_loop(
        m,
        [[1.0]],
        reference=1.0,
        options=StepOptions(t_end=20.0, vmax=1e6),
        integral=IntegralAction("theta", gain=[2.0]),
    )
    assert np.allclose(r3.y[:, 0], r2.y[:, 0], atol=2e-3)


def test_feedforward_removes_error():
    m = first_order()
    r = simulate_closed_loop(
        m, [[1.0]], reference=1.0, feedforward=[[1.0]], options=StepOptions(t_end=20.0)
    )
    assert np.isclose(r.y[-1, 0], 1.0, atol=1e-8)


def test_observer_loop_equals_state_feedback_with_exact_initial_estimate(lumped, K_thesis):
    # Luenberger observer on theta, alpha; starting from the true state (0) the estimate
    # stays exact, so the response equals full-state feedback
    L = control.place(lumped.A.T, lumped.C.T, [-60, -70, -80, -90]).T
    Ao = lumped.A - L @ lumped.C
    Bo = np.hstack([lumped.B, L])
    obs = Observer(Ao, Bo, outputs=["theta", "alpha"])
    r_obs = simulate_closed_loop(
        lumped, K_thesis, reference=DEG80, observer=obs, options=StepOptions(t_end=2.0)
    )
    r_sf = simulate_closed_loop(lumped, K_thesis, reference=DEG80, options=StepOptions(t_end=2.0))
    assert np.allclose(r_obs.y, r_sf.y, atol=1e-9)
    # with a wrong initial estimate the closed-loop poles are those of A-BK and A-LC
    obs2 = Observer(Ao, Bo, outputs=["theta", "alpha"], x0=[0.1, 0, 0, 0])
    ctrl = state_feedback(lumped, K_thesis, observer=obs2)
    Acl, *_ = closed_loop_matrices(lumped, ctrl)
    ev = np.sort_complex(np.linalg.eigvals(Acl))
    expect = np.sort_complex(
        np.r_[np.linalg.eigvals(lumped.A - lumped.B @ K_thesis), np.linalg.eigvals(Ao)]
    )
    assert np.allclose(ev, expect, rtol=1e-8)


def test_linear_controller_interface_errors(lumped):
    c = LinearController(n_ref=1, n_x=3, n_y=2, n_u=1, D_x=np.zeros((1, 3)))
    with pytest.raises(ShapeError):
        simulate_loop(lumped, c, 1.0)
    with pytest.raises(ShapeError):
        simulate_closed_loop(lumped, np.ones((1, 3)), reference=1.0)
    with pytest.raises(FlexlinkError):
        simulate_closed_loop(lumped, np.ones((1, 4)), reference=1.0, options=StepOptions(vmax=-1.0))
    with pytest.raises(SimulationError):
        simulate_closed_loop(lumped, np.ones((1, 4)), reference=1.0, x0=[1.0, 2.0])


# -- results -----------------------------------------------------------------------------------
def test_result_export(tmp_path, lumped, K_thesis):
    r = simulate_closed_loop(lumped, K_thesis, reference=DEG80, options=StepOptions(t_end=0.5))
    df = r.to_dataframe()
    assert df.shape[0] == 501
    assert {"t", "theta", "alpha", "V", "x.theta", "r", "u_cmd"} <= set(df.columns)
    assert np.array_equal(r.output("hub_angle_output"), r.output("theta"))
    p = tmp_path / "r.csv"
    r.to_csv(p)
    back = pd.read_csv(p)
    assert np.allclose(back["theta"].to_numpy(), r.output("theta"), rtol=1e-15)
    q = tmp_path / "r.parquet"
    r.to_parquet(q)
    assert np.array_equal(pd.read_parquet(q)["alpha"].to_numpy(), r.output("alpha"))
    assert sorted(x.name for x in tmp_path.iterdir()) == ["r.csv", "r.parquet"]
    with pytest.raises(KeyError):
        r.output("nope")


def test_failed_write_leaves_no_file(tmp_path, lumped):
    r = simulate(lumped, Step(1.0), t_end=0.01)
    with pytest.raises(OSError):
        r.to_csv(tmp_path / "missing_dir" / "x.csv")
    assert list(tmp_path.iterdir()) == []


# -- batches ----------------------------------------------------------------------------------
def test_batch_step_matches_single_simulations(lumped, K_thesis):
    rng = np.random.default_rng(1)
    N = 7
    As = np.repeat(lumped.A[None], N, 0) * rng.uniform(0.7, 1.3, (N, 1, 1))
    Bs = np.repeat(lumped.B[None], N, 0) * rng.uniform(0.7, 1.3, (N, 1, 1))
    Acl, Bcl, Ccl, Dcl = closed_loop_arrays(
        As, Bs, lumped.C, lumped.D, state_feedback(lumped, K_thesis)
    )
    Y = batch_step(Acl, Bcl, Ccl, Dcl, amplitude=DEG80, t_end=1.0, chunk=3)
    for i in range(N):
        m = lumped.replace(A=As[i], B=Bs[i])
        r = simulate_closed_loop(m, K_thesis, reference=DEG80, options=StepOptions(t_end=1.0))
        assert np.allclose(Y[i, :, :2], r.y, atol=1e-11)
        assert np.allclose(Y[i, :, 2], r.u[:, 0], atol=1e-9)
    Y2 = batch_step(
        [(Acl[i], Bcl[i], Ccl[i], Dcl[i]) for i in range(N)],
        amplitude=DEG80,
        t_end=1.0,
        n_jobs=2,
        chunk=2,
    )
    assert np.allclose(Y, Y2, atol=0)


@settings(max_examples=15, deadline=None)
@given(
    wn=st.floats(1.0, 30.0),
    zeta=st.floats(0.05, 1.5),
    amp=st.floats(-3.0, 3.0),
)
def test_batch_second_order_analytic(wn, zeta, amp):
    A = np.array([[0.0, 1.0], [-(wn**2), -2 * zeta * wn]])
    B = np.array([[0.0], [wn**2]])
    C = np.array([[1.0, 0.0]])
    Y = batch_step(A[None], B[None], C, amplitude=amp, t_end=1.0, dt=1e-3)
    T, y = control.step_response(control.ss(A, B, C, 0), T=np.arange(1001) * 1e-3)
    assert np.allclose(Y[0, :, 0], amp * y, atol=1e-10)
