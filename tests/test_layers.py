"""The layers import downwards only: core → bondgraph → models → sim → metrics → control
→ rig → study → app/cli (imports inside functions included)."""

from __future__ import annotations

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1] / "src" / "flexlink"
ORDER = ["errors", "_io", "core", "bondgraph", "models", "sim", "metrics", "control",
         "rig", "study", "app", "cli"]  # fmt: skip
RANK = {n: i for i, n in enumerate(ORDER)}
TOP = {"app", "cli"}  # the two front ends share the top layer


def _imports(path: pathlib.Path):
    pkg = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[: len(pkg) - node.level]
                mod = ".".join(base + ([node.module] if node.module else []))
                names = [mod] if node.module else [f"{mod}.{a.name}" for a in node.names]
            else:
                names = [node.module or ""]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            yield node.lineno, name


def test_no_layer_imports_a_layer_above_it():
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        first = path.relative_to(ROOT).parts[0]
        layer = first[:-3] if first.endswith(".py") else first
        if layer not in RANK:
            continue  # __init__, __main__: the package's own entry points
        for line, name in _imports(path):
            parts = name.split(".")
            if parts[0] != "flexlink" or len(parts) < 2 or parts[1] not in RANK:
                continue
            target = parts[1]
            if RANK[target] > RANK[layer] and not {layer, target} <= TOP:
                bad.append(f"{path.relative_to(ROOT)}:{line}: {layer} imports {name}")
    assert not bad, "\n".join(bad)


def test_the_check_sees_an_upward_import(tmp_path):
    # the checker itself must be able to fail: a relative import from control into rig
    f = tmp_path / "flexlink" / "control" / "x.py"
    f.parent.mkdir(parents=True)
    f.write_text("def g():\n    from ..rig.virtual import VirtualRig\n")
    global ROOT
    saved, ROOT = ROOT, tmp_path / "flexlink"
    try:
        names = [n for _, n in _imports(f)]
    finally:
        ROOT = saved
    assert names == ["flexlink.rig.virtual"]
