"""Small helpers of the rig layer: atomic file writes and JSON conversion.

(The CLI has its own copies; the rig layer sits below the CLI and must not import it.)
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["atomic_write", "jsonable", "write_json"]


def jsonable(obj: Any) -> Any:
    """Convert numpy types and non-finite floats (NaN -> None, inf -> "inf") for JSON."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, complex | np.complexfloating):
        return [jsonable(float(obj.real)), jsonable(float(obj.imag))]
    if isinstance(obj, float | np.floating):
        f = float(obj)
        if math.isnan(f):
            return None
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return f
    return obj


def atomic_write(path: str, writer: Callable[[str], None], *, suffix: str = "") -> None:
    """Write ``path`` atomically: ``writer(tmp_path)`` then rename over ``path``."""
    directory = os.path.dirname(os.path.abspath(path)) or "."
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=suffix)
    os.close(fd)
    try:
        writer(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def write_json(path: str, obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically."""

    def w(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(jsonable(obj), f, indent=2, allow_nan=False)
            f.write("\n")

    atomic_write(path, w, suffix=".json")
