"""The source locator: reading a model file, guarding the TOML parser, finding lines.

Everything here runs in time linear in the size of the text:

- :func:`read_source` reads only regular files (a named pipe, a device or a
  directory is refused without blocking), at most ``max_bytes``;
- :func:`decode` checks the bytes are UTF-8 text;
- :func:`prescan` checks key lengths, dotted-key parts and nesting depth *before*
  the text reaches :mod:`tomllib` (whose cost grows quickly with a hostile key);
- :func:`parse_toml` parses, turning TOML errors into a message with the line;
- :class:`LineIndex` finds the line of a table header, a key, an element's
  ``name = "..."`` or a bond, from indexes built in one pass over the text (no
  search per element or bond).

Examples
--------
>>> idx = LineIndex('[[elements]]\\nname = "R1"\\n[[bonds]]\\nfrom = "a"\\nto = "R1"\\n')
>>> idx.named("R1"), idx.header("bonds"), idx.bond_line("a", "R1", 1)
(2, 3, 5)
>>> prescan("a.b.c = 1\\n", "x.toml")
>>> prescan("x = " + "[" * 40 + "]" * 40, "x.toml")
Traceback (most recent call last):
...
flexlink.errors.ModelFileError: x.toml:1: arrays or inline tables nested 33 deep (limit 32)
"""

from __future__ import annotations

import os
import re
import stat
import tomllib
from bisect import bisect_left, bisect_right
from typing import Any

from ...errors import ModelFileError
from .schema import MAX_KEY_LENGTH, MAX_KEY_PARTS, MAX_NESTING

__all__ = ["LineIndex", "read_source", "decode", "prescan", "parse_toml"]


def read_source(path: str, max_bytes: int) -> bytes:
    """The bytes of the regular file ``path`` (at most ``max_bytes``), or a ModelFileError."""
    try:
        st = os.stat(path)
    except FileNotFoundError as exc:
        raise ModelFileError("no such model file", file=path) from exc
    except OSError as exc:
        raise ModelFileError(f"cannot read model file: {exc.strerror or exc}", file=path) from exc
    if stat.S_ISDIR(st.st_mode):
        raise ModelFileError("is a directory, not a model file", file=path)
    if not stat.S_ISREG(st.st_mode):
        what = "a named pipe" if stat.S_ISFIFO(st.st_mode) else "not a regular file"
        raise ModelFileError(f"{what}: a model file must be a regular file", file=path)
    if st.st_size > max_bytes:
        raise ModelFileError(f"model file larger than {max_bytes} bytes", file=path)
    try:
        # O_NONBLOCK: should the path be swapped for a pipe after the check, open and
        # read return at once instead of waiting for a writer
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise ModelFileError(f"cannot read model file: {exc.strerror or exc}", file=path) from exc
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise ModelFileError("not a regular file: a model file must be one", file=path)
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise ModelFileError(f"cannot read model file: {exc.strerror or exc}", file=path) from exc
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise ModelFileError(f"model file larger than {max_bytes} bytes", file=path)
    return data


def decode(data: bytes, source: str) -> str:
    """UTF-8 text of ``data`` (without a byte-order mark)."""
    if not data.strip():
        raise ModelFileError("empty model file", file=source)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ModelFileError(
            f"not a UTF-8 text file (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
            "is it binary?",
            file=source,
            line=line,
        ) from exc
    return text[1:] if text.startswith("\ufeff") else text


# tokens the pre-scan cares about; everything else is skipped by the regex engine
_TOKEN = re.compile(
    r'"""[\s\S]*?"""'  # multi-line basic string (escapes ignored: only counting)
    r"|'''[\s\S]*?'''"  # multi-line literal string
    r'|"(?:[^"\\\n]|\\.)*"'  # basic string
    r"|'[^'\n]*'"  # literal string
    r"|#[^\n]*"  # comment
    r"|[\[\]{}=,.\n]"
)


