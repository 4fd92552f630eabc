"""The report: ``results.json`` (rounded, deterministic), ``report.html`` (self-contained)
and the terminal summary rows.

Examples
--------
>>> clean({"a": 0.1 + 0.2, "b": float("nan"), "c": [1e-300, 3]})
{'a': 0.3, 'b': None, 'c': [1e-300, 3]}
"""

from __future__ import annotations

import html
import json
import math
from importlib import resources
from typing import Any

from .._io import to_jsonable
from .prose import CONFIG_FIELDS, DIFF_DEFINITION, MARKS_NOTE
from .thesis_data import METRIC_LABELS, METRICS, TABLE_5_1

__all__ = [
    "clean",
    "results_json",
    "summary_rows",
    "SUMMARY_HEADER",
    "render_html",
    "CSS",
    "two_links_html",
]

_SIG = 10


def clean(obj: Any) -> Any:
    """JSON-able copy: numpy to Python, complex to [re, im], floats to 10 significant
    digits (so that last-bit differences between runs vanish), NaN to None, inf to "inf";
    anything else becomes its ``str``."""
    out = to_jsonable(obj, sig=_SIG)
    if isinstance(out, dict):
        return {k: clean(v) for k, v in out.items()}
    if isinstance(out, list):
        return [clean(v) for v in out]
    if out is None or isinstance(out, str | bool | int | float):
        return out
    return str(out)


def results_json(results: dict[str, Any]) -> str:
    """The deterministic text of ``results.json``."""
    return json.dumps(clean(results), indent=1, sort_keys=True, allow_nan=False) + "\n"


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "–"
    if isinstance(v, str):
        return v
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if math.isnan(f):
        return "–"
    if math.isinf(f):
        return "∞" if f > 0 else "−∞"
    if abs(f) < 5e-7:
        return "0"
    if f != 0 and (abs(f) >= 1e4 or abs(f) < 1e-3):
        return f"{f:.{digits}g}".replace("-", "−")
    return f"{f:.{digits}g}".replace("-", "−") if abs(f) >= 100 else (
        f"{f:.{max(digits - 1, 0)}f}".replace("-", "−") if abs(f) < 10 else
        f"{f:.{max(digits - 2, 1)}f}".replace("-", "−"))  # fmt: skip


#: the key figures of each table shown in the terminal summary
SUMMARY_KEYS = ("steady_state_error_pct", "max_deflection_deg", "settling_time")


def summary_rows(results: dict[str, Any]) -> list[tuple[str, ...]]:
    """``(table, row, kind, SSE thesis/ours, |α| thesis/ours, t_s thesis/ours)`` rows."""
    # a row repeated in later comparison tables (3.4, 4.4-4.6, 5.6) is listed once, with
    # every table it appears in
    order: list[tuple[str, ...]] = []
    tables: dict[tuple[str, ...], list[str]] = {}
    for tid, tb in results["tables"].items():
        for row in tb["rows"]:
            cells = [row["label"], row["kind"]]
            for k in SUMMARY_KEYS:
                cells.append(f"{_printed(row['thesis'].get(k))} / {_fmt(row['ours'].get(k))}")
            key = tuple(cells)
            if key not in tables:
                tables[key] = []
                order.append(key)
            tables[key].append(tid)
    return [(", ".join(tables[key]),) + key for key in order]


SUMMARY_HEADER = (
    "Tables",
    "Row",
    "Ours from",
    "SSE % (thesis / ours)",
    "max α ° (thesis / ours)",
    "t_s s (thesis / ours)",
)


CSS = """
:root { --fg:#1d2125; --muted:#5a6470; --line:#d8dde3; --bg:#ffffff; --accent:#0b5cad;
        --bad:#b3261e; --good:#1b6e3a; --emu:#fff4d6; }
* { box-sizing: border-box; }
body { margin:0; background:#f4f6f8; color:var(--fg);
       font: 16px/1.55 "DejaVu Sans", "Liberation Sans", Arial, Helvetica, sans-serif; }
main { max-width: 1180px; margin: 0 auto; background:var(--bg); padding: 28px 40px 60px; }
h1 { font-size: 1.9em; margin: .2em 0 .1em; }
h2 { font-size: 1.45em; margin-top: 2.2em; border-bottom: 2px solid var(--line);
     padding-bottom: .2em; }
h3 { font-size: 1.15em; margin-top: 1.8em; }
p, li { max-width: 75ch; }
.sub { color: var(--muted); margin-top: 0; }
nav ol { columns: 2; font-size: .95em; }
a { color: var(--accent); }
table { border-collapse: collapse; margin: .8em 0 1.2em; font-size: .92em; }
th, td { border-bottom: 1px solid var(--line); padding: 5px 9px; text-align: right;
         vertical-align: top; }
th { background: #eef1f4; font-weight: 600; }
td.l, th.l { text-align: left; }
tr.thesis td { color: var(--muted); }
tr.emu td { background: var(--emu); }
tr.extra td { font-style: italic; }
td.diff { color: var(--muted); font-size: .9em; }
.tag { display:inline-block; font-size:.78em; padding: 0 6px; border-radius: 8px;
       background:#e5eaf0; color:#333; margin-left: 4px; font-style: normal; }
.tag.emu { background:#f2d27a; }
.pass { color: var(--good); font-weight: 600; } .fail { color: var(--bad); font-weight: 600; }
figure { margin: 1.2em 0 2em; }
figure svg.fl-fig, figure svg.fl-anim { display: block; width: 100%; max-width: 960px;
                    height: auto; border: 1px solid var(--line); }
figure svg.fl-anim { cursor: pointer; }
figcaption { color: var(--muted); font-size: .95em; margin-top: .3em; max-width: 960px; }
.fl-hint { font-style: italic; }
table caption { caption-side: top; text-align: left; color: var(--muted); font-size: .9em;
                padding-bottom: .3em; }
.side { display: flex; gap: 2em; flex-wrap: wrap; align-items: flex-start; }
.reasons { background: #f7f9fb; border-left: 4px solid var(--accent); padding: .4em 1em;
           margin: .5em 0 1.5em; font-size: .95em; }
.reasons li { margin: .25em 0; }
code, pre { font-family: "DejaVu Sans Mono", "Liberation Mono", monospace; font-size: .88em; }
pre { background: #f4f6f8; padding: .7em; overflow-x: auto; }
.small { font-size: .88em; color: var(--muted); }
"""


