"""Controllers for rig experiments: the design model and the thesis's LQR.

The controller is designed on a model (default ``lumped``) and run on the rig with
estimated states (:func:`flexlink.rig.experiment.rig_controller`). :func:`design_model`
loads the model through the registry.

Examples
--------
>>> lin = design_model("lumped")
>>> lin.states
['theta', 'alpha', 'theta_dot', 'alpha_dot']
>>> c = thesis_lqr(lin)
>>> [round(float(k), 2) for k in c.K[0]]
[12.25, -23.28, 1.31, -0.15]
"""

from __future__ import annotations

from typing import Any

from ..core.linear import LinearModel
from ..errors import DesignError

__all__ = ["design_model", "thesis_lqr", "THESIS_Q"]

#: Appendix VI's weights on the lumped model
THESIS_Q = "diag(150,1,1,3)"


def design_model(name: str = "lumped", overrides: dict[str, Any] | None = None) -> LinearModel:
    """The linear model a rig controller is designed on."""
    from ..models.registry import load_model

    return load_model(name, overrides or {}).linearize()


def thesis_lqr(lin: LinearModel, Q: Any = THESIS_Q, R: Any = 1.0) -> Any:
    """LQR ``u = K (θ_ref e_θ − x)`` on ``lin`` with Appendix VI's weights by default."""
    hub = (lin.roles or {}).get("hub_angle")
    if hub is None:
        raise DesignError(f"model {lin.name!r} has no hub_angle role")
    from ..control.controller import StateFeedback
    from ..control.lqr import lqr

    res = lqr(lin, Q=Q, R=R)
    return StateFeedback(K=res.K, states=list(lin.states), ref_state=hub, kind="lqr",
                         info={"Q": res.Q.tolist(), "R": res.R.tolist()})  # fmt: skip
