"""Readers of raw rig files: every numeric variable of a file, addressed by name.

A :class:`Source` is what one file holds, before any mapping to flexlink's columns:

- **signals** (1-D, addressable by ``--map``): a top-level vector ``x``; column ``i`` of a
  matrix ``m`` as ``m:i`` (a "wide" matrix, fewer rows than columns, as Simulink's *To File*
  block writes ``[t; y1; y2]``, is transposed first); column ``i`` of a Simulink
  *Structure With Time* ``s`` (``s.time``, ``s.signals.values``) as ``s:i``; struct fields as
  ``s.field``; a column of a delimited text or Parquet table by its header name.
- **time bases**: a variable named ``t``, ``time`` or ``tout``; the ``time`` field of a
  Structure With Time; column 0 of a matrix when it is strictly increasing (Simulink's
  *Array* format and ``[t, ref, meas]`` scope buffers). Each signal records its time base.
- **others**: scalars and small matrices (a rig's setup variables, e.g. LQR gains).

Formats: MATLAB v5/v7 ``.mat`` (scipy.io), v7.3 ``.mat`` (HDF5, h5py; MATLAB's column-major
arrays are transposed back), delimited text (delimiter sniffed among ``, ; tab |`` and
whitespace; leading ``#``/``%`` comment lines and header lines skipped; a units line under
the header is read), Parquet.

Examples
--------
>>> import os, tempfile
>>> p = os.path.join(tempfile.mkdtemp(), "run.txt")
>>> _ = open(p, "w").write("# rig 3, 2024-05-01\\ntime;enc\\n0;1\\n0.5;2\\n1.0;4\\n")
>>> s = read_source(p)
>>> sorted(s.signals), s.signals["enc"].time
(['enc', 'time'], 'time')
"""

from __future__ import annotations

import csv
import os
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import DataError

__all__ = ["Signal", "Source", "read_source", "TIME_NAMES", "describe_array"]

#: variable names recognised as time without a mapping
TIME_NAMES: tuple[str, ...] = ("t", "time", "tout")


@dataclass
class Signal:
    """A 1-D numeric signal of a source: its values and the name of its time base."""

    name: str
    values: np.ndarray
    time: str | None = None
    kind: str = "vector"


@dataclass
class Source:
    """Everything numeric one file holds (see the module docstring for the addressing)."""

    path: str
    format: str
    signals: dict[str, Signal] = field(default_factory=dict)
    times: list[str] = field(default_factory=list)
    others: dict[str, np.ndarray] = field(default_factory=dict)
    listing: list[str] = field(default_factory=list)
    units: dict[str, str] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def stem(self) -> str:
        return os.path.splitext(os.path.basename(self.path))[0]

    @property
    def label(self) -> str:
        return os.path.basename(self.path)

    def describe(self) -> str:
        """Every numeric variable with its shape, one per line (scalars on one line)."""
        scal = [x[: -len(" scalar")] for x in self.listing if x.endswith(" scalar")]
        rest = [x for x in self.listing if not x.endswith(" scalar")]
        lines = [f"  {self.label}: {x}" for x in rest]
        if scal:
            lines.append(f"  {self.label}: scalars: {', '.join(scal)}")
        return "\n".join(lines)


def describe_array(a: np.ndarray) -> str:
    """Shape as MATLAB prints it (``51087×4``)."""
    return "×".join(str(n) for n in a.shape) if a.ndim else "scalar"


def read_source(path: str) -> Source:
    """Read one raw file (``.mat`` v5/v7/v7.3, ``.parquet``, delimited text)."""
    if not os.path.exists(path):
        raise DataError(f"{path}: file not found")
    if os.path.isdir(path):
        raise DataError(f"{path}: is a directory, not a log file")
    if os.path.getsize(path) == 0:
        raise DataError(f"{path}: empty file (0 bytes)")
    ext = os.path.splitext(path)[1].lower()
    if ext == ".mat":
        src = _read_mat(path)
    elif ext in (".parquet", ".pq"):
        src = _read_parquet(path)
    else:
        src = _read_text(path)
    if not src.signals:
        what = "; ".join(src.listing) or "no numeric variables"
        raise DataError(f"{path}: no signal (a numeric vector of two or more samples): {what}")
    return src


# ---------------------------------------------------------------- MATLAB