def _esc(x: Any) -> str:
    return html.escape(str(x))


def _table_html(tid: str, tb: dict[str, Any]) -> str:
    cols = list(METRICS) + ["peak_voltage"]
    head = "".join(f"<th>{_esc(METRIC_LABELS[c])}</th>" for c in cols)
    h = [f'<h3 id="table-{tid}">Table {tid} — {_esc(tb["caption"])}</h3>',
         f'<table class="thesis-table"><caption>Difference rows: '
         f'{_esc(tb.get("diff_definition", DIFF_DEFINITION))}.</caption>'
         f'<tr><th class="l">Row</th><th class="l">Source</th>{head}</tr>']  # fmt: skip
    for row in tb["rows"]:
        h.append(
            '<tr class="thesis"><td class="l">'
            + _esc(row["label"])
            + '</td><td class="l">'
            + ("thesis (measured on its rig)" if row["measured"] else "thesis")
            + "</td>"
            + "".join(f"<td>{_printed(row['thesis'].get(c))}</td>" for c in cols)
            + "</tr>"
        )
        emu = row["kind"] == "emulated rig"
        tag = '<span class="tag emu">emulated</span>' if emu else ""
        h.append(
            f'<tr class="{"emu" if emu else ""}"><td class="l"></td><td class="l">ours, '
            f"{_esc(row['kind'])}{tag}</td>"
            + "".join(f"<td>{_fmt(row['ours'].get(c))}</td>" for c in cols)
            + "</tr>"
        )
        h.append('<tr><td class="l"></td><td class="l diff">difference (ours − thesis)</td>'
                 + "".join(f'<td class="diff">{_fmt(row["diff"].get(c))}</td>' for c in cols)
                 + "</tr>")  # fmt: skip
    for row in tb.get("extra_rows", []):
        emu = row["kind"] == "emulated rig"
        h.append(f'<tr class="extra{" emu" if emu else ""}"><td class="l">{_esc(row["label"])}'
                 f'<span class="tag">beyond</span></td><td class="l">ours, {_esc(row["kind"])}'
                 "</td>" + "".join(f"<td>{_fmt(row['ours'].get(c))}</td>" for c in cols)
                 + "</tr>")  # fmt: skip
    h.append("</table>")
    if tb.get("reasons"):
        h.append(
            '<div class="reasons"><b>Why the numbers differ</b><ul>'
            + "".join(f"<li>{_link_tables(_esc(r))}</li>" for r in tb["reasons"])
            + "</ul></div>"
        )
    return "\n".join(h)


def _link_tables(text: str) -> str:
    """Escaped text with "Table 4.3" turned into links to that table (when the report
    has it)."""
    import re

    from .thesis_data import TABLES

    def link(m: re.Match) -> str:
        t = m.group(1)
        return f"<a href='#table-{t}'>{t}</a>" if t in TABLES else t

    return re.sub(r"Tables? ((?:\d\.\d(?:, | and |/)?)+)",
                  lambda m: re.sub(r"(\d\.\d)", link, m.group(0)), text)  # fmt: skip


def _printed(v: Any) -> str:
    """A thesis value as the thesis printed it (0.065 stays 0.065, 6.10 stays 6.10)."""
    if v is None:
        return "–"
    f = float(v)
    s = f"{f:.2f}" if abs(round(f * 100) - f * 100) < 1e-9 else f"{f:g}"
    return "0" if f == 0 else s.replace("-", "−")


def _figure_html(fid: str, caption: str, svg: str, interactive: bool) -> str:
    links = ", ".join(f"<a href='figures/{fid}.{ext}'>{ext.upper()}</a>"
                      for ext in ("csv", "svg"))  # fmt: skip
    zoom = " data-zoom='1'" if interactive else ""
    return (
        f"<figure class='fl-figure' id='{fid}'{zoom}>{svg}"
        f"<figcaption>{_esc(caption.rstrip().rstrip('.'))}. Data and files: {links}."
        "</figcaption></figure>"
    )


_SPEC_LABELS = {
    "settling_time": "Settling time",
    "overshoot_pct": "Overshoot",
    "steady_state_error_pct": "Steady-state error",
    "max_deflection_deg": "Max. deflection |α|",
    "peak_voltage": "Peak |V|",
}


