"""The report as a reader sees it: tables, figures, data files, and a real browser.

Reference values come from the thesis's printed tables (typed in here from the thesis
text, not from flexlink.study.thesis_data) and from the definitions the report states.
The browser test drives Debian's chromium through Playwright and installs nothing.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import shutil
from html.parser import HTMLParser

import numpy as np
import pytest

from flexlink.study import StudyConfig, reproduce
from flexlink.study.figures import MODEL_COLORS
from flexlink.study.prose import DIFF_DEFINITION

CHROMIUM = "/usr/bin/chromium"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("report") / "out")
    study = reproduce(out, config=StudyConfig.quick_config())
    with open(os.path.join(out, "report.html"), encoding="utf-8") as fh:
        page = fh.read()
    with open(os.path.join(out, "results.json"), encoding="utf-8") as fh:
        R = json.load(fh)
    return out, study, page, R


class _Tables(HTMLParser):
    """Every <table>: its caption and rows of cell texts (th and td)."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[dict] = []
        self._stack: list[dict] = []
        self._cell: list[str] | None = None
        self._in_caption = False

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self._stack.append({"caption": "", "rows": [], "attrs": dict(attrs)})
        elif tag == "tr" and self._stack:
            self._stack[-1]["rows"].append([])
        elif tag in ("td", "th") and self._stack:
            self._cell = []
        elif tag == "caption":
            self._in_caption = True

    def handle_endtag(self, tag):
        if tag == "table" and self._stack:
            self.tables.append(self._stack.pop())
        elif tag in ("td", "th") and self._cell is not None and self._stack:
            self._stack[-1]["rows"][-1].append(("".join(self._cell)).strip())
            self._cell = None
        elif tag == "caption":
            self._in_caption = False

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        elif self._in_caption and self._stack:
            self._stack[-1]["caption"] += data


def _tables(page: str) -> list[dict]:
    p = _Tables()
    p.feed(page)
    return p.tables


def test_no_table_is_empty(run):
    _, _, page, _ = run
    tables = _tables(page)
    assert len(tables) > 20
    for tb in tables:
        body = [r for r in tb["rows"][1:] if any(c for c in r)]
        assert body, f"empty table: header {tb['rows'][:1]}"


def test_spec_tables_show_every_table_5_1_spec(run):
    _, _, page, _ = run
    specs = [tb for tb in _tables(page) if tb["rows"] and tb["rows"][0][0] == "Spec (Table 5.1)"]
    assert len(specs) == 2  # the thesis's lumped LQR and the automatic design
    for tb in specs:
        names = [r[0] for r in tb["rows"][1:]]
        assert names == ["Settling time", "Overshoot", "Steady-state error",
                         "Max. deflection |α|", "Peak |V|"]  # fmt: skip
        limits = [float(r[2]) for r in tb["rows"][1:]]
        assert limits == [1.0, 3.0, 3.0, 10.0, 10.0]  # Table 5.1 as printed
        assert {r[-1] for r in tb["rows"][1:]} <= {"pass", "FAIL"}
    # Appendix VI's LQR violates |α| and |V| (12.6° and 17.1 V, see test_control_design)
    first = {r[0]: r[-1] for r in specs[0]["rows"][1:]}
    assert first["Max. deflection |α|"] == "FAIL" and first["Peak |V|"] == "FAIL"


# the thesis's printed values (Tables 3.2-5.6), typed from the thesis text
_PRINTED = {
    "Lumped parameter model": {"rise_time": 0.76, "settling_time": 2.73,
                               "max_deflection_deg": 6.10},
    "Rayleigh beam model using bond graph": {"rise_time": 0.77, "settling_time": 0.77,
                                             "max_deflection_deg": 8.83},
    "Flexible manipulator": {"rise_time": 0.81, "settling_time": 2.40,
                             "max_deflection_deg": -8.58},
    "Rayleigh beam model (LQR)": {"rise_time": 0.77, "settling_time": 0.77,
                                  "max_deflection_deg": 0.065},
    "Lumped parameter model (LQR)": {"rise_time": 0.60, "settling_time": 1.64,
                                     "max_deflection_deg": -9.99},
    "Single link flexible manipulator (LQR)": {"rise_time": 0.62, "settling_time": 1.24,
                                               "max_deflection_deg": -8.54},
}  # fmt: skip


