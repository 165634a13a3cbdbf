"""Scriptable scene API: what the operators call, usable from any Blender Python script.

    from bl_ext.user_default.depth_mocap.addon import api   # or the dev package name
    result = api.import_clip("/path/to/clip")

All numerics come from ``core``; this module only writes the scene, in one place per task.
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import bpy
from mathutils import Matrix
import numpy as np

from ..core.clip import CanonicalClip, open_clip
from ..core.clip.convert import to_canonical
from ..core.anim.types import FCurveData
from ..core.errors import ClipFormatError, ConfigError, MissingBonesError, MocapError
from ..core.frames import T_CAM_BCAM, default_T_world_cam
from ..core.preview import ImportConfig, blender_camera_params
from ..core.progress import Job, Progress, drain
from . import armature, compat, pointcloud
from .bake import write_action

#: Custom properties: the track folder a rig was made from; the key-point an empty shows.
TRACK_PROPERTY = "depth_mocap_track"
KEYPOINT_PROPERTY = "depth_mocap_keypoint"

__all__ = ["PreparedClip", "ImportResult", "import_clip_job", "create_clip_objects", "import_clip", "cache_root",
           "track_folder", "track_job", "track", "clip_cameras", "show_overlays", "OVERLAY_FOLDER", "load_track",
           "align_clip_camera", "create_human_rig", "BakeReport", "bake",
           "retarget_bake", "detect_bone_map", "show_keypoints", "export_bvh", "export_fbx"]


@dataclass(frozen=True)
class PreparedClip:
    """A clip ready to show: its canonical folder (the source itself, or a converted cache)."""

    source_path: str
    canonical: CanonicalClip
    info: dict
    converted: bool


@dataclass(frozen=True)
class ImportResult:
    camera_object: str
    cloud_object: str
    image: str
    frame_start: int
    frame_end: int
    info: dict
    canonical_path: str
    converted: bool

    def summary(self) -> str:
        i = self.info
        return (
            f"Imported {Path(self.source_path_display).name}: {i['frames']} frames {i['width']}x{i['height']} "
            f"at {i['fps']:g} fps ({i['format']}), frames {self.frame_start}-{self.frame_end}"
            + (f"; converted to {self.canonical_path}" if self.converted else "")
        )

    @property
    def source_path_display(self) -> str:
        return self.info["path"]


def cache_root(config: ImportConfig) -> Path:
    """Folder where non-canonical clips are converted: the setting, else beside the .blend, else temp."""
    if config.cache_dir:
        return Path(bpy.path.abspath(config.cache_dir))
    if bpy.data.filepath:
        return Path(bpy.data.filepath).parent / "depth_mocap_cache"
    from .preferences import root_package

    addon = bpy.context.preferences.addons.get(root_package())
    if addon is not None and addon.preferences is not None and addon.preferences.default_cache_dir:
        return Path(bpy.path.abspath(addon.preferences.default_cache_dir))
    return Path(tempfile.gettempdir()) / "depth_mocap_cache"


def _cache_folder(clip, config: ImportConfig) -> Path:
    src = Path(clip.path).resolve()
    st = src.stat()
    key = hashlib.sha1(f"{src}|{st.st_size}|{st.st_mtime_ns}".encode()).hexdigest()[:10]
    return cache_root(config) / f"{src.stem}_{key}"


def _resolve_clip_path(path: str) -> Path:
    # Absolute, so the saved .blend finds its clip from any working directory.
    p = Path(bpy.path.abspath(path)).resolve()
    # Picking camera.json or depth.txt in the file browser means "this folder".
    if p.is_file() and p.name in ("camera.json", "depth.txt"):
        p = p.parent
    return p


def import_clip_job(path: str, config: ImportConfig = ImportConfig()) -> "Job[PreparedClip]":
    """Open (and if needed convert) a clip; touches nothing in ``bpy.data``. Cancellable."""
    p = _resolve_clip_path(path)
    clip = open_clip(p)
    try:
        info = clip.describe()
        yield Progress("open", 1, 1)
        if isinstance(clip, CanonicalClip):
            return PreparedClip(str(p), clip, info, False)
        folder = _cache_folder(clip, config)
        if folder.is_dir():
            try:
                cached = CanonicalClip(folder)
                if len(cached) == len(clip):
                    return PreparedClip(str(p), cached, info, True)
            except ClipFormatError:
                pass
            canon = yield from to_canonical(clip, folder, overwrite=True)
        else:
            canon = yield from to_canonical(clip, folder)
        return PreparedClip(str(p), canon, info, True)
    finally:
        clip.close()


def _set_scene_format(scene, prepared: PreparedClip, cam, frame_start: int) -> None:
    r = scene.render
    r.resolution_x, r.resolution_y = cam.resolution_x, cam.resolution_y
    r.resolution_percentage = 100
    r.pixel_aspect_x, r.pixel_aspect_y = cam.pixel_aspect_x, cam.pixel_aspect_y
    fps = prepared.canonical.fps
    base = round(fps) / fps if abs(fps - round(fps)) > 1e-6 else 1.0
    r.fps, r.fps_base = max(1, round(fps)), base
    scene.frame_start = frame_start
    scene.frame_end = frame_start + len(prepared.canonical) - 1


def create_clip_objects(context, prepared: PreparedClip, config: ImportConfig = ImportConfig()) -> ImportResult:
    """Create the camera, the animated point cloud and the depth image sequence for a clip."""
    scene = context.scene
    canon = prepared.canonical
    intr = canon.intrinsics
    name = Path(prepared.source_path).stem or "DepthClip"
    params = blender_camera_params(intr)

    cam_data = bpy.data.cameras.new(f"{name}_camera")
    cam_data.lens = params.lens_mm
    cam_data.sensor_width = params.sensor_width_mm
    cam_data.sensor_height = params.sensor_width_mm  # used when the fit is VERTICAL
    cam_data.sensor_fit = params.sensor_fit
    cam_data.shift_x, cam_data.shift_y = params.shift_x, params.shift_y
    cam_data.clip_start, cam_data.clip_end = 0.05, 100.0
    cam_obj = bpy.data.objects.new(f"{name}_camera", cam_data)
    T_world_bcam = default_T_world_cam(config.camera_height_m) @ T_CAM_BCAM
    cam_obj.matrix_world = Matrix([list(row) for row in T_world_bcam])
    scene.collection.objects.link(cam_obj)

    frame_start = config.frame_start
    img = bpy.data.images.load(str(canon.frame_path(0)), check_existing=False)
    img.name = f"{name}_depth"
    img.source = "SEQUENCE"
    compat.set_image_non_color(img)
    cam_data.show_background_images = True
    bg = cam_data.background_images.new()
    bg.image = img
    bg.alpha = 0.8
    iu = bg.image_user
    iu.frame_duration = len(canon)
    iu.frame_start = frame_start
    iu.frame_offset = -1  # files are numbered from 000000
    iu.use_auto_refresh = True

    cloud_obj = pointcloud.create_cloud_object(
        f"{name}_cloud", str(canon.path), frame_start, config.preview, parent=cam_obj
    )
    scene.collection.objects.link(cloud_obj)

    if config.set_scene:
        _set_scene_format(scene, prepared, params, frame_start)
    if scene.camera is None:
        scene.camera = cam_obj
    pointcloud.update_cloud(cloud_obj, scene.frame_current)
    return ImportResult(cam_obj.name, cloud_obj.name, img.name, frame_start,
                        frame_start + len(canon) - 1, prepared.info, str(canon.path), prepared.converted)


def import_clip(path: str, config: ImportConfig = ImportConfig(), context=None) -> ImportResult:
    """Blocking import (scripts, background mode): open/convert then create the objects."""
    prepared = drain(import_clip_job(path, config))
    return create_clip_objects(context or bpy.context, prepared, config)


# --- tracking, rigs, bakes, exports (issue 6) --------------------------------------------------

def track_folder(clip_path: str, config: ImportConfig = ImportConfig()) -> Path:
    """The output folder of a clip's track in the cache folder: one per clip (re-tracking replaces it)."""
    src = _resolve_clip_path(clip_path)
    key = hashlib.sha1(str(src).encode()).hexdigest()[:10]
    return cache_root(config) / "tracks" / f"{src.stem or 'clip'}_{key}"