def _spec_html(spec: dict[str, Any]) -> str:
    """Table 5.1 check (``Specs.check(...).to_dict()``: its ``table`` maps spec to entry)."""
    h = ['<table class="spec"><tr><th class="l">Spec (Table 5.1)</th><th>Value</th>'
         "<th>Limit</th><th class='l'>Unit</th><th>Margin (%)</th><th>Pass</th></tr>"]  # fmt: skip
    for name, r in spec.get("table", {}).items():
        ok = r.get("passed")
        margin = r.get("margin")
        h.append(
            f'<tr><td class="l">{_esc(_SPEC_LABELS.get(name, name))}</td>'
            f"<td>{_fmt(r.get('value'))}</td><td>{_fmt(r.get('limit'))}</td>"
            f"<td class='l'>{_esc(r.get('unit', ''))}</td>"
            f"<td>{_fmt(None if margin is None else 100 * margin)}</td>"
            f'<td class="{"pass" if ok else "fail"}">{"pass" if ok else "FAIL"}</td></tr>'
        )
    h.append("</table>")
    return "".join(h)


def _metrics_table(items: list[tuple[str, dict[str, Any]]],
                   passed: list[bool | None] | None = None) -> str:  # fmt: skip
    cols = list(METRICS) + ["peak_voltage"]
    head = "".join(f"<th>{_esc(METRIC_LABELS[c])}</th>" for c in cols)
    tail = "<th>Table 5.1</th>" if passed is not None else ""
    h = [f'<table><tr><th class="l">Case</th>{head}{tail}</tr>']
    for i, (label, m) in enumerate(items):
        cell = ""
        if passed is not None:
            ok = passed[i]
            cell = ("<td>–</td>" if ok is None else
                    f'<td class="{"pass" if ok else "fail"}">{"pass" if ok else "FAIL"}</td>')  # fmt: skip
        h.append(
            f'<tr><td class="l">{_esc(label)}</td>'
            + "".join(f"<td>{_fmt((m or {}).get(c))}</td>" for c in cols)
            + cell
            + "</tr>"
        )
    h.append("</table>")
    return "".join(h)


def _config_html(cfg: dict[str, Any]) -> str:
    h = ["<table><tr><th class='l'>Setting</th><th class='l'>Value</th>"
         "<th class='l'>Meaning</th></tr>"]  # fmt: skip
    for k, v in cfg.items():
        if isinstance(v, list | tuple):
            val = ", ".join(str(x) for x in v)
        elif v is None:
            val = "none"
        else:
            val = str(v)
        h.append(f"<tr><td class='l'><code>{_esc(k)}</code></td><td class='l'>{_esc(val)}</td>"
                 f"<td class='l'>{_esc(CONFIG_FIELDS.get(k, ''))}</td></tr>")  # fmt: skip
    h.append("</table>")
    return "".join(h)


def plot_script() -> str:
    """The vendored zoom-and-hover script (``plot.js``), inlined into the report."""
    return resources.files("flexlink.study").joinpath("plot.js").read_text(encoding="utf-8")


def _matrix_html(M: list[list[float]], T: list[list[float]]) -> str:
    h = ["<table>"]
    for i, row in enumerate(M):
        h.append("<tr>" + "".join(f"<td>{_fmt(v, 6)}<br><span class='small'>"
                                  f"{_fmt(T[i][j], 6)}</span></td>"
                                  for j, v in enumerate(row)) + "</tr>")  # fmt: skip
    h.append("</table>")
    return "".join(h)


def _bench_html(bench: dict[str, Any] | None) -> str:
    """The controllers-on-one-bench table (``results["beyond"]["bench"]``)."""
    if not bench:
        return ""
    rows = bench["rows"]
    return (
        "<h3>Controllers on one bench (lumped)</h3><p>The same 80° step, each controller "
        f"designed by its own method and run at 1 kHz for {bench['t_end']:g} s. Reduced "
        f"bench: {_esc(bench['reduced'])}.</p>"
        + _metrics_table(
            [(r["name"] + f" ({r['kind']})", r["metrics"]) for r in rows],
            passed=[r["passed"] for r in rows],
        )  # fmt: skip
        + "<p class='small'>RMS voltage: "
        + ", ".join(f"{_esc(r['name'])} {_fmt(r['rms_voltage'])} V" for r in rows)
        + ". The computation time per sample is machine-dependent and so not in these "
        "(deterministic) results: <code>flexlink bench-controllers lumped</code> prints it, "
        "<code>benchmarks/bench_mpc.py</code> measures the MPC's.</p>"
    )


