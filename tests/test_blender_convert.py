"""``depth-mocap convert``: one clip or a folder of clips to scene.blend + animation.bvh + track files."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np


def _bvh_joints_and_frames(path: Path) -> tuple[list[str], int]:
    text = path.read_text()
    joints = [ln.split()[1] for ln in text.splitlines() if ln.strip().startswith(("ROOT", "JOINT"))]
    frames = int(text.split("Frames:")[1].split()[0])
    return joints, frames

BIN = Path(sys.executable).parent / "depth-mocap"
OUTPUTS = {"scene.blend", "animation.bvh", "keypoints.json", "detections.json", "poses.npz"}


def _convert(*args, timeout=900):
    return subprocess.run([str(BIN), "convert", *map(str, args)], capture_output=True, text=True, timeout=timeout)


def _open(bpy, path):
    bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False)
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    return arms


def test_convert_one_clip_writes_a_scene_with_the_baked_rig(blender, sample_clip, tmp_path):
    out = tmp_path / "one"
    r = _convert(sample_clip, "--out", out)
    assert r.returncode == 0, r.stderr
    assert "clip frames/s end to end" in r.stdout
    assert {p.name for p in out.iterdir()} >= OUTPUTS and not list(out.glob("*.part"))
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # the staging folder is gone
    with np.load(out / "poses.npz") as z:
        n = len(z["time_s"])
    joints, frames = _bvh_joints_and_frames(out / "animation.bvh")
    assert frames == n and len(joints) == 19  # the scene runs at the clip's frame rate: one key per clip frame
    arms = _open(blender, out / "scene.blend")
    assert len(arms) == 1
    arm = arms[0]
    ad = arm.animation_data
    assert ad is not None and ad.action is not None
    from depth_mocap.addon import compat

    curves = compat.action_fcurves_of(arm)
    assert len(curves) > 19 and max(len(fc.keyframe_points) for fc in curves) == n
    scene = blender.context.scene
    assert scene.frame_start == 1 and scene.frame_end == n
    # running it again without --overwrite refuses and leaves the files as they were
    before = (out / "scene.blend").stat().st_mtime_ns
    r = _convert(sample_clip, "--out", out)
    assert r.returncode == 2 and "exists; pass --overwrite" in r.stderr
    assert (out / "scene.blend").stat().st_mtime_ns == before


def _mixamo_rig_blend(bpy, path: Path) -> None:
    """A character rig with Mixamo names and other proportions than the subject's, saved to ``path``."""
    from depth_mocap.addon.armature import create_armature
    from depth_mocap.core.anim import Skeleton
    from depth_mocap.core.anim.human import human_skeleton
    from depth_mocap.core.human.model import BodyDimensions

    bpy.ops.wm.read_factory_settings(use_empty=True)
    sk = human_skeleton(BodyDimensions.from_height(1.85))
    import json

    doc = json.loads((Path(__file__).resolve().parents[1] / "rigs" / "bonemaps" / "mixamo.json").read_text())
    mixamo = {src: names[0] for src, names in doc["bones"].items()}
    names = tuple(f"mixamorig:{mixamo[n]}" for n in sk.names)
    create_armature(bpy.context, Skeleton(names, sk.parents, sk.rest_matrix, sk.length_m), "Character")
    bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False)


def test_convert_onto_a_users_rig_leaves_the_rig_file_alone(blender, sample_clip, tmp_path):
    rig = tmp_path / "character.blend"
    _mixamo_rig_blend(blender, rig)
    before = rig.read_bytes()
    out = tmp_path / "retarget"
    r = _convert(sample_clip, "--out", out, "--rig", f"{rig}:Character")
    assert r.returncode == 0, r.stderr
    assert rig.read_bytes() == before
    arms = _open(blender, out / "scene.blend")
    assert [a.name for a in arms] == ["Character"] and arms[0].animation_data.action is not None
    joints, _ = _bvh_joints_and_frames(out / "animation.bvh")
    assert "mixamorig:Hips" in joints
    # an armature name that is not in the file lists the ones that are
    r = _convert(sample_clip, "--out", tmp_path / "x", "--rig", f"{rig}:Nobody")
    assert r.returncode == 2 and "no armature object named 'Nobody'" in r.stderr and "Character" in r.stderr
    assert not (tmp_path / "x" / "scene.blend").exists()


