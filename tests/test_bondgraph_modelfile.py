"""Tests of the TOML model-file format (flexlink.bondgraph.modelfile, flexlink.models.filemodel).

Reference values are hand derivations of each example system, written here as
plain numpy state-space models and compared through python-control.
"""

from __future__ import annotations

import os

import control
import numpy as np
import pytest

from flexlink.bondgraph.expr import ExpressionError
from flexlink.bondgraph.modelfile import ModelFile, load_model_file, parse_model_text
from flexlink.errors import (
    ConnectionError_,
    ModelError,
    ModelFileError,
    ParameterError,
)
from flexlink.models.filemodel import (
    FileModel,
    bundled_file,
    bundled_files,
    file_spec,
    load_file_model,
)
from flexlink.models.registry import load_model

pytest.importorskip("flexlink.bondgraph.equations")


def _sorted_eigs(A):
    return np.sort_complex(np.linalg.eigvals(np.asarray(A, dtype=float)))


def _tf(A, B, C, D, s):
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    return np.asarray(C, float) @ np.linalg.solve(s * np.eye(n) - A, np.asarray(B, float)) + D


def _assert_same_system(lin, A, B, C, D, out_name, in_name, freqs=(0.3, 3.0, 30.0, 300.0)):
    """Same eigenvalues and same transfer function from in_name to out_name (1e-9 rel)."""
    d = lin.dense()
    np.testing.assert_allclose(_sorted_eigs(d.A), _sorted_eigs(A), rtol=1e-9)
    i = lin.inputs.index(in_name)
    o = lin.outputs.index(out_name)
    for w in freqs:
        g1 = _tf(d.A, d.B[:, [i]], d.C[[o], :], d.D[o, i], 1j * w)[0, 0]
        g2 = _tf(A, B, C, D, 1j * w)[0, 0]
        assert abs(g1 - g2) <= 1e-9 * abs(g2), (w, g1, g2)
    # and through python-control, an independent evaluation of our model (with slycot
    # installed python-control evaluates through SLICOT's TB05AD, which agrees with the
    # hand transfer function to about 1.2e-9 relative here: hence 1e-8)
    g_ctrl = complex(np.squeeze(control.ss(d.A, d.B[:, [i]], d.C[[o], :], d.D[[o]][:, [i]])(3j)))
    assert abs(g_ctrl - _tf(A, B, C, D, 3j)[0, 0]) <= 1e-8 * abs(g_ctrl)


# ---------------------------------------------------------------------------
# bundled examples against hand derivations


def test_bundled_files_listed():
    assert {"rlc", "dc_motor", "quarter_car", "capsule_chain"} <= set(bundled_files())


def test_rlc_against_hand_derivation():
    m = load_file_model(bundled_file("rlc"))
    lin = m.linearize()
    R, L, C = 10.0, 0.5, 0.02
    assert lin.states == ["C.q", "L.p"] and lin.inputs == ["V"]
    # hand: x = (q, p): dq/dt = p/L, dp/dt = V - R p/L - q/C ; i = p/L
    A = [[0, 1 / L], [-1 / C, -R / L]]
    B = [[0], [1]]
    _assert_same_system(lin, A, B, [[0, 1 / L]], [[0]], "i", "V")
    _assert_same_system(lin, A, B, [[1 / C, 0]], [[0]], "vC", "V")


@pytest.mark.parametrize("R", [1.0, 10.0, 55.5])
def test_rlc_overrides(R):
    lin = load_file_model(bundled_file("rlc"), {"R": str(R)}).linearize()
    L, C = 0.5, 0.02
    # characteristic polynomial L C s^2 + R C s + 1
    ref = np.sort_complex(np.roots([L * C, R * C, 1.0]))
    np.testing.assert_allclose(_sorted_eigs(lin.dense().A), ref, rtol=1e-9)


def test_dc_motor_against_hand_derivation():
    lin = load_file_model(bundled_file("dc_motor")).linearize()
    Ra, La, kt, Jm, bm, Kg, JL, bL = 2.6, 0.18e-3, 0.00768, 3.87e-7, 1e-6, 70.0, 2.08e-3, 4e-3
    J = JL + Jm * Kg**2  # inertia reflected to the load shaft
    b = bL + bm * Kg**2
    # hand: x = (i, wL): La di/dt = V - Ra i - kt Kg wL ; J dwL/dt = Kg kt i - b wL
    A = [[-Ra / La, -kt * Kg / La], [Kg * kt / J, -b / J]]
    B = [[1 / La], [0]]
    assert len(lin.states) == 2  # the motor inertia is merged into the load's
    _assert_same_system(lin, A, B, [[0, 1]], [[0]], "omega", "V")
    _assert_same_system(lin, A, B, [[1, 0]], [[0]], "current", "V")


