"""Mocap files of every common naming: one skeleton written under each convention's joint names
gives the same key-points; real files of public sets; joint maps; unknown namings; bone maps.

The header-only files are written here from the conventions' joint names (facts about each set;
no file of the set is copied). Real files: CMU 01_01 (the cmu_takes fixture), and trimmed files
of other public sets in ../shared/data/mocap/<set>/ (or $DEPTH_MOCAP_MOCAP_SETS/<set>/), made with
tools/trim_bvh.py; a set not present there is skipped with the reason.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from depth_mocap.core.anim.bonemap import generic_bone_map
from depth_mocap.core.body_naming import find_body_parts, name_words
from depth_mocap.core.errors import MotionFormatError
from depth_mocap.core.motion import (KEYPOINT_STANDARD_JOINTS, STANDARD_INDEX, STANDARD_JOINTS, forward_kinematics,
                                     load_motion, standard_positions)
from depth_mocap.core.motion.bvh import BVH_CONVENTIONS
from depth_mocap.core.motion.skeleton_build import make_skeleton

KP = [STANDARD_INDEX[KEYPOINT_STANDARD_JOINTS[k]] for k in KEYPOINT_STANDARD_JOINTS]
SIDES = {"L": {"Side": "Left", "S": "L", "s": "l", "side": "left"},
         "R": {"Side": "Right", "S": "R", "s": "r", "side": "right"}}

# -- one body, many namings ------------------------------------------------------------------------
# rest positions in cm, y up, facing +z, the subject's left at +x (sign per side)
_POS = {
    "pelvis": (0, 95, 0), "neck": (0, 145, 0), "head": (0, 155, 0), "head_end": (0, 175, 0),
    "clav": (3, 143, 0), "uparm": (18, 145, 0), "uparm_twist": (33, 145, 0), "forearm": (48, 145, 0),
    "forearm_twist": (60, 145, 0), "hand": (73, 145, 0), "hand_end": (91, 145, 0), "finger1": (82, 145, 2),
    "finger2": (88, 145, 2), "thumb": (78, 143, 5), "hip_helper": (0, 95, 0), "thigh": (9, 90, 0),
    "thigh_twist": (9, 70, 0), "shin": (9, 48, 0), "foot": (9, 6, 0), "toe": (9, 0, 13), "toe_end": (9, 0, 19),
}
#: degrees, Z X Y, per role (the same motion under every naming); other joints stay at rest
_MOTION = [
    {"pelvis": (0, 0, 20), "uparm.L": (-60, 0, 0), "uparm.R": (50, 10, 0), "forearm.L": (0, 0, 30),
     "hand.L": (0, 20, 0), "thigh.L": (0, -30, 0), "shin.L": (0, 40, 0), "foot.L": (0, -10, 0), "head": (0, 10, 0)},
    {"pelvis": (5, 0, -30), "uparm.L": (-70, 20, 0), "uparm.R": (70, 0, 15), "forearm.R": (0, 0, -40),
     "thigh.R": (0, -45, 0), "shin.R": (0, 60, 0), "thigh.L": (0, 20, 0)},
]

NAMINGS = {
    # name: torso names, per-side names ({Side} Left/Right, {S} L/R, {s} l/r), options
    "cmu": dict(pelvis="Hips", spines=["LowerBack", "Spine", "Spine1"], neck="Neck", head="Head",
                clav="{Side}Shoulder", uparm="{Side}Arm", forearm="{Side}ForeArm", hand="{Side}Hand",
                hip_helper="{S}HipJoint", thigh="{Side}UpLeg", shin="{Side}Leg", foot="{Side}Foot",
                toe="{Side}ToeBase", fingers=("{Side}FingerBase", "{S}Fingers", "{S}Thumb")),
    "mixamo": dict(pelvis="mixamorig:Hips", spines=["mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Spine2"],
                   neck="mixamorig:Neck", head="mixamorig:Head", head_end="mixamorig:HeadTop_End",
                   clav="mixamorig:{Side}Shoulder", uparm="mixamorig:{Side}Arm", forearm="mixamorig:{Side}ForeArm",
                   hand="mixamorig:{Side}Hand", thigh="mixamorig:{Side}UpLeg", shin="mixamorig:{Side}Leg",
                   foot="mixamorig:{Side}Foot", toe="mixamorig:{Side}ToeBase", toe_end="mixamorig:{Side}Toe_End",
                   fingers=("mixamorig:{Side}HandIndex1", "mixamorig:{Side}HandIndex2", "mixamorig:{Side}HandThumb1")),
    "lafan1": dict(pelvis="Hips", spines=["Spine", "Spine1", "Spine2"], neck="Neck", head="Head",
                   clav="{Side}Shoulder", uparm="{Side}Arm", forearm="{Side}ForeArm", hand="{Side}Hand",
                   thigh="{Side}UpLeg", shin="{Side}Leg", foot="{Side}Foot", toe="{Side}Toe"),
    "bandai_namco": dict(root="joint_Root", pelvis="Hips", spines=["Spine", "Chest"], neck="Neck", head="Head",
                         clav="Shoulder_{S}", uparm="UpperArm_{S}", forearm="LowerArm_{S}", hand="Hand_{S}",
                         thigh="UpperLeg_{S}", shin="LowerLeg_{S}", foot="Foot_{S}", toe="Toes_{S}"),
    "max_biped": dict(root="Bip01", pelvis="Bip01 Pelvis", spines=["Bip01 Spine", "Bip01 Spine1"], neck="Bip01 Neck",
                      head="Bip01 Head", head_end="Bip01 HeadNub", clav="Bip01 {S} Clavicle",
                      uparm="Bip01 {S} UpperArm", forearm="Bip01 {S} Forearm", hand="Bip01 {S} Hand",
                      thigh="Bip01 {S} Thigh", shin="Bip01 {S} Calf", foot="Bip01 {S} Foot", toe="Bip01 {S} Toe0",
                      toe_end="Bip01 {S} Toe0Nub", arms_from="neck", legs_from="spine0",
                      twist_leaf=("Bip01 {S} ForeTwist",)),
    "rokoko": dict(pelvis="Hips", spines=["Spine1", "Spine2", "Spine3", "Spine4"], neck="Neck", head="Head",
                   clav="{Side}Shoulder", uparm="{Side}Arm", forearm="{Side}ForeArm", hand="{Side}Hand",
                   thigh="{Side}Thigh", shin="{Side}Shin", foot="{Side}Foot", toe="{Side}Toe", toe_end="{Side}ToeEnd"),
    "motive": dict(pelvis="Hip", spines=["Ab", "Chest"], neck="Neck", head="Head", clav="{S}Shoulder",
                   uparm="{S}UArm", forearm="{S}FArm", hand="{S}Hand", thigh="{S}Thigh", shin="{S}Shin",
                   foot="{S}Foot", toe="{S}Toe"),
    "vicon": dict(pelvis="Root", spines=["LowerBack", "Thorax"], neck="Neck", head="Head", clav="{S}Clavicle",
                  uparm="{S}Humerus", forearm="{S}Radius", hand="{S}Hand", thigh="{S}Femur", shin="{S}Tibia",
                  foot="{S}Foot", toe="{S}Toes"),
    "poser": dict(pelvis="hip", spines=["abdomen", "chest"], neck="neck", head="head", clav="{s}Collar",
                  uparm="{s}Shldr", forearm="{s}ForeArm", hand="{s}Hand", thigh="{s}Thigh", shin="{s}Shin",
                  foot="{s}Foot", toe="{s}Toe"),
    "daz_genesis": dict(pelvis="hip", spines=["abdomenLower", "abdomenUpper", "chestLower", "chestUpper"],
                        neck="neckLower", head="head", clav="{s}Collar", uparm="{s}ShldrBend",
                        uparm_twist="{s}ShldrTwist", forearm="{s}ForearmBend", forearm_twist="{s}ForearmTwist",
                        hand="{s}Hand", legs_root="pelvis", thigh="{s}ThighBend", thigh_twist="{s}ThighTwist",
                        shin="{s}Shin", foot="{s}Foot", toe="{s}Toe"),
    "smpl": dict(pelvis="Pelvis", spines=["Spine1", "Spine2", "Spine3"], neck="Neck", head="Head",
                 clav="{S}_Collar", uparm="{S}_Shoulder", forearm="{S}_Elbow", hand="{S}_Wrist", hand_end="{S}_Hand",
                 thigh="{S}_Hip", shin="{S}_Knee", foot="{S}_Ankle", toe="{S}_Foot"),
    "unreal": dict(root="root", pelvis="pelvis", spines=["spine_01", "spine_02", "spine_03"], neck="neck_01",
                   head="head", clav="clavicle_{s}", uparm="upperarm_{s}", forearm="lowerarm_{s}", hand="hand_{s}",
                   thigh="thigh_{s}", shin="calf_{s}", foot="foot_{s}", toe="ball_{s}",
                   twist_leaf=("upperarm_twist_01_{s}", "lowerarm_twist_01_{s}", "thigh_twist_01_{s}")),
}


class _Bvh:
    """A BVH text being built: joints in file order, each with its role (or None) and End Site."""

    def __init__(self):
        self.joints: list[tuple[str, int, np.ndarray, str | None, np.ndarray | None]] = []

    def add(self, name, parent, pos, role=None, end=None) -> int:
        self.joints.append((name, parent, np.asarray(pos, float), role, None if end is None else np.asarray(end, float)))
        return len(self.joints) - 1

    def text(self, frames) -> str:
        kids: dict[int, list[int]] = {}
        for i, (_, p, *_r) in enumerate(self.joints):
            kids.setdefault(p, []).append(i)
        out = ["HIERARCHY"]

        def emit(i, d):
            name, p, pos, role, end = self.joints[i]
            off = pos if p < 0 else pos - self.joints[p][2]
            pad = "\t" * d
            out.append(f"{pad}{'ROOT' if p < 0 else 'JOINT'} {name}")
            out.append(pad + "{")
            out.append(f"{pad}\tOFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
            chans = "Xposition Yposition Zposition " if p < 0 else ""
            out.append(f"{pad}\tCHANNELS {6 if p < 0 else 3} {chans}Zrotation Xrotation Yrotation")
            if end is not None:
                e = end - pos
                out.extend([f"{pad}\tEnd Site", pad + "\t{", f"{pad}\t\tOFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}",
                            pad + "\t}"])
            for k in kids.get(i, []):
                emit(k, d + 1)
            out.append(pad + "}")

        order: list[int] = []

        def visit(i):
            order.append(i)
            for k in kids.get(i, []):
                visit(k)

        emit(kids[-1][0], 0)
        visit(kids[-1][0])
        out += ["MOTION", f"Frames: {len(frames)}", "Frame Time: 0.0333333"]
        for fr in frames:
            vals = []
            for name, p, pos, role, end in (self.joints[i] for i in order):
                if p < 0:
                    vals += list(pos + np.array(fr.get("shift", (0.0, 0.0, 0.0))))
                vals += list(fr.get(role, (0.0, 0.0, 0.0)))
            out.append(" ".join(f"{v:.6f}" for v in vals))
        return "\n".join(out) + "\n"


def naming_bvh(spec: dict, frames=_MOTION) -> str:
    b = _Bvh()
    root = -1
    if spec.get("root"):
        root = b.add(spec["root"], -1, (0, 0, 0))
    pelvis = b.add(spec["pelvis"], root, _POS["pelvis"], "pelvis")
    spines = spec["spines"]
    parent, spine_ids = pelvis, []
    for i, nm in enumerate(spines):
        parent = b.add(nm, parent, (0, 95 + 50 * (i + 1) / (len(spines) + 1), 0))
        spine_ids.append(parent)
    neck = b.add(spec["neck"], parent, _POS["neck"])
    if spec.get("head_end"):
        head = b.add(spec["head"], neck, _POS["head"], "head")
        b.add(spec["head_end"], head, _POS["head_end"], end=_POS["head_end"])
    else:
        b.add(spec["head"], neck, _POS["head"], "head", end=_POS["head_end"])
    arms_parent = neck if spec.get("arms_from") == "neck" else spine_ids[-1]
    legs_parent = spine_ids[0] if spec.get("legs_from") == "spine0" else pelvis
    if spec.get("legs_root"):
        legs_parent = b.add(spec["legs_root"], pelvis, _POS["pelvis"])
    for S, sub in SIDES.items():
        sgn = 1.0 if S == "L" else -1.0

        def at(key):
            x, y, z = _POS[key]
            return (sgn * x, y, z)

        def nm(key):
            return spec[key].format(**sub)

        j = b.add(nm("clav"), arms_parent, at("clav"))
        j = b.add(nm("uparm"), j, at("uparm"), f"uparm.{S}")
        up = j
        if spec.get("uparm_twist"):
            j = b.add(nm("uparm_twist"), j, at("uparm_twist"))
        j = b.add(nm("forearm"), j, at("forearm"), f"forearm.{S}")
        fore = j
        if spec.get("forearm_twist"):
            j = b.add(nm("forearm_twist"), j, at("forearm_twist"))
        if spec.get("fingers"):
            h = b.add(nm("hand"), j, at("hand"), f"hand.{S}")
            f1, f2, th = (f.format(**sub) for f in spec["fingers"])
            k = b.add(f1, h, at("finger1"))
            b.add(f2, k, at("finger2"), end=at("hand_end"))
            b.add(th, h, at("thumb"), end=at("finger1"))
        elif spec.get("hand_end"):
            h = b.add(nm("hand"), j, at("hand"), f"hand.{S}")
            b.add(nm("hand_end"), h, at("hand_end"), end=at("hand_end"))
        else:
            b.add(nm("hand"), j, at("hand"), f"hand.{S}", end=at("hand_end"))
        j = legs_parent
        if spec.get("hip_helper"):
            j = b.add(nm("hip_helper"), j, at("hip_helper"))
        j = b.add(nm("thigh"), j, at("thigh"), f"thigh.{S}")
        thigh = j
        if spec.get("thigh_twist"):
            j = b.add(nm("thigh_twist"), j, at("thigh_twist"))
        j = b.add(nm("shin"), j, at("shin"), f"shin.{S}")
        j = b.add(nm("foot"), j, at("foot"), f"foot.{S}")
        if spec.get("toe_end"):
            t = b.add(nm("toe"), j, at("toe"))
            b.add(nm("toe_end"), t, at("toe_end"), end=at("toe_end"))
        else:
            b.add(nm("toe"), j, at("toe"), end=at("toe_end"))
        for leaf, host in zip(spec.get("twist_leaf", ()), (up, fore, thigh)):
            pos = b.joints[host][2]
            b.add(leaf.format(**sub), host, pos, end=pos + np.array([sgn * 5, 0, 0]))
    return b.text([{}] + list(frames))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    p = tmp_path_factory.mktemp("ref") / "cmu.bvh"
    p.write_text(naming_bvh(NAMINGS["cmu"]))
    return load_motion(p)


def _check_body(c, what: str, forward_xy=None) -> None:
    """Sane segment lengths, head above the pelvis and feet lowest in the T-pose; left on the left
    over the take, forward being ``forward_xy`` (default: where the toes point in the rest pose)."""
    s = c.skeleton.tpose_standard_positions_m()
    i = STANDARD_INDEX

    def seg(a, b):
        return float(np.linalg.norm(s[i[a]] - s[i[b]]))

    for side in ("left", "right"):
        assert 0.2 < seg(f"{side}_shoulder", f"{side}_elbow") < 0.45, what
        assert 0.15 < seg(f"{side}_elbow", f"{side}_wrist") < 0.4, what
        assert 0.3 < seg(f"{side}_hip", f"{side}_knee") < 0.6, what
        assert 0.3 < seg(f"{side}_knee", f"{side}_ankle") < 0.6, what
    assert s[i["head"], 2] > s[i["neck"], 2] > s[i["pelvis"], 2] + 0.3, what
    feet = [i[n] for n in ("left_ankle", "left_toe", "right_ankle", "right_toe")]
    assert s[feet, 2].max() < s[[k for k in range(22) if k not in feet], 2].min(), what
    if forward_xy is None:
        rest = standard_positions(c.skeleton, *forward_kinematics(
            c.skeleton, np.tile(np.eye(3), (1, c.skeleton.n_joints, 1, 1)), np.zeros((1, 3)))[1:])[0]
        forward_xy = sum(rest[i[f"{d}_toe"]] - rest[i[f"{d}_ankle"]] for d in ("left", "right"))[:2]
    f = np.asarray(forward_xy, float) / np.linalg.norm(forward_xy)
    left = np.array([-f[1], f[0]])                                  # z x forward
    P = c.standard_positions_m
    for a, b in (("left_shoulder", "right_shoulder"), ("left_hip", "right_hip")):
        assert float(np.mean((P[:, i[a], :2] - P[:, i[b], :2]) @ left)) > 0.1, (what, a)


@pytest.mark.parametrize("naming", sorted(NAMINGS))
def test_every_naming_gives_the_same_keypoints(naming, reference, tmp_path):
    p = tmp_path / f"{naming}.bvh"
    p.write_text(naming_bvh(NAMINGS[naming]))
    c = load_motion(p)
    print(f"\n{naming}: {len(c.joint_names)} joints, convention {c.skeleton.convention}")
    # LAFAN1's and Mixamo's names are CMU's (less LHipJoint): the CMU table reads them
    assert c.skeleton.convention == ("cmu_bvh" if naming in ("cmu", "lafan1", "mixamo") else "detected")
    assert c.warnings == ()
    np.testing.assert_allclose(c.standard_positions_m[:, KP], reference.standard_positions_m[:, KP], atol=1e-6)
    _check_body(c, naming)


def test_detection_reproduces_the_cmu_table_on_real_cmu(cmu_takes):
    """CMU 01_01 read by the detection instead of the CMU table: the same 14 key-points."""
    c = load_motion(cmu_takes / "01_01.bvh").slice(0, 600)
    sk = c.skeleton
    det, notes = make_skeleton(joint_names=sk.joint_names, parents=sk.parents, offsets_m=sk.offsets_m,
                               end_offsets_m=sk.end_offsets_m, end_child=sk.end_child, conventions=(),
                               where="01_01")
    assert det.convention == "detected" and notes == ()
    from depth_mocap.core.kin.so3 import quat_wxyz_to_matrix
    _, starts, ends = forward_kinematics(det, quat_wxyz_to_matrix(c.local_quat_wxyz), c.root_position_m)
    std = standard_positions(det, starts, ends)
    np.testing.assert_allclose(std[:, KP], c.standard_positions_m[:, KP], atol=1e-9)


# -- rest poses that do not stand, sides against the geometry ---------------------------------------
def _baked_axes(text: str, seed: int = 3) -> str:
    """The same motion with every joint's axes turned (Maya-style joint orientation baked into
    the offsets): offsets o_j -> G_p^T o_j, rotations L_j -> G_p^T L_j G_j, End Sites -> G_j^T e_j."""
    from depth_mocap.core.motion.bvh import _parse_hierarchy
    lines = text.splitlines()
    joints, motion_idx = _parse_hierarchy(lines, "x")
    rng = np.random.default_rng(seed)
    J = len(joints)
    G = Rotation.random(J, random_state=rng).as_matrix()
    G[0] = np.eye(3)
    frames = np.array([[float(v) for v in ln.split()] for ln in lines[motion_idx + 3:] if ln.strip()])
    out_frames = frames.copy()
    col = 0
    for k, j in enumerate(joints):
        pg = np.eye(3) if j.parent < 0 else G[j.parent]
        if j.parent < 0:
            col += 3
        L = Rotation.from_euler("ZXY", frames[:, col:col + 3], degrees=True).as_matrix()
        out_frames[:, col:col + 3] = Rotation.from_matrix(pg.T @ L @ G[k]).as_euler("ZXY", degrees=True)
        col += 3
    new, k, in_end = [], -1, False
    for ln in lines[:motion_idx]:
        t = ln.split()
        if t and t[0] in ("ROOT", "JOINT"):
            k += 1
        if t and t[0] == "End":
            in_end = True
        if t and t[0] == "OFFSET":
            o = np.array([float(v) for v in t[1:4]])
            j = joints[k]
            if in_end:
                o = G[k].T @ o
                in_end = False
            elif j.parent >= 0:
                o = G[j.parent].T @ o
            ln = ln[: len(ln) - len(ln.lstrip())] + "OFFSET " + " ".join(f"{v:.9f}" for v in o)
        new.append(ln)
    body = [" ".join(f"{v:.9f}" for v in fr) for fr in out_frames]
    return "\n".join(new + lines[motion_idx:motion_idx + 3] + body) + "\n"


def test_rest_pose_with_baked_axes_is_read_from_frame_0(reference, tmp_path):
    text = naming_bvh(NAMINGS["bandai_namco"])
    p = tmp_path / "baked.bvh"
    p.write_text(_baked_axes(text))
    c = load_motion(p)
    np.testing.assert_allclose(c.standard_positions_m[:, KP], reference.standard_positions_m[:, KP], atol=1e-5)
    _check_body(c, "baked axes")


def test_sides_checked_against_the_rest_geometry(reference, tmp_path):
    """Joints named left on the body's right (the toes give forward): swapped, with a warning."""
    p = tmp_path / "swapped.bvh"
    lines = []
    for ln in naming_bvh(NAMINGS["lafan1"]).splitlines():
        if ln.strip().startswith("JOINT"):
            ln = ln.replace("Left", "@").replace("Right", "Left").replace("@", "Right")
        lines.append(ln)
    p.write_text("\n".join(lines) + "\n")
    c = load_motion(p)
    assert any("swapped" in w for w in c.warnings), c.warnings
    _check_body(c, "swapped names")


