"""One clip to a finished scene: what ``depth-mocap convert`` and ``blender --command depth_mocap convert`` run.

:func:`convert_clip` tracks the clip (:mod:`core.pipeline`), builds the scene (the DepthMocap human
rig scaled to the subject, or the user's own rig from a .blend), bakes the motion into a new
action, exports ``animation.bvh`` with Blender's BVH exporter and saves ``scene.blend``. The
track files are written without core's model BVH (``TrackOutputs.write(bvh=False)``): the one
``animation.bvh`` is the baked rig's, so it matches ``scene.blend`` (clean-up included, on the
user's rig when one is given). Every
output goes to a staging folder first and is moved into place only when all of them are
written, so a failed conversion leaves the output folder as it was. The user's rig file is only
read (the scene is saved under the new name).
"""
from __future__ import annotations

import dataclasses
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import bpy

from ..core.errors import ConfigError, MissingBonesError, MocapError
from ..core.batch import RigSpec, parse_rig_spec
from ..core.pipeline import TRACK_OUTPUTS, TrackConfig
from ..core.progress import Job, Progress
from . import api

__all__ = ["CONVERT_OUTPUTS", "RigSpec", "parse_rig_spec", "ConvertReport", "convert_clip_job"]

CONVERT_OUTPUTS = ("scene.blend",) + TRACK_OUTPUTS


@dataclass(frozen=True)
class ConvertReport:
    out_dir: str
    files: tuple[str, ...]
    track_text: str
    bake_text: str
    seconds: float
    frames: int

    def summary(self) -> str:
        return (f"wrote {self.out_dir}/{{{','.join(Path(f).name for f in self.files)}}} in {self.seconds:.1f} s "
                f"({self.frames / max(self.seconds, 1e-9):.1f} clip frames/s end to end)\n  track: {self.track_text}\n"
                f"  bake: {self.bake_text}")


def _open_rig(spec: RigSpec):
    bpy.ops.wm.open_mainfile(filepath=spec.blend_path, load_ui=False)
    obj = bpy.data.objects.get(spec.armature)
    arms = sorted(o.name for o in bpy.data.objects if o.type == "ARMATURE")
    if obj is None or obj.type != "ARMATURE":
        raise MissingBonesError(f"{spec.blend_path} has no armature object named {spec.armature!r}; its armatures: "
                                f"{', '.join(arms) or 'none'}")
    return obj


def _import_clip(clip, out: Path, outputs, frame_start: int) -> None:
    from mathutils import Matrix

    from ..core.frames import T_CAM_BCAM
    from ..core.preview import ImportConfig

    cfg = ImportConfig(cache_dir=str(out / "clip_cache"), set_scene=False, frame_start=frame_start)
    result = api.import_clip(str(clip), cfg, bpy.context)
    cam = bpy.data.objects[result.camera_object]
    cam.matrix_world = Matrix([list(r) for r in outputs.T_world_cam @ T_CAM_BCAM])


def convert_clip_job(clip: str | os.PathLike, out_dir: str | os.PathLike, *, rig: RigSpec | None = None,
                     track_config: TrackConfig | None = None, cleanup=None, retarget_config=None, bone_map=None,
                     frame_start: int = 1, overwrite: bool = False, with_clip: bool = False) -> "Job[ConvertReport]":
    """Convert one clip (see module notes). A generator yielding :class:`Progress`; returns a
    :class:`ConvertReport`. Replaces the current Blender file's contents (the process's scene).
    ``with_clip``: also import the clip (depth camera at the estimated camera pose, so the animated
    point cloud overlays the rig; clips that are not canonical folders are converted into
    ``out_dir/clip_cache``)."""
    t0 = time.perf_counter()
    out = Path(out_dir).resolve()
    existing = [out / n for n in CONVERT_OUTPUTS if (out / n).exists()]
    if existing and not overwrite:
        raise MocapError(f"{existing[0]} exists; pass --overwrite or choose another --out folder")
    cfg = TrackConfig() if track_config is None else track_config
    if not cfg.solve:
        raise ConfigError("convert bakes solved poses; it does not run detection alone (that is 'track --no-solve')")
    from ..core.pipeline import track_job

    outputs = yield from track_job(clip, cfg)
    yield Progress("bake", 0, 1)
    stage = out.parent / f".{out.name}.convert-{os.getpid()}"
    if stage.exists():
        shutil.rmtree(stage)
    try:
        files = outputs.write(stage, bvh=False)
        outputs = dataclasses.replace(outputs, folder=str(out))
        if rig is None:
            bpy.ops.wm.read_factory_settings(use_empty=True)
            scene = bpy.context.scene
            fps = outputs.fps
            scene.render.fps = max(1, round(fps))
            scene.render.fps_base = scene.render.fps / fps
            arm = api.create_human_rig(bpy.context, outputs)
            report = api.bake(bpy.context, arm, outputs, cleanup=cleanup, frame_start=frame_start)
        else:
            arm = _open_rig(rig)
            report = api.retarget_bake(bpy.context, arm, outputs, bone_map=bone_map, retarget_config=retarget_config,
                                       cleanup=cleanup, frame_start=frame_start)
        api.show_keypoints(bpy.context, outputs, frame_start=frame_start)
        if with_clip:
            _import_clip(clip, out, outputs, frame_start)
        api.export_bvh(bpy.context, arm, stage / "animation.bvh")
        bpy.ops.wm.save_as_mainfile(filepath=str(stage / "scene.blend"), check_existing=False)
        names = [Path(f).name for f in files] + ["animation.bvh", "scene.blend"]
        out.mkdir(parents=True, exist_ok=True)
        for n in names:
            (stage / n).replace(out / n)
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)
    yield Progress("bake", 1, 1)
    return ConvertReport(str(out), tuple(str(out / n) for n in names), outputs.summary(), report.summary(),
                         time.perf_counter() - t0, len(outputs.detections.frames))
