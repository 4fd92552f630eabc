"""Load rig logs (any format :mod:`flexlink.rig.importer` reads) with validation.

Every log becomes a :class:`RigLog` with columns in SI units: ``t`` (s), ``theta`` (rad),
``alpha`` (rad) and, when present, ``applied_voltage`` (V) and ``reference`` (rad).
A column mapping renames the file's columns (``{"theta": "enc"}``), and units convert
them: ``theta`` in ``rad``/``deg``/``counts`` (through the calibration's counts per
revolution and direction), ``alpha`` in ``rad``/``deg``/``V`` (through the strain-gauge
offset and gain), ``t`` in ``s``/``ms``.

Errors are :class:`~flexlink.errors.DataError` naming the file, the column and the row
(rows are counted from 1 for the first data row).

Examples
--------
>>> import os, tempfile
>>> d = tempfile.mkdtemp(); p = os.path.join(d, "run.csv")
>>> _ = open(p, "w").write("time,enc,gauge\\n0,0,0\\n0.001,4096,1.65\\n0.002,8192,3.3\\n")
>>> log = load_log(p, mapping={"t": "time", "theta": "enc", "alpha": "gauge"},
...                units={"theta": "counts", "alpha": "V"})
>>> [round(float(x), 4) for x in log.theta], [round(float(x), 3) for x in log.alpha]
([0.0, 6.2832, 12.5664], [0.0, 0.1, 0.2])
>>> _ = open(p, "w").write("t,theta,alpha\\n0,0,0\\n0.001,0,0\\n0.001,0,0\\n")
>>> try:
...     load_log(p)
... except DataError as exc:
...     print(str(exc).split("/")[-1])
run.csv: column 't', row 3: duplicated time 0.001 s (after 0.001 s)
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import DataError
from .base import Calibration

__all__ = ["RigLog", "load_log", "resolve_log_path", "REQUIRED", "validate_columns"]

#: columns every log must have (after mapping)
REQUIRED: tuple[str, ...] = ("t", "theta", "alpha")
#: optional columns that are checked for NaN/inf when present
CHECKED_OPTIONAL: tuple[str, ...] = ("applied_voltage",)

_UNITS = {
    "t": {"s": 1.0, "ms": 1e-3},
    "theta": {"rad": 1.0, "deg": math.pi / 180, "counts": None},
    "alpha": {"rad": 1.0, "deg": math.pi / 180, "V": None},
    "reference": {"rad": 1.0, "deg": math.pi / 180},
    "applied_voltage": {"V": 1.0},
}


@dataclass
class RigLog:
    """A validated log: columns in SI units, the metadata next to it, where it came from."""

    columns: dict[str, np.ndarray]
    source: str
    meta: dict[str, Any] = field(default_factory=dict)
    mapping: Any = field(default=None, repr=False)

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"]

    @property
    def theta(self) -> np.ndarray:
        return self.columns["theta"]

    @property
    def alpha(self) -> np.ndarray:
        return self.columns["alpha"]

    @property
    def voltage(self) -> np.ndarray | None:
        return self.columns.get("applied_voltage")

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.t)))

    def __len__(self) -> int:
        return len(self.t)

    @property
    def joints(self) -> list[int]:
        """Joint numbers of a multi-joint log (``theta_1``, ...), ``[1]`` for a single-joint log."""
        ks = sorted(
            {int(m.group(1)) for k in self.columns if (m := re.fullmatch(r"theta_(\d+)", k))}
        )
        return ks or [1]

    @property
    def multi_joint(self) -> bool:
        return any(re.fullmatch(r"theta_\d+", k) for k in self.columns)

    def col(self, name: str, k: int = 1) -> np.ndarray | None:
        """Column ``name`` of joint ``k`` (``theta_k`` in a multi-joint log, else ``theta``)."""
        if self.multi_joint:
            name = "voltage" if name == "applied_voltage" else name
            return self.columns.get(f"{name}_{k}")
        if k != 1:
            return None
        return self.columns.get(name)

    def joint(self, k: int) -> RigLog:
        """A single-joint view of joint ``k`` (columns renamed ``theta``, ``alpha``, ...).

        Raises
        ------
        DataError
            If the log has no joint ``k``.
        """
        if not self.multi_joint:
            if k != 1:
                raise DataError(f"{self.source}: a single-joint log has no joint {k} (--link 1)")
            return self
        if k not in self.joints:
            raise DataError(
                f"{self.source}: no joint {k} (joints: {', '.join(map(str, self.joints))})"
            )
        cols = {"t": self.t}
        for c in ("theta", "alpha", "reference", "dtheta", "dalpha", "current"):
            if f"{c}_{k}" in self.columns:
                cols[c] = self.columns[f"{c}_{k}"]
        if f"voltage_{k}" in self.columns:
            cols["applied_voltage"] = self.columns[f"voltage_{k}"]
        others = {j: self.joint_columns(j) for j in self.joints if j != k}
        meta = {**self.meta, "joint": k, "other_joints": others}
        return RigLog(columns=cols, source=f"{self.source} (joint {k})", meta=meta)

    def joint_columns(self, k: int) -> dict[str, np.ndarray]:
        """The columns of joint ``k`` of a multi-joint log, without the suffix."""
        return {c.rsplit("_", 1)[0]: v for c, v in self.columns.items()
                if re.fullmatch(rf"[a-z]+_{k}", c)}  # fmt: skip


def resolve_log_path(path: str) -> tuple[str, str | None]:
    """A log file, or a run directory (``log.parquet``, else ``log.csv``); and its meta.json."""
    if os.path.isdir(path):
        for name in ("log.parquet", "log.csv"):
            p = os.path.join(path, name)
            if os.path.exists(p):
                meta = os.path.join(path, "meta.json")
                return p, meta if os.path.exists(meta) else None
        raise DataError(f"{path}: directory holds no log.parquet or log.csv")
    if not os.path.exists(path):
        raise DataError(f"{path}: log file not found")
    meta = os.path.join(os.path.dirname(os.path.abspath(path)), "meta.json")
    return path, meta if os.path.exists(meta) else None


def validate_columns(
    cols: Mapping[str, np.ndarray],
    source: str,
    *,
    required: tuple[str, ...] = REQUIRED,
    rate_tol: float = 0.01,
) -> None:
    """Check required columns, finite values and a uniform, increasing time base.

    Parameters
    ----------
    rate_tol : float
        Largest relative deviation of a time step from the median step (default 1 %).

    Raises
    ------
    DataError
        Naming ``source``, the column and the (1-based) row.
    """
    missing = [c for c in required if c not in cols]
    if missing:
        raise DataError(
            f"{source}: missing column {missing[0]!r} (columns present: {', '.join(cols)}); "
            "give a column mapping"
        )
    n = len(cols["t"])
    if n == 0:
        raise DataError(f"{source}: empty file (no data rows)")
    for c in list(required) + [c for c in CHECKED_OPTIONAL if c in cols]:
        v = cols[c]
        bad = np.nonzero(~np.isfinite(v))[0]
        if bad.size:
            i = int(bad[0])
            raise DataError(f"{source}: column {c!r}, row {i + 1}: value {v[i]} is not finite")
    if n < 2:
        raise DataError(f"{source}: column 't': only one row; a log needs at least two samples")
    t = cols["t"]
    d = np.diff(t)
    dup = np.nonzero(d == 0)[0]
    back = np.nonzero(d < 0)[0]
    first = min([int(x[0]) for x in (dup, back) if x.size], default=None)
    if first is not None:
        kind = "duplicated" if d[first] == 0 else "non-monotonic (decreasing)"
        raise DataError(f"{source}: column 't', row {first + 2}: {kind} time {t[first + 1]:.6g} s")
    med = float(np.median(d))
    dev = np.nonzero(np.abs(d - med) > rate_tol * med)[0]
    if dev.size:
        i = int(dev[0])
        raise DataError(
            f"{source}: column 't', row {i + 2}: sample rate changes (step {d[i]:.6g} s, "
            f"median {med:.6g} s)"
        )


def load_log(
    path: str | Sequence[str],
    *,
    mapping: Mapping[str, str] | None = None,
    units: Mapping[str, str] | None = None,
    calibration: Calibration | None = None,
    rate_tol: float = 0.01,
    profile: Any = None,
    resample: str | None = None,
    required: tuple[str, ...] | None = None,
) -> RigLog:
    """Read and validate a rig log (imported in memory by :mod:`flexlink.rig.importer`).

    Parameters
    ----------
    path : str or sequence of str
        A ``.csv``/text, ``.parquet`` or ``.mat`` file, several raw files (merged on
        time), or a run directory of ``flexlink run-experiment``.
    mapping : mapping, optional
        ``{flexlink column: source variable}``; for ``.mat`` matrices ``"var:i"`` is column i.
    units : mapping, optional
        ``{flexlink column: unit}``: ``t`` s|ms, angles rad|deg|counts, deflections
        rad|deg|V, currents A, voltages V.
    calibration : Calibration, optional
        For counts and volts. For flexlink logs (``encoder_counts`` and ``sg_volts``
        present) a calibration recomputes ``theta`` and ``alpha`` from the raw columns.
    rate_tol : float
        Allowed relative jitter of the sample period (default 1 %).
    profile : str or Profile, optional
        An import profile (``2dsfl``, ``rfl`` or a TOML file).
    resample : str, optional
        ``METHOD[:DT]`` for sources on different time bases.
    required : tuple of str, optional
        Columns that must be present; default ``t``, ``theta``, ``alpha`` (per joint,
        ``theta_k``/``alpha_k``, in a multi-joint log).
    """
    from .importer import import_sources

    paths = [path] if isinstance(path, str) else list(path)
    meta_path = None
    files = []
    for p in paths:
        f, m = resolve_log_path(p)
        files.append(f)
        meta_path = meta_path or m
    r = import_sources(files, profile=profile, mapping=mapping, units=units,
                       calibration=calibration, resample=resample, rate_tol=rate_tol,
                       required="log" if required is None else required)  # fmt: skip
    cols: dict[str, np.ndarray] = dict(r.columns)
    if calibration is not None and "encoder_counts" in cols and "sg_volts" in cols and not mapping:
        cols["theta"] = calibration.counts_to_rad(cols["encoder_counts"])
        cols["alpha"] = calibration.volts_to_rad(cols["sg_volts"])
    label = files[0] if len(files) == 1 else ", ".join(files)
    if required is None:
        joints = sorted(
            {int(k.split("_")[1]) for k in cols if re.fullmatch(r"(theta|alpha)_\d+", k)}
        )
        required = (
            ("t", "theta", "alpha")
            if not joints
            else ("t",) + tuple(f"{c}_{k}" for k in joints for c in ("theta", "alpha"))
        )
    validate_columns(cols, label, required=required, rate_tol=rate_tol)
    meta: dict[str, Any] = dict(r.meta)
    if meta_path is not None:
        try:
            with open(meta_path, encoding="utf-8") as f:
                meta.update(json.load(f))
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DataError(f"{meta_path}: cannot read run metadata ({exc})") from exc
    meta["import"] = r.summary()
    meta["import_notes"] = list(r.notes)
    keep = {k: np.asarray(v, float) for k, v in cols.items()}
    return RigLog(columns=keep, source=label, meta=meta, mapping=r)
