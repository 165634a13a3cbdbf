"""The 25-DOF human model of the thesis (Ch. 4, Sec. 4.1: "the n = 25 degree of freedom whole
body model"): kinematic tree, joint axes, joint limits, anthropometric ratios, collision capsules.

Pure data (tuples and dicts); :mod:`depth_mocap.core.human.model` turns it into arrays.

The thesis states n = 25 but not how the DOF split; this model uses the split below, which
is the smallest tree that reaches all 14 key-points of Table 6.1 with ball-and-socket
shoulders and hips:

=====================  ====  ==================================================================
group                  DOF   DOF names (positive direction)
=====================  ====  ==================================================================
root (pelvis)          6     root_tx/ty/tz (waist key-point position, camera frame, m);
                             root_rx/ry/rz (pelvis orientation; a rotation, tangent = world
                             angular velocity, stored as a quaternion; not limited)
waist (lumbar spine)   3     waist_flexion (forward), waist_lateral_bend (to the left),
                             waist_axial_rotation (front turns to the left)
2 x shoulder           3+3   *_shoulder_abduction (arm out sideways), *_shoulder_flexion
                             (arm forward), *_shoulder_rotation (external)
2 x elbow              1+1   *_elbow_flexion
2 x hip                3+3   *_hip_flexion (thigh forward), *_hip_abduction (out sideways),
                             *_hip_rotation (external)
2 x knee               1+1   *_knee_flexion
=====================  ====  ==================================================================

6 + 3 + 2 x 4 + 2 x 4 = 25. The head is rigid on the torso (no neck DOF: the head key-point is
explained by the waist joint and the root); forearm pronation, wrists and ankles do not move
any of the 14 key-points and are not modelled. The upper-body model (thesis Ch. 7 key-points:
head, waist, shoulders, elbows, wrists) is root 6 + 2 x (shoulder 3 + elbow 1) = 14 DOF, with the
waist locked at 0 (only the waist *point* of the pelvis is observed, so pelvis and torso
orientations are not separable: the root rotation is the torso's) and the legs dropped.

Segment frames (every body, in the neutral pose q = 0): x = the subject's left, y = up,
z = forward (anterior); right-handed. Neutral pose: standing straight, arms hanging, legs
straight. 3-DOF joints are three hinges composed intrinsically, R = R(a1, q1) R(a2, q2) R(a3, q3),
each axis expressed in the frame left by the previous hinge. Orders are chosen so that the
gimbal singularity (first and third axes aligned) lies where it does least harm:

- shoulder: abduction, flexion, rotation (singular only with the arm pointing straight forward
  or backward, flexion = +-90 deg; the T-pose used for initialisation and the hanging rest pose
  are regular);
- hip: flexion, abduction, rotation (singular at abduction +-90 deg, outside the limits);
- waist: flexion, lateral bend, axial rotation (singular at +-90 deg lateral bend, outside).

Joint limits (degrees): active ranges of motion of adult joints as published by the American
Academy of Orthopaedic Surgeons, "Joint Motion: Method of Measuring and Recording" (AAOS, 1965),
average values as tabulated in Greene & Heckman, "The Clinical Measurement of Joint Motion"
(AAOS, 1994): shoulder flexion 180 / extension 60, abduction 180, internal rotation 70 / external
90; elbow flexion 150; hip flexion 120 / extension 30, abduction 45 / adduction 30, internal
and external rotation 45; knee flexion 135; thoracolumbar spine flexion 80 / extension 25,
lateral bending 35, rotation 45. One deviation: AAOS lists shoulder adduction as 0 from the
anatomical position; the arm can cross the body in front (Kapandji, "The Physiology of the
Joints", vol. 1: 30-45 deg of adduction combined with flexion), so the limit is -40 deg and the
torso capsule, not the limit, keeps the arm out of the body. Clinical ranges are planar
measurements; applying them as boxes on this Euler parametrisation is an approximation (a
limit on one angle does not depend on the others).

Segment lengths: fractions of stature H from the one table of body proportions,
:mod:`depth_mocap.rigs.anthropometry` (Drillis & Contini via Winter, with its sources and
derivations): shoulder (gleno-humeral) centres 0.210 H apart, hip-joint centres 0.105 H apart, upper arm 0.186 H, forearm 0.146 H,
hand 0.108 H, thigh 0.245 H, shin 0.246 H; the waist key-point (pelvis centre, Table 6.1) sits
0.585 H above the floor, the hip-joint centres 0.530 H, so the hips hang hip_drop = 0.055 H below
the waist in the pelvis frame (the simulator's CMU skeletons measure 0.06 H); torso = waist ->
shoulder-line centre = (0.818 - 0.585 - 0.025) H = 0.208 H (the shoulder centres sit 0.025 H below
the neck base); head = shoulder-line centre -> head centre = (0.025 + 0.052 + 0.130 / 2) H = 0.142 H.

Collision capsules: radii are fractions of H chosen slightly *inside* the skin (about 0.75-0.8
of the simulator's mean girths, which follow ANSUR II means; the leg capsules about 0.6, the
girth near the knee and ankle, since one cylinder per segment would otherwise keep walking legs
from passing each other) so that a relaxed standing pose is free of contact; they are avoidance
geometry, not a body surface.
"""
from __future__ import annotations

