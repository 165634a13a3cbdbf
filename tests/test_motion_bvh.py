"""BVH reader: real CMU data, synthetic files with exact answers, malformed files."""
from __future__ import annotations

import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from depth_mocap.core.errors import MotionFormatError
from depth_mocap.core.motion import (
    R_WORLD_MOCAP,
    SOLE_OFFSET_M,
    STANDARD_INDEX,
    STANDARD_JOINTS,
    STANDARD_PARENTS,
    heading_yaw_rad,
    load_motion,
)
from depth_mocap.core.motion.bvh import parse_bvh

FEET = [STANDARD_INDEX[n] for n in ("left_ankle", "left_toe", "right_ankle", "right_toe")]


@pytest.fixture(scope="module")
def clip_0101(cmu_takes):
    return load_motion(cmu_takes / "01_01.bvh")


# ------------------------------------------------------------------------------------------
# a synthetic CMU-named skeleton: arms along +-x, legs down -y, spine up +y, feet forward +z
# ------------------------------------------------------------------------------------------

SKELETON = [  # name, parent, offset (file units), End Site offset or None
    ("Hips", None, (0.0, 0.0, 0.0), None),
    ("LeftUpLeg", "Hips", (1.0, -0.5, 0.0), None),
    ("LeftLeg", "LeftUpLeg", (0.0, -4.0, 0.0), None),
    ("LeftFoot", "LeftLeg", (0.0, -4.0, 0.0), None),
    ("LeftToeBase", "LeftFoot", (0.0, -0.5, 1.5), (0.0, 0.0, 0.5)),
    ("RightUpLeg", "Hips", (-1.0, -0.5, 0.0), None),
    ("RightLeg", "RightUpLeg", (0.0, -4.0, 0.0), None),
    ("RightFoot", "RightLeg", (0.0, -4.0, 0.0), None),
    ("RightToeBase", "RightFoot", (0.0, -0.5, 1.5), (0.0, 0.0, 0.5)),
    ("Spine", "Hips", (0.0, 1.0, 0.0), None),
    ("Spine1", "Spine", (0.0, 1.0, 0.0), None),
    ("Neck", "Spine1", (0.0, 1.0, 0.0), None),
    ("Head", "Neck", (0.0, 1.0, 0.0), (0.0, 1.0, 0.0)),
    ("LeftArm", "Spine1", (1.5, 0.5, 0.0), None),
    ("LeftForeArm", "LeftArm", (2.0, 0.0, 0.0), None),
    ("LeftHand", "LeftForeArm", (2.0, 0.0, 0.0), None),
    ("LFingers", "LeftHand", (0.5, 0.0, 0.0), (0.5, 0.0, 0.0)),
    ("RightArm", "Spine1", (-1.5, 0.5, 0.0), None),
    ("RightForeArm", "RightArm", (-2.0, 0.0, 0.0), None),
    ("RightHand", "RightForeArm", (-2.0, 0.0, 0.0), None),
    ("RFingers", "RightHand", (-0.5, 0.0, 0.0), (-0.5, 0.0, 0.0)),
]
NAMES = [s[0] for s in SKELETON]


