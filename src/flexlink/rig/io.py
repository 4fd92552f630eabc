"""Import rig logs (CSV with a header, Parquet, MATLAB ``.mat``) with validation.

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
>>> load_log(p)
Traceback (most recent call last):
...
flexlink.errors.DataError: ...run.csv: column 't', row 3: duplicated time 0.001 s
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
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


def _read_table(path: str) -> dict[str, np.ndarray]:
    ext = os.path.splitext(path)[1].lower()
    if os.path.getsize(path) == 0:
        raise DataError(f"{path}: empty file")
    try:
        if ext == ".mat":
            return _read_mat(path)
        import pandas as pd

        if ext in (".parquet", ".pq"):
            df = pd.read_parquet(path)
        else:
            df = pd.read_csv(path)
    except DataError:
        raise
    except Exception as exc:  # pandas/pyarrow/scipy raise many types for malformed files
        raise DataError(
            f"{path}: cannot read as {ext or 'CSV'} ({type(exc).__name__}: {exc})"
        ) from None
    if len(df) == 0:
        raise DataError(f"{path}: empty file (a header but no data rows)")
    out = {}
    for c in df.columns:
        try:
            out[str(c).strip()] = df[c].to_numpy(dtype=float, na_value=np.nan)
        except (TypeError, ValueError):
            col = df[c]
            bad = next(i for i, v in enumerate(col) if not _is_number(v))
            raise DataError(
                f"{path}: column {str(c).strip()!r}, row {bad + 1}: not a number ({col.iloc[bad]!r})"
            ) from None
    return out


def _is_number(v: Any) -> bool:
    try:
        float(v)
        return True
    except (TypeError, ValueError):
        return False


def _read_mat(path: str) -> dict[str, np.ndarray]:
    import scipy.io

    try:
        d = scipy.io.loadmat(path, squeeze_me=True)
    except Exception as exc:  # scipy raises ValueError/TypeError/MatReadError
        raise DataError(f"{path}: cannot read as a MATLAB .mat file ({exc})") from None
    out: dict[str, np.ndarray] = {}
    for k, v in d.items():
        if k.startswith("__"):
            continue
        a = np.asarray(v)
        if a.dtype.kind not in "fiub":
            continue
        if a.ndim == 1:
            out[k] = a.astype(float)
        elif a.ndim == 2:  # a matrix: columns addressable as name:i
            for i in range(a.shape[1]):
                out[f"{k}:{i}"] = a[:, i].astype(float)
    if not out:
        raise DataError(f"{path}: empty file (no numeric vectors in the .mat file)")
    return out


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
    path: str,
    *,
    mapping: Mapping[str, str] | None = None,
    units: Mapping[str, str] | None = None,
    calibration: Calibration | None = None,
    rate_tol: float = 0.01,
) -> RigLog:
    """Read and validate a rig log.

    Parameters
    ----------
    path : str
        A ``.csv``, ``.parquet`` or ``.mat`` file, or a run directory of
        ``flexlink run-experiment``.
    mapping : mapping, optional
        ``{flexlink column: file column}``; for ``.mat`` matrices ``"var:i"`` is column i.
    units : mapping, optional
        ``{flexlink column: unit}``: ``t`` s|ms, ``theta`` rad|deg|counts, ``alpha``
        rad|deg|V, ``reference`` rad|deg.
    calibration : Calibration, optional
        For counts and volts. For flexlink logs (``encoder_counts`` and ``sg_volts``
        present) a calibration recomputes ``theta`` and ``alpha`` from the raw columns.
    rate_tol : float
        Allowed relative jitter of the sample period (default 1 %).
    """
    file, meta_path = resolve_log_path(path)
    raw = _read_table(file)
    cols: dict[str, np.ndarray] = dict(raw)
    for dest, src in (mapping or {}).items():
        if src not in raw:
            raise DataError(
                f"{file}: missing column {src!r} (mapped to {dest!r}; columns present: "
                f"{', '.join(raw)})"
            )
        cols[dest] = raw[src]
    cal = calibration or Calibration()
    if calibration is not None and "encoder_counts" in raw and "sg_volts" in raw and not mapping:
        cols["theta"] = cal.counts_to_rad(raw["encoder_counts"])
        cols["alpha"] = cal.volts_to_rad(raw["sg_volts"])
    for c, unit in (units or {}).items():
        if c not in _UNITS or unit not in _UNITS[c]:
            allowed = {k: list(v) for k, v in _UNITS.items()}
            raise DataError(f"{file}: unknown unit {unit!r} for column {c!r} (allowed: {allowed})")
        if c not in cols:
            continue
        f = _UNITS[c][unit]
        if f is not None:
            cols[c] = cols[c] * f
        elif c == "theta":
            cols[c] = cal.counts_to_rad(cols[c])
        else:
            cols[c] = cal.volts_to_rad(cols[c])
    validate_columns(cols, file, rate_tol=rate_tol)
    meta: dict[str, Any] = {}
    if meta_path is not None:
        try:
            with open(meta_path, encoding="utf-8") as f:
                meta = json.load(f)
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DataError(f"{meta_path}: cannot read run metadata ({exc})") from None
    keep = {k: np.asarray(v, float) for k, v in cols.items()}
    return RigLog(columns=keep, source=file, meta=meta)