def track_job(path: str, config=None, out_dir: str | os.PathLike | None = None, overlays: bool = False) -> "Job":
    """Track a clip (detection + solve, :func:`core.pipeline.track_job`) and write its four track
    files atomically into ``out_dir`` (default :func:`track_folder`). Touches nothing in
    ``bpy.data``; cancelling (closing the generator) before the end writes nothing. Returns the
    :class:`core.pipeline.TrackOutputs` with ``folder`` set. ``overlays`` (features method): also
    write the detector's overlay of every frame (templates and limbs coloured by label) as
    ``OVERLAY_FOLDER/000000.png ...`` in the output folder."""
    import shutil

    from ..core.pipeline import TrackConfig, track_job as core_track_job

    cfg = TrackConfig() if config is None else config
    p = _resolve_clip_path(path)
    if not cfg.solve:
        raise ConfigError("Blender's Track solves the model (a bake needs poses); detection alone is "
                          "'depth-mocap track --no-solve'")
    out = Path(out_dir) if out_dir is not None else track_folder(str(p))
    staging = Path(tempfile.mkdtemp(prefix="depth_mocap_overlays_")) if overlays else None
    try:
        outputs = yield from core_track_job(p, cfg, debug_dir=staging)
        yield Progress("write", 0, 1)
        outputs.write(out, overwrite=True)
        if staging is not None:
            final = out / OVERLAY_FOLDER
            if final.exists():
                shutil.rmtree(final)
            shutil.move(str(staging), str(final))
    finally:
        if staging is not None and staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return dataclasses.replace(outputs, folder=str(out))


