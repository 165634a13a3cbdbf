"""Import Depth Clip inside Blender (pip bpy): camera, animated point cloud, image sequence."""
import numpy as np
import pytest

from depth_mocap.core.camera import Intrinsics
from depth_mocap.core.clip import CanonicalClip, write_canonical_clip
from depth_mocap.core.preview import ImportConfig, PreviewConfig, preview_points_bcam


def _cloud_points(obj):
    n = len(obj.data.vertices)
    co = np.zeros(3 * n, np.float32)
    obj.data.vertices.foreach_get("co", co)
    return co.reshape(n, 3)


def test_import_creates_camera_cloud_and_sequence(blender, tiny_clip):
    from depth_mocap.addon import api

    bpy = blender
    res = api.import_clip(str(tiny_clip), ImportConfig(preview=PreviewConfig(stride=1)))
    scene = bpy.context.scene
    assert (scene.frame_start, scene.frame_end) == (1, 6)
    assert (scene.render.resolution_x, scene.render.resolution_y) == (64, 48)
    assert scene.render.fps == 30
    cam = bpy.data.objects[res.camera_object]
    cloud = bpy.data.objects[res.cloud_object]
    assert cloud.parent == cam and cam.type == "CAMERA"
    img = bpy.data.images[res.image]
    assert img.source == "SEQUENCE" and img.colorspace_settings.is_data
    assert cam.data.background_images[0].image == img
    clip = CanonicalClip(tiny_clip)
    for f in (1, 4, 6, 2):
        scene.frame_set(f)
        want = preview_points_bcam(clip.depth_m(f - 1), clip.intrinsics, PreviewConfig(stride=1))
        got = _cloud_points(cloud)
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, atol=1e-6)
        depth = np.zeros(len(got), np.float32)
        cloud.data.attributes["depth_m"].data.foreach_get("value", depth)
        np.testing.assert_allclose(depth, -want[:, 2], atol=1e-6)  # drives the depth colours
    scene.frame_set(20)  # past the clip: the preview is empty, not stale
    assert len(cloud.data.vertices) == 0