def make_bvh(
    frames: list[dict] | None = None,
    *,
    rot_order: str = "ZYX",
    frame_time: str = "0.0083333",
    declared: int | None = None,
    rename: dict[str, str] | None = None,
    no_end_site: tuple[str, ...] = (),
    six_channels: tuple[str, ...] = (),
) -> str:
    """BVH text of SKELETON. ``frames``: dicts {joint: {"X": deg, ...}, "pos": (x, y, z),
    joint + ":pos": (x, y, z) for joints in ``six_channels``}."""
    frames = frames if frames is not None else [{}]
    rename = rename or {}
    rot = " ".join(f"{a}rotation" for a in rot_order)
    children: dict[str | None, list[tuple]] = {}
    for entry in SKELETON:
        children.setdefault(entry[1], []).append(entry)
    lines = ["HIERARCHY"]
    order: list[str] = []

    def emit(entry, depth):
        name, parent, offset, end = entry
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {rename.get(name, name)}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {offset[0]} {offset[1]} {offset[2]}")
        if parent is None or name in six_channels:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {rot}")
        else:
            lines.append(f"{pad}  CHANNELS 3 {rot}")
        order.append(name)
        if end is not None and name not in no_end_site:
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {end[0]} {end[1]} {end[2]}",
                          f"{pad}  }}"])
        for child in children.get(name, []):
            emit(child, depth + 1)
        lines.append(f"{pad}}}")

    emit(children[None][0], 0)
    lines += ["MOTION", f"Frames: {len(frames) if declared is None else declared}", f"Frame Time: {frame_time}"]
    for fr in frames:
        vals: list[float] = []
        for name in order:
            if name == "Hips":
                vals += list(fr.get("pos", (0.0, 10.0, 0.0)))
            elif name in six_channels:
                vals += list(fr[name + ":pos"])
            vals += [fr.get(name, {}).get(a, 0.0) for a in rot_order]
        lines.append(" ".join(f"{v:.6f}" for v in vals))
    return "\n".join(lines) + "\n"


def joint(clip, name):
    return clip.joint_names.index(name)


# ------------------------------------------------------------------------------------------
# real data
# ------------------------------------------------------------------------------------------


