"""flexlink import: every layout written here by the tests, the real 2DSFL files, hostile files.

References: the synthetic files hold values the tests chose (sin, ramps); the 2DSFL mapping is
checked against the lab's scope buffers data_th11..data_th22 (degrees), read independently
with scipy.io here.
"""

import json
import math
import os
import pathlib

import h5py
import numpy as np
import pandas as pd
import pytest
import scipy.io

from flexlink.cli import main
from flexlink.errors import DataError
from flexlink.rig.importer import import_sources
from flexlink.rig.io import load_log
from flexlink.rig.profile import load_profile
from flexlink.rig.reference import reference_dir

PKG_2DSFL = pathlib.Path(reference_dir()) / "2dsfl"
LQR = str(PKG_2DSFL / "lqr_full_10deg.mat")
X2 = str(PKG_2DSFL / "X2_meas.mat")


def shared_2dsfl() -> pathlib.Path | None:
    """The lab data folder ../shared/data/2dsfl next to the repository (or a parent)."""
    env = os.environ.get("FLEXLINK_2DSFL_DIR")
    if env:
        return pathlib.Path(env)
    here = pathlib.Path(__file__).resolve().parent
    for p in [here, *here.parents]:
        c = p / "shared" / "data" / "2dsfl"
        if (c / "lqr_full_10deg.mat").exists():
            return c
    return None


def _t(n=200, dt=0.002):
    return np.arange(n) * dt


# ---------------------------------------------------------------- layouts


def test_structure_with_time(tmp_path):
    t = _t()
    vals = np.column_stack([np.sin(t), 0.01 * np.cos(t)])
    swt = {"time": t[:, None], "signals": {"values": vals, "dimensions": 2}, "blockName": "m/Scope"}
    scipy.io.savemat(tmp_path / "s.mat", {"scope": swt})
    r = import_sources([str(tmp_path / "s.mat")], mapping={"theta": "scope:0", "alpha": "scope:1"})
    np.testing.assert_allclose(r.columns["t"], t)
    np.testing.assert_allclose(r.columns["theta"], np.sin(t))
    assert r.info["t"].source == "s.mat/scope.time"  # found without --map


def test_simulink_array_wide_to_file_and_tout(tmp_path):
    t = _t()
    # To File: a (1+m) x N matrix [t; y]
    scipy.io.savemat(tmp_path / "a.mat", {"ans": np.vstack([t, 2 * t, -t])})
    r = import_sources([str(tmp_path / "a.mat")], mapping={"theta": "ans:1", "alpha": "ans:2"})
    np.testing.assert_allclose(r.columns["t"], t)
    np.testing.assert_allclose(r.columns["alpha"], -t)
    # tout + plain vectors: time recognised by name
    scipy.io.savemat(tmp_path / "b.mat", {"tout": t, "theta": np.cos(t), "alpha": 0 * t})
    r = import_sources([str(tmp_path / "b.mat")])
    assert r.info["t"].source == "b.mat/tout"


def test_t_ref_meas_matrix_in_degrees(tmp_path):
    t = _t()
    m = np.column_stack([t, np.full_like(t, 10.0), 10 * (1 - np.exp(-t))])
    scipy.io.savemat(tmp_path / "m.mat", {"data_th": m, "data_al": np.column_stack([t, 0 * t, t])})
    r = import_sources([str(tmp_path / "m.mat")],
                       mapping={"reference": "data_th:1", "theta": "data_th:2", "alpha": "data_al:2"},
                       units={"reference": "deg", "theta": "deg", "alpha": "deg"})  # fmt: skip
    np.testing.assert_allclose(r.columns["reference"], math.radians(10.0))
    np.testing.assert_allclose(r.columns["alpha"], np.radians(t))
    assert r.summary()["columns"]["theta"] == {"source": "m.mat/data_th:2", "unit": "deg"}