# -- joint maps and unknown namings ------------------------------------------------------------------
def _odd_names(tmp_path) -> Path:
    """LAFAN1's body with the arms and the head renamed to words no convention uses."""
    text = naming_bvh(NAMINGS["lafan1"])
    for old, new in (("LeftArm", "Bone07"), ("LeftForeArm", "Bone08"), ("LeftHand", "Bone09"), ("Head", "Bone12")):
        text = text.replace(f"JOINT {old}\n", f"JOINT {new}\n")
    p = tmp_path / "odd.bvh"
    p.write_text(text)
    return p


def test_unknown_naming_says_what_is_missing(tmp_path):
    with pytest.raises(MotionFormatError) as e:
        load_motion(_odd_names(tmp_path))
    msg = str(e.value)
    print(f"\n{msg}")
    for want in ("unknown joint naming", "left_wrist", "'head'", "Bone09", "joint_map", "docs/formats.md"):
        assert want in msg


def test_joint_map_names_what_detection_cannot(tmp_path, reference):
    p = _odd_names(tmp_path)
    m = tmp_path / "map.json"
    m.write_text(json.dumps({"format": "depth_mocap.jointmap/1", "joints": {
        "left_shoulder": "Bone07", "left_elbow": "Bone08", "left_wrist": "Bone09", "head": "Bone12"}}))
    c = load_motion(p, joint_map=m)
    assert c.skeleton.convention == "joint map"
    np.testing.assert_allclose(c.standard_positions_m[:, KP], reference.standard_positions_m[:, KP], atol=1e-6)
    # a map also wins over the detection: the shoulder point moved onto the clavicle joint
    m.write_text(json.dumps({"format": "depth_mocap.jointmap/1", "joints": {
        "left_shoulder": "LeftShoulder", "left_elbow": "Bone08", "left_wrist": "Bone09", "head": "Bone12"}}))
    moved = load_motion(p, joint_map=m)
    ls = STANDARD_INDEX["left_shoulder"]
    assert np.linalg.norm(moved.standard_positions_m[0, ls] - c.standard_positions_m[0, ls]) > 0.1


