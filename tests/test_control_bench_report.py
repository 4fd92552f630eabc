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
        "tip deflection α (deg)",
        "voltage V (V)",
    ]
    assert all(len(p.series) == len(b["rows"]) for p in fig.panels)
    limits = [m.y for m in fig.panels[2].marks if m.kind == "limit"]
    assert sorted(limits) == [-10.0, 10.0]
    bands = [(m.y, m.y2) for p in fig.panels for m in p.marks if m.kind == "band"]
    assert bands[1:] == [(-10.0, 10.0), (-10.0, 10.0)] and bands[0] == (78.4, 81.6)
