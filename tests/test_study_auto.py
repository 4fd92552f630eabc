"""One automatic design: the report and the tutorial use exactly what
``flexlink design lumped --auto`` does (issue 13: three different answers before).

Both paths are run up to their call of ``auto_design``, which is replaced by a recorder:
the bound arguments (defaults applied) must be the same, so both get the same K.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import flexlink.control.auto as auto_mod
from flexlink.cli import main
from flexlink.control.specs import Specs
from flexlink.models.registry import load_model
from flexlink.study.run import StudyConfig, auto_design_lumped


class _Called(Exception):
    pass


def _record(monkeypatch) -> list[dict]:
    calls: list[dict] = []
    real = auto_mod.auto_design

    def recorder(*args, **kwargs):
        bound = inspect.signature(real).bind(*args, **kwargs)
        bound.apply_defaults()
        calls.append(dict(bound.arguments))
        raise _Called

    monkeypatch.setattr(auto_mod, "auto_design", recorder)
    return calls


def test_report_auto_design_is_the_cli_one(monkeypatch):
    calls = _record(monkeypatch)
    with pytest.raises(_Called):
        main(["design", "lumped", "--auto", "--json"])
    lum = load_model("lumped").linearize().dense()
    with pytest.raises(_Called):
        auto_design_lumped(lum, StudyConfig())
    cli, study = calls
    p_cli, p_study = (c.pop("plant") for c in (cli, study))
    for M in ("A", "B", "C", "D"):
        np.testing.assert_array_equal(
            np.asarray(getattr(p_cli, M)), np.asarray(getattr(p_study, M))
        )
    assert list(p_cli.states) == list(p_study.states)
    # the CLI passes Table 5.1 explicitly, the study the default (None -> Table 5.1)
    specs_cli, specs_study = cli.pop("specs"), study.pop("specs")
    assert specs_study is None and specs_cli == Specs()
    assert cli == study  # margin, options (target, horizon), shaping, integral, seed, budget
    assert StudyConfig().auto_budget is None  # the full study takes the CLI's search
