"""State estimation: filtered differentiator, Luenberger observer, steady-state Kalman
filters (continuous and discrete), all returning the simulator's one
:class:`~flexlink.sim.closed_loop.Observer`; a design runs with one through
``StateFeedback.controller(plant, observer=...)`` (LQG).

The rig measures θ (encoder) and α (strain gauge) and differentiates them to get
θ̇ and α̇ (Section 5.5). :class:`FilteredDifferentiator` is that estimator with a
first-order filter ``s ω_c / (s + ω_c)``; the observers estimate every state of the
model from the measured outputs and the applied input.

Examples
--------
>>> import numpy as np
>>> d = FilteredDifferentiator(omega_c=200.0, dt=1e-3)
>>> est = [d.update([0.001 * k, 0.0]) for k in range(200)]
>>> np.round(est[-1], 4).tolist()  # position passes through, the rate of a 1 rad/s ramp
[0.199, 0.0, 1.0, 0.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.linear import LinearModel, as_dense
from ..errors import DesignError
from ..sim.closed_loop import Observer
from ._util import parse_poles

__all__ = [
    "FilteredDifferentiator",
    "Observer",
    "luenberger",
    "kalman",
    "discrete_kalman",
    "differentiator_observer",
    "measurement_matrix",
]


@dataclass
class FilteredDifferentiator:
    """Estimate ``[y, ẏ]`` from sampled measurements ``y`` (one or more channels).

    Continuous form: ``ẇ = ω_c (y - w)``, ``ŷ' = ω_c (y - w)`` (the transfer function
    ``s ω_c / (s + ω_c)``). Discrete form (``dt`` given): the exact ZOH discretisation
    of the filter state, ``w ← w + a (y - w)`` with ``a = 1 - e^{-ω_c dt}`` and rate
    ``(a / dt)(y - w)`` (exact on a sampled ramp; ``a/dt → ω_c`` as ``dt → 0``).

    Parameters
    ----------
    omega_c : float
        Filter corner (rad/s), e.g. 200 rad/s.
    dt : float, optional
        Sample time for :meth:`update` (the rig runs at 1 kHz: 1e-3).
    """

    omega_c: float
    dt: float | None = None
    _w: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.omega_c) and self.omega_c > 0):
            raise DesignError(f"omega_c must be positive, got {self.omega_c}")
        if self.dt is not None and not (math.isfinite(self.dt) and self.dt > 0):
            raise DesignError(f"dt must be positive, got {self.dt}")

    def reset(self, y0: Any = None) -> None:
        self._w = None if y0 is None else np.asarray(y0, dtype=float).copy()

    def update(self, y: Any) -> np.ndarray:
        """Feed one sample; return ``[y..., ẏ...]`` (positions then rates)."""
        if self.dt is None:
            raise DesignError("FilteredDifferentiator.update needs dt")
        y = np.asarray(y, dtype=float).ravel()
        if self._w is None:
            self._w = y.copy()
        a = 1.0 - math.exp(-self.omega_c * self.dt)
        # gain a/dt (-> omega_c as dt -> 0) makes the rate of a sampled ramp exact
        rate = (a / self.dt) * (y - self._w)
        self._w = self._w + a * (y - self._w)
        return np.concatenate([y, rate])

    def linear_model(self, channels: int = 2) -> LinearModel:
        """The continuous estimator as a :class:`LinearModel` (inputs y, outputs [y, ẏ])."""
        wc = self.omega_c
        eye = np.eye(channels)
        return LinearModel(
            -wc * eye,
            wc * eye,
            np.vstack([np.zeros((channels, channels)), -wc * eye]),
            np.vstack([eye, wc * eye]),
            states=[f"w{i}" for i in range(channels)],
            inputs=[f"y{i}" for i in range(channels)],
            outputs=[f"y{i}" for i in range(channels)] + [f"y{i}_dot" for i in range(channels)],
            name="filtered-differentiator",
        )


def measurement_matrix(
    model: LinearModel, outputs: Any = None
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(C, D, names)`` for the measured outputs (names or roles; default θ and α)."""
    if outputs is None:
        outputs = [o for o in ("hub_angle_output", "tip_deflection_output") if o in model.roles]
        if not outputs:
            outputs = list(model.outputs)
    idx = [model.output_index(o) for o in outputs]
    C = as_dense(model.C)[idx, :]
    D = as_dense(model.D)[idx, :]
    return C, D, [model.outputs[i] for i in idx]


