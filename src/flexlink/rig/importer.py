"""Turn raw rig files into flexlink's log layout: mapping, units, signs, time base, merging.

flexlink's log columns (SI): ``t`` (s); per joint ``theta``, ``alpha``, ``reference`` (rad),
``dtheta``, ``dalpha`` (rad/s), ``applied_voltage`` (V), ``current`` (A), ``torque`` (N m) for a single-joint
log, or with a joint suffix ``theta_1``, ``alpha_1``, ``reference_1``, ``voltage_1``,
``current_1``, ``dtheta_1``, ... for a multi-joint log.

Which source variable fills a column, in this order: ``--map COLUMN=SOURCE``; the profile's
``[columns]``; a source variable named exactly as the column; a file named after the column
holding one signal (``theta.mat``, Quanser's one-signal-per-file sets). ``t`` comes from
``--map``/the profile, else the time base of the mapped columns (a variable named ``t``,
``time`` or ``tout``, a Structure With Time's ``time``, a matrix's increasing column 0).
Columns on different time bases (or of different lengths) are an error naming them unless
``resample`` (``linear``, ``previous`` or ``nearest``, optionally ``:DT`` in seconds) puts
them all on one grid over the span they share.

Units (``--units COLUMN=UNIT``; the profile's; a units line in a text file; else SI):
``t`` s|ms; angles rad|deg|counts (through the calibration's counts per revolution and
direction); deflections rad|deg|V (through the strain-gauge offset and gain); rates rad|deg
(per second); voltages V; currents A.

Examples
--------
>>> import os, tempfile
>>> d = tempfile.mkdtemp()
>>> _ = open(os.path.join(d, "run.csv"), "w").write("time,theta,alpha\\n0,0,1\\n0.5,90,0\\n1,180,-1\\n")
>>> r = import_sources([os.path.join(d, "run.csv")], units={"theta": "deg", "alpha": "deg"})
>>> r.summary()["columns"]["theta"], [round(float(x), 4) for x in r.columns["theta"]]
({'source': 'run.csv/theta', 'unit': 'deg'}, [0.0, 1.5708, 3.1416])
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import DataError
from .base import Calibration
from .profile import Profile, load_profile
from .sources import Source, read_source

__all__ = [
    "ColumnInfo",
    "ImportResult",
    "import_sources",
    "column_family",
    "is_log_column",
    "parse_resample",
    "write_log",
    "UNITS",
]

_COLUMN = re.compile(
    r"^(?:t|(theta|alpha|reference|dtheta|dalpha|current|voltage|torque)(?:_([1-9]\d*))?"
    r"|applied_voltage)$"
)
_FAMILY = {
    "theta": "angle",
    "reference": "angle",
    "alpha": "deflection",
    "dtheta": "rate",
    "dalpha": "rate",
    "current": "current",
    "voltage": "voltage",
    "torque": "torque",
}
#: unit -> factor to SI (None: through the calibration), per column family
UNITS: dict[str, dict[str, float | None]] = {
    "t": {"s": 1.0, "ms": 1e-3},
    "angle": {"rad": 1.0, "deg": math.pi / 180, "counts": None},
    "deflection": {"rad": 1.0, "deg": math.pi / 180, "V": None},
    "rate": {"rad": 1.0, "deg": math.pi / 180, "rad/s": 1.0, "deg/s": math.pi / 180},
    "voltage": {"V": 1.0},
    "current": {"A": 1.0},
    "torque": {"N m": 1.0, "Nm": 1.0},
    "other": {"": 1.0},
}
_SI = {"t": "s", "angle": "rad", "deflection": "rad", "rate": "rad/s", "voltage": "V",
       "current": "A", "torque": "N m"}  # fmt: skip
_RESAMPLE = ("linear", "previous", "nearest")


def is_log_column(name: str) -> bool:
    """Whether ``name`` is one of flexlink's log columns (``theta``, ``alpha_2``, ...)."""
    return bool(_COLUMN.match(name))


