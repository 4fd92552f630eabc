"""Helpers shared by the sub-commands: model arguments, JSON output, atomic writes."""

from __future__ import annotations

import argparse
import json
from typing import Any

from .._io import atomic_write, to_jsonable

__all__ = [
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
