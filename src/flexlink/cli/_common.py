"""Helpers shared by the sub-commands: model arguments, JSON output, atomic writes."""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
from collections.abc import Callable
from typing import Any

__all__ = [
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
        p.add_argument("model", nargs="?", default="lumped", metavar="MODEL")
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


def to_jsonable(obj: Any) -> Any:
    """Convert numpy types, complex numbers and non-finite floats for JSON."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, complex | np.complexfloating):
        return [to_jsonable(float(obj.real)), to_jsonable(float(obj.imag))]
    if isinstance(obj, float | np.floating):
        f = float(obj)
        if math.isnan(f):
            return None
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return f
    return obj


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout."""
    print(json.dumps(to_jsonable(obj), indent=None, allow_nan=False))


def atomic_write(path: str, writer: Callable[[str], None], *, suffix: str = "") -> None:
    """Write ``path`` atomically: ``writer(tmp_path)`` then rename over ``path``."""
    directory = os.path.dirname(os.path.abspath(path)) or "."
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=suffix)
    os.close(fd)
    try:
        writer(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