#: what could exceed a limit on one line: a chain of many dots with only key characters
#: between them, a long word, many openers in a row (floats and strings rarely look so)
_DOTS = re.compile(rf"(?:\.[^\s.,=\[\]{{}}#]*[ \t]*){{{MAX_KEY_PARTS - 1}}}")
_LONG = re.compile(rf"[^\s=,\[\]{{}}]{{{MAX_KEY_LENGTH},}}")
_OPEN = re.compile(r"(?:[\[{][ \t]*){8}")


def prescan(text: str, source: str) -> None:
    """Refuse over-long keys, keys of too many dotted parts and deep nesting.

    Lines that could break a limit are found with string counts and a regular
    expression per suspicious line; only then does a light tokenizer (strings,
    comments, brackets) follow whether the text is at a key (line start, table
    header, after ``{`` or ``,`` in an inline table) or in a value. Both are linear
    in the text and build nothing.
    """
    for line in text.split("\n"):
        if (
            (line.count(".") >= MAX_KEY_PARTS - 1 and _DOTS.search(line))
            or (len(line) > MAX_KEY_LENGTH and _LONG.search(line))
            or (line.count("[") + line.count("{") >= 8 and _OPEN.search(line))
        ):
            _tokenize(text, source)
            return


def _tokenize(text: str, source: str) -> None:
    stack: list[str] = []  # '[' (array) / '{' (inline table)
    line = 1
    in_key = True  # at the start of a line at depth 0
    parts = 1
    key_start = 0
    header = False
    for m in _TOKEN.finditer(text):
        tok = m.group()
        c = tok[0]
        if c == "\n":
            line += 1
            if not stack:
                in_key, parts, key_start, header = True, 1, m.end(), False
            continue
        if c == "#":
            continue
        if c in "\"'":
            line += tok.count("\n")
            continue
        if in_key:
            if c == ".":
                parts += 1
                if parts > MAX_KEY_PARTS:
                    raise ModelFileError(
                        f"a key of more than {MAX_KEY_PARTS} dotted parts", file=source, line=line
                    )
            elif c == "[" and not stack and not header:
                header = True  # a table header [a.b] or [[a.b]]
            elif c == "=" or (c == "]" and header):
                if m.start() - key_start > MAX_KEY_LENGTH:
                    raise ModelFileError(
                        f"a key longer than {MAX_KEY_LENGTH} characters", file=source, line=line
                    )
                in_key = False
            elif c == "}" and stack and stack[-1] == "{":  # empty inline table {}
                stack.pop()
                in_key = False
            continue
        if c in "[{":
            stack.append(c)
            if len(stack) > MAX_NESTING:
                raise ModelFileError(
                    f"arrays or inline tables nested {len(stack)} deep (limit {MAX_NESTING})",
                    file=source,
                    line=line,
                )
            if c == "{":
                in_key, parts, key_start = True, 1, m.end()
        elif c in "]}":
            if stack:
                stack.pop()
        elif c == "," and stack and stack[-1] == "{":
            in_key, parts, key_start = True, 1, m.end()


def _toml_error_line(msg: str, text: str) -> int | None:
    m = re.search(r"at line (\d+)", msg)
    if m:
        return int(m.group(1))
    if "end of document" in msg:
        return max(1, text.count("\n") + (0 if text.endswith("\n") else 1))
    return None


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """:func:`prescan`, then :func:`tomllib.loads`, errors with the file and line."""
    if "\x00" in text:
        raise ModelFileError(
            "binary data (NUL byte) in model file",
            file=source,
            line=text[: text.index("\x00")].count("\n") + 1,
        )
    prescan(text, source)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        raise ModelFileError(
            f"TOML syntax error: {re.sub(r' [(]at [^)]*[)]', '', msg)}",
            file=source,
            line=_toml_error_line(msg, text),
        ) from exc
    except (RecursionError, MemoryError) as exc:
        raise ModelFileError("TOML nested too deeply", file=source) from exc
    except ValueError as exc:  # an integer of more digits than Python converts
        m = re.search(r"\d{1000,}", text)
        line = text[: m.start()].count("\n") + 1 if m else None
        raise ModelFileError(
            "an integer literal too large (far beyond the range of a float)",
            file=source,
            line=line,
        ) from exc


