"""The ``flexlink`` command line.

Each sub-command lives in its own module ``flexlink.cli.<name>`` exposing
``register(subparsers)``; heavy libraries are imported inside the command's
``run`` function so that ``flexlink --help`` answers fast.
Errors from flexlink are printed as ``error: ...`` on stderr (no traceback) and
the exit status is 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from .. import __version__
from ..errors import FlexlinkError

__all__ = ["main", "COMMANDS"]

#: sub-command modules, in the order ``--help`` lists them
COMMANDS: tuple[str, ...] = (
    "models",
    "check",
    "linearize",
    "modes",
    "simulate",
    "design",
    "step",
    "montecarlo",
    "run_experiment",
    "compare",
    "identify",
    "fit",
    "calibrate",
    "reproduce",
    "import_",
    "data",
    "bench_controllers",
    "app",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # exit 2 with a one-line message
        self.print_usage(sys.stderr)
        self.exit(2, f"error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="flexlink",
        description="Model, simulate and control flexible-link manipulators: single links and multi-link arms.",
    )
    parser.add_argument("--version", action="version", version=f"flexlink {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"flexlink.cli.{name}")
        except ModuleNotFoundError as exc:  # a command whose module is not installed
            if exc.name == f"flexlink.cli.{name}":
                continue
            raise
        mod.register(sub)
    for sp in sub.choices.values():
        sp.description = _plain(sp.description)
    return parser


def _plain(text: str | None) -> str | None:
    """A description for ``--help``: no reST markup, no leading "``flexlink x``:"."""
    if not text:
        return text
    import re

    text = re.sub(r"^\s*``flexlink [\w-]+[^`]*``\s*:?\s*", "", text)
    text = text.replace("``", "")
    return text[:1].upper() + text[1:]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; return the exit status."""
    parser = build_parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        rc = args.func(args)
    except FlexlinkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a numerical failure deep in numpy/scipy: named, exit 3
        import numpy as np

        if not isinstance(exc, np.linalg.LinAlgError):
            raise
        print(f"error: numerical failure ({type(exc).__name__}: {exc})", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`: stop quietly
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
