"""depth-mocap track: the keypoints.json interface other tools rely on, exactly."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from depth_mocap.core.keypoints import KEYPOINT_NAMES, read_keypoints_json

BIN = Path(sys.executable).parent / "depth-mocap"


def _track(clip, out, *extra):
    return subprocess.run([str(BIN), "track", str(clip), "--out", str(out), *extra], capture_output=True, text=True,
                          timeout=600)


def test_track_writes_the_keypoints_file(sample_clip, tmp_path):
    out = tmp_path / "full"
    r = _track(sample_clip, out)
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "keypoints.json").read_text())
    assert doc["format"] == "depth_mocap.keypoints/1"
    assert doc["names"] == list(KEYPOINT_NAMES)
    cam = json.loads((sample_clip / "camera.json").read_text())
    assert doc["fps"] == cam["fps"]
    assert {k: doc["camera"][k] for k in ("width", "height", "fx", "fy", "cx", "cy")} == \
        {k: cam[k] for k in ("width", "height", "fx", "fy", "cx", "cy")}
    n = len(list((sample_clip / "frames").glob("*.png")))
    assert len(doc["frames"]) == n
    for i, fr in enumerate(doc["frames"]):
        assert fr["index"] == i and abs(fr["time_s"] - i / cam["fps"]) < 1e-6
        assert len(fr["points"]) == len(fr["visible"]) == len(fr["confidence"]) == 14
        for p, v in zip(fr["points"], fr["visible"]):
            assert p is None or (len(p) == 3 and p[2] > 0)  # OpenCV camera frame: in front of the camera
            assert not (v and p is None)
    track = read_keypoints_json(out / "keypoints.json")
    # the T-pose hold at the start is found: every key-point observed in frame 0
    assert track.frames[0].visible.all()
    # progress went to the terminal (stderr), the summary to stdout
    assert "track" in r.stderr or "detect" in r.stderr
    assert "wrote" in r.stdout


def test_track_upper_body_mode_has_no_legs(sample_clip, tmp_path):
    r = _track(sample_clip, tmp_path / "upper", "--body", "upper")
    assert r.returncode == 0, r.stderr
    track = read_keypoints_json(tmp_path / "upper" / "keypoints.json")
    pts = track.points()
    legs = [KEYPOINT_NAMES.index(n) for n in KEYPOINT_NAMES[8:]]
    assert np.isnan(pts[:, legs]).all() and not track.visible()[:, legs].any()
    assert np.isfinite(pts[0, :8]).all()


def test_track_refuses_to_overwrite_and_reports_bad_clips(sample_clip, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keypoints.json").write_text("mine")
    r = _track(sample_clip, out)
    assert r.returncode == 2 and "--overwrite" in r.stderr
    assert (out / "keypoints.json").read_text() == "mine"
    r = _track(tmp_path / "missing", tmp_path / "o2")
    assert r.returncode == 2 and r.stderr.startswith("error: ")