@pytest.mark.parametrize("doc, want", [
    ({"format": "depth_mocap.jointmap/1", "joints": {"left_wrist": "NoSuchJoint"}}, "left_wrist -> 'NoSuchJoint'"),
    ({"format": "depth_mocap.jointmap/1", "joints": {"left_paw": "Bone09"}}, "unknown standard joint(s) left_paw"),
    ({"format": "other", "joints": {}}, "'format' must be"),
    ({"format": "depth_mocap.jointmap/1", "joints": {"head": 3}}, "must be a name"),
])
def test_joint_map_errors(tmp_path, doc, want):
    m = tmp_path / "map.json"
    m.write_text(json.dumps(doc))
    with pytest.raises(MotionFormatError) as e:
        load_motion(_odd_names(tmp_path), joint_map=m)
    assert want in str(e.value), str(e.value)
    m.write_text("{not json")
    with pytest.raises(MotionFormatError, match="not valid JSON"):
        load_motion(_odd_names(tmp_path), joint_map=m)
    with pytest.raises(MotionFormatError, match="does not exist"):
        load_motion(_odd_names(tmp_path), joint_map=tmp_path / "nope.json")


def test_command_line_map(tmp_path, capsys):
    from depth_mocap.cli import main
    p = _odd_names(tmp_path)
    out = tmp_path / "o"
    assert main(["retarget", "--motion", str(p), "--robot", "asimo_like", "--out", str(out), "--no-blend"]) == 2
    err = capsys.readouterr().err
    assert "unknown joint naming" in err and "--map" in err and not out.exists()
    m = tmp_path / "map.json"
    m.write_text(json.dumps({"format": "depth_mocap.jointmap/1", "joints": {"left_wrist": "NoSuchJoint"}}))
    assert main(["retarget", "--motion", str(p), "--map", str(m), "--robot", "asimo_like", "--out", str(out),
                 "--no-blend"]) == 2
    assert "NoSuchJoint" in capsys.readouterr().err
    m.write_text(json.dumps({"format": "depth_mocap.jointmap/1", "joints": {
        "left_shoulder": "Bone07", "left_elbow": "Bone08", "left_wrist": "Bone09", "head": "Bone12"}}))
    st = main(["retarget", "--motion", str(p), "--map", str(m), "--robot", "asimo_like", "--out", str(out),
               "--rate", "30", "--no-collision", "--no-blend"])
    assert st == 0, capsys.readouterr().err


