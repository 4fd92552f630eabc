"""Small helpers of the rig layer: atomic file writes and JSON conversion.

(Thin re-exports of :mod:`flexlink._io`, which every layer may use.)
"""

from __future__ import annotations

import json
from typing import Any

from .._io import atomic_write, to_jsonable

__all__ = ["atomic_write", "jsonable", "write_json"]


jsonable = to_jsonable


def write_json(path: str, obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically."""

    def w(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(jsonable(obj), f, indent=2, allow_nan=False)
            f.write("\n")

    atomic_write(path, w, suffix=".json")
