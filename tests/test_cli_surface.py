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


@pytest.mark.parametrize(
    "kind",
    [["--lqr"], ["--place=-5,-6,-8+20j,-8-20j"], ["--auto"], ["--lqr", "--integral"]],
    ids=["lqr", "place", "auto", "lqr-integral"],
)
def test_unknown_spec_names_are_refused_for_every_design_kind(capsys, kind):
    assert main(["design", "lumped", *kind, "--spec", "foo=1", "--json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "'foo'" in err


def test_lqr_without_Q_warns_beyond_four_states(capsys):
    assert main(["design", "lumped", "--lqr", "--json"]) == 0
    assert "warning" not in capsys.readouterr().err
    assert main(["design", "thesis-rayleigh", "--lqr", "--json"]) == 0
    err = capsys.readouterr().err
    assert "warning: --lqr without --Q uses Q = I on the 5 states" in err


def test_lqr_help_states_the_default_weights(capsys):
    with pytest.raises(SystemExit):
        main(["design", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "defaults Q = I, R = 1" in out and "default the identity I" in out


def test_a_hub_that_spins_away_is_not_settled(capsys):
    # open-loop 5 V: the hub turns at a constant rate at the end
    assert main(["step", "lumped", "--voltage", "5", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert "not_settled" in d["flags"] and d["settling_time"] == "inf"


def test_settled_metrics_ignore_oscillation_inside_the_band():
    import numpy as np

    from flexlink.metrics import step_metrics

    t = np.linspace(0.0, 10.0, 10001)
    ramp = step_metrics(t, t, target=10.0)
    assert "not_settled" in ramp.flags and ramp.settling_time == np.inf
    # settles, then oscillates with 0.8 % amplitude (inside the 2 % band) to the end
    y = 1.0 - np.exp(-3 * t) + 0.008 * np.sin(20 * t) * (t > 2)
    m = step_metrics(t, y, target=1.0)
    assert "not_settled" not in m.flags and m.settling_time < 3.0


def test_progress_goes_to_a_terminal_only(monkeypatch):
    import io
    import sys

    from flexlink.cli._common import progress, show_progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    quiet = argparse.Namespace(quiet=True)
    loud = argparse.Namespace(quiet=False)
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    assert not show_progress(loud)  # stderr is not a terminal
    monkeypatch.setattr(sys, "stderr", Tty())
    assert show_progress(loud) and not show_progress(quiet)
    with progress(loud, "working", total=2) as bar:
        bar.update(done=1)
    with progress(quiet, "working") as bar:
        bar.update(done=1)


def test_long_commands_have_quiet(capsys):
    parsers = _subparsers()
    for name in ("design", "step", "run-experiment", "montecarlo", "reproduce"):
        assert "--quiet" in {o for a in parsers[name]._actions for o in a.option_strings}, name


def test_step_text_has_units_and_degrees(capsys):
    assert main(["step", "lumped", "--lqr", "--Q", "diag(150,1,1,3)", "--R", "1"]) == 0
    out = capsys.readouterr().out
    lines: dict[str, str] = {}
    for ln in out.splitlines():
        if ln.strip():
            lines.setdefault(ln.split()[0], ln)  # the metrics come before the spec table
    assert lines["target"].endswith("80 deg") and lines["final_value"].endswith("80 deg")
    assert lines["settling_time"].endswith(" s") and lines["peak_voltage"].endswith("17.1 V")
    assert not re.search(r"\d\.\d{6,}", out)  # no 17-digit floats
    assert "max_deflection_deg" in out and "FAIL" in out and "all specs" in out
    assert main(["step", "lumped", "--voltage", "5"]) == 0
    assert "not settled" in capsys.readouterr().out


@pytest.mark.parametrize(
    "suffix, magic", [(".png", b"\x89PNG"), (".pdf", b"%PDF"), (".svg", b"<?xml")]
)
def test_step_plot_format_follows_the_suffix(tmp_path, suffix, magic):
    path = tmp_path / f"step{suffix}"
    assert main(["step", "lumped", "--lqr", "--t-end", "1", "--plot", str(path), "--json"]) == 0
    assert path.read_bytes().startswith(magic)


def test_step_refuses_bad_plot_paths_with_exit_2(capsys, tmp_path):
    assert main(["step", "lumped", "--lqr", "--plot", "/nonexistent/x.png"]) == 2
    assert capsys.readouterr().err.startswith("error: --plot")
    assert main(["step", "lumped", "--lqr", "--plot", str(tmp_path / "x.jpg")]) == 2
    assert "suffix" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_design_out_is_the_file_step_and_run_experiment_read(tmp_path, capsys):
    f = tmp_path / "d.json"
    assert (
        main(["design", "lumped", "--lqr", "--Q", "diag(150,1,1,3)", "--out", str(f), "--json"])
        == 0
    )
    d = json.loads(capsys.readouterr().out)
    assert json.loads(f.read_text())["K"] == d["K"]
    assert main(["step", "lumped", "--design", str(f), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["K"] == d["K"]
    run = tmp_path / "run"
    argv = ["run-experiment", "--design", str(f), "--t-end", "0.5", "--out", str(run)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "design model             lumped" in out and "gains K" in out and "theta=12.25" in out
    assert "spec (Table 5.1)" in out and "all specs" in out


def test_no_exception_hides_its_cause():
    # issue 9 item 7: translate a library error with `raise ... from exc`, never `from None`
    import ast

    hidden = []
    for path in sorted((ROOT / "src" / "flexlink").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Raise)
                and isinstance(node.cause, ast.Constant)
                and node.cause.value is None
            ):
                hidden.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not hidden, hidden