def test_difference_has_one_signed_definition(run):
    """ours − thesis everywhere; the deflection by magnitude, the same in every table."""
    _, _, page, R = run
    seen: dict[tuple[str, str], float] = {}
    for tid, tb in R["tables"].items():
        assert tb["diff_definition"] == DIFF_DEFINITION
        for row in tb["rows"]:
            pub = _PRINTED[row["label"]]
            ours = R["studies"][row["study"]]["metrics"] if row["study"] else None
            if ours is None:
                continue
            for k, th in pub.items():
                want = abs(ours[k]) - abs(th) if k == "max_deflection_deg" else ours[k] - th
                assert row["diff"][k] == pytest.approx(want, rel=1e-8, abs=1e-8), (
                    tid,
                    row["label"],
                    k,
                )
                # the same row gives the same difference in every table it appears in
                key = (row["label"], k)
                assert seen.setdefault(key, row["diff"][k]) == pytest.approx(row["diff"][k])
    # the definition is stated in the header of every thesis table of the page
    heads = [tb for tb in _tables(page) if tb["attrs"].get("class") == "thesis-table"]
    assert len(heads) == len(R["tables"]) == 12
    for tb in heads:
        assert "ours − thesis" in tb["caption"] and "|α|" in tb["caption"]


def test_coinciding_models_report_the_same_deflection_sign(run):
    """beam and assumed-modes coincide under the Table 3.2 pulse (two near-equal swings)."""
    _, _, _, R = run
    b = R["studies"]["beam_ol"]["metrics"]["max_deflection_deg"]
    a = R["studies"]["am_ol"]["metrics"]["max_deflection_deg"]
    assert math.copysign(1, a) == math.copysign(1, b)


def test_tables_read_as_text(run):
    _, _, page, _ = run
    text = re.sub(r"<script.*?</script>", "", page, flags=re.S)
    text = re.sub(r"<svg.*?</svg>", "", text, flags=re.S)
    assert not re.search(r"\{\}|\{'|\{&#x27;|\{&quot;", text), "a Python/JSON repr leaks"
    tables = _tables(page)
    cfg = [tb for tb in tables if tb["rows"] and tb["rows"][0][:2] == ["Setting", "Value"]]
    assert len(cfg) == 1 and {r[0] for r in cfg[0]["rows"][1:]} >= {"t_end", "seed"}
    assert "<b>B</b>" in page  # matrix B beside A and C
    rob = [tb for tb in tables if tb["rows"] and tb["rows"][0][-1] == "Table 5.1"]
    # the beyond loops, robustness (stiffness, payload) and the controllers-on-one-bench tables
    assert len(rob) == 4 and all(r[-1] in ("pass", "FAIL", "–") for tb in rob
                                 for r in tb["rows"][1:])  # fmt: skip


def test_reasons_are_not_repeated(run):
    """Each explanation is written once; later tables refer to it (short references)."""
    _, _, _, R = run
    where: dict[str, list[str]] = {}
    for tid, tb in R["tables"].items():
        for r in tb["reasons"]:
            if len(r) > 80:
                where.setdefault(r, []).append(tid)
    repeated = {r[:60]: t for r, t in where.items() if len(t) > 1}
    assert not repeated


def test_every_figure_has_its_data(run):
    out, study, page, _ = run
    for spec in study.figures:
        path = os.path.join(out, "figures", f"{spec.fid}.csv")
        assert f"href='figures/{spec.fid}.csv'" in page
        with open(path, encoding="utf-8", newline="") as fh:
            rows = list(csv.reader(fh))
        n = sum(len(s.x) for p in spec.panels for s in p.series)
        header, body = rows[0], rows[1:]
        if header[:2] == ["panel", "series"]:
            assert len(body) == n
        else:  # one x column and one column per series
            assert len(header) == 1 + sum(len(p.series) for p in spec.panels)
            assert len(body) * (len(header) - 1) == n
        float(body[-1][-1])


