"""The reference data set: four runs recorded on the emulated rig with a fixed seed.

The thesis's raw traces are not available, so the shipped data are **emulated**
(:class:`~flexlink.rig.virtual.VirtualRig` with its default parameters, seed 2024):

- ``voltage_step``: open loop, 1 V from t = 0, 1.5 s;
- ``voltage_pulse``: open loop, 3 V for 0.2 s, 1.5 s;
- ``lqr``: the thesis's LQR (Q = diag(150, 1, 1, 3), R = 1, designed on ``lumped``),
  step to 80 deg, 5 s;
- ``free_vibration``: hub held, link released from 5 deg, 5 s.

Each run is a directory under ``flexlink/rig/data/`` holding ``log.parquet`` and
``meta.json`` (the CSV of the run is dropped to keep the package small). Regenerate with
``python -m flexlink.rig.reference [DIR]``.
"""

from __future__ import annotations

import math
import os
import shutil
import sys

__all__ = ["REFERENCE_SEED", "REFERENCE_RUNS", "reference_dir", "reference_path", "generate"]

REFERENCE_SEED = 2024
REFERENCE_RUNS = ("voltage_step", "voltage_pulse", "lqr", "free_vibration")


def reference_dir() -> str:
    """Directory of the shipped reference runs."""
    return os.path.join(os.path.dirname(__file__), "data")


def reference_path(name: str) -> str:
    """Run directory of reference run ``name`` (one of :data:`REFERENCE_RUNS`)."""
    if name not in REFERENCE_RUNS:
        raise KeyError(f"unknown reference run {name!r}; known: {', '.join(REFERENCE_RUNS)}")
    return os.path.join(reference_dir(), name)


def generate(out_dir: str | None = None, *, seed: int = REFERENCE_SEED) -> dict[str, dict]:
    """Record the four reference runs into ``out_dir`` (default: the package's data dir)."""
    from .design import design_model, thesis_lqr
    from .experiment import (
        VoltagePulse,
        VoltageStep,
        ZeroVoltage,
        reference_of,
        rig_controller,
        run_to_dir,
    )
    from .virtual import VirtualRig

    out_dir = out_dir or reference_dir()
    os.makedirs(out_dir, exist_ok=True)
    lin = design_model("lumped")
    c = thesis_lqr(lin)
    target = math.radians(80.0)
    lqr_ctl = rig_controller(c, lin, 1e-3)
    lqr_ref = reference_of(c, target)
    runs = {
        "voltage_step": (VirtualRig(seed=seed), VoltageStep(1.0), 1.5,
                         {"experiment": "voltage-step", "voltage": 1.0}, None, None),
        "voltage_pulse": (VirtualRig(seed=seed), VoltagePulse(3.0, 0.2), 1.5,
                          {"experiment": "voltage-pulse", "voltage": 3.0, "pulse_duration": 0.2},
                          None, None),
        "lqr": (VirtualRig(seed=seed), lqr_ctl, 5.0,
                {"experiment": "closed-loop", "model": "lumped", "design_model": lin.name,
                 "controller": c.to_dict(), "target_deg": 80.0}, lqr_ref, target),
        "free_vibration": (VirtualRig(seed=seed, hub_locked=True, alpha0=math.radians(5.0)),
                           ZeroVoltage(), 5.0,
                           {"experiment": "free-vibration", "free_vibration_deg": 5.0}, None, None),
    }  # fmt: skip
    summary = {}
    for name, (rig, ctl, t_end, meta, ref, tgt) in runs.items():
        d = os.path.join(out_dir, name)
        if os.path.isdir(d):
            shutil.rmtree(d)
        meta = {**meta, "seed": seed, "reference_data": "emulated (flexlink.rig.reference)"}
        res, metrics = run_to_dir(rig, ctl, t_end, d, meta=meta, reference=ref, target=tgt)
        os.remove(os.path.join(d, "log.csv"))
        summary[name] = {"trip": res.trip, "metrics": metrics, "truth": rig.truth()}
    return summary


if __name__ == "__main__":  # pragma: no cover
    s = generate(sys.argv[1] if len(sys.argv) > 1 else None)
    for k, v in s.items():
        print(k, v["trip"], {m: round(x, 4) for m, x in v["metrics"].items()})
