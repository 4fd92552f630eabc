"""The report's "Two links" section (issue 10 item 8), run on its own (quick configuration).

References: the exact Euler-Bernoulli chain (flexlink.models.arm_reference, transfer
matrices, checked here against the classical cantilever root 1.8751), the CLI commands the
section says it runs (``step arm``, ``compare``), and the model's own payload point for
the drawn geometry (a different code path).
"""

from __future__ import annotations

import ast
import io
import json
import math
import re
import shlex
import xml.etree.ElementTree as ET
from contextlib import redirect_stdout
from importlib import resources

import numpy as np
import pytest

from flexlink.cli import main
from flexlink.models.arm_reference import deluca_chain, reference_frequencies
from flexlink.study.run import Study, StudyConfig
from flexlink.study.two_links import MODES_RTOL, TARGETS_DEG, sec_two_links

QUICK = StudyConfig.quick_config()
SVG = "{http://www.w3.org/2000/svg}"


@pytest.fixture(scope="module")
def section():
    s = Study(QUICK)
    sec_two_links(s)
    return s


def _cli_json(argv: list[str]) -> dict:
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main(argv) == 0
    return json.loads(buf.getvalue())


def test_reference_is_the_classical_cantilever():
    # one link clamped at the root, nothing at the tip: beta L = 1.87510407, 4.69409113
    links = [{"L": 0.7, "EI": 2.0, "rhoA": 0.3}]
    joints = [{"joint": "locked", "J_rotor": 0.0, "m_hub": 0.0, "J_stator": 0.0}]
    w = reference_frequencies(links, joints, (0.0, 0.0), 2, 200.0)
    want = np.array([1.87510407, 4.69409113]) ** 2 * math.sqrt(2.0 / (0.3 * 0.7**4))
    np.testing.assert_allclose(w, want, rtol=1e-8)


def test_reference_module_is_independent_of_the_fe_code():
    src = resources.files("flexlink.models").joinpath("arm_reference.py").read_text("utf-8")
    mods = set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.ImportFrom):
            mods.add(("." * node.level) + (node.module or ""))
        elif isinstance(node, ast.Import):
            mods.update(a.name for a in node.names)
    assert mods <= {"__future__", "collections.abc", "typing", "numpy", "scipy.optimize",
                    "..errors"}, mods  # fmt: skip


def test_modes_agree_with_the_exact_chain(section):
    md = section.results["two_links"]["modes"]
    assert md["tolerance"] == MODES_RTOL == 1e-4
    assert md["elements_per_link"] == 8 and md["passed"]
    kinds = {tuple(c["joints"]) for c in md["cases"]}
    assert {("locked", "locked"), ("free", "free")} <= kinds
    for c in md["cases"]:
        links, joints, payload = deluca_chain(c["joints"])
        ref = reference_frequencies(links, joints, payload, 4, 1.3 * c["fe_rad_s"][-1])
        np.testing.assert_allclose(c["exact_rad_s"], ref, rtol=1e-12)
        np.testing.assert_allclose(c["fe_rad_s"], ref, rtol=MODES_RTOL)
        np.testing.assert_allclose(c["rel_err"], np.array(c["fe_rad_s"]) / ref - 1, atol=1e-12)


def test_pose_map_spans_the_elbow_and_starts_at_the_exact_chain(section):
    pm = section.results["two_links"]["pose_map"]
    assert pm["angle_deg"][0] == 0.0 and pm["angle_deg"][-1] == pytest.approx(180.0)
    for key in ("free", "locked"):
        assert np.shape(pm[key]) == (len(pm["angle_deg"]), 2)
        kinds = ["free", "free"] if key == "free" else ["locked", "locked"]
        ref = reference_frequencies(*deluca_chain(kinds), 2, 30.0)
        np.testing.assert_allclose(pm[key][0], ref, rtol=MODES_RTOL)
    # the elbow angle changes the second frequency (by several percent at 90 deg)
    col = np.array(pm["locked"])[:, 1]
    assert col.max() - col.min() > 0.05 * col.max()