def test_v73_hdf5_mat(tmp_path):
    t = _t()
    p = tmp_path / "v73.mat"
    with h5py.File(p, "w", userblock_size=512) as f:  # MATLAB writes a 512-byte header
        # MATLAB stores column-major: an N x 3 matrix appears as 3 x N
        f.create_dataset("log", data=np.vstack([t, np.sin(t), np.cos(t)]))
        g = f.create_group("scope")
        g.create_dataset("time", data=t[None, :])
        s = g.create_group("signals")
        s.create_dataset("values", data=np.vstack([np.sin(t), 0.5 * np.sin(t)]))
    with open(p, "r+b") as fh:
        fh.write(b"MATLAB 7.3 MAT-file, written by the test".ljust(116))
    r = import_sources([str(p)], mapping={"theta": "log:1", "alpha": "scope:1"})
    np.testing.assert_allclose(r.columns["theta"], np.sin(t))
    np.testing.assert_allclose(r.columns["alpha"], 0.5 * np.sin(t))


def test_hash_commented_text_with_units_line(tmp_path):
    p = tmp_path / "run.txt"
    p.write_text(
        "# Quanser run 12\n# operator: A. N. Other\n%% another comment style\n"
        "time\ttheta\talpha\n s\tdeg\tdeg\n"
        + "".join(f"{0.002 * i}\t{i * 0.5}\t{0.1 * (-1) ** i}\n" for i in range(50))
    )
    r = import_sources([str(p)])
    np.testing.assert_allclose(r.columns["theta"][:3], np.radians([0, 0.5, 1.0]))
    assert r.info["theta"].unit == "deg"  # from the units line
    p2 = tmp_path / "semi.csv"
    p2.write_text("% exported\nt;theta;alpha\n0;1;0\n0.1;2;0\n0.2;3;0\n")
    np.testing.assert_allclose(import_sources([str(p2)]).columns["theta"], [1, 2, 3])


def test_quanser_multi_file_set_with_rfl_profile(tmp_path):
    t = _t()
    for name, v in (("theta", 30 * np.sin(t)), ("alpha", np.cos(t)), ("vm", 2 + 0 * t)):
        scipy.io.savemat(tmp_path / f"{name}.mat", {"ans": np.vstack([t, v])})
    files = [str(tmp_path / f"{n}.mat") for n in ("theta", "alpha", "vm")]
    r = import_sources(files, profile="rfl")
    np.testing.assert_allclose(r.columns["theta"], np.radians(30 * np.sin(t)))
    np.testing.assert_allclose(r.columns["applied_voltage"], 2.0)
    assert r.meta["rig_metadata"]["input_kind"] == "voltage"
    # the same set without a profile: 'ans' is in every file, so it must be qualified
    with pytest.raises(DataError, match="several files"):
        import_sources(files, mapping={"theta": "ans:1"})
    r = import_sources(files, mapping={"theta": "theta/ans:1", "alpha": "alpha/ans:1"})
    assert r.rows == len(t)


