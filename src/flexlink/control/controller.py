"""The tracking controller of Figs. 5.10/5.12 and its closed loop.

The thesis feeds back ``u = K (x_ref - x)`` with ``x_ref = θ_ref`` at the hub-angle
state and zeros elsewhere. :class:`StateFeedback` implements that structure, found by
name (``roles["hub_angle"]``) whatever the model's state order, and optionally

- a reference feed-forward ``N̄`` (``x_ref = N̄ θ_ref e_θ``) chosen so that the DC gain
  from ``θ_ref`` to ``θ`` is one (:func:`with_feedforward`);
- integral action ``u += K_i ∫(θ_ref - θ) dt`` (:func:`lqr_integral`);
- an input shaper on the reference (:mod:`flexlink.control.shaping`).

:meth:`StateFeedback.controller` turns the design into the one runnable controller
object (:class:`flexlink.sim.closed_loop.LinearController`, optionally with an
observer); :meth:`StateFeedback.closed_loop` is that controller's closed loop.

Both remove the steady-state error that the structure leaves on models whose hub
does not integrate (the thesis's Rayleigh model, Table 5.2's 0.23 %).

Examples
--------
>>> import numpy as np
>>> from flexlink.core.linear import LinearModel
>>> A = np.array([[0.0, 1.0], [-1.0, -1.0]]); B = np.array([[0.0], [1.0]])
>>> plant = LinearModel(A, B, np.eye(2), np.zeros((2, 1)), states=["th", "w"],
...                     outputs=["theta", "w"], roles={"hub_angle": "th"})
>>> c = StateFeedback(np.array([[1.0, 0.5]]), ["th", "w"], "th")
>>> round(c.steady_state_error_pct(plant), 6)   # DC gain 1/2: 50 % error
50.0
>>> round(with_feedforward(c, plant).steady_state_error_pct(plant), 9)
0.0
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..core.linear import LinearModel, as_dense
from ..errors import DesignError
from ..sim.closed_loop import LinearController
from ._util import as_gain, hub_index
from .shaping import Shaper

__all__ = [
    "StateFeedback",
    "with_feedforward",
    "lqr_integral",
    "controller_from_dict",
]


@dataclass
class StateFeedback:
    """``u = K (N̄ r e_θ - x) + K_i z``, ``ż = r_s - θ`` (``r_s`` the shaped reference).

    Attributes
    ----------
    K : ndarray, shape (m, n)
        State-feedback gain on the plant states named ``states``.
    states : list of str
        The plant state names ``K`` refers to (checked against the plant).
    ref_state : str
        The hub-angle state that receives the reference.
    Nbar : float, default 1.0
        Reference feed-forward scale (1 = the thesis's structure).
    Ki : ndarray of shape (m, 1) or None
        Integral gain on the hub-angle error.
    shaper : Shaper or None
        Input shaper applied to the reference.
    kind : str
        How it was designed (``lqr``, ``place``, ``auto``, ``file``).
    info : dict
        Design data (Q, R, requested poles, ...), JSON-able.
    """

    K: np.ndarray
    states: list[str]
    ref_state: str
    Nbar: float = 1.0
    Ki: np.ndarray | None = None
    shaper: Shaper | None = None
    kind: str = "state-feedback"
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.states = list(self.states)
        self.K = as_gain(self.K, np.atleast_2d(np.asarray(self.K)).shape[0], len(self.states))
        if self.ref_state not in self.states:
            raise DesignError(f"reference state {self.ref_state!r} is not among {self.states}")
        if self.Ki is not None:
            self.Ki = np.asarray(self.Ki, dtype=float).reshape(self.K.shape[0], 1)
        self.Nbar = float(self.Nbar)

    # -- structure -----------------------------------------------------------
    @property
    def n_inputs(self) -> int:
        return int(self.K.shape[0])

    @property
    def ref_index(self) -> int:
        return self.states.index(self.ref_state)

    @property
    def has_integral(self) -> bool:
        return self.Ki is not None

    def check_plant(self, plant: LinearModel) -> None:
        """Raise :class:`DesignError` unless ``plant`` has this controller's states."""
        if list(plant.states) != self.states:
            raise DesignError(
                f"controller is for states {self.states}, but model {plant.name!r} has "
                f"{list(plant.states)}; map the gains with flexlink.control.map_gains"
            )
        if plant.n_inputs != self.n_inputs:
            raise DesignError(
                f"controller has {self.n_inputs} outputs but model {plant.name!r} has "
                f"{plant.n_inputs} inputs"
            )

    def controller(self, plant: LinearModel, *, observer: Any = None) -> LinearController:
        """This design as the runnable :class:`~flexlink.sim.closed_loop.LinearController`.

        The one translation of a state-feedback design into the loop that the simulator,
        the batch and Monte Carlo paths, the rig and the study run: ``x_ref = N̄ r e_θ``,
        the integral ``ż = r − θ`` with ``u += K_i z`` (the simulator's
        :class:`~flexlink.sim.closed_loop.IntegralAction` state is ``−z``, the integral
        of ``θ − r``, with ``u −= K_i (−z)``: the same loop), and optionally an observer (continuous, or discrete
        at the rig's rate: then the whole controller is discrete). The shaper acts on the
        reference (:meth:`reference`), outside the controller.
        """
        from ..sim.closed_loop import IntegralAction, state_feedback

        self.check_plant(plant)
        n = plant.n_states
        M = np.zeros((n, 1))
        M[self.ref_index, 0] = self.Nbar
        integral = None
        if self.Ki is not None:
            # integrate the measured hub angle where an output is exactly that state (the
            # rig measures it), else the state itself
            src = self.ref_state
            name = plant.roles.get("hub_angle_output")
            if isinstance(name, str) and name in plant.outputs:
                j = plant.output_index(name)
                row = np.zeros(n)
                row[self.ref_index] = 1.0
                if np.array_equal(as_dense(plant.C)[j], row) and not np.any(as_dense(plant.D)[j]):
                    src = name
            integral = IntegralAction(output=src, gain=self.Ki[:, 0])
        ref_name = plant.roles.get("hub_angle_output", self.ref_state)
        return state_feedback(
            plant,
            self.K,
            ref_states=M,
            integral=integral,
            observer=observer,
            references=[ref_name if isinstance(ref_name, str) else self.ref_state],
            kind=self.kind,
        )

    def closed_loop(self, plant: LinearModel, *, observer: Any = None) -> LinearModel:
        """The closed loop from the (shaped) reference ``r`` (rad) as a :class:`LinearModel`.

        Built from :meth:`controller` by
        :func:`~flexlink.sim.closed_loop.closed_loop_matrices`. States: the plant's, then
        ``"integral"`` if there is integral action (the integral of ``θ − r``), then the
        observer's ``"<state>_hat"`` (with an observer: LQG). Outputs: the plant's
        outputs, then the control voltage(s) named after the plant inputs with the
        suffix ``"_cmd"`` (``"V_cmd"``). Shaping is not part of this LTI model: apply
        :meth:`reference` to the reference.
        """
        from ..sim.closed_loop import closed_loop_matrices

        ctrl = self.controller(plant, observer=observer)
        A, B, C, D = closed_loop_matrices(plant, ctrl)
        names = []
        for nm in ctrl.state_names:
            if nm.startswith("z["):
                names.append("integral")
            elif nm.startswith("xhat") and ctrl.n_c and observer is not None:
                i = int(nm[4:])
                names.append(f"{plant.states[i]}_hat" if i < plant.n_states else nm)
            else:
                names.append(nm)
        return LinearModel(
            A,
            B,
            C,
            D,
            states=list(plant.states) + names,
            inputs=["r"],
            outputs=list(plant.outputs) + [f"{u}_cmd" for u in plant.inputs],
            name=f"{plant.name}+{self.kind}" + ("+observer" if observer is not None else ""),
            roles=dict(plant.roles),
            params=dict(plant.params),
            meta={"controller": self.to_dict()},
        )

    def closed_loop_eigenvalues(self, plant: LinearModel) -> np.ndarray:
        ev = np.linalg.eigvals(as_dense(self.closed_loop(plant).A))
        return ev[np.lexsort((ev.imag, ev.real))]

    def reference(self, target: float, t: Any) -> np.ndarray:
        """The reference samples for a step of ``target`` rad at ``t = 0`` (shaped if set)."""
        t = np.asarray(t, dtype=float)
        if self.shaper is None:
            return np.where(t >= 0, target, 0.0)
        return self.shaper.step(target, t)

    def dc_gain(self, plant: LinearModel) -> float:
        """Steady-state ``θ / θ_ref`` of the closed loop (``nan`` if it is not stable)."""
        cl = self.closed_loop(plant)
        A = as_dense(cl.A)
        if np.max(np.linalg.eigvals(A).real) >= 0:
            return float("nan")
        x = -np.linalg.solve(A, as_dense(cl.B))[:, 0]
        return float(x[self.ref_index])

    def steady_state_error_pct(self, plant: LinearModel) -> float:
        """``|1 - θ_ss/θ_ref| · 100`` from the closed loop's DC gain (``nan`` if unstable)."""
        g = self.dc_gain(plant)
        return float(abs(1.0 - g) * 100.0)

    # -- (de)serialisation ---------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "K": self.K.tolist(),
            "states": list(self.states),
            "ref_state": self.ref_state,
            "Nbar": self.Nbar,
            "Ki": None if self.Ki is None else self.Ki.tolist(),
            "shaper": None if self.shaper is None else self.shaper.to_dict(),
            "info": _jsonable(self.info),
        }


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, complex | np.complexfloating):
        return [float(obj.real), float(obj.imag)]
    if isinstance(obj, np.floating | np.integer):
        return obj.item()
    return obj


