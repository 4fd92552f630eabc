"""The output directory of ``flexlink reproduce``: ownership manifest and atomic publishing.

Files are written into a hidden staging directory inside ``DIR`` and moved into place
only when the whole run has succeeded, ``report.html`` last but one and the manifest
last; an interrupted run removes the staging directory and leaves no half-written
report under the final name. ``DIR`` may only hold files listed in its manifest
(written by an earlier run) unless ``force`` is given.

Examples
--------
>>> import tempfile, os
>>> d = tempfile.mkdtemp()
>>> with StagedOutput(d) as out:
...     out.write_text("a.txt", "hello")
>>> sorted(os.listdir(d))
['.flexlink-manifest.json', 'a.txt']
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from typing import Any

from ..errors import OutputDirError

__all__ = ["MANIFEST", "StagedOutput", "check_out_dir", "owned_files"]

#: name of the ownership manifest inside the output directory
MANIFEST = ".flexlink-manifest.json"
_STAGING_PREFIX = ".staging-"


def owned_files(out: str) -> set[str]:
    """Relative paths the manifest of ``out`` lists (empty if there is none)."""
    path = os.path.join(out, MANIFEST)
    if not os.path.exists(path):
        return set()
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
        return {str(p) for p in data.get("files", [])}
    except (OSError, ValueError, AttributeError):
        return set()


def _all_files(out: str) -> list[str]:
    found = []
    for root, dirs, files in os.walk(out):
        dirs[:] = [d for d in dirs if not d.startswith(_STAGING_PREFIX)]
        for f in files:
            rel = os.path.relpath(os.path.join(root, f), out)
            if rel != MANIFEST:
                found.append(rel.replace(os.sep, "/"))
    return sorted(found)


def check_out_dir(out: str, *, force: bool = False) -> None:
    """Raise :class:`OutputDirError` unless ``out`` is new, empty or holds only our files."""
    if os.path.exists(out) and not os.path.isdir(out):
        raise OutputDirError(f"{out}: exists and is not a directory")
    if not os.path.isdir(out) or force:
        return
    foreign = [f for f in _all_files(out) if f not in owned_files(out)]
    if foreign:
        shown = ", ".join(foreign[:5]) + (" ..." if len(foreign) > 5 else "")
        raise OutputDirError(
            f"{out}: directory holds {len(foreign)} file(s) flexlink reproduce did not write "
            f"({shown}); choose an empty or new directory, or pass --force"
        )


class StagedOutput:
    """Collect output files in a staging directory; publish them all on success.

    Parameters
    ----------
    out : str
        Final output directory (created if missing).
    force : bool
        Allow writing into a directory that holds foreign files (they are left alone).
    last : sequence of str
        Relative paths published after all others (default ``report.html``).
    """

    def __init__(self, out: str, *, force: bool = False, last: tuple[str, ...] = ("report.html",)):
        check_out_dir(out, force=force)
        self.out = out
        self.last = tuple(last)
        self.files: list[str] = []
        self.staging: str | None = None

    def __enter__(self) -> StagedOutput:
        os.makedirs(self.out, exist_ok=True)
        self.staging = tempfile.mkdtemp(prefix=_STAGING_PREFIX, dir=self.out)
        return self

    def path(self, rel: str) -> str:
        """Staging path for relative path ``rel`` (directories created); records ``rel``."""
        if self.staging is None:
            raise OutputDirError("StagedOutput used outside its 'with' block")
        rel = rel.replace("\\", "/")
        if rel.startswith("/") or ".." in rel.split("/"):
            raise OutputDirError(f"output path {rel!r} escapes the output directory")
        full = os.path.join(self.staging, rel)
        os.makedirs(os.path.dirname(full), exist_ok=True)
        if rel not in self.files:
            self.files.append(rel)
        return full

    def write_text(self, rel: str, text: str) -> None:
        with open(self.path(rel), "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)

    def write_bytes(self, rel: str, data: bytes) -> None:
        with open(self.path(rel), "wb") as fh:
            fh.write(data)

    def _publish(self) -> None:
        if self.staging is None:
            return
        order = [f for f in self.files if f not in self.last]
        order += [f for f in self.last if f in self.files]
        for rel in order:
            dst = os.path.join(self.out, rel)
            os.makedirs(os.path.dirname(dst) or ".", exist_ok=True)
            os.replace(os.path.join(self.staging, rel), dst)
        previous = owned_files(self.out)
        files = sorted(
            set(self.files) | {p for p in previous if os.path.exists(os.path.join(self.out, p))}
        )
        manifest: dict[str, Any] = {"written_by": "flexlink reproduce", "files": files}
        tmp = os.path.join(self.staging, MANIFEST)
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(manifest, fh, indent=1)
        os.replace(tmp, os.path.join(self.out, MANIFEST))

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        try:
            if exc_type is None:
                self._publish()
        finally:
            if self.staging is not None:
                shutil.rmtree(self.staging, ignore_errors=True)
                self.staging = None