def column_family(name: str) -> str:
    """``t``, ``angle``, ``deflection``, ``rate``, ``voltage``, ``current`` or ``other``."""
    if name == "t":
        return "t"
    if name == "applied_voltage":
        return "voltage"
    m = _COLUMN.match(name)
    return _FAMILY[m.group(1)] if m and m.group(1) else "other"


@dataclass
class ColumnInfo:
    """Where a column came from and how it was converted."""

    source: str
    unit: str
    sign: float = 1.0
    time_base: str | None = None
    conversion: str = ""
    file: str = ""


@dataclass
class ImportResult:
    """The imported log: SI columns, the mapping used, metadata, notes."""

    columns: dict[str, np.ndarray]
    info: dict[str, ColumnInfo]
    sources: list[str]
    meta: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def rows(self) -> int:
        return int(len(self.columns["t"]))

    def summary(self) -> dict[str, Any]:
        """The ``flexlink import --json`` object."""
        t = self.columns["t"]
        return {
            "rows": self.rows,
            "columns": {k: {"source": v.source, "unit": v.unit} for k, v in self.info.items()},
            "t_start": float(t[0]),
            "t_end": float(t[-1]),
            "dt": float(np.median(np.diff(t))) if len(t) > 1 else None,
        }

    def mapping_text(self) -> str:
        """The mapping, one line per column, for people."""
        lines = [f"read {', '.join(self.sources)}"]
        w = max(len(k) for k in self.info)
        for k, v in self.info.items():
            conv = f", {v.conversion}" if v.conversion else ""
            sign = ", sign -1" if v.sign < 0 else ""
            tb = f", time base {v.time_base}" if v.time_base and k != "t" else ""
            lines.append(f"  {k:<{w}} <- {v.source} [{v.unit}]{conv}{sign}{tb}")
        s = self.summary()
        lines.append(
            f"  {s['rows']} rows, t {s['t_start']:.6g} .. {s['t_end']:.6g} s, dt {s['dt']:.6g} s"
        )
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)


def parse_resample(spec: str | None) -> tuple[str, float | None] | None:
    """``"linear"`` / ``"linear:0.002"`` -> ``("linear", 0.002)``; None stays None."""
    if spec is None:
        return None
    meth, _, dt = spec.partition(":")
    if meth not in _RESAMPLE:
        raise DataError(f"--resample: unknown method {meth!r} (one of {', '.join(_RESAMPLE)})")
    if not dt:
        return meth, None
    try:
        v = float(dt)
    except ValueError:
        raise DataError(f"--resample: time step {dt!r} is not a number (s)") from None
    if not (v > 0 and math.isfinite(v)):
        raise DataError(f"--resample: time step must be > 0 s, got {dt}")
    return meth, v


class _Index:
    """Resolves a source address (optionally ``stem/`` or ``file/`` qualified) to a signal."""

    def __init__(self, sources: Sequence[Source]):
        self.sources = list(sources)
        self.by_name: dict[str, list[tuple[Source, str]]] = {}
        for s in self.sources:
            for n in s.signals:
                for key in (n, f"{s.stem}/{n}", f"{s.label}/{n}"):
                    self.by_name.setdefault(key, []).append((s, n))

    def find(self, addr: str) -> tuple[Source, str] | None:
        hits = self.by_name.get(addr, [])
        if len(hits) > 1:
            where = ", ".join(f"{s.stem}/{n}" for s, n in hits)
            raise DataError(f"source {addr!r} is in several files; qualify it as one of: {where}")
        return hits[0] if hits else None

    def other(self, name: str) -> Any:
        for s in self.sources:
            if name in s.others:
                return s.others[name]
            if name in s.signals:
                return s.signals[name].values
        return None

    def listing(self) -> str:
        return "\n".join(s.describe() for s in self.sources)