def controller_from_dict(d: dict[str, Any], plant: LinearModel | None = None) -> StateFeedback:
    """Rebuild a controller from :meth:`StateFeedback.to_dict` or ``flexlink design --json``.

    A design JSON holds ``K`` and ``states`` (and, from flexlink, a ``"controller"``
    object with the full structure). Without a ``ref_state`` the plant's hub-angle role
    is used.
    """
    if not isinstance(d, dict):
        raise DesignError("design file must hold a JSON object")
    src = d.get("controller") if isinstance(d.get("controller"), dict) else d
    if "K" not in src or "states" not in src:
        raise DesignError("design file lacks 'K' or 'states' (save it with flexlink design --json)")
    try:
        K = np.atleast_2d(np.asarray(src["K"], dtype=float))
    except (TypeError, ValueError) as exc:
        raise DesignError("design file: 'K' is not a numeric matrix") from exc
    if not np.all(np.isfinite(K)):
        raise DesignError("design file: 'K' has non-finite entries")
    states = [str(s) for s in src["states"]]
    ref = src.get("ref_state")
    if ref is None:
        if plant is None:
            raise DesignError("design file lacks 'ref_state' and no model was given")
        ref = plant.states[hub_index(plant)]
    shaper = Shaper.from_dict(src["shaper"]) if src.get("shaper") else None
    Ki = src.get("Ki")
    c = StateFeedback(
        K=K,
        states=states,
        ref_state=str(ref),
        Nbar=float(src.get("Nbar", 1.0)),
        Ki=None if Ki is None else np.asarray(Ki, float),
        shaper=shaper,
        kind=str(src.get("kind", "file")),
        info=dict(src.get("info", {})),
    )
    if plant is not None:
        c.check_plant(plant)
    return c


