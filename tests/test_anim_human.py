"""core.anim.human / core.anim.skeleton: the human rig, solved poses as its animation (FK round
trips to 1e-6 m on real solved poses), basis <-> pose round trips, bad input."""
from __future__ import annotations

import numpy as np
import pytest

from anim_rigs import solved_sample_poses
from depth_mocap.core.anim import BoneAnimation, Skeleton
from depth_mocap.core.anim.human import (R_ARMATURE_MODEL, as_pose_track, body_frames_world, human_animation,
                                         human_skeleton, keypoints_world, skeleton_keypoints)
from depth_mocap.core.anim.skeleton import (basis_from_pose, basis_matrices, pose_from_basis, pose_matrices,
                                            skeleton_from_bones)
from depth_mocap.core.errors import ClipFormatError, ConfigError
from depth_mocap.core.frames import default_T_world_cam, transform_points
from depth_mocap.core.human.kinematics import forward_kinematics
from depth_mocap.core.human.model import BodyDimensions, HumanModel, HumanPose
from depth_mocap.core.human.track import PoseTrack
from depth_mocap.rigs import human_armature as arm


def test_skeleton_rest_pose_layout():
    dims = BodyDimensions.from_height(1.75)
    sk = human_skeleton(dims)
    assert sk.names == arm.BONE_NAMES and len(sk) == 19
    ends = np.concatenate([sk.heads_m, sk.tails_m])
    assert abs(ends[:, 2].min()) < 1e-12                                  # soles on the floor
    i = sk.index
    ankle = sk.heads_m[i("foot.L")]
    assert ankle[2] == pytest.approx(0.16 * dims.shin_m, abs=1e-12)
    assert sk.tails_m[i("foot.L"), 1] < ankle[1]                           # toes point -Y (facing -Y)
    assert sk.heads_m[i("upper_arm.L"), 0] > 0 > sk.heads_m[i("upper_arm.R"), 0]   # left is +X
    assert sk.length_m[i("thigh.L")] == pytest.approx(dims.thigh_m)
    assert sk.length_m[i("forearm.R")] == pytest.approx(dims.forearm_m)
    # rolls: x axis = the subject's left (+X) on trunk and limbs (the flexion axis), z up on clavicles
    for n in ("pelvis", "spine", "upper_arm.L", "forearm.R", "thigh.L", "shin.R", "foot.L"):
        assert np.allclose(sk.rest_matrix[i(n), :3, 0], (1, 0, 0), atol=1e-12), n
    for n in ("shoulder.L", "shoulder.R"):
        assert np.allclose(sk.rest_matrix[i(n), :3, 2], (0, 0, 1), atol=1e-12), n
    # connected chains: each limb bone's head is its parent's tail
    for child in ("forearm.L", "hand.L", "shin.R", "foot.R", "chest", "neck", "head", "upper_arm.L"):
        p = sk.parents[i(child)]
        assert np.allclose(sk.heads_m[i(child)], sk.tails_m[p], atol=1e-12), child


def test_batched_fk_matches_model_fk():
    model = HumanModel.build(BodyDimensions.from_height(1.68))
    rng = np.random.default_rng(3)
    poses = [model.random_pose(rng) for _ in range(20)]
    T = body_frames_world(model, np.array([p.root_pos_m for p in poses]), np.array([p.R_world_pelvis for p in poses]),
                          np.array([p.joint_angles_rad for p in poses]))
    worst = 0.0
    for k, p in enumerate(poses):
        st = forward_kinematics(model, p)
        worst = max(worst, np.abs(T[k, :, :3, :3] - st.R).max(), np.abs(T[k, :, :3, 3] - st.origin_m).max())
    print(f"\nbatched FK vs core.human.kinematics over 20 random poses: max difference {worst:.2e}")
    assert worst < 1e-12


def _poses_from_model(model: HumanModel, poses: list[HumanPose], valid=None, nan_root=()) -> PoseTrack:
    """A typed track of ``poses`` (default camera), ``valid`` frames (default all), NaN roots in ``nan_root``."""
    n = len(poses)
    p = np.array([p.root_pos_m for p in poses])
    p[list(nan_root)] = np.nan
    return PoseTrack(np.arange(n) / 30.0, p, np.array([p.root_quat_wxyz for p in poses]),
                     np.array([p.joint_angles_rad for p in poses]), np.zeros((n, 14, 3)), np.zeros(n), np.zeros(n),
                     np.zeros(n, np.int64), np.zeros(n), model.dims, model.body, pose_valid=valid, fps=30.0)