def import_sources(
    paths: Sequence[str] | str,
    *,
    profile: Profile | str | None = None,
    mapping: Mapping[str, str] | None = None,
    units: Mapping[str, str] | None = None,
    calibration: Calibration | None = None,
    resample: str | tuple[str, float | None] | None = None,
    rate_tol: float = 0.01,
    keep_unmapped: bool = True,
    required: tuple[str, ...] | str | None = None,
) -> ImportResult:
    """Read ``paths`` and build one log in flexlink's layout (see the module docstring).

    Parameters
    ----------
    paths : str or sequence of str
        Raw files; several are merged on time.
    profile : Profile or str, optional
        A profile or its name/file.
    mapping, units : mapping, optional
        ``{column: source}`` and ``{column: unit}``; they override the profile.
    calibration : Calibration, optional
        For ``counts`` and ``V``; else the profile's, else the nominal one (4096 counts/rev,
        1/16.5 rad/V, offset 0), which the notes then name.
    resample : str, optional
        ``METHOD[:DT]``; without it, columns on different time bases are an error.
    required : tuple of str or "log", optional
        Columns that must be there (checked before the values); ``"log"``: ``t``,
        ``theta``, ``alpha``, or per joint ``theta_k``, ``alpha_k`` in a multi-joint log.
    keep_unmapped : bool
        Keep table columns that are not log columns (e.g. a flexlink log's ``encoder_counts``)
        when they share the log's time base.

    Raises
    ------
    DataError
        Naming the file, the column and, for bad values, the rows.
    """
    paths = [paths] if isinstance(paths, str) else list(paths)
    if not paths:
        raise DataError("no source file given")
    prof = load_profile(profile) if isinstance(profile, str) else profile
    sources = [read_source(p) for p in paths]
    idx = _Index(sources)
    res = parse_resample(resample) if isinstance(resample, str) or resample is None else resample
    notes: list[str] = []
    chosen: dict[str, tuple[Source, str]] = {}
    # 1. profile, 2. --map
    if prof is not None:
        absent = []
        for col, alts in prof.columns.items():
            _check_column_name(col, f"profile {prof.name}")
            hit = next((h for h in (idx.find(a) for a in alts) if h is not None), None)
            if hit is None:
                if not (mapping and col in mapping):
                    absent.append(f"{col} ({' or '.join(alts)})")
                continue
            chosen[col] = hit
        if absent:
            notes.append(f"profile {prof.name}: not in the files: {', '.join(absent)}")
    for col, addr in (mapping or {}).items():
        _check_column_name(col, "--map")
        hit = idx.find(addr)
        if hit is None:
            raise DataError(
                f"--map {col}={addr}: no variable {addr!r} in {', '.join(s.label for s in sources)}; "
                f"numeric variables:\n{idx.listing()}"
            )
        chosen[col] = hit
    used = {(id(s), n) for s, n in chosen.values()}
    # 3. exact column names, 4. one-signal files named after a column
    for s in sources:
        for n in s.signals:
            if is_log_column(n) and n not in chosen and (id(s), n) not in used:
                if n == "t" and s.signals[n].kind == "time":
                    continue
                chosen[n] = (s, n)
                used.add((id(s), n))
        data = [n for n in s.signals if n not in s.times]
        if is_log_column(s.stem) and s.stem not in chosen and len(data) == 1:
            chosen[s.stem] = (s, data[0])
    if not any(c != "t" for c in chosen):
        hint = "" if prof is not None else _matching_profiles(idx)
        raise DataError(
            f"{', '.join(s.label for s in sources)}: cannot tell which variables hold the log's "
            f"columns (theta, alpha, ...): give --map COLUMN=SOURCE or --profile{hint}; numeric "
            f"variables:\n{idx.listing()}"
        )
    if "t" not in chosen:
        chosen["t"] = _time_for(chosen, sources, res is not None)
    cols, info = _assemble(chosen, res, rate_tol)
    _keep_extra(cols, info, sources, chosen, keep_unmapped)
    cal, cal_note = _calibration(calibration, prof)
    _convert(cols, info, units or {}, prof, sources, chosen, cal, cal_note, notes)
    _check_required(cols, sources, required)
    _check_values(cols, info, rate_tol, res is not None, notes)
    rate = (prof.rig.get("sample_rate_hz") if prof is not None else None) or None
    if rate:
        got = 1.0 / float(np.median(np.diff(cols["t"])))
        if abs(got - float(rate)) > 0.01 * float(rate):
            notes.append(f"sample rate {got:.6g} Hz, the profile {prof.name} says {rate} Hz")
    meta = _meta(prof, idx, sources, notes)
    return ImportResult(columns=cols, info=info, sources=[s.label for s in sources], meta=meta,
                        notes=notes)  # fmt: skip


