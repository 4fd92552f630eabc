"""State estimation: filtered differentiator, Luenberger observer, steady-state Kalman
filter, and the observer-based (LQG) closed loop.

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

from ..bondgraph.linear import LinearModel, as_dense
from ..errors import DesignError
from ._util import parse_poles

__all__ = [
    "FilteredDifferentiator",
    "Observer",
    "luenberger",
    "kalman",
    "lqg_closed_loop",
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


@dataclass
class Observer:
    """``x̂' = A x̂ + B u + L (y - C x̂ - D u)``.

    Attributes
    ----------
    L : ndarray, shape (n, p)
    C, D : ndarray
        The measurement rows used.
    outputs : list of str
        The measured outputs.
    eigenvalues : ndarray of complex
        Eigenvalues of ``A - L C``.
    kind : str
        ``"luenberger"`` or ``"kalman"``.
    P : ndarray or None
        Error covariance (Kalman).
    """

    L: np.ndarray
    C: np.ndarray
    D: np.ndarray
    outputs: list[str]
    eigenvalues: np.ndarray
    kind: str = "luenberger"
    P: np.ndarray | None = None

    def linear_model(self, plant: LinearModel) -> LinearModel:
        """The observer as a :class:`LinearModel`: inputs ``[u, y]``, outputs ``x̂``."""
        A = as_dense(plant.A)
        B = as_dense(plant.B)
        n = A.shape[0]
        return LinearModel(
            A - self.L @ self.C,
            np.hstack([B - self.L @ self.D, self.L]),
            np.eye(n),
            np.zeros((n, B.shape[1] + self.L.shape[1])),
            states=[f"{s}_hat" for s in plant.states],
            inputs=list(plant.inputs) + list(self.outputs),
            outputs=[f"{s}_hat" for s in plant.states],
            name=f"{plant.name}-{self.kind}",
        )


def luenberger(model: LinearModel, poles: Any, *, outputs: Any = None) -> Observer:
    """Luenberger observer with the eigenvalues of ``A - L C`` at ``poles``.

    Placement on the dual system ``(Aᵀ, Cᵀ)`` with :func:`flexlink.control.place.place`.
    """
    from .place import place

    C, D, names = measurement_matrix(model, outputs)
    A = as_dense(model.A)
    P = parse_poles(poles)
    res = place(A.T, C.T, P)
    L = res.K.T
    ev = np.linalg.eigvals(A - L @ C)
    return Observer(L, C, D, names, ev[np.lexsort((ev.imag, ev.real))], "luenberger")


def kalman(
    model: LinearModel,
    *,
    outputs: Any = None,
    process_noise: Any = 1.0,
    measurement_noise: Any = 1e-6,
    G: Any = None,
) -> Observer:
    """Steady-state Kalman filter (``control.lqe``).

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
    import control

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
        L, P, E = control.lqe(A, Gm, C, QN, RN)
    except Exception as exc:
        raise DesignError(f"kalman: no stabilising filter Riccati solution: {exc}") from None
    E = np.asarray(E, complex)
    return Observer(
        np.asarray(L, float),
        C,
        D,
        names,
        E[np.lexsort((E.imag, E.real))],
        "kalman",
        np.asarray(P, float),
    )


def lqg_closed_loop(plant: LinearModel, controller: Any, observer: Observer) -> LinearModel:
    """Plant + observer + tracking controller as one :class:`LinearModel`.

    ``u = K (N̄ r e_θ - x̂)``; states ``[x, x̂]``, input ``r``; outputs: the plant's
    outputs and ``V_cmd``. (Integral action and shaping are not included here.)
    """
    controller.check_plant(plant)
    if controller.Ki is not None:
        raise DesignError("lqg_closed_loop does not support integral action")
    A = as_dense(plant.A)
    B = as_dense(plant.B)
    C = as_dense(plant.C)
    D = as_dense(plant.D)
    K = controller.K
    n = A.shape[0]
    e = np.zeros((n, 1))
    e[controller.ref_index, 0] = controller.Nbar
    L, Cm = observer.L, observer.C
    # u = -K xh + K e r ; y_m = Cm x + Dm u
    # xh' = A xh + B u + L (Cm x + Dm u - Cm xh - Dm u) = L Cm x + (A - L Cm) xh + B u
    Acl = np.block([[A, -B @ K], [L @ Cm, A - L @ Cm - B @ K]])
    Bcl = np.vstack([B @ K @ e, B @ K @ e])
    Cu = np.hstack([np.zeros_like(K), -K])
    Du = K @ e
    Cy = np.hstack([C, np.zeros_like(C)]) + D @ Cu
    return LinearModel(
        Acl,
        Bcl,
        np.vstack([Cy, Cu]),
        np.vstack([D @ Du, Du]),
        states=list(plant.states) + [f"{s}_hat" for s in plant.states],
        inputs=["r"],
        outputs=list(plant.outputs) + [f"{u}_cmd" for u in plant.inputs],
        name=f"{plant.name}+lqg",
        roles=dict(plant.roles),
    )
