"""Track -> rig -> bake -> markers -> export inside Blender (pip bpy), on the sample clip.

The track runs once per test run (about 5-10 s) into a temporary folder; the operators then read it
from disk as they do in a user's file.
"""
import numpy as np
import pytest

from depth_mocap.core.errors import ConfigError, MissingBonesError


@pytest.fixture(scope="session")
def track_dir(sample_clip, tmp_path_factory, _bpy_registered):
    from depth_mocap.addon import api
    from depth_mocap.core.pipeline import TrackConfig

    out = tmp_path_factory.mktemp("track")
    outputs = api.track(str(sample_clip), TrackConfig(), out)
    assert outputs.folder == str(out)
    return out


def _pose_matrices(obj) -> dict:
    """Armature-space pose matrices of every pose bone, read in bulk (foreach_get)."""
    pbs = obj.pose.bones
    flat = np.zeros(16 * len(pbs), np.float32)
    pbs.foreach_get("matrix", flat)
    M = flat.reshape(-1, 4, 4).transpose(0, 2, 1)
    return {pb.name: M[i] for i, pb in enumerate(pbs)}


def _scene_with_track(bpy, track_dir, clip=None):
    s = bpy.context.scene.depth_mocap
    s.track_dir = str(track_dir)
    if clip is not None:
        s.last_clip = str(clip)
    return s


def test_track_operator_writes_files_and_changes_only_the_setting(blender, sample_clip, tmp_path):
    bpy = blender
    s = bpy.context.scene.depth_mocap
    s.last_clip = str(sample_clip)
    out = tmp_path / "t"
    assert bpy.ops.mocap.track(out_dir=str(out)) == {"FINISHED"}
    assert s.track_dir == str(out)
    for name in ("poses.npz", "keypoints.json", "detections.json", "animation.bvh"):
        assert (out / name).is_file(), name
    assert len(bpy.data.objects) == 0 and len(bpy.data.actions) == 0


def test_track_default_folder_is_per_clip_in_the_cache(blender, sample_clip, tmp_path):
    from depth_mocap.addon import api
    from depth_mocap.core.preview import ImportConfig

    cfg = ImportConfig(cache_dir=str(tmp_path / "cache"))
    a = api.track_folder(str(sample_clip), cfg)
    assert a == api.track_folder(str(sample_clip / "camera.json"), cfg)  # same clip, same folder
    assert a.parent == tmp_path / "cache" / "tracks" and a.name.startswith("clip_")
    assert api.track_folder(str(tmp_path), cfg) != a


def test_track_cancel_writes_nothing(blender, sample_clip, tmp_path):
    from depth_mocap.addon import api
    from depth_mocap.addon.jobs import JobRunner

    bpy = blender
    out = tmp_path / "cancelled"
    runner = JobRunner(api.track_job(str(sample_clip), None, out))
    for _ in range(5):
        runner.step(0.0)
    assert not runner.done and runner.progress.stage == "track"  # the default (fused) tracker's stage
    runner.cancel()
    assert not out.exists() or not any(out.iterdir())
    assert len(bpy.data.objects) == 0 and len(bpy.data.actions) == 0


def test_track_bad_clip_reports(blender, tmp_path):
    bpy = blender
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "camera.json").write_text("{not json")
    with pytest.raises(RuntimeError, match="camera.json"):
        bpy.ops.mocap.track(filepath=str(bad), out_dir=str(tmp_path / "o"))
    bpy.context.scene.depth_mocap.last_clip = ""
    with pytest.raises(RuntimeError, match="import a clip first"):
        bpy.ops.mocap.track()
    with pytest.raises(RuntimeError, match="track a clip first"):
        bpy.ops.mocap.create_rig()
    bpy.context.scene.depth_mocap.track_dir = str(tmp_path)
    with pytest.raises(RuntimeError, match="no tracking result"):
        bpy.ops.mocap.bake()
    assert len(bpy.data.objects) == 0 and not (tmp_path / "o" / "poses.npz").exists()


