"""Limb directions: the faithfulness figure of a retargeted motion.

Each limb of :data:`LIMBS` (upper arms, forearms, thighs, shanks) is compared between the robot
and the human in each body's own torso frame, so a leaning or turned torso does not count
against the limbs.
"""
from __future__ import annotations

import numpy as np

from ..keypoints import KEYPOINT_INDEX

__all__ = ["LIMBS", "limb_direction_errors_deg"]

#: The limbs whose directions the faithfulness figure compares: (name, from key-point, to key-point).
LIMBS = ("left_upper_arm", "right_upper_arm", "left_forearm", "right_forearm",
         "left_thigh", "right_thigh", "left_shank", "right_shank")
_LIMB_ENDS = {"upper_arm": ("shoulder", "elbow"), "forearm": ("elbow", "wrist"),
              "thigh": ("hip", "knee"), "shank": ("knee", "ankle")}


_LIMB_A = np.array([KEYPOINT_INDEX[f"{n.split('_', 1)[0]}_{_LIMB_ENDS[n.split('_', 1)[1]][0]}"] for n in LIMBS])
_LIMB_B = np.array([KEYPOINT_INDEX[f"{n.split('_', 1)[0]}_{_LIMB_ENDS[n.split('_', 1)[1]][1]}"] for n in LIMBS])


def _torso_frames(P: np.ndarray) -> np.ndarray:
    """(N, 3, 3) torso frames (columns forward, left, up) of key-points (N, 14, 3): up from the
    waist to the shoulders' middle, left along right -> left shoulder made square to up."""
    i = KEYPOINT_INDEX
    up = 0.5 * (P[:, i["left_shoulder"]] + P[:, i["right_shoulder"]]) - P[:, i["waist"]]
    up /= np.maximum(np.linalg.norm(up, axis=1, keepdims=True), 1e-12)
    left = P[:, i["left_shoulder"]] - P[:, i["right_shoulder"]]
    left -= np.sum(left * up, axis=1, keepdims=True) * up
    left /= np.maximum(np.linalg.norm(left, axis=1, keepdims=True), 1e-12)
    return np.stack([np.cross(left, up), left, up], axis=2)


def limb_direction_errors_deg(robot_kp: np.ndarray, human_kp: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(N, 8) angles (degrees) between each limb of :data:`LIMBS` on the robot and on the human,
    each direction expressed in its own body's torso frame (so a leaning or turned torso does not
    count against the limbs); NaN where a limb's or the torso's key-points have no weight."""
    i = KEYPOINT_INDEX
    Rr, Rh = _torso_frames(robot_kp), _torso_frames(human_kp)
    torso_ok = np.all(weights[:, [i["waist"], i["left_shoulder"], i["right_shoulder"]]] > 0, axis=1)
    out = np.full((len(robot_kp), len(LIMBS)), np.nan)
    for c, name in enumerate(LIMBS):
        side, part = name.split("_", 1)
        a, b = (i[f"{side}_{k}"] for k in _LIMB_ENDS[part])
        dr = np.einsum("nji,nj->ni", Rr, robot_kp[:, b] - robot_kp[:, a])
        dh = np.einsum("nji,nj->ni", Rh, human_kp[:, b] - human_kp[:, a])
        cos = np.sum(dr * dh, axis=1) / np.maximum(np.linalg.norm(dr, axis=1) * np.linalg.norm(dh, axis=1), 1e-12)
        ok = torso_ok & (weights[:, a] > 0) & (weights[:, b] > 0)
        out[ok, c] = np.degrees(np.arccos(np.clip(cos[ok], -1.0, 1.0)))
    return out
