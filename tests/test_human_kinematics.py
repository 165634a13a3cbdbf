"""Human model (rigs.human / core.human.model) and its kinematics: shapes, limits, FD Jacobians."""
from __future__ import annotations

import numpy as np
import pytest

from depth_mocap.core.errors import ConfigError
from depth_mocap.core.human import (
    DOF_NAMES, N_DOF, BodyDimensions, HumanModel, HumanPose, capsule_segments, fit_body_dimensions,
    forward_keypoints, forward_kinematics, keypoint_jacobian, point_jacobian,
)
from depth_mocap.core.kin.so3 import exp_so3, log_so3, matrix_to_quat_wxyz, quat_wxyz_to_matrix
from depth_mocap.core.keypoints import KEYPOINT_INDEX
from depth_mocap.rigs import human as rig

HEIGHTS = (1.45, 1.75, 2.0)


def test_dof_split_is_25():
    assert N_DOF == 25 and len(DOF_NAMES) == 25 and len(set(DOF_NAMES)) == 25
    assert len(rig.UPPER_BODY_DOF_NAMES) == 14
    assert set(rig.JOINT_LIMITS_DEG) == set(rig.JOINT_DOF_NAMES)
    for lo, hi in rig.JOINT_LIMITS_DEG.values():
        assert lo < hi
    assert HumanModel.build(body="upper").n_active_dof == 14


def test_neutral_keypoints_match_dimensions():
    d = BodyDimensions.from_height(1.75)
    m = HumanModel.build(d)
    kp = forward_keypoints(m, m.neutral_pose(root_pos_m=(0, 0, 0), R_world_pelvis=np.eye(3)))
    k = KEYPOINT_INDEX
    assert np.allclose(kp[k["waist"]], 0)
    assert np.isclose(np.linalg.norm(kp[k["left_shoulder"]] - kp[k["right_shoulder"]]), d.shoulder_width_m)
    assert np.isclose(np.linalg.norm(kp[k["left_elbow"]] - kp[k["left_wrist"]]), d.forearm_m)
    assert np.isclose(np.linalg.norm(kp[k["right_knee"]] - kp[k["right_ankle"]]), d.shin_m)
    assert kp[k["left_shoulder"], 0] > 0 and kp[k["head"], 1] > kp[k["left_shoulder"], 1] > 0  # x left, y up
    assert kp[k["left_ankle"], 1] < kp[k["left_knee"], 1] < 0


@pytest.mark.parametrize("dof,moving,direction", [
    ("left_shoulder_flexion", "left_wrist", (0, 0, 1)),      # arm forward
    ("left_shoulder_abduction", "left_wrist", (1, 0, 0)),    # arm out to the left
    ("right_shoulder_abduction", "right_wrist", (-1, 0, 0)),
    ("left_hip_flexion", "left_ankle", (0, 0, 1)),
    ("right_hip_abduction", "right_ankle", (-1, 0, 0)),
    ("waist_flexion", "head", (0, 0, 1)),
    ("waist_lateral_bend", "head", (1, 0, 0)),
])
def test_positive_directions(dof, moving, direction):
    m = HumanModel.build()
    j = np.zeros(19)
    p0 = forward_keypoints(m, HumanPose(np.zeros(3), (1, 0, 0, 0), j))
    j[DOF_NAMES.index(dof) - 6] = 0.3
    p1 = forward_keypoints(m, HumanPose(np.zeros(3), (1, 0, 0, 0), j))
    dp = p1[KEYPOINT_INDEX[moving]] - p0[KEYPOINT_INDEX[moving]]
    assert dp @ np.asarray(direction, float) > 0.5 * np.linalg.norm(dp)


def test_knee_and_elbow_bend_the_right_way():
    m = HumanModel.build()
    j = np.zeros(19)
    j[DOF_NAMES.index("left_knee_flexion") - 6] = 1.0
    j[DOF_NAMES.index("left_elbow_flexion") - 6] = 1.0
    kp = forward_keypoints(m, HumanPose(np.zeros(3), (1, 0, 0, 0), j))
    assert kp[KEYPOINT_INDEX["left_ankle"], 2] < -0.1   # heel goes back
    assert kp[KEYPOINT_INDEX["left_wrist"], 2] > 0.1    # hand comes forward


