"""Closed-loop step of a :class:`~flexlink.control.controller.StateFeedback` (the tracking
loop of Figs. 5.10/5.12), run by :mod:`flexlink.sim` and measured by :mod:`flexlink.metrics`.

This module only translates the controller's structure into the simulation layer's
(``u = K (M r - x) + N_ff r - K_i z``; ``M = N̄ e_θ``; the integral of ``θ - r``
with gain ``K_i``; the shaped reference as a signal); it does not simulate by itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..bondgraph.linear import LinearModel
from ..errors import DesignError

__all__ = ["step_response", "sim_kwargs", "hub_output", "deflection_output"]


def hub_output(plant: LinearModel) -> str:
    """Name of the hub-angle output (role ``hub_angle_output``, else ``"theta"``)."""
    name = plant.roles.get("hub_angle_output", "theta")
    if name not in plant.outputs:
        raise DesignError(
            f"model {plant.name!r} has no hub-angle output (outputs: {plant.outputs})"
        )
    return name


def deflection_output(plant: LinearModel) -> str | None:
    """Name of the tip-deflection output (role ``tip_deflection_output``), or ``None``."""
    name = plant.roles.get("tip_deflection_output", "alpha")
    return name if name in plant.outputs else None


def sim_kwargs(plant: LinearModel, controller: Any, target: float) -> dict[str, Any]:
    """Keyword arguments of :func:`flexlink.sim.closed_loop.simulate_closed_loop`."""
    from ..sim.closed_loop import IntegralAction
    from ..sim.signals import Step

    controller.check_plant(plant)
    n = plant.n_states
    M = np.zeros(n)
    M[controller.ref_index] = controller.Nbar
    if controller.shaper is not None:
        reference = controller.shaper.as_signal(target)
    else:
        reference = Step(float(target))
    kw: dict[str, Any] = dict(reference=reference, ref_states=M.reshape(-1, 1))
    if controller.Ki is not None:
        kw["integral"] = IntegralAction(output=hub_output(plant), gain=controller.Ki[:, 0])
    return kw


def step_response(
    plant: LinearModel,
    controller: Any,
    *,
    target_deg: float = 80.0,
    t_end: float = 5.0,
    dt: float = 1e-3,
    delay: float = 0.0,
    vmax: float | None = None,
    sample_rate: float | None = None,
    observer: Any = None,
    metric_options: dict[str, Any] | None = None,
) -> tuple[Any, Any]:
    """Simulate the step of ``target_deg`` at ``t = 0`` from rest; return ``(SimResult, StepMetrics)``.

    Continuous control, no delay and no saturation unless asked; the result is on the
    ``dt`` grid including ``t = 0``, so the peak voltage includes the initial kick
    ``K e_θ θ_ref``.
    """
    from ..sim.closed_loop import simulate_closed_loop
    from ._system import as_linear_model

    plant = as_linear_model(plant, fn="step_response")  # also a control/scipy StateSpace
    target = float(np.deg2rad(target_deg))
    kw = sim_kwargs(plant, controller, target)
    res = simulate_closed_loop(
        plant,
        controller.K,
        t_end=t_end,
        dt=dt,
        delay=delay,
        vmax=vmax,
        sample_rate=sample_rate,
        observer=observer,
        **kw,
    )
    return res, metrics_of(res, plant, target, **(metric_options or {}))


def metrics_of(res: Any, plant: LinearModel, target: float, **opts: Any) -> Any:
    """Step metrics of a closed-loop result (hub angle, deflection, applied voltage)."""
    from ..metrics import step_metrics

    theta = res.output(hub_output(plant))
    a_name = deflection_output(plant)
    alpha = res.output(a_name) if a_name else None
    return step_metrics(res.t, theta, target=target, alpha=alpha, u=res.u[:, 0], **opts)