def test_quarter_car_against_hand_derivation():
    lin = load_file_model(bundled_file("quarter_car")).linearize()
    ms, mu, ks, bs, kt = 250.0, 35.0, 16000.0, 1000.0, 160000.0
    # hand: x = (zu-zs, zr-zu, vs, vu), input road velocity vr
    A = [
        [0, 0, -1, 1],
        [0, 0, 0, -1],
        [ks / ms, 0, -bs / ms, bs / ms],
        [-ks / mu, kt / mu, bs / mu, -bs / mu],
    ]
    B = [[0], [1], [0], [0]]
    _assert_same_system(lin, A, B, [[0, 0, 1, 0]], [[0]], "body_speed", "vr")
    _assert_same_system(lin, A, B, [[1, 0, 0, 0]], [[0]], "suspension_deflection", "vr")


@pytest.mark.parametrize("N", [1, 3, 8])
def test_capsule_chain_against_hand_derivation(N):
    lin = load_file_model(bundled_file("capsule_chain"), {"N": N}).linearize()
    mtot, k0, c0 = 1.0, 100.0, 0.5
    m, k, c = mtot / N, k0 * N, c0 * N
    assert len(lin.states) == 2 * N
    assert f"beam.{N}.m.p" in lin.states
    # hand: masses m, springs/dampers k, c between neighbours, the first to the wall
    K = np.zeros((N, N))
    for i in range(N):
        K[i, i] += k
        if i + 1 < N:
            K[i, i] += k
            K[i, i + 1] -= k
            K[i + 1, i] -= k
    Cd = K * (c / k)
    M = m * np.eye(N)
    A = np.block([[np.zeros((N, N)), np.eye(N)], [-np.linalg.solve(M, K), -np.linalg.solve(M, Cd)]])
    Bf = np.zeros((2 * N, 1))
    Bf[2 * N - 1, 0] = 1 / m
    Cv = np.zeros((1, 2 * N))
    Cv[0, 2 * N - 1] = 1.0
    _assert_same_system(lin, A, Bf, Cv, [[0]], "tip_speed", "F")


def test_capsule_chain_choice_changes_structure():
    wall = load_file_model(bundled_file("capsule_chain"), {"N": "2"}).linearize()
    shaker = load_file_model(bundled_file("capsule_chain"), {"N": "2", "base": "shaker"})
    lin = shaker.linearize()
    assert "vb" in lin.inputs and "vb" not in wall.inputs
    np.testing.assert_allclose(_sorted_eigs(lin.dense().A), _sorted_eigs(wall.dense().A), rtol=1e-9)


def test_registry_loads_file_path():
    m = load_model(bundled_file("rlc"), {"L": "1.0"})
    assert isinstance(m, FileModel) and m.values["L"] == 1.0
    assert m.linearize().meta["source_file"] == bundled_file("rlc")


def test_file_spec():
    spec = file_spec(bundled_file("capsule_chain"))
    assert spec.name == "capsule_chain"
    assert [p.name for p in spec.parameters][:2] == ["N", "mtot"]
    assert spec.load({"N": "2"}).linearize().A.shape == (4, 4)


def test_model_file_api():
    mf = load_model_file(bundled_file("capsule_chain"), {"N": "4"})
    assert isinstance(mf, ModelFile)
    assert mf.values["N"] == 4 and mf.name == "capsule_chain" and mf.description
    g = mf.build({"N": 2})
    assert len(g.linearize().states) == 4
    assert mf.values["N"] == 4  # build does not change the file object


def test_symbolic_path_of_file_model():
    g = load_model_file(bundled_file("rlc")).build()
    sym = g.symbolic()
    assert sym.states == ["C.q", "L.p"]


# ---------------------------------------------------------------------------
# features

_HEAD = """
format_version = 1
name = "t"
[parameters]
k = { value = 4.0, gt = 0 }
m = 1.0
"""

_OSC = (
    _HEAD
    + """
[[elements]]
name = "j"
kind = "1"
[[elements]]
name = "mass"
kind = "I"
I = "m"
[[elements]]
name = "spring"
kind = "C"
K = "k"
[[bonds]]
from = "j"
to = "mass"
[[bonds]]
from = "j"
to = "spring"
"""
)


