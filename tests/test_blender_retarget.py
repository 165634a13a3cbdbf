"""Retargeting onto users' rigs inside Blender (pip bpy): Rigify- and Mixamo-named armatures built
here with edit bones (other proportions, A-pose or T-pose rests, other rolls, extra bones), the
motion read back from Blender's own evaluation of the rig and compared with the solved key-points."""
import numpy as np
import pytest

from depth_mocap.core.errors import MissingBonesError


@pytest.fixture(scope="session")
def track_dir(sample_clip, tmp_path_factory, _bpy_registered):
    from depth_mocap.addon import api

    out = tmp_path_factory.mktemp("rt_track")
    api.track(str(sample_clip), None, out)
    return out


def _rot_y(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def _user_rig_bones(src, style, k=1.0, arm_factor=1.0, arm_out_deg=45.0):
    """(name, parent, head, tail) of a Rigify- or Mixamo-style rig made from the subject's human rig
    ``src`` (a Skeleton): scaled by ``k`` about the floor origin, arms lengthened by ``arm_factor``
    and raised ``arm_out_deg`` from hanging (45 = A-pose, 90 = T-pose), some bones split in two
    (the extra halves are unmapped), extra leaf bones."""
    H = {n: k * src.heads_m[i] for i, n in enumerate(src.names)}
    T = {n: k * src.tails_m[i] for i, n in enumerate(src.names)}
    for side, sign in (("L", -1.0), ("R", 1.0)):  # rotate the arm about the shoulder joint (armature y)
        R = _rot_y(sign * arm_out_deg)
        j = H[f"upper_arm.{side}"]
        for b in (f"upper_arm.{side}", f"forearm.{side}", f"hand.{side}"):
            H[b] = j + arm_factor * R @ (H[b] - j)
            T[b] = j + arm_factor * R @ (T[b] - j)

    def mid(n):
        return 0.5 * (H[n] + T[n])

    up, fwd = np.array([0, 0, 0.06 * k]), np.array([0, -0.06 * k, 0])
    if style == "rigify":
        bones = [("spine", None, H["pelvis"], T["pelvis"]), ("spine.001", "spine", H["spine"], T["spine"]),
                 ("spine.002", "spine.001", H["chest"], mid("chest")), ("spine.003", "spine.002", mid("chest"), T["chest"]),
                 ("spine.004", "spine.003", H["neck"], mid("neck")), ("spine.005", "spine.004", mid("neck"), T["neck"]),
                 ("spine.006", "spine.005", H["head"], T["head"])]
        for s in "LR":
            bones += [(f"shoulder.{s}", "spine.003", H[f"shoulder.{s}"], T[f"shoulder.{s}"]),
                      (f"upper_arm.{s}", f"shoulder.{s}", H[f"upper_arm.{s}"], T[f"upper_arm.{s}"]),
                      (f"forearm.{s}", f"upper_arm.{s}", H[f"forearm.{s}"], T[f"forearm.{s}"]),
                      (f"hand.{s}", f"forearm.{s}", H[f"hand.{s}"], T[f"hand.{s}"]),
                      (f"breast.{s}", "spine.003", mid(f"shoulder.{s}") + fwd, mid(f"shoulder.{s}") + 2 * fwd),
                      (f"thigh.{s}", "spine", H[f"thigh.{s}"], T[f"thigh.{s}"]),
                      (f"shin.{s}", f"thigh.{s}", H[f"shin.{s}"], T[f"shin.{s}"]),
                      (f"foot.{s}", f"shin.{s}", H[f"foot.{s}"], T[f"foot.{s}"]),
                      (f"toe.{s}", f"foot.{s}", T[f"foot.{s}"], T[f"foot.{s}"] + fwd)]
        return bones
    p = "mixamorig:"
    bones = [(p + "Hips", None, H["pelvis"], T["pelvis"]), (p + "Spine", p + "Hips", H["spine"], mid("spine")),
             (p + "Spine1", p + "Spine", mid("spine"), T["spine"]), (p + "Spine2", p + "Spine1", H["chest"], T["chest"]),
             (p + "Neck", p + "Spine2", H["neck"], T["neck"]), (p + "Head", p + "Neck", H["head"], T["head"]),
             (p + "HeadTop_End", p + "Head", T["head"], T["head"] + up)]
    for s, side in (("L", "Left"), ("R", "Right")):
        bones += [(p + f"{side}Shoulder", p + "Spine2", H[f"shoulder.{s}"], T[f"shoulder.{s}"]),
                  (p + f"{side}Arm", p + f"{side}Shoulder", H[f"upper_arm.{s}"], T[f"upper_arm.{s}"]),
                  (p + f"{side}ForeArm", p + f"{side}Arm", H[f"forearm.{s}"], T[f"forearm.{s}"]),
                  (p + f"{side}Hand", p + f"{side}ForeArm", H[f"hand.{s}"], T[f"hand.{s}"]),
                  (p + f"{side}UpLeg", p + "Hips", H[f"thigh.{s}"], T[f"thigh.{s}"]),
                  (p + f"{side}Leg", p + f"{side}UpLeg", H[f"shin.{s}"], T[f"shin.{s}"]),
                  (p + f"{side}Foot", p + f"{side}Leg", H[f"foot.{s}"], T[f"foot.{s}"]),
                  (p + f"{side}ToeBase", p + f"{side}Foot", T[f"foot.{s}"], T[f"foot.{s}"] + fwd)]
    return bones


def _make_rig(bpy, name, bones, seed):
    """An armature as a user would have it: edit bones from head/tail with arbitrary rolls."""
    rng = np.random.default_rng(seed)
    arm = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, arm)
    bpy.context.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    for bname, parent, head, tail in bones:
        eb = arm.edit_bones.new(bname)
        eb.head, eb.tail = tuple(head), tuple(tail)
        eb.roll = float(rng.uniform(-np.pi, np.pi))
        if parent is not None:
            eb.parent = arm.edit_bones[parent]
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


