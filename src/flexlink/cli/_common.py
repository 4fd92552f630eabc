"""Helpers shared by the sub-commands: model arguments, JSON output, atomic writes."""

from __future__ import annotations

import argparse
import json
from typing import Any

from .._io import atomic_write, to_jsonable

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


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout."""
    print(json.dumps(to_jsonable(obj), indent=None, allow_nan=False))