#: sub-folder of a track folder holding the detector's overlay PNGs (Track with Overlays on)
OVERLAY_FOLDER = "overlays"


def clip_cameras(clip_path: str) -> list:
    """Camera objects of imported copies of ``clip_path`` (the parents of its point clouds)."""
    src = _resolve_clip_path(clip_path)
    cams = []
    for obj in bpy.data.objects:
        shown = obj.get(pointcloud.PROP_CLIP)
        cam = obj.parent
        if not shown or cam is None or cam.type != "CAMERA" or cam in cams:
            continue
        shown = Path(shown).resolve()
        if shown == src or (shown.name.startswith(f"{src.stem}_") and cam.name.startswith(f"{src.stem}_camera")):
            cams.append(cam)
    return cams


def show_overlays(context, outputs, cameras, frame_start: int = 1) -> str | None:
    """Show a track's overlay PNGs (see :func:`track_job`) as an image sequence in the background of
    ``cameras`` (look through the camera: the overlay of the current frame). Returns the image's
    name, or None when the track has no overlays."""
    folder = Path(outputs.folder or "") / OVERLAY_FOLDER
    first = folder / "000000.png"
    if not outputs.folder or not first.is_file():
        return None
    n = len(list(folder.glob("*.png")))
    img = bpy.data.images.load(str(first), check_existing=False)
    img.name = f"{_clip_name(outputs)}_overlay"
    img.source = "SEQUENCE"
    for cam in cameras:
        data = cam.data
        data.show_background_images = True
        bg = data.background_images.new()
        bg.image = img
        bg.alpha = 1.0
        iu = bg.image_user
        iu.frame_duration = n
        iu.frame_start = frame_start
        iu.frame_offset = -1  # files are numbered from 000000
        iu.use_auto_refresh = True
    return img.name


def track(path: str, config=None, out_dir=None, overlays: bool = False):
    """Blocking :func:`track_job` (scripts, background mode)."""
    return drain(track_job(path, config, out_dir, overlays))