from .anthropometry import STATURE_RATIOS as _S

__all__ = [
    "ROOT_DOF_NAMES", "JOINT_DOF_NAMES", "DOF_NAMES", "N_DOF", "UPPER_BODY_DOF_NAMES",
    "BODY_NAMES", "UPPER_BODY_BODIES", "HINGES", "KEYPOINT_SITES", "CAPSULES", "EXCLUDED_PAIRS",
    "JOINT_LIMITS_DEG", "LENGTH_RATIOS", "RADIUS_RATIOS", "LIMIT_SOURCE",
]

ROOT_DOF_NAMES: tuple[str, ...] = ("root_tx", "root_ty", "root_tz", "root_rx", "root_ry", "root_rz")

#: (dof name, parent body or previous hinge's frame, offset from the parent frame's origin to the
#: hinge as ((dimension, (x, y, z) factor), ...) in the parent frame, hinge axis in the parent frame,
#: body whose frame this hinge completes or None for an intermediate hinge).
#: Offsets are sums of dimension * factor; a dimension is a :class:`BodyDimensions` field.
HINGES: tuple[tuple, ...] = (
    ("waist_flexion", "pelvis", (), (1.0, 0.0, 0.0), None),
    ("waist_lateral_bend", "waist_flexion", (), (0.0, 0.0, -1.0), None),
    ("waist_axial_rotation", "waist_lateral_bend", (), (0.0, 1.0, 0.0), "torso"),
    ("left_shoulder_abduction", "torso", (("shoulder_width_m", (0.5, 0.0, 0.0)), ("torso_m", (0.0, 1.0, 0.0))),
     (0.0, 0.0, 1.0), None),
    ("left_shoulder_flexion", "left_shoulder_abduction", (), (-1.0, 0.0, 0.0), None),
    ("left_shoulder_rotation", "left_shoulder_flexion", (), (0.0, 1.0, 0.0), "left_upper_arm"),
    ("left_elbow_flexion", "left_upper_arm", (("upper_arm_m", (0.0, -1.0, 0.0)),), (-1.0, 0.0, 0.0), "left_forearm"),
    ("right_shoulder_abduction", "torso", (("shoulder_width_m", (-0.5, 0.0, 0.0)), ("torso_m", (0.0, 1.0, 0.0))),
     (0.0, 0.0, -1.0), None),
    ("right_shoulder_flexion", "right_shoulder_abduction", (), (-1.0, 0.0, 0.0), None),
    ("right_shoulder_rotation", "right_shoulder_flexion", (), (0.0, -1.0, 0.0), "right_upper_arm"),
    ("right_elbow_flexion", "right_upper_arm", (("upper_arm_m", (0.0, -1.0, 0.0)),), (-1.0, 0.0, 0.0),
     "right_forearm"),
    # the hip joints sit a third of the hip drop (~0.018 H) in front of the waist: the simulator's
    # ground truth has them 2.9 cm ahead of the waist for a 1.62 m subject in T-pose, and a model with
    # them on the trunk axis draws the dense fit's waist 4-5 cm back
    ("left_hip_flexion", "pelvis", (("hip_width_m", (0.5, 0.0, 0.0)), ("hip_drop_m", (0.0, -1.0, 0.33))), (-1.0, 0.0, 0.0), None),
    ("left_hip_abduction", "left_hip_flexion", (), (0.0, 0.0, 1.0), None),
    ("left_hip_rotation", "left_hip_abduction", (), (0.0, 1.0, 0.0), "left_thigh"),
    ("left_knee_flexion", "left_thigh", (("thigh_m", (0.0, -1.0, 0.0)),), (1.0, 0.0, 0.0), "left_shin"),
    ("right_hip_flexion", "pelvis", (("hip_width_m", (-0.5, 0.0, 0.0)), ("hip_drop_m", (0.0, -1.0, 0.33))), (-1.0, 0.0, 0.0), None),
    ("right_hip_abduction", "right_hip_flexion", (), (0.0, 0.0, -1.0), None),
    ("right_hip_rotation", "right_hip_abduction", (), (0.0, -1.0, 0.0), "right_thigh"),
    ("right_knee_flexion", "right_thigh", (("thigh_m", (0.0, -1.0, 0.0)),), (1.0, 0.0, 0.0), "right_shin"),
)

