"""The 14 key-points of the thesis (Table 6.1) and their names in files.

Names are in the order used by every ``points`` array (``depth_mocap.keypoints/1``):
"left" is the subject's left.
"""
from __future__ import annotations

__all__ = ["KEYPOINT_NAMES", "KEYPOINT_INDEX", "UPPER_BODY_KEYPOINTS", "KEYPOINTS_FORMAT_ID"]

KEYPOINTS_FORMAT_ID = "depth_mocap.keypoints/1"

#: Table 6.1: hd, ws, ls, rs, le, re, lh (left wrist), rh, lp (left pelvis = hip), rp, lk, rk, la, ra.
KEYPOINT_NAMES: tuple[str, ...] = (
    "head", "waist",
    "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
    "left_hip", "right_hip",
    "left_knee", "right_knee",
    "left_ankle", "right_ankle",
)
KEYPOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(KEYPOINT_NAMES)}

#: Upper-body mode (thesis Ch. 7): head, waist, shoulders, elbows, wrists.
UPPER_BODY_KEYPOINTS: tuple[str, ...] = KEYPOINT_NAMES[:8]
