"""Linear MPC with hard limits on the voltage and the tip deflection, solved by OSQP.

The plant is ZOH-discretised at the controller period ``T`` (``x⁺ = Φ x + Γ u``). At
every sample the controller solves, in deviations ``x̃ = x − x_s``, ``ũ = u − u_s`` from
the equilibrium that holds the hub at the reference,

.. code-block:: text

    min  Σ_{k=0}^{N-1} (x̃_k' Q x̃_k + ũ_k' R ũ_k) + x̃_N' P x̃_N + Σ_k (ρ₁ s_k + ρ₂ s_k²)
    s.t. x̃_{k+1} = Φ x̃_k + Γ ũ_k,  x̃_0 = x − x_s
         |u_k| ≤ vmax                          (hard)
         |α_k| ≤ alpha_max + s_k,  s_k ≥ 0     (k = 1..N, softened)

with ``P`` the solution of the discrete algebraic Riccati equation for ``(Φ, Γ, Q, R)``,
so that without active constraints the first move is exactly the discrete LQR's
``u = u_s − K x̃``. The QP is set up once in OSQP — condensed by default (the inputs and
slacks are the variables; the prediction is eliminated), or sparse (states as variables
too) — and each sample only updates the linear cost and the bounds (``x̃_0`` and the
reference) and warm-starts from the previous solution shifted by one sample.

Infeasibility: the voltage box is always feasible, and the deflection limit is
softened with an exact L1 penalty ``ρ₁`` (default 1e4 per rad and sample) plus a small
quadratic ``ρ₂`` (default 1e2), so the QP always has a solution; when the deflection
limit cannot be met the slack is positive, the sample is counted in
``softened_samples`` and logged (logger ``flexlink.control.mpc``, level WARNING). For
``ρ₁`` above the largest Lagrange multiplier of the hard problem the softened problem
has the same solution as the hard one whenever the hard one is feasible. If OSQP does
not converge the controller applies the next move of the previous plan (counted in
``fallback_samples``, logged).

The deflection limit is tightened by ten solver tolerances (``10 eps`` rad) and the
returned command is the solver's first move projected on the voltage box (the
projection changes it by at most the solver tolerance), so the applied voltage never
needs clamping and ``|α|`` stays within the limit at every sample.

Examples
--------
>>> from flexlink.models.registry import load_model
>>> lin = load_model("lumped").linearize().dense()
>>> c = mpc(lin, horizon=20, vmax=10.0, alpha_max_deg=10.0)
>>> c.kind, c.horizon, c.dt, c.assumptions()["feedback"]
('mpc', 20, 0.001, 'full state')
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from ..core.linear import LinearModel, as_dense
from ..errors import DesignError
from ..sim.controller import Controller
from ._sampled import steady_target
from ._util import ModalSplit, split_modes

__all__ = ["MPC", "mpc", "default_weights", "SOFT_L1", "SOFT_L2"]

log = logging.getLogger("flexlink.control.mpc")

#: OSQP statuses of the hard problem after which the softened one is solved: primal
#: infeasible (3), primal infeasible inaccurate (4), maximum iterations reached (7)
_RETRY_SOFT = (3, 4, 7)

#: default exact (L1) penalty on the deflection-limit slack, per rad and sample
SOFT_L1 = 1e4
#: default quadratic penalty on the slack
SOFT_L2 = 1e2
#: OSQP tolerance of the first pass (its solution is taken only when polishing succeeds)
EPS_LOOSE = 1e-3


def default_weights(
    plant: LinearModel, *, target: float, vmax: float, alpha_max: float, settling_time: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Bryson-normalised ``(Q, R)`` on the hub angle, the deflection and their rates.

    ``x'Q x = 100 (θ/r)² + (θ̇ T_s/r)² + (α/α_max)² + (α̇ T_s/(2π α_max))²`` with
    ``θ = c_θ x``, ``θ̇ = c_θ A x`` (and the same for ``α``) read through the model's
    hub-angle and tip-deflection outputs, so the weights mean the same on every model
    whatever its states (on ``lumped``, whose states are θ, α, θ̇, α̇, this is the
    diagonal ``diag(100/r², 1/α_max², (T_s/r)², (T_s/2πα_max)²)``); ``R = 1/vmax²``.
    Weighting element coordinates directly (as an earlier version did through
    :func:`~flexlink.control.auto.weight_roles`) gave ``beam`` N = 10 a 66 % overshoot
    and an OSQP problem that hit its iteration limit.

    Examples
    --------
    >>> from flexlink.models.registry import load_model
    >>> lin = load_model("lumped").linearize().dense()
    >>> Q, R = default_weights(lin, target=1.0, vmax=10.0, alpha_max=0.5)
    >>> np.round(np.diag(Q), 6).tolist(), R.tolist()
    ([100.0, 4.0, 1.0, 0.101321], [[0.01]])
    """
    from .simulate import deflection_output, hub_output

    A, C = as_dense(plant.A), as_dense(plant.C)
    ts = settling_time
    rows = [(C[plant.outputs.index(hub_output(plant))], abs(target), abs(target) / ts, 100.0)]
    a_name = deflection_output(plant)
    if a_name is not None and a_name in plant.outputs:
        rows.append((C[plant.outputs.index(a_name)], alpha_max, alpha_max * 2 * math.pi / ts, 1.0))
    Q = np.zeros((plant.n_states, plant.n_states))
    for c, mag, rate_mag, w in rows:
        cd = c @ A
        Q += w * np.outer(c, c) / mag**2 + np.outer(cd, cd) / rate_mag**2
    return 0.5 * (Q + Q.T), np.array([[1.0 / vmax**2]])


