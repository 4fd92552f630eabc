"""``flexlink app``: a local web page to tune a controller and watch the link move.

The page (``static/``: HTML, CSS and JavaScript shipped with the package, no remote
resources) talks to a JSON API (:mod:`flexlink.app.server`) whose computations are the
CLI's own (:mod:`flexlink.app.api`). Needs the optional extra ``flexlink[app]``
(FastAPI and uvicorn).
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator

__all__ = ["serve", "is_loopback", "background_server"]


def is_loopback(host: str) -> bool:
    """Whether ``host`` only accepts connections from this machine.

    Examples
    --------
    >>> is_loopback("127.0.0.1"), is_loopback("localhost"), is_loopback("0.0.0.0")
    (True, True, False)
    """
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def serve(host: str = "127.0.0.1", port: int = 8050, *, open_browser: bool = False) -> None:
    """Run the app's server until interrupted (warns on stderr off the loopback)."""
    import uvicorn

    from .server import create_app

    if not is_loopback(host):
        print(
            f"warning: flexlink app listens on {host}: anyone who can reach this machine "
            "can use it (no authentication); the default is 127.0.0.1",
            file=sys.stderr,
        )
    url = f"http://{'127.0.0.1' if host in ('0.0.0.0', '::') else host}:{port}/"
    print(f"flexlink app on {url} (Ctrl-C stops it)", file=sys.stderr)
    if open_browser:
        import threading
        import webbrowser

        threading.Timer(1.0, lambda: webbrowser.open(url)).start()
    uvicorn.run(create_app(), host=host, port=port, log_level="warning")


@contextlib.contextmanager
def background_server(host: str = "127.0.0.1", port: int = 0) -> Iterator[str]:
    """Run the app's server in a thread (for tests and benchmarks); yield its base URL.

    ``port=0`` picks a free port. The server stops when the block ends.
    """
    import socket
    import threading
    import time

    import uvicorn

    from .server import create_app

    if port == 0:
        with socket.socket() as s:
            s.bind((host, 0))
            port = s.getsockname()[1]
    config = uvicorn.Config(create_app(), host=host, port=port, log_level="warning")
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError(f"flexlink app did not start on {host}:{port}")
        time.sleep(0.02)
    try:
        yield f"http://{host}:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=10)