def _world_bone_matrices(bpy, obj):
    pbs = obj.pose.bones
    flat = np.zeros(16 * len(pbs), np.float32)
    pbs.foreach_get("matrix", flat)
    M = flat.reshape(-1, 4, 4).transpose(0, 2, 1).astype(np.float64)
    W = np.array(obj.matrix_world, dtype=np.float64)
    return {pb.name: W @ M[i] for i, pb in enumerate(pbs)}


def _target_keypoints(bpy, obj, bone_map, frames):
    """(F, 14, 3) key-points on the user's rig, from Blender's evaluated pose bones (world)."""
    from depth_mocap.core.keypoints import KEYPOINT_NAMES
    from depth_mocap.rigs.human_armature import KEYPOINT_BONES

    out = []
    for f in frames:
        bpy.context.scene.frame_set(int(f))
        M = _world_bone_matrices(bpy, obj)
        row = []
        for kp in KEYPOINT_NAMES:
            src, frac = KEYPOINT_BONES[kp]
            t = bone_map.target(src)
            length = obj.data.bones[t].length
            row.append(M[t][:3, 3] + M[t][:3, 1] * frac * length)
        out.append(row)
    return np.array(out)


CASES = [("rigify", 0.9, 45.0), ("mixamo", 1.12, 30.0), ("mixamo", 0.8, 90.0)]


@pytest.mark.parametrize("style,k,arm_out", CASES, ids=[f"{c[0]}-x{c[1]}-arms{c[2]:g}" for c in CASES])
def test_retarget_reproduces_keypoints_on_a_scaled_rig(blender, track_dir, style, k, arm_out):
    """A rig that is the subject scaled by k (any rest pose, rolls, extra bones): its mapped joints must
    land on k x the solved key-points (world), read back from Blender's evaluated pose."""
    from depth_mocap.addon import api
    from depth_mocap.core.anim.human import human_skeleton, keypoints_world

    bpy = blender
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.0
    outputs = api.load_track(track_dir)
    src = human_skeleton(outputs.track.dims)
    rig = _make_rig(bpy, f"{style}_rig", _user_rig_bones(src, style, k=k, arm_out_deg=arm_out), seed=len(style))
    match = api.detect_bone_map(rig)
    assert match.preset == style and not match.missing_required
    report = api.retarget_bake(bpy.context, rig, outputs, match.bone_map, cleanup=None, frame_start=1)
    print(report.summary())
    assert report.diagnostics["scale"] == pytest.approx(k, rel=1e-5)
    kp = keypoints_world(outputs.arrays)
    frames = np.arange(0, kp.shape[0], 9)
    got = _target_keypoints(bpy, rig, match.bone_map, frames + 1)
    want = k * kp[frames]
    ok = np.isfinite(want).all(-1)
    err = np.linalg.norm(got - want, axis=-1)[ok]
    print(f"{style} x{k} arms {arm_out:g} deg: key-point error on the rig median {np.median(err) * 1000:.4f} mm, "
          f"max {err.max() * 1000:.4f} mm over {ok.sum()} key-points")
    assert err.max() < 5e-4  # the rig reproduces the key-points exactly up to float32 bone matrices: 0.5 mm


