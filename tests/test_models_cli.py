"""``flexlink models`` and ``flexlink modes``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexlink.cli import main


def run(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_models_json_lists_every_bundled_model(capsys):
    rc, out, _ = run(capsys, "models", "--json")
    assert rc == 0
    data = json.loads(out)
    names = [m["name"] for m in data["models"]]
    for n in ("lumped", "beam", "assumed-modes"):
        assert n in names
    for m in data["models"]:
        assert m["description"]
        for p in m["parameters"]:
            assert {"name", "default", "unit", "meaning"} <= set(p)
    beam = next(m for m in data["models"] if m["name"] == "beam")
    params = {p["name"]: p for p in beam["parameters"]}
    assert params["theory"]["choices"] == ["euler-bernoulli", "rayleigh", "timoshenko"]
    assert params["E"]["unit"] == "Pa" and params["E"]["default"] == 180e9


def test_models_table(capsys):
    rc, out, _ = run(capsys, "models")
    assert rc == 0 and "lumped" in out
    # issue 13: the list is short; one model's parameters with `models NAME`
    rc, out, _ = run(capsys, "models", "lumped")
    assert rc == 0 and "payload_mass" in out


def test_modes_json_lumped(capsys, refs):
    rc, out, _ = run(capsys, "modes", "lumped", "--json")
    assert rc == 0
    modes = json.loads(out)["modes"]
    # Appendix I: eigenvalues 0, a complex pair, one real

    ev = np.linalg.eigvals(refs.lumped_AB()[0])
    assert len(modes) == 3
    assert modes[0]["omega_n"] == 0.0
    w = [m["omega_n"] for m in modes]
    assert w == sorted(w)
    pair = next(e for e in ev if e.imag > 0)
    m = modes[1]
    assert m["omega_n"] == pytest.approx(abs(pair)) and m["eigenvalue"][1] > 0
    assert m["zeta"] == pytest.approx(-pair.real / abs(pair))
    real = next(e for e in ev if abs(e.imag) == 0 and abs(e) > 1)
    assert modes[2]["eigenvalue"] == [pytest.approx(real.real), 0.0]
    assert modes[2]["zeta"] == pytest.approx(1.0)


def test_modes_beam_set_and_table(capsys):
    rc, out, _ = run(capsys, "modes", "beam", "--set", "N=4", "--set", "hub=free", "--json")
    assert rc == 0
    modes = json.loads(out)["modes"]
    assert [m["omega_n"] for m in modes[:2]] == [0.0, 0.0]  # rigid-body pair
    assert len(modes) == 2 + 8
    rc, out, _ = run(capsys, "modes", "assumed-modes", "--set", "n_modes=2")
    assert rc == 0 and "omega_n" in out


@pytest.mark.parametrize(
    "argv",
    [
        ["modes", "nosuchmodel", "--json"],
        ["modes", "beam", "--set", "N=-3", "--json"],
        ["modes", "beam", "--set", "theory=bogus"],
        ["modes", "beam", "--set", "N"],
        ["modes", "beam", "--set", "m=0.1", "--set", "rho=7000"],
        ["modes", "lumped", "--zero-tol", "nan"],
    ],
)
def test_bad_input_exits_2(capsys, argv):
    rc, out, err = run(capsys, *argv)
    assert rc == 2
    assert err.startswith("error:") and "Traceback" not in err
    assert out == ""
