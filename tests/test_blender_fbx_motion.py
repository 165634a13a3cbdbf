"""Mocap from FBX through Blender's importer: a BVH imported by Blender's BVH importer and written
by Blender's FBX exporter reads back into the same key-points as the BVH itself."""
from __future__ import annotations

import numpy as np
import pytest

from test_motion_naming import KP, NAMINGS, naming_bvh

from depth_mocap.core.errors import MotionFormatError
from depth_mocap.core.motion import STANDARD_INDEX, load_motion


def _fbx_from_bvh(bpy, bvh, fbx):
    from depth_mocap.addon import api, compat
    compat.ensure_bundled_addon("io_anim_bvh")
    bpy.ops.import_anim.bvh(filepath=str(bvh), global_scale=0.01, frame_start=1, use_fps_scale=False,
                            update_scene_fps=True, update_scene_duration=True, axis_forward="-Z", axis_up="Y")
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    bpy.context.scene.frame_end = int(arm.animation_data.action.frame_range[1])   # the exporter bakes the scene range
    api.export_fbx(bpy.context, arm, fbx)
    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.mark.parametrize("naming", ["bandai_namco", "unreal"])
def test_fbx_reads_like_the_bvh(blender, tmp_path, naming):
    from depth_mocap.addon.fbx_motion import load_fbx_motion
    bpy = blender
    bvh, fbx = tmp_path / "take.bvh", tmp_path / "take.fbx"
    bvh.write_text(naming_bvh(NAMINGS[naming]))
    ref = load_motion(bvh, bvh_scale_m_per_unit=0.01)
    _fbx_from_bvh(bpy, bvh, fbx)
    n_objects = len(bpy.data.objects)
    clip = load_fbx_motion(fbx)
    assert len(bpy.data.objects) == n_objects and not bpy.data.actions      # the file is left as it was
    print(f"\n{naming} via FBX: {len(clip.joint_names)} bones, {clip.n_frames} frames at {clip.fps:g} Hz, "
          f"convention {clip.skeleton.convention}")
    assert clip.n_frames == ref.n_frames and clip.fps == pytest.approx(ref.fps, rel=1e-3)
    err = np.linalg.norm(clip.standard_positions_m[:, KP] - ref.standard_positions_m[:, KP], axis=-1)
    print(f"  key-points vs the BVH: head {err[:, 0].max() * 1000:.1f} mm, the others max "
          f"{err[:, 1:].max() * 1000:.4f} mm")
    assert KP[0] == STANDARD_INDEX["head"]
    # FBX has no End Sites: the head centre comes from the neck direction instead of the head's end
    assert err[:, 0].max() < 0.03 and err[:, 1:].max() < 1e-4   # the head turns 10 degrees on the neck in frame 1


def test_fbx_errors_and_the_command_line(blender, tmp_path, capsys):
    from depth_mocap.addon.fbx_motion import load_fbx_motion
    from depth_mocap.cli import main
    with pytest.raises(MotionFormatError, match="no such FBX file"):
        load_fbx_motion(tmp_path / "nope.fbx")
    bad = tmp_path / "bad.fbx"
    bad.write_bytes(b"not an fbx at all")
    with pytest.raises(MotionFormatError, match="FBX importer cannot read it"):
        load_fbx_motion(bad)
    bvh, fbx = tmp_path / "take.bvh", tmp_path / "take.fbx"
    bvh.write_text(naming_bvh(NAMINGS["bandai_namco"]))
    _fbx_from_bvh(blender, bvh, fbx)
    out = tmp_path / "rt"
    st = main(["retarget", "--motion", str(fbx), "--robot", "asimo_like", "--out", str(out), "--rate", "30",
               "--no-collision", "--no-blend"])
    assert st == 0, capsys.readouterr().err
    assert (out / "robot_motion.npz").is_file()
