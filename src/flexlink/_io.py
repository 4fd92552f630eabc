"""File and JSON helpers shared by every layer (like :mod:`flexlink.errors`, below them all).

Examples
--------
>>> import numpy as np
>>> to_jsonable({"a": np.float64(1.5), "b": float("nan"), "c": 2 - 3j, "d": np.inf})
{'a': 1.5, 'b': None, 'c': [2.0, -3.0], 'd': 'inf'}
>>> to_jsonable(1 / 3, sig=4)
0.3333
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable
from typing import Any

__all__ = ["atomic_write", "to_jsonable", "current_umask"]


def current_umask() -> int:
    """The process's umask (read without changing it for longer than one call)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def to_jsonable(obj: Any, *, sig: int | None = None) -> Any:
    """Convert numpy types, complex numbers and non-finite floats for JSON.

    NaN becomes ``None``, infinities ``"inf"``/``"-inf"``, complex numbers ``[re, im]``.
    With ``sig``, floats are rounded to that many significant digits (stable text).
    """
    import numpy as np  # here, not at the top: the CLI imports this module before numpy

    if isinstance(obj, dict):
        return {str(k): to_jsonable(v, sig=sig) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v, sig=sig) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist(), sig=sig)
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, complex | np.complexfloating):
        return [to_jsonable(float(obj.real), sig=sig), to_jsonable(float(obj.imag), sig=sig)]
    if isinstance(obj, float | np.floating):
        f = float(obj)
        if math.isnan(f):
            return None
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        if sig is not None:
            return 0.0 if f == 0.0 else float(f"{f:.{sig}g}")
        return f
    return obj


def atomic_write(
    path: str | os.PathLike, writer: Callable[[str], None], *, suffix: str = ""
) -> None:
    """Write ``path`` atomically: ``writer(tmp_path)`` in the same folder, then rename.

    A failure (or an interrupt) removes the temporary file and leaves any existing
    ``path`` as it was. The file gets the mode a plain ``open()`` would give it
    (``0o666`` less the umask), not ``mkstemp``'s private ``0o600``.
    """
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path)) or "."
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=suffix)
    os.close(fd)
    try:
        writer(tmp)
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