def test_retarget_other_proportions_follows_directions(blender, track_dir):
    """Arms 25 % longer than the subject's, T-pose: joints cannot coincide, but every mapped limb
    segment points where the subject's does, and the hips follow the leg-scaled root motion."""
    from depth_mocap.addon import api
    from depth_mocap.core.anim.human import human_skeleton, keypoints_world
    from depth_mocap.core.keypoints import KEYPOINT_INDEX as KI

    bpy = blender
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 30, 1.0
    outputs = api.load_track(track_dir)
    src = human_skeleton(outputs.track.dims)
    rig = _make_rig(bpy, "long_arms", _user_rig_bones(src, "mixamo", k=1.05, arm_factor=1.25, arm_out_deg=90.0), 7)
    match = api.detect_bone_map(rig)
    api.retarget_bake(bpy.context, rig, outputs, match.bone_map, cleanup=None)
    kp = keypoints_world(outputs.arrays)
    frames = np.arange(0, kp.shape[0], 9)
    got = _target_keypoints(bpy, rig, match.bone_map, frames + 1)
    segs = [("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"), ("right_shoulder", "right_elbow"),
            ("right_elbow", "right_wrist"), ("left_hip", "left_knee"), ("left_knee", "left_ankle"),
            ("right_hip", "right_knee"), ("right_knee", "right_ankle")]
    angles = []
    for a, b in segs:
        d_src = kp[frames, KI[b]] - kp[frames, KI[a]]
        d_tgt = got[:, KI[b]] - got[:, KI[a]]
        ok = np.isfinite(d_src).all(-1)
        c = np.sum(d_src[ok] * d_tgt[ok], -1) / np.linalg.norm(d_src[ok], axis=-1) / np.linalg.norm(d_tgt[ok], axis=-1)
        angles.append(np.degrees(np.arccos(np.clip(c, -1, 1))).max())
    waist = np.linalg.norm(got[:, KI["waist"]] - 1.05 * kp[frames, KI["waist"]], axis=-1)
    waist = waist[np.isfinite(waist)]
    print(f"arms x1.25, T-pose: limb direction error max {max(angles):.4f} deg; hips vs scaled waist "
          f"max {waist.max() * 1000:.4f} mm")
    assert max(angles) < 0.05 and waist.max() < 5e-4


def test_root_motion_modes(blender, track_dir):
    """'object' moves the armature object (same world motion as 'root_bone'); 'in_place' keeps the
    hip joints (the midpoint of the thigh heads, where the legs hang from) over one spot."""
    from depth_mocap.addon import api, compat
    from depth_mocap.core.anim.human import human_skeleton
    from depth_mocap.core.anim.retarget import RetargetConfig

    bpy = blender
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 30, 1.0
    outputs = api.load_track(track_dir)
    src = human_skeleton(outputs.track.dims)
    hips = {}
    for mode in ("root_bone", "object", "in_place"):
        rig = _make_rig(bpy, f"r_{mode}", _user_rig_bones(src, "rigify", k=1.0), 3)
        api.retarget_bake(bpy.context, rig, outputs, None, RetargetConfig(root_motion=mode), cleanup=None)
        paths = {fc.data_path for fc in compat.action_fcurves_of(rig)}
        assert ("location" in paths) == (mode == "object")
        track = []
        for f in range(1, 137, 15):
            bpy.context.scene.frame_set(f)
            M = _world_bone_matrices(bpy, rig)
            track.append(0.5 * (M["thigh.L"][:3, 3] + M["thigh.R"][:3, 3]))
        hips[mode] = np.array(track)
    np.testing.assert_allclose(hips["object"], hips["root_bone"], atol=1e-4)
    assert np.ptp(hips["root_bone"][:, :2], axis=0).max() > 0.05  # the subject does move about
    assert np.ptp(hips["in_place"][:, :2], axis=0).max() < 1e-4
    np.testing.assert_allclose(hips["in_place"][:, 2], hips["root_bone"][:, 2], atol=1e-4)


