"""Every code example in README.md and docs/*.md is executed, so the docs never drift.

What runs, one test per block (the test id names the file and the block's first line):

- ```` ```python ```` blocks: doctest-style when they contain ``>>>`` (output compared,
  ``ELLIPSIS`` and ``NORMALIZE_WHITESPACE`` on), otherwise executed as a script. The
  Python blocks of one file share one namespace, in order (a block may use names an
  earlier block defined), like a reader following the page.
- ```` ```sh ````, ```` ```console ````, ```` ```bash ```` and ```` ```shell ```` blocks: every
  line starting with ``flexlink`` (or ``$ flexlink``) runs in-process through
  :func:`flexlink.cli.main` and must exit 0. Continuation lines (``\\``), quoting and
  ``> FILE`` redirection work as in a shell; other commands (``make``, ``cd``) are
  not run. An expected failure is marked: in a ``console`` block the lines after the
  command are its output, and an output starting with ``error:`` means "exit 2 with
  this message"; in any shell block a trailing ``# exit N`` comment sets the expected
  status. In a ``console`` block other output is compared with what the command prints
  (JSON compared as values, ``...`` matches anything).
- Unlabelled and ``text`` blocks are synopses or sample output: not executed.
- Commands that serve until stopped (:data:`SERVING`: ``flexlink app``) are parsed by
  the real argument parser (options and values checked) but not started.

Each file's blocks run in one temporary directory per test session that links the
repository's top-level folders (``src``, ``docs``, ...) so that relative paths in the
examples resolve as they would from a checkout, while written files land in the
temporary directory.
"""

from __future__ import annotations

import contextlib
import doctest
import io
import json
import math
import os
import re
import shlex
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC_FILES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL_LANGS = {"sh", "console", "bash", "shell"}
#: sub-commands that run a server until Ctrl-C: parsed, never started
SERVING = {"app"}
PY_LANGS = {"python", "py", "pycon"}
_FENCE = re.compile(r"^(?P<indent>\s*)(?P<fence>```+|~~~+)\s*(?P<lang>[\w+-]*)")


@dataclass(frozen=True)
class Block:
    """One fenced code block of a Markdown file."""

    path: Path
    line: int  # 1-based line of the first code line
    lang: str
    text: str
    index: int  # position among the file's blocks of the same kind

    @property
    def rel(self) -> str:
        return self.path.relative_to(ROOT).as_posix()

    @property
    def id(self) -> str:
        return f"{self.rel}:{self.line}"


def extract_blocks(path: Path) -> list[Block]:
    """The fenced blocks of ``path`` with their language and first line number."""
    lines = path.read_text(encoding="utf-8").splitlines()
    blocks: list[Block] = []
    counts: dict[str, int] = {}
    i = 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, lang, indent = m.group("fence"), m.group("lang").lower(), len(m.group("indent"))
        body: list[str] = []
        j = i + 1
        while j < len(lines) and not lines[j].strip().startswith(fence):
            body.append(lines[j][indent:] if lines[j][:indent].isspace() else lines[j])
            j += 1
        kind = "python" if lang in PY_LANGS else "shell" if lang in SHELL_LANGS else "text"
        blocks.append(Block(path, i + 2, lang, "\n".join(body) + "\n", counts.get(kind, 0)))
        counts[kind] = counts.get(kind, 0) + 1
        i = j + 1
    return blocks


def _kind(b: Block) -> str:
    return "python" if b.lang in PY_LANGS else "shell" if b.lang in SHELL_LANGS else "text"


ALL_BLOCKS = [b for p in DOC_FILES for b in extract_blocks(p)]
PY_BLOCKS = [b for b in ALL_BLOCKS if _kind(b) == "python"]


# -- shell lines ------------------------------------------------------------------------------
@dataclass
class Command:
    line: int
    argv: list[str]
    stdout_file: str | None
    expect_status: int
    expect_output: list[str]


def shell_commands(b: Block) -> list[Command]:
    """The ``flexlink`` commands of a shell block (with continuations joined)."""
    out: list[Command] = []
    raw = b.text.splitlines()
    i = 0
    while i < len(raw):
        first = i
        line = raw[i]
        prompt = line.lstrip().startswith("$ ")
        text = line.lstrip()[2:] if prompt else line.strip()
        while text.endswith("\\") and i + 1 < len(raw):
            i += 1
            text = text[:-1] + " " + raw[i].strip()
        i += 1
        if b.lang == "console" and not prompt:
            continue  # output of the previous command, collected below
        status = 0
        m = re.search(r"#\s*exit\s+(\d+)\s*$", text)
        if m:
            status = int(m.group(1))
        try:
            words = shlex.split(text, comments=True)
        except ValueError as exc:
            raise AssertionError(f"{b.rel}:{b.line + first}: cannot parse {text!r}: {exc}") from exc
        if not words or words[0] != "flexlink":
            continue
        stdout_file = None
        if ">" in words:
            k = words.index(">")
            stdout_file = words[k + 1]
            words = words[:k] + words[k + 2 :]
        if "|" in words:
            raise AssertionError(f"{b.rel}:{b.line + first}: pipes are not supported in examples")
        expect: list[str] = []
        if b.lang == "console":
            while i < len(raw) and not raw[i].lstrip().startswith("$ "):
                if raw[i].strip():
                    expect.append(raw[i].rstrip())
                i += 1
            if expect and expect[0].startswith("error:") and not m:
                status = 2
        out.append(Command(b.line + first, words, stdout_file, status, expect))
    return out


SHELL_BLOCKS = [b for b in ALL_BLOCKS if _kind(b) == "shell" and shell_commands(b)]


