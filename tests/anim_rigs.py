"""Test helpers for the core.anim tests: solved poses of the sample clip's ground truth, and
synthetic character rigs (Mixamo- and Rigify-named) with other proportions, T- or A-pose rests,
random bone rolls and optionally a y-up armature space."""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from depth_mocap.core.anim.human import human_skeleton
from depth_mocap.core.anim.skeleton import skeleton_from_bones
from depth_mocap.core.human.model import BodyDimensions

ROOT = Path(__file__).resolve().parents[1]


@functools.lru_cache(maxsize=1)
def solved_sample_poses() -> dict:
    """poses.npz arrays of the sample clip solved from its ground-truth key-points plus 5 mm noise
    (136 frames, 30 fps), with the clip's T_world_cam (floor at z = 0)."""
    from depth_mocap.core.evaluate import load_ground_truth
    from depth_mocap.core.human.solve import SolveConfig, solve_keypoints
    from depth_mocap.core.keypoints import FrameKeypoints, KeypointTrack
    from depth_mocap.core.progress import drain

    gt = load_ground_truth(ROOT / "sample_depth" / "clip")
    rng = np.random.default_rng(0)
    G = gt.keypoints_cam_m + rng.normal(scale=0.005, size=gt.keypoints_cam_m.shape)
    frames = tuple(FrameKeypoints(i, i / gt.fps, G[i], np.ones(14, bool), np.full(14, 0.9)) for i in range(len(G)))
    r = drain(solve_keypoints(KeypointTrack(float(gt.fps), None, frames), SolveConfig()))
    a = r.to_track().to_arrays()
    a["T_world_cam"] = np.asarray(gt.T_world_cam, dtype=np.float64)
    return a


