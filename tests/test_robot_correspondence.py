"""Key-point -> robot link correspondence: presets, automatic mapping, clear errors."""
from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from depth_mocap.core.errors import RobotModelError
from depth_mocap.core.keypoints import KEYPOINT_INDEX, KEYPOINT_NAMES
from depth_mocap.core.robot import (automatic_correspondence, example_robot_data_dir, example_robot_path,
                                    load_correspondence, load_mjcf, load_urdf)
from depth_mocap.core.robot.correspondence import CORRESPONDENCE_FORMAT_ID, preset_paths

RIGS = Path(__file__).resolve().parents[1] / "rigs" / "robots"
ROBOTS = [("asimo_like", lambda: load_urdf(RIGS / "asimo_like.urdf"))]
if example_robot_data_dir() is not None:
    ROBOTS += [("g1", lambda: load_urdf(example_robot_path("g1_description/urdf/g1_29dof_rev_1_0.urdf"))),
               ("talos", lambda: load_urdf(example_robot_path("talos_data/robots/talos_reduced.urdf")))]


def test_presets_are_valid_files():
    names = {p.name for p in preset_paths()}
    assert {"asimo_like.json", "unitree_g1.json", "unitree_h1.json", "talos.json"} <= names
    for p in preset_paths():
        doc = json.loads(p.read_text())
        assert doc["format"] == CORRESPONDENCE_FORMAT_ID and list(doc["keypoints"]) == list(KEYPOINT_NAMES)


@pytest.mark.parametrize("name,make", ROBOTS, ids=[r[0] for r in ROBOTS])
def test_preset_points_are_anatomical(name, make):
    m = make()
    c = load_correspondence(m)
    assert c.source.endswith(".json") and len(c.links) == 14
    P = c.points_world(m.fk(m.neutral_q()))[0]
    i = KEYPOINT_INDEX
    for part in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle"):
        left, right = P[i[f"left_{part}"]], P[i[f"right_{part}"]]
        assert left[1] > 0.05 and right[1] < -0.05 and np.allclose(left * [1, -1, 1], right, atol=2e-3), part
    z = {k: P[i[k]][2] for k in KEYPOINT_NAMES}
    assert z["head"] > z["left_shoulder"] > z["left_elbow"] > z["left_wrist"]
    assert z["left_shoulder"] > z["waist"] > z["left_knee"] > z["left_ankle"] and z["left_hip"] > z["left_knee"]
    print(f"{name}: shoulder-ankle {z['left_shoulder'] - z['left_ankle']:.3f} m, head {z['head'] - z['left_ankle']:.3f} m above the ankle")


def test_mjcf_model_finds_the_same_preset():
    u = load_correspondence(load_urdf(RIGS / "asimo_like.urdf"))
    m = load_correspondence(load_mjcf(RIGS / "asimo_like.xml"))
    assert u.links == m.links and np.allclose(u.offsets_m, m.offsets_m)


def test_automatic_mapping_from_structure():
    m = load_urdf(RIGS / "asimo_like.urdf")
    a = automatic_correspondence(m)
    assert a.source == "automatic"
    assert a.links[KEYPOINT_INDEX["left_elbow"]] == "left_forearm"
    assert a.links[KEYPOINT_INDEX["right_knee"]] == "right_shank"
    assert a.links[KEYPOINT_INDEX["head"]] == "head" and a.links[KEYPOINT_INDEX["waist"]] == "pelvis"


def _legs_only(tmp_path):
    body = ['<robot name="legs_only"><link name="pelvis"/>']
    for s, y in (("left", 0.1), ("right", -0.1)):
        parent = "pelvis"
        for part, z in (("hip", 0.0), ("knee", -0.4), ("ankle", -0.4)):
            body.append(f'<link name="{s}_{part}_link"/><joint name="{s}_{part}_joint" type="revolute">'
                        f'<parent link="{parent}"/><child link="{s}_{part}_link"/><origin xyz="0 {y if part == "hip" else 0} {z}"/>'
                        '<axis xyz="0 1 0"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint>')
            parent = f"{s}_{part}_link"
    body.append('<link name="head_link"/><joint name="neck" type="fixed"><parent link="pelvis"/><child link="head_link"/></joint></robot>')
    p = tmp_path / "legs.urdf"
    p.write_text("".join(body))
    return load_urdf(p)


def test_model_without_arms_names_the_unmapped_keypoints(tmp_path):
    m = _legs_only(tmp_path)
    with pytest.raises(RobotModelError) as ei:
        load_correspondence(m)
    msg = str(ei.value)
    for k in ("left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist"):
        assert k in msg
    assert "left_knee" not in msg and "correspondence file" in msg


def test_bad_correspondence_files(tmp_path):
    m = load_urdf(RIGS / "asimo_like.urdf")
    doc = json.loads((RIGS / "asimo_like.json").read_text())
    bad = dict(doc, keypoints=dict(doc["keypoints"], left_elbow={"link": "left_flipper"}))
    (tmp_path / "a.json").write_text(json.dumps(bad))
    with pytest.raises(RobotModelError, match="left_flipper.*does not have"):
        load_correspondence(m, tmp_path / "a.json")
    kp = dict(doc["keypoints"])
    del kp["right_ankle"]
    (tmp_path / "b.json").write_text(json.dumps(dict(doc, keypoints=kp)))
    with pytest.raises(RobotModelError, match="no link for key-points right_ankle"):
        load_correspondence(m, tmp_path / "b.json")
    (tmp_path / "c.json").write_text("{not json")
    with pytest.raises(RobotModelError, match="not valid JSON"):
        load_correspondence(m, tmp_path / "c.json")
    (tmp_path / "d.json").write_text(json.dumps({"keypoints": {}}))
    with pytest.raises(RobotModelError, match=CORRESPONDENCE_FORMAT_ID):
        load_correspondence(m, tmp_path / "d.json")


def test_tip_offset_is_the_far_end_of_the_link():
    m = load_urdf(RIGS / "asimo_like.urdf")
    doc = json.loads((RIGS / "asimo_like.json").read_text())
    doc["keypoints"]["left_wrist"] = {"link": "left_forearm", "offset": "tip"}
    from depth_mocap.core.robot.correspondence import _build
    c = _build(m, doc["keypoints"], "test")
    # forearm capsule from z = -0.14 to -0.04, radius 0.04: the far end of its bounding capsule
    assert np.allclose(c.offsets_m[KEYPOINT_INDEX["left_wrist"]], [0, 0, -0.14], atol=1e-6)
