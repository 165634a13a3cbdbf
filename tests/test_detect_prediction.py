"""Predicted (unobserved) key-points: a hidden hand or foot hangs from its observed elbow or knee."""
from __future__ import annotations

import numpy as np

from depth_mocap.core.detect.keypoint_output import KeypointHistory

RW, RE, RSH = 7, 5, 3


def _frame(elbow, wrist=None):
    pts = np.full((14, 3), np.nan)
    obs = np.zeros(14, bool)
    pts[:4] = [[0, -0.6, 3], [0, 0, 3], [0.2, -0.4, 3], [-0.2, -0.4, 3]]
    obs[:4] = True
    pts[RE], obs[RE] = elbow, True
    if wrist is not None:
        pts[RW], obs[RW] = wrist, True
    return pts, obs


def test_hidden_wrist_keeps_its_offset_from_the_moving_elbow():
    hist = KeypointHistory()
    t = 0.0
    for k in range(5):  # arm seen: elbow below the shoulder, forearm pointing forward
        pts, obs = _frame([-0.22, -0.15, 3.0], [-0.22, -0.12, 2.75])
        out, _, _ = hist.update(t, pts, obs, 0.85, 1.0, None)
        hist.attach_ends(t, out, obs, 1.0, None)
        t += 1 / 30
    # the hand disappears while the elbow swings 20 cm outwards
    pts, obs = _frame([-0.42, -0.15, 3.0])
    out, pred, _ = hist.update(t, pts, obs, 0.85, 1.0, None)
    from_shoulder = out[RW].copy()
    out = hist.attach_ends(t, out, obs, 1.0, None)
    assert pred[RW] and np.allclose(out[RW], [-0.42, -0.12, 2.75])
    # the shoulder-relative prediction left the hand where it was, 20 cm from the elbow's new place
    assert np.linalg.norm(from_shoulder - out[RW]) > 0.15
    # long after the hand was last seen the neutral forearm hangs from the elbow instead
    neutral = np.full((14, 3), np.nan)
    neutral[RE], neutral[RW] = [-0.2, -0.1, 3.0], [-0.2, 0.15, 3.0]
    out, _, _ = hist.update(t + 2.0, pts, obs, 0.85, 1.0, neutral)
    out = hist.attach_ends(t + 2.0, out, obs, 1.0, neutral)
    assert np.allclose(out[RW], [-0.42, 0.10, 3.0])


def test_nothing_changes_without_an_observed_elbow_or_with_an_observed_wrist():
    hist = KeypointHistory()
    pts, obs = _frame([-0.22, -0.15, 3.0], [-0.22, 0.1, 3.0])
    out, _, _ = hist.update(0.0, pts, obs, 0.85, 1.0, None)
    assert np.array_equal(hist.attach_ends(0.0, out.copy(), obs, 1.0, None), out, equal_nan=True)
    obs2 = obs.copy()
    obs2[RE] = obs2[RW] = False
    pts2 = pts.copy()
    pts2[[RE, RW]] = np.nan
    out2, _, _ = hist.update(1 / 30, pts2, obs2, 0.85, 1.0, None)
    assert np.array_equal(hist.attach_ends(1 / 30, out2.copy(), obs2, 1.0, None), out2, equal_nan=True)