def render_html(study: Any, svgs: dict[str, str], findings: list[str]) -> str:
    """One self-contained HTML page: inline CSS, inline SVG figures and the inline
    zoom-and-hover script; no remote resources, readable with scripts off."""
    R = study.results
    figs = {f.fid: f for f in study.figures}

    def fig(fid: str) -> str:
        f = figs.get(fid)
        if f is None or fid not in svgs:
            return ""
        return _figure_html(fid, f.caption, svgs[fid], any(p.interactive for p in f.panels))

    st = R["studies"]
    parts: list[str] = []
    a = parts.append
    a("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
      "<meta name='viewport' content='width=device-width, initial-scale=1'>"
      f"<title>flexlink reproduce — the thesis's study</title><style>{CSS}</style></head>"
      "<body><main>")  # fmt: skip
    a("<h1>Rotary flexible link: the thesis's study, reproduced</h1>")
    a("<p class='sub'>Generated by <code>flexlink reproduce</code>. Every number below is "
      "also in <code>results.json</code>; every figure's data is in <code>figures/</code> "
      "as CSV beside its SVG (linked under each figure; PNG too with "
      "<code>--png</code>). "
      "Rows measured on the thesis's rig are shown beside our <b>emulated</b> rig "
      "(<code>VirtualRig</code>), highlighted in yellow.</p>")  # fmt: skip
    a("<nav><b>Contents</b><ol>"
      "<li><a href='#summary'>Summary and findings</a></li>"
      "<li><a href='#models'>Models and Appendix III</a></li>"
      "<li><a href='#ch3'>Chapter 3: open-loop models (Figs. 3.4, 3.10, 3.12; Tables 3.2–3.4)"
      "</a></li><li><a href='#ch4'>Chapter 4: experiment (Figs. 4.4–4.7; Tables 4.3–4.6)</a>"
      "</li><li><a href='#ch5'>Chapter 5: control (Figs. 5.3–5.14; Tables 5.2–5.6)</a></li>"
      "<li><a href='#beyond'>Beyond the thesis</a></li>"
      "<li><a href='#convergence'>Convergence in N</a></li>"
      "<li><a href='#two-links'>Two links: the serial arm</a></li>"
      "<li><a href='#inputs'>Inferred inputs and run details</a></li></ol></nav>")  # fmt: skip
    # summary
    a("<h2 id='summary'>1. Summary and findings</h2><ul>")
    for f in findings:
        a(f"<li>{_esc(f)}</li>")
    a("</ul>")
    a("<table><tr>" + "".join(f"<th class='l'>{_esc(h)}</th>" for h in SUMMARY_HEADER) + "</tr>")
    for cells in summary_rows(R):
        cls = " class='emu'" if cells[2] == "emulated rig" else ""
        a(
            f"<tr{cls}><td class='l'>"
            + ", ".join(f"<a href='#table-{t}'>{t}</a>" for t in cells[0].split(", "))
            + "</td>"
            + "".join(f"<td class='l'>{_esc(c)}</td>" for c in cells[1:])
            + "</tr>"
        )
    a("</table>")
    # models
    ap = R.get("appendix_III", {})
    a("<h2 id='models'>2. Models and Appendix III</h2>")
    a("<p><code>thesis-rayleigh</code> with N = 1 against the matrices printed in Appendix III "
      "(ours above, the thesis's below in grey). States: "
      + _esc(", ".join(ap.get("states", []))) + ".</p>")  # fmt: skip
    if ap:
        a("<div class='side'><div><p><b>A</b> (largest relative difference "
          f"{_fmt(ap['max_rel_err_A'])})</p>" + _matrix_html(ap["A"], ap["A_thesis"])
          + "</div><div><p><b>B</b> (largest relative difference "
          f"{_fmt(ap['max_rel_err_B'])})</p>" + _matrix_html(ap["B"], ap["B_thesis"])
          + "</div><div><p><b>C</b> (largest relative difference "
          f"{_fmt(ap['max_rel_err_C'])})</p>" + _matrix_html(ap["C"], ap["C_thesis"])
          + "</div></div>")  # fmt: skip
    a(
        "<table><tr><th class='l'>Model</th><th>States</th><th>DC gain V→θ (rad/V)</th>"
        "<th class='l'>Slowest eigenvalues (1/s)</th><th class='l'>Flags</th></tr>"
    )
    for key, m in R["models"].items():
        ev = sorted(m["eigenvalues"], key=lambda z: abs(complex(*z)))[:3]
        evs = ", ".join(_fmt(complex(*z).real) + (f"{'+' if z[1] >= 0 else '−'}{_fmt(abs(z[1]))}j"
                        if z[1] else "") for z in ev)  # fmt: skip
        flags = ", ".join(f["code"] for f in m["flags"])
        a(f"<tr><td class='l'><code>{_esc(key)}</code></td><td>{m['n_states']}</td>"
          f"<td>{_fmt(m.get('dc_gain_theta_rad_per_V'))}</td><td class='l'>{evs}</td>"
          f"<td class='l'>{_esc(flags)}</td></tr>")  # fmt: skip
    a("</table>")
    cr = R.get("controllability", {}).get("thesis-rayleigh N=1", {})
    if cr:
        c = cr["ctrb"]
        a(
            f"<p><b>Controllability (Appendix II).</b> The thesis's tool reports rank "
            f"{cr['thesis_rank']}. <code>numpy.linalg.matrix_rank</code> of the raw "
            f"controllability matrix gives {cr['numpy_matrix_rank_raw']} (its columns span about "
            f"16 orders of magnitude); the balanced PBH test gives rank {c['rank']} "
            f"(controllable: {c['controllable']}, relative margin {_fmt(c['margin'])}). "
            f"Observable: {cr['obsv']['observable']} (margin {_fmt(cr['obsv']['margin'])}).</p>"
        )
    # chapter 3
    a("<h2 id='ch3'>3. Chapter 3: the two models in open loop</h2>")
    a(f"<p class='small'>{_esc(MARKS_NOTE)} Colours belong to models, the same in every "
      "figure: emulated rig black, lumped blue, beam vermilion, assumed-modes green, "
      "thesis-rayleigh purple; line style and marker tell curves of one model apart.</p>")  # fmt: skip
    for fid in ("fig3_4", "fig3_10", "fig3_12"):
        a(fig(fid))
    for tid in ("3.2", "3.3", "3.4"):
        if tid in R["tables"]:
            a(_table_html(tid, R["tables"][tid]))
    # chapter 4
    a("<h2 id='ch4'>4. Chapter 4: experiment (emulated rig)</h2>")
    for fid in ("fig4_4", "fig4_5", "fig4_6", "fig4_7"):
        a(fig(fid))
    for tid in ("4.3", "4.4", "4.5", "4.6"):
        if tid in R["tables"]:
            a(_table_html(tid, R["tables"][tid]))
    fits = [(k, v) for k, v in st.items() if "fit_theta_nrmse_pct" in v]
    if fits:
        a(
            "<p>Fit of each model to the emulated rig's log (NRMSE fit, 100 % = perfect):</p>"
            "<table><tr><th class='l'>Model</th><th>θ fit (%)</th><th>α fit (%)</th></tr>"
        )
        for _k, v in fits:
            a(
                f"<tr><td class='l'>{_esc(v['description'])}</td>"
                f"<td>{_fmt(v['fit_theta_nrmse_pct'])}</td><td>{_fmt(v['fit_alpha_nrmse_pct'])}"
                "</td></tr>"
            )
        a("</table>")
    # chapter 5
    a("<h2 id='ch5'>5. Chapter 5: control</h2>")
    ctr = R["controllers"]
    if "place_appendix_III" in ctr:
        c = ctr["place_appendix_III"]
        a("<p><b>Pole placement (Appendix III).</b> K = ["
          + ", ".join(_fmt(k, 5) for k in c["K"][0]) + "] on the states "
          + _esc(", ".join(c["states"])) + f"; achieved poles match the requested ones to "
          f"{_fmt(c['max_relative_pole_error'])} (relative). Mapped to N = 7, the closed loop "
          f"is {'stable' if c['N7_closed_loop_stable'] else 'unstable'}.</p>")  # fmt: skip
    for cid, lab in (
        ("lqr_appendix_IV", "LQR, Appendix IV (Q = I)"),
        ("lqr_appendix_V", "LQR, Appendix V (Q = diag(1, 1, 1, 2.5, 0.001))"),
        ("lqr_appendix_VI", "LQR on lumped, Appendix VI (Q = diag(150, 1, 1, 3))"),
    ):
        if cid in ctr:
            a(f"<p><b>{_esc(lab)}:</b> K = [" + ", ".join(_fmt(k, 5) for k in ctr[cid]["K"][0])
              + "]</p>")  # fmt: skip
    for fid in ("fig5_3", "fig5_5", "fig5_6", "fig5_8", "fig5_9", "fig5_11", "fig5_13",
                "fig5_14"):  # fmt: skip
        a(fig(fid))
    for tid in ("5.2", "5.3", "5.4", "5.5", "5.6"):
        if tid in R["tables"]:
            a(_table_html(tid, R["tables"][tid]))
    if "lqr_appendix_VI" in ctr and "specs" in ctr["lqr_appendix_VI"]:
        a(
            "<p>The thesis's lumped LQR (Appendix VI, our simulation) against Table 5.1:</p>"
            + _spec_html(ctr["lqr_appendix_VI"]["specs"])
        )
    # beyond
    b = R["beyond"]
    a("<h2 id='beyond'>6. Beyond the thesis</h2>")
    if "auto_lumped" in ctr:
        c = ctr["auto_lumped"]
        a(
            "<h3>Automatic spec-meeting design (lumped)</h3><p>LQR weights searched to meet "
            "Table 5.1 with a 5 % margin while minimising the settling time: exactly "
            "<code>flexlink design lumped --auto</code> (same defaults and seed, so the same "
            f"K; {c['evaluations']} simulated candidates; feasible: {c['feasible']}). K = ["
            + ", ".join(_fmt(k, 5) for k in c["K"][0])
            + "]. Loop margins at the plant input: "
            f"gain margin {_fmt(c['margins']['gain_margin'])}, phase margin "
            f"{_fmt(c['margins']['phase_margin_deg'])}°.</p>" + _spec_html(c["specs"])
        )
    from .run import BEYOND_LOOPS

    loops = [k for k in BEYOND_LOOPS if k in st]
    a("<h3>Input shaping, LQG with the rig's two sensors, the emulated rig</h3>")
    a(_metrics_table([(st[k]["description"], st[k]["metrics"]) for k in loops],
                     passed=[st[k].get("table_5_1_passed") for k in loops]))  # fmt: skip
    a(fig("fig_auto"))
    a("<h3>Robustness (auto design on lumped, no re-design)</h3>")
    for key, lab in (("stiffness", "link stiffness K_s ±30 %"), ("payload", "tip payload")):
        cases = b.get("robustness", {}).get(key, [])
        if cases:
            a(f"<p>{_esc(lab)}:</p>" + _metrics_table(
                [(c["label"] + (" (stable)" if c["stable"] else " (UNSTABLE)"), c["metrics"])
                 for c in cases], passed=[c.get("passed") for c in cases]))  # fmt: skip
    a("<h3>The Rayleigh-model gains on the emulated rig (future work item 4)</h3>")
    if "rayleigh_gains_on_rig" in b:
        a(
            "<p>Appendix V's gains mapped to the rig's measured states (θ, α, θ̇, α̇; the "
            "armature-flux gain dropped, momenta as inertia × rate): K = ["
            + ", ".join(_fmt(k, 4) for k in b["rayleigh_gains_on_rig"]["K_rig"][0])
            + "]. The hub gain is so small that the link barely moves: the gains do not "
            "transfer, because the Rayleigh model's ground stiffness does the positioning.</p>"
        )
    a(fig("fig_rayleigh_rig"))
    a(_bench_html(b.get("bench")) + fig("fig_bench"))
    a("<h2 id='convergence'>7. Convergence in the number of elements (future work item 1)</h2>")
    conv = b.get("convergence")
    if conv:
        ex = conv["euler_bernoulli_clamped_rad_s"]
        a(
            "<p>Clamped link (Table 3.1 geometry, E = 180 GPa): Euler-Bernoulli frequencies "
            + ", ".join(_fmt(w, 5) for w in ex)
            + " rad/s.</p>"
        )
        a("<table><tr><th class='l'>Model</th><th>N</th><th>ω₁</th><th>ω₂</th><th>ω₃</th></tr>")
        for key, name in (("beam", "beam (clamped)"), ("assumed_modes", "assumed-modes (clamped)"),
                          ("thesis_rayleigh", "thesis-rayleigh, ω_R ∝ N²"),
                          ("thesis_rayleigh_literal", "thesis-rayleigh, ω_R = ω")):  # fmt: skip
            for r in conv[key]:
                ws = list(r["omega"]) + [None] * 3
                a(
                    f"<tr><td class='l'>{_esc(name)}</td><td>{r['N']}</td>"
                    + "".join(f"<td>{_fmt(w, 5)}</td>" for w in ws[:3])
                    + "</tr>"
                )
        a("</table>")
    a(fig("fig_convergence"))
    a(two_links_html(study, fig))
    a("<h2 id='inputs'>9. Inferred inputs and run details</h2><ul>")
    for k, v in R["inputs"].items():
        a(
            f"<li><code>{_esc(k)}</code>: {_esc(v['model'])}, {_esc(v['family'])}: V = "
            f"{_fmt(v['V'], 4)} V, T = {_fmt(v['T'], 4)} s"
            + (f" (on the rig: T = {_fmt(v['T_rig'], 4)} s)" if "T_rig" in v else "")
            + f", fit residual {_fmt(v['loss'])}</li>"
        )
    a("</ul><p class='small'>Specs (Table 5.1): " + ", ".join(
        f"{k} ≤ {v:g}" for k, v in TABLE_5_1.items()) + ". Metrics: rise time 10–90 %, "
        "settling 2 % band, overshoot relative to the final value (stepinfo), steady-state "
        "error in % of the 80° target; the maximum deflection is signed: the sign at the "
        "largest |α|, and when the largest positive and negative swings differ by less than "
        "0.1 %, the sign of the first (flexlink.metrics.signed_extremum).</p>")  # fmt: skip
    a("<h3>Configuration of this run</h3>" + _config_html(clean(R["config"])))
    a("</main><script>" + plot_script() + "</script></body></html>")
    return "\n".join(parts)