def align_clip_camera(context, outputs, clip_path: str) -> list[str]:
    """Move the camera of an imported clip (the parent of its point cloud) to the pose the track
    found (``T_world_cam``: floor at z = 0), so the point cloud lines up with the rig and the
    key-point markers. Matches clouds showing ``clip_path`` itself or its converted cache folder.
    Returns the names of the cameras moved."""
    T_world_bcam = outputs.T_world_cam @ T_CAM_BCAM
    moved = []
    for cam in clip_cameras(clip_path):
        cam.matrix_world = Matrix([list(row) for row in T_world_bcam])
        moved.append(cam.name)
    return moved


def load_track(folder: str | os.PathLike):
    """Read a saved track folder (:func:`core.pipeline.load_outputs`)."""
    from ..core.pipeline import load_outputs

    if not folder:
        raise ClipFormatError("no tracking result yet: track a clip first (Mocap > Track)")
    return load_outputs(bpy.path.abspath(str(folder)))


def _poses(outputs):
    """``outputs``' solved :class:`~..core.human.track.PoseTrack` (its model is built once, on first use)."""
    if outputs.track is None:
        raise ConfigError("this track holds detections only (no solved poses); track again with the model solve")
    return outputs.track


def _clip_name(outputs) -> str:
    """A name for new data-blocks: the track folder's name without the cache key."""
    if not outputs.folder:
        return "mocap"
    import re

    stem = Path(outputs.folder).name
    m = re.fullmatch(r"(.+)_[0-9a-f]{10}", stem)
    return m.group(1) if m else stem


def create_human_rig(context, outputs, name: str | None = None, collection=None):
    """Create the DepthMocap human armature scaled to the solved subject (``outputs``' segment
    lengths), marked as ours, at the world origin. Returns the armature object."""
    from ..core.anim.human import human_skeleton

    skeleton = human_skeleton(_poses(outputs).model())
    obj = armature.create_armature(context, skeleton, name or f"{_clip_name(outputs)}_rig", collection=collection)
    obj[TRACK_PROPERTY] = outputs.folder or ""
    return obj


@dataclass(frozen=True)
class BakeReport:
    """What a bake wrote: the new action on ``armature``, its frame range and key counts, seconds taken
    (write only / total), and diagnostics from clean-up and retargeting."""

    action: str
    armature: str
    frame_start: float
    frame_end: float
    fcurves: int
    keys: int
    write_s: float
    total_s: float
    diagnostics: dict

    def summary(self) -> str:
        d = self.diagnostics
        extra = ""
        if "scale" in d:
            extra += f", scale {d['scale']:.3f}"
        if "foot_slide_before_m" in d and "foot_slide_after_m" in d:
            extra += f", foot slide {100 * d['foot_slide_before_m']:.1f} -> {100 * d['foot_slide_after_m']:.1f} cm"
        if d.get("rigify_switched_to_fk"):
            extra += f"; switched the Rigify rig to FK ({', '.join(d['rigify_switched_to_fk'])})"
        return (f"Baked {self.action!r} on {self.armature!r}: frames {self.frame_start:g}-{self.frame_end:g}, "
                f"{self.fcurves} curves, {self.keys} keys in {1000 * self.write_s:.1f} ms{extra}")


def _scene_fps(scene) -> float:
    return scene.render.fps / scene.render.fps_base


def _cleanup(anim, cleanup, outputs):
    """Apply ``cleanup`` (a CleanupConfig; None = none) with :func:`core.anim.cleanup.run_cleanup`.
    Returns (animation, diagnostics dict: heading, smoothing cut-off, foot-lock figures)."""
    if cleanup is None:
        return anim, {}
    from ..core.anim.cleanup import run_cleanup

    res = run_cleanup(anim, cleanup, camera_pos_world=outputs.T_world_cam[:3, 3])
    stats = dict(res.stats)
    fl = stats.get("foot_lock")
    if fl:
        stats["foot_slide_before_m"] = float(fl["slide_before_m"])
        stats["foot_slide_after_m"] = float(fl["slide_after_m"])
    return res.animation, stats