def _matching_profiles(idx: _Index) -> str:
    """`` (the bundled profile NAME maps N columns of these files)`` or ""."""
    from .profile import bundled_profiles

    hits = []
    for name in bundled_profiles():
        try:
            prof = load_profile(name)
            n = sum(1 for c, alts in prof.columns.items() if c != "t" and any(
                _safe_find(idx, a) for a in alts))  # fmt: skip
        except DataError:
            continue
        if n:
            hits.append((n, name))
    if not hits:
        return ""
    n, name = max(hits)
    return f" (the bundled profile {name!r} maps {n} column{'' if n == 1 else 's'} of these files: --profile {name})"


def _safe_find(idx: _Index, addr: str) -> bool:
    try:
        return idx.find(addr) is not None
    except DataError:
        return False


def _check_required(cols, sources, required) -> None:  # noqa: ANN001
    if required is None:
        return
    if required == "log":
        joints = sorted(
            {int(k.split("_")[1]) for k in cols if re.fullmatch(r"(theta|alpha)_\d+", k)}
        )
        required = ("t", "theta", "alpha") if not joints else ("t",) + tuple(
            f"{c}_{k}" for k in joints for c in ("theta", "alpha"))  # fmt: skip
    missing = [c for c in required if c not in cols]
    if missing:
        label = ", ".join(s.path for s in sources)
        raise DataError(
            f"{label}: missing column {missing[0]!r} (columns present: {', '.join(cols)}); "
            "give a column mapping"
        )


def _check_column_name(col: str, where: str) -> None:
    if not is_log_column(col):
        raise DataError(
            f"{where}: {col!r} is not a flexlink log column (t, theta, alpha, reference, "
            "dtheta, dalpha, applied_voltage, current, or theta_k, alpha_k, reference_k, "
            "voltage_k, current_k, ...)"
        )


def _label(s: Source, n: str) -> str:
    return f"{s.label}/{n}"


def _time_for(chosen: dict[str, tuple[Source, str]], sources: list[Source], resample: bool):
    bases: dict[tuple[int, str], tuple[Source, str]] = {}
    for s, n in chosen.values():
        tb = s.signals[n].time
        if tb is not None:
            bases.setdefault((id(s), tb), (s, tb))
    if not bases:
        cands = [(s, t) for s in sources for t in s.times]
        if len(cands) == 1:
            return cands[0]
        n0 = {c: len(s.signals[n].values) for c, (s, n) in chosen.items()}
        raise DataError(
            "no time base: none of the mapped columns has one and no variable is named "
            f"t, time or tout; give --map t=SOURCE (columns: "
            f"{', '.join(f'{c} ({k} samples)' for c, k in n0.items())})"
        )
    first = next(iter(bases.values()))
    return first


def _describe_col(col: str, s: Source, n: str, t: np.ndarray | None) -> str:
    k = len(s.signals[n].values)
    tb = s.signals[n].time
    span = f", {t[0]:.6g}–{t[-1]:.6g} s" if t is not None and len(t) else ""
    return f"{col} ({_label(s, n)}, {k} samples{', time ' + tb + span if tb else ''})"