def luenberger(model: LinearModel, poles: Any, *, outputs: Any = None) -> Observer:
    """Luenberger observer with the eigenvalues of ``A - L C`` at ``poles``.

    Placement on the dual system ``(Aᵀ, Cᵀ)`` with :func:`flexlink.control.place.place`.
    """
    from ._system import as_linear_model
    from .place import place

    model = as_linear_model(model, fn="luenberger")  # also a control/scipy StateSpace
    C, D, names = measurement_matrix(model, outputs)
    A = as_dense(model.A)
    P = parse_poles(poles)
    res = place(A.T, C.T, P)
    L = res.K.T
    ev = np.linalg.eigvals(A - L @ C)
    return _gain_observer(model, L, C, D, names, ev[np.lexsort((ev.imag, ev.real))], "luenberger")


def kalman(
    model: LinearModel,
    *,
    outputs: Any = None,
    process_noise: Any = 1.0,
    measurement_noise: Any = 1e-6,
    G: Any = None,
) -> Observer:
    """Steady-state Kalman filter (:func:`flexlink.control.lqr.lqe`, python-control's ``lqe``).

    Parameters
    ----------
    process_noise : float or array
        Intensity ``Q_N`` of the process noise entering through ``G`` (default: the input
        matrix ``B``, i.e. noise on the motor voltage, V²·s).
    measurement_noise : float or array
        Intensity ``R_N`` of the measurement noise (rad²·s), scalar or p x p.
    G : array_like, optional
        Noise input matrix (n x k).
    """
    from ._system import as_linear_model
    from .lqr import lqe

    model = as_linear_model(model, fn="kalman")  # also a control/scipy StateSpace
    C, D, names = measurement_matrix(model, outputs)
    A = as_dense(model.A)
    Gm = as_dense(model.B) if G is None else np.asarray(G, float).reshape(A.shape[0], -1)
    k = Gm.shape[1]
    p = C.shape[0]
    QN = np.atleast_2d(np.asarray(process_noise, float))
    QN = QN * np.eye(k) if QN.size == 1 else QN
    RN = np.atleast_2d(np.asarray(measurement_noise, float))
    RN = RN * np.eye(p) if RN.size == 1 else RN
    if np.min(np.linalg.eigvalsh(RN)) <= 0:
        raise DesignError("measurement_noise must be positive definite")
    try:
        L, P, E = lqe(A, Gm, C, QN, RN)
    except DesignError as exc:
        raise DesignError(f"kalman: no stabilising filter Riccati solution: {exc}") from exc
    E = np.asarray(E, complex)
    return _gain_observer(
        model,
        np.asarray(L, float),
        C,
        D,
        names,
        E[np.lexsort((E.imag, E.real))],
        "kalman",
        np.asarray(P, float),
    )


def _gain_observer(
    model: LinearModel,
    L: np.ndarray,
    C: np.ndarray,
    D: np.ndarray,
    names: list[str],
    eigenvalues: np.ndarray,
    kind: str,
    P: np.ndarray | None = None,
) -> Observer:
    """``x̂' = A x̂ + B u + L (y - C x̂ - D u)`` as the simulator's :class:`Observer`."""
    A = as_dense(model.A)
    B = as_dense(model.B)
    return Observer(
        A - L @ C,
        np.hstack([B - L @ D, L]),
        outputs=names,
        L=L,
        C=C,
        D=D,
        eigenvalues=eigenvalues,
        kind=kind,
        P=P,
    )


