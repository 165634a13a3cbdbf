"""BodyShape of core.sim: anthropometric defaults, spec parsing, validation, retargeting, geometry."""
from __future__ import annotations


import numpy as np
import pytest

from depth_mocap.core.errors import ConfigError
from depth_mocap.core.motion import STANDARD_INDEX as J, STANDARD_JOINTS, STANDARD_PARENTS, load_motion
from depth_mocap.core.sim.body import (
    BODY_PART_NAMES, BodyShape, body_geometry, estimate_source_height_m, retarget_positions,
    tpose_standard_positions,
)



@pytest.fixture(scope="module")
def cmu_0207(cmu_takes):
    return load_motion(cmu_takes / "02_07.amc").slice(360, 720)


def bone_lengths(P: np.ndarray, child: str) -> np.ndarray:
    return np.linalg.norm(P[:, J[child]] - P[:, STANDARD_PARENTS[J[child]]], axis=-1)


def test_from_height_follows_drillis_contini():
    s = BodyShape.from_height(1.80)
    assert s.upper_arm_m == pytest.approx(0.186 * 1.8)
    assert s.forearm_m == pytest.approx(0.146 * 1.8)
    assert s.thigh_m == pytest.approx(0.245 * 1.8)
    assert s.shin_m == pytest.approx(0.246 * 1.8)
    assert s.standing_height_m == pytest.approx(1.80, rel=0.01)
    assert s.chest_half_width_m > s.chest_half_depth_m  # wider than deep
    fat = BodyShape.from_height(1.80, girth_scale=1.3)
    assert fat.thigh_r_m == pytest.approx(1.3 * s.thigh_r_m)
    assert fat.head_half_width_m == s.head_half_width_m and fat.upper_arm_m == s.upper_arm_m
    assert BodyShape.from_height(1.8, upper_arm_m=0.3).upper_arm_m == 0.3


def test_from_spec_parses_cli_text():
    s = BodyShape.from_spec("height=1.8,girth=1.2,upper_arm=0.3")
    assert s.height_m == 1.8 and s.upper_arm_m == 0.3
    assert s.thigh_r_m == pytest.approx(BodyShape.from_height(1.8, 1.2).thigh_r_m)
    assert BodyShape.from_spec(" forearm_m = 0.27 ; height=1.7 ").forearm_m == 0.27
    assert BodyShape.from_spec(None, default_height_m=1.6).height_m == 1.6
    assert BodyShape.from_spec("", default_height_m=1.6) == BodyShape.from_height(1.6)


@pytest.mark.parametrize("spec,match", [
    ("height=1.8,wingspan=2", "valid keys: height, girth, upper_arm"),
    ("height", "key=value"),
    ("height=tall", "not a number"),
    ("height=5", "outside"),
    ("height=1.8,upper_arm=0.9", "absurd"),
    ("girth=10", "girth scale"),
    ("height=1.7,thigh=0.8,shin=0.8", "stand"),
    ("height=1.7,forearm=0.1,forearm_r=0.09", "too thick"),
])
def test_from_spec_errors_say_what_is_valid(spec, match):
    with pytest.raises(ConfigError, match=match):
        BodyShape.from_spec(spec)


def test_shape_validation_and_json_round_trip():
    s = BodyShape.from_height(1.65, girth_scale=0.9)
    assert BodyShape.from_json(s.to_json()) == s
    with pytest.raises(ConfigError, match="finite"):
        s.replace(thigh_m=float("nan"))
    with pytest.raises(ConfigError, match="unknown body shape field"):
        BodyShape.from_height(1.7, arm_m=0.5)
    with pytest.raises(ConfigError, match="not a body shape"):
        BodyShape.from_json("[1, 2]")
    assert {"head", "chest", "left_forearm", "right_foot"} <= set(BODY_PART_NAMES)


def test_tpose_positions_have_the_shape_lengths():
    s = BodyShape.from_height(1.7)
    P = tpose_standard_positions(s)[None]
    assert P.shape == (1, 22, 3)
    assert bone_lengths(P, "left_elbow")[0] == pytest.approx(s.upper_arm_m)
    assert bone_lengths(P, "right_knee")[0] == pytest.approx(s.thigh_m)
    assert P[0, J["head_top"], 2] == pytest.approx(s.standing_height_m)
    # facing +y: the subject's left is -x
    assert P[0, J["left_wrist"], 0] < P[0, J["right_wrist"], 0]


@pytest.mark.parametrize("spec", ["height=1.6", "height=1.9,girth=1.2", "height=1.75,upper_arm=0.36,shin=0.39"])
def test_retarget_sets_every_bone_length_and_keeps_directions(cmu_0207, spec):
    shape = BodyShape.from_spec(spec)
    src = cmu_0207.standard_positions_m
    P = retarget_positions(src, shape)
    for child, length in shape.limb_lengths_m().items():
        np.testing.assert_allclose(bone_lengths(P, child), length, rtol=1e-9, err_msg=child)
    w = np.median(np.linalg.norm(P[:, J["left_shoulder"]] - P[:, J["right_shoulder"]], axis=-1))
    assert w == pytest.approx(shape.shoulder_width_m, rel=0.02)
    w = np.median(np.linalg.norm(P[:, J["left_hip"]] - P[:, J["right_hip"]], axis=-1))
    assert w == pytest.approx(shape.hip_width_m, rel=0.02)
    for j, p in enumerate(STANDARD_PARENTS):
        if p < 0:
            continue
        a, b = src[:, j] - src[:, p], P[:, j] - P[:, p]
        cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
        assert cos.min() > 1 - 1e-9, STANDARD_JOINTS[j]
    # on the floor: the lowest foot point of the clip (2nd percentile) at z = 0
    geo = body_geometry(P, shape)
    foot = [i for i, lab in enumerate(geo.capsule_label) if BODY_PART_NAMES[lab].endswith("foot")]
    low = np.minimum(geo.capsule_p0_m[:, foot, 2], geo.capsule_p1_m[:, foot, 2]).min(axis=1) - shape.foot_r_m
    assert abs(np.percentile(low, 2)) < 0.02
    # standing height of the retargeted subject follows the shape
    top = np.percentile(P[:, J["head_top"], 2], 90)
    assert top + 0.02 == pytest.approx(shape.standing_height_m, abs=0.12)


def test_source_height_estimate_matches_the_motion_skeleton(cmu_0207):
    h = estimate_source_height_m(cmu_0207.standard_positions_m)
    assert h == pytest.approx(cmu_0207.skeleton.standing_height(), abs=0.05)


def test_body_geometry_arrays_and_validation():
    s = BodyShape.from_height(1.75)
    P = np.repeat(tpose_standard_positions(s)[None], 3, axis=0)
    geo = body_geometry(P, s)
    assert geo.n_frames == 3
    assert geo.capsule_p0_m.shape[0] == 3 and geo.ellipsoid_axes.shape[1:] == (4, 3, 3)
    labels = {BODY_PART_NAMES[i] for i in np.r_[geo.capsule_label, geo.ellipsoid_label]}
    assert labels == set(BODY_PART_NAMES)
    ax = geo.ellipsoid_axes[0]
    np.testing.assert_allclose(np.einsum("kji,kjl->kil", ax, ax), np.broadcast_to(np.eye(3), ax.shape), atol=1e-9)
    with pytest.raises(ConfigError, match="shape"):
        body_geometry(P[:, :10], s)
    with pytest.raises(ConfigError, match="NaN"):
        retarget_positions(np.full((2, 22, 3), np.nan), s)