# ----------------------------------------------------------------------------------
# the "Two links" section
# ----------------------------------------------------------------------------------
def _signed(v: float, digits: int) -> str:
    return f"{v:+.{digits}f}".replace("-", "−")


def _pf(ok: bool | None) -> str:
    if ok is None:
        return "<td>not judged</td>"
    return f'<td class="{"pass" if ok else "fail"}">{"pass" if ok else "FAIL"}</td>'


def _modes_html(md: dict[str, Any]) -> str:
    h = [f"<h3 id='two-links-modes'>Natural frequencies against the exact chain</h3><p>De "
         f"Luca &amp; Siciliano's arm (<code>--set params=deluca</code>, "
         f"{md['elements_per_link']} Euler-Bernoulli elements per link) linearised at the "
         "straight pose, against the exact Euler-Bernoulli frequency equation of the chain "
         "with its hubs and payload (<code>flexlink.models.arm_reference</code>: transfer "
         "matrices, numpy and scipy only, independent of the FE code; the tests use the "
         f"same). Tolerance stated and tested: {md['tolerance']:.0e} relative.</p>".replace(
             "e-0", "e−"),
         "<table class='arm-modes'><tr><th class='l'>Joints 1, 2</th><th>Mode</th>"
         "<th>arm, FE (rad/s)</th><th>exact chain (rad/s)</th><th>relative error</th></tr>"]  # fmt: skip
    for c in md["cases"]:
        for i, (f, r, e) in enumerate(zip(c["fe_rad_s"], c["exact_rad_s"], c["rel_err"],
                                          strict=True)):  # fmt: skip
            lab = _esc(", ".join(c["joints"])) if i == 0 else ""
            h.append(f"<tr><td class='l'>{lab}</td><td>{i + 1}</td><td>{f:.6f}</td>"
                     f"<td>{r:.6f}</td><td>{e:.2e}</td></tr>".replace("-", "−"))  # fmt: skip
    h.append("</table><p class='small'>Free joints are frictionless pins (a driven joint "
             "without feedback linearises the same way); their rigid-body modes (ω = 0) are "
             "left out. The frequencies De Luca &amp; Siciliano print are per-link "
             "clamped-mass basis frequencies, not the arm's natural frequencies.</p>")  # fmt: skip
    return "".join(h)


