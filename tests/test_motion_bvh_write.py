"""BVH writer of the human model (core.motion.bvh_write) round-tripped through the repo's BVH reader."""
from __future__ import annotations

import numpy as np
import pytest

from depth_mocap.core.errors import ConfigError
from depth_mocap.core.frames import T_BCAM_CAM
from depth_mocap.core.human import BodyDimensions, HumanModel, forward_keypoints
from depth_mocap.core.keypoints import KEYPOINT_NAMES
from depth_mocap.core.motion.bvh import load_bvh, parse_bvh
from depth_mocap.core.motion.bvh_write import HUMAN_BVH_JOINTS, human_bvh_text, write_human_bvh
from depth_mocap.core.motion.mocap import R_WORLD_MOCAP, STANDARD_INDEX

#: the reader's standard joint that is each model key-point
STD = {n: ("pelvis" if n == "waist" else n) for n in KEYPOINT_NAMES}


def _poses(model, n, seed):
    rng = np.random.default_rng(seed)
    ps = [model.random_pose(rng) for _ in range(n)]
    return (np.stack([p.root_pos_m for p in ps]), np.stack([p.root_quat_wxyz for p in ps]),
            np.stack([p.joint_angles_rad for p in ps]), ps)


@pytest.mark.parametrize("body,height", [("full", 1.75), ("full", 1.52), ("upper", 1.9)])
def test_round_trip_through_the_reader_gives_the_model_keypoints(body, height, tmp_path):
    m = HumanModel.build(BodyDimensions.from_height(height), body=body)
    P, Q, J, ps = _poses(m, 12, seed=3)
    path = write_human_bvh(tmp_path / "a.bvh", m, P, Q, J, 30.0)
    clip = load_bvh(path, scale_m_per_unit=1.0)
    assert clip.n_frames == 12 and clip.fps == 30.0
    assert clip.joint_names == tuple(j[0] for j in HUMAN_BVH_JOINTS)
    # file frame = Blender camera frame (y up); the reader turns y-up into its z-up world
    R = R_WORLD_MOCAP @ T_BCAM_CAM[:3, :3]
    want = np.stack([forward_keypoints(m, p) for p in ps]) @ R.T
    got = np.stack([clip.standard_positions_m[:, STANDARD_INDEX[STD[n]]] for n in KEYPOINT_NAMES], axis=1)
    err = np.abs(got - want).max()
    print(f"BVH round trip ({body}, {height} m): largest key-point deviation {err * 1e6:.2f} um")
    assert err < 1e-5  # 6 decimals in the file


def test_rest_pose_is_the_neutral_model_and_text_is_deterministic():
    m = HumanModel.build()
    pose = m.neutral_pose()
    args = (pose.root_pos_m[None], pose.root_quat_wxyz[None], pose.joint_angles_rad[None], 25.0)
    text = human_bvh_text(m, *args)
    assert text == human_bvh_text(m, *args)
    assert "Frame Time: 0.04000000" in text and "Frames: 1" in text
    frame = np.array(text.strip().splitlines()[-1].split(), float)
    assert frame.size == 6 + 3 * (len(HUMAN_BVH_JOINTS) - 1)
    np.testing.assert_allclose(frame[3:], 0.0, atol=1e-6)  # facing the camera, neutral: no rotation
    np.testing.assert_allclose(frame[:3], T_BCAM_CAM[:3, :3] @ pose.root_pos_m, atol=1e-6)
    parse_bvh(text, scale_m_per_unit=1.0)


def test_bad_input_is_refused_and_leaves_no_file(tmp_path):
    m = HumanModel.build()
    P, Q, J, _ = _poses(m, 3, seed=1)
    out = tmp_path / "x.bvh"
    J_bad = J.copy()
    J_bad[1, 4] = np.nan
    with pytest.raises(ConfigError, match="NaN"):
        write_human_bvh(out, m, P, Q, J_bad, 30.0)
    with pytest.raises(ConfigError, match=r"\(N, 19\)"):
        write_human_bvh(out, m, P, Q, J[:, :5], 30.0)
    with pytest.raises(ConfigError, match="fps"):
        write_human_bvh(out, m, P, Q, J, 0.0)
    with pytest.raises(ConfigError):
        write_human_bvh(out, m, P[:0], Q[:0], J[:0], 30.0)
    assert list(tmp_path.iterdir()) == []
