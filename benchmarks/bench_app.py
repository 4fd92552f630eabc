"""Speed of ``flexlink app``: the API's computation and the page's slider-to-curve latency.

Run: ``.venv/bin/python benchmarks/bench_app.py`` (``--api-only`` skips the browser).

1. API: ``POST /api/run`` (what the page asks on every input change) on a running
   server, for ``lumped`` and ``beam`` N = 10, each request a new Q weight (the model is
   cached, the design and simulation are not). ``server`` is the handler's own time
   (``X-Flexlink-Compute-Ms``), ``round trip`` the client's (httpx, localhost).
2. Page: Playwright drives Debian's chromium; a Q-weight slider is moved (an ``input``
   event) and the time until the new curves are drawn is read in the page
   (``performance.now()`` from the event to the end of rendering; it includes the 30 ms
   debounce).

Issue target: new curves within 150 ms of a slider move, server computation within 50 ms.
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time

import httpx

from flexlink.app import background_server

CASES = [
    ("lumped", {"model": "lumped", "kind": "lqr", "R": "1"}, 4),
    ("beam N=10", {"model": "beam", "set": {"N": 10}, "kind": "lqr", "R": "1"}, 42),
]
ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip


def q_text(n: int, q0: float) -> str:
    return "diag(" + ",".join([f"{q0:g}"] + ["1"] * (n - 1)) + ")"


def pct(xs: list[float], p: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(p / 100 * (len(xs) - 1))))]


def bench_api(url: str, reps: int = 30) -> None:
    print(f"API: POST /api/run, {reps} requests per model, each with a new Q")
    print(f"{'model':<12} {'server median':>14} {'p90':>8} {'round trip median':>18} {'p90':>8}")
    with httpx.Client(base_url=url, timeout=60) as c:
        for name, body, n in CASES:
            c.post("/api/run", json={**body, "Q": q_text(n, 1.0)})  # warm: derive the model
            srv, rt = [], []
            for i in range(reps):
                t0 = time.perf_counter()
                r = c.post("/api/run", json={**body, "Q": q_text(n, 10 + 7 * i)})
                rt.append(1e3 * (time.perf_counter() - t0))
                r.raise_for_status()
                srv.append(float(r.headers["x-flexlink-compute-ms"]))
            print(
                f"{name:<12} {statistics.median(srv):>11.1f} ms {pct(srv, 90):>5.1f} ms "
                f"{statistics.median(rt):>15.1f} ms {pct(rt, 90):>5.1f} ms"
            )


def bench_page(url: str, reps: int = 15) -> None:
    from playwright.sync_api import sync_playwright

    print(f"\npage: Q slider moved {reps} times per model (chromium, Playwright)")
    print(f"{'model':<12} {'slider -> curves median':>24} {'p90':>8} {'max':>8}")
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
        pg = b.new_context(viewport={"width": 1400, "height": 1000}, bypass_csp=True).new_page()
        pg.goto(url + "/")
        pg.wait_for_selector("[data-metric=settling_time]")
        for name, body, n in CASES:
            pg.select_option("[name=model]", body["model"])
            if "set" in body:
                pg.fill("[name='set:N']", str(body["set"]["N"]))
            pg.fill("[name=Q]", q_text(n, 1.0))
            pg.wait_for_function(f"document.querySelectorAll('[data-q]').length === {n}")
            pg.wait_for_timeout(500)
            lat = []
            for i in range(reps):
                ms = pg.evaluate(
                    """(v) => new Promise((resolve) => {
                        const st = window.flexlinkState.stats, n0 = st.renders;
                        const s = document.querySelector('[data-q="0"]');
                        const t0 = performance.now();
                        s.value = v; s.dispatchEvent(new Event('input', {bubbles: true}));
                        const poll = () => st.renders > n0 ? resolve(st.lastRenderAt - t0)
                                                            : setTimeout(poll, 1);
                        poll();
                    })""",
                    0.5 + 0.2 * i,
                )
                lat.append(ms)
                pg.wait_for_timeout(200)
            print(
                f"{name:<12} {statistics.median(lat):>21.1f} ms {pct(lat, 90):>5.1f} ms "
                f"{max(lat):>5.1f} ms"
            )
        b.close()


def main() -> int:
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.1f}, Python {platform.python_version()}"
    )
    with background_server() as url:
        bench_api(url)
        if "--api-only" not in sys.argv:
            bench_page(url)
    return 0


if __name__ == "__main__":
    sys.exit(main())