def test_control_rows_are_what_step_arm_prints(section):
    c = section.results["two_links"]["control"]
    assert c["simulation"] == "nonlinear" and c["targets_deg"] == TARGETS_DEG
    for kind in ("lqr", "pd"):
        d = c[kind]
        assert set(d["outputs"]) == {"theta_1", "theta_2"}
        assert set(d["links"]) == {"alpha_1", "alpha_2"}
        assert set(d["inputs"]) == {"tau_1", "tau_2"}
        for name, v in d["links"].items():
            assert v["passed"] == (abs(v["max_deflection_deg"]) <= 10.0), name
    argv = ["step", "arm", "--lqr", "--set", "params=deluca", "--set", "zeta=0.02", "--set",
            "J_stator_2=0.01", "--target", "theta_1=30deg", "--target", "theta_2=-20deg",
            "--t-end", str(c["t_end"]), "--dt", str(c["dt"]), "--json"]  # fmt: skip
    cli = _cli_json(argv)
    for name in ("theta_1", "theta_2"):
        for k in ("rise_time", "overshoot_pct", "max_deflection_deg", "peak_voltage"):
            assert c["lqr"]["outputs"][name][k] == pytest.approx(cli["outputs"][name][k],
                                                                 rel=1e-9)  # fmt: skip
    assert c["lqr"]["passed"] == cli["passed"]


def test_2dsfl_fits_are_what_compare_prints(section):
    r = section.results["two_links"]["rig_2dsfl"]
    # the command the report prints, run as it stands (the shipped copy of the log)
    argv = shlex.split(r["command"])
    assert argv[0] == "flexlink" and argv[1] == "compare"
    argv[2] = str(resources.files("flexlink.rig").joinpath("data/2dsfl/lqr_full_10deg.mat"))
    assert argv[3:] == ["arm", "--profile", "2dsfl", "--set", "params=2dsfl", "--closed-loop",
                        "--replay", "linear", "--json"]  # fmt: skip
    cli = _cli_json(argv[1:])
    assert set(r["fit"]) == {"theta_1", "alpha_1", "theta_2", "alpha_2"}
    for k, v in cli["fit"].items():
        assert r["fit"][k] == pytest.approx(v, rel=1e-12)
    assert r["command"].startswith("flexlink compare ") and "--closed-loop" in r["command"]
    assert r["n_samples"] == 51087  # the data README: 51087 samples, 102.17 s
    assert r["duration_s"] == pytest.approx(102.17, abs=0.01)


def test_figures_of_the_section(section):
    figs = {f.fid: f for f in section.figures}
    assert {"fig_arm_pose", "fig_arm_control", "fig_arm_2dsfl"} <= set(figs)
    ctl = figs["fig_arm_control"]
    ylabels = [p.ylabel for p in ctl.panels]
    assert any("θ1" in y for y in ylabels) and any("α2" in y for y in ylabels)
    assert any("τ2" in y for y in ylabels)
    rig = figs["fig_arm_2dsfl"]
    labels = {s.label for p in rig.panels for s in p.series}
    assert any("measured" in lb for lb in labels) and any("arm" in lb for lb in labels)
    assert len(rig.panels) == 4  # theta_1, theta_2, alpha_1, alpha_2


def _frames(svg: str) -> list[list[str]]:
    root = ET.fromstring(svg)
    out = []
    for pl in root.iter(SVG + "polyline"):
        if "fl-anim-link" not in (pl.get("class") or ""):
            continue
        an = pl.find(SVG + "animate")
        assert an is not None and an.get("attributeName") == "points"
        vals = an.get("values").split(";")
        keys = [float(v) for v in an.get("keyTimes").split(";")]
        assert len(keys) == len(vals) and keys[0] == 0.0 and keys[-1] == 1.0
        assert all(b > a for a, b in zip(keys, keys[1:], strict=False))
        out.append(vals)
    return out


def test_animation_frames_differ(section):
    cap, svg = section.animations["anim_arm"]
    assert 'class="fl-anim"' in svg and "http" not in svg.replace(
        "http://www.w3.org/2000/svg", "")  # fmt: skip
    frames = _frames(svg)
    assert len(frames) == 4  # two links, two runs
    n = math.floor(QUICK.arm_t_end / QUICK.arm_frame_dt + 1e-9) + 1
    for vals in frames:
        assert len(vals) == n + 1  # and the held last frame
        assert len(set(vals)) > n // 2  # the arm moves
    # the LQR's and the PD's link 2 are drawn differently
    assert frames[1][n // 2] != frames[3][n // 2]
    assert re.search(r"repeatCount=\"indefinite\"", svg)


def test_drawn_tip_is_the_models_payload_point(section):
    from flexlink.models.registry import load_model
    from flexlink.study.animation import arm_shape
    from flexlink.study.two_links import CONTROL_SETS

    system = load_model("arm", dict(CONTROL_SETS)).system
    tr = section.traces["arm_lqr"]
    for i in (0, len(tr["t"]) // 3, len(tr["t"]) - 1):
        pts = arm_shape(system, tr["x"][i])
        np.testing.assert_allclose(pts[-1][-1], [tr["x_tip"][i], tr["y_tip"][i]], atol=1e-12)
        # link 2 starts where link 1 ends
        np.testing.assert_allclose(pts[1][0], pts[0][-1], atol=1e-12)
