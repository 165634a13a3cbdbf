"""Real depth frames of a person (12 Kinect v1 captures, no ground truth): every method reports a
pose, and what can be checked without the truth holds (core.evaluate_real's checks).

The frames (``shared/data/sensors/kinect_v1_people``) show the upper body of a person facing the
camera at 0.9-2 m, cut off by the image's bottom edge at the hips or thighs; they are tracked in
the default full-body mode, so the legs are out of view.
"""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from depth_mocap.core.camera import Intrinsics
from depth_mocap.core.detect.keypoint_output import BORDER_PX, border_cut
from depth_mocap.core.evaluate_real import left_right_consistent, segment_length_violations, silhouette_fraction, \
    track_real_clip
from depth_mocap.core.keypoints import KEYPOINT_INDEX as K

ROOT = Path(__file__).resolve().parents[1]
BIN = ROOT / ".venv" / "dev" / "bin" / "depth-mocap"
METHODS = ("fused", "features", "lpicp", "icp")
LEGS = [K[n] for n in ("left_knee", "right_knee", "left_ankle", "right_ankle")]


@pytest.fixture(scope="module")
def real_clips(shared_data) -> list[Path]:
    d = shared_data / "sensors" / "kinect_v1_people"
    clips = sorted(p for p in d.iterdir() if (p / "camera.json").is_file())
    assert len(clips) == 12, f"expected the 12 real Kinect v1 frames in {d}, found {len(clips)}"
    return clips


_CACHE: dict[str, list] = {}


@pytest.fixture(scope="module", params=METHODS)
def tracked(request, real_clips):
    m = request.param
    if m not in _CACHE:
        _CACHE[m] = [track_real_clip(c, m) for c in real_clips]
    return m, _CACHE[m]


def test_every_method_reports_a_pose_on_every_real_frame(tracked):
    m, results = tracked
    for r in results:
        assert r.pose_valid.all(), f"{r.name} {m}: no pose"
        assert np.isfinite(r.keypoints_m).all(), f"{r.name} {m}: non-finite model key-points"
        # the detector saw the upper body: head, both shoulders at least
        assert r.observed[0, [K["head"], K["left_shoulder"], K["right_shoulder"]]].all(), f"{r.name} {m}"


def test_observed_keypoints_lie_on_the_dilated_silhouette(tracked):
    """Every key-point the detector reports as observed projects onto the body's image (6 cm of
    margin at its depth); so does the model's key-point wherever it was observed."""
    m, results = tracked
    for r in results:
        obs = r.observed[0]
        assert (r.inside_detected[0] == obs).all(), \
            f"{r.name} {m}: observed detections off the silhouette: {np.flatnonzero(obs & ~r.inside_detected[0])}"
        assert r.inside_model[0][obs].all(), \
            f"{r.name} {m}: model key-points off the silhouette where observed: {np.flatnonzero(obs & ~r.inside_model[0])}"


def test_legs_out_of_the_image_are_not_observed(tracked):
    """The frames end at the hips or thighs: knees and ankles are out of view, so they are
    predicted (not observed), and never reported as found on the image's bottom edge."""
    m, results = tracked
    for r in results:
        assert not r.observed[0, LEGS].any(), f"{r.name} {m}: legs below the image reported as observed"


def test_left_and_right_in_a_consistent_order(tracked):
    m, results = tracked
    for r in results:
        assert r.left_right[0] is not False, f"{r.name} {m}: left and right swapped"
        v = left_right_consistent(r.detections_m[0], r.observed[0])
        assert v is not False, f"{r.name} {m}: the detector's left and right swapped"


def test_segment_lengths_within_anthropometric_bounds(tracked):
    m, results = tracked
    for r in results:
        assert not r.length_violations, f"{r.name} {m}: {r.length_violations}"