def _human_rig_skeleton(arm_obj, outputs):
    """The human rig skeleton of the tracked subject, after checking that ``arm_obj`` is a human rig
    (bone names and hierarchy), and how far ``arm_obj``'s rest joints are from it (m). The bake uses
    the exact skeleton: bone rests of the human rig have the same orientations for every subject, so a
    rig made for another subject gets the same rotations (only its key-points sit elsewhere)."""
    from ..core.anim.human import human_skeleton

    have = armature.skeleton_from_armature(arm_obj)
    want = human_skeleton(_poses(outputs).model())
    missing = sorted(set(want.names) - set(have.names))
    if missing:
        raise MissingBonesError(f"{arm_obj.name!r} is not a DepthMocap human rig (no bones {', '.join(missing)}); "
                                "create one with Create Rig, or use Retarget for your own character")
    idx = [have.index(n) for n in want.names]
    parent_names = [have.names[have.parents[i]] if have.parents[i] >= 0 else None for i in idx]
    want_parents = [want.names[p] if p >= 0 else None for p in want.parents]
    if parent_names != want_parents:
        raise ConfigError(f"{arm_obj.name!r}: the bone hierarchy was changed from the DepthMocap human rig's; "
                          "create a new rig with Create Rig, or use Retarget")
    mismatch = float(np.abs(have.heads_m[idx] - want.heads_m).max())
    return want, mismatch


def _write(context, arm_obj, anim, name, frame_start, use_scene_fps, set_scene_range, diagnostics, t0):
    """Core F-curves of ``anim`` -> a new action on ``arm_obj``; the report."""
    from ..core.anim.bake import fcurve_data

    scene = context.scene
    fcs = fcurve_data(anim, frame_start=frame_start, scene_fps=_scene_fps(scene) if use_scene_fps else None)
    t1 = time.perf_counter()
    action = write_action(arm_obj, fcs, name)
    t2 = time.perf_counter()
    first = min(float(f.co[0, 0]) for f in fcs)
    last = max(float(f.co[-1, 0]) for f in fcs)
    if set_scene_range:
        scene.frame_start, scene.frame_end = int(np.floor(first)), int(np.ceil(last))
    return BakeReport(action.name, arm_obj.name, first, last, len(fcs), sum(len(f.co) for f in fcs),
                      t2 - t1, t2 - t0, diagnostics)


def bake(context, arm_obj, outputs, cleanup=None, frame_start: int = 1, use_scene_fps: bool = True,
         name: str | None = None, set_scene_range: bool = True) -> BakeReport:
    """Bake a track onto the DepthMocap human rig ``arm_obj`` as a NEW action (the previous one is
    kept, unmodified). ``cleanup``: a CleanupConfig (None = the solved poses as they are);
    ``use_scene_fps``: resample to the scene's frame rate (else one key per clip frame);
    ``frame_start``: the scene frame of the clip's first frame. A rig made for another subject is
    animated too (its bones follow the model's orientations; ``diagnostics['rig_mismatch_m']`` says
    how far its rest joints are from this subject's)."""
    from ..core.anim.human import human_animation

    t0 = time.perf_counter()
    track = _poses(outputs)
    skeleton, mismatch = _human_rig_skeleton(arm_obj, outputs)
    anim = human_animation(track, skeleton=skeleton)
    anim, stats = _cleanup(anim, cleanup, outputs)
    stats["rig_mismatch_m"] = mismatch
    return _write(context, arm_obj, anim, name or f"{_clip_name(outputs)}_mocap", frame_start, use_scene_fps,
                  set_scene_range, stats, t0)


def detect_bone_map(arm_obj):
    """The best bone-map preset for a user's armature (:func:`core.anim.bonemap.detect_bone_map`)."""
    from ..core.anim.bonemap import detect_bone_map as core_detect

    names = [b.name for b in arm_obj.data.bones]
    parents = [b.parent.name if b.parent is not None else None for b in arm_obj.data.bones]
    return core_detect(names, parents)


#: a generated Rigify rig's switches that make its FK controls drive the deform bones: (pose bone, property)
_RIGIFY_FK_SWITCHES = tuple((f"{limb}_parent.{side}", "IK_FK") for limb in ("upper_arm", "thigh") for side in "LR") \
    + (("torso", "neck_follow"), ("torso", "head_follow"))