class MPC(Controller):
    """Linear MPC of the module docstring (full-state feedback, one input).

    Build it with :func:`mpc`. After a run, :attr:`solve_times` holds the wall time of
    each sample (s), :attr:`softened_samples` and :attr:`fallback_samples` the counts of
    samples that needed the slack or the fallback, :attr:`events` their times.
    """

    kind = "mpc"

    def __init__(
        self,
        plant: LinearModel,
        *,
        horizon: int,
        Q: np.ndarray,
        R: np.ndarray,
        vmax: float,
        alpha_max: float | None,
        rate_hz: float,
        soft_l1: float = SOFT_L1,
        soft_l2: float = SOFT_L2,
        eps: float = 1e-5,
        max_iter: int = 20000,
        formulation: str = "condensed",
        cutoff: float | None = None,
        osqp_settings: Mapping[str, Any] | None = None,
    ) -> None:
        import osqp

        from .simulate import deflection_output, hub_output

        plant = plant.dense()
        if plant.n_inputs != 1:
            raise DesignError(
                f"mpc supports single-input plants; {plant.name!r} has {plant.n_inputs} "
                "inputs (for the arm: give every joint's target, e.g. --target "
                "theta_1=30deg --target theta_2=-20deg, which selects the arm's MPC)"
            )
        if int(horizon) < 2:
            raise DesignError(f"MPC horizon must be >= 2 samples, got {horizon}")
        if not (math.isfinite(vmax) and vmax > 0):
            raise DesignError(f"MPC vmax must be > 0, got {vmax}")
        if alpha_max is not None and not (math.isfinite(alpha_max) and alpha_max > 0):
            raise DesignError(f"MPC alpha_max must be > 0, got {alpha_max}")
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise DesignError(f"MPC rate must be > 0 Hz, got {rate_hz}")
        from ..sim.linear import discretize

        self.plant = plant  # the full plant: the controller reads its state
        self.horizon = N = int(horizon)
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.vmax = float(vmax)
        self.alpha_max = None if alpha_max is None else float(alpha_max)
        self.soft_l1, self.soft_l2 = float(soft_l1), float(soft_l2)
        # the deflection limit tightened by 10 solver tolerances so that it holds at every
        # sample; the voltage needs none (the first move is projected on the box)
        self.eps = float(eps)
        self._backoff_u = 0.0
        self._backoff_a = 0.0 if self.alpha_max is None else 10 * self.eps
        n_full = plant.n_states
        self.Q = np.asarray(Q, float)
        self.R = np.asarray(R, float)
        if self.Q.shape != (n_full, n_full) or self.R.shape != (1, 1):
            raise DesignError(f"MPC weights: Q must be {n_full}x{n_full} and R 1x1")
        A, B, C = as_dense(plant.A), as_dense(plant.B), as_dense(plant.C)
        self.cutoff = None if cutoff is None else float(cutoff)
        self.reduction = _prediction_model(A, self.cutoff)
        red = self.reduction
        if red is not None:  # modal truncation: predict with the slow modes only
            A, B, C = red.A11, red.W @ B, C @ red.V
            Qm = red.V.T @ self.Q @ red.V
        else:
            Qm = self.Q
        n = A.shape[0]
        self.n_model = n
        Phi, G = (np.asarray(a) for a in discretize(A, B, self.dt))
        self.Phi, self.G = Phi, G
        self.Q_model = Qm
        try:
            self.P = scipy.linalg.solve_discrete_are(Phi, G, Qm, self.R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(f"MPC terminal cost: no stabilising DARE solution: {exc}") from exc
        self._K = np.linalg.solve(self.R + G.T @ self.P @ G, G.T @ self.P @ Phi)
        # the terminal (discrete LQR) gain on the plant's states
        self.K = self._K if red is None else self._K @ red.W
        self.c_hub = C[plant.outputs.index(hub_output(plant))]
        a_name = deflection_output(plant)
        if self.alpha_max is not None and a_name is None:
            raise DesignError(f"model {plant.name!r} has no tip-deflection output to constrain")
        self.c_alpha = None if a_name is None else C[plant.outputs.index(a_name)]
        self.inputs = tuple(plant.states)
        self.references = ("theta",)
        self.outputs = tuple(plant.inputs)
        ns = N if self.alpha_max is not None else 0
        if formulation not in ("condensed", "sparse"):
            raise DesignError(
                f"MPC formulation must be 'condensed' or 'sparse', got {formulation!r}"
            )
        self.formulation = formulation
        if formulation == "sparse":
            Pq, q, rows = self._sparse_qp(N, n, ns)
        else:
            Pq, q, rows = self._condensed_qp(N, n, ns)
        self._Acon = sp.vstack(rows, format="csc")
        self._solver = osqp.OSQP()
        l, u = self._bounds(np.zeros(n), np.zeros(n), np.zeros(1))
        # two tolerances: a loose first pass whose polished solution (exact on the active
        # set OSQP found) is taken when polishing succeeds, else a pass to ``eps``
        self._eps_loose = max(self.eps, EPS_LOOSE)
        settings = dict(
            eps_abs=self._eps_loose,
            eps_rel=self._eps_loose,
            polishing=True,
            polish_refine_iter=20,
            warm_starting=True,
            verbose=False,
            max_iter=max_iter,
        )
        settings.update(osqp_settings or {})
        self._two_pass = bool(settings["polishing"]) and settings["eps_abs"] > self.eps
        self.osqp_settings = settings
        self._solver.setup(Pq, q, self._Acon, l, u, **settings)
        # the hard problem (no deflection slack) has an instance of its own without the
        # slack variables: with them fixed at 0 by their bounds, ADMM took thousands of
        # iterations on the samples where the deflection limit becomes active
        self._hard = self._hard_instance(Pq, rows, settings) if ns else None
        self._plan: np.ndarray | None = None
        self._dual: np.ndarray | None = None
        self._r: float | None = None
        self._xs = np.zeros(n)
        self._us = np.zeros(1)
        self.solve_times: list[float] = []
        self.softened_samples = 0
        self.fallback_samples = 0
        self.events: list[dict[str, Any]] = []
        self._softening = False

    # -- QP pieces ----------------------------------------------------------------------
    def _hard_instance(self, Pq: Any, rows: list[Any], settings: dict[str, Any]) -> Any:
        """OSQP for the hard problem: the variables without the slacks, the rows before
        the deflection blocks and one deflection row block with both bounds."""
        import osqp

        m = self._nx + self._nu
        before = [r.tocsc()[:, :m] for r in rows[:-3]]
        alpha = rows[-3].tocsc()[:, :m]  # the same rows as the next block, without slack
        A = sp.vstack(before + [alpha], format="csc")
        solver = osqp.OSQP()
        n = self.n_model
        l, u = self._hard_bounds(*self._bounds(np.zeros(n), np.zeros(n), np.zeros(1), False))
        # one pass to the tolerance eps, not polished: it converges in tens of iterations
        # here, and OSQP prints a line whenever it has nothing to polish
        hard = {**settings, "polishing": False}
        hard.update(
            eps_abs=min(self.eps, settings["eps_abs"]), eps_rel=min(self.eps, settings["eps_rel"])
        )
        solver.setup(Pq[:m, :m].tocsc(), np.zeros(m), A, l, u, **hard)
        return solver

    def _hard_bounds(self, l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The hard instance's bounds from the full problem's: the deflection's lower
        bound from the second deflection block, its upper from the first."""
        N = self.horizon
        r0 = len(l) - 3 * N  # the rows before the deflection blocks
        return (np.r_[l[:r0], l[r0 + N : r0 + 2 * N]], np.r_[u[:r0], u[r0 : r0 + N]])

    def _sparse_qp(self, N: int, n: int, ns: int) -> tuple[Any, np.ndarray, list[Any]]:
        """States and inputs as variables: ``z = [x_1..x_N, u_0..u_{N-1}, s_1..s_N]``."""
        Phi, G = self.Phi, self.G
        nx, nu = n * N, N
        self._nx, self._nu, self._ns = nx, nu, ns
        Pq = sp.block_diag(
            [sp.kron(sp.eye(N - 1), self.Q_model), self.P, sp.kron(sp.eye(N), self.R)]
            + ([self.soft_l2 * sp.eye(ns)] if ns else []),
            format="csc",
        )
        q = np.zeros(nx + nu + ns)  # the slack's L1 cost enters only when softening
        # dynamics: x_{k+1} - Phi x_k - G u_k = 0 (x_0 known: -x_1 + G u_0 = -Phi x0)
        Ax = sp.kron(sp.eye(N), -sp.eye(n)) + sp.kron(sp.eye(N, k=-1), sp.csc_matrix(Phi))
        Bu = sp.kron(sp.eye(N), sp.csc_matrix(G))
        zs = [sp.csc_matrix((nx, ns))] if ns else []
        rows = [sp.hstack([Ax, Bu] + zs)]
        rows.append(
            sp.hstack(
                [sp.csc_matrix((nu, nx)), sp.eye(nu)] + ([sp.csc_matrix((nu, ns))] if ns else [])
            )
        )
        if ns:
            Ca = sp.kron(sp.eye(N), sp.csc_matrix(self.c_alpha.reshape(1, -1)))
            rows.append(sp.hstack([Ca, sp.csc_matrix((N, nu)), -sp.eye(ns)]))  # α - s ≤ amax
            rows.append(sp.hstack([Ca, sp.csc_matrix((N, nu)), sp.eye(ns)]))  # α + s ≥ -amax
            rows.append(sp.hstack([sp.csc_matrix((ns, nx + nu)), sp.eye(ns)]))  # s ≥ 0
        # constraint rows per horizon step (for shifting the duals): dynamics n per step
        self._row_blocks = [(N, n)] + [(N, 1)] * (4 if ns else 1)
        return 2.0 * Pq, q, rows

    def _condensed_qp(self, N: int, n: int, ns: int) -> tuple[Any, np.ndarray, list[Any]]:
        """Inputs (and slacks) only: ``X = S_x x̃_0 + S_u U``, ``z = [u_0..u_{N-1}, s_1..s_N]``."""
        Phi, G = self.Phi, self.G
        Sx = np.zeros((N * n, n))
        Su = np.zeros((N * n, N))
        Pk = np.eye(n)
        for k in range(N):  # x_{k+1} = Phi^(k+1) x_0 + sum_j Phi^(k-j) G u_j
            Pk = Phi @ Pk
            Sx[k * n : (k + 1) * n] = Pk
        powG = [G[:, 0]]
        for _ in range(N - 1):
            powG.append(Phi @ powG[-1])
        for k in range(N):
            for j in range(k + 1):
                Su[k * n : (k + 1) * n, j] = powG[k - j]
        Qbar = scipy.linalg.block_diag(*([self.Q_model] * (N - 1) + [self.P]))
        self._Sx, self._Su = Sx, Su
        self._F = 2.0 * Su.T @ Qbar @ Sx  # q_U = F x̃_0
        H = Su.T @ Qbar @ Su + np.kron(np.eye(N), self.R)
        H = 0.5 * (H + H.T)
        self._nx, self._nu, self._ns = 0, N, ns
        Pq = sp.block_diag(
            [sp.csc_matrix(H)] + ([self.soft_l2 * sp.eye(ns)] if ns else []), format="csc"
        )
        q = np.zeros(N + ns)
        rows = [sp.hstack([sp.eye(N)] + ([sp.csc_matrix((N, ns))] if ns else []))]
        if ns:
            self._CaSx = np.kron(np.eye(N), self.c_alpha.reshape(1, -1)) @ Sx
            CaSu = sp.csc_matrix(np.kron(np.eye(N), self.c_alpha.reshape(1, -1)) @ Su)
            rows.append(sp.hstack([CaSu, -sp.eye(ns)]))
            rows.append(sp.hstack([CaSu, sp.eye(ns)]))
            rows.append(sp.hstack([sp.csc_matrix((ns, N)), sp.eye(ns)]))
        self._row_blocks = [(N, 1)] * (4 if ns else 1)
        return 2.0 * Pq, q, rows

    def _bounds(
        self, x0t: np.ndarray, xs: np.ndarray, us: np.ndarray, soft: bool = True
    ) -> tuple[np.ndarray, ...]:
        N, n = self.horizon, self.n_model
        vb = self.vmax - self._backoff_u
        lu = np.full(N, -vb - us[0])
        uu = np.full(N, vb - us[0])
        if self.formulation == "sparse":
            beq = np.zeros(N * n)
            beq[:n] = -self.Phi @ x0t
            parts_l, parts_u = [beq, lu], [beq, uu]
            free = np.zeros(N)
        else:
            parts_l, parts_u = [lu], [uu]
            free = self._CaSx @ x0t if self._ns else np.zeros(N)
        if self._ns:
            a_s = float(self.c_alpha @ xs)
            am = self.alpha_max - self._backoff_a
            parts_l += [np.full(N, -np.inf), -am - a_s - free, np.zeros(N)]
            s_max = np.full(N, np.inf if soft else 0.0)  # hard pass: slack fixed at 0
            parts_u += [am - a_s - free, np.full(N, np.inf), s_max]
        return np.concatenate(parts_l), np.concatenate(parts_u)

    def _update_qp(self, x0t: np.ndarray, soft: bool) -> Any:
        """Set the QP of this sample; return the instance to solve (the hard one, without
        the slack variables, unless ``soft``)."""
        l, u = self._bounds(x0t, self._xs, self._us, soft=soft)
        m = self._nx + self._nu
        if self.formulation == "condensed":
            q = np.r_[self._F @ x0t, np.zeros(self._ns)]
        else:
            q = np.zeros(m + self._ns)
        if self._hard is not None and not soft:
            lh, uh = self._hard_bounds(l, u)
            self._hard.update(q=q[:m], l=lh, u=uh)
            if self._plan is not None:  # the plan shifted by a sample
                self._hard.warm_start(x=self._plan[:m])
            return self._hard
        q[m:] = self.soft_l1 if soft else 0.0
        self._solver.update(q=q, l=l, u=u)
        if self._plan is not None:  # primal and dual plan shifted by a sample
            if self._dual is not None:
                self._solver.warm_start(x=self._plan, y=self._dual)
            else:
                self._solver.warm_start(x=self._plan)
        return self._solver

    def _set_reference(self, r: float) -> None:
        if self._r is not None and r == self._r:
            return
        xs, us = steady_target(self.Phi, self.G, self.c_hub, r, discrete=True)
        if abs(us[0]) >= self.vmax:
            raise DesignError(
                f"holding the reference {math.degrees(r):g} deg needs {us[0]:.3g} V, beyond vmax"
            )
        self._xs, self._us, self._r = xs, us, r

    def model_state(self, x: Any) -> np.ndarray:
        """The prediction model's state for the plant state ``x`` (``W x`` when reduced)."""
        x = np.asarray(x, float)
        return x if self.reduction is None else self.reduction.W @ x

    def solve(self, x: np.ndarray, r: float) -> tuple[np.ndarray, dict[str, Any]]:
        """Solve the QP for plant state ``x`` and reference ``r``; return ``(u_0, info)``."""
        self._set_reference(float(r))
        x0t = self.model_state(x) - self._xs
        # first the hard problem (slack fixed at 0: better scaled for ADMM than the exact
        # penalty); only if it is infeasible (or does not converge) the softened one
        solver = self._update_qp(x0t, soft=False)
        res = self._solve_accurate(solver)
        softened = False
        if self._ns and res.info.status_val in _RETRY_SOFT:
            solver = self._update_qp(x0t, soft=True)
            res = self._solve_accurate(solver)
            softened = True
        status = res.info.status
        ok = res.info.status_val in (1, 2)  # solved, solved inaccurate
        nx, nu = self._nx, self._nu
        if ok and np.all(np.isfinite(res.x)):
            z = res.x
            if z.size < nx + nu + self._ns:  # the hard instance: no slack, its own rows
                z = np.r_[z, np.zeros(self._ns)]
                self._dual = None
            else:
                self._dual = self._shift_dual(res.y)
            u0 = z[nx] + self._us[0]
            slack = float(np.max(z[nx + nu :])) if self._ns else 0.0
            self._plan = self._shift(z)
        else:
            slack = 0.0
            z = self._plan
            if z is None:
                u0 = float((self._us - self._K @ x0t)[0])
            else:
                u0 = z[nx] + self._us[0]
        u0 = float(np.clip(u0, -self.vmax, self.vmax))
        return np.array([u0]), {"status": status, "ok": ok, "slack": slack, "softened": softened}

    def _shift(self, z: np.ndarray) -> np.ndarray:
        """The plan shifted by one sample (warm start), the last step repeated."""
        n, N = self.n_model, self.horizon
        nx, nu = self._nx, self._nu
        U = z[nx : nx + nu]
        S = z[nx + nu :]
        Us = np.r_[U[1:], U[-1:]]
        Ss = np.r_[S[1:], S[-1:]] if S.size else S
        if not nx:
            return np.r_[Us, Ss]
        X = z[:nx].reshape(N, n)
        Xs = np.vstack([X[1:], X[-1:]])
        return np.r_[Xs.ravel(), Us, Ss]

    def _solve_accurate(self, solver: Any) -> Any:
        """OSQP at the loose tolerance; if its solution could not be polished, continue
        (warm) to the tolerance ``eps``. The hard instance runs one pass to ``eps``."""
        res = solver.solve(raise_error=False)
        if solver is self._hard:
            return res
        if not self._two_pass or (res.info.status_val == 1 and res.info.status_polish == 1):
            return res
        if res.info.status_val in (3, 4):  # infeasible: nothing to refine
            return res
        solver.update_settings(eps_abs=self.eps, eps_rel=self.eps)
        try:
            res = solver.solve(raise_error=False)
        finally:
            solver.update_settings(eps_abs=self._eps_loose, eps_rel=self._eps_loose)
        return res

    def _shift_dual(self, y: np.ndarray) -> np.ndarray:
        """The constraint multipliers shifted by one sample, block by block."""
        out, i = [], 0
        for steps, width in self._row_blocks:
            b = y[i : i + steps * width].reshape(steps, width)
            out.append(np.vstack([b[1:], b[-1:]]).ravel())
            i += steps * width
        return np.concatenate(out)

    # -- the Controller contract --------------------------------------------------------
    def reset(self, y0: np.ndarray, r0: np.ndarray) -> None:
        self._plan = None
        self.solve_times = []
        self.softened_samples = 0
        self.fallback_samples = 0
        self.events = []
        self._softening = False

    def step(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        u, info = self.solve(np.asarray(y, float).ravel(), float(np.asarray(r).ravel()[0]))
        self.solve_times.append(time.perf_counter() - t0)
        if not info["ok"]:
            self.fallback_samples += 1
            self.events.append({"t": float(t), "event": "fallback", "status": info["status"]})
            log.warning(
                "MPC t=%.4f s: OSQP status %r; applying the previous plan", t, info["status"]
            )
        elif info["slack"] > max(self._backoff_a, 1e-9):
            self.softened_samples += 1
            self.events.append({"t": float(t), "event": "softened", "slack_rad": info["slack"]})
            if not self._softening:
                log.warning(
                    "MPC t=%.4f s: deflection limit softened (slack %.3g deg in the prediction)",
                    t,
                    math.degrees(info["slack"]),
                )
            self._softening = True
        else:
            self._softening = False
        return u

    def closed_loop_eigenvalues(self, plant: LinearModel) -> np.ndarray:
        """Equivalent continuous eigenvalues ``ln(z)/T`` of the loop while no constraint is
        active (the terminal discrete LQR ``u = u_s − K x̃``) on ``plant``."""
        from ._sampled import sampled_loop_eigenvalues

        return sampled_loop_eigenvalues(plant, self.dt, -self.K)

    def solve_time_stats(self) -> dict[str, float]:
        """``{"median": ..., "max": ...}`` of the per-sample solve times of the last run (s)."""
        if not self.solve_times:
            return {"median": math.nan, "max": math.nan}
        a = np.asarray(self.solve_times)
        return {"median": float(np.median(a)), "max": float(np.max(a))}

    def prediction_model_info(self) -> dict[str, Any]:
        """Order of the prediction model, the cutoff and the fastest kept/dropped modes."""
        A = as_dense(self.plant.A)
        ev = np.abs(np.linalg.eigvals(A))
        if self.reduction is None:
            return {
                "states": self.n_model,
                "plant_states": self.plant.n_states,
                "reduced": False,
                "cutoff_rad_s": self.cutoff,
                "fastest_kept_rad_s": float(ev.max()) if ev.size else 0.0,
                "slowest_dropped_rad_s": "not applicable: no mode dropped",
            }
        kept = ev[ev <= self.cutoff]
        return {
            "states": self.n_model,
            "plant_states": self.plant.n_states,
            "reduced": True,
            "cutoff_rad_s": self.cutoff,
            "fastest_kept_rad_s": float(kept.max()),
            "slowest_dropped_rad_s": float(ev[ev > self.cutoff].min()),
        }

    def assumptions(self) -> dict[str, Any]:
        return {
            "feedback": "full state",
            "sensors": list(self.inputs),
            "estimator": "none (the full state is read)",
            "model": f"{self.plant.name} ZOH-discretised at {self.rate_hz:g} Hz"
            + (
                ""
                if self.reduction is None
                else f", modal truncation to {self.n_model} of {self.plant.n_states} states "
                f"(modes up to {self.cutoff:.4g} rad/s)"
            ),
            "constraints": {
                "vmax": self.vmax,
                "alpha_max_deg": None if self.alpha_max is None else math.degrees(self.alpha_max),
                "softening": {"l1": self.soft_l1, "l2": self.soft_l2},
            },
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "dt": self.dt,
            "horizon": self.horizon,
            "Q": self.Q.tolist(),
            "R": self.R.tolist(),
            "K_terminal": self.K.tolist(),
            "states": list(self.inputs),
            "formulation": self.formulation,
            "prediction_model": self.prediction_model_info(),
            "assumptions": self.assumptions(),
        }


def mpc(
    plant: LinearModel,
    *,
    horizon: int = 50,
    vmax: float = 10.0,
    alpha_max_deg: float | None = 10.0,
    Q: Any = None,
    R: Any = None,
    rate_hz: float = 1000.0,
    target_deg: float = 80.0,
    soft_l1: float = SOFT_L1,
    soft_l2: float = SOFT_L2,
    eps: float = 1e-5,
    formulation: str = "condensed",
    cutoff_hz: float | str | None = "nyquist",
    osqp_settings: Mapping[str, Any] | None = None,
) -> MPC:
    """Build an :class:`MPC` on ``plant``.

    Parameters
    ----------
    horizon : int, default 50
        Prediction horizon, samples.
    vmax : float, default 10
        Hard voltage limit, V.
    alpha_max_deg : float or None, default 10
        Tip-deflection limit, degrees (softened; ``None``: no deflection constraint).
    Q, R : weight, optional
        As for :func:`~flexlink.control.lqr.lqr` (``"diag(...)"``, a number, a matrix);
        default :func:`default_weights`.
    rate_hz : float, default 1000
        Controller rate (the rig's), Hz.
    target_deg : float
        Only used to normalise the default weights.
    soft_l1, soft_l2 : float
        Slack penalties of the softened deflection limit.
    formulation : {"condensed", "sparse"}, default "condensed"
        ``"condensed"``: the inputs (and slacks) are the only variables, the prediction
        ``X = S_x x̃_0 + S_u U`` eliminated (N + N variables; fast on large models);
        ``"sparse"``: the states are variables too, tied by the dynamics as equalities.
    eps : float, default 1e-5
        OSQP's absolute and relative tolerance (the solution is then polished); the
        deflection limit is tightened by ``10 eps`` rad so that it holds at every sample
        despite the tolerance.
    cutoff_hz : float, "nyquist" or None, default "nyquist"
        Prediction model: the plant's modes with ``|λ| ≤ 2π cutoff_hz`` (modal
        truncation by an ordered Schur form, :func:`~flexlink.control._util.split_modes`);
        ``"nyquist"``: the modes below half the controller rate (faster ones cannot be
        acted on at that rate and alias in the discretised prediction); ``None``: the
        full model. The controller still reads the full state (projected on the kept
        modes) and the limits are imposed on the reduced model's ``u`` and ``α``; on the
        plant ``α`` then differs by what the dropped modes contribute (checked in the
        tests and by ``bench-controllers``).
    osqp_settings : mapping, optional
        OSQP settings replacing the defaults (``eps_abs = eps_rel = eps``, polishing
        with 20 refinement steps, warm start, ``max_iter = 20000``).
    """
    from .lqr import parse_weight

    plant = plant.dense()
    am = None if alpha_max_deg is None else math.radians(alpha_max_deg)
    Qd, Rd = default_weights(
        plant, target=math.radians(target_deg), vmax=vmax, alpha_max=am or math.radians(10.0)
    )
    Qm = Qd if Q is None else parse_weight(Q, plant.n_states, name="Q")
    Rm = Rd if R is None else parse_weight(R, 1, name="R")
    if cutoff_hz == "nyquist":
        cutoff = math.pi * float(rate_hz)
    elif cutoff_hz is None:
        cutoff = None
    elif isinstance(cutoff_hz, str):
        raise DesignError(f"MPC cutoff_hz must be a number, 'nyquist' or None, got {cutoff_hz!r}")
    else:
        cutoff = 2 * math.pi * float(cutoff_hz)
    return MPC(
        plant,
        horizon=horizon,
        Q=Qm,
        R=Rm,
        vmax=vmax,
        alpha_max=am,
        rate_hz=rate_hz,
        soft_l1=soft_l1,
        soft_l2=soft_l2,
        eps=eps,
        formulation=formulation,
        cutoff=cutoff,
        osqp_settings=osqp_settings,
    )


def _prediction_model(A: np.ndarray, cutoff: float | None) -> ModalSplit | None:
    """The modal split for a prediction model with the modes ``|λ| ≤ cutoff``, or ``None``
    when no mode is faster (or no cutoff is given)."""
    if cutoff is None:
        return None
    if not (math.isfinite(cutoff) and cutoff > 0):
        raise DesignError(f"MPC model cutoff must be > 0 rad/s, got {cutoff}")
    m = split_modes(A, cutoff)
    if m.k == m.n:
        return None
    if m.k == 0:
        raise DesignError(f"MPC model cutoff {cutoff:g} rad/s keeps no mode of the plant")
    return m