def _rot(axis: str, ang: float) -> np.ndarray:
    c, s = np.cos(ang), np.sin(ang)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def _human_points(dims: BodyDimensions, arm_angle_deg: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Rest head/tail of every human-rig bone, the arms raised sideways by ``arm_angle_deg``
    (0 = hanging, 90 = T-pose) about the shoulder joint."""
    sk = human_skeleton(dims)
    pts = {n: (h.copy(), t.copy()) for n, h, t in zip(sk.names, sk.heads_m, sk.tails_m)}
    for side, sgn in (("L", 1.0), ("R", -1.0)):
        pivot = pts[f"upper_arm.{side}"][0].copy()
        R = _rot("y", -sgn * np.radians(arm_angle_deg))      # left arm swings towards +X
        for b in ("upper_arm", "forearm", "hand"):
            h, t = pts[f"{b}.{side}"]
            pts[f"{b}.{side}"] = (pivot + R @ (h - pivot), pivot + R @ (t - pivot))
    return pts


def _build(bones, rng, y_up: bool):
    names = [b[0] for b in bones]
    H = np.array([b[2] for b in bones])
    T = np.array([b[3] for b in bones])
    y = (T - H) / np.linalg.norm(T - H, axis=1, keepdims=True)
    hint = np.tile([1.0, 0.0, 0.0], (len(bones), 1))
    hint[np.abs(y[:, 0]) > 0.9] = (0.0, 0.0, 1.0)
    hint -= np.sum(hint * y, axis=1, keepdims=True) * y
    hint /= np.linalg.norm(hint, axis=1, keepdims=True)
    if rng is not None:                                   # random roll about each bone's axis
        ang = rng.uniform(-np.pi, np.pi, len(bones))
        zb = np.cross(hint, y)
        hint = np.cos(ang)[:, None] * hint + np.sin(ang)[:, None] * zb
    if y_up:                                              # armature space y up (z-up world turned -90 deg about X)
        R = _rot("x", -np.pi / 2)
        H, T, hint = H @ R.T, T @ R.T, hint @ R.T
    return skeleton_from_bones(names, [b[1] for b in bones], H, T, hint)


def mixamo_skeleton(dims: BodyDimensions, arm_angle_deg: float = 90.0, rng=None, prefix: str = "mixamorig:",
                    y_up: bool = False):
    """A Mixamo-named rig (Hips, Spine, Spine1, Spine2, ..., toes, finger and head-top ends) with
    the human joint layout of ``dims``, arms at ``arm_angle_deg`` (90 = T-pose)."""
    p = _human_points(dims, arm_angle_deg)
    hip, chest_top = p["spine"][0], p["chest"][1]
    s1, s2 = hip + (chest_top - hip) / 3, hip + 2 * (chest_top - hip) / 3
    up = np.array([0.0, 0.0, 0.1])
    P = prefix
    bones = [
        (P + "Hips", None, p["pelvis"][0], p["pelvis"][1]),
        (P + "Spine", P + "Hips", hip, s1), (P + "Spine1", P + "Spine", s1, s2), (P + "Spine2", P + "Spine1", s2, chest_top),
        (P + "Neck", P + "Spine2", *p["neck"]), (P + "Head", P + "Neck", *p["head"]),
        (P + "HeadTop_End", P + "Head", p["head"][1], p["head"][1] + up),
    ]
    for side, word in (("L", "Left"), ("R", "Right")):
        hand_h, hand_t = p[f"hand.{side}"]
        foot_h, foot_t = p[f"foot.{side}"]
        bones += [
            (P + f"{word}Shoulder", P + "Spine2", *p[f"shoulder.{side}"]),
            (P + f"{word}Arm", P + f"{word}Shoulder", *p[f"upper_arm.{side}"]),
            (P + f"{word}ForeArm", P + f"{word}Arm", *p[f"forearm.{side}"]),
            (P + f"{word}Hand", P + f"{word}ForeArm", hand_h, hand_t),
            (P + f"{word}HandIndex1", P + f"{word}Hand", hand_t, hand_t + 0.6 * (hand_t - hand_h)),
            (P + f"{word}UpLeg", P + "Hips", *p[f"thigh.{side}"]),
            (P + f"{word}Leg", P + f"{word}UpLeg", *p[f"shin.{side}"]),
            (P + f"{word}Foot", P + f"{word}Leg", foot_h, foot_t),
            (P + f"{word}ToeBase", P + f"{word}Foot", foot_t, foot_t + np.array([0.0, -0.06, 0.0])),
        ]
    return _build(bones, rng, y_up)


def rigify_skeleton(dims: BodyDimensions, arm_angle_deg: float = 45.0, rng=None, deform: bool = False):
    """A Rigify-named rig (metarig names, or DEF- names) with a root bone on the floor above the
    hips bone (so the pelvis is not a root), a 7-bone spine, arms at ``arm_angle_deg``."""
    p = _human_points(dims, arm_angle_deg)
    D = "DEF-" if deform else ""
    hip, chest_top = p["spine"][0], p["chest"][1]
    sp = [hip + (chest_top - hip) * k / 3 for k in range(4)]
    neck_h, neck_t = p["neck"]
    head_h, head_t = p["head"]
    bones = [
        ("root", None, np.zeros(3), np.array([0.0, 0.3, 0.0])),
        (D + "spine", "root", p["pelvis"][0] - np.array([0.0, 0.0, 0.05]), hip),
        (D + "spine.001", D + "spine", sp[0], sp[1]), (D + "spine.002", D + "spine.001", sp[1], sp[2]),
        (D + "spine.003", D + "spine.002", sp[2], sp[3]),
        (D + "spine.004", D + "spine.003", neck_h, (neck_h + neck_t) / 2),
        (D + "spine.005", D + "spine.004", (neck_h + neck_t) / 2, neck_t),
        (D + "spine.006", D + "spine.005", head_h, head_t),
    ]
    for side in ("L", "R"):
        bones += [
            (D + f"shoulder.{side}", D + "spine.003", *p[f"shoulder.{side}"]),
            (D + f"upper_arm.{side}", D + f"shoulder.{side}", *p[f"upper_arm.{side}"]),
            (D + f"forearm.{side}", D + f"upper_arm.{side}", *p[f"forearm.{side}"]),
            (D + f"hand.{side}", D + f"forearm.{side}", *p[f"hand.{side}"]),
            (D + f"thigh.{side}", D + "spine", *p[f"thigh.{side}"]),
            (D + f"shin.{side}", D + f"thigh.{side}", *p[f"shin.{side}"]),
            (D + f"foot.{side}", D + f"shin.{side}", *p[f"foot.{side}"]),
            (D + f"toe.{side}", D + f"foot.{side}", p[f"foot.{side}"][1], p[f"foot.{side}"][1] + np.array([0, -0.05, 0])),
        ]
    return _build(bones, rng, False)


#: human-rig bone -> (key-point whose position the bone's head has); used to compare joints.
JOINT_HEADS = {
    "upper_arm.L": "left_shoulder", "upper_arm.R": "right_shoulder", "forearm.L": "left_elbow",
    "forearm.R": "right_elbow", "hand.L": "left_wrist", "hand.R": "right_wrist", "thigh.L": "left_hip",
    "thigh.R": "right_hip", "shin.L": "left_knee", "shin.R": "right_knee", "foot.L": "left_ankle",
    "foot.R": "right_ankle",
}