@pytest.mark.parametrize("intr", [
    Intrinsics(64, 48, 60.0, 60.0, 31.5, 23.5),   # centred, square pixels
    Intrinsics(64, 48, 60.0, 62.0, 27.0, 26.0),   # off-centre, non-square pixels
    Intrinsics(48, 64, 55.0, 50.0, 20.0, 35.0),   # portrait, fx > fy
])
def test_blender_camera_reproduces_intrinsics(blender, tmp_path, intr):
    """A world point that back-projects from pixel (u, v) lands on that pixel through Blender's camera."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    from depth_mocap.addon import api

    bpy = blender
    clip_dir = tmp_path / "c"
    write_canonical_clip(clip_dir, [np.full((intr.height, intr.width), 2.0, np.float32)], intr, 30.0)
    res = api.import_clip(str(clip_dir), ImportConfig(preview=PreviewConfig(stride=1)))
    scene = bpy.context.scene
    cam = bpy.data.objects[res.camera_object]
    bpy.context.view_layer.update()
    cloud = bpy.data.objects[res.cloud_object]
    pts_local = _cloud_points(cloud)  # row-major pixel order, stride 1
    M = np.array(cloud.matrix_world)
    us, vs = np.meshgrid(np.arange(intr.width), np.arange(intr.height))
    errs = []
    for k in np.linspace(0, len(pts_local) - 1, 25).astype(int):
        pw = M[:3, :3] @ pts_local[k] + M[:3, 3]
        ndc = world_to_camera_view(scene, cam, Vector(pw))
        u_px = ndc.x * intr.width - 0.5
        v_px = (1.0 - ndc.y) * intr.height - 0.5
        errs.append(max(abs(u_px - us.ravel()[k]), abs(v_px - vs.ravel()[k])))
    assert max(errs) < 1e-3, f"reprojection error up to {max(errs):.4f} px"


def test_operator_reports_bad_clip(blender, tmp_path):
    bpy = blender
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "camera.json").write_text("{not json")
    with pytest.raises(RuntimeError, match="camera.json"):
        bpy.ops.mocap.import_clip(filepath=str(bad / "camera.json"))
    assert len(bpy.data.objects) == 0 and len(bpy.data.images) == 0  # nothing half-made


def test_operator_imports_via_camera_json(blender, tiny_clip):
    bpy = blender
    assert bpy.ops.mocap.import_clip(filepath=str(tiny_clip / "camera.json")) == {"FINISHED"}
    assert bpy.context.scene.depth_mocap.last_clip == str(tiny_clip)
    assert sum(1 for o in bpy.data.objects if "depth_mocap_clip" in o) == 1


def test_preview_survives_save_and_reload(blender, tiny_clip, tmp_path, monkeypatch):
    """Imported with a relative path, saved, reopened from elsewhere: the preview still follows the frame."""
    from depth_mocap.addon import api

    bpy = blender
    monkeypatch.chdir(tiny_clip.parent)
    api.import_clip(tiny_clip.name, ImportConfig(preview=PreviewConfig(stride=1)))
    out = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(out))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    monkeypatch.chdir("/")
    bpy.ops.wm.open_mainfile(filepath=str(out))
    cloud = next(o for o in bpy.data.objects if "depth_mocap_clip" in o)
    clip = CanonicalClip(tiny_clip)
    for f in (3, 1):
        bpy.context.scene.frame_set(f)
        want = preview_points_bcam(clip.depth_m(f - 1), clip.intrinsics, PreviewConfig(stride=1))
        np.testing.assert_allclose(_cloud_points(cloud), want, atol=1e-6)


def test_non_canonical_clip_converts_to_cache_and_cancel_cleans_up(blender, tiny_clip, tmp_path):
    """An .npz clip is converted into the cache folder; cancelling mid-way leaves no folder."""
    from depth_mocap.addon import api
    from depth_mocap.addon.jobs import JobRunner

    bpy = blender
    clip = CanonicalClip(tiny_clip)
    npz = tmp_path / "clip.npz"
    i = clip.intrinsics
    np.savez(npz, depth=np.stack([clip.depth_m(k) for k in range(len(clip))]), fx=i.fx, fy=i.fy, cx=i.cx, cy=i.cy,
             fps=30.0)
    cache = tmp_path / "cache"
    config = ImportConfig(cache_dir=str(cache))
    runner = JobRunner(api.import_clip_job(str(npz), config))
    runner.step(0.0)  # opened
    runner.step(0.0)  # first converted frame
    assert cache.is_dir() and any(cache.iterdir())
    runner.cancel()
    assert not any(cache.iterdir()), "a cancelled conversion must not leave a partial clip"
    assert len(bpy.data.objects) == 0

    res = api.import_clip(str(npz), config)
    assert res.converted and res.canonical_path.startswith(str(cache))
    conv = CanonicalClip(res.canonical_path)
    assert len(conv) == len(clip)
    np.testing.assert_allclose(conv.depth_m(2), clip.depth_m(2), atol=0.0006)


def test_settings_round_trip_config(blender):
    """Scene settings carry an ImportConfig both ways (values chosen exact in float32)."""
    bpy = blender
    s = bpy.context.scene.depth_mocap.import_settings
    cfg = ImportConfig(preview=PreviewConfig(stride=3, max_depth_m=4.0, point_radius_m=0.0625), cache_dir="/tmp/x",
                       set_scene=False, camera_height_m=1.5, frame_start=10)
    s.from_config(cfg)
    assert s.to_config() == cfg


def test_compat_shims_on_this_blender(blender):
    from depth_mocap.addon import selfcheck

    res = selfcheck.run()
    assert res["ok"], res
    assert len(blender.data.objects) == 0 and len(blender.data.actions) == 0  # it cleaned up