def _assemble(chosen, res, rate_tol):  # noqa: ANN001, ANN202 - internal
    ts, tn = chosen["t"]
    t_ref = np.asarray(ts.signals[tn].values, float)
    cols: dict[str, np.ndarray] = {}
    info: dict[str, ColumnInfo] = {}
    mismatched: list[str] = []
    own_t: dict[str, np.ndarray | None] = {}
    for col, (s, n) in chosen.items():
        sig = s.signals[n]
        tb = sig.time
        tv = np.asarray(s.signals[tb].values, float) if tb is not None else None
        if col == "t":
            tv = None
        own_t[col] = tv
        v = np.asarray(sig.values, float)
        same = (
            tv is None and len(v) == len(t_ref)
            or tv is not None and len(tv) == len(t_ref) and (tv is t_ref or np.array_equal(tv, t_ref))
        )  # fmt: skip
        if col != "t" and not same:
            mismatched.append(col)
        cols[col] = v
        info[col] = ColumnInfo(
            source=_label(s, n), unit="", time_base=_label(s, tb) if tb else None, file=s.path
        )
    info["t"].time_base = _label(ts, tn)
    if mismatched and res is None:
        parts = [_describe_col("t", ts, tn, t_ref)]
        for c in mismatched:
            s, n = chosen[c]
            parts.append(_describe_col(c, s, n, own_t[c]))
        raise DataError(
            "columns of different lengths or time bases: " + "; ".join(parts) +
            "; give --resample linear (or previous, nearest; METHOD:DT for a new step) to put "
            "them on one time base over the span they share"
        )  # fmt: skip
    if res is None:
        return cols, info
    meth, dt = res
    spans = [t_ref]
    for c in mismatched:
        tv = own_t[c]
        if tv is None:
            s, n = chosen[c]
            raise DataError(
                f"{_describe_col(c, s, n, None)} has no time base and not the length of "
                f"'t' ({len(t_ref)}): cannot resample it; map its time with --map"
            )
        spans.append(tv)
    lo = max(float(np.nanmin(x)) for x in spans)
    hi = min(float(np.nanmax(x)) for x in spans)
    if not hi > lo:
        raise DataError("the columns' time spans do not overlap: cannot resample onto one base")
    if dt is None:
        grid = t_ref[(t_ref >= lo - 1e-12) & (t_ref <= hi + 1e-12)]
    else:
        grid = lo + dt * np.arange(int(math.floor((hi - lo) / dt + 1e-9)) + 1)
    out: dict[str, np.ndarray] = {}
    for c, v in cols.items():
        tv = t_ref if (c == "t" or own_t[c] is None) else own_t[c]
        if c == "t":
            out[c] = grid
            continue
        _monotonic(tv, info[c].time_base or info["t"].source)
        out[c] = _interp(meth, grid, tv, v)
        info[c].conversion = f"resampled ({meth})"
    info["t"].conversion = f"resampled grid {grid[0]:.6g}..{grid[-1]:.6g} s" + (
        f", dt {dt:g} s" if dt else ""
    )
    return out, info


def _monotonic(t: np.ndarray, name: str) -> None:
    d = np.diff(t)
    bad = np.nonzero(~(d > 0))[0]
    if bad.size:
        raise DataError(
            f"{name}: row {int(bad[0]) + 2}: time not increasing ({t[bad[0] + 1]:.6g} s after "
            f"{t[bad[0]]:.6g} s): cannot resample"
        )


def _interp(meth: str, grid: np.ndarray, tv: np.ndarray, v: np.ndarray) -> np.ndarray:
    if meth == "linear":
        return np.interp(grid, tv, v)
    i = np.searchsorted(tv, grid, side="right") - 1
    i = np.clip(i, 0, len(tv) - 1)
    if meth == "nearest":
        j = np.clip(i + 1, 0, len(tv) - 1)
        i = np.where(np.abs(tv[j] - grid) < np.abs(grid - tv[i]), j, i)
    return v[i]


