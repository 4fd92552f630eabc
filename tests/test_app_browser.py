"""flexlink app in a real browser (Playwright for Python driving Debian's chromium).

Never downloads a browser: it launches /usr/bin/chromium (``make test`` installs it with
apt-get when it is missing). The page's numbers are checked against the CLI
(``flexlink.cli.main`` in-process).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil

import pytest

pytest.importorskip("fastapi")
sync_api = pytest.importorskip("playwright.sync_api")

from flexlink.app import background_server  # noqa: E402
from flexlink.cli import main  # noqa: E402

CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
DATA = os.path.join(os.path.dirname(__file__), "..", "src", "flexlink", "rig", "data")
SPEC_KEYS = [
    "settling_time", "overshoot_pct", "steady_state_error_pct", "max_deflection_deg",
    "peak_voltage",
]  # fmt: skip


def chromium_path() -> str:
    for p in ("/usr/bin/chromium", shutil.which("chromium") or ""):
        if p and os.path.exists(p):
            return p
    pytest.fail(
        "the browser tests need Debian's chromium at /usr/bin/chromium: install it with "
        "`apt-get install chromium` (`make test` does this); flexlink never downloads browsers"
    )


def cli_json(*argv: str) -> dict:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(list(argv)) == 0
    return json.loads(buf.getvalue())


@pytest.fixture(scope="module")
def page():
    exe = chromium_path()
    with background_server() as url, sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        # bypass_csp: Playwright evaluates its wait predicates as strings (the CSP is checked in
        # test_app_api.py::test_page_is_self_contained)
        ctx = browser.new_context(
            viewport={"width": 1400, "height": 1000}, accept_downloads=True, bypass_csp=True
        )
        pg = ctx.new_page()
        errors: list[str] = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        pg.goto(url + "/")
        pg.wait_for_selector("body[data-ready='1']")
        pg.wait_for_selector("[data-metric=settling_time]")
        pg.errors = errors
        yield pg
        browser.close()


def renders(pg) -> int:
    return int(pg.evaluate("document.body.dataset.renders || '0'"))


def wait_render(pg, before: int) -> None:
    pg.wait_for_function(f"(+document.body.dataset.renders || 0) > {before}", timeout=30000)
    pg.wait_for_timeout(100)  # a debounced follow-up request, if any


def set_and_wait(pg, selector: str, value: str) -> None:
    n = renders(pg)
    pg.fill(selector, value)
    wait_render(pg, n)


def metrics(pg) -> dict:
    return pg.evaluate(
        "Object.fromEntries([...document.querySelectorAll('[data-metric][data-value]')]"
        ".map(e => [e.dataset.metric, e.dataset.value]))"
    )


def test_inputs_are_named_after_the_cli_options(page):
    for name in ("model", "kind", "Q", "R", "target_deg", "t_end"):
        assert page.locator(f"[name={name}]").count() == 1, name


def test_spec_table_equals_cli_for_the_thesis_weights(page):
    page.select_option("[name=model]", "lumped")
    page.select_option("[name=kind]", "lqr")
    set_and_wait(page, "[name=Q]", "diag(150,1,1,3)")
    set_and_wait(page, "[name=R]", "1")
    set_and_wait(page, "[name=target_deg]", "80")
    ref = cli_json(
        "step", "lumped", "--lqr", "--Q", "diag(150,1,1,3)", "--R", "1", "--target-deg", "80",
        "--json",
    )  # fmt: skip
    shown = metrics(page)
    for k, v in ref.items():
        if isinstance(v, int | float) and not isinstance(v, bool):
            assert float(shown[k]) == v, k  # the page carries the API's numbers unrounded
    for k in SPEC_KEYS:
        row = ref["specs"]["table"][k]
        assert page.get_attribute(f"[data-margin={k}]", "data-value") == repr(row["margin"])
        assert page.inner_text(f"[data-passed={k}]") == ("pass" if row["passed"] else "FAIL")
    assert page.get_attribute("#spec-summary", "data-passed") == str(ref["specs"]["passed"]).lower()
    page.screenshot(path=os.environ.get("FLEXLINK_APP_SCREENSHOT", "/tmp/flexlink-app.png"))
    assert not page.errors, page.errors


def test_changing_a_weight_changes_the_curves(page):
    set_and_wait(page, "[name=Q]", "diag(150,1,1,3)")
    before = page.get_attribute("#plot-theta path[data-series=current]", "d")
    st = metrics(page)["settling_time"]
    set_and_wait(page, "[name=Q]", "diag(15,1,1,3)")
    after = page.get_attribute("#plot-theta path[data-series=current]", "d")
    assert after != before
    ref = cli_json("step", "lumped", "--lqr", "--Q", "diag(15,1,1,3)", "--R", "1", "--json")
    assert float(metrics(page)["settling_time"]) == ref["settling_time"] != float(st)
    # a slider (the Q weight of theta) also recomputes
    n = renders(page)
    page.evaluate(
        "(() => { const s = document.querySelector('[data-q=\"0\"]'); s.value = 3; "
        "s.dispatchEvent(new Event('input', {bubbles: true})); })()"
    )
    wait_render(page, n)
    assert page.input_value("[name=Q]").startswith("diag(1000,")


def test_pin_shows_both_designs(page):
    set_and_wait(page, "[name=Q]", "diag(150,1,1,3)")
    page.click("#pin")
    set_and_wait(page, "[name=Q]", "diag(30,1,1,3)")
    assert page.locator("#plot-theta path[data-series=pinned]").count() == 1
    assert page.locator("#plot-theta path[data-series=current]").count() == 1
    assert page.locator("#spec-table.has-pin").count() == 1
    page.click("#unpin")


def test_export_design_json_reads_back_in_the_cli(page, tmp_path):
    set_and_wait(page, "[name=Q]", "diag(150,1,1,3)")
    with page.expect_download() as dl:
        page.click("#export-design")
    p = tmp_path / "design.json"
    dl.value.save_as(p)
    via = cli_json("step", "lumped", "--design", str(p), "--json")
    assert via["settling_time"] == float(metrics(page)["settling_time"])
    with page.expect_download() as dl:
        page.click("#export-csv")
    csv = tmp_path / "curves.csv"
    dl.value.save_as(csv)
    assert csv.read_text().splitlines()[0].startswith("t,")
    with page.expect_download() as dl:
        page.click("#export-svg")
    svg = tmp_path / "fig.svg"
    dl.value.save_as(svg)
    assert svg.read_text().startswith("<svg") and "θ (deg)" in svg.read_text()
    with page.expect_download() as dl:
        page.click("#export-png")
    png = tmp_path / "fig.png"
    dl.value.save_as(png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_upload_a_bundled_log_and_see_the_comparison(page):
    page.select_option("[name=model]", "lumped")
    run = os.path.join(DATA, "lqr")
    page.set_input_files(
        "#log-file", [os.path.join(run, "log.parquet"), os.path.join(run, "meta.json")]
    )
    page.select_option("#replay", "log")  # closed loop through the log's own controller
    page.click("#do-compare")
    page.wait_for_selector("[data-fit=theta_nrmse_pct]", timeout=30000)
    ref = cli_json("compare", run, "lumped", "--closed-loop", "--json")
    shown = float(page.get_attribute("[data-fit=theta_nrmse_pct]", "data-value"))
    assert shown == ref["fit"]["theta_nrmse_pct"]
    assert page.locator("#plot-log-theta path").count() == 2
    assert "closed-loop" in page.inner_text("#log-title")
    page.screenshot(path="/tmp/flexlink-app-compare.png", full_page=True)
    # an open-loop log without a reference column needs the step's target
    run = os.path.join(DATA, "voltage_step")
    page.set_input_files(
        "#log-file", [os.path.join(run, "log.parquet"), os.path.join(run, "meta.json")]
    )
    page.select_option("#replay", "open")
    page.fill("#log-target", "30")
    page.click("#do-compare")
    page.wait_for_function("document.querySelector('#log-title').textContent.includes('open-loop')")
    ref = cli_json("compare", run, "lumped", "--target", "30", "--json")
    shown = float(page.get_attribute("[data-fit=alpha_nrmse_pct]", "data-value"))
    assert shown == ref["fit"]["alpha_nrmse_pct"]


def test_every_bundled_model_renders(page):
    models = cli_json("models", "--json")["models"]
    names = [m["name"] for m in models if m.get("source", "bundled") == "bundled"]
    for name in names[1:] + names[:1]:  # the page starts on the first (lumped)
        n = renders(page)
        page.select_option("[name=model]", name)
        wait_render(page, n)
        per_joint = 2 if name == "arm" else 1  # the arm: one row per joint target
        assert page.locator("[data-metric=settling_time]").count() == per_joint, name
        assert not page.is_visible("#error"), page.inner_text("#error")
    files = [m["name"] for m in models if m.get("source") == "example-file"]
    if files:  # a model file without a hub angle: a clear message, not a hang
        page.select_option("[name=model]", files[0])
        page.wait_for_selector("#error:not([hidden])")
        assert "hub_angle" in page.inner_text("#error")
        n = renders(page)
        page.select_option("[name=model]", "lumped")
        wait_render(page, n)


def test_page_stays_responsive_during_an_automatic_design(page):
    page.select_option("[name=model]", "beam")
    page.select_option("[name=kind]", "auto")
    page.wait_for_selector("#progress-box:not([hidden])", timeout=30000)
    # while the search runs, the page answers and a new choice cancels it
    assert page.evaluate("1 + 1") == 2
    n = renders(page)
    page.select_option("[name=model]", "lumped")
    page.select_option("[name=kind]", "lqr")
    set_and_wait(page, "[name=Q]", "diag(150,1,1,3)")
    assert renders(page) > n
    page.wait_for_selector("#progress-box", state="hidden")
    ref = cli_json("step", "lumped", "--lqr", "--Q", "diag(150,1,1,3)", "--R", "1", "--json")
    assert float(metrics(page)["settling_time"]) == ref["settling_time"]


def test_identify_an_uploaded_log(page):
    run = os.path.join(DATA, "free_vibration")
    page.set_input_files(
        "#log-file", [os.path.join(run, "log.parquet"), os.path.join(run, "meta.json")]
    )
    page.click("#do-identify")
    page.wait_for_selector("[data-identify=omega_n]", timeout=30000)
    ref = cli_json("identify", run, "--json")
    assert page.inner_text("#log-title").startswith("identify: log.parquet")
    shown = page.inner_text("[data-identify=omega_n]")
    assert abs(float(shown) - ref["omega_n"]) <= 5e-4 * abs(ref["omega_n"])  # 4 digits shown


def test_arm_shows_joint_targets_per_joint_specs_and_the_chain(page):
    """model = arm: one target per joint, every joint's curves and specs, two links drawn."""
    page.errors.clear()  # what earlier tests provoked on purpose
    n = renders(page)
    page.select_option("[name=model]", "arm")
    page.wait_for_function(
        f"(+document.body.dataset.renders || 0) > {n} && "
        "document.querySelector('#link').dataset.links === '2'",
        timeout=60000,
    )
    page.wait_for_timeout(200)
    assert page.input_value("[name=target_theta_1]") == "30"
    assert page.input_value("[name=target_theta_2]") == "-20"
    assert not page.is_visible("[name=target_deg]")
    assert page.locator("[name=Q]").count() == 0  # the arm's LQR takes R only
    assert page.locator("#plot-theta path[data-series]").count() >= 2
    ref = cli_json(
        "step", "arm", "--lqr", "--set", "N=2", "--set", "zeta=0.02",
        "--target", "theta_1=30deg", "--target", "theta_2=-20deg", "--json",
    )  # fmt: skip
    for joint in ("theta_1", "theta_2"):
        shown = page.get_attribute(
            f"#spec-table [data-metric=settling_time][data-joint={joint}]", "data-value"
        )
        assert float(shown) == ref["outputs"][joint]["settling_time"], joint
    assert page.get_attribute("#spec-summary", "data-passed") == str(ref["passed"]).lower()
    page.screenshot(path=os.environ.get("FLEXLINK_APP_ARM_SCREENSHOT", "/tmp/flexlink-app-arm.png"))
    assert not page.errors, page.errors
    # back to the single-link page for any later test
    n = renders(page)
    page.select_option("[name=model]", "lumped")
    wait_render(page, n)
    assert page.is_visible("[name=target_deg]")
