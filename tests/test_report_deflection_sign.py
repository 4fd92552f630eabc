"""The sign of a maximum deflection (flexlink.metrics.signed_extremum): the sign at the
largest |alpha|, near-ties resolved by the first occurrence in time.

References are hand-built signals whose extremes are known by construction.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.metrics import DEFLECTION_TIE_RTOL, signed_extremum, step_metrics


def _two_swings(first: float, second: float) -> tuple[np.ndarray, np.ndarray]:
    """alpha with one swing of ``first`` around t = 0.5 s and one of ``second`` at 1.5 s."""
    t = np.linspace(0.0, 2.0, 2001)
    a = first * np.exp(-(((t - 0.5) / 0.05) ** 2)) + second * np.exp(-(((t - 1.5) / 0.05) ** 2))
    return t, np.deg2rad(a)


@pytest.mark.parametrize(
    ("first", "second", "want"),
    [
        (-1.8394011, 1.8393961, -1.8394011),  # Table 3.2's beam: first swing slightly larger
        (-1.8393580, 1.8393582, -1.8393580),  # assumed-modes: second larger by 1e-7 -> tie
        (2.0, -2.0, 2.0),  # exact tie: the first
        (-1.0, 1.5, 1.5),  # a clear winner keeps its own sign
    ],
)
def test_sign_of_a_maximum(first, second, want):
    t, a = _two_swings(first, second)
    assert float(signed_extremum(np.rad2deg(a))) == pytest.approx(want, rel=1e-6)
    y = 1.0 - np.exp(-5 * t)
    m = step_metrics(t, y, target=1.0, alpha=a)
    assert m.max_deflection_deg == pytest.approx(want, rel=1e-6)


def test_coinciding_curves_report_the_same_sign():
    """Two models whose curves coincide to 1e-6 must not report opposite signs."""
    _, a1 = _two_swings(-1.8394011, 1.8393961)
    _, a2 = _two_swings(-1.8393580, 1.8393582)
    s1, s2 = signed_extremum(a1), signed_extremum(a2)
    assert np.sign(s1) == np.sign(s2) == -1


def test_tie_tolerance_and_batch_axis():
    assert DEFLECTION_TIE_RTOL == pytest.approx(1e-3)
    rows = np.array([[0.0, -1.0, 1.0 + 0.5 * DEFLECTION_TIE_RTOL], [0.0, -1.0, 1.01]])
    np.testing.assert_allclose(signed_extremum(rows, axis=1), [-1.0, 1.01])


def test_batch_path_same_rule():
    """The batched metrics (one row per simulation) use the same rule as step_metrics."""
    from flexlink.metrics import step_metrics_batch

    t, a1 = _two_swings(-1.8394011, 1.8393961)
    _, a2 = _two_swings(-1.0, 1.5)
    y = np.vstack([1.0 - np.exp(-5 * t)] * 2)
    m = step_metrics_batch(t, y, target=1.0, alpha=np.vstack([a1, a2]))
    np.testing.assert_allclose(m["max_deflection_deg"], [-1.8394011, 1.5], rtol=1e-6)