def _arm_control_html(c: dict[str, Any]) -> str:
    from .prose import two_links_notes

    tg = ", ".join(f"{k.replace('theta_', 'θ')} = {v:g}°" for k, v in c["targets_deg"].items())
    h = ["<h3 id='two-links-control'>LQR against decentralised joint PD on the nonlinear arm"
         f"</h3><p>Step from the straight pose to {_esc(tg)}; {c['t_end']:g} s sampled at "
         f"{1 / c['dt']:g} Hz, the closed loop simulated on the <b>nonlinear</b> arm "
         "(<code>flexlink step arm --lqr|--pid --set params=deluca --set zeta=0.02 --set "
         "J_stator_2=0.01 --target theta_1=30deg --target theta_2=-20deg --t-end "
         f"{c['t_end']:g} --dt {c['dt']:g} --json</code>). Table 5.1 per joint (settling, "
         "overshoot, steady-state error) and per link (|α_k| ≤ 10°).</p>"]  # fmt: skip
    cols = ("rise_time", "settling_time", "overshoot_pct", "steady_state_error_pct",
            "max_deflection_deg")  # fmt: skip
    h.append("<table class='arm-control'><tr><th class='l'>Controller</th><th class='l'>Joint"
             "</th>" + "".join(f"<th>{_esc(METRIC_LABELS[k])}</th>" for k in cols)
             + "<th>Peak |τ| (N m)</th><th>Table 5.1 (joint)</th></tr>")  # fmt: skip
    for kind, lab in (("lqr", "LQR"), ("pd", "joint PD")):
        d = c.get(kind)
        if not d:
            continue
        for j, (name, m) in enumerate(sorted(d["outputs"].items())):
            k = name.rpartition("_")[2]
            h.append(f"<tr><td class='l'>{lab if j == 0 else ''}</td><td class='l'>θ{k}</td>"
                     + "".join(f"<td>{_fmt(m.get(q))}</td>" for q in cols)
                     + f"<td>{_fmt(m.get('peak_voltage'))}</td>"
                     + _pf(m["specs"]["passed"]) + "</tr>")  # fmt: skip
    h.append("</table>")
    h.append("<table class='arm-specs'><tr><th class='l'>Controller</th><th class='l'>Item</th>"
             "<th>Value</th><th>Limit</th><th class='l'>Unit</th><th>Pass</th></tr>")  # fmt: skip
    for kind, lab in (("lqr", "LQR"), ("pd", "joint PD")):
        d = c.get(kind)
        if not d:
            continue
        rows = []
        for name, m in sorted(d["outputs"].items()):
            for spec, r in m["specs"]["table"].items():
                rows.append((f"θ{name[-1]}: {_SPEC_LABELS.get(spec, spec)}", r.get("value"),
                             r.get("limit"), r.get("unit", ""), r.get("passed")))  # fmt: skip
        for name, v in sorted(d["links"].items()):
            rows.append((f"link {name[-1]}: max |α{name[-1]}|", abs(v["max_deflection_deg"]),
                         v["limit_deg"], "deg", v["passed"]))  # fmt: skip
        for name, v in sorted(d["inputs"].items()):
            rows.append((f"joint {name[-1]}: peak |u{name[-1]}|", v["peak"], v["limit"],
                         v["unit"], v["passed"]))  # fmt: skip
        for i, (item, val, limit, unit, ok) in enumerate(rows):
            h.append(f"<tr><td class='l'>{lab if i == 0 else ''}</td><td class='l'>{_esc(item)}"
                     f"</td><td>{_fmt(val)}</td><td>{_fmt(limit) if limit is not None else 'none'}"
                     f"</td><td class='l'>{_esc(unit)}</td>{_pf(ok)}</tr>")  # fmt: skip
        verdict = "pass" if d["passed"] else "FAIL"
        msg = f" ({_esc(d['message'])})" if d.get("message") else ""
        h.append(f"<tr><td class='l'></td><td class='l'><b>all of Table 5.1</b>{msg}</td>"
                 f"<td></td><td></td><td></td><td class='{verdict.lower()}'>{verdict}</td></tr>")  # fmt: skip
    h.append("</table>")
    notes = two_links_notes({"control": c}).get("control", [])
    h.append("<div class='reasons'><b>About this comparison</b><ul>"
             + "".join(f"<li>{_esc(n)}</li>" for n in notes) + "</ul></div>")  # fmt: skip
    return "".join(h)


