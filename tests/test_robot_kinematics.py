"""RobotModel kinematics: vectorised FK, geometric point Jacobians vs finite differences, adjacency."""
from __future__ import annotations

import numpy as np
import pytest

from depth_mocap.core.errors import RobotModelError
from depth_mocap.core.robot import example_robot_data_dir, example_robot_path, load_urdf
from depth_mocap.core.robot.model import rotation_about_axis

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
ASIMO = ROOT / "rigs" / "robots" / "asimo_like.urdf"
needs_erd = pytest.mark.skipif(example_robot_data_dir() is None, reason="example-robot-data is not installed")


def _models():
    out = [("asimo_like", load_urdf(ASIMO), "left_hand", (0.0, 0.02, -0.08))]
    if example_robot_data_dir() is not None:
        out.append(("g1", load_urdf(example_robot_path("g1_description/urdf/g1_29dof_rev_1_0.urdf")),
                    "left_wrist_yaw_link", (0.05, 0.0, 0.01)))
        out.append(("talos_full", load_urdf(example_robot_path("talos_data/robots/talos_full_v2.urdf")),
                    "gripper_left_fingertip_1_link", (0.0, 0.01, 0.02)))
    return out


MODELS = _models()


def _random_q(m, n, seed):
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(m.lower), m.lower, -np.pi)
    hi = np.where(np.isfinite(m.upper), m.upper, np.pi)
    return rng.uniform(lo, hi, (n, m.n_joints))


def _random_base(rng):
    axis = rng.normal(size=3)
    B = np.eye(4)
    B[:3, :3] = rotation_about_axis(axis / np.linalg.norm(axis), rng.uniform(-2, 2))
    B[:3, 3] = rng.normal(size=3)
    return B


@pytest.mark.parametrize("name,m,link,pt", MODELS, ids=[x[0] for x in MODELS])
def test_fk_batched_equals_single_and_is_rigid(name, m, link, pt):
    q = _random_q(m, 5, 1)
    T = m.fk(q)
    assert T.shape == (5, m.n_links, 4, 4) and np.all(np.isfinite(T))
    for i in range(5):
        assert np.allclose(m.fk(q[i])[0], T[i], atol=1e-12)
    R = T[..., :3, :3]
    assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0, atol=1e-9)
    # a base pose moves every link rigidly
    B = _random_base(np.random.default_rng(2))
    assert np.allclose(m.fk(q, B), B @ T, atol=1e-10)


@pytest.mark.parametrize("name,m,link,pt", MODELS, ids=[x[0] for x in MODELS])
def test_point_jacobian_matches_finite_differences(name, m, link, pt):
    rng = np.random.default_rng(3)
    B = _random_base(rng)
    for q in _random_q(m, 3, 4):
        p, J = m.point_jacobian(q, link, pt, base_T=B, with_base=True)
        assert J.shape == (1, 3, 6 + m.n_joints)
        h = 1e-6
        Jfd = np.zeros((3, m.n_joints))
        for k in range(m.n_joints):
            dq = np.zeros(m.n_joints)
            dq[k] = h
            Jfd[:, k] = (m.point_jacobian(q + dq, link, pt, B)[0][0] - m.point_jacobian(q - dq, link, pt, B)[0][0]) / (2 * h)
        assert np.abs(J[0, :, 6:] - Jfd).max() < 1e-6, np.abs(J[0, :, 6:] - Jfd).max()
        assert np.abs(Jfd).max() > 0.05                                    # the chain really moves the point
        # base columns: world linear velocity of the root origin, then world angular velocity
        # (a rotation about the root origin: R -> exp(w) R, the root position unchanged)
        for k in range(6):
            Bp, Bm = B.copy(), B.copy()
            for Bx, sgn in ((Bp, 1.0), (Bm, -1.0)):
                if k < 3:
                    Bx[k, 3] += sgn * h
                else:
                    Bx[:3, :3] = rotation_about_axis(np.eye(3)[k - 3], sgn * h) @ B[:3, :3]
            fd = (m.point_jacobian(q, link, pt, Bp)[0][0] - m.point_jacobian(q, link, pt, Bm)[0][0]) / (2 * h)
            assert np.abs(J[0, :, k] - fd).max() < 1e-6, (k, J[0, :, k], fd)


def test_mimic_joint_adds_to_master_column():
    m = [x for x in MODELS if x[0] == "talos_full"]
    if not m:
        pytest.skip("example-robot-data is not installed")
    m = m[0][1]
    g = m.joint_index["gripper_left_joint"]
    _, J = m.point_jacobian(m.neutral_q(), "gripper_left_fingertip_1_link", (0, 0.01, 0.02))
    assert np.linalg.norm(J[0, :, g]) > 1e-3


def test_bad_q_is_a_clear_error():
    m = load_urdf(ASIMO)
    with pytest.raises(RobotModelError, match=r"q must have shape \(27,\)"):
        m.fk(np.zeros(5))
    with pytest.raises(RobotModelError, match="NaN"):
        m.fk(np.full(27, np.nan))
    with pytest.raises(RobotModelError, match="no link 'nose'"):
        m.point_jacobian(np.zeros(27), "nose")


def test_adjacent_pairs_merge_fixed_joints():
    m = load_urdf(ASIMO)
    adj = m.adjacent_link_pairs()
    assert ("left_forearm", "left_upper_arm") in adj and ("pelvis", "torso") in adj
    assert ("left_hand", "left_upper_arm") not in adj and ("pelvis", "left_thigh") not in adj
    assert m.joints_between("pelvis", "left_thigh") == 3 and m.joints_between("left_hand", "right_hand") == 12
    if example_robot_data_dir() is None:
        return
    g1 = load_urdf(example_robot_path("g1_description/urdf/g1_29dof_rev_1_0.urdf"))
    adj = g1.adjacent_link_pairs()
    # pelvis_contour_link is fixed to the pelvis, so it is adjacent to both hips and the waist
    assert ("left_hip_pitch_link", "pelvis_contour_link") in adj and ("pelvis", "pelvis_contour_link") in adj
    assert ("pelvis_contour_link", "waist_yaw_link") in adj
    # head_link and logo_link are fixed to the torso: adjacent to the torso's neighbours too
    assert ("head_link", "left_shoulder_pitch_link") in adj
