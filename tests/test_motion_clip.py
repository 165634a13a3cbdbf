"""MotionClip, the standard skeleton and the rotation helpers."""
from __future__ import annotations

import dataclasses
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from depth_mocap.core.errors import ConfigError, MocapError, MotionFormatError
from depth_mocap.core.motion import (
    FOOT_JOINTS,
    SOLE_OFFSET_M,
    STANDARD_INDEX,
    STANDARD_JOINTS,
    STANDARD_PARENTS,
    MotionClip,
    heading_yaw_rad,
    load_motion,
)
from depth_mocap.core.kin.so3 import (
    euler_to_matrix,
    matrix_to_quat_wxyz,
    quat_wxyz_continuous,
    quat_wxyz_slerp,
    quat_wxyz_to_matrix,
    rotation_between_vectors,
)

FEET = [STANDARD_INDEX[n] for n in FOOT_JOINTS]
I = STANDARD_INDEX


@pytest.fixture(scope="module", params=["01_01.bvh", "02_01.amc"])
def clip(request, cmu_takes):
    return load_motion(cmu_takes / request.param)


# ------------------------------------------------------------------------------------------
# standard skeleton
# ------------------------------------------------------------------------------------------


def test_standard_skeleton_constants():
    assert len(STANDARD_JOINTS) == 22 and len(set(STANDARD_JOINTS)) == 22
    assert STANDARD_INDEX == {n: i for i, n in enumerate(STANDARD_JOINTS)}
    parent = {n: (None if p < 0 else STANDARD_JOINTS[p]) for n, p in zip(STANDARD_JOINTS, STANDARD_PARENTS)}
    assert parent["pelvis"] is None
    assert parent["spine"] == "pelvis" and parent["chest"] == "spine" and parent["neck"] == "chest"
    assert parent["head"] == "neck" and parent["head_top"] == "head"
    for side in ("left", "right"):
        assert parent[f"{side}_shoulder"] == "chest"
        assert parent[f"{side}_elbow"] == f"{side}_shoulder"
        assert parent[f"{side}_wrist"] == f"{side}_elbow"
        assert parent[f"{side}_hand"] == f"{side}_wrist"
        assert parent[f"{side}_hip"] == "pelvis"
        assert parent[f"{side}_knee"] == f"{side}_hip"
        assert parent[f"{side}_ankle"] == f"{side}_knee"
        assert parent[f"{side}_toe"] == f"{side}_ankle"
    assert all(p < i for i, p in enumerate(STANDARD_PARENTS))


# ------------------------------------------------------------------------------------------
# rotations
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("axes", ["XYZ", "ZYX", "YXZ", "ZXY", "XZY", "YZX", "ZY", "X", "XYX"])
@pytest.mark.parametrize("intrinsic", [True, False])
def test_euler_to_matrix_matches_scipy(axes, intrinsic):
    rng = np.random.default_rng(3)
    angles = rng.uniform(-np.pi, np.pi, size=(50, len(axes)))
    seq = axes.upper() if intrinsic else axes.lower()
    expected = Rotation.from_euler(seq, angles).as_matrix().reshape(50, 3, 3)
    np.testing.assert_allclose(euler_to_matrix(angles, axes, intrinsic=intrinsic), expected, atol=1e-12)


def test_euler_to_matrix_empty_axes_and_bad_input():
    np.testing.assert_array_equal(euler_to_matrix(np.zeros((4, 0)), ""), np.broadcast_to(np.eye(3), (4, 3, 3)))
    with pytest.raises(ValueError):
        euler_to_matrix(np.zeros((4, 2)), "XYZ")
    with pytest.raises(ValueError):
        euler_to_matrix(np.zeros(1), "W")


def test_quaternion_round_trips_and_near_identity():
    rs = Rotation.random(500, random_state=7)
    R = rs.as_matrix()
    q = matrix_to_quat_wxyz(R)
    assert np.all(q[:, 0] >= 0) and np.allclose(np.linalg.norm(q, axis=1), 1.0)
    ref = rs.as_quat()[:, [3, 0, 1, 2]]
    ref[ref[:, 0] < 0] *= -1
    np.testing.assert_allclose(q, ref, atol=1e-12)
    np.testing.assert_allclose(quat_wxyz_to_matrix(q), R, atol=1e-12)
    tiny = Rotation.from_rotvec(np.array([[1e-12, 0, 0], [0, -1e-9, 0], [0, 0, 0]])).as_matrix()
    q = matrix_to_quat_wxyz(tiny)
    assert np.all(np.isfinite(q)) and np.allclose(q[:, 0], 1.0)
    half_turns = np.stack([np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])])
    np.testing.assert_allclose(quat_wxyz_to_matrix(matrix_to_quat_wxyz(half_turns)), half_turns, atol=1e-12)


