"""Model against experiment (Tables 4.4-4.6, Figs. 4.5-4.7).

Open loop, the logged applied voltage is replayed through the model (zero-order hold on
the log's sample grid, exact discretisation). Closed loop, the logged reference is fed
through the controller around the model (``u = K (x_ref − x)``, the model's own states,
continuous-time loop sampled on the log's grid). Both sides get the same step metrics;
the fit of θ and α is the normalised root-mean-square error fit of MATLAB's ``compare``,
``100 (1 − ‖y − ŷ‖ / ‖y − mean(y)‖)`` in percent (100 = perfect, can be negative).

Examples
--------
>>> import numpy as np
>>> y = np.sin(np.linspace(0, 6, 50))
>>> nrmse_fit(y, y), round(nrmse_fit(y, np.zeros(50) + y.mean()), 6)
(100.0, 0.0)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.linalg as sla

from ..bondgraph.linear import LinearModel, as_dense
from ..errors import DataError, DesignError
from .experiment import step_metrics_of

__all__ = ["nrmse_fit", "replay", "compare_log", "plot_compare"]


def nrmse_fit(y: np.ndarray, yhat: np.ndarray) -> float:
    """NRMSE fit in percent, as MATLAB's ``compare``."""
    y = np.asarray(y, float)
    yhat = np.asarray(yhat, float)
    den = float(np.linalg.norm(y - y.mean()))
    if den == 0:
        return math.nan
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den))


def _out_rows(lin: LinearModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    roles = lin.roles or {}
    try:
        i_th = lin.output_index(roles.get("hub_angle_output", "theta"))
        i_al = lin.output_index(roles.get("tip_deflection_output", "alpha"))
    except Exception as exc:  # noqa: BLE001 - LinearModel raises ModelError/KeyError
        raise DataError(f"model {lin.name!r} lacks theta/alpha outputs: {exc}") from None
    C = as_dense(lin.C)
    D = as_dense(lin.D)
    return C[i_th], C[i_al], D[i_th], D[i_al]


def replay(
    lin: LinearModel, t: np.ndarray, V: np.ndarray | None = None, *,
    controller: Any = None, reference: np.ndarray | None = None,
) -> dict[str, np.ndarray]:  # fmt: skip
    """Simulate ``lin`` on the grid ``t``: open loop on ``V``, or closed loop on ``reference``."""
    A = as_dense(lin.A)
    B = as_dense(lin.B)
    n = A.shape[0]
    dt = float(np.median(np.diff(t)))
    cth, cal, dth, dal = _out_rows(lin)
    if controller is None:
        if V is None:
            raise DataError("open-loop replay needs the logged 'applied_voltage' column")
        Acl, Bcl = A, B[:, :1]
        u_in = np.asarray(V, float)
    else:
        if list(controller.states) != list(lin.states):
            raise DesignError(
                f"controller states {list(controller.states)} are not the model's {list(lin.states)}"
            )
        K = np.atleast_2d(np.asarray(controller.K, float))
        e = np.zeros(n)
        e[list(lin.states).index(controller.ref_state)] = getattr(controller, "Nbar", 1.0)
        Acl = A - B @ K
        Bcl = (B @ K @ e)[:, None]
        if reference is None:
            raise DataError("closed-loop replay needs the logged 'reference' column")
        u_in = np.asarray(reference, float)
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n] = Acl
    aug[:n, n:] = Bcl
    E = sla.expm(aug * dt)
    Ad, Bd = E[:n, :n], E[:n, n]
    X = np.zeros((len(t), n))
    x = np.zeros(n)
    for k in range(len(t)):
        X[k] = x
        x = Ad @ x + Bd * u_in[k]
    if controller is None:
        u = u_in
    else:
        u = (u_in[:, None] * e[None, :] - X) @ K[0]
    return {"theta": X @ cth + dth[0] * u, "alpha": X @ cal + dal[0] * u, "V": u}


def compare_log(
    log: Any, lin: LinearModel, *, controller: Any = None, target: float | None = None
) -> dict[str, Any]:
    """Replay a log through ``lin``; metrics of both sides, NRMSE fits, the simulated traces."""
    t = log.t - log.t[0]
    ref = log.columns.get("reference")
    closed = controller is not None
    if closed and (ref is None or not np.all(np.isfinite(ref))):
        raise DataError(f"{log.source}: column 'reference' is missing or not finite: cannot "
                        "replay the reference through the controller")  # fmt: skip
    sim = replay(lin, t, log.voltage, controller=controller, reference=ref)
    if target is None:
        meta_t = (log.meta or {}).get("target_deg")
        if meta_t is not None:
            target = math.radians(float(meta_t))
        elif ref is not None and np.all(np.isfinite(ref)):
            target = float(ref[-1])
        else:
            target = float(log.theta[-1])
    V = log.voltage if log.voltage is not None else np.zeros_like(t)
    m_exp = step_metrics_of(t, log.theta, log.alpha, V, target)
    m_mod = step_metrics_of(t, sim["theta"], sim["alpha"], sim["V"], target)
    return {
        "log": log.source,
        "model": lin.name,
        "mode": "closed-loop" if closed else "open-loop",
        "target_deg": math.degrees(target),
        "metrics": {"experiment": m_exp, "model": m_mod},
        "fit": {
            "theta_nrmse_pct": nrmse_fit(log.theta, sim["theta"]),
            "alpha_nrmse_pct": nrmse_fit(log.alpha, sim["alpha"]),
        },  # fmt: skip
        "_sim": sim,
        "_t": t,
    }


def plot_compare(result: dict[str, Any], log: Any, path: str) -> None:
    """Overlay plot of θ and α (degrees): experiment grey, model black (as Figs. 4.5-4.7)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = result["_t"]
    sim = result["_sim"]
    fig, ax = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax[0].plot(t, np.degrees(log.theta), color="0.6", lw=2, label="experiment")
    ax[0].plot(t, np.degrees(sim["theta"]), "k", lw=1, label=f"model ({result['model']})")
    ax[0].set_ylabel("hub angle θ (deg)")
    ax[0].legend()
    ax[1].plot(t, np.degrees(log.alpha), color="0.6", lw=2)
    ax[1].plot(t, np.degrees(sim["alpha"]), "k", lw=1)
    ax[1].set_ylabel("tip deflection α (deg)")
    ax[1].set_xlabel("time (s)")
    f = result["fit"]
    ax[0].set_title(f"{result['mode']}: fit θ {f['theta_nrmse_pct']:.1f} %, "
                    f"α {f['alpha_nrmse_pct']:.1f} %")  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