JOINT_DOF_NAMES: tuple[str, ...] = tuple(h[0] for h in HINGES)
DOF_NAMES: tuple[str, ...] = ROOT_DOF_NAMES + JOINT_DOF_NAMES
N_DOF = len(DOF_NAMES)  # 25
UPPER_BODY_DOF_NAMES: tuple[str, ...] = ROOT_DOF_NAMES + tuple(
    n for n in JOINT_DOF_NAMES if "shoulder" in n or "elbow" in n)

#: Rigid bodies (segment frames), parents before children.
BODY_NAMES: tuple[str, ...] = (
    "pelvis", "torso",
    "left_upper_arm", "left_forearm", "right_upper_arm", "right_forearm",
    "left_thigh", "left_shin", "right_thigh", "right_shin",
)
UPPER_BODY_BODIES: tuple[str, ...] = BODY_NAMES[:6]

#: Key-point -> (body, offset in the body frame as ((dimension, factor), ...)), in
#: ``core.keypoints.KEYPOINT_NAMES`` order. Joint centres sit at the hinge origins.
KEYPOINT_SITES: tuple[tuple, ...] = (
    ("head", "torso", (("torso_m", (0.0, 1.0, 0.0)), ("head_m", (0.0, 1.0, 0.0)))),
    ("waist", "pelvis", ()),
    ("left_shoulder", "left_upper_arm", ()),
    ("right_shoulder", "right_upper_arm", ()),
    ("left_elbow", "left_forearm", ()),
    ("right_elbow", "right_forearm", ()),
    ("left_wrist", "left_forearm", (("forearm_m", (0.0, -1.0, 0.0)),)),
    ("right_wrist", "right_forearm", (("forearm_m", (0.0, -1.0, 0.0)),)),
    ("left_hip", "left_thigh", ()),
    ("right_hip", "right_thigh", ()),
    ("left_knee", "left_shin", ()),
    ("right_knee", "right_shin", ()),
    ("left_ankle", "left_shin", (("shin_m", (0.0, -1.0, 0.0)),)),
    ("right_ankle", "right_shin", (("shin_m", (0.0, -1.0, 0.0)),)),
)

#: Collision capsules: (name, body, end 0, end 1, radius dimension). Ends as offsets in the body
#: frame. The forearm capsule runs on past the wrist by half a hand (the palm).
CAPSULES: tuple[tuple, ...] = (
    ("pelvis", "pelvis", (("hip_width_m", (0.25, 0.0, 0.0)), ("hip_drop_m", (0.0, -0.5, 0.0))),
     (("hip_width_m", (-0.25, 0.0, 0.0)), ("hip_drop_m", (0.0, -0.5, 0.0))), "pelvis_r_m"),
    ("torso", "torso", (("torso_m", (0.0, 0.25, 0.0)),), (("torso_m", (0.0, 0.75, 0.0)),), "torso_r_m"),
    ("head", "torso", (("torso_m", (0.0, 1.0, 0.0)), ("head_m", (0.0, 1.0, 0.0))),
     (("torso_m", (0.0, 1.0, 0.0)), ("head_m", (0.0, 1.0, 0.0))), "head_r_m"),
    ("left_upper_arm", "left_upper_arm", (), (("upper_arm_m", (0.0, -1.0, 0.0)),), "upper_arm_r_m"),
    ("left_forearm", "left_forearm", (), (("forearm_m", (0.0, -1.0, 0.0)), ("hand_m", (0.0, -0.5, 0.0))),
     "forearm_r_m"),
    ("right_upper_arm", "right_upper_arm", (), (("upper_arm_m", (0.0, -1.0, 0.0)),), "upper_arm_r_m"),
    ("right_forearm", "right_forearm", (), (("forearm_m", (0.0, -1.0, 0.0)), ("hand_m", (0.0, -0.5, 0.0))),
     "forearm_r_m"),
    ("left_thigh", "left_thigh", (), (("thigh_m", (0.0, -1.0, 0.0)),), "thigh_r_m"),
    ("left_shin", "left_shin", (), (("shin_m", (0.0, -1.0, 0.0)),), "shin_r_m"),
    ("right_thigh", "right_thigh", (), (("thigh_m", (0.0, -1.0, 0.0)),), "thigh_r_m"),
    ("right_shin", "right_shin", (), (("shin_m", (0.0, -1.0, 0.0)),), "shin_r_m"),
)