def _rigify_use_fk(arm_obj) -> list[str]:
    """Set a generated Rigify rig's limbs to FK (``IK_FK`` = 1) and its neck and head to follow the
    spine, so keys on the FK controls show; returns the settings changed (reported with the bake)."""
    changed = []
    for bone, prop in _RIGIFY_FK_SWITCHES:
        pb = arm_obj.pose.bones.get(bone)
        if pb is not None and prop in pb.keys() and float(pb[prop]) != 1.0:
            pb[prop] = 1.0
            changed.append(f"{bone}[{prop}]")
    return changed


def retarget_bake(context, arm_obj, outputs, bone_map=None, retarget_config=None, cleanup=None,
                  frame_start: int = 1, use_scene_fps: bool = True, name: str | None = None,
                  set_scene_range: bool = True) -> BakeReport:
    """Retarget a track onto a user's armature through ``bone_map`` (None: detected from the bone
    names) and bake it as a NEW action. Raises MissingBonesError listing mapped bones the rig lacks."""
    from ..core.anim.bonemap import check_bone_map
    from ..core.anim.human import human_animation
    from ..core.anim.retarget import RetargetConfig, retarget

    t0 = time.perf_counter()
    track = _poses(outputs)
    target = armature.skeleton_from_armature(arm_obj)
    if bone_map is None:
        bone_map = detect_bone_map(arm_obj).bone_map
    check_bone_map(bone_map, target.names)
    switched = _rigify_use_fk(arm_obj) if getattr(bone_map, "preset", None) == "rigify_controls" else []
    source = human_animation(track)                  # on the human rig of the track's model
    source, stats = _cleanup(source, cleanup, outputs)
    cfg = RetargetConfig() if retarget_config is None else retarget_config
    if cfg.root_motion == "object" and cfg.T_world_armature is None:
        # the object keeps its place and orientation; the horizontal motion is added to it
        cfg = dataclasses.replace(cfg, T_world_armature=np.array(arm_obj.matrix_world, dtype=np.float64))
    res = retarget(source, target, bone_map, cfg)
    diagnostics = {**stats, **dict(res.diagnostics), "scale": float(res.scale)}
    if switched:
        diagnostics["rigify_switched_to_fk"] = switched
    return _write(context, arm_obj, res.animation, name or f"{_clip_name(outputs)}_retarget", frame_start,
                  use_scene_fps, set_scene_range, diagnostics, t0)


def show_keypoints(context, outputs, frame_start: int = 1, use_scene_fps: bool = True, size_m: float = 0.04):
    """Show the 14 solved key-points as animated empties in a new collection (keys through the same
    bulk writer). Frames without a finite key-point get no key. Returns the collection."""
    from ..core.anim.human import keypoints_world
    from ..core.keypoints import KEYPOINT_NAMES

    track = _poses(outputs)
    kp = np.asarray(keypoints_world(track), dtype=np.float64)  # (N, 14, 3) world, metres
    fps = track.fps
    step = _scene_fps(context.scene) / fps if use_scene_fps else 1.0
    frames = frame_start + np.arange(kp.shape[0]) * step
    coll = bpy.data.collections.new(f"{_clip_name(outputs)}_keypoints")
    context.scene.collection.children.link(coll)
    for j, kp_name in enumerate(KEYPOINT_NAMES):
        empty = bpy.data.objects.new(f"kp_{kp_name}", None)
        empty.empty_display_type = "SPHERE"
        empty.empty_display_size = size_m
        empty[KEYPOINT_PROPERTY] = kp_name
        coll.objects.link(empty)
        ok = np.isfinite(kp[:, j]).all(axis=1)
        if not ok.any():
            continue
        curves = [FCurveData("location", k, "Object Transforms", np.column_stack([frames[ok], kp[ok, j, k]]))
                  for k in range(3)]
        write_action(empty, curves, f"kp_{kp_name}")
    return coll


