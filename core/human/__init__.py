"""The 25-DOF human model and the constrained closed-loop inverse kinematics (thesis Ch. 4, App. A).

- :mod:`.model`: :class:`BodyDimensions`, :class:`HumanModel`, :class:`HumanPose`,
  :func:`fit_body_dimensions` (rig data in :mod:`depth_mocap.rigs.human`);
- :mod:`.kinematics`: forward kinematics of the 14 key-points and analytic Jacobians (Eq. 4.1);
- :mod:`.collision`: capsule-capsule distances between non-adjacent segments (App. A.1), with a
  python-fcl cross-check;
- :mod:`.clik`: :class:`ClikConfig`, :class:`ClikSolver`, :class:`PoseTrack` (Eq. 4.2-4.5, A.2-A.7),
  built on the kinematics kernel :mod:`depth_mocap.core.kin` (rotations, the damped least-squares
  step, joint-limit avoidance, collision redirection);
- :mod:`.solve`: :func:`solve_keypoints` (a detector's :class:`~depth_mocap.core.keypoints.KeypointTrack`
  -> :class:`SolveResult`, the model stage of ``depth-mocap track``), :class:`SolveConfig`.
"""
from __future__ import annotations

from .clik import ClikConfig, ClikSolver, PoseTrack, StepInfo, select_candidates
from .collision import CollisionResult, capsule_distances, fcl_capsule_distances, min_pair_distance
from .kinematics import KinematicState, capsule_segments, forward_keypoints, forward_kinematics, \
    keypoint_jacobian, point_jacobian
from .model import BODY_MODES, DOF_NAMES, JOINT_DOF_NAMES, N_DOF, R_CAM_BODY_FACING, BodyDimensions, HumanModel, \
    HumanPose, fit_body_dimensions
from .solve import SolveConfig, SolveResult, choose_dimensions, dimensions_from_calibration, solve_keypoints

__all__ = [
    "BodyDimensions", "HumanModel", "HumanPose", "BODY_MODES", "DOF_NAMES", "JOINT_DOF_NAMES", "N_DOF",
    "R_CAM_BODY_FACING", "fit_body_dimensions",
    "KinematicState", "forward_kinematics", "forward_keypoints", "keypoint_jacobian", "point_jacobian",
    "capsule_segments",
    "CollisionResult", "capsule_distances", "fcl_capsule_distances", "min_pair_distance",
    "ClikConfig", "ClikSolver", "PoseTrack", "StepInfo", "select_candidates",
    "SolveConfig", "SolveResult", "solve_keypoints", "choose_dimensions", "dimensions_from_calibration",
]
