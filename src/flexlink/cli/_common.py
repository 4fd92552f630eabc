"""Helpers shared by the sub-commands: model arguments, JSON output, atomic writes."""

from __future__ import annotations

import argparse
import json
from typing import Any

from .._io import atomic_write, to_jsonable

__all__ = [
    "METRIC_UNITS",
    "fmt_number",
    "metrics_text",
    "spec_text",
    "PLOT_FORMATS",
    "add_quiet_arg",
    "check_output_path",
    "progress",
    "save_figure",
    "show_progress",
    "add_model_arg",
    "add_set_arg",
    "load_from_args",
    "print_json",
    "to_jsonable",
    "atomic_write",
]


def add_model_arg(p: argparse.ArgumentParser, *, optional: bool = False) -> None:
    """Add the MODEL positional (a bundled model name or a model file path)."""
    if optional:
        p.add_argument(
            "model",
            nargs="?",
            default="lumped",
            metavar="MODEL",
            help="bundled model name (see 'flexlink models') or file; default lumped",
        )
    else:
        p.add_argument(
            "model", metavar="MODEL", help="bundled model name (see 'flexlink models') or file"
        )


def add_set_arg(p: argparse.ArgumentParser) -> None:
    """Add ``--set NAME=VALUE`` (repeatable)."""
    p.add_argument(
        "--set",
        dest="set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a model parameter (repeatable)",
    )


