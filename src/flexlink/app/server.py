"""The FastAPI application of ``flexlink app``: the page, its static files and the JSON API.

Routes (documented in docs/app.md)::

    GET  /                  the page          GET  /api/models    models --json
    GET  /api/kinds         design kinds and controller options (from the step parser)
    GET  /api/limits        the per-request limits
    POST /api/step          step --json       POST /api/design    design --json
    POST /api/modes         modes --json      POST /api/run       step + curves + design
    POST /api/step.csv      step --csv text   POST /api/compare   compare --json (+ traces)
    POST /api/identify      identify --json   GET  /api/progress/{job}, POST /api/cancel/{job}

Cancellation: a request may carry ``X-Flexlink-Client`` (an id per page) and
``X-Flexlink-Seq`` (increasing); a newer request on the same route supersedes an older
one, which is answered ``409`` without computing (or, for a worker, killed). Automatic
designs (``kind: "auto"``) run in a worker process (``python -m flexlink.app._worker``)
with a time limit, progress under ``X-Flexlink-Job`` and cancellation by
``POST /api/cancel/{job}``, by a newer request or by the client going away.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import os
import pickle
import sys
import time
from collections.abc import Callable
from importlib import resources
from typing import Any

import anyio
from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse, JSONResponse, PlainTextResponse, Response
from fastapi.staticfiles import StaticFiles

from ..errors import FlexlinkError
from . import api

__all__ = ["create_app"]

_CSP = (
    "default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; script-src 'self'; "
    "connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'none'"
)


class _State:
    def __init__(self) -> None:
        self.latest: dict[tuple[str, str], int] = {}
        self.jobs: dict[str, dict[str, Any]] = {}
        self.workers = asyncio.Semaphore(2)
        self.limiter = anyio.CapacityLimiter(8)
        self.spare: asyncio.subprocess.Process | None = None


def _error(status: int, message: str) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


def _static_dir() -> str:
    return str(resources.files("flexlink.app") / "static")


def create_app() -> FastAPI:
    """Build the application (one per server; state is per application)."""
    state = _State()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):  # noqa: ANN202
        yield
        if state.spare is not None and state.spare.returncode is None:
            state.spare.kill()
            await state.spare.wait()

    app = FastAPI(
        title="flexlink app", docs_url=None, redoc_url=None, openapi_url=None, lifespan=lifespan
    )
    static = _static_dir()

    @app.middleware("http")
    async def headers(request: Request, call_next: Callable) -> Response:
        resp = await call_next(request)
        resp.headers["Content-Security-Policy"] = _CSP
        resp.headers["X-Content-Type-Options"] = "nosniff"
        resp.headers["Cache-Control"] = "no-store"
        return resp

    app.mount("/static", StaticFiles(directory=static), name="static")

    @app.get("/", response_class=HTMLResponse)
    async def index() -> HTMLResponse:
        with open(os.path.join(static, "index.html"), encoding="utf-8") as fh:
            return HTMLResponse(fh.read())

    @app.get("/favicon.ico")
    async def favicon() -> Response:
        return Response(status_code=204)

    @app.get("/api/models")
    async def models() -> JSONResponse:
        return JSONResponse(await anyio.to_thread.run_sync(api.models_json))

    @app.get("/api/kinds")
    async def kinds() -> JSONResponse:
        # a page is loading: have a warm worker ready for an automatic design
        if state.spare is None:
            state.spare = await spawn()
        return JSONResponse(await anyio.to_thread.run_sync(api.design_kinds))

    @app.get("/api/limits")
    async def limits() -> JSONResponse:
        return JSONResponse({**api.LIMITS, "cache": api.cache_info()})

    async def read_json(request: Request, limit: float) -> Any:
        n = request.headers.get("content-length")
        if n is not None and n.isdigit() and int(n) > limit:
            raise api.LimitError(f"request body of {n} bytes; the limit is {int(limit)}")
        chunks, size = [], 0
        async for chunk in request.stream():
            size += len(chunk)
            if size > limit:
                raise api.LimitError(f"request body over the limit of {int(limit)} bytes")
            chunks.append(chunk)
        try:
            return json.loads(b"".join(chunks) or b"{}")
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise api.RequestError(f"the request body is not JSON: {exc}") from exc

    def channel(request: Request) -> tuple[tuple[str, str], int] | None:
        client, seq = (
            request.headers.get("x-flexlink-client"),
            request.headers.get("x-flexlink-seq"),
        )
        if not client or not seq or not seq.isdigit():
            return None
        key = (client[:64], request.url.path)
        s = int(seq)
        if s > state.latest.get(key, -1):
            state.latest[key] = s
        return key, s

    def superseded(ch: tuple[tuple[str, str], int] | None) -> bool:
        return ch is not None and state.latest.get(ch[0], -1) > ch[1]

    async def handle(
        request: Request, fn: Callable[[Any], Any], *, limit: float, worker: str | None = None
    ) -> Response:
        t0 = time.perf_counter()
        try:
            body = await read_json(request, limit)
            ch = channel(request)
            if superseded(ch):
                return _error(409, "superseded by a newer request")
            if worker and isinstance(body, dict) and body.get("kind") == "auto":
                result = await run_worker(request, worker, body, ch)
                if isinstance(result, Response):
                    return result
            else:
                async with state.limiter:
                    if superseded(ch):
                        return _error(409, "superseded by a newer request")
                    with anyio.fail_after(api.LIMITS["request_seconds"]):
                        result = await anyio.to_thread.run_sync(fn, body, abandon_on_cancel=True)
        except api.RequestError as exc:
            return _error(exc.status, str(exc))
        except FlexlinkError as exc:
            return _error(422, str(exc))
        except TimeoutError:
            return _error(504, f"over the time limit of {api.LIMITS['request_seconds']:g} s")
        except Exception as exc:  # noqa: BLE001 - the server answers, and keeps serving
            return _error(500, f"internal error ({type(exc).__name__}: {exc})")
        if isinstance(result, str):
            return PlainTextResponse(result, media_type="text/csv")
        resp = JSONResponse(result)
        resp.headers["X-Flexlink-Compute-Ms"] = f"{1e3 * (time.perf_counter() - t0):.2f}"
        return resp

    def endpoint_command(endpoint: str) -> str:
        return "design" if endpoint == "design" else "step"

    async def spawn() -> asyncio.subprocess.Process:
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
        return await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "flexlink.app._worker",
            stdin=asyncio.subprocess.PIPE,
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE,
            env=env,
        )

    async def take_worker() -> asyncio.subprocess.Process:
        """A warm worker (imports done) if one is spare; start the next spare."""
        proc = state.spare
        state.spare = None
        if proc is None or proc.returncode is not None:
            proc = await spawn()
        state.spare = await spawn()
        return proc

    async def run_worker(
        request: Request, endpoint: str, body: Any, ch: tuple[tuple[str, str], int] | None
    ) -> Any:
        job_id = (request.headers.get("x-flexlink-job") or "")[:64] or f"job{id(body)}"
        job = {"progress": 0.0, "state": "queued", "started": time.time(), "cancel": False}
        state.jobs[job_id] = job
        if len(state.jobs) > 100:  # forget the oldest
            for k in list(state.jobs)[:-100]:
                state.jobs.pop(k, None)
        async with state.workers:
            if superseded(ch) or job["cancel"]:
                job["state"] = "cancelled"
                return _error(409, "superseded by a newer request")
            key = await anyio.to_thread.run_sync(api.model_key, body, endpoint_command(endpoint))
            lin = await anyio.to_thread.run_sync(api.MODELS.get, key)
            blob = base64.b64encode(pickle.dumps(lin)).decode()
            proc = await take_worker()
            job["state"] = "running"
            req = {"endpoint": endpoint, "body": body, "model": [key, blob]}
            proc.stdin.write(json.dumps(req).encode())
            await proc.stdin.drain()
            proc.stdin.close()

            async def pump() -> None:
                async for line in proc.stderr:
                    try:
                        job["progress"] = float(json.loads(line)["progress"])
                    except (ValueError, KeyError, TypeError):
                        pass

            pumper = asyncio.create_task(pump())
            out_task = asyncio.create_task(proc.stdout.read())
            deadline = time.monotonic() + api.LIMITS["request_seconds"]
            reason = None
            while not out_task.done():
                await asyncio.wait({out_task}, timeout=0.1)
                if out_task.done():
                    break
                if job["cancel"]:
                    reason = (409, "cancelled")
                elif superseded(ch):
                    reason = (409, "superseded by a newer request")
                elif time.monotonic() > deadline:
                    reason = (504, f"over the time limit of {api.LIMITS['request_seconds']:g} s")
                elif await request.is_disconnected():
                    reason = (499, "client went away")
                if reason:
                    proc.kill()
                    break
            await proc.wait()
            pumper.cancel()
            if reason:
                out_task.cancel()
                job["state"] = "cancelled"
                return _error(*reason)
            raw = out_task.result()
        job["state"], job["progress"] = "done", 1.0
        try:
            ans = json.loads(raw)
        except json.JSONDecodeError:
            return _error(500, "the worker process failed")
        if "error" in ans:
            return _error(int(ans.get("status", 422)), ans["error"])
        return ans["ok"]

    small = api.LIMITS["body_bytes"]
    upload = api.LIMITS["upload_bytes"] * 4 / 3 + small

    @app.post("/api/step")
    async def step(request: Request) -> Response:
        return await handle(request, api.step_json, limit=small, worker="step")

    @app.post("/api/run")
    async def run(request: Request) -> Response:
        return await handle(request, api.step_run, limit=small, worker="run")

    @app.post("/api/step.csv")
    async def step_csv(request: Request) -> Response:
        return await handle(request, api.curves_csv, limit=small)

    @app.post("/api/design")
    async def design(request: Request) -> Response:
        return await handle(request, api.design_json, limit=small, worker="design")

    @app.post("/api/modes")
    async def modes(request: Request) -> Response:
        return await handle(request, api.modes_json, limit=small)

    @app.post("/api/compare")
    async def compare(request: Request) -> Response:
        return await handle(request, api.compare_json, limit=upload)

    @app.post("/api/identify")
    async def identify(request: Request) -> Response:
        return await handle(request, api.identify_json, limit=upload)

    @app.get("/api/progress/{job_id}")
    async def progress(job_id: str) -> JSONResponse:
        job = state.jobs.get(job_id)
        if job is None:
            return _error(404, f"no job {job_id!r}")
        return JSONResponse(
            {
                "state": job["state"],
                "progress": job["progress"],
                "elapsed": time.time() - job["started"],
            }
        )

    @app.post("/api/cancel/{job_id}")
    async def cancel(job_id: str) -> JSONResponse:
        job = state.jobs.get(job_id)
        if job is None:
            return _error(404, f"no job {job_id!r}")
        job["cancel"] = True
        return JSONResponse({"state": "cancelling"})

    return app
