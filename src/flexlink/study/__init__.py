"""The thesis's study end to end (``flexlink reproduce``): a self-contained HTML report,
``results.json`` and figures.

Python use::

    from flexlink.study import reproduce, StudyConfig
    study = reproduce("results", config=StudyConfig.quick_config(), force=True)

Modules: :mod:`~flexlink.study.thesis_data` (published values),
:mod:`~flexlink.study.run` (the sections, computations only),
:mod:`~flexlink.study.prose` (the report's words), :mod:`~flexlink.study.figures`
(SVG, PNG, CSV of each figure), :mod:`~flexlink.study.report` (HTML, JSON),
:mod:`~flexlink.study.output` (manifest and atomic publishing),
:mod:`~flexlink.study.two_links` (the section on the serial arm) and
:mod:`~flexlink.study.animation` (the arm drawn and animated, SMIL SVG).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

from .run import Study, StudyConfig, run_study

__all__ = ["reproduce", "findings", "StudyConfig", "Study", "run_study"]


def findings(study: Study) -> list[str]:
    """Plain-language findings about the thesis, with numbers from this run."""
    from .prose import findings as _findings

    return _findings(study.results)


def reproduce(out: str = "results", *, config: StudyConfig | None = None, force: bool = False,
              progress: Callable[[str, int, int], None] | None = None,
              png: bool = False, jobs: int = 1) -> Study:  # fmt: skip
    """Run the study and write ``out/report.html``, ``results.json``, ``figures/``
    (each figure as ``.svg`` and ``.csv``; with ``png``, also ``.png`` by matplotlib,
    which costs about 0.2 s per figure). ``jobs = 2`` runs the last sections in a
    second process meanwhile (the same files; see :func:`run_study`).

    Raises
    ------
    OutputDirError
        If ``out`` holds files this command did not write and ``force`` is false
        (checked before any work is done).
    """
    from .figures import render_png, render_svg, to_csv
    from .output import StagedOutput, check_out_dir
    from .report import render_html, results_json

    check_out_dir(out, force=force)
    t0 = time.perf_counter()
    study = run_study(config, progress=progress, jobs=jobs)
    if progress is not None:
        progress("figures and report", len(study.timings), len(study.timings) + 1)
    with StagedOutput(out, force=force) as staged:
        svgs: dict[str, str] = {}
        for spec in study.figures:
            svgs[spec.fid] = render_svg(spec)
            staged.write_text(f"figures/{spec.fid}.svg", svgs[spec.fid])
            if png:
                staged.write_bytes(f"figures/{spec.fid}.png", render_png(spec))
            staged.write_text(f"figures/{spec.fid}.csv", to_csv(spec))
        for aid, (_cap, svg) in study.animations.items():
            staged.write_text(f"figures/{aid}.svg", svg)
        staged.write_text("results.json", results_json(study.results))
        notes = findings(study)
        staged.write_text("report.html", render_html(study, svgs, notes))
        meta: dict[str, Any] = {
            "note": "run metadata (not part of results.json, which is deterministic)",
            "timings_s": {**study.timings, "total": time.perf_counter() - t0},
            "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        staged.write_text("run-meta.json", json.dumps(meta, indent=1) + "\n")
    study.timings["total"] = time.perf_counter() - t0
    return study