def _rig_2dsfl_html(r: dict[str, Any]) -> str:
    from .prose import two_links_notes

    f = r["fit"]
    h = ["<h3 id='two-links-2dsfl'>The real two-link rig: the lab's LQR run replayed</h3>"
         f"<p>The Quanser 2DSFL log <code>lqr_full_10deg.mat</code> ({r['duration_s']:.1f} s, "
         f"{r['n_samples']} samples at 500 Hz, both stages tracking smoothed square waves; "
         "measured by a university lab, MIT licence, shipped in "
         "<code>flexlink/rig/data/2dsfl/</code>) replayed through <code>arm</code> with "
         "<code>params=2dsfl</code> in closed loop with the lab's own gains (K1, K2 from the "
         "file), from the log's first sample, with the measured references: exactly "
         f"<code>{_esc(r['command'])}</code>. NRMSE fit, 100 % = perfect, over the whole "
         "log:</p>",
         "<table class='arm-fit'><tr><th class='l'>Output</th><th>θ₁</th><th>α₁</th>"
         "<th>θ₂</th><th>α₂</th></tr><tr><td class='l'>fit (%)</td>"
         + "".join(f"<td>{_fmt(f[k])}</td>" for k in ("theta_1", "alpha_1", "theta_2",
                                                     "alpha_2"))
         + "</tr></table>"]  # fmt: skip
    h.append(
        "<table class='arm-fit-steps'><tr><th class='l'>Joint</th><th>steps</th>"
        "<th>median θ fit per step (%)</th><th>median α fit per step (%)</th></tr>"
    )
    for k, v in r["steps"].items():
        h.append(f"<tr><td class='l'>{_esc(k.replace('_', ' '))}</td><td>{v['n_steps']}</td>"
                 f"<td>{_fmt(v['theta_fit_median'])}</td><td>{_fmt(v['alpha_fit_median'])}</td>"
                 "</tr>")  # fmt: skip
    h.append("</table>")
    notes = two_links_notes({"rig_2dsfl": r}).get("rig", [])
    h.append("<div class='reasons'><b>What limits the fits</b><ul>"
             + "".join(f"<li>{_esc(n)}</li>" for n in notes) + "</ul></div>")  # fmt: skip
    return "".join(h)