def test_figure_styles(run):
    """One colour per model, distinct (model, variant) per panel, real zoom ranges."""
    _, study, _, _ = run
    figs = {f.fid: f for f in study.figures}
    for f in study.figures:
        for p in f.panels:
            keys = [(s.model, s.variant) for s in p.series]
            assert all(m in MODEL_COLORS and m != "other" for m, _ in keys), f.fid
            assert len(set(keys)) == len(keys), f"{f.fid}: two curves drawn alike"
    for zoom, full in (("fig5_6", "fig5_5"), ("fig5_9", "fig5_8")):
        assert figs[zoom].panels[0].xlim is not None and figs[zoom].panels[0].xlim[0] > 0
        assert figs[full].panels[1].xlim is None
    labels = {s.label for p in figs["fig4_7"].panels for s in p.series}
    assert any(lb.startswith("beam") for lb in labels)  # "every model" includes beam
    # the thesis's values and Table 5.1's limits are drawn
    kinds = {m.kind for p in figs["fig5_14"].panels for m in p.marks}
    assert {"thesis", "limit"} <= kinds


def test_png_on_request_has_the_figure_width(run):
    """``--png``: matplotlib PNG at the width every figure has in the page."""
    import struct

    from flexlink.study.figures import WIDTH_PX, render_png

    _, study, _, _ = run
    png = render_png(study.figures[0])
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", png[16:24])
    assert width == WIDTH_PX and height > 200


def test_two_links_section(run):
    """The "Two links" section: its tables filled, its figures and the animation inline."""
    _, study, page, R = run
    assert "<h2 id='two-links'>" in page and "href='#two-links'" in page
    T = R["two_links"]
    assert {"modes", "pose_map", "control", "rig_2dsfl", "animation"} <= set(T)
    tables = {tb["attrs"].get("class"): tb for tb in _tables(page)}
    modes = tables["arm-modes"]["rows"]
    n = sum(len(c["fe_rad_s"]) for c in T["modes"]["cases"])
    assert len(modes) == 1 + n
    assert all(abs(float(r[-1].replace("−", "-"))) <= 1e-4 for r in modes[1:])
    ctl = tables["arm-control"]["rows"]
    assert [r[1] for r in ctl[1:]] == ["θ1", "θ2", "θ1", "θ2"]
    specs = tables["arm-specs"]["rows"]
    items = [r[1] for r in specs[1:]]
    for want in ("link 1: max |α1|", "link 2: max |α2|", "joint 1: peak |u1|"):
        assert want in items
    assert {r[-1] for r in specs[1:]} <= {"pass", "FAIL", "not judged"}
    fit = tables["arm-fit"]["rows"]
    assert fit[0][1:] == ["θ₁", "α₁", "θ₂", "α₂"]
    want = [T["rig_2dsfl"]["fit"][k] for k in ("theta_1", "alpha_1", "theta_2", "alpha_2")]
    got = [float(v.replace("−", "-")) for v in fit[1][1:]]
    np.testing.assert_allclose(got, want, atol=0.051)
    for fid in ("fig_arm_pose", "fig_arm_control", "fig_arm_2dsfl"):
        assert f"<figure class='fl-figure' id='{fid}'" in page
    assert page.count('<svg xmlns="http://www.w3.org/2000/svg" class="fl-anim"') == 1
    assert '<animate attributeName="points"' in page


# ----------------------------------------------------------------------------------
# in a real browser
# ----------------------------------------------------------------------------------
def _browser():
    if not os.path.exists(CHROMIUM) and not shutil.which("chromium"):
        pytest.fail(
            "the browser test needs Debian's chromium at /usr/bin/chromium: "
            "apt-get install chromium (make test prepares it)"
        )
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:  # pragma: no cover - playwright is a test dependency
        pytest.fail(f"the browser test needs Playwright for Python ({exc})")
    return sync_playwright


