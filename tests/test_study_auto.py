"""One automatic design: the report and the tutorial use exactly what
``flexlink design lumped --auto`` does (issue 13: three different answers before)."""

from __future__ import annotations

import json

import numpy as np

from flexlink.cli import main
from flexlink.models.registry import load_model
from flexlink.study.run import StudyConfig, auto_design_lumped


def test_report_auto_design_is_the_cli_one(capsys):
    assert main(["design", "lumped", "--auto", "--json"]) == 0
    cli = json.loads(capsys.readouterr().out)
    lum = load_model("lumped").linearize().dense()
    ours = auto_design_lumped(lum, StudyConfig())
    np.testing.assert_allclose(np.asarray(ours.controller.K), np.asarray(cli["K"]), rtol=1e-12)
    assert ours.metrics["settling_time"] == cli["metrics"]["settling_time"]
    assert StudyConfig().auto_budget is None  # the full study takes the CLI's search