def _with_only_selected(context, obj):
    """Select ``obj`` alone and make it active; returns a function restoring the previous selection."""
    vl = context.view_layer
    prev_active = vl.objects.active
    prev_sel = [o for o in context.selected_objects]
    for o in prev_sel:
        o.select_set(False)
    obj.select_set(True)
    vl.objects.active = obj

    def restore():
        obj.select_set(False)
        for o in prev_sel:
            if o.name in vl.objects:
                o.select_set(True)
        vl.objects.active = prev_active
    return restore


def _action_range(arm_obj) -> tuple[int, int]:
    action = arm_obj.animation_data.action if arm_obj.animation_data is not None else None
    if action is None:
        raise ConfigError(f"{arm_obj.name!r} has no action to export; bake first")
    a, b = action.frame_range
    return int(np.floor(a)), int(np.ceil(b))


def _check_written(path: Path) -> Path:
    if not path.is_file() or path.stat().st_size == 0:
        raise MocapError(f"Blender's exporter wrote nothing to {path}; check that the folder is writable")
    return path


def export_bvh(context, arm_obj, path: str | os.PathLike) -> Path:
    """Export ``arm_obj``'s action with Blender's BVH exporter (``bpy.ops.export_anim.bvh``)."""
    if arm_obj is None or arm_obj.type != "ARMATURE":
        raise ConfigError("pick an armature to export")
    compat.ensure_bundled_addon("io_anim_bvh")
    out = Path(bpy.path.abspath(str(path)))
    out.parent.mkdir(parents=True, exist_ok=True)
    first, last = _action_range(arm_obj)
    restore = _with_only_selected(context, arm_obj)
    try:
        op = bpy.ops.export_anim.bvh
        op(**compat.operator_kwargs(op, filepath=str(out), check_existing=False, frame_start=first,
                                    frame_end=last, global_scale=1.0, rotate_mode="NATIVE",
                                    root_transform_only=False))
    finally:
        restore()
    return _check_written(out)


def export_fbx(context, arm_obj, path: str | os.PathLike) -> Path:
    """Export ``arm_obj`` and its action with Blender's FBX exporter (``bpy.ops.export_scene.fbx``)."""
    if arm_obj is None or arm_obj.type != "ARMATURE":
        raise ConfigError("pick an armature to export")
    compat.ensure_bundled_addon("io_scene_fbx")
    out = Path(bpy.path.abspath(str(path)))
    out.parent.mkdir(parents=True, exist_ok=True)
    _action_range(arm_obj)
    restore = _with_only_selected(context, arm_obj)
    try:
        op = bpy.ops.export_scene.fbx
        op(**compat.operator_kwargs(op, filepath=str(out), check_existing=False, use_selection=True,
                                    object_types={"ARMATURE"}, add_leaf_bones=False, bake_anim=True,
                                    bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False,
                                    bake_anim_force_startend_keying=True, armature_nodetype="NULL"))
    finally:
        restore()
    return _check_written(out)


# --- robots (issue 7) ------------------------------------------------------------------------------

@dataclass(frozen=True)
class RobotRetargetOutcome:
    """A finished robot retargeting: the model, the :class:`core.robot.retarget.RobotRetargetResult` and
    the folder its files were written to (None when not written)."""

    model: object
    result: object
    folder: str | None = None


def import_robot(path: str, context=None, name: str | None = None, meshes: bool = True):
    """Import a robot (a ``.urdf`` / MJCF ``.xml`` file, or ``asimo_like`` / ``g1`` / ``talos``) as an
    armature with its visual meshes (:func:`addon.robot.create_robot`). Returns (armature object,
    :class:`addon.robot.RobotImport`)."""
    from . import robot

    model = robot.load_robot_model(path)
    return robot.create_robot(context or bpy.context, model, name=name, meshes=meshes)


def bake_robot_motion(context, arm_obj, motion, frame_start: int = 1, use_scene_fps: bool = True,
                      name: str | None = None, set_scene_range: bool = True):
    """Bake a robot motion (a ``robot_motion.npz`` path or its arrays, a RobotRetargetResult) onto the
    robot armature ``arm_obj`` as a NEW action (:func:`addon.robot.bake_robot_motion`)."""
    from . import robot

    return robot.bake_robot_motion(context, arm_obj, motion, frame_start=frame_start, use_scene_fps=use_scene_fps,
                                   name=name, set_scene_range=set_scene_range)