def with_feedforward(c: StateFeedback, plant: LinearModel) -> StateFeedback:
    """A copy with ``N̄`` set so that the closed-loop DC gain ``θ/θ_ref`` is exactly 1."""
    from ._system import as_linear_model

    plant = as_linear_model(plant, fn="with_feedforward")  # also a control/scipy StateSpace
    if c.Ki is not None:
        return replace(c)  # integral action already removes the error
    base = replace(c, Nbar=1.0)
    g = base.dc_gain(plant)
    if not np.isfinite(g) or abs(g) < 1e-12:
        raise DesignError(
            f"cannot scale the reference: closed-loop DC gain is {g} (unstable or zero)"
        )
    return replace(c, Nbar=1.0 / g, info={**c.info, "feedforward": True})


def lqr_integral(
    plant: LinearModel, Q: Any, R: Any = 1.0, *, q_integral: float = 100.0
) -> StateFeedback:
    """LQR with integral action on the hub-angle error (servo design).

    The plant is augmented with ``ż = -θ`` (regulation form) and an LQR gain
    ``[K, k_z]`` computed with weight ``diag(Q, q_integral)``; the controller is then
    ``u = K(r e_θ - x) + K_i z`` with ``K_i = -k_z`` and ``ż = r - θ``.
    """
    from ._system import as_linear_model
    from .lqr import lqr, parse_weight

    plant = as_linear_model(plant, fn="lqr_integral")  # also a control/scipy StateSpace
    A = as_dense(plant.A)
    B = as_dense(plant.B)
    n, m = B.shape
    i = hub_index(plant)
    Qm = parse_weight(Q, n, name="Q")
    if not (np.isfinite(q_integral) and q_integral > 0):
        raise DesignError(f"q_integral must be positive, got {q_integral}")
    Aa = np.zeros((n + 1, n + 1))
    Aa[:n, :n] = A
    Aa[n, i] = -1.0
    Ba = np.vstack([B, np.zeros((1, m))])
    Qa = np.zeros((n + 1, n + 1))
    Qa[:n, :n] = Qm
    Qa[n, n] = q_integral
    res = lqr(Aa, Ba, Qa, R)
    K = res.K[:, :n]
    Ki = -res.K[:, n:]
    return StateFeedback(
        K,
        plant.states,
        plant.states[i],
        Ki=Ki,
        kind="lqr-integral",
        info={"Q": Qm.tolist(), "R": res.R.tolist(), "q_integral": q_integral},
    )
