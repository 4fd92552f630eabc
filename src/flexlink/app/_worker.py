"""A worker process for long computations of ``flexlink app`` (the automatic design).

Reads ``{"endpoint": "run"|"step"|"design", "body": {...}}`` on stdin, writes progress
lines ``{"progress": fraction}`` on stderr and one JSON answer on stdout:
``{"ok": result}`` or ``{"error": message, "status": code}``. The server kills the
process to cancel it or when it runs past the request time limit.
"""

from __future__ import annotations

import json
import sys
from typing import Any

__all__ = ["main"]


def _report_progress(expected: int) -> None:
    """Count the automatic design's candidate evaluations (a wrapper of the batch)."""
    try:
        from ..control import batch
    except ImportError:  # pragma: no cover - layout changed: no progress, still a result
        return
    orig = getattr(batch, "closed_loop_metrics", None)
    if orig is None:  # pragma: no cover
        return
    done = [0]

    def counted(plant: Any, controllers: Any, *a: Any, **k: Any) -> Any:
        out = orig(plant, controllers, *a, **k)
        done[0] += len(controllers)
        frac = min(0.99, done[0] / max(1, expected))
        sys.stderr.write(json.dumps({"progress": frac, "evaluations": done[0]}) + "\n")
        sys.stderr.flush()
        return out

    batch.closed_loop_metrics = counted


def main() -> int:
    import base64
    import pickle

    from ..errors import FlexlinkError
    from . import api

    # warm up before the job arrives (the server keeps one such worker spare)
    api._sub_parser("step")
    import flexlink.control.auto  # noqa: F401

    text = sys.stdin.read()
    if not text.strip():  # the server went away without a job
        return 0
    try:
        req = json.loads(text)
        body = req["body"]
        if req.get("model"):  # the server's derived model: not derived again here
            key, blob = req["model"]
            api.MODELS.put(
                (key[0], tuple(tuple(i) for i in key[1])), pickle.loads(base64.b64decode(blob))
            )
        shaping = bool(body.get("shaping")) if isinstance(body, dict) else False
        _report_progress((128 + 6 * 32) * (2 if shaping else 1))
        fn = {"run": api.step_run, "step": api.step_json, "design": api.design_json}[
            req["endpoint"]
        ]
        out: dict[str, Any] = {"ok": fn(body)}
    except api.RequestError as exc:
        out = {"error": str(exc), "status": exc.status}
    except FlexlinkError as exc:
        out = {"error": str(exc), "status": 422}
    sys.stdout.write(json.dumps(out, allow_nan=False))
    sys.stdout.flush()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
