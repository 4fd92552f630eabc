"""Time integration of the nonlinear ``arm``: implicit midpoint rule, modified Newton.

The arm's finite elements make the equations stiff (highest FE frequencies ~1e4 rad/s)
while the motion of interest is slow, so an explicit method would need steps of ~1e-4 s.
The implicit midpoint rule is A-stable, second order, symplectic and preserves quadratic
invariants (a linear undamped arm's energy exactly; the nonlinear arm's to O(h^2) with no
drift). Per step of length ``h`` with ``v_m = (v_0 + v_1)/2`` and ``q_m = q_0 + h v_m / 2``:

``M(q_m) (v_1 - v_0) = h f(q_m, v_m, u)``, ``q_1 = q_0 + h v_m``,

solved for ``v_1`` by Newton iterations with the matrix ``M + h/2 D + h^2/4 K`` (the exact
Jacobian less the small velocity and configuration terms), taken at the first iterate of
each step; the iteration stops when the error estimated from the observed contraction is
below ``tol``. The mass matrix is never formed: ``M(q) = M_c + Y^T G(q) Y``
(:meth:`ArmSystem._dyn`, ``G`` only ``3n x 3n``), so with ``S_0 = M_c + h/2 D + h^2/4 K``
inverted once per step size the Newton solve is a Woodbury update,
``S^-1 = S_0^-1 - Z (I + G Y Z)^-1 G Y S_0^-1`` with ``Z = S_0^-1 Y^T`` constant.
Armature currents (``La > 0``) follow the same rule in closed form. Inputs are held
constant over each output interval (zero-order hold, as for the linear models).

Examples
--------
>>> import numpy as np
>>> from flexlink.models.registry import load_model
>>> sysm = load_model("arm", {"N": 2}).system
>>> t = np.arange(0.0, 0.1 + 1e-12, 0.01)
>>> res = integrate(sysm, t, np.zeros((t.size, 2)), sysm.initial_state({"dtheta_1": 1.0}))
>>> res.message is None, res.x.shape
(True, (11, 20))
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import lapack

from .arm import ArmSystem

__all__ = ["ArmTrajectory", "integrate"]


@dataclass
class ArmTrajectory:
    """States on the output grid (rows up to where the simulation stopped).

    Attributes
    ----------
    t : ndarray (nt,)
    x : ndarray (nt, nx)
    message : str or None
        Why the simulation stopped early (non-finite state, Newton failure), else None.
    u : ndarray (nt, n_inputs) or None
        The inputs applied (with a controller: its commands plus the given ``u``).
    """

    t: np.ndarray
    x: np.ndarray
    message: str | None = None
    u: np.ndarray | None = None


@dataclass
class _Stepper:
    """What one step size ``h`` needs, computed once: the free-coordinate rows of the
    reduced form ``M = M_c + Y^T G Y`` and the inverse of its constant part
    ``S_0 = M_c + h/2 D + h^2/4 K`` (the Newton matrix less ``Y^T G Y``), with
    ``Z = S_0^-1 Y^T`` and ``Y Z`` for the Woodbury solves."""

    h: float
    S0inv: np.ndarray
    Z: np.ndarray
    YZ: np.ndarray
    Y: np.ndarray
    Mc: np.ndarray
    Fi: np.ndarray
    cur: dict
    allfree: bool
    eye: np.ndarray
    F: np.ndarray
    YS0inv: np.ndarray


def _prepare(s: ArmSystem, h: float) -> _Stepper:
    """The :class:`_Stepper` of ``s`` for step ``h`` (cached on ``s``: the emulated rig
    integrates one sample at a time)."""
    cache = s.__dict__.setdefault("_steppers", {})
    st = cache.get(h)
    if st is None:
        if len(cache) > 8:
            cache.clear()
        st = cache[h] = _make_stepper(s, h)
    return st


def _make_stepper(s: ArmSystem, h: float) -> _Stepper:
    fr = s.free
    Mc = s._Mconst[np.ix_(fr, fr)]
    S0 = Mc + 0.5 * h * s.Dz[np.ix_(fr, fr)] + 0.25 * h * h * s.Kz[np.ix_(fr, fr)]
    cur: dict = {}
    if s.ni:
        js = [s.cfg.joints[k] for k in s.current_joint]
        La = np.array([j.La for j in js])
        Rm = np.array([j.Rm for j in js])
        den = 1.0 + 0.5 * h * Rm / La
        cur = {
            "input": np.array([s.input_joint.index(k) for k in s.current_joint]),
            "col": np.array([int(np.where(fr == s.i_theta[k])[0][0]) for k in s.current_joint]),
            "a": (1.0 - 0.5 * h * Rm / La) / den,
            "b": (h / La) / den,
            "kmKg": np.array([j.km * j.Kg for j in js]),
            "G": np.array([j.torque_gain for j in js]),
        }
        # d(torque of the midpoint current)/dv1 = G b (-km Kg) / 4 h
        S0[cur["col"], cur["col"]] += h * cur["G"] * 0.25 * cur["b"] * cur["kmKg"]
    S0inv = np.linalg.inv(S0)
    Y = np.ascontiguousarray(s._Y[:, fr])
    Z = S0inv @ Y.T
    eye = np.eye(Y.shape[0])
    F = np.ascontiguousarray(s.F[fr])
    YS0inv = np.ascontiguousarray(Z.T)  # S_0 is symmetric
    return _Stepper(h, S0inv, Z, Y @ Z, Y, Mc, s.Fi[fr], cur, len(fr) == s.nz, eye, F, YS0inv)


def _step(
    s: ArmSystem,
    st: _Stepper,
    x0: np.ndarray,
    u: np.ndarray,
    tol: float,
    max_iter: int,
    dv_prev: np.ndarray | None,
) -> np.ndarray | None:
    nq, fr, h = s.nq, s.free, st.h
    q0 = x0[:nq]
    v0 = x0[nq : 2 * nq]
    i0 = x0[2 * nq :]
    hFu = h * (st.F @ u) if st.F.shape[1] else 0.0
    # iterate on dv1 = v1 - v0: v_m = v0 + dv1/2, q_m = q0 + h/2 v0 + h/4 dv1
    dv1 = dv_prev.copy() if dv_prev is not None else np.zeros(nq)
    qh = q0 + 0.5 * h * v0
    h4 = 0.25 * h
    scale = tol * (1.0 + float(np.abs(v0).max()))
    Sinv = None
    prev = None
    cur = st.cur
    Y, Mc = st.Y, st.Mc
    if not st.allfree:
        z = s.z_pose.copy()
        zd = np.zeros(s.nz)
    for _ in range(max_iter):
        vm = v0 + 0.5 * dv1
        qm = qh + h4 * dv1
        if st.allfree:
            G, f, _ = s._dyn(qm, vm)
        else:
            z[fr] = qm
            zd[fr] = vm
            G, f, _ = s._dyn(z, zd)
            f = f[fr]
        # residual M(q_m) dv1 - h f, with M = M_c + Y^T G Y never formed
        r = Mc @ dv1 + Y.T @ (G @ (Y @ dv1)) - h * f - hFu
        if s.ni:
            i1 = cur["a"] * i0 + cur["b"] * (u[cur["input"]] - cur["kmKg"] * vm[cur["col"]])
            r -= h * (st.Fi @ (0.5 * (i0 + i1)))
        if Sinv is None:
            # Newton matrix S_0 + Y^T G Y at the first iterate (modified Newton), inverted
            # by Woodbury: S^-1 = S_0^-1 - Z (I + G Y Z)^-1 G Y S_0^-1
            _, _, W, info = lapack.dgesv(st.eye + G @ st.YZ, G @ st.YS0inv)
            if info != 0:
                return None
            Sinv = st.S0inv - st.Z @ W
        dv = Sinv @ r
        dv1 -= dv
        # converged when the remaining error, estimated from the observed contraction
        # rho = |dv_k| / |dv_k-1| as rho/(1 - rho) |dv_k|, is below the tolerance
        ndv = float(np.abs(dv).max())
        if not math.isfinite(ndv):
            return None
        err = ndv
        if prev is not None and prev > 0:
            rho = ndv / prev
            err = ndv * rho / (1.0 - rho) if rho < 0.5 else ndv
        prev = ndv
        if err <= scale:
            vm = v0 + 0.5 * dv1
            out = np.empty_like(x0)
            out[:nq] = q0 + h * vm
            out[nq : 2 * nq] = v0 + dv1
            if s.ni:
                V = u[cur["input"]]
                out[2 * nq :] = cur["a"] * i0 + cur["b"] * (V - cur["kmKg"] * vm[cur["col"]])
            return out
    return None


def integrate(
    s: ArmSystem,
    t: np.ndarray,
    u: np.ndarray,
    x0: np.ndarray,
    *,
    h_max: float = 1e-3,
    tol: float = 1e-10,
    max_iter: int = 25,
    controller: Any = None,
    reference: np.ndarray | None = None,
) -> ArmTrajectory:
    """Integrate ``s`` on the grid ``t`` with inputs ``u[i]`` held over ``[t_i, t_i+1)``.

    Parameters
    ----------
    s : ArmSystem
    t : ndarray (nt,)
        Uniform output grid starting at the initial time.
    u : ndarray (nt, n_inputs)
    x0 : ndarray (nx,)
    h_max : float, default 1e-3
        Largest internal step (s); each output interval is split into equal steps.
    tol : float, default 1e-10
        Newton tolerance on the velocity update (relative).
    max_iter : int, default 25
    controller : flexlink.sim.controller.Controller, optional
        Sampled at every output time with the full state ``x`` (``controller.inputs`` are
        the state names) and ``reference``; its command is added to ``u`` and held.
    reference : ndarray, optional
        The controller's reference vector (constant).

    Returns
    -------
    ArmTrajectory
        With ``message`` set (and the rows computed so far) if the state became non-finite
        or a step did not converge even with the step halved four times.
    """
    t = np.asarray(t, float)
    u = np.array(u, float).reshape(t.size, -1)
    X = np.empty((t.size, s.nx))
    X[0] = x0
    if t.size < 2:
        return ArmTrajectory(t, X, None, u)
    dt = float(t[1] - t[0])
    m = max(1, math.ceil(dt / h_max - 1e-9))
    h = dt / m
    st = _prepare(s, h)
    x = np.asarray(x0, float).copy()
    r = np.zeros(0) if reference is None else np.asarray(reference, float)
    if controller is not None:
        controller.reset(x, r)
    with np.errstate(invalid="ignore", over="ignore"):  # a blow-up is reported, not warned
        return _run(s, st, t, u, x, X, m, tol, max_iter, controller, r)


def _run(s, st, t, u, x, X, m, tol, max_iter, controller, r) -> ArmTrajectory:  # noqa: ANN001
    dv_prev = None
    small_steps: dict[int, _Stepper] = {}
    nq = s.nq
    for i in range(t.size - 1):
        if controller is not None:
            u[i] = u[i] + np.asarray(controller.step(float(t[i]), x, r), float)
        for _ in range(m):
            nx = _step(s, st, x, u[i], tol, max_iter, dv_prev)
            if nx is None:  # retry with smaller steps
                for level in range(1, 5):
                    if level not in small_steps:
                        small_steps[level] = _prepare(s, st.h / 2**level)
                    y = x.copy()
                    for _ in range(2**level):
                        y = _step(s, small_steps[level], y, u[i], tol, max_iter, None)
                        if y is None:
                            break
                    if y is not None:
                        nx = y
                        break
            if nx is None or not np.all(np.isfinite(nx)):
                msg = (
                    f"simulation stopped at t = {t[i]:.6g} s: the state became non-finite or "
                    "the implicit step did not converge (the motion blew up); the results "
                    "up to that time are kept"
                )
                return ArmTrajectory(t[: i + 1], X[: i + 1], msg, u[: i + 1])
            dv_prev = nx[nq : 2 * nq] - x[nq : 2 * nq]
            x = nx
        X[i + 1] = x
    if controller is not None and t.size:
        u[-1] = u[-1] + np.asarray(controller.step(float(t[-1]), x, r), float)
    return ArmTrajectory(t, X, None, u)
