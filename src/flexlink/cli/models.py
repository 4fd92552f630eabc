"""``flexlink models [--json]``: list the bundled models with their parameters."""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["register", "run", "models_table"]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "models",
        help="list the bundled models and their parameters",
        description="List each bundled model with a one-line description and its parameters "
        "(name, default, unit, meaning). Override values with --set NAME=VALUE on any command.",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def models_table() -> list[dict[str, Any]]:
    """Every bundled model as ``{"name", "description", "parameters": [...]}``.

    Each parameter carries ``name``, ``default``, ``unit``, ``meaning`` (= ``description``),
    ``kind``, ``range`` (text) and its limits or choices.
    """
    from ..models.registry import list_models

    out = []
    for spec in list_models():
        d = spec.to_dict()
        for p, par in zip(d["parameters"], spec.parameters, strict=True):
            p["meaning"] = p.get("description", "")
            p["range"] = par.range_text()
        out.append(d)
    return out


def run(args: argparse.Namespace) -> int:
    from ._common import print_json

    models = models_table()
    if args.json:
        print_json({"models": models})
        return 0
    from rich.console import Console
    from rich.table import Table

    console = Console(soft_wrap=False)
    for m in models:
        table = Table(title=f"[bold]{m['name']}[/bold] - {m['description']}", title_justify="left")
        table.add_column("parameter", style="cyan", no_wrap=True)
        table.add_column("default", justify="right")
        table.add_column("unit")
        table.add_column("range / choices")
        table.add_column("meaning")
        for p in m["parameters"]:
            rng = p["range"]
            dflt = p["default"]
            dtext = f"{dflt:.6g}" if isinstance(dflt, float) else str(dflt)
            table.add_row(p["name"], dtext, p["unit"], rng, p["meaning"])
        console.print(table)
    return 0
