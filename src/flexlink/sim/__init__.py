"""Time simulation of flexlink models (open and closed loop, single and batched).

API summary (all on :class:`flexlink.core.linear.LinearModel`, any state order;
SI units; default grid ``0, 1 ms, ..., t_end`` including ``t = 0``)

Signals (:mod:`flexlink.sim.signals`, callables vectorised over time)
    ``Step(amplitude, t0=0)``, ``Pulse(amplitude, t0, width)``, ``Ramp(slope, t0)``,
    ``PointToPoint(a, b, duration, t0=0, profile="quintic"|"cycloidal"|"cubic")``,
    ``Sampled(times, values, interp="zoh"|"linear")``, ``Constant(v)``,
    ``as_signal(x)``; signals add and scale (``Step(1) - Step(1, t0=2)``).

Open loop (:mod:`flexlink.sim.linear`)
    ``simulate(model, u, *, t_end=5, dt=1e-3, x0=None, delay=0, vmax=None,
    method="zoh"|"foh"|"ivp") -> SimResult`` — exact ZOH/FOH discretisation
    (``discretize(A, B, dt)``, cached per matrices and dt).
    ``simulate_nonlinear(rhs, x0, u, *, t_end, dt, output=None, method="RK45")``
    — ``solve_ivp``, restarting at input discontinuities.
    ``simulate_graph(graph, u=None, *, t_end, dt, x0)`` — a bond graph directly: exact
    ZOH when linear, ``solve_ivp`` on the engine's nonlinear equations otherwise.

Controllers and closed loop (:mod:`flexlink.sim.controller`, :mod:`flexlink.sim.closed_loop`)
    ``Controller`` (``inputs``, ``references``, ``outputs``, ``dt``, ``reset(y0, r0)``,
    ``step(t, y, r) -> u``) is what the simulator, the batches, the rig and the study
    run; ``LinearController(n_ref, n_x, n_y, n_u, A, B_r, B_x, B_y, B_u, C, D_r, D_x,
    D_y, dt=None)`` is the linear one (add them with ``+``; ``.discretize(Ts)``).
    ``state_feedback(plant, K, *, ref_states="hub_angle", feedforward=None,
    integral=IntegralAction(...), observer=Observer(A, B, ...)) -> LinearController``
    for ``u = K (M r - x̂) + N_ff r - K_i z``, ``dz/dt = y_j - r``.
    ``simulate_loop(plant, controller, reference, *, options=StepOptions(...))`` and
    ``simulate_closed_loop(plant, K, *, reference, ..., options)`` — exact (closed-loop
    ZOH with ``r`` as input) when continuous with no delay/saturation/sampling;
    otherwise stepped (plant ZOH at dt, ``controller.step`` on the grid or every
    ``1/sample_rate`` with ZOH, clip ``±vmax``, delay of whole samples).
    ``closed_loop_matrices(plant, controller) -> (A_cl, B_cl, C_cl, D_cl)`` with state
    ``[x; xc]``, input ``r``, outputs ``[y; u]``; ``closed_loop_arrays`` does the same
    for a stack of plants.

Results (:mod:`flexlink.sim.results`)
    ``SimResult(t, x, y, u, states, outputs, inputs, extra, roles, meta)``:
    ``.output("theta")`` (names or roles), ``.state()``, ``.input()``, ``.signal()``,
    ``.to_dataframe()``, ``.to_csv(path)``, ``.to_parquet(path)`` (atomic).

Batches (:mod:`flexlink.sim.batch`)
    ``batch_step(A, B, C, D, *, amplitude=1, t_end=5, dt=1e-3, reduce=None,
    chunk=None, n_jobs=1)`` — stacked ``(N, n, n)`` closed loops stepped together
    (batched ``expm``, batch on the fast axis); with ``reduce`` only e.g. the step
    metrics (:func:`flexlink.metrics.step_metrics_batch`) of each chunk are kept.

Errors are :class:`SimulationError` (a ``ValueError``) or ``ShapeError``.

Examples
--------
>>> import numpy as np
>>> from flexlink.core.linear import LinearModel
>>> m = LinearModel(np.array([[0.0, 1.0], [0.0, -2.0]]), np.array([[0.0], [2.0]]),
...                 np.eye(2), np.zeros((2, 1)), states=["theta", "w"],
...                 outputs=["theta", "w"], roles={"hub_angle": "theta"})
>>> r = simulate_closed_loop(m, [[5.0, 1.0]], reference=np.deg2rad(80),
...                          options=StepOptions(t_end=10.0))
>>> round(float(np.rad2deg(r.output("theta")[-1])), 3)
80.0
"""

from __future__ import annotations

from .batch import batch_discretize, batch_step, stack_systems
from .closed_loop import (
    IntegralAction,
    LinearController,
    Observer,
    closed_loop_arrays,
    closed_loop_matrices,
    reference_map,
    simulate_closed_loop,
    simulate_loop,
    state_feedback,
)
from .controller import Controller
from .graph import is_nonlinear, simulate_graph
from .linear import (
    SimulationError,
    clear_cache,
    delay_samples,
    discretize,
    propagate,
    simulate,
    simulate_nonlinear,
    time_grid,
)
from .options import StepOptions
from .results import SignalNameError, SimResult
from .signals import (
    Constant,
    FunctionSignal,
    PointToPoint,
    Pulse,
    Ramp,
    Sampled,
    Signal,
    SignalError,
    Step,
    as_signal,
)

__all__ = [
    "Signal",
    "Constant",
    "Step",
    "Pulse",
    "Ramp",
    "PointToPoint",
    "Sampled",
    "FunctionSignal",
    "as_signal",
    "SignalError",
    "SimResult",
    "SignalNameError",
    "SimulationError",
    "time_grid",
    "delay_samples",
    "discretize",
    "clear_cache",
    "propagate",
    "simulate",
    "simulate_nonlinear",
    "simulate_graph",
    "is_nonlinear",
    "LinearController",
    "IntegralAction",
    "Observer",
    "state_feedback",
    "reference_map",
    "closed_loop_matrices",
    "closed_loop_arrays",
    "Controller",
    "StepOptions",
    "simulate_loop",
    "simulate_closed_loop",
    "batch_step",
    "batch_discretize",
    "stack_systems",
]