def test_minimal_oscillator_and_derived():
    mf = parse_model_text(_OSC, source="osc.toml")
    lin = mf.build().linearize()
    np.testing.assert_allclose(sorted(np.abs(lin.eigenvalues())), [2.0, 2.0], rtol=1e-12)
    text = _OSC.replace('K = "k"', 'K = "k2"') + '[derived]\nk2 = "4*k"\n'
    lin = parse_model_text(text, source="osc.toml").build().linearize()
    np.testing.assert_allclose(sorted(np.abs(lin.eigenvalues())), [4.0, 4.0], rtol=1e-12)


def test_time_function_source():
    text = (
        _OSC
        + """
[[elements]]
name = "push"
kind = "Se"
effort = "2*sin(k*t)"
[[bonds]]
from = "push"
to = "j"
"""
    )
    g = parse_model_text(text, source="osc.toml").build()
    el = g._elements["push"].params["effort"]
    assert callable(el) and el(0.0) == 0.0
    assert el(np.pi / 8) == pytest.approx(2.0)


def test_nested_capsules_and_aliases():
    text = (
        _HEAD
        + """
[capsules.spring]
ports = ["a"]
parameters = { kk = 1.0 }
elements = [{ name = "c", kind = "C", K = "kk" }]
expose = { a = "c" }

[capsules.cell]
ports = ["in", "out"]
parameters = { mm = 1.0, kc = 1.0 }
elements = [
  { name = "f", kind = "0" },
  { name = "v", kind = "1" },
  { name = "I", kind = "I", I = "mm" },
]
instances = [{ name = "s", capsule = "spring", params = { kk = "kc" } }]
bonds = [["f", "s:a"], ["f", "v"], ["v", "I"]]
expose = { in = "f", out = "v" }

[[elements]]
name = "wall"
kind = "Sf"
flow = 0

[[instances]]
name = "ch"
capsule = "cell"
repeat = 3
params = { mm = "m", kc = "k" }

[[bonds]]
from = "wall"
to = "ch.first:in"

[outputs]
x1 = { element = "ch.1.s.c", variable = "q" }
vlast = { element = "ch.last.v", variable = "f" }
"""
    )
    lin = parse_model_text(text, source="nest.toml").build().linearize()
    assert "ch.1.s.c.q" in lin.states and len(lin.states) == 6
    assert {"x1", "vlast"} <= set(lin.outputs)


def test_roles_are_applied_and_checked(tmp_path):
    p = tmp_path / "osc.toml"
    p.write_text(_OSC + '[roles]\nhub_angle = "spring.q"\n')
    lin = load_file_model(p).linearize()
    assert lin.roles["hub_angle"] == "spring.q"
    p.write_text(_OSC + '[roles]\nhub_angle = "nothing"\n')
    with pytest.raises(ModelFileError, match=r"osc.toml:\d+: role 'hub_angle'"):
        load_file_model(p).linearize()


# ---------------------------------------------------------------------------
# bad input: each a ModelError naming the file (and the line where it can)


def _err(text: str, cls=ModelError, match: str | None = None, line: int | None = None):
    with pytest.raises(cls, match=match) as ei:
        parse_model_text(text, source="bad.toml")
    exc = ei.value
    assert isinstance(exc, ModelError) and isinstance(exc, ValueError)
    assert str(exc).startswith("bad.toml"), str(exc)
    assert exc.file == "bad.toml"
    if line is not None:
        assert exc.line == line, str(exc)
    return exc


def _line_of(text: str, needle: str) -> int:
    for i, ln in enumerate(text.splitlines(), 1):
        if needle in ln:
            return i
    raise AssertionError(needle)


def test_empty_and_whitespace():
    _err("", ModelFileError, "empty")
    _err("   \n# only a comment\n", ModelFileError, "empty")


def test_toml_syntax_error_has_line():
    text = _OSC.replace('kind = "I"', 'kind = "I" oops')
    _err(text, ModelFileError, "TOML syntax error", _line_of(text, "oops"))


def test_format_version():
    _err(_OSC.replace("format_version = 1\n", ""), ModelFileError, "missing format_version")
    text = _OSC.replace("format_version = 1", "format_version = 2")
    _err(text, ModelFileError, "unsupported format_version 2", _line_of(text, "format_version"))
    _err(_OSC.replace("format_version = 1", 'format_version = "1"'), ModelFileError, "integer")