def _keep_extra(cols, info, sources, chosen, keep: bool) -> None:  # noqa: ANN001
    if not keep:
        return
    ts, tn = chosen["t"]
    n = len(cols["t"])
    taken = {(id(s), nm) for s, nm in chosen.values()}
    for s in sources:
        if not s.format.startswith(("text", "Parquet")):
            continue
        for nm, sig in s.signals.items():
            if (id(s), nm) in taken or nm in cols or len(sig.values) != n:
                continue
            if sig.time is not None and not (s is ts and sig.time == tn):
                continue
            cols[nm] = np.asarray(sig.values, float)
            info[nm] = ColumnInfo(source=_label(s, nm), unit="", time_base=_label(s, tn),
                                  file=s.path)  # fmt: skip


def _calibration(cal: Calibration | None, prof: Profile | None) -> tuple[Calibration, str]:
    if cal is not None:
        return cal, "calibration given"
    if prof is not None and prof.calibration:
        return Calibration.from_dict(prof.calibration, source=f"profile {prof.name}"), (
            f"calibration of profile {prof.name}"
        )
    return Calibration(), "nominal calibration (4096 counts/rev, 1/16.5 rad/V, offset 0 V)"


def _convert(cols, info, units, prof, sources, chosen, cal, cal_note, notes) -> None:  # noqa: ANN001
    text_units: dict[str, str] = {}
    for c, (s, n) in chosen.items():
        if n in s.units:
            text_units[c] = s.units[n]
    used_cal = False
    for c in list(cols):
        fam = column_family(c)
        if fam == "other":
            info[c].unit = ""
            continue
        if c in units:
            u, how = units[c], "--units"
        elif prof is not None and c in prof.units:
            u, how = prof.units[c], f"profile {prof.name}"
        elif c in text_units and text_units[c] in UNITS[fam]:
            u, how = text_units[c], "units line of the file"
        else:
            u, how = _SI[fam], ""
        if u not in UNITS[fam]:
            raise DataError(
                f"unknown unit {u!r} for column {c!r} ({how or 'default'}; allowed: "
                f"{'|'.join(UNITS[fam])})"
            )
        f = UNITS[fam][u]
        if f is None:
            used_cal = True
            if fam == "angle":
                cols[c] = cal.counts_to_rad(cols[c])
                conv = (
                    f"counts -> rad ({cal.counts_per_rev:g} counts/rev, sign {cal.encoder_sign:+d})"
                )
            else:
                cols[c] = cal.volts_to_rad(cols[c])
                conv = f"V -> rad (offset {cal.sg_offset:g} V, gain {cal.sg_gain:.6g} rad/V)"
        elif f != 1.0:
            cols[c] = cols[c] * f
            conv = f"{u} -> {_SI[fam]}"
        else:
            conv = ""
        info[c].unit = u
        info[c].conversion = ", ".join(x for x in (info[c].conversion, conv) if x)
        sign = prof.signs.get(c, 1.0) if prof is not None else 1.0
        if sign != 1.0:
            cols[c] = cols[c] * sign
            info[c].sign = sign
    if used_cal:
        notes.append(cal_note)
    for c in units:
        _check_column_name(c, "--units")