def test_retarget_missing_bones_are_listed(blender, track_dir):
    from depth_mocap.addon import api
    from depth_mocap.core.anim.human import human_skeleton

    bpy = blender
    outputs = api.load_track(track_dir)
    src = human_skeleton(outputs.track.dims)
    full = _make_rig(bpy, "full", _user_rig_bones(src, "mixamo"), 1)
    bone_map = api.detect_bone_map(full).bone_map
    bones = [b for b in _user_rig_bones(src, "mixamo") if not b[0].endswith(("LeftForeArm", "LeftHand", "RightLeg", "RightFoot"))]
    bones = [b for b in bones if b[1] is None or any(b[1] == o[0] for o in bones)]
    partial = _make_rig(bpy, "partial", bones, 1)
    n_actions = len(bpy.data.actions)
    with pytest.raises(MissingBonesError) as info:
        api.retarget_bake(bpy.context, partial, outputs, bone_map)
    msg = str(info.value)
    print(msg)
    for name in ("mixamorig:LeftForeArm", "mixamorig:RightLeg"):
        assert name in msg
    assert len(bpy.data.actions) == n_actions and partial.animation_data is None
    # detection on that rig says which required bones have no match
    match = api.detect_bone_map(partial)
    assert "forearm.L" in match.missing_required and "shin.R" in match.missing_required


def test_retarget_and_bone_map_operators(blender, track_dir, tmp_path):
    """detect -> edit a row -> save -> clear -> load -> retarget, all through the operators."""
    from depth_mocap.addon import bake
    from depth_mocap.core.anim.human import human_skeleton
    from depth_mocap.core.pipeline import load_outputs

    bpy = blender
    s = bpy.context.scene.depth_mocap
    s.track_dir = str(track_dir)
    src = human_skeleton(load_outputs(track_dir).track.dims)
    rig = _make_rig(bpy, "char", _user_rig_bones(src, "rigify", k=0.95), 5)
    s.target_rig = rig
    assert bpy.ops.mocap.bone_map_detect() == {"FINISHED"}
    assert s.bone_map.preset == "rigify" and len(s.bone_map.pairs) == 19
    head = next(p for p in s.bone_map.pairs if p.source == "head")
    assert head.target == "spine.006"
    path = tmp_path / "map.json"
    assert bpy.ops.mocap.bone_map_save(filepath=str(path)) == {"FINISHED"}
    bpy.ops.mocap.bone_map_add()
    assert len(s.bone_map.pairs) == 20
    s.bone_map.active_index = 19
    bpy.ops.mocap.bone_map_remove()
    s.bone_map.pairs.clear()
    assert bpy.ops.mocap.bone_map_load(filepath=str(path)) == {"FINISHED"}
    assert len(s.bone_map.pairs) == 19
    s.cleanup.from_config(s.cleanup.to_config().__class__(smoothing=True, smoothing_amount=0.3, foot_lock=True))
    assert bpy.ops.mocap.retarget() == {"FINISHED"}
    keys = bake.read_fcurves(rig)
    assert any("upper_arm.L" in p for p, _ in keys) and rig.animation_data.action is not None
    # a map pointing at a bone the rig lacks: a clear error, nothing written
    head.target = "no_such_bone"
    n = len(bpy.data.actions)
    with pytest.raises(RuntimeError, match="no_such_bone"):
        bpy.ops.mocap.retarget()
    assert len(bpy.data.actions) == n


def test_cleanup_and_retarget_settings_round_trip(blender):
    from depth_mocap.core.anim.bonemap import BoneMap
    from depth_mocap.core.anim.cleanup import CleanupConfig
    from depth_mocap.core.anim.retarget import RetargetConfig

    bpy = blender
    s = bpy.context.scene.depth_mocap
    for cfg in (CleanupConfig(), CleanupConfig(smoothing=False, smoothing_amount=0.25, foot_lock=False,
                                               heading="face_-y"), CleanupConfig(heading="face_camera")):
        s.cleanup.from_config(cfg)
        assert s.cleanup.to_config() == cfg
    for cfg in (RetargetConfig(), RetargetConfig(root_motion="object", scale=0.5), RetargetConfig("in_place")):
        s.retarget.from_config(cfg)
        assert s.retarget.to_config() == cfg
    bm = BoneMap((("pelvis", "Hips"), ("head", "Head"), ("thigh.L", "L_Thigh")), preset="generic")
    s.bone_map.from_config(bm)
    assert s.bone_map.to_config() == bm
