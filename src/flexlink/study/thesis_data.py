"""The thesis's published results (Tables 3.2-3.4, 4.3-4.6, 5.2-5.6), as printed.

Values are typed from the thesis text (shared/seeds/000_e25cde9418461265.txt). Where
the thesis prints a deflection as "(negative)" the value here is negative; elsewhere it
prints a magnitude (Table 3.2: "between 6.10° and -6.11°"), kept positive. The report
compares every deflection by magnitude (:data:`flexlink.study.prose.DIFF_DEFINITION`).

Examples
--------
>>> TABLES["3.2"]["rows"]["Lumped parameter model"]["steady_state_error_pct"]
9.03
>>> round(abs(APPENDIX_III_POLES[0]), 6)
13982.0
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "METRICS",
    "METRIC_LABELS",
    "TABLES",
    "TABLE_5_1",
    "APPENDIX_III_A",
    "APPENDIX_III_B",
    "APPENDIX_III_C",
    "APPENDIX_III_POLES",
    "APPENDIX_II_CTRB_RANK",
]

#: the five metrics of the thesis's tables, in the column order of Chapters 4-5
METRICS: tuple[str, ...] = (
    "rise_time",
    "overshoot_pct",
    "steady_state_error_pct",
    "settling_time",
    "max_deflection_deg",
)

METRIC_LABELS: dict[str, str] = {
    "rise_time": "Rise time (s)",
    "overshoot_pct": "Overshoot (%)",
    "steady_state_error_pct": "Steady-state error (%)",
    "settling_time": "Settling time (s)",
    "max_deflection_deg": "Max. deflection (°)",
    "peak_voltage": "Peak |V| (V)",
}

_LUMPED_OL = {
    "rise_time": 0.76,
    "settling_time": 2.73,
    "steady_state_error_pct": 9.03,
    "overshoot_pct": 0.98,
    "max_deflection_deg": 6.10,
}
_RAYLEIGH_OL = {
    "rise_time": 0.77,
    "settling_time": 0.77,
    "steady_state_error_pct": 0.45,
    "overshoot_pct": 0.0,
    "max_deflection_deg": 8.83,
}
_RIG_OL = {
    "rise_time": 0.81,
    "overshoot_pct": 4.27,
    "steady_state_error_pct": 2.11,
    "settling_time": 2.40,
    "max_deflection_deg": -8.58,
}
_RAYLEIGH_LQR = {
    "rise_time": 0.77,
    "overshoot_pct": 0.0,
    "steady_state_error_pct": 0.23,
    "settling_time": 0.77,
    "max_deflection_deg": 0.065,
}
_LUMPED_LQR = {
    "rise_time": 0.60,
    "overshoot_pct": 2.13,
    "steady_state_error_pct": 0.0,
    "settling_time": 1.64,
    "max_deflection_deg": -9.99,
}
_RIG_LQR = {
    "rise_time": 0.62,
    "overshoot_pct": 0.0,
    "steady_state_error_pct": 2.1102,
    "settling_time": 1.24,
    "max_deflection_deg": -8.54,
}

#: table id -> caption, rows (label -> metric -> value), which rows were measured on a rig
TABLES: dict[str, dict[str, Any]] = {
    "3.2": {
        "caption": "Performance parameters of the lumped parameter model (open loop)",
        "rows": {"Lumped parameter model": _LUMPED_OL},
        "measured": [],
    },
    "3.3": {
        "caption": "Performance parameters of the Rayleigh beam model (open loop)",
        "rows": {"Rayleigh beam model using bond graph": _RAYLEIGH_OL},
        "measured": [],
    },
    "3.4": {
        "caption": "Comparison between the lumped parameter and Rayleigh beam models",
        "rows": {
            "Lumped parameter model": _LUMPED_OL,
            "Rayleigh beam model using bond graph": _RAYLEIGH_OL,
        },
        "measured": [],
    },
    "4.3": {
        "caption": "Performance parameters of the flexible manipulator (experiment)",
        "rows": {"Flexible manipulator": _RIG_OL},
        "measured": ["Flexible manipulator"],
    },
    "4.4": {
        "caption": "Lumped parameter model against experiment",
        "rows": {"Lumped parameter model": _LUMPED_OL, "Flexible manipulator": _RIG_OL},
        "measured": ["Flexible manipulator"],
    },
    "4.5": {
        "caption": "Rayleigh beam model against experiment",
        "rows": {
            "Rayleigh beam model using bond graph": _RAYLEIGH_OL,
            "Flexible manipulator": _RIG_OL,
        },
        "measured": ["Flexible manipulator"],
    },
    "4.6": {
        "caption": "Rayleigh beam model, lumped parameter model and experiment",
        "rows": {
            "Rayleigh beam model using bond graph": _RAYLEIGH_OL,
            "Flexible manipulator": _RIG_OL,
            "Lumped parameter model": _LUMPED_OL,
        },
        "measured": ["Flexible manipulator"],
    },
    "5.2": {
        "caption": "LQR applied to the Rayleigh beam model (Appendix V weights)",
        "rows": {"Rayleigh beam model (LQR)": _RAYLEIGH_LQR},
        "measured": [],
    },
    "5.3": {
        "caption": "LQR applied to the lumped parameter model (Q = diag(150, 1, 1, 3))",
        "rows": {"Lumped parameter model (LQR)": _LUMPED_LQR},
        "measured": [],
    },
    "5.4": {
        "caption": "Performance parameters of the flexible manipulator (experiment, open loop)",
        "rows": {"Flexible manipulator": _RIG_OL},
        "measured": ["Flexible manipulator"],
    },
    "5.5": {
        "caption": "LQR-controlled flexible manipulator (experiment; lumped-model gains)",
        "rows": {"Single link flexible manipulator (LQR)": _RIG_LQR},
        "measured": ["Single link flexible manipulator (LQR)"],
    },
    "5.6": {
        "caption": "Comparison of the LQR-controlled models and experiment",
        "rows": {
            "Rayleigh beam model (LQR)": _RAYLEIGH_LQR,
            "Single link flexible manipulator (LQR)": _RIG_LQR,
            "Lumped parameter model (LQR)": _LUMPED_LQR,
        },
        "measured": ["Single link flexible manipulator (LQR)"],
    },
}

#: Table 5.1 (the specs)
TABLE_5_1: dict[str, float] = {
    "settling_time": 1.0,
    "overshoot_pct": 3.0,
    "steady_state_error_pct": 3.0,
    "max_deflection_deg": 10.0,
    "peak_voltage": 10.0,
}

#: Appendix III's printed single-element Rayleigh model (states: tip momentum, armature
#: flux linkage, hub momentum, tip rotation, hub rotation)
APPENDIX_III_A: list[list[float]] = [
    [-1.37693, 0.0, -13.4025, -1.30808, -0.65404],
    [0.0, -14444.4, -3420.59, 0.0, 0.0],
    [-0.688463, 1854.72, -180.493, -0.65404, -1.30808],
    [526.316, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 10245.9, 0.0, 0.0],
]
APPENDIX_III_B: list[list[float]] = [[0.0], [1.0], [0.0], [0.0], [0.0]]
APPENDIX_III_C: list[list[float]] = [
    [526.316, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 10245.9, 0.0, 0.0],
    [0.0, 0.0, 10245.9, 0.0, 0.0],
    [0.0, 0.0, 445389.0, 0.0, 0.0],
]
#: Appendix III's requested closed-loop poles
APPENDIX_III_POLES: tuple[complex, ...] = tuple(
    1e4 * p for p in (-1.3982, -0.0732, -0.0008 + 0.0023j, -0.0008 - 0.0023j, -0.0011)
)
#: the rank the thesis's tool reports for the Rayleigh model (Appendix II, Fig. A.1)
APPENDIX_II_CTRB_RANK = 5
