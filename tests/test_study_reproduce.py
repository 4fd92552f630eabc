"""Tests of flexlink.study / ``flexlink reproduce`` on the reduced (quick) configuration.

Reference values come from the thesis's printed matrices and poles (Appendix III) and
from Table 3.1 arithmetic, never from the code under test.
"""

from __future__ import annotations

import json
import os
import re

import numpy as np
import pytest

from flexlink.cli import main
from flexlink.errors import OutputDirError
from flexlink.study import StudyConfig, reproduce
from flexlink.study.output import MANIFEST, StagedOutput
from flexlink.study.report import clean

QUICK = StudyConfig.quick_config()


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("rep") / "out")
    study = reproduce(out, config=QUICK)
    return out, study


def test_outputs_written(quick_run):
    out, _ = quick_run
    assert os.path.exists(os.path.join(out, "report.html"))
    assert os.path.exists(os.path.join(out, "results.json"))
    assert os.path.exists(os.path.join(out, MANIFEST))
    figs = os.listdir(os.path.join(out, "figures"))
    for fid in ("fig3_4", "fig3_10", "fig3_12", "fig4_4", "fig5_3", "fig5_11", "fig5_14"):
        assert f"{fid}.csv" in figs and f"{fid}.svg" in figs
    # PNGs only on request (--png): matplotlib costs about 0.2 s per figure
    assert not [f for f in figs if f.endswith(".png")]
    # no staging directory left behind
    assert not [d for d in os.listdir(out) if d.startswith(".staging-")]


def test_results_json_deterministic(quick_run, tmp_path):
    out, _ = quick_run
    out2 = str(tmp_path / "second")
    reproduce(out2, config=QUICK)
    with (
        open(os.path.join(out, "results.json"), encoding="utf-8") as a,
        open(os.path.join(out2, "results.json"), encoding="utf-8") as b,
    ):
        assert a.read() == b.read()


def _cli_reproduce(out, jobs):
    """``python -m flexlink reproduce --quick`` in a fresh process (the BLAS thread count
    the command fixes, not whatever earlier tests left in this one's environment)."""
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    env["PYTHONPATH"] = os.pathsep.join(sys.path)
    proc = subprocess.run(
        [sys.executable, "-m", "flexlink", "reproduce", "--quick", "--quiet",
         "--jobs", str(jobs), "--out", str(out)],
        capture_output=True, text=True, env=env, timeout=300, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr


def test_two_jobs_write_the_same_files(tmp_path):
    """``--jobs 2`` (the last sections in a spawned second process) writes the same
    results.json, report and figures as ``--jobs 1``, byte for byte."""
    one, two = tmp_path / "one", tmp_path / "two"
    _cli_reproduce(one, 1)
    _cli_reproduce(two, 2)
    figs = sorted(os.listdir(one / "figures"))
    assert figs == sorted(os.listdir(two / "figures")) and len(figs) > 20
    for name in ["results.json", "report.html"] + [f"figures/{f}" for f in figs]:
        a, b = (one / name).read_bytes(), (two / name).read_bytes()
        if a != b:  # where they part
            at = next(i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y)
            pytest.fail(f"{name} differs at byte {at}: {a[at - 80 : at + 80]!r} / "
                        f"{b[at - 80 : at + 80]!r}")  # fmt: skip


def test_jobs_must_be_positive(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["reproduce", "--out", str(tmp_path / "o"), "--jobs", "0"])
    assert info.value.code == 2
    assert "argument --jobs: must be at least 1, got 0" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "o")


def test_results_json_has_every_thesis_table(quick_run):
    out, _ = quick_run
    with open(os.path.join(out, "results.json"), encoding="utf-8") as fh:
        R = json.load(fh)
    want = {"3.2", "3.3", "3.4", "4.3", "4.4", "4.5", "4.6", "5.2", "5.3", "5.4", "5.5", "5.6"}
    assert want <= set(R["tables"])
    for tid in want:
        for row in R["tables"][tid]["rows"]:
            assert set(row["thesis"]) >= {"rise_time", "steady_state_error_pct"}
            assert row["ours"], f"table {tid} row {row['label']} has no computed values"
    # no run timestamps in results.json
    text = json.dumps(R)
    assert not re.search(r"\d{4}-\d{2}-\d{2}T\d{2}:\d{2}", text)


