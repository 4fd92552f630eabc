"""The command line as a newcomer meets it: help texts, `models`, output files."""

from __future__ import annotations

import argparse
import json
import os
import re
from pathlib import Path

import pytest

from flexlink.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_option_of_every_command_has_help_text():
    missing = []
    for name, sp in _subparsers().items():
        assert sp.description, f"{name} has no description"
        assert "``" not in sp.description, f"{name}'s description has reST markup"
        for a in sp._actions:
            if isinstance(a, argparse._HelpAction):
                continue
            if not a.help or a.help == argparse.SUPPRESS:
                missing.append(f"{name} {'/'.join(a.option_strings) or a.dest}")
    assert not missing, f"options without help: {missing}"


def test_identify_help_reads_as_prose(capsys):
    with pytest.raises(SystemExit):
        main(["identify", "--help"])
    out = capsys.readouterr().out
    description = out.split("\n\n")[1]
    assert not description.startswith("``") and "flexlink identify``" not in out
    assert "--kind" in out and "free-vibration" in out.split("--kind", 2)[2]


def _synopsis_lines() -> list[tuple[str, str, str]]:
    """``(file:line, command, text)`` of every ``flexlink CMD ...`` line in the docs."""
    out = []
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        lines = path.read_text(encoding="utf-8").splitlines()
        in_block = False
        for i, line in enumerate(lines, 1):
            if line.lstrip().startswith("```"):
                in_block = not in_block
                continue
            m = re.match(r"^\s*(?:\$ )?flexlink ([a-z][\w-]*)\b(.*)$", line)
            if in_block and m:
                # continuation lines of a synopsis are indented and start with [ or --
                text = m.group(2)
                j = i
                while j < len(lines) and re.match(r"^\s+[\[\-|(]", lines[j]):
                    text += " " + lines[j]
                    j += 1
                out.append((f"{path.relative_to(ROOT)}:{i}", m.group(1), text))
    return out


SYNOPSES = _synopsis_lines()


@pytest.mark.parametrize(("where", "command", "text"), SYNOPSES, ids=[s[0] for s in SYNOPSES])
def test_docs_option_lists_match_the_parsers(where, command, text):
    parsers = _subparsers()
    assert command in parsers, f"{where}: no command {command!r}"
    known = {o for a in parsers[command]._actions for o in a.option_strings}
    text = re.sub(r"\$\([^)]*\)", "", text)  # a nested $(flexlink other ...) is not ours
    used = set(re.findall(r"(?<![\w-])(--[a-z][\w-]*)", text))
    unknown = sorted(used - known)
    assert not unknown, f"{where}: flexlink {command} has no option {unknown}"


def test_models_list_is_short_and_names_whole(capsys):
    assert main(["models"]) == 0
    out = capsys.readouterr().out.splitlines()
    names = [line.split()[0] for line in out[1:-1]]
    assert {"lumped", "thesis-rayleigh", "beam", "assumed-modes", "rlc", "dc_motor"} <= set(names)
    assert len(out) < 20
    lumped = next(line for line in out if line.startswith("lumped "))
    assert lumped.split()[1] == "13"  # number of parameters


def test_models_name_shows_one_model(capsys):
    assert main(["models", "beam"]) == 0
    out = capsys.readouterr().out
    assert "theory = euler-bernoulli" in out and "timoshenko" in out
    assert main(["models", "rlc", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)["model"]
    assert d["name"] == "rlc" and d["n_parameters"] == 3 and d["source"] == "example-file"
    assert [p["name"] for p in d["parameters"]] == ["R", "L", "C"]
    assert main(["models", "nope"]) == 2
    assert "unknown model 'nope'" in capsys.readouterr().err


def test_models_json_keeps_its_shape(capsys):
    assert main(["models", "--json"]) == 0
    models = json.loads(capsys.readouterr().out)["models"]
    lumped = next(m for m in models if m["name"] == "lumped")
    assert {"name", "description", "parameters"} <= set(lumped)
    assert {"name", "default", "unit", "meaning"} <= set(lumped["parameters"][0])
    assert any(m["name"] == "rlc" for m in models)


def test_bundled_model_files_load_by_name(capsys):
    assert main(["linearize", "rlc", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["A"] == [[0.0, 2.0], [-50.0, -20.0]]  # model-format.md's hand result


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_atomic_write_respects_the_umask(tmp_path, mask):
    from flexlink._io import atomic_write

    old = os.umask(mask)
    try:
        path = tmp_path / "out.txt"
        atomic_write(path, lambda tmp: Path(tmp).write_text("x"))
        with open(tmp_path / "plain.txt", "w") as fh:
            fh.write("x")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask
    assert (tmp_path / "plain.txt").stat().st_mode & 0o777 == 0o666 & ~mask


def test_output_paths_are_checked_before_any_work(tmp_path):
    from flexlink.cli._common import PLOT_FORMATS, check_output_path
    from flexlink.errors import UsageError

    assert check_output_path(str(tmp_path / "a.PDF"), "--plot", formats=PLOT_FORMATS) == "pdf"
    with pytest.raises(UsageError, match="suffix"):
        check_output_path(str(tmp_path / "a.jpg"), "--plot", formats=PLOT_FORMATS)
    with pytest.raises(UsageError, match="does not exist"):
        check_output_path("/nonexistent/x.png", "--plot", formats=PLOT_FORMATS)