def test_confidence_is_lower_where_the_pose_is_guessed(real_clips, tmp_path):
    """The output's confidence ranks observed key-points above predicted ones on every frame."""
    for c in real_clips[:4]:
        out = tmp_path / c.name
        r = subprocess.run([str(BIN), "track", str(c), "--out", str(out)], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        with np.load(out / "poses.npz") as z:
            obs, conf = np.asarray(z["observed"][0], bool), np.asarray(z["confidence"][0], float)
        assert obs.any() and (~obs).any()
        assert conf[~obs].max() < conf[obs].min(), f"{c.name}: {conf} {obs}"


def test_a_clip_without_a_person_is_a_clear_error_and_writes_nothing(shared_data, tmp_path):
    """The real Azure Kinect recording shows a desk, no person: every method stops with exit 2,
    one error line naming the frame count, and no output folder."""
    mkv = shared_data / "sensors" / "azure_kinect" / "recording.mkv"
    for m in METHODS:
        out = tmp_path / m
        r = subprocess.run([str(BIN), "track", str(mkv), "--out", str(out), "--method", m],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 2, (m, r.stderr)
        last = r.stderr.strip().splitlines()[-1]
        assert last.startswith("error: ") and "no person found in any of the 1 frames" in last, last
        assert not out.exists(), f"{m}: {list(out.iterdir())}"


# --- the border rule on its own -------------------------------------------------------------------

_INTR = Intrinsics(40, 30, 30.0, 30.0, 19.5, 14.5)


def _at(u, v, z=2.0):
    return np.array([(u - _INTR.cx) * z / _INTR.fx, (v - _INTR.cy) * z / _INTR.fy, z])


def test_border_cut_marks_points_outside_the_image_and_off_the_silhouette():
    mask = np.zeros((30, 40), bool)
    mask[5:, 10:30] = True                      # a body cut off by the bottom edge
    P = np.full((14, 3), np.nan)
    P[K["head"]] = _at(20, 8)                   # on the body
    P[K["left_hip"]] = _at(20, 34)              # below the image: the template ran to the border
    P[K["left_elbow"]] = _at(2, 10)             # in the image, but nowhere near the silhouette
    P[K["right_elbow"]] = _at(30, 10)           # one pixel off the outline: on it within 6 cm (0.9 px)
    P[K["left_shoulder"]] = _at(32, 10)         # 3 px off at 2 m: 9 cm off the body
    P[K["right_shoulder"]] = _at(32, 10, 0.5)   # 3 px off at 0.5 m: 5 cm, within the margin
    obs = np.isfinite(P).all(1)
    cut = border_cut(P, obs, mask, _INTR)
    assert cut[K["left_hip"]] and cut[K["left_elbow"]] and cut[K["left_shoulder"]]
    assert not cut[K["head"]] and not cut[K["right_elbow"]] and not cut[K["right_shoulder"]]
    assert not cut[~obs].any()


def test_border_cut_drops_a_limb_end_only_where_the_silhouette_leaves_the_image():
    mask = np.zeros((30, 40), bool)
    mask[5:, 10:30] = True                      # touches the bottom edge only
    mask[10:14, 30:] = True                     # an arm leaving through the right edge
    P = np.full((14, 3), np.nan)
    P[K["right_wrist"]] = _at(39, 12)           # at the right edge: the arm leaves the frame there
    P[K["left_ankle"]] = _at(20, 29)            # on the bottom edge the body is cut by
    P[K["left_wrist"]] = _at(12, 6)             # inside the image, off the edges: a real hand
    P[K["waist"]] = _at(20, 29)                 # not a limb end: the border rule leaves it alone
    obs = np.isfinite(P).all(1)
    cut = border_cut(P, obs, mask, _INTR)
    assert cut[K["right_wrist"]] and cut[K["left_ankle"]]
    assert not cut[K["left_wrist"]] and not cut[K["waist"]]
    # an edge the silhouette does not touch is an outline: a hand there is a hand
    mask2 = np.zeros((30, 40), bool)
    mask2[5:25, 5:39] = True
    P2 = np.full((14, 3), np.nan)
    P2[K["right_wrist"]] = _at(40 - 1 - BORDER_PX + 0.2, 12)
    assert not border_cut(P2, np.isfinite(P2).all(1), mask2, _INTR).any()


def test_checks_themselves():
    """The checks the real-frame tests rely on say what they should on clear-cut inputs."""
    mask = np.zeros((30, 40), bool)
    mask[10:20, 10:20] = True
    pts = np.stack([_at(15, 15), _at(21, 15), _at(35, 25)])
    inside = silhouette_fraction(pts, mask, _INTR, margin_m=0.06)      # 6 cm at 2 m = 0.9 px here
    assert inside.tolist() == [True, False, False]
    assert silhouette_fraction(pts, mask, _INTR, margin_m=0.2).tolist() == [True, True, False]
    P = np.zeros((14, 3))
    V = np.zeros(14, bool)
    assert left_right_consistent(P, V) is None
    P[K["left_shoulder"], 0], P[K["right_shoulder"], 0] = 0.2, -0.2
    V[[K["left_shoulder"], K["right_shoulder"]]] = True
    assert left_right_consistent(P, V) is True
    P[K["left_shoulder"], 0] = -0.3
    assert left_right_consistent(P, V) is False
    assert segment_length_violations({"upper_arm_m": 0.30, "forearm_m": 0.26}) == []
    bad = segment_length_violations({"upper_arm_m": 0.9, "thigh_m": float("nan")})
    assert len(bad) == 2 and bad[0].startswith("upper_arm_m=0.900")


def test_partial_view_initialises_the_dense_tracker(real_clips):
    """A frame with the upper body only starts every dense method from its first frame (no T-pose,
    no full view): the pose is reported at the detector's key-points."""
    for m in ("lpicp", "fused"):
        r = _CACHE.get(m) or [track_real_clip(c, m) for c in real_clips[:3]]
        for x in r[:3]:
            obs = x.observed[0]
            err = np.linalg.norm(x.keypoints_m[0][obs] - x.detections_m[0][obs], axis=1)
            # the model stands on what was seen: its key-points within a limb's thickness (10 cm)
            # of the observed ones in the median
            assert np.median(err) < 0.10, f"{x.name} {m}: {err}"