def test_slerp():
    q0 = matrix_to_quat_wxyz(np.eye(3))
    q1 = matrix_to_quat_wxyz(Rotation.from_euler("z", 120, degrees=True).as_matrix())
    t = np.linspace(0, 1, 7)
    q = quat_wxyz_slerp(q0, q1, t)
    angles = np.degrees(Rotation.from_quat(q[:, [1, 2, 3, 0]]).magnitude())
    np.testing.assert_allclose(angles, 120 * t, atol=1e-9)
    np.testing.assert_allclose(quat_wxyz_slerp(q0, -q1, 0.5), quat_wxyz_slerp(q0, q1, 0.5), atol=1e-12)  # shortest arc
    np.testing.assert_allclose(quat_wxyz_slerp(q1, q1 * (1 + 1e-12), 0.3), q1, atol=1e-12)  # no NaN when equal


def test_quat_continuity_and_rotation_between_vectors():
    q = matrix_to_quat_wxyz(Rotation.from_euler("x", np.linspace(0, 350, 20), degrees=True).as_matrix())
    c = quat_wxyz_continuous(q)
    assert np.all(np.sum(c[1:] * c[:-1], axis=1) > 0)
    np.testing.assert_allclose(np.abs(np.sum(c * q, axis=1)), 1.0)
    rng = np.random.default_rng(0)
    for a, b in list(rng.normal(size=(20, 2, 3))) + [(np.array([1.0, 0, 0]), np.array([-2.0, 0, 0]))]:
        R = rotation_between_vectors(a, b)
        np.testing.assert_allclose(R @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)


# ------------------------------------------------------------------------------------------
# the clip value type
# ------------------------------------------------------------------------------------------


def _plain_clip(n=5):
    """A hand-built clip without skeleton: two joints."""
    t = np.arange(n, dtype=float)
    q = np.tile([1.0, 0, 0, 0], (n, 2, 1))
    root = np.stack([t, 0 * t, 1 + 0 * t], axis=1)
    pos = np.stack([root, root + [0, 0, 0.5]], axis=1)
    std = np.repeat(root[:, None, :], 22, axis=1)
    return MotionClip("plain", 10.0, ("a", "b"), (-1, 0), q, root, pos, std)


def test_clip_validation_and_immutability():
    c = _plain_clip()
    assert c.n_frames == 5 and c.duration_s == pytest.approx(0.4)
    with pytest.raises(ValueError):
        c.positions_m[0, 0, 0] = 1.0  # read-only
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.fps = 30.0  # type: ignore[misc]
    bad = c.positions_m.copy()
    bad[2, 1, 0] = np.nan
    with pytest.raises(MotionFormatError, match="positions_m holds NaN"):
        dataclasses.replace(c, positions_m=bad)
    with pytest.raises(MotionFormatError, match=r"root_position_m has shape \(4, 3\), expected \(5, 3\)"):
        dataclasses.replace(c, root_position_m=c.root_position_m[:4])
    with pytest.raises(MotionFormatError, match="fps must be a positive"):
        dataclasses.replace(c, fps=0.0)
    with pytest.raises(MotionFormatError, match="exactly one root"):
        dataclasses.replace(c, parents=(-1, -1))
    assert issubclass(MotionFormatError, MocapError)
    with pytest.raises(ConfigError, match="has no skeleton"):
        c.with_tpose_hold()
    with pytest.raises(ConfigError, match=r"joints are \['a', 'b'\]"):
        c.joint_index("c")


def test_plain_clip_resample_is_linear():
    r = _plain_clip().resample(20.0)
    assert r.n_frames == 9 and r.fps == 20.0
    np.testing.assert_allclose(r.root_position_m[:, 0], np.arange(9) / 2)
    np.testing.assert_allclose(r.positions_m[:, 1, 2], 1.5)