_HEADER = re.compile(r"^[ \t]*\[\[?[ \t]*([^\]\[\n]*?)[ \t]*\]\]?", re.M)
_KEY = re.compile(
    r"""^[ \t]*["']?([A-Za-z0-9_-]+)["']?[ \t]*=|[{,][ \t]*["']?([A-Za-z0-9_-]+)["']?[ \t]*=""",
    re.M,
)
_NAME = re.compile(r"""\bname[ \t]*=[ \t]*["']([^"'\n]*)["']""")
_PAIR = re.compile(r"""["']([^"'\n]*)["'][ \t]*,[ \t]*["']([^"'\n]*)["']""")
_FROM = re.compile(r"""\bfrom[ \t]*=[ \t]*["']([^"'\n]*)["']""")
_TO = re.compile(r"""\bto[ \t]*=[ \t]*["']([^"'\n]*)["']""")


def _first_at_or_after(lines: list[int] | None, start: int) -> int | None:
    if not lines:
        return None
    i = bisect_left(lines, start)
    return lines[i] if i < len(lines) else None


class LineIndex:
    """1-based line numbers of headers, keys, names and bonds (best effort, one pass)."""

    def __init__(self, text: str):
        self.lines = text.splitlines()
        starts = [0]
        starts.extend(m.end() for m in re.finditer("\n", text))
        self._starts = starts

        def index(rx: re.Pattern[str]) -> dict[str, list[int]]:
            out: dict[str, list[int]] = {}
            for m in rx.finditer(text):
                key = next((g for g in m.groups() if g is not None), "")
                out.setdefault(key, []).append(self._line_of(m.start()))
            return out

        self.headers: dict[str, list[int]] = {}
        self.header_lines: list[int] = []
        for m in _HEADER.finditer(text):
            no = self._line_of(m.start())
            dotted = ".".join(p.strip() for p in m.group(1).split("."))
            self.headers.setdefault(dotted, []).append(no)
            self.header_lines.append(no)
        self.keys = index(_KEY)
        self.names = index(_NAME)
        self.bonds: dict[tuple[str, str], list[int]] = {}
        for m in _PAIR.finditer(text):
            self.bonds.setdefault((m.group(1), m.group(2)), []).append(self._line_of(m.start()))
        froms: dict[int, list[str]] = {}
        for m in _FROM.finditer(text):
            froms.setdefault(self._line_of(m.start()), []).append(m.group(1))
        for m in _TO.finditer(text):
            no = self._line_of(m.start())
            # from = "a" on this line or on one of the three before
            for back in range(no, max(0, no - 4), -1):
                for a in froms.get(back, ()):
                    self.bonds.setdefault((a, m.group(1)), []).append(no)
        for lines in self.bonds.values():
            lines.sort()

    def _line_of(self, offset: int) -> int:
        return bisect_right(self._starts, offset)

    def find(self, pattern: str) -> int | None:
        """The first line matching ``pattern`` (a scan: for the few top-level keys only)."""
        rx = re.compile(pattern)
        for i, ln in enumerate(self.lines):
            if rx.search(ln):
                return i + 1
        return None

    def header(self, dotted: str, start: int = 1) -> int | None:
        return _first_at_or_after(self.headers.get(dotted), start)

    def first_key(self, key: str) -> int | None:
        """The first line where ``key =`` appears."""
        lines = self.keys.get(key)
        return lines[0] if lines else None

    def named(self, name: str, start: int = 1) -> int | None:
        lines = self.names.get(name)
        found = _first_at_or_after(lines, start)
        if found is None and lines and start > 1:
            return lines[0]
        return found

    def key(self, key: str, start: int | None) -> int | None:
        """Line of ``key =`` at or after ``start``, before the next table header."""
        if start is None:
            return None
        found = _first_at_or_after(self.keys.get(key), start)
        if found is None:
            return start
        i = bisect_right(self.header_lines, start)
        if i < len(self.header_lines) and self.header_lines[i] <= found:
            return start
        return found

    def bond_line(self, a: str, b: str, start: int) -> int | None:
        found = _first_at_or_after(self.bonds.get((a, b)), max(start, 1))
        return found if found is not None else start