# -- real files of public sets ---------------------------------------------------------------------
def _set_dir(shared_data, name: str) -> Path:
    extra = os.environ.get("DEPTH_MOCAP_MOCAP_SETS")
    for d in ([Path(extra) / name] if extra else []) + [shared_data / "mocap" / name]:
        if d.is_dir() and list(d.glob("*.bvh")):
            return d
    pytest.skip(f"no trimmed {name} files in {shared_data / 'mocap' / name} (make them with tools/trim_bvh.py; "
                "see docs/formats.md)")


#: real sets read from the shared data: folder, naming, the walk's file
REAL_SETS = {"bandai_namco": "dataset-1_walk_normal_001.bvh"}


@pytest.mark.parametrize("name", sorted(REAL_SETS))
def test_real_set_walk(shared_data, name):
    d = _set_dir(shared_data, name)
    assert (d / "LICENSE").is_file() or (d / "LICENSE.md").is_file(), f"{d} lacks its licence"
    c = load_motion(d / REAL_SETS[name])
    print(f"\n{name}: {len(c.joint_names)} joints, {c.n_frames} frames at {c.fps:g} Hz, {c.skeleton.convention}")
    s = c.floor_aligned().standard_positions_m
    i = STANDARD_INDEX
    _check_body(c, name, forward_xy=s[-1, i["pelvis"], :2] - s[0, i["pelvis"], :2])   # a walk goes forward
    assert np.all(s[:, i["head"], 2] > s[:, i["pelvis"], 2] + 0.3)
    # a rigid skeleton: segment lengths hold over the take
    for a, b in (("left_hip", "left_knee"), ("right_elbow", "right_wrist")):
        L = np.linalg.norm(s[:, i[a]] - s[:, i[b]], axis=1)
        assert L.max() - L.min() < 1e-6
    # a walk: the pelvis travels at walking speed, the heading keeps the left on the left
    v = np.linalg.norm(s[-1, i["pelvis"], :2] - s[0, i["pelvis"], :2]) / c.duration_s
    print(f"  pelvis speed {v:.2f} m/s, standing height {c.skeleton.standing_height():.2f} m")
    assert 0.4 < v < 2.5