def _read_mat(path: str) -> Source:
    try:
        import h5py

        is_h5 = h5py.is_hdf5(path)
    except ImportError:  # pragma: no cover - h5py is a dependency
        is_h5 = False
    if is_h5:
        return _read_mat_h5(path)
    import scipy.io

    try:
        d = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)
    except NotImplementedError as exc:  # v7.3 without an HDF5 signature: truncated
        raise DataError(f"{path}: cannot read as MATLAB v7.3 (HDF5) file ({exc})") from exc
    except Exception as exc:  # noqa: BLE001 - scipy raises ValueError/TypeError/MatReadError/...
        raise DataError(
            f"{path}: cannot read as a MATLAB .mat file ({type(exc).__name__}: {exc}); "
            "truncated or not a .mat file?"
        ) from exc
    flat: dict[str, np.ndarray] = {}
    strings: dict[str, str] = {}
    for k, v in d.items():
        if k.startswith("__"):
            continue
        _flatten_v5(k, v, flat, strings)
    src = Source(path=path, format="MATLAB v5/v7 .mat")
    src.meta["strings"] = strings
    _interpret(flat, src)
    return src


def _flatten_v5(name: str, v: Any, out: dict[str, np.ndarray], strings: dict[str, str]) -> None:
    if hasattr(v, "_fieldnames"):  # scipy mat_struct
        for f in v._fieldnames:
            _flatten_v5(f"{name}.{f}", getattr(v, f), out, strings)
        return
    if isinstance(v, str):
        strings[name] = v
        return
    a = np.asarray(v)
    if a.dtype == object:  # a cell or struct array
        for i, e in enumerate(a.ravel()):
            _flatten_v5(f"{name}({i + 1})", e, out, strings)
        return
    if a.dtype.kind in "US":
        strings[name] = str(a)
        return
    if a.dtype.kind in "fiub" or a.dtype.kind == "c":
        out[name] = a


def _read_mat_h5(path: str) -> Source:
    import h5py

    flat: dict[str, np.ndarray] = {}
    try:
        with h5py.File(path, "r") as f:

            def visit(prefix: str, g: Any) -> None:
                for key in g:
                    if key.startswith("#"):  # '#refs#', '#subsystem#'
                        continue
                    obj = g[key]
                    name = f"{prefix}.{key}" if prefix else key
                    if isinstance(obj, h5py.Group):
                        visit(name, obj)
                        continue
                    cls = obj.attrs.get("MATLAB_class", b"")
                    cls = cls.decode() if isinstance(cls, bytes) else str(cls)
                    if cls in ("char", "cell", "function_handle") or obj.dtype.kind not in "fiub":
                        continue
                    if obj.attrs.get("MATLAB_empty", 0):
                        flat[name] = np.zeros((0,))
                        continue
                    a = np.asarray(obj[()])
                    flat[name] = np.squeeze(a.T) if a.ndim >= 2 else a

            visit("", f)
    except OSError as exc:
        raise DataError(
            f"{path}: cannot read as a MATLAB v7.3 (HDF5) .mat file ({exc}); truncated?"
        ) from exc
    src = Source(path=path, format="MATLAB v7.3 (HDF5) .mat")
    _interpret(flat, src)
    return src


def _is_time(v: np.ndarray) -> bool:
    if v.ndim != 1 or v.size < 2 or not np.all(np.isfinite(v[: min(v.size, 1000)])):
        return False
    d = np.diff(v)
    return bool(np.all(d > 0))