def _fd_jacobian(model, pose, f, eps=1e-6):
    cols = []
    for i in range(N_DOF):
        v = np.zeros(N_DOF)
        v[i] = eps
        cols.append((f(pose.retract(v)) - f(pose.retract(-v))).ravel() / (2 * eps))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("height", HEIGHTS)
@pytest.mark.parametrize("body", ["full", "upper"])
def test_keypoint_jacobian_matches_finite_differences(height, body):
    m = HumanModel.build(BodyDimensions.from_height(height), body=body)
    rng = np.random.default_rng(int(height * 100))
    for _ in range(5):
        pose = m.random_pose(rng, margin=1e-3)
        J = keypoint_jacobian(m, pose)
        Jfd = _fd_jacobian(m, pose, lambda p: forward_keypoints(m, p)) * m.active_dof
        assert J.shape == (42, 25)
        assert np.abs(J - Jfd).max() < 1e-6, np.abs(J - Jfd).max()


def test_point_jacobian_on_capsule_ends():
    m = HumanModel.build(BodyDimensions.from_height(1.6))
    rng = np.random.default_rng(3)
    pose = m.random_pose(rng)

    def ends(p):
        return capsule_segments(m, forward_kinematics(m, p)).reshape(-1, 3)

    st = forward_kinematics(m, pose)
    pts = ends(pose)
    bodies = np.repeat(m.capsule_body, 2)
    J = point_jacobian(m, st, bodies, pts).reshape(-1, N_DOF)
    Jfd = _fd_jacobian(m, pose, ends)
    assert np.abs(J - Jfd).max() < 1e-6


def test_rotation_helpers_round_trip():
    rng = np.random.default_rng(0)
    for w in [np.zeros(3), np.array([1e-9, 0, 0]), np.array([0, np.pi - 1e-6, 0]), *rng.normal(size=(20, 3))]:
        R = exp_so3(w)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.allclose(exp_so3(log_so3(R)), R, atol=1e-9)
        assert np.allclose(quat_wxyz_to_matrix(matrix_to_quat_wxyz(R)), R, atol=1e-12)
    pose = HumanPose.from_q(np.r_[rng.normal(size=6), np.zeros(19)])
    assert np.allclose(HumanPose.from_q(pose.q).q, pose.q)


def test_malformed_inputs():
    with pytest.raises(ConfigError, match="body must be one of"):
        HumanModel.build(body="legs")
    with pytest.raises(ConfigError, match="valid"):
        BodyDimensions.from_height(1.7, elbow_m=0.3)
    with pytest.raises(ConfigError, match="outside"):
        BodyDimensions.from_height(7.0)
    with pytest.raises(ConfigError, match="absurd"):
        BodyDimensions.from_height(1.7, forearm_m=0.9)
    with pytest.raises(ConfigError):
        HumanPose(np.zeros(3), np.zeros(4), np.zeros(19))
    with pytest.raises(ConfigError, match="DOF"):
        HumanModel.build().dof_index("left_wrist_flexion")


def test_fit_body_dimensions_recovers_lengths():
    true = BodyDimensions.from_height(1.62, forearm_m=0.26, thigh_m=0.43)
    m = HumanModel.build(true)
    rng = np.random.default_rng(1)
    P = np.stack([forward_keypoints(m, m.random_pose(rng)) for _ in range(8)])
    P += rng.normal(scale=0.005, size=P.shape)
    fit = fit_body_dimensions(P)
    for name in rig.LENGTH_RATIOS:
        if name != "hand_m":
            assert abs(getattr(fit, name) - getattr(true, name)) < 0.01, name


def test_neutral_pose_is_collision_free():
    from depth_mocap.core.human.collision import capsule_distances
    for h in HEIGHTS:
        m = HumanModel.build(BodyDimensions.from_height(h))
        res = capsule_distances(m, forward_kinematics(m, m.neutral_pose()))
        assert res.distance_m.min() > 0.0, (h, res.distance_m.min())
