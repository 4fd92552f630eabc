"""Log import: formats, mapping, units, validation errors naming file, column and row."""

import math

import numpy as np
import pandas as pd
import pytest
import scipy.io

from flexlink.cli import main
from flexlink.errors import DataError
from flexlink.rig.base import Calibration
from flexlink.rig.io import load_log
from flexlink.rig.reference import reference_path


def _df(n=50):
    t = np.arange(n) * 1e-3
    return pd.DataFrame({"t": t, "theta": np.sin(t), "alpha": 0.01 * np.cos(t),
                         "applied_voltage": np.ones(n)})  # fmt: skip


def test_csv_parquet_mat_agree(tmp_path):
    df = _df()
    df.to_csv(tmp_path / "a.csv", index=False)
    df.to_parquet(tmp_path / "a.parquet")
    scipy.io.savemat(tmp_path / "a.mat", {c: df[c].to_numpy() for c in df.columns})
    logs = [load_log(str(tmp_path / f"a.{e}")) for e in ("csv", "parquet", "mat")]
    for lg in logs:
        np.testing.assert_allclose(lg.theta, df["theta"].to_numpy())
        np.testing.assert_allclose(lg.voltage, 1.0)


def test_mat_matrix_mapping_and_units(tmp_path):
    n = 20
    t_ms = np.arange(n) * 1.0
    counts = np.arange(n) * 1024.0
    volts = np.linspace(0.05, 1.7, n)
    scipy.io.savemat(tmp_path / "m.mat", {"data": np.column_stack([t_ms, counts, volts])})
    cal = Calibration(sg_offset=0.05, sg_gain=1 / 16.5)
    lg = load_log(str(tmp_path / "m.mat"),
                  mapping={"t": "data:0", "theta": "data:1", "alpha": "data:2"},
                  units={"t": "ms", "theta": "counts", "alpha": "V"}, calibration=cal)  # fmt: skip
    np.testing.assert_allclose(lg.t, t_ms / 1000)
    np.testing.assert_allclose(lg.theta, counts * 2 * math.pi / 4096)
    np.testing.assert_allclose(lg.alpha, (volts - 0.05) / 16.5)


def test_degrees(tmp_path):
    df = _df()
    df["theta"] = 90.0
    df.to_csv(tmp_path / "d.csv", index=False)
    lg = load_log(str(tmp_path / "d.csv"), units={"theta": "deg"})
    np.testing.assert_allclose(lg.theta, math.pi / 2)


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda d: d.drop(columns=["alpha"]), r"missing column 'alpha'"),
        (
            lambda d: d.assign(t=np.r_[d.t[:10], d.t[9], d.t[11:]]),
            r"column 't', row 11: duplicated",
        ),
        (
            lambda d: d.assign(t=np.r_[d.t[:10], d.t[8], d.t[11:]]),
            r"column 't', row 11: non-monotonic",
        ),
        (
            lambda d: d.assign(theta=np.r_[d.theta[:6], np.nan, d.theta[7:]]),
            r"column 'theta', row 7",
        ),
        (
            lambda d: d.assign(alpha=np.r_[d.alpha[:3], np.inf, d.alpha[4:]]),
            r"column 'alpha', row 4",
        ),
        (
            lambda d: d.assign(t=np.r_[d.t[:30], d.t[30:] * 2 - d.t[29]]),
            r"column 't', row 31: sample rate",
        ),
        (lambda d: d.iloc[:0], r"empty file"),
    ],
)
def test_validation_errors_name_file_column_row(tmp_path, mutate, match):
    p = tmp_path / "bad.csv"
    mutate(_df()).to_csv(p, index=False)
    with pytest.raises(DataError, match=match) as ei:
        load_log(str(p))
    assert "bad.csv" in str(ei.value)
    assert isinstance(ei.value, ValueError)


def test_zero_byte_and_junk_files(tmp_path):
    (tmp_path / "z.csv").write_bytes(b"")
    with pytest.raises(DataError, match="empty file"):
        load_log(str(tmp_path / "z.csv"))
    (tmp_path / "j.parquet").write_bytes(b"\x00\xffjunk")
    with pytest.raises(DataError, match="j.parquet"):
        load_log(str(tmp_path / "j.parquet"))


def test_cli_exits_2_on_bad_log(tmp_path, capsys):
    p = tmp_path / "bad.csv"
    _df().drop(columns=["theta"]).to_csv(p, index=False)
    assert main(["identify", str(p)]) == 2
    assert "error:" in capsys.readouterr().err


def test_reference_logs_load_with_meta():
    lg = load_log(reference_path("lqr"))
    assert len(lg) == 5001 and lg.dt == pytest.approx(1e-3)
    assert lg.meta["seed"] == 2024 and lg.meta["status"] == "completed"