def _interpret(flat: dict[str, np.ndarray], src: Source) -> None:
    """Find Structures With Time, time-first matrices, vectors and setup variables."""
    done: set[str] = set()
    # Simulink Structure With Time (or Structure, time empty): P.time + P.signals.values
    for key in list(flat):
        m = re.fullmatch(r"(.*)\.signals(\(\d+\))?\.values", key)
        if not m:
            continue
        prefix, idx = m.group(1), m.group(2) or ""
        vals = np.asarray(flat[key], float)
        tkey = f"{prefix}.time"
        tv = flat.get(tkey)
        has_t = tv is not None and np.asarray(tv).size >= 2
        if vals.ndim == 1:
            vals = vals[:, None]
        if vals.ndim != 2:
            src.listing.append(f"{key} {describe_array(vals)} (not 1-D or 2-D: skipped)")
            done.add(key)
            continue
        if has_t and vals.shape[0] != np.asarray(tv).size and vals.shape[1] == np.asarray(tv).size:
            vals = vals.T
        base = f"{prefix}{idx}"
        kind = "Structure With Time" if has_t else "Structure (no time)"
        zero = [i for i in range(vals.shape[1]) if np.all(vals[:, i] == 0)]
        note = f"; column(s) {', '.join(map(str, zero))} all zero" if zero else ""
        if has_t:
            tvec = np.asarray(tv, float).ravel()
            src.signals[tkey] = Signal(tkey, tvec, tkey, "time")
            if tkey not in src.times:
                src.times.append(tkey)
            rng = f", {tvec[0]:.6g}–{tvec[-1]:.6g} s"
            done.add(tkey)
        else:
            rng = ""
        src.listing.append(
            f"{prefix} ({kind}): time {np.asarray(tv).size if has_t else 0} samples{rng}, "
            f"signals{idx}.values {describe_array(vals)} -> {base}:0..{base}:{vals.shape[1] - 1}"
            f"{note}"
        )
        for i in range(vals.shape[1]):
            src.signals[f"{base}:{i}"] = Signal(
                f"{base}:{i}", vals[:, i], tkey if has_t else None, kind
            )
        done.add(key)
        for k2 in flat:  # dimensions, plotStyle, ...: metadata of the struct
            if k2.startswith(f"{prefix}.signals"):
                done.add(k2)
    for key, a in flat.items():
        if key in done:
            continue
        a = np.asarray(a)
        if a.dtype.kind == "c":
            src.others[key] = a
            src.listing.append(f"{key} {describe_array(a)} complex")
            continue
        a = a.astype(float)
        if a.ndim == 1 and a.size >= 2:
            src.signals[key] = Signal(key, a, None, "vector")
            leaf = key.rsplit(".", 1)[-1].lower()
            if leaf in TIME_NAMES and _is_time(a):
                src.times.append(key)
            src.listing.append(f"{key} {a.size}")
        elif a.ndim == 2 and min(a.shape) >= 1 and max(a.shape) >= 2:
            if a.shape[0] < a.shape[1] and a.shape[0] <= 16:  # wide: To File [t; y1; ...]
                a = a.T
                wide = " (stored wide, read transposed)"
            else:
                wide = ""
            small = a.shape[0] <= 16 and a.shape[1] <= 16 and a.shape[0] < 50
            timed = a.shape[1] >= 2 and a.shape[0] > 16 and _is_time(a[:, 0])
            desc = f"{key} {describe_array(a)}{wide}"
            if timed:
                tk = f"{key}:0"
                desc += (
                    f" (column 0 increasing: time {a[0, 0]:.6g}–{a[-1, 0]:.6g} s) -> "
                    f"{key}:1..{key}:{a.shape[1] - 1}"
                )
                src.times.append(tk)
            elif not small:
                desc += f" -> {key}:0..{key}:{a.shape[1] - 1}"
            src.listing.append(desc)
            if small and not timed:
                src.others[key] = a
                continue
            for i in range(a.shape[1]):
                nm = f"{key}:{i}"
                src.signals[nm] = Signal(nm, a[:, i], f"{key}:0" if timed else None, "matrix")
        elif a.ndim <= 1:
            src.others[key] = a.reshape(-1)[0] if a.size == 1 else a
            src.listing.append(f"{key} {'scalar' if a.size == 1 else describe_array(a)}")
        else:
            src.others[key] = a
            src.listing.append(f"{key} {describe_array(a)} (not 1-D or 2-D)")
    _attach_times(src)


def _attach_times(src: Source) -> None:
    """A signal without a time base gets the file's only time base of the same length."""
    for s in src.signals.values():
        if s.time is not None:
            continue
        if s.name in src.times:
            s.time = s.name
            continue
        same = [t for t in src.times if src.signals[t].values.size == s.values.size]
        if len(same) == 1:
            s.time = same[0]


# ---------------------------------------------------------------- tables


def _read_parquet(path: str) -> Source:
    import pandas as pd

    try:
        df = pd.read_parquet(path)
    except Exception as exc:  # noqa: BLE001 - pyarrow raises many types for malformed files
        raise DataError(f"{path}: cannot read as Parquet ({type(exc).__name__}: {exc})") from exc
    src = Source(path=path, format="Parquet")
    try:
        import pyarrow.parquet as pq

        md = pq.read_schema(path).metadata or {}
        if b"flexlink" in md:
            import json

            src.meta["flexlink"] = json.loads(md[b"flexlink"])
    except Exception:  # noqa: BLE001 - metadata is optional
        pass
    if len(df) == 0:
        raise DataError(f"{path}: empty file (a header but no data rows)")
    _table_to_source(df, src, first_line=None)
    return src


_NUM = re.compile(r"^\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?\s*$|^\s*[-+]?(nan|inf)\s*$", re.I)


