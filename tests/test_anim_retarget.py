"""core.anim.bonemap and core.anim.retarget: preset detection, JSON maps, retargeting the solved
sample clip onto synthetic Mixamo- and Rigify-named rigs (other proportions, T/A-pose rests,
random rolls, y-up armature space)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from anim_rigs import JOINT_HEADS, mixamo_skeleton, rigify_skeleton, solved_sample_poses
from depth_mocap.core.anim.bonemap import (PRESETS, BoneMap, check_bone_map, detect_bone_map, load_bone_map,
                                           preset_bone_map, save_bone_map)
from depth_mocap.core.anim.human import as_pose_track, human_animation, keypoints_world
from depth_mocap.core.anim.retarget import RetargetConfig, retarget
from depth_mocap.core.anim.skeleton import pose_matrices, world_pose_matrices
from depth_mocap.core.errors import ConfigError, MissingBonesError
from depth_mocap.core.human.model import BodyDimensions
from depth_mocap.core.keypoints import KEYPOINT_INDEX
from depth_mocap.rigs.human_armature import BONE_NAMES


@pytest.fixture(scope="module")
def source():
    d = solved_sample_poses()
    return human_animation(d), keypoints_world(d), as_pose_track(d).dims


# -- bone maps -------------------------------------------------------------------------------------
MIXAMO = ["Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
          "RightShoulder", "RightArm", "RightForeArm", "RightHand", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg",
          "RightLeg", "RightFoot", "LeftToeBase", "LeftHandIndex1"]
ARP = ["root.x", "spine_01.x", "spine_02.x", "spine_03.x", "neck.x", "head.x", "shoulder.l", "arm_stretch.l",
       "forearm_stretch.l", "hand.l", "shoulder.r", "arm_stretch.r", "forearm_stretch.r", "hand.r", "thigh_stretch.l",
       "leg_stretch.l", "foot.l", "thigh_stretch.r", "leg_stretch.r", "foot.r", "thigh_twist.l", "c_root_master.x"]


@pytest.mark.parametrize("prefix", ["mixamorig:", "mixamorig1:", ""])
def test_detect_mixamo_any_prefix(prefix):
    m = detect_bone_map([prefix + n for n in MIXAMO])
    assert m.preset == "mixamo" and m.score == 1.0 and not m.missing
    assert m.bone_map.target("thigh.L") == prefix + "LeftUpLeg" and m.bone_map.target("chest") == prefix + "Spine2"


def test_detect_rigify_arp_and_generic():
    rig = rigify_skeleton(BodyDimensions.from_height(1.7))
    m = detect_bone_map(rig.names, rig.parents)
    assert m.preset == "rigify" and m.score == 1.0 and m.bone_map.target("pelvis") == "spine"
    d = detect_bone_map(rigify_skeleton(BodyDimensions.from_height(1.7), deform=True).names)
    assert d.preset == "rigify" and d.bone_map.target("forearm.R") == "DEF-forearm.R" and not d.missing
    a = detect_bone_map(ARP)
    assert a.preset == "auto_rig_pro" and not a.missing and a.bone_map.target("shin.L") == "leg_stretch.l"
    # generic token matching: mixed conventions
    names = ["Hips", "Spine", "Chest", "Neck", "Head", "LeftUpperArm", "LeftLowerArm", "LeftHand", "upperarm_r",
             "lowerarm_r", "hand_r", "L_Thigh", "L_Calf", "L_Foot", "Thigh_R", "Calf_R", "Foot_R", "clavicle_l",
             "RightCollar", "upperarm_twist_01_r"]
    g = detect_bone_map(names)
    print(f"\ngeneric names: preset {g.preset}, score {g.score:.2f}, unmapped {list(g.missing)}")
    assert g.preset == "generic" and not g.missing_required
    want = {"upper_arm.L": "LeftUpperArm", "forearm.L": "LeftLowerArm", "upper_arm.R": "upperarm_r",
            "thigh.L": "L_Thigh", "shin.L": "L_Calf", "thigh.R": "Thigh_R", "shin.R": "Calf_R", "chest": "Chest",
            "shoulder.L": "clavicle_l", "shoulder.R": "RightCollar", "pelvis": "Hips"}
    assert {k: g.bone_map.target(k) for k in want} == want
    # numbered spines (Unreal style): lowest number = spine, highest = chest
    u = preset_bone_map("generic", ["pelvis", "spine_01", "spine_02", "spine_03", "neck_01", "head"])
    assert u.target("spine") == "spine_01" and u.target("chest") == "spine_03" and u.target("neck") == "neck_01"


def test_rig_missing_bones_is_reported():
    names = [n for n in MIXAMO if n not in ("LeftLeg", "RightForeArm")]
    m = detect_bone_map(["mixamorig:" + n for n in names])
    assert m.preset == "mixamo" and set(m.missing) == {"shin.L", "forearm.R"}
    assert set(m.missing_required) == {"shin.L", "forearm.R"}
    with pytest.raises(MissingBonesError, match="shin.L") as e:
        check_bone_map(m.bone_map, ["mixamorig:" + n for n in names])
    print(f"\nmissing required bones message: {e.value}")
    # a full map against a rig that lacks some of its targets lists the absent target names
    full = detect_bone_map(["mixamorig:" + n for n in MIXAMO]).bone_map
    with pytest.raises(MissingBonesError) as e:
        check_bone_map(full, ["mixamorig:" + n for n in names])
    assert "mixamorig:LeftLeg" in str(e.value) and "mixamorig:RightForeArm" in str(e.value)
    assert "Edit the bone map" in str(e.value)


def test_bone_map_json_round_trip_and_malformed(tmp_path):
    bm = detect_bone_map(["mixamorig:" + n for n in MIXAMO]).bone_map.with_pair("hand.L", None)
    p = save_bone_map(bm, tmp_path / "map.json")
    back = load_bone_map(p)
    assert back == bm and back.preset == "mixamo" and back.target("hand.L") is None
    doc = json.loads(p.read_text())
    assert doc["format"] == "depth_mocap.bonemap/1" and doc["bones"]["pelvis"] == "mixamorig:Hips"
    assert not list(tmp_path.glob("*.tmp"))
    (tmp_path / "bad.json").write_text('{"format": "depth_mocap.bonemap/1", "bones": {"pelvis": ')
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_bone_map(tmp_path / "bad.json")
    (tmp_path / "fmt.json").write_text('{"format": "something", "bones": {}}')
    with pytest.raises(ConfigError, match="format"):
        load_bone_map(tmp_path / "fmt.json")
    (tmp_path / "src.json").write_text('{"format": "depth_mocap.bonemap/1", "bones": {"left_leg": "Leg"}}')
    with pytest.raises(ConfigError, match="unknown source bones left_leg"):
        load_bone_map(tmp_path / "src.json")
    (tmp_path / "dup.json").write_text('{"format": "depth_mocap.bonemap/1", "bones": {"shin.L": "Leg", "shin.R": "Leg"}}')
    with pytest.raises(ConfigError, match="more than once"):
        load_bone_map(tmp_path / "dup.json")
    with pytest.raises(ConfigError, match="does not exist"):
        load_bone_map(tmp_path / "nope.json")
    with pytest.raises(ConfigError, match="preset file"):
        load_bone_map(__import__("depth_mocap.core.anim.bonemap", fromlist=["PRESET_DIR"]).PRESET_DIR / "mixamo.json")
    assert set(PRESETS) == {"rigify", "rigify_controls", "mixamo", "auto_rig_pro", "generic"}


# -- retargeting --------------------------------------------------------------------------------------
def _joint_errors(res, src_skel, kw, target, bm):
    """(12, N) distances between the target's joint heads and the source key-points scaled about the
    hip midpoint (the rigs share the hip midpoint's rest place)."""
    Pt = world_pose_matrices(res.animation)
    G = np.array(res.diagnostics["alignment"])
    a_s = np.mean([src_skel.heads_m[src_skel.index(n)] for n in ("thigh.L", "thigh.R")], axis=0)
    a_t = np.mean([target.heads_m[target.index(bm.target(n))] for n in ("thigh.L", "thigh.R")], axis=0)
    out = []
    for sb, kp in JOINT_HEADS.items():
        want = res.scale * (kw[:, KEYPOINT_INDEX[kp]] - a_s) @ G.T + a_t
        out.append(np.linalg.norm(Pt[:, target.index(bm.target(sb)), :3, 3] - want, axis=1))
    return np.array(out)


def _direction_errors_deg(res, source, target, bm):
    Ps, Pt = pose_matrices(source), world_pose_matrices(res.animation)
    G = np.array(res.diagnostics["alignment"])
    worst = 0.0
    for s, t in bm.pairs:
        want = Ps[:, source.skeleton.index(s), :3, 1] @ G.T
        got = Pt[:, target.index(t), :3, 1]
        worst = max(worst, float(np.degrees(np.arccos(np.clip(np.sum(want * got, 1), -1, 1))).max()))
    return worst


@pytest.mark.parametrize("kind", ["mixamo_tpose", "mixamo_yup", "rigify_apose", "rigify_def"])
def test_retarget_same_layout_reproduces_joints(source, kind):
    """Rigs with the human joint layout scaled (other size), other rest (T- or A-pose), random rolls:
    mapped bone directions match to 1e-4 deg and joints to 0.1 mm after scaling."""
    anim, kw, dims = source
    rng = np.random.default_rng(11)
    target = {"mixamo_tpose": lambda: mixamo_skeleton(dims.scaled(1.15), 90.0, rng),
              "mixamo_yup": lambda: mixamo_skeleton(dims.scaled(1.15), 90.0, rng, y_up=True),
              "rigify_apose": lambda: rigify_skeleton(dims.scaled(0.9), 45.0, rng),
              "rigify_def": lambda: rigify_skeleton(dims.scaled(1.05), 30.0, rng, deform=True)}[kind]()
    m = detect_bone_map(target.names, target.parents)
    res = retarget(anim, target, m.bone_map, RetargetConfig())
    e = _joint_errors(res, anim.skeleton, kw, target, m.bone_map)
    de = _direction_errors_deg(res, anim, target, m.bone_map)
    print(f"\n{kind}: preset {m.preset}, scale {res.scale:.3f}, bone direction error max {de:.1e} deg, "
          f"joint error median {1000 * np.median(e):.3f} mm, max {1000 * e.max():.3f} mm; "
          f"{len(res.diagnostics['unmapped_target_bones'])} unmapped target bones at rest basis")
    assert res.scale == pytest.approx({"mixamo_tpose": 1.15, "mixamo_yup": 1.15, "rigify_apose": 0.9,
                                       "rigify_def": 1.05}[kind], rel=1e-9)
    assert de < 1e-4 and res.diagnostics["max_direction_error_deg"] < 1e-4
    assert e.max() < 1e-4
    unm = [target.index(n) for n in res.diagnostics["unmapped_target_bones"]]
    assert not res.animation.animated[unm].any()
    assert np.allclose(np.abs(res.animation.quat_wxyz[:, unm, 0]), 1.0)


def test_retarget_other_proportions(source):
    """Longer legs, shorter arms, a wider chest, A-pose: directions still match exactly; joints differ by
    what the proportions imply: scaled by the legs, the arms' and the chest's length differences add up
    along each chain, which leaves the joints a median under 8 cm and at most 15 cm off, the size of the
    proportion changes themselves."""
    anim, kw, dims = source
    target_dims = BodyDimensions.from_height(1.85, thigh_m=0.50, upper_arm_m=0.30, shoulder_width_m=0.42)
    target = mixamo_skeleton(target_dims, 35.0, np.random.default_rng(4))
    m = detect_bone_map(target.names, target.parents)
    res = retarget(anim, target, m.bone_map)
    e = _joint_errors(res, anim.skeleton, kw, target, m.bone_map)
    de = _direction_errors_deg(res, anim, target, m.bone_map)
    med, mx = float(np.median(e)), float(e.max())
    print(f"\nother proportions: scale {res.scale:.3f} (leg ratio), direction error max {de:.1e} deg, joint error after "
          f"scaling median {100 * med:.1f} cm, max {100 * mx:.1f} cm (from the proportion differences)")
    assert de < 1e-4
    assert med < 0.08 and mx < 0.15


def test_root_motion_modes(source):
    anim, kw, dims = source
    target = mixamo_skeleton(dims.scaled(1.1), 90.0)
    bm = detect_bone_map(target.names).bone_map
    ref = world_pose_matrices(retarget(anim, target, bm, RetargetConfig("root_bone")).animation)
    obj = retarget(anim, target, bm, RetargetConfig("object"))
    assert obj.animation.object_matrix is not None
    Po = world_pose_matrices(obj.animation)
    assert np.abs(Po - ref).max() < 1e-9                 # the same world motion, split object / bone
    assert np.allclose(obj.animation.object_matrix[:, 2, 3], 0)    # object moves horizontally only
    inp = world_pose_matrices(retarget(anim, target, bm, RetargetConfig("in_place")).animation)
    hips = target.index(bm.target("pelvis"))
    thighs = [target.index(bm.target(n)) for n in ("thigh.L", "thigh.R")]
    mid = inp[:, thighs][..., :3, 3].mean(1)
    assert np.ptp(mid[:, 0]) < 1e-9 and np.ptp(mid[:, 1]) < 1e-9 and np.ptp(mid[:, 2]) > 0.01
    assert np.abs(inp[:, hips, :3, :3] - ref[:, hips, :3, :3]).max() < 1e-12
    fixed = retarget(anim, target, bm, RetargetConfig(scale=2.0))
    assert fixed.scale == 2.0


def test_retarget_bad_input(source):
    anim, _, dims = source
    target = mixamo_skeleton(dims, 90.0)
    bm = detect_bone_map(target.names).bone_map
    with pytest.raises(MissingBonesError, match="mixamorig:LeftArm"):
        retarget(anim, mixamo_skeleton(dims, 90.0, prefix="other:"), bm)
    for bad in (dict(root_motion="teleport"), dict(scale=-1.0), dict(scale=True), dict(T_world_armature=np.eye(3))):
        with pytest.raises(ConfigError):
            RetargetConfig(**bad)
    with pytest.raises(ConfigError, match="BoneAnimation"):
        retarget("anim", target, bm)
    with pytest.raises(ConfigError, match="unknown source bones"):
        BoneMap((("hips", "Hips"),))
    assert set(BONE_NAMES) >= set(bm.sources)