def load_from_args(args: argparse.Namespace, model_attr: str = "model") -> Any:
    """Load the model named by ``args`` with its ``--set`` overrides."""
    from ..bondgraph.params import parse_assignments
    from ..models.registry import load_model

    return load_model(getattr(args, model_attr), parse_assignments(getattr(args, "set", [])))


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout."""
    print(json.dumps(to_jsonable(obj), indent=None, allow_nan=False))


#: figure formats chosen by the file's suffix
PLOT_FORMATS = ("png", "pdf", "svg")


def check_output_path(path: str, option: str, *, formats: tuple[str, ...] | None = None) -> str:
    """Validate an output file before any work: its folder exists, its suffix is known.

    Returns the format (the suffix without the dot, lower case). Raises
    :class:`~flexlink.errors.UsageError` (exit 2 with ``error:``) otherwise.
    """
    import os

    from ..errors import UsageError

    fmt = os.path.splitext(path)[1].lower().lstrip(".")
    if formats is not None and fmt not in formats:
        raise UsageError(
            f"{option} {path!r}: the format is chosen by the suffix; use one of "
            f"{', '.join('.' + f for f in formats)}"
        )
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise UsageError(f"{option} {path!r}: the folder {folder!r} does not exist")
    if not os.access(folder, os.W_OK):
        raise UsageError(f"{option} {path!r}: the folder {folder!r} is not writable")
    if os.path.isdir(path):
        raise UsageError(f"{option} {path!r} is a folder; give a file name")
    return fmt


def save_figure(fig: Any, path: str, *, dpi: int = 110) -> None:
    """Write a matplotlib figure atomically in the format its suffix names (png, pdf, svg)."""
    fmt = check_output_path(path, "--plot", formats=PLOT_FORMATS)
    atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=dpi), suffix="." + fmt)


def add_quiet_arg(p: argparse.ArgumentParser) -> None:
    """Add ``--quiet`` (no progress display on stderr)."""
    p.add_argument(
        "--quiet",
        action="store_true",
        help="no progress display on stderr (it is also off when stderr is not a terminal)",
    )


class _NoProgress:
    def update(self, done: float | None = None, total: float | None = None, **_: Any) -> None:
        pass


class _Progress:
    def __init__(self, progress: Any, task: Any):
        self._p, self._task = progress, task

    def update(
        self, done: float | None = None, total: float | None = None, description: str | None = None
    ) -> None:
        kw: dict[str, Any] = {}
        if done is not None:
            kw["completed"] = done
        if total is not None:
            kw["total"] = total
        if description is not None:
            kw["description"] = description
        self._p.update(self._task, **kw)


def show_progress(args: argparse.Namespace | None) -> bool:
    """``True`` when a progress display belongs on stderr (a terminal, no ``--quiet``)."""
    import sys

    if args is not None and getattr(args, "quiet", False):
        return False
    return bool(getattr(sys.stderr, "isatty", lambda: False)())


def progress(args: argparse.Namespace | None, description: str, total: float | None = None) -> Any:
    """A rich progress display on stderr for long work, as ``reproduce`` shows.

    A context manager yielding an object with ``update(done=, total=, description=)``;
    without a known total it shows a spinner and the elapsed time. Nothing is shown with
    ``--quiet`` or when stderr is not a terminal.

    Examples
    --------
    >>> with progress(None, "searching") as bar:   # stderr is not a terminal here
    ...     bar.update(done=1, total=2)
    """
    import contextlib

    @contextlib.contextmanager
    def _cm() -> Any:
        if not show_progress(args):
            yield _NoProgress()
            return
        from rich.console import Console
        from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

        cols = [SpinnerColumn(), TextColumn("{task.description}")]
        if total is not None:
            cols.append(BarColumn())
        cols.append(TimeElapsedColumn())
        with Progress(*cols, console=Console(stderr=True), transient=True) as p:
            yield _Progress(p, p.add_task(description, total=total))

    return _cm()


#: unit of each step metric as printed (final_value/peak_value are printed in degrees)
METRIC_UNITS: dict[str, str] = {
    "rise_time": "s",
    "settling_time": "s",
    "overshoot_pct": "%",
    "steady_state_error_pct": "%",
    "max_deflection_deg": "deg",
    "peak_voltage": "V",
    "peak_time": "s",
    "control_energy": "V^2 s",
    "residual_vibration_deg": "deg",
    "undershoot_pct": "%",
    "final_value": "deg",
    "peak_value": "deg",
}

#: metrics held in radians (hub angle) that the text output shows in degrees
_RAD_METRICS = ("final_value", "peak_value")


def fmt_number(v: Any, digits: int = 4) -> str:
    """A number for people: ``digits`` significant digits, ``inf``/``n/a`` spelled out.

    Examples
    --------
    >>> fmt_number(4.90093020694656), fmt_number(2606.019045426029), fmt_number(None)
    ('4.901', '2606', 'n/a')
    >>> fmt_number(4.4925334875672175e-14), fmt_number(float("inf"))
    ('4.493e-14', 'inf')
    """
    import math

    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return str(v)
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if math.isnan(f):
        return "n/a"
    if math.isinf(f):
        return "inf" if f > 0 else "-inf"
    text = f"{f:.{digits}g}"
    return "0" if text in ("0", "-0") else text


def metrics_text(metrics: dict[str, Any], target_deg: float, spec_table: Any = None) -> str:
    """The step metrics as aligned text with a unit on every number.

    The hub angle's final and peak values are shown in degrees, like the target; a
    response flagged ``not_settled`` says so instead of showing a settling time.
    ``spec_table`` (a :class:`~flexlink.control.specs.SpecTable`) adds the Table 5.1
    pass/fail lines.

    Examples
    --------
    >>> m = {"settling_time": float("inf"), "final_value": 1.3963, "flags": ["not_settled"]}
    >>> print(metrics_text(m, 80.0))
    target                   80 deg
    settling_time            not settled (inf)
    final_value              80 deg
    flags                    not_settled
    """
    import math

    lines = [f"{'target':<24} {fmt_number(target_deg)} deg"]
    flags = list(metrics.get("flags") or [])
    for k, v in metrics.items():
        if k == "flags":
            continue
        unit = METRIC_UNITS.get(k, "")
        if k in _RAD_METRICS and v is not None:
            v = math.degrees(float(v))
        if k == "settling_time" and ("not_settled" in flags or fmt_number(v) == "inf"):
            lines.append(f"{k:<24} not settled (inf)")
            continue
        num = fmt_number(v)
        lines.append(f"{k:<24} {num}" + (f" {unit}" if unit and num not in ("n/a",) else ""))
    lines.append(f"{'flags':<24} {', '.join(flags) if flags else 'none'}")
    if spec_table is not None:
        lines.append("")
        lines.append(spec_text(spec_table))
    return "\n".join(lines)


def spec_text(spec_table: Any) -> str:
    """Table 5.1 pass/fail as text: value and limit with units, margin, PASS/FAIL."""
    rows = spec_table.to_dict()["table"]
    out = [f"{'spec (Table 5.1)':<24} {'value':>12} {'limit':>12} {'margin':>9}  result"]
    for name, r in rows.items():
        unit = r.get("unit") or METRIC_UNITS.get(name, "")
        value = f"{fmt_number(r.get('value'))} {unit}".strip()
        limit = f"{fmt_number(r.get('limit'))} {unit}".strip()
        margin = r.get("margin")
        pct = None if margin is None else 100 * float(margin)
        mtext = "n/a" if pct is None else (f"{pct:.1f}%" if abs(pct) < 1e4 else f"{pct:.3g}%")
        result = "pass" if r.get("passed") else "FAIL"
        out.append(f"{name:<24} {value:>12} {limit:>12} {mtext:>9}  {result}")
    out.append(f"{'all specs':<24} {'PASS' if spec_table.passed else 'FAIL':>12}")
    return "\n".join(out)
