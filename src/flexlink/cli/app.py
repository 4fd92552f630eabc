"""``flexlink app [--host 127.0.0.1] [--port 8050] [--open]``: the local web app."""

from __future__ import annotations

import argparse

from ..errors import FlexlinkError

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "app",
        help="a local web page to tune a controller and watch the link move",
        description="Serve the flexlink web app (needs the extra flexlink[app]: FastAPI, "
        "uvicorn). It binds 127.0.0.1 unless --host says otherwise (then warns: the app "
        "has no authentication). See docs/app.md for the page and its JSON API.",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8050, help="port (default 8050)")
    p.add_argument("--open", action="store_true", help="open the page in a web browser")
    p.set_defaults(func=run)


class MissingExtraError(FlexlinkError, ImportError):
    """The optional extra ``flexlink[app]`` is not installed."""


class AppOptionError(FlexlinkError, ValueError):
    """A bad ``flexlink app`` option."""


def run(args: argparse.Namespace) -> int:
    if not 0 < args.port < 65536:
        raise AppOptionError(f"--port must be in 1..65535, got {args.port}")
    try:
        import fastapi  # noqa: F401
        import uvicorn  # noqa: F401
    except ModuleNotFoundError as exc:
        raise MissingExtraError(
            f"flexlink app needs {exc.name}: pip install 'flexlink[app]'"
        ) from exc
    from ..app import serve

    serve(args.host, args.port, open_browser=args.open)
    return 0