def test_cmu_0101_header(clip_0101):
    c = clip_0101
    assert c.n_frames == 2752
    assert c.fps == 120.0
    assert c.name == "01_01"
    assert len(c.joint_names) == 31 and c.joint_names[0] == "Hips" and c.parents[0] == -1
    assert c.skeleton.convention == "cmu_bvh"
    assert c.local_quat_wxyz.shape == (2752, 31, 4)
    assert c.positions_m.shape == (2752, 31, 3)
    assert c.standard_positions_m.shape == (2752, 22, 3)
    assert c.root_position_m.shape == (2752, 3)
    assert c.warnings == ()
    for arr in (c.local_quat_wxyz, c.positions_m, c.standard_positions_m, c.root_position_m):
        assert np.all(np.isfinite(arr))
    np.testing.assert_allclose(np.linalg.norm(c.local_quat_wxyz, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(c.root_position_m, c.positions_m[:, 0], atol=1e-12)


def test_cmu_0101_height_and_floor(clip_0101):
    c = clip_0101
    s = c.standard_positions_m
    height = s[:10, STANDARD_INDEX["head_top"], 2] - s[:10][:, FEET, 2].min(axis=1) + SOLE_OFFSET_M
    print(f"01_01 standing height over the first frames: {height.min():.3f}..{height.max():.3f} m")
    assert np.all((height > 1.5) & (height < 2.0))
    assert c.skeleton.standing_height() + SOLE_OFFSET_M == pytest.approx(1.7, abs=1e-9)
    # the file's own floor (y = 0) is kept: feet within a few centimetres of z = 0 at the start
    assert np.all(np.abs(s[:10][:, FEET, 2].min(axis=1)) < 0.1)
    assert abs(s[:, FEET, 2].min()) < 0.1  # never far through the floor


def test_cmu_0101_bone_lengths_constant(clip_0101):
    c = clip_0101
    par = np.array(c.parents[1:])
    lengths = np.linalg.norm(c.positions_m[:, 1:] - c.positions_m[:, par], axis=-1)
    assert np.abs(lengths - lengths[0]).max() < 1e-9
    # standard segments inside one source bone are rigid too
    s = c.standard_positions_m
    for a, b in [("left_shoulder", "left_elbow"), ("right_elbow", "right_wrist"), ("left_hip", "left_knee"),
                 ("right_knee", "right_ankle"), ("head", "head_top"), ("chest", "neck")]:
        d = np.linalg.norm(s[:, STANDARD_INDEX[a]] - s[:, STANDARD_INDEX[b]], axis=-1)
        assert np.abs(d - d[0]).max() < 1e-9, (a, b)
    sp = np.array(STANDARD_PARENTS[1:])
    assert np.all(np.linalg.norm(s[:, 1:] - s[:, sp], axis=-1) > 0.01)  # no coincident standard joints


def test_cmu_0101_subject_left_and_anatomy(clip_0101):
    """Left is the subject's left; knees bend backward and elbows forward (checks handedness)."""
    _check_anatomy(clip_0101)


def _check_anatomy(c):
    s = c.standard_positions_m
    i = STANDARD_INDEX
    yaw = heading_yaw_rad(s)
    fwd = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=-1)
    left_axis = np.cross([0.0, 0.0, 1.0], fwd)
    for side in ("left", "right"):
        foot = s[:, i[f"{side}_toe"]] - s[:, i[f"{side}_ankle"]]
        foot[:, 2] = 0.0
        cos = np.sum(foot * fwd, axis=-1) / np.linalg.norm(foot, axis=-1)
        assert np.median(cos) > 0.8, f"{side} foot does not point along the hip-derived heading"
        thigh = s[:, i[f"{side}_knee"]] - s[:, i[f"{side}_hip"]]
        shank = s[:, i[f"{side}_ankle"]] - s[:, i[f"{side}_knee"]]
        bent = np.degrees(np.arccos(np.clip(
            np.sum(thigh * shank, -1) / np.linalg.norm(thigh, axis=-1) / np.linalg.norm(shank, axis=-1), -1, 1)))
        heel_back = np.sum(np.cross(thigh, shank) * left_axis, axis=-1) > 0
        assert heel_back[bent > 25].mean() > 0.95
        upper = s[:, i[f"{side}_elbow"]] - s[:, i[f"{side}_shoulder"]]
        fore = s[:, i[f"{side}_wrist"]] - s[:, i[f"{side}_elbow"]]
        ebent = np.degrees(np.arccos(np.clip(
            np.sum(upper * fore, -1) / np.linalg.norm(upper, axis=-1) / np.linalg.norm(fore, axis=-1), -1, 1)))
        forearm_forward = np.sum(np.cross(upper, fore) * left_axis, axis=-1) < 0
        assert forearm_forward[ebent > 40].mean() > 0.95
    # the left hip is on the subject's left
    assert np.all(np.sum((s[:, i["left_hip"]] - s[:, i["right_hip"]]) * left_axis, axis=-1) > 0)


# ------------------------------------------------------------------------------------------
# synthetic files with exact answers
# ------------------------------------------------------------------------------------------


def test_two_joint_chain_rotated_90_degrees():
    c = parse_bvh(make_bvh([{"LeftArm": {"Z": 90.0}}]), scale_m_per_unit=1.0)
    sh, el, wr = (c.positions_m[0, joint(c, n)] for n in ("LeftArm", "LeftForeArm", "LeftHand"))
    # Rz(90) turns the forearm offset (2, 0, 0) into (0, 2, 0) (file, y up) = (0, 0, 2) in the world
    np.testing.assert_allclose(el - sh, [0.0, 0.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(wr - sh, [0.0, 0.0, 4.0], atol=1e-12)
    np.testing.assert_allclose(c.standard_positions_m[0, STANDARD_INDEX["left_elbow"]], el, atol=1e-12)
    # rest geometry: hips at file (0, 10, 0) -> world (0, 0, 10); shoulder at file (1.5, 12.5, 0)
    np.testing.assert_allclose(c.root_position_m[0], [0.0, 0.0, 10.0], atol=1e-12)
    np.testing.assert_allclose(sh, [1.5, 0.0, 12.5], atol=1e-12)
    np.testing.assert_allclose(c.standard_positions_m[0, STANDARD_INDEX["left_hand"]], sh + [0, 0, 5.0], atol=1e-12)


@pytest.mark.parametrize("order", ["XYZ", "ZYX", "YXZ", "XZY", "ZXY", "YZX"])
def test_channel_order_is_intrinsic(order):
    angles = {"X": 30.0, "Y": -50.0, "Z": 70.0}
    c = parse_bvh(make_bvh([{"LeftArm": angles}], rot_order=order), scale_m_per_unit=1.0)
    R = Rotation.from_euler(order, [angles[a] for a in order], degrees=True).as_matrix()  # upper case: intrinsic
    d = c.positions_m[0, joint(c, "LeftForeArm")] - c.positions_m[0, joint(c, "LeftArm")]
    np.testing.assert_allclose(d, R_WORLD_MOCAP @ R @ [2.0, 0.0, 0.0], atol=1e-12)
    q = c.local_quat_wxyz[0, joint(c, "LeftArm")]
    xyzw = Rotation.from_matrix(R).as_quat()
    assert abs(abs(np.dot(q, [xyzw[3], *xyzw[:3]])) - 1.0) < 1e-12


def test_root_translation_and_heading():
    frames = [{"pos": (1.0, 10.0, 2.0)}, {"pos": (3.0, 11.0, -4.0), "Hips": {"Y": 90.0}}]
    c = parse_bvh(make_bvh(frames), scale_m_per_unit=0.5)
    np.testing.assert_allclose(c.root_position_m, [[0.5, -1.0, 5.0], [1.5, 2.0, 5.5]], atol=1e-12)
    yaw = np.degrees(heading_yaw_rad(c.standard_positions_m))
    # rest faces file +z = world -y (yaw -90); a 90 degree turn about file y is +90 about world z
    np.testing.assert_allclose(yaw, [-90.0, 0.0], atol=1e-9)


def test_position_channels_replace_offset_on_non_root_joint():
    frames = [{"LeftForeArm:pos": (3.0, 0.0, 0.0)}, {"LeftForeArm:pos": (2.0, 1.0, 0.0)}]
    c = parse_bvh(make_bvh(frames, six_channels=("LeftForeArm",)), scale_m_per_unit=1.0)
    assert c.joint_translation_m is not None
    d = c.positions_m[:, joint(c, "LeftForeArm")] - c.positions_m[:, joint(c, "LeftArm")]
    np.testing.assert_allclose(d, [[3.0, 0.0, 0.0], [2.0, 0.0, 1.0]], atol=1e-12)


def test_scaled_to_standing_height_when_units_unknown():
    c = parse_bvh(make_bvh())
    s = c.standard_positions_m[0]
    # T-pose = rest here: head end 5 units above the hips, lowest foot joint (toe) 9 below
    assert s[STANDARD_INDEX["head_top"], 2] - s[FEET, 2].min() + SOLE_OFFSET_M == pytest.approx(1.7)
    scale = (1.7 - SOLE_OFFSET_M) / 14.0
    np.testing.assert_allclose(c.root_position_m[0], [0.0, 0.0, 10.0 * scale], atol=1e-12)
    c2 = parse_bvh(make_bvh(), standing_height_m=1.5)
    assert c2.skeleton.standing_height() + SOLE_OFFSET_M == pytest.approx(1.5)


def test_standard_mapping_of_synthetic_skeleton():
    c = parse_bvh(make_bvh(), scale_m_per_unit=1.0)
    s = dict(zip(STANDARD_JOINTS, c.standard_positions_m[0]))
    np.testing.assert_allclose(s["pelvis"], [0, 0, 10])
    np.testing.assert_allclose(s["spine"], [0, 0, 11])
    np.testing.assert_allclose(s["chest"], [0, 0, 11.5])  # middle of the Spine bone
    np.testing.assert_allclose(s["neck"], [0, 0, 13])
    np.testing.assert_allclose(s["head"], [0, 0, 14.5])  # middle of the head bone
    np.testing.assert_allclose(s["head_top"], [0, 0, 15])  # its End Site
    np.testing.assert_allclose(s["left_hip"], [1, 0, 9.5])
    np.testing.assert_allclose(s["left_toe"], [1, -2, 1])  # toe End Site, forward = -y
    np.testing.assert_allclose(s["left_shoulder"], [1.5, 0, 12.5])
    np.testing.assert_allclose(s["right_wrist"], [-5.5, 0, 12.5])
    np.testing.assert_allclose(s["right_hand"], [-6.5, 0, 12.5])  # finger End Site
    assert c.skeleton.convention == "cmu_bvh"


def test_head_top_extrapolated_without_end_site():
    c = parse_bvh(make_bvh(no_end_site=("Head",)), scale_m_per_unit=1.0)
    s = dict(zip(STANDARD_JOINTS, c.standard_positions_m[0]))
    np.testing.assert_allclose(s["head_top"], [0, 0, 15])  # Head + (Head - Neck)
    np.testing.assert_allclose(s["head"], [0, 0, 14.5])


@pytest.mark.parametrize(
    "frame_time,fps", [("0.0083333", 120.0), ("0.04", 25.0), ("0.033333", 30.0), ("0.0333667", 1 / 0.0333667)]
)
def test_frame_rate(frame_time, fps):
    assert parse_bvh(make_bvh(frame_time=frame_time)).fps == pytest.approx(fps, rel=1e-12)


def test_names_are_case_insensitive_and_namespace_free():
    rename = {n: "rig:" + n.upper() for n in NAMES}
    c = parse_bvh(make_bvh(rename=rename), scale_m_per_unit=1.0)
    assert c.joint_names[0] == "rig:HIPS"
    np.testing.assert_allclose(c.standard_positions_m[0, STANDARD_INDEX["head_top"]], [0, 0, 15])


def test_quaternions_continuous_over_time():
    frames = [{"LeftArm": {"Z": a}} for a in np.linspace(0.0, 350.0, 36)]
    c = parse_bvh(make_bvh(frames), scale_m_per_unit=1.0)
    q = c.local_quat_wxyz[:, joint(c, "LeftArm")]
    assert np.all(np.sum(q[1:] * q[:-1], axis=-1) > 0.9)


# ------------------------------------------------------------------------------------------
# malformed files
# ------------------------------------------------------------------------------------------

THREE = [{}, {}, {}]


def _write(tmp_path, text, name="bad.bvh"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_truncated_file(tmp_path):
    text = make_bvh(THREE, declared=5)
    p = _write(tmp_path, text)
    with pytest.raises(MotionFormatError, match=r"bad\.bvh.*declares 5 frames.*3 complete.*truncated"):
        load_motion(p)
    c = load_motion(p, allow_truncated=True)
    assert c.n_frames == 3 and len(c.warnings) == 1 and "truncated" in c.warnings[0]


def test_last_line_cut_off(tmp_path):
    text = make_bvh(THREE)
    p = _write(tmp_path, text[: text.rstrip().rfind(" ")])  # drop the last value
    n_lines = len(p.read_text().splitlines())
    with pytest.raises(MotionFormatError, match=rf"line {n_lines} is cut off.*truncated"):
        load_motion(p)
    assert load_motion(p, allow_truncated=True).n_frames == 2


def test_wrong_value_count_names_the_line(tmp_path):
    lines = make_bvh(THREE).splitlines()
    lines[-2] += " 1.0"
    p = _write(tmp_path, "\n".join(lines))
    with pytest.raises(MotionFormatError, match=rf"bad\.bvh:{len(lines) - 1}: frame line has 67 values .* need 66"):
        load_motion(p)


@pytest.mark.parametrize("bad", ["nan", "inf", "abc"])
def test_bad_values_name_the_line(tmp_path, bad):
    lines = make_bvh(THREE).splitlines()
    vals = lines[-2].split()
    vals[5] = bad
    lines[-2] = " ".join(vals)
    p = _write(tmp_path, "\n".join(lines))
    with pytest.raises(MotionFormatError, match=rf"bad\.bvh:{len(lines) - 1}:"):
        load_motion(p)


def test_unknown_channel(tmp_path):
    p = _write(tmp_path, make_bvh().replace("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation", 1))
    with pytest.raises(MotionFormatError, match=r"bad\.bvh:\d+: unknown channel 'Wrotation'.*Xposition"):
        load_motion(p)


def test_zero_frames(tmp_path):
    p = _write(tmp_path, make_bvh([]))
    with pytest.raises(MotionFormatError, match=r"bad\.bvh:\d+: the file declares 0 frames"):
        load_motion(p)


def test_more_frame_lines_than_declared(tmp_path):
    p = _write(tmp_path, make_bvh(THREE, declared=2))
    with pytest.raises(MotionFormatError, match=r"declares 2 frames but has 3 frame lines"):
        load_motion(p)


@pytest.mark.parametrize(
    "mutate,pattern",
    [
        (lambda t: t.replace("HIERARCHY", "HIERARCHX"), "starts with HIERARCHY"),
        (lambda t: t[: t.index("MOTION")], "ends inside the HIERARCHY"),
        (lambda t: t.replace("Frame Time: 0.0083333", "Frame Time: 0"), "Frame Time"),
        (lambda t: t.replace("Frames: 1", "Frames: many"), "whole number"),
        (lambda t: t.replace("OFFSET 2.0 0.0 0.0", "OFFSET 2.0 zero 0.0", 1), "OFFSET values must be numbers"),
        (lambda t: t.replace("MOTION", "}\nMOTION"), "unbalanced"),
        (lambda t: t.replace("JOINT Spine1", "ROOT Spine1"), "second ROOT"),
        (lambda t: re.sub(r"(JOINT LeftLeg\n)\s*\{\n", r"\1", t), r"expected '\{' to open the block"),
        (lambda t: t.replace("CHANNELS 3 Zrotation Yrotation", "CHANNELS 3 Zrotation Zrotation", 1),
         "repeated channel"),
    ],
)
def test_malformed_hierarchy(tmp_path, mutate, pattern):
    p = _write(tmp_path, mutate(make_bvh()))
    with pytest.raises(MotionFormatError, match=pattern):
        load_motion(p)


def test_other_names_read_like_cmu_names(tmp_path):
    """Names the CMU table does not know are found by core.body_naming: the same standard joints."""
    ref = load_motion(_write(tmp_path, make_bvh(frames=[{"LeftArm": {"Z": 30.0}}])))
    rename = {"LeftArm": "L_UpperArm", "Head": "Skull"}
    p = tmp_path / "renamed.bvh"
    p.write_text(make_bvh(frames=[{"LeftArm": {"Z": 30.0}}], rename=rename))
    c = load_motion(p)
    assert ref.skeleton.convention == "cmu_bvh" and c.skeleton.convention == "detected"
    # spine, chest and the hand ends are placed by geometry there, by the CMU table's own choice here
    same = [STANDARD_INDEX[n] for n in STANDARD_JOINTS if n not in ("spine", "chest", "left_hand", "right_hand")]
    np.testing.assert_allclose(c.standard_positions_m[:, same], ref.standard_positions_m[:, same], atol=1e-9)


def test_unknown_naming_lists_what_is_missing_and_points_at_the_map(tmp_path):
    rename = {"Head": "Bone12", "LeftFoot": "Bone04"}
    p = _write(tmp_path, make_bvh(rename=rename))
    with pytest.raises(MotionFormatError) as err:
        load_motion(p)
    msg = str(err.value)
    print(f"\nunknown naming: {msg}")
    for expected in ("unknown joint naming", "'head'", "left_ankle", "Bone12", "Bone04", "cmu_bvh", "joint_map"):
        assert expected in msg


def test_missing_and_unknown_files(tmp_path):
    with pytest.raises(MotionFormatError, match="no such BVH file"):
        load_motion(tmp_path / "nope.bvh")
    with pytest.raises(MotionFormatError, match=r"\.fbx is read through Blender's FBX importer"):
        load_motion(tmp_path / "take.fbx")
    with pytest.raises(MotionFormatError, match=r"unknown motion file type '\.c3d'.*\.bvh, \.amc"):
        load_motion(tmp_path / "take.c3d")
