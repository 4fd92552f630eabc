"""CLI contract of ``flexlink check`` and ``flexlink linearize``."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import scipy.io
import scipy.sparse as sp

from flexlink.cli import main


def test_linearize_json_shape(capsys):
    assert main(["linearize", "lumped", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["states", "inputs", "outputs", "A", "B", "C", "D"]
    n, m, p = len(out["states"]), len(out["inputs"]), len(out["outputs"])
    assert np.array(out["A"]).shape == (n, n)
    assert np.array(out["B"]).shape == (n, m)
    assert np.array(out["C"]).shape == (p, n)
    assert np.array(out["D"]).shape == (p, m)


def test_linearize_out_npz_and_mat_roundtrip(tmp_path, capsys):
    npz = tmp_path / "m.npz"
    assert main(["linearize", "thesis-rayleigh", "--set", "N=3", "--out", str(npz)]) == 0
    data = np.load(npz, allow_pickle=False)
    assert list(data["states"])[0] == "beam.3.J2.p"
    mat = tmp_path / "m.mat"
    assert main(["linearize", "thesis-rayleigh", "--set", "N=3", "--out", str(mat)]) == 0
    m = scipy.io.loadmat(mat)
    A_mat = m["A"].toarray() if sp.issparse(m["A"]) else m["A"]
    assert np.allclose(A_mat, data["A"])
    capsys.readouterr()


def test_linearize_out_large_model_is_sparse_and_replaced_atomically(tmp_path):
    path = tmp_path / "big.npz"
    path.write_bytes(b"old")
    assert main(["linearize", "thesis-rayleigh", "--set", "N=400", "--out", str(path)]) == 0
    data = np.load(path, allow_pickle=False)
    A = sp.csr_matrix((data["A_data"], data["A_indices"], data["A_indptr"]), shape=data["A_shape"])
    assert A.shape == (803, 803)
    assert [f for f in os.listdir(tmp_path) if f.startswith(".tmp")] == []


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["linearize", "no-such-model"], "unknown model 'no-such-model'"),
        (["linearize", "thesis-rayleigh", "--set", "N=-3"], "parameter 'N' = -3 is out of range"),
        (["linearize", "thesis-rayleigh", "--set", "N=abc"], "must be an integer"),
        (["linearize", "thesis-rayleigh", "--set", "omega_scaling=foo"], "not among the choices"),
        (["linearize", "thesis-rayleigh", "--set", "L=nan"], "not finite"),
        (["linearize", "thesis-rayleigh", "--set", "nope=1"], "unknown parameter 'nope'"),
        (["check", "/nonexistent/model.toml"], "model.toml"),
        (["linearize", "lumped", "--out", "x.txt"], "must end in .npz or .mat"),
    ],
)
def test_bad_input_exits_2_with_one_line_error(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and needle in err
    assert "Traceback" not in err


def test_binary_junk_file_is_a_model_error(tmp_path, capsys):
    junk = tmp_path / "junk.toml"
    junk.write_bytes(bytes(range(256)) * 4)
    assert main(["check", str(junk)]) == 2
    assert "junk.toml" in capsys.readouterr().err


def test_check_prints_causality_and_flags(capsys):
    assert main(["check", "thesis-rayleigh", "--set", "N=2"]) == 0
    out = capsys.readouterr().out
    assert "spurious-ground-stiffness" in out
    assert "merged into state beam.1.C.q[2]: beam.2.C.q[1]" in out
    assert main(["check", "thesis-rayleigh", "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["valid"] and len(js["causality"]) > 10
    assert {d["code"] for d in js["diagnostics"]} >= {"spurious-ground-stiffness", "dc-gain"}
