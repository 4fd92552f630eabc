"""``pose_map``: the arm's first two frequencies against the elbow angle (issue 10 item 8 data)."""

from __future__ import annotations

import numpy as np
import pytest
from test_arm_accuracy import _chain, reference_frequencies

from flexlink.errors import ParameterError
from flexlink.models.arm import pose_map


def test_straight_pose_matches_the_exact_chain():
    # De Luca's arm, driven joints without feedback: linearised, each joint is a pin (the
    # rigid modes are left out), so the straight pose is the exact free-free chain of
    # tests/test_arm_accuracy.py (transfer matrices, never the FE code)
    m = pose_map({"params": "deluca"}, angles=[0.0])
    links, joints, payload, _ = _chain(2, ["free", "free"])
    ref = reference_frequencies(links, joints, payload, 2, 1.3 * m["omega"][0][-1])
    np.testing.assert_allclose(m["omega"][0], ref, rtol=1e-4)


def test_mirror_poses_have_the_same_frequencies():
    # the arm at elbow angle -q is the mirror image of the arm at +q (reflection about the
    # base x axis): the same natural frequencies; and the elbow angle does change them
    m = pose_map({"N": 4}, angles=np.deg2rad([-60.0, 0.0, 60.0]))
    np.testing.assert_allclose(m["omega"][0], m["omega"][2], rtol=1e-9)
    assert abs(m["omega"][1][1] - m["omega"][2][1]) > 1e-2 * m["omega"][1][1]


def test_default_sweep_and_bad_input():
    m = pose_map({"N": 2})
    assert m["angle_deg"][0] == 0.0 and m["angle_deg"][-1] == pytest.approx(180.0)
    assert np.shape(m["omega"]) == (37, 2)
    with pytest.raises(ParameterError, match="joint 3"):
        pose_map({"N": 2}, joint=3)
