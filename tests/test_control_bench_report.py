"""The report's bench section: the table rows and the one figure (θ, α, V with the
Table 5.1 limits) from the reduced bench."""

from __future__ import annotations

from flexlink.study.run import BENCH_REPORT_KINDS, Study, StudyConfig, sec_bench


def test_bench_section_table_and_figure():
    s = Study(StudyConfig.quick_config())
    sec_bench(s)
    b = s.results["beyond"]["bench"]
    assert [r["kind"] for r in b["rows"]] == ["pid", "mpc", "smc"][: len(BENCH_REPORT_KINDS)]
    assert "nominal plant only" in b["reduced"]
    for r in b["rows"]:
        assert abs(r["metrics"]["peak_voltage"]) <= 10.0 + 1e-6
    (fig,) = [f for f in s.figures if f.fid == "fig_bench"]
    assert [p.ylabel for p in fig.panels] == [
        "hub angle θ (deg)",
        "hub angle θ (deg)",  # (b): the settling, magnified
        "tip deflection α (deg)",
        "voltage V (V)",
    ]
    assert all(len(p.series) == len(b["rows"]) for p in fig.panels)
    limits = [m.y for m in fig.panels[3].marks if m.kind == "limit"]
    assert sorted(limits) == [-10.0, 10.0]
    bands = [(m.y, m.y2) for p in fig.panels for m in p.marks if m.kind == "band"]
    assert bands[2:] == [(-10.0, 10.0), (-10.0, 10.0)]
    assert bands[0] == bands[1] == (78.4, 81.6)  # Table 5.1: 2 % of 80°
    # the settling band starts at Table 5.1's 1 s and is visible: the run goes past it
    (settle,) = [m for m in fig.panels[1].marks if m.kind == "band"]
    assert settle.x == 1.0 and settle.x2 > settle.x
    assert min(fig.panels[1].series[0].x) >= fig.panels[1].xlim[0]