def test_html_self_contained(quick_run):
    out, _ = quick_run
    with open(os.path.join(out, "report.html"), encoding="utf-8") as fh:
        html = fh.read()
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:)?//""", html, re.I)
    # the only URL is the SVG namespace; the one script is inline (zoom and hover)
    assert not re.search(r"https?://(?!www\.w3\.org/2000/svg)", html)
    assert html.lower().count("<script") == 1 and not re.search(r"<script[^>]*src", html, re.I)
    assert html.count("<svg ") >= 15
    for tid in ("3.2", "4.3", "5.6"):
        assert f"Table {tid}" in html
    assert "emulated" in html


def test_appendix_iii_reproduced(quick_run):
    """Appendix III's printed A and C (6 significant digits) and the placed poles."""
    _, study = quick_run
    ap = study.results["appendix_III"]
    A_thesis = np.array(
        [
            [-1.37693, 0, -13.4025, -1.30808, -0.65404],
            [0, -14444.4, -3420.59, 0, 0],
            [-0.688463, 1854.72, -180.493, -0.65404, -1.30808],
            [526.316, 0, 0, 0, 0],
            [0, 0, 10245.9, 0, 0],
        ]
    )
    np.testing.assert_allclose(np.array(ap["A"]), A_thesis, rtol=5e-5, atol=1e-12)
    np.testing.assert_allclose(np.array(ap["C"])[3, 2], 445389.0, rtol=5e-6)
    c = study.results["controllers"]["place_appendix_III"]
    got = np.sort_complex(np.array([complex(*z) for z in c["closed_loop_eigenvalues"]]))
    want = np.sort_complex(1e4 * np.array([-1.3982, -0.0732, -0.0008 + 0.0023j,
                                           -0.0008 - 0.0023j, -0.0011]))  # fmt: skip
    np.testing.assert_allclose(got, want, rtol=1e-6)
    # the thesis's tool says rank 5 (Appendix II); numpy's raw matrix_rank says less
    cr = study.results["controllability"]["thesis-rayleigh N=1"]
    assert cr["ctrb"]["rank"] == 5 and cr["ctrb"]["controllable"]
    assert cr["numpy_matrix_rank_raw"] < 5


def test_lumped_lqr_gain_matches_appendix_vi_by_scipy(quick_run):
    """Appendix VI's LQR gain, computed independently with scipy's Riccati solver."""
    import scipy.linalg as sla

    _, study = quick_run
    Ks, Jeq, Js, Req, Rm, kt, km, Kg, eg, em = (1.3, 9.76e-5, 0.0038274, 0.015, 2.6, 0.0077,
                                                0.0077, 70.0, 0.9, 0.69)  # fmt: skip
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [0, Ks / Jeq, -Req / Jeq, 0],
                  [0, -Ks * (Jeq + Js) / Jeq / Js, Req / Jeq, 0]])  # fmt: skip
    Bo = np.array([[0.0], [0.0], [1 / Jeq], [-1 / Jeq]])
    B = eg * Kg * em * kt / Rm * Bo
    A[2, 2] -= Bo[2, 0] * eg * Kg**2 * em * kt * km / Rm
    A[3, 2] -= Bo[3, 0] * eg * Kg**2 * em * kt * km / Rm
    Q = np.diag([150.0, 1, 1, 3])
    P = sla.solve_continuous_are(A, B, Q, np.eye(1))
    K = B.T @ P
    got = np.array(study.results["controllers"]["lqr_appendix_VI"]["K"])
    np.testing.assert_allclose(got, K, rtol=1e-6)


