"""Retargeting onto a GENERATED Rigify rig (issue 6 follow-up): Rigify builds the real rig from its
human metarig under pip bpy, the limbs are switched to FK, the track is baked onto the FK controls
with the ``rigify_controls`` preset, and the deform bones (DEF-*, which follow the controls through
Rigify's constraints) are read back from Blender's evaluation and compared, as limb directions,
with the solved key-points."""
import json

import numpy as np
import pytest

from depth_mocap.core.anim import bonemap

# (DEF bone whose head is the joint, key-point name), per limb segment end
_JOINTS = {"left_shoulder": "DEF-upper_arm.L", "left_elbow": "DEF-forearm.L", "left_wrist": "DEF-hand.L",
           "right_shoulder": "DEF-upper_arm.R", "right_elbow": "DEF-forearm.R", "right_wrist": "DEF-hand.R",
           "left_hip": "DEF-thigh.L", "left_knee": "DEF-shin.L", "left_ankle": "DEF-foot.L",
           "right_hip": "DEF-thigh.R", "right_knee": "DEF-shin.R", "right_ankle": "DEF-foot.R"}
_SEGMENTS = [("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"), ("right_shoulder", "right_elbow"),
             ("right_elbow", "right_wrist"), ("left_hip", "left_knee"), ("left_knee", "left_ankle"),
             ("right_hip", "right_knee"), ("right_knee", "right_ankle")]


@pytest.fixture(scope="module")
def track_dir(sample_clip, tmp_path_factory, _bpy_registered):
    from depth_mocap.addon import api
    from depth_mocap.core.pipeline import TrackConfig

    out = tmp_path_factory.mktemp("rigify_track")
    api.track(str(sample_clip), TrackConfig(), out)
    return out


def _generate_rigify(bpy):
    """(metarig, generated rig) from Rigify's human metarig (about 7 s)."""
    import addon_utils

    addon_utils.enable("rigify", default_set=True)
    assert bpy.ops.object.armature_human_metarig_add() == {"FINISHED"}
    meta = bpy.context.active_object
    assert bpy.ops.pose.rigify_generate() == {"FINISHED"}
    rig = next(o for o in bpy.data.objects if o.type == "ARMATURE" and o is not meta)
    return meta, rig


def _controls_map(names):
    """The ``rigify_controls`` preset resolved on a rig with bones ``names`` (first candidate present)."""
    doc = json.loads((bonemap.PRESET_DIR / "rigify_controls.json").read_text(encoding="utf-8"))
    assert doc["format"] == bonemap.BONEMAP_FORMAT_ID
    have = set(names)
    pairs = [(s, next(c for c in cands if c in have)) for s, cands in doc["bones"].items()
             if any(c in have for c in cands)]
    return bonemap.BoneMap(tuple(pairs), "rigify_controls")


def _parents(arm):
    return [b.parent.name if b.parent else None for b in arm.data.bones]


def test_generated_rigify_fk_controls_follow_the_track(blender, track_dir):
    from depth_mocap.addon import api
    from depth_mocap.core.anim.human import keypoints_world
    from depth_mocap.core.keypoints import KEYPOINT_INDEX as KI

    bpy = blender
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.0
    meta, rig = _generate_rigify(bpy)
    names = [b.name for b in rig.data.bones]
    meta_names = [b.name for b in meta.data.bones]

    # detection with the shipped presets: the plain rigify preset on both the metarig and the generated
    # rig (its DEF bones); the controls preset, resolved here, maps every FK control it names
    # detection: the metarig gets the plain rigify preset; the generated rig (DEF- bones driven through
    # constraints, plus the FK controls) gets the controls preset, the same map as the file resolved here
    m = bonemap.detect_bone_map(meta_names, _parents(meta))
    assert m.preset == "rigify" and not m.missing_required
    m = bonemap.detect_bone_map(names, _parents(rig))
    assert m.preset == "rigify_controls" and not m.missing_required
    bm = _controls_map(names)
    assert len(bm.pairs) == 17 and not bonemap.missing_required(bm)
    assert dict(m.bone_map.pairs) == dict(bm.pairs)
    assert not _controls_map(meta_names).pairs or bonemap.missing_required(_controls_map(meta_names))

    outputs = api.load_track(track_dir)
    # retarget_bake switches the limbs to FK and the neck / head to follow, and says so
    assert rig.pose.bones["upper_arm_parent.L"]["IK_FK"] != 1.0
    report = api.retarget_bake(bpy.context, rig, outputs, None, cleanup=None, frame_start=1)
    print(report.summary())
    assert "switched the Rigify rig to FK" in report.summary()
    for side in "LR":
        for b in (f"upper_arm_parent.{side}", f"thigh_parent.{side}"):
            assert rig.pose.bones[b]["IK_FK"] == 1.0

    kp = keypoints_world(outputs.arrays)
    frames = np.arange(0, kp.shape[0], 3)
    W = np.array(rig.matrix_world, dtype=np.float64)
    got = np.full((len(frames), len(KI), 3), np.nan)
    for i, f in enumerate(frames):
        scene.frame_set(int(f) + 1)
        for k, b in _JOINTS.items():
            h = W @ np.append(np.array(rig.pose.bones[b].head, dtype=np.float64), 1.0)
            got[i, KI[k]] = h[:3]
    per_seg = {}
    for a, b in _SEGMENTS:
        d_src = kp[frames, KI[b]] - kp[frames, KI[a]]
        d_tgt = got[:, KI[b]] - got[:, KI[a]]
        ok = np.isfinite(d_src).all(-1)
        c = np.sum(d_src[ok] * d_tgt[ok], -1) / np.linalg.norm(d_src[ok], axis=-1) / np.linalg.norm(d_tgt[ok], axis=-1)
        per_seg[f"{a}->{b}"] = np.degrees(np.arccos(np.clip(c, -1, 1)))
    allang = np.concatenate(list(per_seg.values()))
    for k, v in per_seg.items():
        print(f"  {k:28s} median {np.median(v):9.5f} deg  max {v.max():9.5f} deg")
    print(f"generated Rigify, FK controls: limb direction error median {np.median(allang):.5f} deg, "
          f"max {allang.max():.5f} deg over {allang.size} segment-frames")
    assert allang.size >= 8 * 40
    # the FK controls carry the directions exactly up to float32 bone matrices (1e-3 deg median, 1e-2 deg
    # max), legs and arms alike. The preset leaves the shoulder controls unmapped: their constraint parent
    # would turn the arms by some 30 deg.
    assert np.median(allang) < 1e-3 and allang.max() < 1e-2
