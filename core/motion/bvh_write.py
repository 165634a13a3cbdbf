"""BVH writer for the human model of :mod:`depth_mocap.core.human` (``animation.bvh`` of
``depth-mocap track``).

The skeleton uses the CMU BVH joint names (so :func:`~.bvh.load_bvh` and Blender's BVH importer
both read it): ``Hips`` (root, the model's pelvis: 6 channels) -> ``Spine`` (the waist joint) ->
``Spine1`` (mid torso, rigid) -> ``Neck`` -> ``Head``; ``Spine1`` -> ``LeftShoulder`` (rigid
clavicle) -> ``LeftArm`` (shoulder joint) -> ``LeftForeArm`` (elbow) -> ``LeftHand`` (rigid);
``Hips`` -> ``LeftUpLeg`` (hip joint) -> ``LeftLeg`` (knee) -> ``LeftFoot`` (rigid); the same on
the right. Joints the model does not move have all-zero rotation channels.

Axes and units: metres; the file's frame is the Blender camera frame of the depth camera
(x right, y up, z towards the viewer; :data:`~depth_mocap.core.frames.T_BCAM_CAM` applied to the
OpenCV camera frame of the poses), which is the y-up convention BVH importers expect. The rest
pose is the model's neutral pose (standing, arms hanging) with every joint frame aligned with
the file axes as (x = the subject's left, y = up, z = forward); rotations are written as
``Zrotation Xrotation Yrotation`` (intrinsic, R = Rz Rx Ry), degrees.

Writes are atomic: the text goes to ``<path>.part`` and is renamed over ``path``.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ...rigs import human as rig
from ..errors import ConfigError

__all__ = ["HUMAN_BVH_JOINTS", "human_bvh_text", "write_human_bvh"]

#: the rig's own offsets where a BVH joint sits exactly on a model joint with the same parent (the hips)
_HINGE_OFFSET = {h[0]: h[2] for h in rig.HINGES}

#: (BVH joint, parent, model body whose rotation relative to the parent body it carries or None
#: for a rigid joint, offset expression, end site expression or None). Expressions: sums of
#: (dimension, (x, y, z) factor) in the parent's rest frame; "H" is the implied stature.
HUMAN_BVH_JOINTS: tuple[tuple, ...] = (
    ("Hips", None, "pelvis", (), None),
    ("Spine", "Hips", "torso", (), None),
    ("Spine1", "Spine", None, (("torso_m", (0.0, 0.5, 0.0)),), None),
    ("Neck", "Spine1", None, (("torso_m", (0.0, 0.5, 0.0)),), None),
    ("Head", "Neck", None, (("head_m", (0.0, 1.0, 0.0)), ("H", (0.0, -0.065, 0.0))), (("H", (0.0, 0.13, 0.0)),)),
    ("LeftShoulder", "Spine1", None, (("torso_m", (0.0, 0.5, 0.0)),), None),
    ("LeftArm", "LeftShoulder", "left_upper_arm", (("shoulder_width_m", (0.5, 0.0, 0.0)),), None),
    ("LeftForeArm", "LeftArm", "left_forearm", (("upper_arm_m", (0.0, -1.0, 0.0)),), None),
    ("LeftHand", "LeftForeArm", None, (("forearm_m", (0.0, -1.0, 0.0)),), (("hand_m", (0.0, -1.0, 0.0)),)),
    ("RightShoulder", "Spine1", None, (("torso_m", (0.0, 0.5, 0.0)),), None),
    ("RightArm", "RightShoulder", "right_upper_arm", (("shoulder_width_m", (-0.5, 0.0, 0.0)),), None),
    ("RightForeArm", "RightArm", "right_forearm", (("upper_arm_m", (0.0, -1.0, 0.0)),), None),
    ("RightHand", "RightForeArm", None, (("forearm_m", (0.0, -1.0, 0.0)),), (("hand_m", (0.0, -1.0, 0.0)),)),
    ("LeftUpLeg", "Hips", "left_thigh", _HINGE_OFFSET["left_hip_flexion"], None),
    ("LeftLeg", "LeftUpLeg", "left_shin", (("thigh_m", (0.0, -1.0, 0.0)),), None),
    ("LeftFoot", "LeftLeg", None, (("shin_m", (0.0, -1.0, 0.0)),), (("H", (0.0, -0.039, 0.11)),)),
    ("RightUpLeg", "Hips", "right_thigh", _HINGE_OFFSET["right_hip_flexion"], None),
    ("RightLeg", "RightUpLeg", "right_shin", (("thigh_m", (0.0, -1.0, 0.0)),), None),
    ("RightFoot", "RightLeg", None, (("shin_m", (0.0, -1.0, 0.0)),), (("H", (0.0, -0.039, 0.11)),)),
)

_EULER = "ZXY"  # intrinsic: R = Rz @ Rx @ Ry, written as Zrotation Xrotation Yrotation


def _offset(expr, dims) -> np.ndarray:
    out = np.zeros(3)
    for name, factor in expr:
        v = dims.implied_height_m if name == "H" else getattr(dims, name)
        out += v * np.asarray(factor, dtype=np.float64)
    return out


def _fmt(a: np.ndarray) -> str:
    return " ".join(f"{x:.6f}" for x in a)


def human_bvh_text(model, root_pos_m: np.ndarray, root_quat_wxyz: np.ndarray, joint_angles_rad: np.ndarray,
                   fps: float) -> str:
    """BVH text of N poses of ``model`` (a :class:`~depth_mocap.core.human.HumanModel`).

    root_pos_m: (N, 3) and root_quat_wxyz: (N, 4) the pelvis in the OpenCV camera frame;
    joint_angles_rad: (N, 19); fps: frames per second (> 0)."""
    from ..frames import T_BCAM_CAM
    from ..human.kinematics import _fk
    from ..kin.so3 import quat_wxyz_to_matrix
    from ...rigs.human import BODY_NAMES

    P = np.asarray(root_pos_m, dtype=np.float64)
    Q = np.asarray(root_quat_wxyz, dtype=np.float64)
    J = np.asarray(joint_angles_rad, dtype=np.float64)
    n = len(P)
    if n == 0 or P.shape != (n, 3) or Q.shape != (n, 4) or J.shape != (n, len(model.limits_rad)):
        raise ConfigError(f"BVH export needs (N, 3) root positions, (N, 4) quaternions and (N, 19) joint angles "
                          f"with N > 0; got {P.shape}, {Q.shape}, {J.shape}")
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(Q)) and np.all(np.isfinite(J))):
        raise ConfigError("BVH export: poses hold NaN or infinite values")
    fps = float(fps)
    if not (np.isfinite(fps) and fps > 0):
        raise ConfigError(f"BVH export: fps must be positive, got {fps!r}")
    dims = model.dims
    bidx = {b: i for i, b in enumerate(BODY_NAMES)}
    names = [j[0] for j in HUMAN_BVH_JOINTS]
    R_out_cam = T_BCAM_CAM[:3, :3]
    # local rotation of each animated joint, all frames (N, J, 3, 3)
    L = np.broadcast_to(np.eye(3), (n, len(names), 3, 3)).copy()
    for i in range(n):
        st = _fk(model, P[i], quat_wxyz_to_matrix(Q[i]), J[i])
        for k, (name, parent, body, _, _) in enumerate(HUMAN_BVH_JOINTS):
            if body is None:
                continue
            if parent is None:
                L[i, k] = R_out_cam @ st.R[bidx[body]]
            else:
                L[i, k] = st.R[model.body_parent[bidx[body]]].T @ st.R[bidx[body]]
    eul = np.degrees(Rotation.from_matrix(L.reshape(-1, 3, 3)).as_euler(_EULER)).reshape(n, len(names), 3)
    eul = np.where(np.abs(eul) < 5e-7, 0.0, eul)
    root_out = P @ R_out_cam.T

    lines = ["HIERARCHY"]
    children = {nm: [j[0] for j in HUMAN_BVH_JOINTS if j[1] == nm] for nm in names}
    spec = {j[0]: j for j in HUMAN_BVH_JOINTS}

    def emit(name: str, depth: int) -> None:
        ind = "  " * depth
        _, parent, _, off, end = spec[name]
        lines.append(f"{ind}{'ROOT' if parent is None else 'JOINT'} {name}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}  OFFSET {_fmt(_offset(off, dims))}")
        ch = "Zrotation Xrotation Yrotation"
        lines.append(f"{ind}  CHANNELS " + (f"6 Xposition Yposition Zposition {ch}" if parent is None else f"3 {ch}"))
        for c in children[name]:
            emit(c, depth + 1)
        if end is not None:
            lines.append(f"{ind}  End Site")
            lines.append(f"{ind}  {{")
            lines.append(f"{ind}    OFFSET {_fmt(_offset(end, dims))}")
            lines.append(f"{ind}  }}")
        lines.append(f"{ind}}}")

    emit("Hips", 0)
    lines += ["MOTION", f"Frames: {n}", f"Frame Time: {1.0 / fps:.8f}"]
    order = []                                              # channel order = hierarchy (depth-first) order

    def walk(name: str) -> None:
        order.append(names.index(name))
        for c in children[name]:
            walk(c)

    walk("Hips")
    for i in range(n):
        vals = [root_out[i]] + [eul[i, k] for k in order]
        lines.append(" ".join(_fmt(v) for v in vals))
    return "\n".join(lines) + "\n"


def write_human_bvh(path: str | os.PathLike, model, root_pos_m, root_quat_wxyz, joint_angles_rad, fps: float) -> Path:
    """Write :func:`human_bvh_text` to ``path`` atomically (``path.part`` then rename); returns the path."""
    p = Path(path)
    text = human_bvh_text(model, root_pos_m, root_quat_wxyz, joint_angles_rad, fps)
    tmp = p.with_name(p.name + ".part")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, p)
    finally:
        if tmp.exists():
            tmp.unlink()
    return p
