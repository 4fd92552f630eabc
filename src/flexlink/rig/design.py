"""Controllers for rig experiments: the design model and the thesis's LQR.

The controller is designed on a model (default ``lumped``) and run on the rig with
estimated states. :func:`design_model` loads the model through the registry; while the
bundled ``lumped`` is not installed it falls back to :func:`appendix_i_lumped`, the
Appendix I matrices typed from the thesis's MATLAB program (a stand-in, reported as such
in the model's ``meta``).

Examples
--------
>>> lin = appendix_i_lumped()
>>> lin.states
['theta', 'alpha', 'theta_dot', 'alpha_dot']
>>> c = thesis_lqr(lin)
>>> [round(float(k), 2) for k in c.K[0]]
[12.25, -23.28, 1.31, -0.15]
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..bondgraph.linear import LinearModel
from ..errors import DesignError

__all__ = ["appendix_i_lumped", "design_model", "thesis_lqr", "THESIS_Q"]

#: Appendix VI's weights on the lumped model
THESIS_Q = "diag(150,1,1,3)"


def appendix_i_lumped() -> LinearModel:
    """The lumped model of Appendix I (Table 3.1 values, motor dynamics folded in)."""
    Ks, Jeq, Js, Req = 1.3, 9.76e-5, 0.0038274, 0.015
    Rm, kt, km, Kg, eg, em = 2.6, 0.0077, 0.0077, 70.0, 0.9, 0.69
    A = np.array(
        [
            [0, 0, 1, 0],
            [0, 0, 0, 1],
            [0, Ks / Jeq, -Req / Jeq, 0],
            [0, -Ks * (Jeq + Js) / Jeq / Js, Req / Jeq, 0],
        ]
    )
    Bo = np.array([[0.0], [0.0], [1 / Jeq], [-1 / Jeq]])
    B = eg * Kg * em * kt / Rm * Bo
    A[2, 2] -= Bo[2, 0] * eg * Kg**2 * em * kt * km / Rm
    A[3, 2] -= Bo[3, 0] * eg * Kg**2 * em * kt * km / Rm
    C = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    return LinearModel(
        A, B, C, np.zeros((2, 1)),
        states=["theta", "alpha", "theta_dot", "alpha_dot"], inputs=["V"],
        outputs=["theta", "alpha"], name="lumped (Appendix I stand-in)",
        roles={"hub_angle": "theta", "tip_deflection": "alpha",
               "hub_angle_output": "theta", "tip_deflection_output": "alpha"},
        meta={"source": "flexlink.rig.design.appendix_i_lumped (stand-in)"},
    )  # fmt: skip


def design_model(name: str = "lumped", overrides: dict[str, Any] | None = None) -> LinearModel:
    """The linear model a rig controller is designed on."""
    from ..models.registry import BUNDLED, load_model

    if name == "lumped" and not overrides:
        import importlib.util

        if importlib.util.find_spec(BUNDLED["lumped"]) is None:
            return appendix_i_lumped()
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