def _check_values(cols, info, rate_tol: float, resampled: bool, notes) -> None:  # noqa: ANN001
    n = len(cols["t"])
    for c in list(cols):
        v = cols[c]
        if c != "t" and len(v) and np.all(np.isnan(v)):  # an unused column (e.g. no reference)
            del cols[c]
            del info[c]
            notes.append(f"{c}: every value is NaN (not recorded): dropped")
            continue
        if len(v) != n:  # pragma: no cover - _assemble guarantees it
            raise DataError(f"column {c!r} has {len(v)} rows, 't' has {n}")
        bad = ~np.isfinite(v)
        if bad.any() and column_family(c) != "other":
            i = int(np.argmax(bad))
            j = i
            while j + 1 < n and bad[j + 1]:
                j += 1
            what = "NaN" if np.isnan(v[i]) else "infinite"
            run = f"rows {i + 1}–{j + 1}" if j > i else f"row {i + 1}"
            raise DataError(
                f"{info[c].file}: column {c!r}, {run}: {j - i + 1} value(s) {what} "
                f"(source {info[c].source}; {int(bad.sum())} of {n} rows are not finite)"
            )
    if n < 2:
        raise DataError(f"{info['t'].file}: column 't': only {n} row(s); a log needs two")
    t = cols["t"]
    d = np.diff(t)
    bad = np.nonzero(~(d > 0))[0]
    if bad.size:
        i = int(bad[0])
        kind = "duplicated" if d[i] == 0 else "non-monotonic (decreasing)"
        raise DataError(
            f"{info['t'].file}: column 't', row {i + 2}: {kind} time {t[i + 1]:.6g} s "
            f"(after {t[i]:.6g} s)"
        )
    med = float(np.median(d))
    dev = np.nonzero(np.abs(d - med) > rate_tol * med)[0]
    if dev.size and not resampled:
        i = int(dev[0])
        raise DataError(
            f"{info['t'].file}: column 't', row {i + 2}: sample rate changes (step {d[i]:.6g} s, "
            f"median {med:.6g} s); give --resample linear:{med:.6g} to put it on a uniform grid"
        )


def _meta(prof: Profile | None, idx: _Index, sources: list[Source], notes) -> dict[str, Any]:  # noqa: ANN001
    meta: dict[str, Any] = {}
    for s in sources:
        if "flexlink" in s.meta and isinstance(s.meta["flexlink"], dict):
            meta.update(s.meta["flexlink"])
    meta["sources"] = [s.path for s in sources]
    if prof is None:
        return meta
    meta["profile"] = prof.name
    meta["rig_metadata"] = dict(prof.rig)
    params = {}
    missing = [var for var in prof.parameters.values() if idx.other(var) is None]
    if missing:
        notes.append(f"profile {prof.name}: setup variables not in the files: {', '.join(missing)}")
    for k, var in prof.parameters.items():
        v = idx.other(var)
        if v is None:
            continue
        a = np.asarray(v, float)
        params[k] = float(a) if a.ndim == 0 else a.tolist()
    if params:
        meta["parameters"] = params
    if prof.controller:
        ctl = {k: v for k, v in prof.controller.items() if k != "stages"}
        stages = []
        for st in prof.controller.get("stages", []):
            K = st["K"]
            if isinstance(K, str):
                v = idx.other(K)
                if v is None:
                    notes.append(f"controller gain {K!r} not in the files")
                    stages = None
                    break
                K = np.asarray(v, float).tolist()
            stages.append({**st, "K": K, "K_source": st["K"] if isinstance(st["K"], str) else None})
        if stages:
            ctl["stages"] = stages
            meta["controller"] = ctl
    return meta


def write_log(result: ImportResult, out: str) -> None:
    """Write an imported log as Parquet (metadata in the schema) or CSV (a ``#`` meta line)."""
    import pandas as pd

    from .._io import atomic_write, to_jsonable

    low = out.lower()
    if not low.endswith((".parquet", ".csv")):
        raise DataError(f"--out {out}: give a .parquet or .csv file")
    df = pd.DataFrame(result.columns)
    meta = dict(result.meta)
    meta["import"] = result.summary()
    doc = json.dumps(to_jsonable(meta), allow_nan=False)
    if low.endswith(".parquet"):
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pandas(df, preserve_index=False)
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), b"flexlink": doc})
        atomic_write(out, lambda tmp: pq.write_table(table, tmp), suffix=".parquet")
    else:

        def w(tmp: str) -> None:
            with open(tmp, "w", encoding="utf-8", newline="") as f:
                f.write(f"# flexlink-meta: {doc}\n")
                df.to_csv(f, index=False)

        atomic_write(out, w, suffix=".csv")