def _animation_html(aid: str, caption: str, svg: str) -> str:
    return (f"<figure class='fl-figure fl-anim-figure' id='{aid}'>{svg}<figcaption>"
            f"{_esc(caption)}. File: <a href='figures/{aid}.svg'>SVG</a> (animated, opens in "
            "a browser).</figcaption></figure>")  # fmt: skip


def _what_was_run_html(T: dict[str, Any]) -> str:
    """What this run computed, with the reductions that keep reproduce fast."""
    items = []
    md, pm, c, r = (T.get(k) for k in ("modes", "pose_map", "control", "rig_2dsfl"))
    if md:
        items.append(f"{len(md['cases'])} joint cases × {md['n_modes']} frequencies, "
                     f"{md['elements_per_link']} elements per link, against the exact chain")  # fmt: skip
    if pm:
        step = pm["angle_deg"][1] - pm["angle_deg"][0]
        items.append(f"pose map: {len(pm['angle_deg'])} elbow angles ({step:g}° steps) × "
                     "2 joint configurations")  # fmt: skip
    if c:
        items.append(f"2 closed loops on the nonlinear arm: {c['t_end']:g} s each, sampled at "
                     f"{1 / c['dt']:g} Hz (the 2DSFL's rate; the implicit integrator's internal "
                     "step is at most 1 ms), a shorter horizon than the thesis's 5 s steps to "
                     "keep flexlink reproduce under 10 s; add --t-end 5 to the command below "
                     "for the full step")  # fmt: skip
    a = T.get("animation")
    if a:
        items.append(f"the animation: the two runs' states, a frame every {a['frame_dt']:g} s "
                     f"({a['frames']} frames per run)")  # fmt: skip
    if r:
        items.append(f"one closed-loop replay of the whole 2DSFL log ({r['n_samples']} samples) "
                     f"through the linearised arm ({r['n_states']} states)")  # fmt: skip
    return ("<p class='small'><b>What was run:</b> " + "; ".join(_esc(i) for i in items)
            + ".</p>")  # fmt: skip


def two_links_html(study: Any, fig: Any) -> str:
    """The section "Two links" (``results["two_links"]``, its figures and animation)."""
    T = study.results.get("two_links") or {}
    if not T:
        return ""
    h = ["<h2 id='two-links'>8. Two links: the serial flexible arm</h2><p>The thesis's "
         "future work ends with two- and three-link flexible manipulators. "
         "<code>arm</code> is a planar serial chain of flexible links in floating frames "
         "with the full nonlinear rigid-body coupling (docs/arm.md). This section checks its "
         "modes against an exact reference, maps them over the elbow angle, compares two "
         "controllers on the nonlinear arm and replays a real two-link rig's log.</p>"]  # fmt: skip
    h.append(_what_was_run_html(T))
    if "modes" in T:
        h.append(_modes_html(T["modes"]))
    pm = T.get("pose_map")
    if pm:
        fr, lk = pm["free"], pm["locked"]
        i90 = min(range(len(pm["angle_deg"])), key=lambda i: abs(pm["angle_deg"][i] - 90))
        step = pm["angle_deg"][1] - pm["angle_deg"][0]

        def ch(rows: list, i: int, m: int) -> str:
            return _signed(100 * (rows[i][m] / rows[0][m] - 1), 2 if m == 0 else 1)

        h.append("<h3 id='two-links-pose'>Pose map</h3><p>The linearisation depends on the "
                 "pose: the first two natural frequencies against the elbow angle q₂ from 0 "
                 f"to 180° in {step:g}° steps (<code>flexlink.models.arm.pose_map</code>). "
                 f"At {pm['angle_deg'][i90]:g}° the second frequency is {ch(fr, i90, 1)} % "
                 f"(joints driven without feedback) and {ch(lk, i90, 1)} % (joints locked) "
                 f"from the straight pose; the first moves by {ch(fr, i90, 0)} % and "
                 f"{ch(lk, i90, 0)} %.</p>")  # fmt: skip
        h.append(fig("fig_arm_pose"))
    if "control" in T:
        h.append(_arm_control_html(T["control"]))
        h.append(fig("fig_arm_control"))
        for aid, (cap, svg) in study.animations.items():
            h.append(_animation_html(aid, cap, svg))
    if "rig_2dsfl" in T:
        h.append(_rig_2dsfl_html(T["rig_2dsfl"]))
        h.append(fig("fig_arm_2dsfl"))
    return "\n".join(h)
