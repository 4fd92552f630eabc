"""``flexlink models [NAME] [--json]``: the bundled models, short; one model's parameters.

Without ``NAME``: one line per model (name, one-line description, number of
parameters), the bundled models first, then the bundled example model files (loadable
by name, e.g. ``flexlink linearize rlc``). With ``NAME``: that model's parameters
(name, default, unit, range or choices, meaning), wrapped to the terminal's width.
"""

from __future__ import annotations

import argparse
import textwrap
from typing import Any

__all__ = ["register", "run", "models_table", "model_entry"]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "models",
        help="list the bundled models; 'models NAME' shows one model's parameters",
        description="List each bundled model and bundled example model file with a one-line "
        "description and its number of parameters. 'flexlink models NAME' shows the "
        "parameters of one model (name, default, unit, range or choices, meaning). Override "
        "values with --set NAME=VALUE on any command.",
    )
    p.add_argument(
        "name",
        nargs="?",
        metavar="NAME",
        help="show this model's parameters (a bundled model or example file name)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _entry(spec: Any, source: str, file: str | None = None) -> dict[str, Any]:
    d = spec.to_dict()
    for p, par in zip(d["parameters"], spec.parameters, strict=True):
        p["meaning"] = p.get("description", "")
        p["range"] = par.range_text()
    d["n_parameters"] = len(d["parameters"])
    d["source"] = source
    if file is not None:
        d["file"] = file
    return d


def models_table() -> list[dict[str, Any]]:
    """Every bundled model, then every bundled example file, as a dict.

    Each has ``name``, ``description``, ``n_parameters``, ``source`` (``"bundled"`` or
    ``"example-file"``; files also ``file``) and ``parameters``: each parameter carries
    ``name``, ``default``, ``unit``, ``meaning`` (= ``description``), ``kind``, ``range``
    (text) and its limits or choices.
    """
    from ..models.filemodel import bundled_files, file_spec
    from ..models.registry import list_models

    out = [_entry(spec, "bundled") for spec in list_models()]
    names = {m["name"] for m in out}
    for name, path in bundled_files().items():
        if name not in names:
            entry = _entry(file_spec(path), "example-file", path)
            entry["name"] = name  # the name it loads by (the file's stem)
            out.append(entry)
    return out


def model_entry(name: str) -> dict[str, Any]:
    """One model's entry of :func:`models_table` (UnknownModelError if none)."""
    from ..errors import UnknownModelError

    models = models_table()
    for m in models:
        if m["name"] == name:
            return m
    raise UnknownModelError(
        f"unknown model {name!r}; 'flexlink models' lists: {', '.join(m['name'] for m in models)}"
    )


def _default_text(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def run(args: argparse.Namespace) -> int:
    from ._common import print_json

    if args.name:
        entry = model_entry(args.name)
        if args.json:
            print_json({"model": entry})
            return 0
        _print_model(entry)
        return 0
    models = models_table()
    if args.json:
        print_json({"models": models})
        return 0
    width = _width()
    name_w = max(len(m["name"]) for m in models)
    print(f"{'model':<{name_w}}  params  description")
    for m in models:
        desc = m["description"].splitlines()[0] if m["description"] else ""
        if m["source"] != "bundled":
            desc = f"(example file) {desc}"
        room = max(width - name_w - 10, 20)
        print(
            f"{m['name']:<{name_w}}  {m['n_parameters']:>6}  {textwrap.shorten(desc, room, placeholder=' …')}"
        )
    print("Parameters of one model: flexlink models NAME")
    return 0


def _width() -> int:
    import shutil

    return max(shutil.get_terminal_size((100, 24)).columns, 60)


def _print_model(m: dict[str, Any]) -> None:
    width = _width()
    wrap = textwrap.TextWrapper(width=width, subsequent_indent="  ")
    print(wrap.fill(f"{m['name']}: {m['description']}"))
    if m.get("file"):
        print(f"file: {m['file']}")
    print(f"{len(m['parameters'])} parameters (override with --set NAME=VALUE):")
    body = textwrap.TextWrapper(width=width, initial_indent="      ", subsequent_indent="      ")
    for p in m["parameters"]:
        unit = f" {p['unit']}" if p["unit"] else ""
        head = f"  {p['name']} = {_default_text(p['default'])}{unit}"
        rng = p["range"]
        if rng:
            head += f"    {'one of: ' if p.get('choices') else 'range '}{rng}"
        print(textwrap.fill(head, width=width, subsequent_indent="        "))
        if p["meaning"]:
            print(body.fill(p["meaning"]))