def test_unknown_kind_names_element_and_line():
    text = _OSC.replace('kind = "C"', 'kind = "Q"')
    exc = _err(text, ModelFileError, "element 'spring': unknown element kind 'Q'")
    assert exc.line == _line_of(text, 'kind = "Q"')


def test_unknown_element_parameter():
    text = _OSC.replace('K = "k"', 'Kx = "k"')
    _err(
        text, ParameterError, "element 'spring' \\(C\\) has no parameter 'Kx'", _line_of(text, "Kx")
    )


def test_undefined_parameter_in_expression():
    text = _OSC.replace('K = "k"', 'K = "Kx*2"')
    _err(text, ParameterError, "undefined parameter 'Kx'", _line_of(text, "Kx*2"))


def test_malicious_expression():
    text = _OSC.replace('K = "k"', "K = \"__import__('os').system('echo hi')\"")
    _err(text, ExpressionError, "not allowed", _line_of(text, "__import__"))
    text = _OSC.replace('K = "k"', 'K = "k.__class__"')
    _err(text, ExpressionError, "attribute access")


def test_bond_to_unknown_element():
    text = _OSC.replace('to = "spring"', 'to = "sprong"')
    _err(text, ConnectionError_, "unknown element 'sprong'", _line_of(text, "sprong"))


def test_dangling_port_from_engine_has_file():
    text = _OSC + '[[elements]]\nname = "loose"\nkind = "R"\nR = 1.0\n'
    exc = _err(text, ConnectionError_, "loose")
    assert exc.line == _line_of(text, 'name = "loose"')


def test_doubly_connected_port():
    text = _OSC + '[[bonds]]\nfrom = "j"\nto = "spring"\n'
    _err(text, ConnectionError_, "bonded twice")


def test_duplicate_element():
    text = _OSC + '[[elements]]\nname = "mass"\nkind = "R"\nR = 1.0\n'
    _err(text, ModelFileError, "duplicate element name 'mass'")


@pytest.mark.parametrize(
    "param, match",
    [
        ("k = { value = nan }", "not finite|finite"),
        ("k = { value = inf }", "finite"),
        ('k = { value = "x" , type = "number" }', "numeric value"),
        ("k = { value = true }", "numeric value"),
        ("k = { value = -1.0, gt = 0 }", "out of range"),
        ('k = { value = 2.5, type = "integer" }', "integer"),
        ('k = { value = 1, type = "float" }', "type must be"),
        ('k = { value = "a", type = "choice", choices = ["b"] }', "not among the choices"),
        ('k = { value = "a", type = "choice" }', "choices"),
        ('k = { unit = "m" }', "no value"),
        ('k = { value = 1, colour = "red" }', "unknown key 'colour'"),
        ("sqrt = 1.0", "reserved"),
        ('k = { value = 1, min = "0" }', "finite number"),
    ],
)
def test_bad_parameters(param, match):
    text = _OSC.replace("k = { value = 4.0, gt = 0 }", param)
    exc = _err(text, ParameterError, match)
    assert exc.line == _line_of(text, param.split(" ")[0] + " =")


def test_nan_inf_element_values():
    _err(_OSC.replace('K = "k"', "K = nan"), ParameterError, "not finite")
    _err(_OSC.replace('K = "k"', "K = -inf"), ParameterError, "not finite")
    _err(_OSC.replace('K = "k"', 'K = "1e308*10"'), ExpressionError, "non-finite")
    _err(_OSC.replace('K = "k"', "K = true"), ModelFileError, "boolean")
    _err(_OSC.replace('K = "k"', "K = [1, 2]"), ModelFileError, "number or an expression")


def test_out_of_range_override_names_file():
    with pytest.raises(ParameterError, match=r"capsule_chain.toml: parameter 'N' = -3 is out"):
        load_model_file(bundled_file("capsule_chain"), {"N": "-3"})
    with pytest.raises(ParameterError, match="not among the choices"):
        load_model_file(bundled_file("capsule_chain"), {"base": "moon"})
    with pytest.raises(ParameterError, match="must be an integer"):
        load_model_file(bundled_file("capsule_chain"), {"N": "2.5"})
    with pytest.raises(ParameterError, match="unknown parameter 'Q'"):
        load_model_file(bundled_file("capsule_chain"), {"Q": "1"})
    with pytest.raises(ParameterError, match="not finite"):
        load_model_file(bundled_file("rlc"), {"R": "nan"})