# -- the working directory --------------------------------------------------------------------
@pytest.fixture(scope="session")
def docs_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A temporary directory that links the repository's top-level folders and files."""
    d = tmp_path_factory.mktemp("docs")
    for entry in ROOT.iterdir():
        if entry.name.startswith(".") or entry.name in {"results", "tests"}:
            continue
        (d / entry.name).symlink_to(entry)
    return d


@contextlib.contextmanager
def _cwd(path: Path):
    old = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


# -- Python blocks ----------------------------------------------------------------------------
_NAMESPACES: dict[tuple[str, int], dict] = {}


def _run_python(b: Block, globs: dict) -> None:
    if ">>>" in b.text:
        parser = doctest.DocTestParser()
        test = parser.get_doctest(b.text, globs, b.id, str(b.path), b.line - 1)
        flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
        runner = doctest.DocTestRunner(optionflags=flags)
        report = io.StringIO()
        runner.run(test, out=report.write, clear_globs=False)
        if runner.failures:
            pytest.fail(f"{b.id}: doctest failed\n{report.getvalue()}", pytrace=False)
    else:
        code = compile("\n" * (b.line - 1) + b.text, str(b.path), "exec")
        with contextlib.redirect_stdout(io.StringIO()):
            exec(code, globs)  # noqa: S102 - the docs' own examples


def _namespace_before(b: Block) -> dict:
    """The namespace after the file's earlier Python blocks (run here if not yet run)."""
    earlier = [p for p in PY_BLOCKS if p.path == b.path and p.index < b.index]
    globs: dict = {"__name__": "__docs__"}
    start = 0
    for k in range(len(earlier), 0, -1):
        if (b.rel, k - 1) in _NAMESPACES:
            globs = dict(_NAMESPACES[(b.rel, k - 1)])
            start = k
            break
    for p in earlier[start:]:
        try:
            _run_python(p, globs)
        except BaseException as exc:  # an earlier block's failure is its own test's
            pytest.fail(f"{b.id} needs {p.id}, which fails: {type(exc).__name__}: {exc}")
        _NAMESPACES[(b.rel, p.index)] = dict(globs)
    return globs


@pytest.mark.parametrize("block", PY_BLOCKS, ids=[b.id for b in PY_BLOCKS])
def test_python_block(block: Block, docs_dir: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    with _cwd(docs_dir):
        globs = _namespace_before(block)
        _run_python(block, globs)
    _NAMESPACES[(block.rel, block.index)] = dict(globs)


# -- shell blocks -----------------------------------------------------------------------------
def _matches(expected: list[str], got: str) -> bool:
    want = "\n".join(expected).strip()
    got = got.strip()
    try:
        return _json_close(json.loads(want), json.loads(got))
    except ValueError:
        pass
    pattern = ".*".join(re.escape(" ".join(part.split())) for part in want.split("..."))
    return re.fullmatch(pattern, " ".join(got.split()), flags=re.DOTALL) is not None


def _json_close(a, b) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_json_close(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_json_close(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, int | float) and isinstance(b, int | float):
        return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-12)
    return a == b


@pytest.mark.parametrize("block", SHELL_BLOCKS, ids=[b.id for b in SHELL_BLOCKS])
def test_shell_block(block: Block, docs_dir: Path) -> None:
    from flexlink.cli import main

    for cmd in shell_commands(block):
        if len(cmd.argv) > 1 and cmd.argv[1] in SERVING and "--help" not in cmd.argv:
            from flexlink.cli import build_parser

            build_parser().parse_args(cmd.argv[1:])  # exits 2 on a bad option
            continue
        out, err = io.StringIO(), io.StringIO()
        with _cwd(docs_dir), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main(cmd.argv[1:])
            except SystemExit as exc:  # argparse errors and --help
                rc = exc.code if isinstance(exc.code, int) else 1
        where = f"{block.rel}:{cmd.line}: {shlex.join(cmd.argv)}"
        assert rc == cmd.expect_status, (
            f"{where}\nexit status {rc}, expected {cmd.expect_status}\nstderr: {err.getvalue()}"
        )
        if cmd.stdout_file:
            (docs_dir / cmd.stdout_file).write_text(out.getvalue(), encoding="utf-8")
        if cmd.expect_output:
            got = err.getvalue() if cmd.expect_status else out.getvalue()
            assert _matches(cmd.expect_output, got), (
                f"{where}\nprinted:\n{got}\nthe docs show:\n" + "\n".join(cmd.expect_output)
            )


def test_blocks_are_found() -> None:
    # the extractor itself: README.md has Python and shell examples, every id is unique
    assert any(b.rel == "README.md" for b in PY_BLOCKS)
    ids = [b.id for b in ALL_BLOCKS]
    assert len(ids) == len(set(ids))
    b = Block(ROOT / "README.md", 1, "console", "$ flexlink models\nx\n$ flexlink a \\\n  b\n", 0)
    cmds = shell_commands(b)
    assert [c.argv for c in cmds] == [["flexlink", "models"], ["flexlink", "a", "b"]]
    assert cmds[0].expect_output == ["x"]


def test_public_api_is_curated_and_lazy() -> None:
    import subprocess
    import sys

    import flexlink
    from flexlink import errors

    lazy = set(flexlink._LAZY)
    assert set(flexlink.__all__) == {"__version__"} | lazy | (
        set(errors.__all__) - {"ConnectionError_", "OutputDirError", "UsageError"}
    )
    for name in flexlink.__all__:
        assert getattr(flexlink, name) is not None, name
    assert (ROOT / "src" / "flexlink" / "py.typed").exists()
    # importing the package loads none of the heavy libraries
    code = (
        "import sys, flexlink; "
        "print(sorted(m for m in ('numpy', 'scipy', 'sympy', 'control', 'matplotlib') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