def test_parquet_roundtrip_keeps_meta(tmp_path, capsys):
    out = tmp_path / "lab.parquet"
    assert main(["import", LQR, "--profile", "2dsfl", "--out", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert set(s) == {"rows", "columns", "t_start", "t_end", "dt"}
    assert s["rows"] == 51087 and s["dt"] == pytest.approx(0.002)
    assert all(set(v) == {"source", "unit"} for v in s["columns"].values())
    log = load_log(str(out))
    assert log.meta["controller"]["stages"][0]["K"][0] == pytest.approx(15.8113883)
    csv = tmp_path / "lab.csv"
    assert main(["import", LQR, "--profile", "2dsfl", "--out", str(csv)]) == 0
    text = capsys.readouterr().out
    assert "theta_2     <- lqr_full_10deg.mat/stage2_X2_sim:0" in text
    np.testing.assert_allclose(load_log(str(csv)).columns["theta_2"], log.columns["theta_2"])


# ---------------------------------------------------------------- the 2DSFL files


def test_2dsfl_profile_matches_the_scope_buffers():
    """Every mapped struct column equals the lab's [t, ref, meas] scope buffer (degrees)."""
    raw = scipy.io.loadmat(LQR, squeeze_me=True)
    log = load_log(LQR, profile="2dsfl")
    i0 = int(np.searchsorted(log.t, raw["data_th11"][0, 0] - 1e-9))
    pairs = {"theta_1": ("data_th11", 2), "reference_1": ("data_th11", 1),
             "alpha_1": ("data_th12", 2), "theta_2": ("data_th21", 2),
             "reference_2": ("data_th21", 1), "alpha_2": ("data_th22", 2)}  # fmt: skip
    for col, (buf, j) in pairs.items():
        b = raw[buf]
        np.testing.assert_allclose(log.t[i0 : i0 + len(b)], b[:, 0], atol=1e-9)
        np.testing.assert_allclose(np.degrees(log.columns[col][i0 : i0 + len(b)]), b[:, j],
                                   atol=1e-9, err_msg=col)  # fmt: skip
    assert log.joints == [1, 2] and len(log) == 51087
    assert log.meta["parameters"]["Ks1"] == pytest.approx(39.957, rel=1e-4)


def test_2dsfl_workspace_dump_lists_every_variable(tmp_path, capsys):
    assert main(["import", LQR, "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()
    for name in ("stage1_X1_meas (Structure With Time)", "stage2_X2_sim", "data_th11 10000×3",
                 "K1 4", "A1 4×4"):  # fmt: skip
        assert name in err


def test_x2_meas_is_a_setpoint_not_empty(tmp_path, capsys):
    assert main(["import", X2, "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert "empty" not in err and "column(s) 1, 2, 3 all zero" in err
    assert (
        main(["import", X2, "--profile", "2dsfl", "--out", str(tmp_path / "x.csv"), "--json"]) == 0
    )
    s = json.loads(capsys.readouterr().out)
    assert set(s["columns"]) == {"t", "reference_2"} and s["rows"] == 51087
    ref = pd.read_csv(tmp_path / "x.csv", comment="#")["reference_2"]
    assert ref.abs().max() == pytest.approx(math.radians(10.0), rel=1e-6)


def test_mismatched_time_bases_need_resample():
    with pytest.raises(DataError, match=r"current_1 .*10000 samples.*--resample"):
        import_sources([LQR], profile="2dsfl", mapping={"current_1": "data_Im1:2"})
    r = import_sources([LQR], profile="2dsfl", mapping={"current_1": "data_Im1:2"},
                       resample="linear")  # fmt: skip
    raw = scipy.io.loadmat(LQR, squeeze_me=True)["data_Im1"]
    assert r.rows == 10000
    np.testing.assert_allclose(r.columns["current_1"], raw[:, 2], atol=1e-12)


def test_four_element_vector_is_not_a_signal():
    with pytest.raises(DataError, match=r"theta_1 \(lqr_full_10deg.mat/K1, 4 samples"):
        import_sources([LQR], profile="2dsfl", mapping={"theta_1": "K1"})


@pytest.mark.skipif(shared_2dsfl() is None,
                    reason="../shared/data/2dsfl (the lab's data folder) is not next to this "
                    "repository; the packaged copy is tested instead")  # fmt: skip
def test_packaged_copy_equals_the_shared_lab_files():
    d = shared_2dsfl()
    for name in ("lqr_full_10deg.mat", "X2_meas.mat", "LICENSE"):
        assert (d / name).read_bytes() == (PKG_2DSFL / name).read_bytes()
    a = load_log(str(d / "lqr_full_10deg.mat"), profile="2dsfl")
    assert a.joints == [1, 2]


def test_licence_notice_ships_with_the_data():
    assert "aa4cc" in (PKG_2DSFL / "LICENSE").read_text()
    assert "MIT" in (PKG_2DSFL / "LICENSE").read_text()


# ---------------------------------------------------------------- hostile files


def test_truncated_mat_exits_2_naming_the_file(tmp_path, capsys):
    data = pathlib.Path(LQR).read_bytes()
    p = tmp_path / "cut.mat"
    p.write_bytes(data[: len(data) // 3])
    assert main(["import", str(p), "--profile", "2dsfl", "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert "cut.mat" in err and "Traceback" not in err
    assert not (tmp_path / "o.csv").exists()
    q = tmp_path / "v73cut.mat"
    with h5py.File(q, "w") as f:
        f.create_dataset("x", data=np.arange(1000.0))
    q.write_bytes(q.read_bytes()[:300])
    assert main(["import", str(q), "--out", str(tmp_path / "o.csv")]) == 2
    assert "v73cut.mat" in capsys.readouterr().err


def test_wrong_shapes(tmp_path):
    scipy.io.savemat(
        tmp_path / "w.mat", {"t": _t(), "cube": np.zeros((3, 4, 5)), "theta": np.zeros(7)}
    )
    with pytest.raises(DataError, match=r"theta \(w.mat/theta, 7 samples"):
        import_sources([str(tmp_path / "w.mat")])


def test_nan_run_named_with_rows(tmp_path):
    t = _t()
    th = np.sin(t)
    th[100:150] = np.nan
    pd.DataFrame({"t": t, "theta": th, "alpha": 0 * t}).to_csv(tmp_path / "n.csv", index=False)
    with pytest.raises(DataError, match=r"n.csv: column 'theta', rows 101–150: 50 value\(s\) NaN"):
        load_log(str(tmp_path / "n.csv"))


def test_non_monotonic_time(tmp_path):
    t = _t()
    t[120] = t[10]
    pd.DataFrame({"t": t, "theta": t, "alpha": t}).to_csv(tmp_path / "b.csv", index=False)
    with pytest.raises(DataError, match=r"column 't', row 121: non-monotonic"):
        load_log(str(tmp_path / "b.csv"))


def test_text_junk_cell_names_line(tmp_path):
    p = tmp_path / "j.csv"
    p.write_text("# header\nt,theta,alpha\n0,0,0\n0.1,oops,0\n0.2,0,0\n")
    with pytest.raises(DataError, match=r"j.csv: line 4, column 'theta': not a number \('oops'\)"):
        load_log(str(p))


def test_ten_million_rows_import_in_bounded_memory(tmp_path):
    """10^7 rows import correctly; numpy's peak allocation stays a few copies of the data."""
    import tracemalloc

    n = 10_000_000
    p = tmp_path / "big.mat"
    t = np.arange(n) * 1e-4
    scipy.io.savemat(p, {"t": t, "theta": np.zeros(n), "alpha": np.zeros(n)})
    del t
    data = 3 * n * 8
    tracemalloc.start()
    r = import_sources([str(p)])
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert r.rows == n and r.columns["t"][-1] == pytest.approx((n - 1) * 1e-4)
    assert peak < 6 * data, f"peak {peak / 1e6:.0f} MB for {data / 1e6:.0f} MB of data"


def test_profile_errors_name_the_key(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("format_version = 1\n[rig]\ninput_kind = 'hydraulic'\n")
    with pytest.raises(DataError, match=r"bad.toml: \[rig\] input_kind"):
        load_profile(str(p))
    p.write_text("format_version = 2\n")
    with pytest.raises(DataError, match="format_version must be 1"):
        load_profile(str(p))
    p.write_text("format_version = 1\ncolumns = 3\n")
    with pytest.raises(DataError, match="'columns' must be a table"):
        load_profile(str(p))
    with pytest.raises(DataError, match="unknown profile 'nope'"):
        load_profile("nope")


def test_out_checked_before_reading(tmp_path, capsys):
    assert main(["import", LQR, "--profile", "2dsfl", "--out", str(tmp_path / "x.xlsx")]) == 2
    assert "use one of .parquet, .csv" in capsys.readouterr().err
    assert main(["import", LQR, "--out", "/nonexistent-dir/x.csv"]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_data_command_lists_shipped_logs(capsys):
    assert main(["data", "--json"]) == 0
    items = {i["name"]: i for i in json.loads(capsys.readouterr().out)}
    assert {"lqr", "free_vibration", "2dsfl", "rfl"} <= set(items)
    assert os.path.exists(items["2dsfl"]["path"])
    assert main(["data", "--path", "lqr"]) == 0
    assert os.path.isdir(capsys.readouterr().out.strip())


def test_docs_rig_layout_examples_run(capsys):
    """The import examples of docs/rig.md run and print what their comments say."""
    import re

    doc = (pathlib.Path(__file__).resolve().parents[1] / "docs" / "rig.md").read_text()
    block = doc.split("Each layout, runnable")[1].split("```python\n", 1)[1].split("```", 1)[0]
    expected = [m.group(1).strip() for m in re.finditer(r"^print\(.*\)\s+# (.*)$", block, re.M)]
    exec(compile(block, "docs/rig.md", "exec"), {})
    got = capsys.readouterr().out.strip().splitlines()
    assert got == expected
