"""core.anim.cleanup and core.anim.bake: smoothing (less jitter, no lag, gaps), foot locking (foot
slide before/after, bone lengths kept), heading, resampling exactness, F-curve arrays."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from anim_rigs import solved_sample_poses
from depth_mocap.core.anim import BoneAnimation, FCurveData
from depth_mocap.core.anim.bake import fcurve_data
from depth_mocap.core.anim.cleanup import (CleanupConfig, align_heading, apply_cleanup, lock_feet, resample,
                                           run_cleanup, smooth, smoothing_cutoff_hz)
from depth_mocap.core.anim.human import human_animation
from depth_mocap.core.anim.skeleton import pose_matrices, skeleton_from_bones
from depth_mocap.core.errors import ConfigError


@pytest.fixture(scope="module")
def anim():
    return human_animation(solved_sample_poses())


def _chain(n_frames: int, fps: float, angle: np.ndarray, valid=None) -> BoneAnimation:
    """A two-bone chain whose child turns by ``angle`` (N,) rad about x; the root moves along x."""
    sk = skeleton_from_bones(["root", "arm"], [None, "root"], [[0, 0, 0], [0, 0, 1]], [[0, 0, 1], [0, 0, 2]])
    q = np.zeros((n_frames, 2, 4))
    q[:, 0, 0] = 1.0
    q[:, 1, 0], q[:, 1, 1] = np.cos(angle / 2), np.sin(angle / 2)
    loc = np.zeros((n_frames, 2, 3))
    loc[:, 0, 0] = angle
    v = np.ones(n_frames, bool) if valid is None else valid
    return BoneAnimation(sk, fps, q, loc, np.array([True, True]), v)


def _angle(a: BoneAnimation) -> np.ndarray:
    return 2 * np.arctan2(a.quat_wxyz[:, 1, 1], a.quat_wxyz[:, 1, 0])


@pytest.mark.parametrize("seed", range(5))
def test_smoothing_reduces_jitter_without_lag(seed):
    fps, n = 30.0, 300
    t = np.arange(n) / fps
    clean = 0.6 * np.sin(2 * np.pi * 0.8 * t)
    noisy = clean + np.random.default_rng(seed).normal(scale=0.03, size=n)  # every noise draw 0-4
    a = _chain(n, fps, noisy)
    s = smooth(a, 0.5)
    got = _angle(s)
    err_before = np.sqrt(np.mean((noisy - clean) ** 2))
    err_after = np.sqrt(np.mean((got - clean) ** 2))
    jitter_before = np.sqrt(np.mean(np.diff(noisy, 2) ** 2))
    jitter_after = np.sqrt(np.mean(np.diff(got, 2) ** 2))
    lags = np.arange(-5, 6)
    xc = [np.dot(np.roll(got, k)[10:-10], clean[10:-10]) for k in lags]
    lag = int(lags[int(np.argmax(xc))])
    print(f"\nsmoothing amount 0.5 (cutoff {smoothing_cutoff_hz(0.5):.2f} Hz) on a 0.8 Hz swing + 30 mrad noise: "
          f"RMS error {1000 * err_before:.1f} -> {1000 * err_after:.1f} mrad, jitter (2nd difference) "
          f"{1000 * jitter_before:.1f} -> {1000 * jitter_after:.1f} mrad, lag {lag} frames")
    # white noise keeps about sqrt(f_c / f_Nyquist) = sqrt(4.74 / 15) = 0.56 of its RMS through the low-pass:
    # 0.65 is that plus room for the swing's own filtering error; the second difference weighs the high
    # frequencies the low-pass removes, so the jitter must fall far more (to a quarter); a zero-phase filter
    # has no lag
    assert err_after < 0.65 * err_before and jitter_after < 0.25 * jitter_before and lag == 0
    assert np.allclose(np.linalg.norm(s.quat_wxyz, axis=2), 1.0)
    assert np.sqrt(np.mean((s.location_m[:, 0, 0] - clean) ** 2)) < 0.65 * err_before     # locations too
    assert smooth(a, 0.0) is a
    assert smoothing_cutoff_hz(0.0) == 15.0 and smoothing_cutoff_hz(1.0) == pytest.approx(1.5)


def test_smoothing_handles_gaps_and_hemisphere_flips():
    fps, n = 30.0, 120
    ang = np.linspace(0, 1, n)
    valid = np.ones(n, bool)
    valid[50:60] = False
    a = _chain(n, fps, ang, valid)
    q = np.array(a.quat_wxyz)
    q[::2] *= -1                                     # same rotations, alternating signs
    q[55] = np.nan                                   # garbage in the gap
    a = replace(a, quat_wxyz=q)
    s = smooth(a, 0.6)
    v = s.valid
    assert np.array_equal(v, valid) and np.all(np.isfinite(s.quat_wxyz[v]))
    got = np.abs(_angle(s))
    # a linear ramp passes a zero-phase low-pass unchanged (away from the run ends)
    inner = np.r_[5:45, 65:115]
    err = np.abs(np.where(got > np.pi, 2 * np.pi - got, got)[inner] - ang[inner]).max()
    print(f"\nramp with sign flips and a 10-frame gap: max error {1000 * err:.2f} mrad inside the runs")
    assert err < 0.01


def test_foot_lock_cuts_slide_and_keeps_lengths(anim):
    out, st = lock_feet(anim, CleanupConfig(floor_z_m=0.0))
    print(f"\nfoot lock on the solved sample clip: {st.contacts} contacts over {st.contact_frames} foot-frames, "
          f"foot slide {100 * st.slide_before_m:.1f} cm -> {100 * st.slide_after_m:.2f} cm "
          f"(largest unreachable target {1000 * st.max_reach_error_m:.1f} mm)")
    assert st.contacts >= 2 and st.slide_after_m < 0.05 * st.slide_before_m
    P, sk = pose_matrices(out), out.skeleton
    P0 = pose_matrices(anim)
    for s in "LR":
        th, sh, ft = (sk.index(f"{b}.{s}") for b in ("thigh", "shin", "foot"))
        thigh_len = np.linalg.norm(P[:, sh, :3, 3] - P[:, th, :3, 3], axis=1)
        assert np.abs(thigh_len - np.linalg.norm(sk.heads_m[sh] - sk.heads_m[th])).max() < 1e-9
        assert np.abs(P[:, th, :3, 3] - P0[:, th, :3, 3]).max() < 1e-12          # hips untouched
        # knee stays a hinge about the thigh's x axis: thigh and shin share their x axes
        assert np.abs(P[:, th, :3, 0] - P[:, sh, :3, 0]).max() < 1e-9
        # feet keep their world orientation
        assert np.abs(P[:, ft, :3, :3] - P0[:, ft, :3, :3]).max() < 1e-9
    others = [i for i, n in enumerate(sk.names) if not n.startswith(("thigh", "shin", "foot"))]
    assert np.array_equal(out.quat_wxyz[:, others], anim.quat_wxyz[:, others])
    with pytest.raises(ConfigError, match="human rig"):
        lock_feet(_chain(10, 30.0, np.zeros(10)))


def test_heading_alignment(anim):
    out = align_heading(anim, "face_-y")
    P = pose_matrices(out)
    fwd = P[:31, 0, :3, 2].mean(0)             # pelvis bone z axis = the subject's forward, first second
    ang = np.degrees(np.arctan2(fwd[0], -fwd[1]))
    print(f"\nface_-y: initial heading off -Y by {ang:.2e} deg after (before "
          f"{np.degrees(np.arctan2(pose_matrices(anim)[:31, 0, :3, 2].mean(0)[0], -pose_matrices(anim)[:31, 0, :3, 2].mean(0)[1])):.1f} deg)")
    assert abs(ang) < 1e-6
    # a rigid turn: the shape of the pose does not change
    assert np.allclose(out.quat_wxyz[:, 1:], anim.quat_wxyz[:, 1:])
    cam = pose_matrices(anim)[0, 0, :3, 3] + np.array([0.0, -5.0, 1.0])     # straight down -Y from the subject
    assert np.allclose(apply_cleanup(anim, CleanupConfig(False, 0.5, False, "face_camera"), cam).quat_wxyz,
                       out.quat_wxyz, atol=1e-12)
    with pytest.raises(ConfigError, match="camera"):
        align_heading(anim, "face_camera")
    assert align_heading(anim, "keep") is anim


def test_resample_exact_at_integer_ratios(anim):
    up = resample(anim, 60.0)
    assert len(up) == 2 * len(anim) - 1 and up.fps == 60.0
    assert np.array_equal(up.quat_wxyz[::2], anim.quat_wxyz) and np.array_equal(up.location_m[::2], anim.location_m)
    back = resample(up, 30.0)
    assert np.array_equal(back.quat_wxyz, anim.quat_wxyz) and np.array_equal(back.valid, anim.valid)
    # midpoints: slerp halfway
    mid = up.quat_wxyz[1]
    a, b = anim.quat_wxyz[0], anim.quat_wxyz[1]
    want = (a + b) / np.linalg.norm(a + b, axis=-1, keepdims=True)
    assert np.abs(mid - want).max() < 1e-12
    v = np.ones(10, bool)
    v[4] = False
    c = resample(_chain(10, 30.0, np.linspace(0, 1, 10), v), 90.0)
    assert not c.valid[10:15].any() and c.valid[9] and c.valid[15]       # invalid source frame: no samples around it


def test_cleanup_config_validation():
    for bad in (dict(smoothing_amount=1.5), dict(smoothing="yes"), dict(heading="north"), dict(foot_height_tol_m=0),
                dict(smoothing_amount=float("nan")), dict(floor_z_m="floor")):
        with pytest.raises(ConfigError):
            CleanupConfig(**bad)
    r = run_cleanup(human_animation(solved_sample_poses()), CleanupConfig())
    assert r.stats["smoothing_cutoff_hz"] == pytest.approx(smoothing_cutoff_hz(0.5)) and r.stats["foot_lock"]["contacts"] > 0


def test_fcurve_data(anim):
    curves = fcurve_data(anim, frame_start=10)
    assert all(isinstance(c, FCurveData) for c in curves)
    paths = {(c.data_path, c.index) for c in curves}
    names = np.array(anim.skeleton.names)[anim.animated]
    assert len(curves) == 4 * len(names) + 3 and ('pose.bones["pelvis"].location', 2) in paths
    for c in curves:
        assert c.group in names
        assert c.co[0, 0] == 10.0 and (len(c.co) == 1 or np.all(np.diff(c.co[:, 0]) == 1.0))
    # quaternion continuity over keys
    q = np.stack([c.co[:, 1] for c in curves if c.data_path.endswith('"spine"].rotation_quaternion')], axis=1)
    assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0)
    # invalid frames get no keys; constant channels collapse; object curves; frame-rate mapping
    v = np.array(anim.valid)
    v[20:30] = False
    om = np.broadcast_to(np.eye(4), (len(anim), 4, 4)).copy()
    om[:, 0, 3] = np.arange(len(anim)) * 0.01
    a2 = replace(anim, valid=v, object_matrix=om)
    c2 = fcurve_data(a2)
    loc_x = next(c for c in c2 if c.data_path == "location" and c.index == 0)
    assert c2[0].group == "Object Transforms" and len(loc_x.co) == len(anim) - 10
    assert not np.isin(np.arange(21, 31), loc_x.co[:, 0]).any()
    loc_y = next(c for c in c2 if c.data_path == "location" and c.index == 1)
    rot_w = next(c for c in c2 if c.data_path == "rotation_quaternion" and c.index == 0)
    assert loc_y.co.shape == (1, 2) and rot_w.co.tolist() == [[1.0, 1.0]]
    c24 = fcurve_data(anim, 1, scene_fps=24.0)
    n24 = int(np.floor((len(anim) - 1) / 30.0 * 24.0 + 1e-9)) + 1
    assert max(len(c.co) for c in c24) == n24
    assert fcurve_data(anim, 1, scene_fps=30.0)[5].co.tolist() == fcurve_data(anim)[5].co.tolist()
    weird = fcurve_data(_chain_named('arm "x"'))
    assert weird[-1].data_path == 'pose.bones["arm \\"x\\""].rotation_quaternion'
    for bad in (dict(frame_start=1.5), dict(scene_fps=0.0), dict(frame_start=True)):
        with pytest.raises(ConfigError):
            fcurve_data(anim, **bad)
    with pytest.raises(ConfigError, match="no valid frame"):
        fcurve_data(replace(anim, valid=np.zeros(len(anim), bool)))


def _chain_named(name: str) -> BoneAnimation:
    a = _chain(5, 30.0, np.linspace(0, 1, 5))
    sk = skeleton_from_bones(["root", name], [None, "root"], [[0, 0, 0], [0, 0, 1]], [[0, 0, 1], [0, 0, 2]])
    return replace(a, skeleton=sk)


def test_bone_animation_rejects_nan():
    a = _chain(5, 30.0, np.zeros(5))
    q = np.array(a.quat_wxyz)
    q[2, 1, 0] = np.nan
    with pytest.raises(ConfigError, match="NaN"):
        replace(a, quat_wxyz=q)
