"""``flexlink reproduce``: the thesis's study end to end (report, results.json, figures)."""

from __future__ import annotations

import argparse
import sys

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "reproduce",
        help="run the thesis's whole study and write an HTML report",
        description="Re-create the thesis's figures and tables (Chapters 3-5) and the "
        "studies beyond it; write DIR/report.html (self-contained), DIR/results.json and "
        "DIR/figures/*.svg|csv (and *.png with --png).",
    )
    p.add_argument("--out", default="results", metavar="DIR",
                   help="output directory (default: results/)")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--force", action="store_true",
                   help="write even if DIR holds files this command did not write")  # fmt: skip
    p.add_argument("--png", action="store_true",
                   help="also write figures/*.png (matplotlib; about 0.2 s per figure)")  # fmt: skip
    p.add_argument("--quick", action="store_true",
                   help="reduced configuration (fewer elements and evaluations; for tests)")  # fmt: skip
    p.add_argument("--jobs", type=_jobs, default=None, metavar="N",
                   help="processes: 2 runs the last three sections (convergence, the "
                        "controller bench, the two-link arm) in a second process meanwhile; "
                        "the same files as 1 (default: 2 with two or more CPUs, else 1)")  # fmt: skip
    p.set_defaults(func=run)


def _jobs(text: str) -> int:
    try:
        n = int(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from exc
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {n}")
    return min(n, 2)


#: BLAS thread counts used by ``reproduce`` unless the environment sets them: the study's
#: matrices are small (at most 42 states), and threaded BLAS spends more CPU handing
#: work between threads than it saves (measured: 12.1-13.1 s of CPU for the whole study
#: with the default threads, 6.6-6.8 s with one; results.json identical)
BLAS_THREADS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def run(args: argparse.Namespace) -> int:
    import os

    if "numpy" not in sys.modules:  # only effective before numpy loads its BLAS
        for k, v in BLAS_THREADS.items():
            os.environ.setdefault(k, v)
    from ..study import StudyConfig, reproduce
    from ..study.output import check_out_dir

    check_out_dir(args.out, force=args.force)  # refuse before any work
    config = StudyConfig.quick_config() if args.quick else StudyConfig()
    jobs = args.jobs if args.jobs is not None else (2 if (os.cpu_count() or 1) >= 2 else 1)
    if args.quiet:
        study = reproduce(args.out, config=config, force=args.force, png=args.png, jobs=jobs)
        return 0
    from rich import box
    from rich.console import Console
    from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
    from rich.table import Table

    console = Console(stderr=False)
    if not console.is_terminal:  # logs and CI: a readable width instead of rich's 80
        console = Console(stderr=False, width=120)
    with Progress(SpinnerColumn(), TextColumn("[bold]{task.description}"), BarColumn(),
                  TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                  console=console, transient=False) as prog:  # fmt: skip
        task = prog.add_task("starting", total=7)

        def progress(name: str, i: int, n: int) -> None:
            prog.update(task, description=name, completed=i, total=n + 1)

        study = reproduce(
            args.out, config=config, force=args.force, progress=progress, png=args.png, jobs=jobs
        )
        prog.update(task, description="done", completed=prog.tasks[0].total)
    from ..study.report import SUMMARY_HEADER, summary_rows

    tab = Table(
        title="Thesis vs ours (thesis / ours): steady-state error, max deflection, settling",
        show_lines=False,
        box=box.SIMPLE_HEAD,
    )
    short = ("Tables", "Row", "Ours from", "SSE %", "max α °", "t_s s")
    for col, _long in zip(short, SUMMARY_HEADER, strict=True):
        tab.add_column(col, justify="left", overflow="fold", no_wrap=col != "Row")
    for row in summary_rows(study.results):
        tab.add_row(*row, style="yellow" if row[2] == "emulated rig" else None)
    console.print(tab)
    console.print(f"wrote {args.out}/report.html, results.json, figures/ "
                  f"in {study.timings['total']:.1f} s")  # fmt: skip
    sys.stdout.flush()
    return 0
