"""The engine's large-graph machinery against independent references.

Natural name order against the tuple of text and integer parts, the garbage
collector's state after :func:`no_gc`, SCAP on a two-stage (I, C, R) chain against the
causality worked out by hand, and the element reported when several are faulty (the
first in name order, as when every element is written one by one).
"""

from __future__ import annotations

import gc
import random
import re

import pytest

from flexlink.bondgraph import BondGraph, Capsule, Input
from flexlink.bondgraph.flat import natural_key, no_gc
from flexlink.errors import ModelError


def _tuple_key(name: str) -> tuple:
    """The natural key as text and integer parts (the reference ordering)."""
    parts: list = re.split(r"(\d+)", name)
    parts[1::2] = map(int, parts[1::2])
    return tuple(parts)


def test_natural_key_orders_like_text_and_integer_parts():
    rnd = random.Random(7)
    alphabet = "ab.:_-+09" + "1"
    for _ in range(3000):
        names = ["".join(rnd.choice(alphabet) for _ in range(rnd.randint(0, 9))) for _ in range(7)]
        assert sorted(names, key=natural_key) == sorted(names, key=_tuple_key)
    assert sorted(["st.10.C", "st.9.C", "st.9", "st.09.b"], key=natural_key) == [
        "st.9",
        "st.9.C",
        "st.09.b",
        "st.10.C",
    ]


def _icr_chain(n: int) -> BondGraph:
    stage = Capsule("stage", ports=("a", "b"), params={"I": 1.0, "C": 1.0, "R": 0.1})
    for kind, name, kw in [("1", "s", {}), ("I", "I", {"I": "I"}), ("R", "R", {"R": "R"})]:
        stage.add(kind, name, **kw)
    stage.add("0", "p")
    stage.add("C", "C", C="C")
    for a, b in [("s", "I"), ("s", "R"), ("s", "p"), ("p", "C")]:
        stage.bond(a, b)
    stage.expose("a", "s")
    stage.expose("b", "p")
    g = BondGraph(f"icr{n}")
    g.add("Se", "u", effort=Input("u"))
    names = g.chain(stage, "st", n, link=("b", "a"))
    g.bond("u", f"{names[0]}:a")
    g.add("R", "load", R=1.0)
    g.bond(f"{names[-1]}:b", "load")
    return g


def test_flat_names_are_in_natural_order():
    flat = _icr_chain(12).flatten()
    assert flat.names == sorted(flat.elements, key=_tuple_key)
    assert [el.name for el in flat.in_order()] == flat.names
    assert flat.names.index("st.9.s") < flat.names.index("st.10.C")


def test_scap_on_two_stage_chain_matches_hand_assignment():
    # By hand: the source sets the effort into st.1.s. In name order st.1.C takes
    # integral causality (it sets the effort of st.1.p, which then sets the effort
    # on its other bonds); st.1.I takes integral causality (st.1.s sets its effort,
    # so st.1.s's flow is imposed by st.1.I and st.1.R must set its own effort);
    # the same in stage 2, and st.2.p sets the effort of the load (conductance).
    caus = _icr_chain(2).causality()
    rows = {(r["from"], r["to"]): r["effort_set_by"] for r in caus.table()}
    assert rows == {
        ("u", "st.1.s"): "u",
        ("st.1.s", "st.1.I"): "st.1.s",
        ("st.1.s", "st.1.R"): "st.1.R",
        ("st.1.s", "st.1.p"): "st.1.p",
        ("st.1.p", "st.1.C"): "st.1.C",
        ("st.1.p", "st.2.s"): "st.1.p",
        ("st.2.s", "st.2.I"): "st.2.s",
        ("st.2.s", "st.2.R"): "st.2.R",
        ("st.2.s", "st.2.p"): "st.2.p",
        ("st.2.p", "st.2.C"): "st.2.C",
        ("st.2.p", "load"): "st.2.p",
    }
    assert caus.derivative == []
    assert sorted(caus.integral) == [("st.1.C", ""), ("st.1.I", ""), ("st.2.C", ""), ("st.2.I", "")]


def _two_faults(c_name: str, tf_name: str) -> BondGraph:
    """A zero capacitance and a transformer of modulus 0: both are faulty."""
    g = BondGraph("faults")
    g.add("Se", "u", effort=Input("u"))
    g.add("1", "j")
    g.add("C", c_name, C=0.0)
    g.add("TF", tf_name, n=0.0)
    g.add("I", "m", I=1.0)
    for a, b in [("u", "j"), ("j", c_name), ("j", f"{tf_name}:1"), (f"{tf_name}:2", "m")]:
        g.bond(a, b)
    return g


@pytest.mark.parametrize(
    ("c_name", "tf_name", "expected"),
    [("a", "b", "element 'a': C = 0"), ("b", "a", "transformer 'a' has modulus 0")],
)
def test_first_faulty_element_in_name_order_is_reported(c_name, tf_name, expected):
    with pytest.raises(ModelError, match=expected):
        _two_faults(c_name, tf_name).linearize()


def test_no_gc_moves_what_it_made_to_the_oldest_generation():
    was = gc.isenabled()
    gc.enable()
    try:
        with no_gc():
            keep = [[i] for i in range(20000)]  # tracked containers
            assert not gc.isenabled()
        assert gc.isenabled()
        # not left in the young generation, for its next collection to walk them all
        oldest = {id(o) for o in gc.get_objects(generation=2)}
        assert id(keep) in oldest and id(keep[-1]) in oldest
    finally:
        if not was:
            gc.disable()