def test_report_in_chromium(run):
    out, study, _, _ = run
    sync_playwright = _browser()
    args = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync"]  # fmt: skip
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=args)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            errors: list[str] = []
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto("file://" + os.path.join(os.path.abspath(out), "report.html"))
            page.wait_for_load_state("load")
            # every figure visible, with drawn curves
            for spec in study.figures:
                fig = page.locator(f"figure#{spec.fid} svg.fl-fig")
                fig.scroll_into_view_if_needed()
                assert fig.is_visible(), spec.fid
                box = fig.bounding_box()
                assert box and box["width"] > 600 and box["height"] > 200, (spec.fid, box)
                n_pts = fig.evaluate("s => [...s.querySelectorAll('polyline.fl-s')]"
                                     ".filter(p => p.points.numberOfItems > 0).length")  # fmt: skip
                assert n_pts == sum(len(s.x) > 0 for p in spec.panels for s in p.series), spec.fid
            # no empty table once rendered
            empty = page.evaluate("""() => [...document.querySelectorAll('table')]
                .filter(t => t.querySelectorAll('td').length === 0 ||
                             t.getBoundingClientRect().height < 10).length""")
            assert empty == 0
            # zoom: a drag across panel (a) of Fig. 5.14 narrows its x range
            n_panels = int(page.evaluate("document.documentElement.dataset.flPlots"))
            assert n_panels > 20
            ov = page.locator("figure#fig5_14 rect.fl-overlay").first
            ov.scroll_into_view_if_needed()
            b = ov.bounding_box()
            y = b["y"] + b["height"] / 2
            page.mouse.move(b["x"] + 0.1 * b["width"], y)
            page.mouse.down()
            page.mouse.move(b["x"] + 0.4 * b["width"], y, steps=4)
            page.mouse.up()
            view = page.locator("figure#fig5_14 g.fl-panel").first.get_attribute("data-view")
            lo, hi = (float(v) for v in view.split())
            t_end = study.config.t_end
            assert lo == pytest.approx(0.1 * t_end, abs=0.05 * t_end)
            assert hi == pytest.approx(0.4 * t_end, abs=0.05 * t_end)
            assert page.locator("figure#fig5_14 g.fl-tip").first.is_visible()
            ov.dblclick()
            assert page.locator("figure#fig5_14 g.fl-panel").first.get_attribute(
                "data-view") is None  # fmt: skip
            # the arm's animation plays (SMIL): two times, two drawings; a click pauses it
            anim = page.locator("figure#anim_arm svg.fl-anim")
            anim.scroll_into_view_if_needed()
            assert anim.is_visible() and anim.bounding_box()["width"] > 600
            pts = anim.evaluate("""s => { s.pauseAnimations(); const out = [];
                for (const t of [0.1, 0.6]) { s.setCurrentTime(t);
                  const p = s.querySelector('polyline.fl-anim-link[data-link="2"]');
                  out.push([...p.animatedPoints].map(q => q.x + ',' + q.y).join(' ')); }
                s.unpauseAnimations(); return out; }""")
            assert pts[0] and pts[0] != pts[1]
            anim.click()
            assert anim.get_attribute("data-paused") == "true"
            page.wait_for_timeout(100)
            clock = anim.locator("text.fl-anim-time").first.text_content()
            assert re.fullmatch(r"t = \d+\.\d\d s", clock), clock
            assert not errors, errors
            # without scripts the static SVG is all there is, and complete
            ctx = browser.new_context(java_script_enabled=False)
            static = ctx.new_page()
            static.goto("file://" + os.path.join(os.path.abspath(out), "report.html"))
            assert static.locator("svg.fl-fig").count() == len(study.figures)
            assert static.locator("rect.fl-overlay").count() == 0
            ctx.close()
        finally:
            browser.close()