def test_rayleigh_needs_about_10_7_volts(quick_run):
    """80 deg / DC gain of Appendix III's model, from the printed matrices with numpy."""
    _, study = quick_run
    A = np.array(study.results["appendix_III"]["A_thesis"])
    B = np.array(study.results["appendix_III"]["B_thesis"])
    x = -np.linalg.solve(A, B)
    theta_per_volt = x[4, 0]  # hub rotation state
    want = np.deg2rad(80) / theta_per_volt
    got = study.results["rayleigh_voltage_for_80deg"]["N=1"]
    assert got == pytest.approx(want, rel=1e-3)
    assert 10.5 < got < 10.9


def test_refuses_foreign_files(tmp_path):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "mine.txt").write_text("not flexlink's")
    with pytest.raises(OutputDirError, match="did not write"):
        reproduce(str(out), config=QUICK)
    assert sorted(os.listdir(out)) == ["mine.txt"]
    # the CLI exits 2 with an error message, before doing any work
    assert main(["reproduce", "--out", str(out), "--quiet", "--quick"]) == 2


def test_rerun_into_own_dir_allowed(quick_run):
    out, _ = quick_run
    from flexlink.study.output import check_out_dir

    check_out_dir(out)  # only files from the manifest: no error


def test_atomic_interrupted_run_leaves_no_report(tmp_path):
    out = tmp_path / "atomic"

    class Boom(RuntimeError):
        pass

    with pytest.raises(Boom):
        with StagedOutput(str(out)) as staged:
            staged.write_text("results.json", "{}")
            staged.write_text("report.html", "<html>half")
            raise Boom()
    assert not (out / "report.html").exists()
    assert not (out / "results.json").exists()
    assert not [p for p in os.listdir(out) if p.startswith(".staging-")]


def test_atomic_keeps_previous_report(tmp_path):
    out = tmp_path / "keep"
    with StagedOutput(str(out)) as staged:
        staged.write_text("report.html", "old")
    with pytest.raises(KeyboardInterrupt):
        with StagedOutput(str(out)) as staged:
            staged.write_text("report.html", "new, half")
            raise KeyboardInterrupt
    assert (out / "report.html").read_text() == "old"


def test_staged_output_rejects_escaping_paths(tmp_path):
    with StagedOutput(str(tmp_path / "x")) as staged:
        with pytest.raises(OutputDirError):
            staged.path("../evil.txt")


def test_clean_rounds_and_handles_specials():
    assert clean({"x": np.float64(1.0) / 3}) == {"x": 0.3333333333}
    assert clean([float("inf"), float("-inf"), float("nan")]) == ["inf", "-inf", None]
    assert clean(1 + 2j) == [1.0, 2.0]
    assert clean(np.array([[1, 2]])) == [[1, 2]]


def test_a_broken_second_process_falls_back_to_this_one(monkeypatch):
    """If the second process dies, its sections run in this one: the same results."""
    from concurrent.futures.process import BrokenProcessPool

    from flexlink.study import run as run_mod
    from flexlink.study.report import results_json

    class Broken:
        def submit(self, *args, **kwargs):
            class Late:
                def result(self):
                    raise BrokenProcessPool("the worker died")

            return Late()

        def shutdown(self, wait=True):
            pass

    monkeypatch.setattr(run_mod, "_second_process", lambda: Broken())
    serial = run_mod.run_study(QUICK)
    fallback = run_mod.run_study(QUICK, jobs=2)
    assert results_json(fallback.results) == results_json(serial.results)
    assert [f.fid for f in fallback.figures] == [f.fid for f in serial.figures]


def test_run_study_rejects_zero_jobs():
    from flexlink.errors import ParameterError
    from flexlink.study import run_study

    with pytest.raises(ParameterError, match="jobs must be at least 1, got 0") as info:
        run_study(QUICK, jobs=0)
    assert isinstance(info.value, ValueError)