#: Capsule pairs never tested besides those on one body or on bodies joined by a joint
#: (parent/child): the torso and the thighs both hang on the pelvis and overlap at the hips.
EXCLUDED_PAIRS: tuple[tuple[str, str], ...] = (
    ("torso", "left_thigh"), ("torso", "right_thigh"),
    # a hanging arm's hand rests beside its own thigh (axes ~0.05 H apart, less than the summed radii
    # plus the critical distance): avoidance there would only damp the arm swing of walking
    ("left_forearm", "left_thigh"), ("right_forearm", "right_thigh"),
)

#: (lower, upper) degrees, see the module notes (AAOS 1965 / Greene & Heckman 1994).
JOINT_LIMITS_DEG: dict[str, tuple[float, float]] = {
    "waist_flexion": (-25.0, 80.0),
    "waist_lateral_bend": (-35.0, 35.0),
    "waist_axial_rotation": (-45.0, 45.0),
    "left_shoulder_abduction": (-40.0, 180.0),
    "left_shoulder_flexion": (-60.0, 180.0),
    "left_shoulder_rotation": (-70.0, 90.0),
    "left_elbow_flexion": (0.0, 150.0),
    "right_shoulder_abduction": (-40.0, 180.0),
    "right_shoulder_flexion": (-60.0, 180.0),
    "right_shoulder_rotation": (-70.0, 90.0),
    "right_elbow_flexion": (0.0, 150.0),
    "left_hip_flexion": (-30.0, 120.0),
    "left_hip_abduction": (-30.0, 45.0),
    "left_hip_rotation": (-45.0, 45.0),
    "left_knee_flexion": (0.0, 135.0),
    "right_hip_flexion": (-30.0, 120.0),
    "right_hip_abduction": (-30.0, 45.0),
    "right_hip_rotation": (-45.0, 45.0),
    "right_knee_flexion": (0.0, 135.0),
}
LIMIT_SOURCE = ("AAOS (1965) 'Joint Motion: Method of Measuring and Recording', averages as in "
                "Greene & Heckman (1994); shoulder adduction -40 deg after Kapandji vol. 1")

#: The tracking model's segment lengths as fractions of stature, from the one table of body
#: proportions (:data:`~depth_mocap.rigs.anthropometry.STATURE_RATIOS`; see the module notes).
LENGTH_RATIOS: dict[str, float] = {
    "shoulder_width_m": _S["shoulder_width_m"], "hip_width_m": _S["hip_width_m"],
    "hip_drop_m": _S["waist_to_hips_m"], "torso_m": _S["waist_to_shoulders_m"],
    "head_m": _S["shoulders_to_head_centre_m"],
    "upper_arm_m": _S["upper_arm_m"], "forearm_m": _S["forearm_m"], "hand_m": _S["hand_m"],
    "thigh_m": _S["thigh_m"], "shin_m": _S["shin_m"],
}
#: Collision-capsule radii as fractions of stature (inside the skin, see module notes).
RADIUS_RATIOS: dict[str, float] = {
    "pelvis_r_m": 0.050, "torso_r_m": 0.060, "head_r_m": 0.050, "upper_arm_r_m": 0.021,
    "forearm_r_m": 0.017, "thigh_r_m": 0.027, "shin_r_m": 0.020,
}
