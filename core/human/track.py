"""The pose track: one human pose per input frame, with the solver's per-frame diagnostics.

:class:`PoseTrack` is what the key-point solver (:class:`~.clik.ClikSolver`) and the dense
trackers return, what ``poses.npz`` holds and what the bakes read.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .model import BodyDimensions, HumanPose

__all__ = ["PoseTrack"]


@dataclass(frozen=True, eq=False)
class PoseTrack:
    """Poses per input frame (observation frame: the OpenCV camera for detector output).

    times_s: (N,); root_pos_m: (N, 3); root_quat_wxyz: (N, 4) pelvis orientation (body frame x left,
    y up, z forward); joint_angles_rad: (N, 19) in ``JOINT_DOF_NAMES`` order; keypoints_m: (N, 14, 3)
    model key-points; diagnostics per frame: min_distance_m (smallest collision-pair distance over
    the solver steps leading to the frame), limit_margin_rad, solver_steps, residual_m (RMS model -
    observed over the observed key-points at the frame, NaN if none).
    """

    times_s: np.ndarray
    root_pos_m: np.ndarray
    root_quat_wxyz: np.ndarray
    joint_angles_rad: np.ndarray
    keypoints_m: np.ndarray
    min_distance_m: np.ndarray
    limit_margin_rad: np.ndarray
    solver_steps: np.ndarray
    residual_m: np.ndarray
    dims: BodyDimensions
    body: str
    diagnostics: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.times_s)

    def pose(self, i: int) -> HumanPose:
        return HumanPose(self.root_pos_m[i], self.root_quat_wxyz[i], self.joint_angles_rad[i])