def _is_num(s: str) -> bool:
    return bool(_NUM.match(s))


def _split(line: str, delim: str | None) -> list[str]:
    return line.split() if delim is None else next(csv.reader([line], delimiter=delim))


def _read_text(path: str) -> Source:
    import pandas as pd

    try:
        with open(path, encoding="utf-8-sig", errors="strict") as f:
            head = [f.readline() for _ in range(400)]
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not a text file (binary content at byte {exc.start})") from exc
    head = [h for h in head if h != ""]
    comment = None
    pre: list[tuple[int, str]] = []  # (1-based line, text) of non-comment lines before data
    data_line = None
    delim: str | None = None
    for i, raw in enumerate(head):
        s = raw.strip()
        if not s:
            continue
        if s[0] in "#%":
            comment = comment or s[0]
            continue
        delim = _sniff(s)
        fields = _split(s, delim)
        if all(_is_num(x) for x in fields if x.strip() != "") and any(x.strip() for x in fields):
            data_line = i
            break
        pre.append((i + 1, s))
    if data_line is None:
        if pre:
            raise DataError(
                f"{path}: empty file (a header but no data rows; line {pre[0][0]}: {pre[0][1]!r})"
            )
        raise DataError(f"{path}: empty file (no data rows)")
    data_fields = _split(head[data_line].strip(), delim)
    ncol = len(data_fields)
    names: list[str] | None = None
    units: dict[str, str] = {}
    matching = [(ln, s) for ln, s in pre if len(_split(s, delim)) == ncol]
    if matching:
        names = [
            x.strip().strip('"') or f"col{j}" for j, x in enumerate(_split(matching[0][1], delim))
        ]
        if len(matching) > 1:  # a units line under the header: "s, deg, V"
            u = [x.strip().strip("[]()") for x in _split(matching[1][1], delim)]
            units = {n: uu for n, uu in zip(names, u, strict=True) if uu}
    if names is None:
        names = [f"col{j}" for j in range(ncol)]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise DataError(f"{path}: line {matching[0][0]}: column name {dup!r} appears twice")
    sep = r"\s+" if delim is None else delim
    try:
        df = pd.read_csv(
            path, sep=sep, skiprows=data_line, header=None, names=names, comment=comment,
            skip_blank_lines=True, engine="c", encoding="utf-8-sig",
            skipinitialspace=True,
        )  # fmt: skip
    except Exception as exc:  # noqa: BLE001 - pandas raises ParserError/ValueError/...
        msg = str(exc)
        m = re.search(r"line (\d+)", msg)
        where = f"line {int(m.group(1)) + data_line}: " if m else ""
        raise DataError(f"{path}: {where}cannot parse as delimited text ({msg})") from exc
    src = Source(
        path=path, format=f"text (delimiter {'whitespace' if delim is None else repr(delim)})"
    )
    src.units = units
    src.meta["first_data_line"] = data_line + 1
    flex = [ln for ln in head[:data_line] if ln.lstrip().startswith("# flexlink-meta:")]
    if flex:
        import json

        try:
            src.meta["flexlink"] = json.loads(flex[0].split(":", 1)[1])
        except json.JSONDecodeError:
            pass
    _table_to_source(df, src, first_line=data_line + 1)
    return src


def _sniff(line: str) -> str | None:
    try:
        d = csv.Sniffer().sniff(line, delimiters=",;\t|").delimiter
        if d in line:
            return d
    except csv.Error:
        pass
    return None


def _table_to_source(df: Any, src: Source, *, first_line: int | None) -> None:
    import pandas as pd

    for c in df.columns:
        name = str(c).strip()
        col = df[c]
        try:
            v = col.to_numpy(dtype=float, na_value=np.nan)
        except (TypeError, ValueError):
            num = pd.to_numeric(col, errors="coerce")
            bad = int(np.argmax(num.isna().to_numpy() & col.notna().to_numpy()))
            where = f"line {first_line + bad}" if first_line is not None else f"row {bad + 1}"
            raise DataError(
                f"{src.path}: {where}, column {name!r}: not a number ({col.iloc[bad]!r})"
            ) from None
        src.signals[name] = Signal(name, v, None, "column")
        src.listing.append(f"{name} {v.size}")
        if name.lower() in TIME_NAMES:
            src.times.append(name)
    if len(src.times) > 1:  # 't' wins over 'time' over 'tout'
        src.times.sort(key=lambda n: TIME_NAMES.index(n.lower()))
    if src.times:
        for s in src.signals.values():
            s.time = src.times[0]
