"""The human rig as a Blender armature: bones, parents, the model body that drives each bone,
head/tail positions as dimension expressions (pure data; :mod:`depth_mocap.core.anim.human` builds
the :class:`~depth_mocap.core.anim.types.Skeleton`).

Names follow Rigify's metarig (``upper_arm.L``, ``shin.R`` ...), so Rigify users recognise them and
Blender's name-based mirroring (``.L`` / ``.R``) works.

Every position is an offset in the segment frame of the bone's *body* (see
:mod:`depth_mocap.rigs.human`: x = the subject's left, y = up, z = forward, origin at the body's
joint centre), written as ``((dimension, (x, y, z) factor), ...)`` like ``rigs/human.py``. A bone is
rigid on its body, so the model's 25 DOF drive the pelvis (root: position and orientation), spine
(the 3-DOF waist joint), upper arms (shoulders), forearms (elbows), thighs (hips) and shins (knees);
chest, neck, head, shoulders (rigid clavicles), hands and feet have no DOF in the model and keep
their rest basis.

Rest pose = the model's neutral pose (standing straight, arms hanging, legs straight), facing -Y in
armature space (model x, y, z -> armature X, Z, -Y), soles at z = 0: the ankle joint sits
``ANKLE_HEIGHT`` above the floor (Winter's 0.039 H = 0.16 shin lengths).

Bone roll (the bone's x axis, the ``X_AXIS`` column, in the body's segment frame): the main flexion
axis, as Rigify does, so that bending a joint is a rotation about the bone's local x:

- trunk, neck, head, arms, legs, hands and feet: x = the subject's left (armature +X) on both
  sides; for the upward trunk bones z then points forward (-Y), for the hanging limbs backward (+Y);
- shoulders (clavicles, pointing sideways): z up, so x points forward on the left and backward on
  the right (mirrored rolls).
"""
from __future__ import annotations

__all__ = ["BONES", "BONE_NAMES", "ANIMATED_BONES", "ANKLE_HEIGHT", "KEYPOINT_BONES", "LEFT_RIGHT_PAIRS"]

_LEFT, _RIGHT, _UP, _FWD = (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
_BACK = (0.0, 0.0, -1.0)

# Head offsets of the neck and head bones above the shoulder-line centre, in head_m (the head
# key-point, the head centre, is at 1.0; the top of the head at 1.0 + 0.065 H / 0.142 H = 1.46).
_NECK_TOP = 0.35
_HEAD_TOP = 1.45


def _sided(side: str) -> tuple[tuple, ...]:
    s = 1.0 if side == "L" else -1.0
    model = "left" if side == "L" else "right"
    sh_x = _FWD if side == "L" else _BACK
    return (
        (f"shoulder.{side}", "chest", "torso",
         (("torso_m", (0.0, 1.0, 0.0)), ("shoulder_width_m", (0.1 * s, 0.0, 0.0))),
         (("torso_m", (0.0, 1.0, 0.0)), ("shoulder_width_m", (0.5 * s, 0.0, 0.0))), sh_x),
        (f"upper_arm.{side}", f"shoulder.{side}", f"{model}_upper_arm", (), (("upper_arm_m", (0.0, -1.0, 0.0)),), _LEFT),
        (f"forearm.{side}", f"upper_arm.{side}", f"{model}_forearm", (), (("forearm_m", (0.0, -1.0, 0.0)),), _LEFT),
        (f"hand.{side}", f"forearm.{side}", f"{model}_forearm", (("forearm_m", (0.0, -1.0, 0.0)),),
         (("forearm_m", (0.0, -1.0, 0.0)), ("hand_m", (0.0, -0.5, 0.0))), _LEFT),
    )


def _leg(side: str) -> tuple[tuple, ...]:
    model = "left" if side == "L" else "right"
    return (
        (f"thigh.{side}", "pelvis", f"{model}_thigh", (), (("thigh_m", (0.0, -1.0, 0.0)),), _LEFT),
        (f"shin.{side}", f"thigh.{side}", f"{model}_shin", (), (("shin_m", (0.0, -1.0, 0.0)),), _LEFT),
        # ankle -> ball of the foot on the floor: 0.42 shin forward (~0.10 H), 0.16 shin down (ANKLE_HEIGHT)
        (f"foot.{side}", f"shin.{side}", f"{model}_shin", (("shin_m", (0.0, -1.0, 0.0)),),
         (("shin_m", (0.0, -1.16, 0.42)),), _LEFT),
    )


#: (name, parent or None, model body, head, tail, x axis), parents before children.
BONES: tuple[tuple, ...] = (
    ("pelvis", None, "pelvis", (), (("hip_drop_m", (0.0, 1.0, 0.0)),), _LEFT),
    ("spine", "pelvis", "torso", (), (("torso_m", (0.0, 0.5, 0.0)),), _LEFT),
    ("chest", "spine", "torso", (("torso_m", (0.0, 0.5, 0.0)),), (("torso_m", (0.0, 1.0, 0.0)),), _LEFT),
    ("neck", "chest", "torso", (("torso_m", (0.0, 1.0, 0.0)),),
     (("torso_m", (0.0, 1.0, 0.0)), ("head_m", (0.0, _NECK_TOP, 0.0))), _LEFT),
    ("head", "neck", "torso", (("torso_m", (0.0, 1.0, 0.0)), ("head_m", (0.0, _NECK_TOP, 0.0))),
     (("torso_m", (0.0, 1.0, 0.0)), ("head_m", (0.0, _HEAD_TOP, 0.0))), _LEFT),
    *_sided("L"), *_sided("R"), *_leg("L"), *_leg("R"),
)

BONE_NAMES: tuple[str, ...] = tuple(b[0] for b in BONES)

#: Bones whose basis the model's DOF change (the others keep their rest basis).
ANIMATED_BONES: tuple[str, ...] = ("pelvis", "spine", "upper_arm.L", "forearm.L", "upper_arm.R", "forearm.R",
                                   "thigh.L", "shin.L", "thigh.R", "shin.R")

#: Height of the ankle joint centre above the soles in the rest pose (Winter: 0.039 H; 0.039 / 0.246 shin).
ANKLE_HEIGHT: tuple[tuple, ...] = (("shin_m", (0.0, 0.16, 0.0)),)

#: Key-point (``core.keypoints.KEYPOINT_NAMES``) -> (bone, fraction of the bone's length from head
#: to tail where it sits). The head key-point (head centre) is 0.65 of the way up the head bone.
KEYPOINT_BONES: dict[str, tuple[str, float]] = {
    "head": ("head", (1.0 - _NECK_TOP) / (_HEAD_TOP - _NECK_TOP)),
    "waist": ("pelvis", 0.0),
    "left_shoulder": ("upper_arm.L", 0.0), "right_shoulder": ("upper_arm.R", 0.0),
    "left_elbow": ("forearm.L", 0.0), "right_elbow": ("forearm.R", 0.0),
    "left_wrist": ("forearm.L", 1.0), "right_wrist": ("forearm.R", 1.0),
    "left_hip": ("thigh.L", 0.0), "right_hip": ("thigh.R", 0.0),
    "left_knee": ("shin.L", 0.0), "right_knee": ("shin.R", 0.0),
    "left_ankle": ("shin.L", 1.0), "right_ankle": ("shin.R", 1.0),
}

LEFT_RIGHT_PAIRS: tuple[tuple[str, str], ...] = tuple(
    (n, n[:-1] + "R") for n in BONE_NAMES if n.endswith(".L"))