def test_round_trip_on_solved_sample_poses():
    """FK of the baked channels reproduces the model key-points mapped to the world."""
    d = solved_sample_poses()
    anim = human_animation(d)
    assert isinstance(anim, BoneAnimation) and len(anim) == len(d["root_pos_m"]) and anim.fps == 30.0
    P = pose_matrices(anim)
    K = skeleton_keypoints(anim.skeleton, P)
    ref = transform_points(d["T_world_cam"], d["keypoints_m"])          # the solver's own key-points
    kw = keypoints_world(d)
    e_ref, e_kw = np.nanmax(np.linalg.norm(K - ref, axis=2)), np.nanmax(np.linalg.norm(K - kw, axis=2))
    print(f"\nsolved sample clip ({len(anim)} frames): rig FK vs the solver's key-points in world max {e_ref:.2e} m, "
          f"vs keypoints_world {e_kw:.2e} m")
    assert e_ref < 1e-6 and e_kw < 1e-6
    # the subject stands on the floor of the clip's world (the ground truth's floor is z = 0)
    ankles = K[:, [12, 13], 2]
    print(f"  ankle height over the clip: min {100 * ankles.min():.1f} cm, median {100 * np.median(ankles):.1f} cm")
    assert -0.05 < ankles.min() < 0.15
    # quaternions: unit and sign-continuous; only the pelvis has a location
    q = anim.quat_wxyz
    assert np.allclose(np.linalg.norm(q, axis=2), 1.0)
    assert np.all(np.sum(q[1:] * q[:-1], axis=2) >= 0)
    assert np.all(anim.location_m[:, 1:] == 0)
    assert set(np.array(anim.skeleton.names)[anim.animated]) == set(arm.ANIMATED_BONES)


def test_round_trip_random_poses_default_camera_and_invalid_frames():
    model = HumanModel.build(BodyDimensions.from_height(1.8))
    rng = np.random.default_rng(5)
    poses = [model.random_pose(rng) for _ in range(30)]
    valid = np.ones(30, bool)
    valid[[0, 7, 8, 29]] = False
    d = _poses_from_model(model, poses, valid, nan_root=[7])  # invalid frames may hold NaN; the default camera
    anim = human_animation(d)
    assert np.array_equal(anim.valid, valid)
    assert np.all(np.isfinite(anim.quat_wxyz)) and np.all(np.isfinite(anim.location_m))
    K = skeleton_keypoints(anim.skeleton, pose_matrices(anim))
    T = default_T_world_cam(1.0)
    ref = np.array([transform_points(T, forward_kinematics(model, p).keypoints_m) for p in poses])
    v = anim.valid
    err = np.abs(K[v] - ref[v]).max()
    print(f"\n30 random poses, default camera: rig FK vs model FK max {err:.2e} m")
    assert err < 1e-9
    assert np.isnan(keypoints_world(d)[~v]).all()


def test_neutral_pose_is_rest_basis():
    model = HumanModel.build(BodyDimensions.from_height(1.7))
    R = default_T_world_cam(1.0)[:3, :3].T @ R_ARMATURE_MODEL       # facing -Y in the world
    pose = model.neutral_pose((0.0, 0.2, 2.5), R)
    anim = human_animation(_poses_from_model(model, [pose, pose]))
    assert np.allclose(anim.quat_wxyz[..., 0], 1.0, atol=1e-12)


def test_upper_body_mode_keeps_legs_at_rest():
    model = HumanModel.build(BodyDimensions.from_height(1.7), body="upper")
    rng = np.random.default_rng(2)
    poses = [model.random_pose(rng) for _ in range(5)]
    d = _poses_from_model(model, poses)
    anim = human_animation(d)
    legs = [anim.skeleton.index(n) for n in ("thigh.L", "shin.R", "foot.L")]
    assert not anim.animated[legs].any()
    K = keypoints_world(d)
    assert np.isnan(K[:, 8:]).all() and np.isfinite(K[:, :8]).all()