def test_resample(clip):
    r = clip.resample(30.0)
    assert r.fps == 30.0
    assert r.n_frames == int(np.floor(clip.duration_s * 30 + 1e-9)) + 1
    assert r.duration_s == pytest.approx(clip.duration_s, abs=1 / 30)
    # frames that coincide with source frames (every 4th at 120 -> 30 Hz) are reproduced exactly
    np.testing.assert_allclose(r.positions_m, clip.positions_m[::4][: r.n_frames], atol=1e-9)
    np.testing.assert_allclose(r.standard_positions_m, clip.standard_positions_m[::4][: r.n_frames], atol=1e-9)
    dots = np.abs(np.sum(r.local_quat_wxyz * clip.local_quat_wxyz[::4][: r.n_frames], axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-9)
    # upsampling: midpoints lie between neighbours, bone lengths stay exact (FK after slerp)
    u = clip.slice(0, 50).resample(240.0)
    assert u.n_frames == 99
    mid = u.root_position_m[1::2]
    np.testing.assert_allclose(mid, 0.5 * (clip.root_position_m[:49] + clip.root_position_m[1:50]), atol=1e-12)
    par = np.array(u.parents[1:])
    lengths = np.linalg.norm(u.positions_m[:, 1:] - u.positions_m[:, par], axis=-1)
    assert np.abs(lengths - lengths[0]).max() < 1e-9
    with pytest.raises(ConfigError):
        clip.resample(0.0)


def test_slice(clip):
    s = clip.slice(10, 20)
    assert s.n_frames == 10
    np.testing.assert_array_equal(s.positions_m, clip.positions_m[10:20])
    np.testing.assert_array_equal(s.local_quat_wxyz, clip.local_quat_wxyz[10:20])
    assert clip.slice(-5, clip.n_frames).n_frames == 5
    assert clip.slice(0, 10**9).n_frames == clip.n_frames
    with pytest.raises(ConfigError, match="is empty"):
        clip.slice(20, 10)


def test_floor_aligned(clip):
    f = clip.floor_aligned()
    assert f.standard_positions_m[:, FEET, 2].min() == pytest.approx(SOLE_OFFSET_M, abs=1e-12)
    dz = f.root_position_m - clip.root_position_m
    np.testing.assert_allclose(dz[:, :2], 0.0)
    np.testing.assert_allclose(dz[:, 2], dz[0, 2])
    np.testing.assert_allclose(f.positions_m - clip.positions_m, np.broadcast_to([0, 0, dz[0, 2]], f.positions_m.shape),
                               atol=1e-12)
    np.testing.assert_array_equal(f.local_quat_wxyz, clip.local_quat_wxyz)
    assert clip.floor_aligned(0.0).standard_positions_m[:, FEET, 2].min() == pytest.approx(0.0, abs=1e-12)


def test_with_tpose_hold(clip):
    hold_s, blend_s = 1.0, 0.5
    h = clip.with_tpose_hold(hold_s, blend_s)
    n_hold, n_blend = round(hold_s * clip.fps), round(blend_s * clip.fps)
    n_pre = n_hold + n_blend
    assert h.n_frames == clip.n_frames + n_pre and h.fps == clip.fps
    np.testing.assert_allclose(h.positions_m[n_pre:], clip.positions_m, atol=1e-12)
    np.testing.assert_allclose(h.standard_positions_m[n_pre:], clip.standard_positions_m, atol=1e-12)
    # the hold is still
    still = np.broadcast_to(h.positions_m[0], h.positions_m[:n_hold].shape)
    np.testing.assert_allclose(h.positions_m[:n_hold], still, atol=1e-12)
    t = h.standard_positions_m[0]
    # arms horizontal and sideways, legs straight down
    for side in ("left", "right"):
        arm = [I[f"{side}_{j}"] for j in ("shoulder", "elbow", "wrist", "hand")]
        np.testing.assert_allclose(t[arm, 2], t[arm[0], 2], atol=1e-9)
        leg = [I[f"{side}_{j}"] for j in ("hip", "knee", "ankle")]
        np.testing.assert_allclose(t[leg, :2], np.broadcast_to(t[leg[0], :2], (3, 2)), atol=1e-9)
    # the subject's left: forward from the feet (toe - ankle), left = up x forward
    forward = (t[I["left_toe"]] - t[I["left_ankle"]]) + (t[I["right_toe"]] - t[I["right_ankle"]])
    forward[2] = 0.0
    left = np.cross([0.0, 0.0, 1.0], forward)
    assert np.dot(t[I["left_hand"]] - t[I["pelvis"]], left) > 0.5 * np.linalg.norm(left)
    assert np.dot(t[I["right_hand"]] - t[I["pelvis"]], left) < -0.5 * np.linalg.norm(left)
    # standing where and as frame 0 stands
    f0 = clip.standard_positions_m[0]
    np.testing.assert_allclose(h.root_position_m[0, :2], clip.root_position_m[0, :2], atol=1e-12)
    assert float(heading_yaw_rad(t)) == pytest.approx(float(heading_yaw_rad(f0)), abs=1e-9)
    assert t[FEET, 2].min() == pytest.approx(f0[FEET, 2].min(), abs=1e-9)
    # continuity: no jump anywhere in the hold + blend nor into frame 0
    step = np.linalg.norm(np.diff(h.positions_m[: n_pre + 1], axis=0), axis=-1).max(axis=1)
    print(f"{clip.name}: largest joint step in hold+blend {step.max() * 100:.2f} cm/frame")
    assert step.max() < 0.05  # metres per frame at 120 Hz (6 m/s)
    assert step[-1] < 0.01  # smoothstep: the blend arrives at frame 0 with near-zero velocity
    q = h.local_quat_wxyz
    assert np.all(np.sum(q[1:] * q[:-1], axis=-1) > 0)  # continuous signs
    assert np.all(np.isfinite(h.positions_m))
    # no hold requested -> the same clip
    assert clip.with_tpose_hold(0.0, 0.0) is clip
    assert clip.with_tpose_hold(0.0, 0.25).n_frames == clip.n_frames + round(0.25 * clip.fps)
    with pytest.raises(ConfigError):
        clip.with_tpose_hold(-1.0)


def test_tpose_hold_after_floor_alignment_stands_on_floor(clip):
    f = clip.floor_aligned()
    h = f.with_tpose_hold()
    assert h.standard_positions_m[0, FEET, 2].min() >= SOLE_OFFSET_M - 1e-9
