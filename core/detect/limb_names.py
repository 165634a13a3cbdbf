"""The four limbs the detector labels and fits (thesis Sec. 3.2.6-3.2.7): their names in label order,
their key-points, and the label ids of the head and the trunk."""
from __future__ import annotations

__all__ = ["LIMBS", "LIMB_KEYPOINTS", "LABEL_HEAD", "LABEL_TRUNK"]

#: limb names in label order (label id = 3 + index; 1 = head, 2 = trunk)
LIMBS = ("left_arm", "right_arm", "left_leg", "right_leg")
#: key-point indices (KEYPOINT_NAMES) of each limb's root, middle and end joint
LIMB_KEYPOINTS = {"left_arm": (2, 4, 6), "right_arm": (3, 5, 7), "left_leg": (8, 10, 12), "right_leg": (9, 11, 13)}
LABEL_HEAD, LABEL_TRUNK = 1, 2