def test_convert_a_folder_converts_the_good_clips_and_lists_the_broken(sample_clip, tmp_path):
    clips = tmp_path / "clips"
    clips.mkdir()
    (clips / "good").symlink_to(sample_clip, target_is_directory=True)
    (clips / "broken.npz").write_bytes(b"PK\x03\x04" + b"\0" * 100)  # truncated archive
    (clips / "empty_folder").mkdir()
    out = tmp_path / "out"
    r = _convert(clips, "--out", out, "--jobs", "2")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "converted 1 of 3 clips" in r.stdout
    assert "broken.npz" in r.stdout and "empty_folder" in r.stdout
    assert {p.name for p in (out / "good").iterdir()} >= OUTPUTS
    assert not (out / "broken").exists() or not (out / "broken" / "scene.blend").exists()
    logs = {p.name for p in (out / "logs").iterdir()}
    assert logs == {"good.log", "broken.log", "empty_folder.log"}
    assert "error:" in (out / "logs" / "broken.log").read_text()


def test_blender_command_convert_runs_in_the_running_blender(blender, sample_clip, tmp_path, capsys):
    from depth_mocap import cli

    out = tmp_path / "in_blender"
    assert cli.blender_command(["convert", str(sample_clip), "--out", str(out), "--smooth", "0"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert (out / "scene.blend").is_file()
    assert cli.blender_command(["convert", str(sample_clip), "--out", str(out), "--smooth", "2"]) == 2


#: paths opened for writing while :data:`_WATCH` is set (a process-wide audit hook: it cannot be
#: removed, so it records only while asked to)
_WATCH: list = []
_OPENED: list = []


def _record_open(event, args):
    if _WATCH and event == "open" and args and isinstance(args[0], (str, bytes, Path)):
        mode = args[1] if len(args) > 1 and isinstance(args[1], str) else ""
        flags = args[2] if len(args) > 2 and isinstance(args[2], int) else 0
        if any(c in mode for c in "wax+") or flags & (os.O_WRONLY | os.O_RDWR):
            _OPENED.append(str(args[0] if not isinstance(args[0], bytes) else args[0].decode()))


def test_convert_writes_animation_bvh_once_with_blenders_exporter(blender, sample_clip, tmp_path):
    """One writer for animation.bvh in convert: Blender's exporter of the baked rig (it carries the
    clean-up and the user's rig); the track files are staged without core's model BVH."""
    from depth_mocap.addon.convert import convert_clip_job
    from depth_mocap.core.pipeline import TrackConfig
    from depth_mocap.core.progress import drain

    sys.addaudithook(_record_open)
    out = tmp_path / "once"
    _OPENED.clear()
    _WATCH.append(True)
    try:
        report = drain(convert_clip_job(sample_clip, out, track_config=TrackConfig(method="features")))
    finally:
        _WATCH.clear()
    bvh_writes = [p for p in _OPENED if Path(p).name.startswith("animation.bvh")]
    print(f"animation.bvh opened for writing {len(bvh_writes)} time(s): {bvh_writes}")
    assert len(bvh_writes) == 1, bvh_writes
    assert any(Path(p).name == "poses.npz.part" for p in _OPENED)  # the hook sees the track files being written
    assert str(out / "animation.bvh") in report.files and (out / "animation.bvh").is_file()
    joints, frames = _bvh_joints_and_frames(out / "animation.bvh")
    from depth_mocap.rigs import human_armature

    assert joints[0] == human_armature.BONE_NAMES[0] != "Hips"  # the rig's bones, not core's CMU joint names
    with np.load(out / "poses.npz") as z:
        assert frames == len(z["time_s"])
    # the counter sees core's writer too: ``track``'s files written from the same folder
    from depth_mocap.core.pipeline import load_outputs

    _OPENED.clear()
    _WATCH.append(True)
    try:
        load_outputs(out).write(tmp_path / "track")
    finally:
        _WATCH.clear()
    assert len([p for p in _OPENED if Path(p).name.startswith("animation.bvh")]) == 1