def test_repeat_must_be_positive_integer():
    text = open(bundled_file("capsule_chain")).read()
    for rep, match in (('"N - 10"', "integer >= 1"), ('"N/2"', "integer >= 1"), ("0", "between")):
        bad = text.replace('repeat = "N"', f"repeat = {rep}")
        _err(bad, ParameterError, match, _line_of(bad, "repeat ="))


def test_choice_parameter_in_expression_rejected():
    text = _OSC.replace(
        "m = 1.0", 'm = 1.0\nhub = { value = "a", type = "choice", choices = ["a"] }'
    )
    text = text.replace('I = "m"', 'I = "hub*2"')
    _err(text, ParameterError, "choice parameter 'hub'")


def test_when_must_name_choice():
    text = _OSC.replace('kind = "I"\n', 'kind = "I"\nwhen = { k = "x" }\n')
    _err(text, ParameterError, "choice parameter")


def test_misplaced_top_level_key_hint():
    text = _OSC + 'bonds = [["j", "mass"]]\n'
    _err(text, ModelFileError, "belongs to")


def test_unknown_top_level_key():
    _err(_OSC + "[elemnts]\n", ModelFileError, "unknown top-level key 'elemnts'")


def test_capsule_errors():
    base = (
        _HEAD
        + """
[capsules.c]
ports = ["a"]
elements = [{ name = "x", kind = "C", K = "k" }]
expose = { a = "x" }
[[elements]]
name = "j"
kind = "1"
[[instances]]
name = "i1"
capsule = "c"
[[bonds]]
from = "j"
to = "i1:a"
"""
    )
    parse_model_text(base, source="bad.toml")  # valid, with a dangling-free 1-junction
    _err(base.replace('capsule = "c"', 'capsule = "nope"'), ModelFileError, "unknown capsule")
    _err(base.replace('to = "i1:a"', 'to = "i1:z"'), ConnectionError_, "no port 'z'")
    _err(base.replace('to = "i1:a"', 'to = "i1"'), ConnectionError_, "must name a port")
    _err(base.replace('expose = { a = "x" }', "expose = {}"), ConnectionError_, "not exposed")
    _err(base.replace('K = "k"', 'K = "kk"'), ParameterError, "undefined parameter 'kk'")
    rec = base.replace(
        'elements = [{ name = "x", kind = "C", K = "k" }]',
        'elements = [{ name = "x", kind = "C", K = "k" }]\ninstances = [{ name = "me", capsule = "c" }]',
    )
    _err(rec, ModelFileError, "contains itself")


def test_too_many_elements_refused():
    text = open(bundled_file("capsule_chain")).read()
    with pytest.raises(ModelError, match="limit"):
        parse_model_text(text, source="x.toml", overrides={"N": 4000}, max_elements=1000)
    with pytest.raises(ModelFileError, match="limit"):
        parse_model_text(text, source="x.toml", overrides={"N": 500}, max_elements=1000)


def test_missing_file_and_directory_and_binary(tmp_path):
    with pytest.raises(ModelFileError, match="no such model file") as ei:
        load_model_file(tmp_path / "nope.toml")
    assert str(tmp_path / "nope.toml") in str(ei.value)
    with pytest.raises(ModelFileError, match="directory"):
        load_model_file(tmp_path)
    p = tmp_path / "junk.toml"
    p.write_bytes(b"format_version = 1\n\xff\xfe\x00\x81binary")
    with pytest.raises(ModelFileError, match="UTF-8") as ei:
        load_model_file(p)
    assert ei.value.line == 2
    p.write_bytes(b"\x00\x01\x02")
    with pytest.raises(ModelFileError):
        load_model_file(p)
    p.write_bytes(b"")
    with pytest.raises(ModelFileError, match="empty"):
        load_model_file(p)


def test_registry_unknown_and_missing(tmp_path):
    from flexlink.errors import UnknownModelError

    with pytest.raises(UnknownModelError):
        load_model("no-such-model")
    with pytest.raises(ModelFileError):
        load_model(str(tmp_path / "missing.toml"))


def test_failed_load_leaves_no_state(tmp_path):
    mf = load_model_file(bundled_file("rlc"))
    before = dict(mf.values)
    with pytest.raises(ParameterError):
        mf.build({"R": -1.0})
    assert mf.values == before
    with pytest.raises(ParameterError):
        FileModel(mf, {"R": "x"})
    assert mf.values == before
    assert os.listdir(tmp_path) == []
