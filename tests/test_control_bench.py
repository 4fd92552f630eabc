"""bench-controllers: the JSON contract, the worst case over perturbations, --out files."""

from __future__ import annotations

import json
import os

import pytest

from flexlink.rig.bench import bench_controllers, plot_bench

METRIC_KEYS_STEP = {"rise_time", "settling_time", "overshoot_pct", "steady_state_error_pct",
                    "max_deflection_deg", "peak_voltage", "flags"}  # fmt: skip


@pytest.fixture(scope="module")
def bench():
    return bench_controllers("lumped", include=["pd", "lqr", "smc"], t_end=2.0)


def test_rows_and_worst_case(bench):
    assert [r.name for r in bench.rows] == ["PD", "LQR", "SMC"]
    for r in bench.rows:
        assert r.specs.passed  # each meets Table 5.1 on the design model (measured)
        labels = [c["label"] for c in r.cases]
        assert labels == list(bench.perturbations) and len(labels) == 5
        # the worst case is the largest magnitude over nominal and perturbed plants
        for name, w in r.worst_case.items():
            if name == "passed":
                continue
            vals = [abs(r.metrics[name])] + [abs(c["metrics"][name]) for c in r.cases]
            assert w["value"] == pytest.approx(max(vals))
            assert w["pass"] == (w["value"] <= w["limit"])
        assert r.peak_voltage == pytest.approx(abs(r.metrics["peak_voltage"]))
        assert 0 < r.rms_voltage <= r.peak_voltage
        assert r.time_per_sample_s > 0


def test_cli_json_contract_and_out(tmp_path, capsys):
    from flexlink.cli import main

    out = tmp_path / "b"
    argv = ["bench-controllers", "lumped", "--only", "pd,mpc", "--t-end", "2", "--json",
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    d = json.loads(capsys.readouterr().out)
    assert [c["name"] for c in d["controllers"]] == ["PD", "MPC"]
    for c in d["controllers"]:
        assert {"name", "kind", "metrics", "specs", "worst_case", "time_per_sample_s"} <= set(c)
        assert METRIC_KEYS_STEP <= set(c["metrics"])
        for row in c["specs"].values():
            assert {"value", "limit", "pass"} <= set(row)
        assert set(c["specs"]) == {"settling_time", "overshoot_pct", "steady_state_error_pct",
                                   "max_deflection_deg", "peak_voltage"}  # fmt: skip
    assert sorted(os.listdir(out)) == ["bench.csv", "bench.json", "bench.png", "bench.txt"]
    assert (out / "bench.png").stat().st_size > 10_000


def test_unknown_controller_is_an_error(capsys):
    from flexlink.cli import main

    assert main(["bench-controllers", "lumped", "--only", "pd,fuzzy"]) == 2
    assert "fuzzy" in capsys.readouterr().err


def test_plot_returns_figure(bench, tmp_path):
    fig = plot_bench(bench, str(tmp_path / "f.png"))
    assert len(fig.axes) == 3
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_sampled_controllers_in_montecarlo_and_run_experiment(tmp_path, capsys):
    from flexlink.cli import main

    pid = ["--pid", "--kp", "4", "--kd", "0.1", "--k-alpha", "-8"]
    assert main(["montecarlo", "lumped", *pid, "--n", "4", "--t-end", "2", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["n"] == 4 and d["backend"] == "sampled" and 0 <= d["fraction_meeting_specs"] <= 1
    out = tmp_path / "run"
    assert main(["run-experiment", *pid, "--t-end", "1", "--out", str(out), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["trip"] is None and abs(r["peak_voltage"]) <= 10.0
    assert (out / "log.csv").exists()
