"""The body proportions: one table of fractions of stature H that every part of the package uses.

Landmark heights and segment lengths: Drillis & Contini (1966), "Body segment parameters",
NYU Report 1166-03, as reproduced in D. A. Winter, "Biomechanics and Motor Control of Human
Movement", 4th ed. (2009), Fig. 4.1: vertex 1.000, chin 0.870, shoulder (acromion level)
0.818, hip joint 0.530, knee 0.285, ankle 0.039; upper arm 0.186, forearm 0.146, hand 0.108;
foot length (heel to toe tip) 0.152; biacromial breadth 0.259, hip breadth 0.191.

Derived here, each named for what it measures:

- the gleno-humeral joint centres sit 0.025 H below the shoulder line (0.793 H) and 0.210 H
  apart (the biacromial breadth less about 0.025 H per side);
- the hip-joint centres 0.105 H apart (Bell et al. 1990: each about 14 % of the inter-ASIS
  width medial of the ASIS, ~0.18 m for a 1.75 m adult; CMU subject 2's skeleton has 0.187 m at
  1.59 m);
- the waist (pelvis centre, the waist key-point of Table 6.1, the lumbosacral joint) 0.585 H,
  0.055 H above the hip-joint centres; the crotch 0.480 H;
- thigh = hip joint - knee = 0.245 H, shin = knee - ankle = 0.246 H; the ankle centre to the toe
  tip 0.120 H (the foot length less ~0.040 H behind the ankle, 0.039 H above the sole).

Girths (half widths, half depths, radii): approximate adult means of the order of the ANSUR II
(2012) values (circumferences / 2 pi, breadths / 2) divided by stature and rounded; the head's
barely follows the body's build.

Each model takes the quantities it needs from this table by name: the tracking model
(:mod:`depth_mocap.rigs.human`), the detector's calibration priors
(:mod:`depth_mocap.core.detect.body`) and the simulator's capsule bodies
(:mod:`depth_mocap.core.sim.body`).
"""
from __future__ import annotations

__all__ = ["STATURE_RATIOS", "ratio"]


def _r(x: float) -> float:
    """A derived ratio rounded to the table's three decimals (the value a literal would have)."""
    return round(x, 3)


_H = {
    "vertex_h": 1.000, "chin_h": 0.870, "shoulder_top_h": 0.818, "shoulder_joint_h": 0.793,
    "waist_h": 0.585, "hip_joint_h": 0.530, "crotch_h": 0.480, "knee_h": 0.285, "ankle_h": 0.039,
}

#: Fractions of stature. ``*_h``: heights above the floor of the upright body's landmarks;
#: ``*_m``: lengths between joint centres, breadths, half widths and radii.
STATURE_RATIOS: dict[str, float] = {
    **_H,
    # segments between joint centres
    "upper_arm_m": 0.186, "forearm_m": 0.146, "hand_m": 0.108,
    "thigh_m": _r(_H["hip_joint_h"] - _H["knee_h"]),                  # 0.245
    "shin_m": _r(_H["knee_h"] - _H["ankle_h"]),                       # 0.246
    "ankle_height_m": _H["ankle_h"],
    "foot_length_m": 0.152,                                           # heel to toe tip
    "ankle_to_toe_m": 0.120,                                          # ankle centre to toe tip
    # trunk, neck and head
    "shoulder_drop_m": _r(_H["shoulder_top_h"] - _H["shoulder_joint_h"]),   # 0.025
    "waist_to_shoulders_m": _r(_H["shoulder_joint_h"] - _H["waist_h"]),    # 0.208: waist -> shoulder-joint line
    "hip_to_shoulder_top_m": _r(_H["shoulder_top_h"] - _H["hip_joint_h"]),  # 0.288
    "waist_to_hips_m": _r(_H["waist_h"] - _H["hip_joint_h"]),              # 0.055
    "neck_m": _r(_H["chin_h"] - _H["shoulder_top_h"]),                     # 0.052: shoulder line -> chin
    "head_m": _r(_H["vertex_h"] - _H["chin_h"]),                           # 0.130: chin -> vertex
    # shoulder-joint line centre -> head centre
    "shoulders_to_head_centre_m": _r((_H["shoulder_top_h"] - _H["shoulder_joint_h"])
                                     + (_H["chin_h"] - _H["shoulder_top_h"])
                                     + 0.5 * (_H["vertex_h"] - _H["chin_h"])),  # 0.142
    # breadths between joint centres, and bony breadths
    "shoulder_width_m": 0.210, "hip_width_m": 0.105, "biacromial_m": 0.259, "hip_breadth_m": 0.191,
    # girths
    "chest_half_width_m": 0.095, "chest_half_depth_m": 0.070,
    "waist_half_width_m": 0.088, "waist_half_depth_m": 0.065,
    "pelvis_half_width_m": 0.100, "pelvis_half_depth_m": 0.070,
    "head_half_width_m": 0.044, "head_half_depth_m": 0.056, "head_half_height_m": 0.065,
    "neck_r_m": 0.034, "upper_arm_r_m": 0.027, "forearm_r_m": 0.022, "hand_r_m": 0.016,
    "thigh_r_m": 0.046, "shin_r_m": 0.032, "foot_r_m": 0.021,
}


def ratio(name: str) -> float:
    """One entry of :data:`STATURE_RATIOS`; a clear error naming the valid entries otherwise."""
    try:
        return STATURE_RATIOS[name]
    except KeyError:
        raise KeyError(f"no body proportion {name!r}; known: {', '.join(sorted(STATURE_RATIOS))}") from None