def test_bake_reproduces_core_curves_and_keypoints(blender, track_dir):
    """The baked curves read back (foreach_get) equal core's FCurveData, and Blender's own evaluation
    of the rig puts the key-point bones where the solved key-points are."""
    from depth_mocap.addon import api, bake
    from depth_mocap.core.anim.bake import fcurve_data
    from depth_mocap.core.anim.human import human_animation, keypoints_world, skeleton_keypoints
    from depth_mocap.core.anim.skeleton import pose_matrices

    bpy = blender
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.0
    outputs = api.load_track(track_dir)
    rig = api.create_human_rig(bpy.context, outputs)
    report = api.bake(bpy.context, rig, outputs, cleanup=None, frame_start=11)
    print(report.summary())
    assert report.diagnostics["rig_mismatch_m"] < 1e-5
    anim = human_animation(outputs.arrays)
    want = {(c.data_path, c.index): c.co for c in fcurve_data(anim, 11, 30.0)}
    got = bake.read_fcurves(rig)
    assert got.keys() == want.keys()
    worst = max(float(np.abs(got[k] - want[k]).max()) for k in want)
    print(f"baked keys vs core FCurveData: worst difference {worst:.2e} (float32 storage)")

    for k in want:
        np.testing.assert_allclose(got[k][:, 1], want[k][:, 1], atol=1e-6)
        np.testing.assert_array_equal(got[k][:, 0], want[k][:, 0].astype(np.float32))
    assert (scene.frame_start, scene.frame_end) == (int(report.frame_start), int(report.frame_end))

    kp_world = keypoints_world(outputs.arrays)
    P_core = pose_matrices(anim)
    names = anim.skeleton.names
    valid = np.flatnonzero(anim.valid)
    errs, errs_core = [], []
    for i in valid[:: max(1, len(valid) // 12)]:
        scene.frame_set(11 + int(i))
        pm = _pose_matrices(rig)
        P = np.stack([pm[n] for n in names])[None]
        k_bl = skeleton_keypoints(anim.skeleton, P)[0]
        ok = np.isfinite(kp_world[i]).all(1)
        errs.append(np.linalg.norm(k_bl[ok] - kp_world[i][ok], axis=1).max())
        errs_core.append(np.abs(P[0] - P_core[i]).max())
    print(f"Blender-evaluated key-points vs solved (world): max {max(errs) * 1000:.4f} mm; "
          f"pose matrices vs core FK: max {max(errs_core):.2e}")
    assert max(errs) < 1e-4 and max(errs_core) < 1e-4


def test_bake_operators_end_to_end_keep_user_action_and_undo(blender, track_dir):
    from depth_mocap.addon import bake
    from depth_mocap.core.anim.types import FCurveData

    bpy = blender
    _scene_with_track(bpy, track_dir)
    assert bpy.ops.mocap.create_rig() == {"FINISHED"}
    rig = bpy.context.scene.depth_mocap.rig
    assert rig is not None and rig.type == "ARMATURE" and "depth_mocap_rig" in rig
    # the user's own action on the rig
    frames = np.arange(1, 5, dtype=float)
    user = bake.write_action(rig, [FCurveData('pose.bones["head"].rotation_quaternion', 0, "head",
                                              np.column_stack([frames, np.ones(4)]))], "UserAction")
    user.use_fake_user = False
    before = bake.read_fcurves(rig)
    bpy.ops.ed.undo_push(message="before bake")
    n_actions = len(bpy.data.actions)
    # undo=True: the operator pushes its own undo step, as when run from the UI
    assert bpy.ops.mocap.bake("EXEC_DEFAULT", True) == {"FINISHED"}
    assert len(bpy.data.actions) == n_actions + 1
    baked = rig.animation_data.action
    assert baked != user and user.use_fake_user and len(bake.read_fcurves(rig)) > 40
    assert all(rig.pose.bones[n].rotation_mode == "QUATERNION" for n in ("pelvis", "thigh.L", "forearm.R"))
    # pip bpy runs bpy.ops.ed.undo: one undo removes the bake's step and its action
    rig_name = rig.name
    bpy.ops.ed.undo()
    rig = bpy.data.objects[rig_name]
    assert len(bpy.data.actions) == n_actions
    assert rig.animation_data.action.name == "UserAction"
    after = bake.read_fcurves(rig)
    assert before.keys() == after.keys() and all(np.array_equal(before[k], after[k]) for k in before)
    bpy.ops.ed.redo()
    rig = bpy.data.objects[rig_name]
    assert len(bpy.data.actions) == n_actions + 1 and rig.animation_data.action.name != "UserAction"


def test_bake_refuses_other_rigs(blender, track_dir):
    from depth_mocap.addon import api
    from depth_mocap.addon.armature import create_armature
    from depth_mocap.core.anim.types import Skeleton

    bpy = blender
    outputs = api.load_track(track_dir)
    rest = np.eye(4)[None].repeat(2, 0)
    rest[1, :3, 3] = (0, 1, 0)
    other = create_armature(bpy.context, Skeleton(("Hips", "Spine"), np.array([-1, 0]), rest, np.ones(2)), "Other")
    with pytest.raises(MissingBonesError, match="not a DepthMocap human rig"):
        api.bake(bpy.context, other, outputs)
    rig = api.create_human_rig(bpy.context, outputs)
    bpy.context.scene.depth_mocap.track_dir = str(track_dir)
    rig.scale = (2, 2, 2)
    bpy.context.view_layer.update()
    with pytest.raises(ConfigError, match="apply its scale"):
        api.bake(bpy.context, rig, outputs)
    bpy.context.scene.depth_mocap.rig = rig
    with pytest.raises(RuntimeError, match="apply its scale"):
        bpy.ops.mocap.bake()
    assert len(bpy.data.actions) == 0


def test_show_keypoints_markers_follow_the_solved_keypoints(blender, track_dir):
    from depth_mocap.core.anim.human import keypoints_world
    from depth_mocap.core.keypoints import KEYPOINT_NAMES
    from depth_mocap.core.pipeline import load_outputs

    bpy = blender
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.0
    _scene_with_track(bpy, track_dir)
    assert bpy.ops.mocap.show_keypoints() == {"FINISHED"}
    markers = {o["depth_mocap_keypoint"]: o for o in bpy.data.objects if "depth_mocap_keypoint" in o}
    assert sorted(markers) == sorted(KEYPOINT_NAMES)
    assert len({o.users_collection[0].name for o in markers.values()}) == 1
    kp = keypoints_world(load_outputs(track_dir).arrays)
    worst = 0.0
    for i in (0, 40, 100, 135):
        scene.frame_set(1 + i)
        for j, name in enumerate(KEYPOINT_NAMES):
            if np.isfinite(kp[i, j]).all():
                worst = max(worst, float(np.abs(np.array(markers[name].location) - kp[i, j]).max()))
    print(f"key-point markers vs solved key-points: max {worst * 1000:.4f} mm")
    assert worst < 1e-5


def test_export_bvh_and_fbx(blender, track_dir, tmp_path):
    bpy = blender
    _scene_with_track(bpy, track_dir)
    bpy.ops.mocap.create_rig()
    bpy.ops.mocap.bake()
    rig = bpy.context.scene.depth_mocap.rig
    bvh, fbx = tmp_path / "a.bvh", tmp_path / "a.fbx"
    assert bpy.ops.mocap.export_bvh(filepath=str(bvh)) == {"FINISHED"}
    assert bpy.ops.mocap.export_fbx(filepath=str(fbx)) == {"FINISHED"}
    text = bvh.read_text()
    first, last = (int(x) for x in rig.animation_data.action.frame_range)
    assert "ROOT pelvis" in text and f"Frames: {last - first + 1}" in text
    for bone in rig.data.bones:
        assert f" {bone.name}\n" in text or f" {bone.name}\r\n" in text, bone.name
    assert fbx.stat().st_size > 10_000 and fbx.read_bytes()[:18] == b"Kaydara FBX Binary"
    # and Blender's BVH importer reads it back with the same bones and frame count
    n_before = len(bpy.data.objects)
    bpy.ops.import_anim.bvh(filepath=str(bvh))
    imported = [o for o in bpy.data.objects if o.type == "ARMATURE" and o != rig]
    assert len(bpy.data.objects) == n_before + 1 and len(imported) == 1
    assert {b.name for b in imported[0].data.bones} == {b.name for b in rig.data.bones}


def test_export_without_an_action_reports(blender, track_dir, tmp_path):
    bpy = blender
    _scene_with_track(bpy, track_dir)
    bpy.ops.mocap.create_rig()
    with pytest.raises(RuntimeError, match="bake first"):
        bpy.ops.mocap.export_bvh(filepath=str(tmp_path / "x.bvh"))
    assert not (tmp_path / "x.bvh").exists()


def test_settings_round_trip_configs(blender):
    from depth_mocap.addon.properties import BakeSettings
    from depth_mocap.core.pipeline import TrackConfig

    bpy = blender
    s = bpy.context.scene.depth_mocap
    for cfg in (TrackConfig(method="fused", body="upper", solver_rate_hz=250.0, collision=False, height_m=1.75),
                TrackConfig()):
        s.track_settings.from_config(cfg)
        assert s.track_settings.to_config() == cfg
    for cfg in (BakeSettings(7, False, False), BakeSettings()):
        s.bake_settings.from_config(cfg)
        assert s.bake_settings.to_config() == cfg


def test_track_places_the_imported_camera_so_cloud_and_keypoints_line_up(blender, sample_clip, tmp_path):
    """After Track, the imported camera sits at T_world_cam (floor at z = 0): the point cloud in the
    world surrounds the solved key-points (each torso/head key-point has cloud points nearby)."""
    from scipy.spatial import cKDTree

    from depth_mocap.addon import api
    from depth_mocap.core.anim.human import keypoints_world
    from depth_mocap.core.frames import T_CAM_BCAM
    from depth_mocap.core.keypoints import KEYPOINT_INDEX
    bpy = blender
    bpy.context.scene.depth_mocap.import_settings.stride = 2
    assert bpy.ops.mocap.import_clip(filepath=str(sample_clip)) == {"FINISHED"}
    cloud = next(o for o in bpy.data.objects if "depth_mocap_clip" in o)
    cam = cloud.parent
    frame_start = bpy.context.scene.frame_start
    out = tmp_path / "t"
    assert bpy.ops.mocap.track(out_dir=str(out)) == {"FINISHED"}
    outputs = api.load_track(out)
    np.testing.assert_allclose(np.array(cam.matrix_world), outputs.T_world_cam @ T_CAM_BCAM, atol=1e-5)
    kp = keypoints_world(outputs.arrays)
    dists = {n: [] for n in ("head", "waist", "left_shoulder", "right_shoulder")}
    for i in range(0, kp.shape[0], 15):
        bpy.context.scene.frame_set(frame_start + i)
        bpy.context.view_layer.update()
        n = len(cloud.data.vertices)
        co = np.zeros(3 * n, np.float32)
        cloud.data.vertices.foreach_get("co", co)
        M = np.array(cloud.matrix_world)
        pts = co.reshape(-1, 3) @ M[:3, :3].T + M[:3, 3]
        tree = cKDTree(pts)
        for name in dists:
            p = kp[i, KEYPOINT_INDEX[name]]
            if np.isfinite(p).all():
                dists[name].append(tree.query(p)[0])
    med = {n: float(np.median(d)) for n, d in dists.items()}
    print("nearest cloud point to the solved key-point (median over frames): "
          + ", ".join(f"{n} {100 * v:.1f} cm" for n, v in med.items()))
    # key-points are joint centres inside the body: the skin is a body radius away (head ~9 cm)
    assert max(med.values()) < 0.10  # within a body radius of the skin: on the body part


def test_bake_frame_rate_mapping(blender, track_dir):
    """A 30 fps clip in a 24 fps scene: resampled keys on whole scene frames, and where scene and clip
    times coincide (every 4th scene frame = every 5th clip frame) Blender's pose equals the clip's;
    without the mapping one key per clip frame."""
    from depth_mocap.addon import api, bake
    from depth_mocap.core.anim.human import human_animation
    from depth_mocap.core.anim.skeleton import pose_matrices

    bpy = blender
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    outputs = api.load_track(track_dir)
    n = len(outputs.arrays["pose_valid"])
    rig = api.create_human_rig(bpy.context, outputs)
    report = api.bake(bpy.context, rig, outputs, cleanup=None, frame_start=5, use_scene_fps=True)
    assert (report.frame_start, report.frame_end) == (5, 5 + int((n - 1) * 24 // 30))
    keys = bake.read_fcurves(rig)
    frames = next(co[:, 0] for (p, _), co in keys.items() if p.endswith('["thigh.L"].rotation_quaternion'))
    np.testing.assert_array_equal(frames, np.round(frames))
    anim = human_animation(outputs.arrays)
    P = pose_matrices(anim)
    worst = 0.0
    for j in range(0, (n - 1) // 5, 6):
        scene.frame_set(5 + 4 * j)
        pm = _pose_matrices(rig)
        got = np.stack([pm[b] for b in anim.skeleton.names])
        worst = max(worst, float(np.abs(got - P[5 * j]).max()))
    print(f"24 fps scene vs 30 fps clip at coinciding times: max pose-matrix difference {worst:.2e}")
    assert worst < 1e-4
    report = api.bake(bpy.context, rig, outputs, cleanup=None, frame_start=1, use_scene_fps=False)
    assert (report.frame_start, report.frame_end) == (1, n)