def test_basis_pose_round_trip_random():
    rng = np.random.default_rng(0)
    sk = human_skeleton(BodyDimensions.from_height(1.6))
    n, b = 50, len(sk)
    q = rng.normal(size=(n, b, 4))
    q /= np.linalg.norm(q, axis=2, keepdims=True)
    loc = rng.normal(scale=0.3, size=(n, b, 3))
    P = pose_from_basis(sk, basis_matrices(q, loc))
    q2, loc2 = basis_from_pose(sk, P)
    same = np.minimum(np.abs(q2 - q).max(-1), np.abs(q2 + q).max(-1))
    print(f"\nbasis -> pose -> basis on {n} random frames: quaternion {same.max():.2e}, location {np.abs(loc2 - loc).max():.2e}")
    assert same.max() < 1e-10 and np.abs(loc2 - loc).max() < 1e-10
    assert np.all(np.sum(q2[1:] * q2[:-1], axis=2) >= 0)          # continuous signs
    anim = BoneAnimation(sk, 30.0, q2, loc2, np.ones(b, bool), np.ones(n, bool))
    assert np.abs(pose_matrices(anim) - P).max() < 1e-10
    # identity basis -> rest matrices
    rest = pose_from_basis(sk, np.broadcast_to(np.eye(4), (1, b, 4, 4)))[0]
    assert np.abs(rest - sk.rest_matrix).max() < 1e-12


def test_skeleton_from_bones_and_bad_shapes():
    sk = skeleton_from_bones(["a", "b"], [None, "a"], [[0, 0, 0], [0, 0, 1]], [[0, 0, 1], [1, 0, 1]])
    assert isinstance(sk, Skeleton) and sk.length_m.tolist() == [1.0, 1.0]
    with pytest.raises(ConfigError, match="at least 1 um"):
        skeleton_from_bones(["a"], [None], [[0, 0, 0]], [[0, 0, 0]])
    with pytest.raises(ConfigError, match=r"\(N, 2, 4, 4\)"):
        basis_from_pose(sk, np.zeros((3, 3, 4, 4)))
    with pytest.raises(ConfigError, match="NaN"):
        basis_from_pose(sk, np.full((1, 2, 4, 4), np.nan))


def test_bad_poses_input():
    d = dict(solved_sample_poses())
    with pytest.raises(ConfigError, match="PoseTrack"):
        human_animation([1, 2, 3])
    bad = dict(d, root_pos_m=d["root_pos_m"][:, :2])
    with pytest.raises(ClipFormatError, match="root_pos_m"):
        human_animation(bad)
    nan = dict(d, joint_angles_rad=d["joint_angles_rad"].copy())
    nan["joint_angles_rad"][3, 2] = np.nan
    with pytest.raises(ClipFormatError, match="marked valid"):
        human_animation(nan)
    with pytest.raises(ConfigError, match="no frame"):
        human_animation(dict(d, pose_valid=np.zeros(len(d["pose_valid"]), bool)))
    missing = {k: v for k, v in d.items() if k != "segment_lengths_m"}
    with pytest.raises(ClipFormatError, match="segment_lengths_m"):
        human_animation(missing)
    with pytest.raises(ClipFormatError, match="rigid"):
        human_animation(dict(d, T_world_cam=np.diag([2.0, 1, 1, 1])))
    with pytest.raises(ConfigError, match="human rig"):
        human_animation(d, skeleton_from_bones(["a"], [None], [[0, 0, 0]], [[0, 0, 1]]))
    with pytest.raises(ConfigError, match="BodyDimensions"):
        human_skeleton("tall")
    # the arrays of a poses.npz and the typed track bake alike; the track's model makes the skeleton
    track = as_pose_track(d)
    assert track.dims.thigh_m > 0.3 and as_pose_track(track) is track
    assert human_skeleton(track.model()).heads_m.tolist() == human_skeleton(track.dims).heads_m.tolist()
    a, b = human_animation(d), human_animation(track)
    assert np.array_equal(a.quat_wxyz, b.quat_wxyz) and np.array_equal(a.location_m, b.location_m)
