"""Fuzzed model files raise only ModelError (never another exception type)."""

from __future__ import annotations

import tomllib

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexlink.bondgraph.modelfile import parse_model_bytes, parse_model_text
from flexlink.errors import ModelError
from flexlink.models.filemodel import bundled_file, bundled_files

_FUZZ = settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

_VALID = {name: open(path, encoding="utf-8").read() for name, path in bundled_files().items()}


def _load_only_model_error(load) -> None:
    try:
        mf = load()
    except ModelError as exc:
        assert "internal error" not in str(exc)
        return
    # a file that loads must also linearise or fail with a ModelError
    try:
        mf.build().linearize()
    except ModelError:
        pass


@_FUZZ
@given(st.binary(max_size=400))
def test_random_bytes(data):
    _load_only_model_error(lambda: parse_model_bytes(data, "fuzz.toml"))


@_FUZZ
@given(
    st.sampled_from(sorted(_VALID)),
    st.lists(
        st.tuples(st.integers(0, 10_000), st.integers(0, 12), st.text(max_size=8)),
        min_size=1,
        max_size=4,
    ),
)
def test_mutated_valid_files(name, edits):
    text = _VALID[name]
    for pos, cut, ins in edits:
        pos %= len(text) + 1
        text = text[:pos] + ins + text[pos + cut :]
    _load_only_model_error(lambda: parse_model_text(text, "fuzz.toml", max_elements=5000))


_TOKENS = [
    "format_version = 1\n",
    "format_version = 2\n",
    "[parameters]\n",
    'N = { value = 3, type = "integer", min = 1 }\n',
    "k = 1e3\n",
    "k = nan\n",
    "[[elements]]\n",
    'name = "j"\n',
    'name = "x"\n',
    'kind = "1"\n',
    'kind = "C"\n',
    'kind = "I"\n',
    'kind = "Se"\n',
    'kind = "CF"\n',
    'K = "k*2"\n',
    'K = [[1, 0], [0, "k"]]\n',
    "I = 0.5\n",
    'effort = { input = "V" }\n',
    'effort = "sin(t)"\n',
    "[[bonds]]\n",
    'from = "j"\n',
    'to = "x"\n',
    'to = "x:2"\n',
    "[capsules.c]\n",
    'ports = ["a", "b"]\n',
    'expose = { a = "j", b = "x" }\n',
    "[[instances]]\n",
    'capsule = "c"\n',
    'repeat = "N"\n',
    'link = ["b", "a"]\n',
    "[outputs]\n",
    'y = { element = "x", variable = "q" }\n',
    "[roles]\n",
]


@_FUZZ
@given(st.lists(st.sampled_from(_TOKENS), max_size=25))
def test_random_token_files(tokens):
    text = "".join(tokens)
    _load_only_model_error(lambda: parse_model_text(text, "fuzz.toml", max_elements=5000))


_scalars = st.one_of(
    st.integers(-5, 5),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.sampled_from(["j", "x", "C", "1", "k", "N", "x:1", "2*k", "input", "", "nope"]),
)
_values = st.recursive(
    _scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=3),
        st.dictionaries(
            st.sampled_from(
                [
                    "name",
                    "kind",
                    "K",
                    "I",
                    "value",
                    "type",
                    "from",
                    "to",
                    "input",
                    "ports",
                    "capsule",
                    "repeat",
                    "link",
                    "params",
                    "expose",
                    "choices",
                    "min",
                    "when",
                ]
            ),
            inner,
            max_size=4,
        ),
    ),
    max_leaves=12,
)


@_FUZZ
@given(
    st.dictionaries(
        st.sampled_from(
            [
                "format_version",
                "name",
                "parameters",
                "derived",
                "elements",
                "bonds",
                "capsules",
                "instances",
                "outputs",
                "roles",
                "other",
            ]
        ),
        _values,
        max_size=6,
    )
)
def test_random_structures(doc):
    doc = dict(doc)
    doc.setdefault("format_version", 1)
    text = _dumps(doc)
    try:
        tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return
    _load_only_model_error(lambda: parse_model_text(text, "fuzz.toml", max_elements=5000))


def _dumps(doc: dict) -> str:
    """Minimal TOML writer (inline tables) for the structure fuzz."""

    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        if isinstance(v, float):
            if v != v:
                return "nan"
            if v in (float("inf"), float("-inf")):
                return "inf" if v > 0 else "-inf"
            return repr(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"

    return "".join(f"{k} = {val(v)}\n" for k, v in doc.items())


def test_valid_files_still_load():
    for name in _VALID:
        parse_model_text(_VALID[name], bundled_file(name)).build().linearize()