@pytest.mark.parametrize("name", sorted(REAL_SETS))
def test_real_set_walk_retargets_onto_a_robot(shared_data, name):
    from depth_mocap.core.robot.named import collision_for, load_robot
    from depth_mocap.core.robot.retarget import RobotRetargetConfig, retarget
    from depth_mocap.core.robot.source import source_from_motion_clip
    d = _set_dir(shared_data, name)
    src = source_from_motion_clip(load_motion(d / REAL_SETS[name])).window(0.0, 2.0)
    m = load_robot("asimo_like")
    r = retarget(m, src, RobotRetargetConfig(rate_hz=50.0), collision=collision_for(m))
    print(f"\n{name} -> asimo_like: {r.summary()}")
    assert np.all(np.isfinite(r.q)) and np.median(r.tracking_error_m) < 0.1


# -- the bone maps use the same detection --------------------------------------------------------------
def test_bone_maps_use_the_same_detection():
    spec = NAMINGS["daz_genesis"]
    text = naming_bvh(spec)
    from depth_mocap.core.motion.bvh import _parse_hierarchy
    joints, _ = _parse_hierarchy(text.splitlines(), "x")
    names, parents = [j.name for j in joints], [j.parent for j in joints]
    bm = generic_bone_map(names, parents)
    parts = find_body_parts(names, parents)
    assert bm.target("upper_arm.L") == parts.name("upper_arm.L") == "lShldrBend"
    assert bm.target("forearm.R") == "rForearmBend" and bm.target("thigh.L") == "lThighBend"
    assert bm.target("pelvis") == "hip" and bm.target("shoulder.L") == "lCollar"
    assert name_words("Bip01 L UpperArm") == ["bip", "01", "l", "upper", "arm"]
