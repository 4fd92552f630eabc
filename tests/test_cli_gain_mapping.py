"""--design FILE --map-gains thesis: Sections 5.2-5.3's transfer of single-element gains."""

from __future__ import annotations

import json

import numpy as np

from flexlink.cli import main


def test_single_element_gains_mapped_onto_seven_elements(tmp_path, capsys):
    assert main(["design", "thesis-rayleigh", "--set", "N=1", "--lqr", "--Q",
                 "diag(1,1,1,2.5,0.001)", "--R", "1", "--json"]) == 0  # fmt: skip
    d1 = json.loads(capsys.readouterr().out)
    path = tmp_path / "n1.json"
    path.write_text(json.dumps(d1))
    K1 = dict(zip(d1["states"], d1["K"][0], strict=True))
    # without the mapping the state mismatch is an error naming the states
    assert main(["step", "thesis-rayleigh", "--set", "N=7", "--design", str(path)]) == 2
    assert "beam.1.J2.p" in capsys.readouterr().err
    assert main(["design", "thesis-rayleigh", "--set", "N=7", "--design", str(path),
                 "--map-gains", "thesis", "--json"]) == 0  # fmt: skip
    d7 = json.loads(capsys.readouterr().out)
    K7 = dict(zip(d7["states"], d7["K"][0], strict=True))
    # hub, flux and hub momentum gains unchanged; the port-2 rotation gain on every element,
    # the port-2 momentum gain on every element (the thesis's rule)
    for s in ("beam.1.C.q[1]", "motor.La.p", "hub.J.p"):
        assert K7[s] == K1[s]
    for k in range(1, 8):
        assert K7[f"beam.{k}.C.q[2]"] == K1["beam.1.C.q[2]"]
        assert K7[f"beam.{k}.J2.p"] == K1["beam.1.J2.p"]
    ev = np.array(d7["closed_loop_eigenvalues"])
    assert ev.shape == (17, 2)
