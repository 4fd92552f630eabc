"""``flexlink check MODEL``: validate a model and print causality, signals and diagnostics."""

from __future__ import annotations

import argparse

from ._common import add_model_arg, add_set_arg, load_from_args, print_json
from .linearize import add_physics_args, checked_linearize


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check",
        help="validate a model; print causality, states, inputs, outputs and diagnostics",
        description="Validate MODEL (bundled name or model file) and print its causality "
        "assignment, states, inputs, outputs and diagnostics.",
    )
    add_model_arg(p)
    add_set_arg(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_physics_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    model = load_from_args(args)
    lin = checked_linearize(model, args)
    diags = model.diagnostics()
    caus_rows = None
    storage_rows = None
    caus = lin.meta.get("causality") if lin.meta else None
    if caus is None and getattr(model, "graph", None) is not None:
        caus = model.graph.causality()
    if caus is not None:
        caus_rows = caus.table()
        storage_rows = caus.storage_table()
    if args.json:
        print_json(
            {
                "model": model.name,
                "valid": True,
                "states": lin.states,
                "inputs": lin.inputs,
                "outputs": lin.outputs,
                "causality": caus_rows,
                "storage_causality": storage_rows,
                "merged_states": lin.meta.get("merged_states", {}),
                "derivative_causality": lin.meta.get("derivative_causality", []),
                "algebraic_loops": lin.meta.get("algebraic_loops", []),
                "diagnostics": [d.to_dict() for d in diags],
            }
        )
        return 0
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    con = Console(highlight=False)
    con.print(
        f"[bold]{model.name}[/bold]: valid ({lin.n_states} states, "
        f"{lin.n_inputs} input(s), {lin.n_outputs} output(s))"
    )
    if caus_rows is not None:
        if len(caus_rows) <= 200:
            t = Table(title="Causality (which end sets the effort)")
            for col in ("bond", "from", "to", "effort_set_by"):
                t.add_column(col)
            for r in caus_rows:
                t.add_row(*(escape(r[k]) for k in ("bond", "from", "to", "effort_set_by")))
            con.print(t)
        else:
            con.print(f"causality: {len(caus_rows)} bonds assigned (table omitted; use --json)")
        n_int = sum(1 for r in storage_rows if r["causality"] == "integral")
        n_der = len(storage_rows) - n_int
        con.print(f"storage ports: {n_int} integral, {n_der} derivative")
        for r in storage_rows:
            if r["causality"] == "derivative":
                con.print(
                    f"  derivative causality (eliminated): {r['element']}:{r['port']}", markup=False
                )
    else:
        con.print("causality: not a bond graph (equations derived directly)")
    merged = lin.meta.get("merged_states", {})
    for st, members in merged.items():
        con.print(f"  merged into state {st}: {', '.join(members)}", markup=False)
    for lp in lin.meta.get("algebraic_loops", []):
        con.print(f"  algebraic loop solved: {', '.join(lp)}", markup=False)
    con.print("states:  " + ", ".join(lin.states), markup=False)
    con.print("inputs:  " + ", ".join(lin.inputs), markup=False)
    con.print("outputs: " + ", ".join(lin.outputs), markup=False)
    t = Table(title="Diagnostics")
    t.add_column("level")
    t.add_column("code")
    t.add_column("message", overflow="fold")
    for d in diags:
        t.add_row(d.level, d.code, escape(d.message))
    con.print(t)
    return 0
