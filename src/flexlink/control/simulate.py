"""Closed-loop step of a :class:`~flexlink.control.controller.StateFeedback` (the tracking
loop of Figs. 5.10/5.12), run by :mod:`flexlink.sim` and measured by :mod:`flexlink.metrics`.

The design becomes its controller object (:meth:`StateFeedback.controller`, the one
translation) and the simulator runs it; this module only adds the shaped reference and
the metrics.
"""

from __future__ import annotations

from typing import Any

from ..core.linear import LinearModel
from ..errors import DesignError
from ..sim.options import StepOptions

__all__ = ["step_response", "metrics_of", "hub_output", "deflection_output"]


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


def step_response(
    plant: LinearModel,
    controller: Any,
    options: StepOptions | None = None,
    *,
    observer: Any = None,
    metric_options: dict[str, Any] | None = None,
) -> tuple[Any, Any]:
    """Simulate the step of ``options.target`` at ``t = 0`` from rest; return
    ``(SimResult, StepMetrics)``.

    The design becomes its controller (:meth:`StateFeedback.controller`), the shaped
    reference a signal, and :func:`flexlink.sim.closed_loop.simulate_loop` runs them:
    continuous control, no delay and no saturation unless ``options`` asks; the result
    is on the ``dt`` grid including ``t = 0``, so the peak voltage includes the initial
    kick ``K e_θ θ_ref``.

    Examples
    --------
    >>> from flexlink.control.controller import StateFeedback
    >>> from flexlink.control.lqr import lqr
    >>> from flexlink.models.registry import load_model
    >>> lin = load_model("lumped").linearize()
    >>> c = StateFeedback(lqr(lin, Q="diag(150,1,1,3)", R=1).K, lin.states, "theta")
    >>> res, m = step_response(lin, c, StepOptions.from_deg(80.0, t_end=3.0))
    >>> round(m.peak_voltage, 1)
    17.1
    """
    from ..sim.closed_loop import simulate_loop
    from ._system import as_linear_model

    plant = as_linear_model(plant, fn="step_response")  # also a control/scipy StateSpace
    o = options if options is not None else StepOptions()
    ctrl = controller.controller(plant, observer=observer)
    reference = controller.shaper.as_signal(o.target) if controller.shaper is not None else None
    res = simulate_loop(plant, ctrl, reference, options=o)
    return res, metrics_of(res, plant, o.target, **(metric_options or {}))


def metrics_of(res: Any, plant: LinearModel, target: float, **opts: Any) -> Any:
    """Step metrics of a closed-loop result (hub angle, deflection, applied voltage)."""
    from ..metrics import step_metrics

    theta = res.output(hub_output(plant))
    a_name = deflection_output(plant)
    alpha = res.output(a_name) if a_name else None
    return step_metrics(res.t, theta, target=target, alpha=alpha, u=res.u[:, 0], **opts)