def discrete_kalman(
    model: LinearModel,
    dt: float,
    *,
    outputs: Any = None,
    input_noise: float = 0.5,
    measurement_noise: Any = None,
) -> Observer:
    """Steady-state discrete Kalman filter (current estimator) at the sample period ``dt``.

    ``x̂⁺[k] = x̂⁻[k] + M (y[k] − C x̂⁻[k])``, ``x̂⁻[k+1] = Φ x̂⁺[k] + Γ u[k]`` with ``Φ, Γ``
    the exact ZOH discretisation of the model and ``M`` the steady-state gain of the
    discrete Riccati equation (:func:`scipy.linalg.solve_discrete_are`); the process
    noise enters through ``B`` with standard deviation ``input_noise`` (V). The estimate
    used by the controller is the posterior ``x̂⁺`` (so the observer has a direct term).

    Parameters
    ----------
    model : LinearModel
        The design model.
    dt : float
        Sample period (s).
    outputs : sequence of str, optional
        Measured outputs (default: the hub-angle and tip-deflection outputs).
    input_noise : float, default 0.5
        Standard deviation of the unmodelled input disturbance (V).
    measurement_noise : array_like, optional
        Standard deviations of the measurements (rad), default the rig's encoder
        quantisation (2π/4096/√12) and strain-gauge noise (5 mV / 16.5 V/rad).

    Returns
    -------
    Observer
        Discrete (``dt`` set); ``L`` holds ``M``, ``eigenvalues`` those of ``(I − M C) Φ``.
    """
    import scipy.linalg as sla

    from ..sim.linear import discretize

    if not (math.isfinite(dt) and dt > 0):
        raise DesignError(f"Kalman filter: dt must be > 0, got {dt}")
    try:
        C, D, names = measurement_matrix(model, outputs)
    except (KeyError, ValueError) as exc:
        raise DesignError(
            f"Kalman estimator: model {model.name!r} needs hub-angle and tip-deflection "
            f"outputs ({exc})"
        ) from exc
    if np.any(D):
        raise DesignError("Kalman estimator: measured outputs must not depend on the input")
    if measurement_noise is None:
        measurement_noise = [2 * math.pi / 4096 / math.sqrt(12), 0.005 / 16.5][: C.shape[0]]
    sig = np.broadcast_to(np.asarray(measurement_noise, float), (C.shape[0],))
    if not (input_noise > 0 and np.all(sig > 0)):
        raise DesignError("Kalman estimator: noise levels must be > 0")
    A, B = as_dense(model.A), as_dense(model.B)
    Phi, Gam = discretize(A, B, dt)[:2]
    n = A.shape[0]
    Qd = Gam @ Gam.T * input_noise**2 + 1e-12 * np.eye(n)
    Rm = np.diag(sig**2)
    try:
        P = sla.solve_discrete_are(Phi.T, C.T, Qd, Rm)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"Kalman estimator: no stabilising Riccati solution ({exc})") from exc
    M = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rm)
    IMC = np.eye(n) - M @ C
    ev = np.linalg.eigvals(IMC @ Phi)
    return Observer(
        Phi @ IMC,
        np.hstack([Gam, Phi @ M]),
        outputs=names,
        dt=float(dt),
        C_est=IMC,
        D_est=M,
        L=M,
        C=C,
        D=D,
        eigenvalues=ev[np.lexsort((ev.imag, ev.real))],
        kind="kalman-discrete",
        P=P,
    )


def differentiator_observer(
    model: LinearModel,
    dt: float,
    state_map: Any,
    *,
    omega_c: float = 200.0,
    outputs: Any = None,
) -> Observer:
    """The rig's estimator (Section 5.5) as an :class:`Observer`: measured outputs pass
    through, their rates come from :class:`FilteredDifferentiator` (exact ZOH form).

    Parameters
    ----------
    model : LinearModel
        The design model.
    dt : float
        Sample period (s).
    state_map : sequence of str
        For each state of ``model``: the name of a measured output (the state is that
        measurement) or ``"<output>_dot"`` (its filtered rate).
    omega_c : float, default 200
        Filter corner (rad/s).
    outputs : sequence of str, optional
        Measured outputs (default: the hub-angle and tip-deflection outputs).
    """
    C, _, names = measurement_matrix(model, outputs)
    FilteredDifferentiator(omega_c, dt)  # validates
    k = len(names)
    n = model.n_states
    if len(state_map) != n:
        raise DesignError(f"state_map has {len(state_map)} entries; the model has {n} states")
    a = 1.0 - math.exp(-omega_c * dt)
    Ce = np.zeros((n, k))
    De = np.zeros((n, k))
    for i, s in enumerate(state_map):
        base = s[:-4] if s.endswith("_dot") else s
        if base not in names:
            raise DesignError(f"state {model.states[i]!r}: {s!r} is not a measured output {names}")
        j = names.index(base)
        if s.endswith("_dot"):
            Ce[i, j] = -a / dt
            De[i, j] = a / dt
        else:
            De[i, j] = 1.0
    m = model.n_inputs
    return Observer(
        (1.0 - a) * np.eye(k),
        np.hstack([np.zeros((k, m)), a * np.eye(k)]),
        outputs=names,
        dt=float(dt),
        C_est=Ce,
        D_est=De,
        x0_y=np.eye(k),
        kind="differentiator",
    )