def robot_motion_folder(track_dir: str, model) -> Path:
    """Where Retarget to Robot keeps a robot's motion files: ``<track folder>/robot_<model name>``."""
    return Path(bpy.path.abspath(str(track_dir))) / f"robot_{model.name}"


def retarget_robot_job(track_dir: str, robot_spec, config=None, out_dir=None,
                       map_path: str | None = None) -> "Job[RobotRetargetOutcome]":
    """Retarget a track folder's key-points onto a robot (``robot_spec``: a RobotModel, a model file or a
    name) with :func:`core.robot.retarget.retarget_job` (self-collision avoidance as ``config`` says) and,
    with ``out_dir``, write ``robot_motion.npz`` / ``.csv`` / ``report.json`` there. ``map_path``: a
    correspondence file (default: a preset, else the robot's structure). Touches nothing in ``bpy.data``;
    cancelling writes nothing."""
    from ..core.robot.motion_files import write_robot_outputs
    from ..core.robot.model import RobotModel
    from ..core.robot.named import collision_for
    from ..core.robot.retarget import RobotRetargetConfig, retarget_job
    from ..core.robot.source import source_from_track_folder
    from . import robot

    if not track_dir:
        raise ClipFormatError("no tracking result yet: track a clip first (Mocap > Track)")
    cfg = RobotRetargetConfig() if config is None else config
    model = robot_spec if isinstance(robot_spec, RobotModel) else robot.load_robot_model(robot_spec)
    source = source_from_track_folder(bpy.path.abspath(str(track_dir)))
    yield Progress("collision model", 0, 1)
    collision = collision_for(model) if cfg.collision or cfg.measure_distances else None
    from ..core.robot.correspondence import load_correspondence
    corr = load_correspondence(model, bpy.path.abspath(map_path) if map_path else None)
    result = yield from retarget_job(model, source, cfg, correspondence=corr, collision=collision)
    folder = None
    if out_dir is not None:
        yield Progress("write", 0, 1)
        write_robot_outputs(result, out_dir, overwrite=True,
                            extra={"source": str(track_dir), "robot_model": model.source or model.name})
        folder = str(out_dir)
    return RobotRetargetOutcome(model, result, folder)


def finish_robot_retarget(context, outcome: RobotRetargetOutcome, arm_obj=None, frame_start: int = 1,
                          use_scene_fps: bool = True, set_scene_range: bool = True, meshes: bool = True):
    """Bake a finished retargeting onto ``arm_obj`` (None: import the robot first). Returns
    (armature object, :class:`addon.robot.RobotBakeReport`)."""
    from . import robot

    if arm_obj is None:
        arm_obj, _ = robot.create_robot(context, outcome.model, meshes=meshes)
    report = robot.bake_robot_motion(context, arm_obj, outcome.result, model=outcome.model, frame_start=frame_start,
                                     use_scene_fps=use_scene_fps, name=f"{outcome.model.name}_retarget",
                                     set_scene_range=set_scene_range)
    return arm_obj, report


def retarget_robot(context, track_dir: str, robot_spec: str, arm_obj=None, config=None, frame_start: int = 1,
                   use_scene_fps: bool = True, set_scene_range: bool = True, meshes: bool = True, out_dir=None,
                   map_path: str | None = None):
    """Blocking Retarget to Robot (scripts, background mode): :func:`retarget_robot_job` then
    :func:`finish_robot_retarget`. Returns (armature object, RobotBakeReport, RobotRetargetOutcome)."""
    outcome = drain(retarget_robot_job(track_dir, robot_spec, config, out_dir, map_path))
    arm_obj, report = finish_robot_retarget(context, outcome, arm_obj, frame_start, use_scene_fps, set_scene_range,
                                            meshes)
    return arm_obj, report, outcome


__all__ += ["RobotRetargetOutcome", "import_robot", "bake_robot_motion", "robot_motion_folder", "retarget_robot_job",
            "finish_robot_retarget", "retarget_robot"]
