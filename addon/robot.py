"""Robots in Blender: the robot armature with its visual meshes, bakes of robot motions, robot.blend.

The numerics live in :mod:`core.robot.armature` (bones, rest pose, bone channels, primitive meshes);
this module writes them to the scene in bulk:

- :func:`create_robot`: an armature (one bone per moving link, rest = the zero pose, armature space =
  the robot's world, z up) in a new collection, and one mesh object per visual geometry, parented to
  its link's bone (``parent_type = 'BONE'``) so it follows the pose; mesh data is written with
  ``foreach_set`` and shared between visuals of one file and scale. A mesh file that cannot be read
  is skipped and listed in the result (the rest of the robot still imports).
- :func:`bake_robot_motion`: a robot motion (``robot_motion.npz`` arrays, a RobotRetargetResult or a
  :class:`RobotMotion`) as a NEW action on the robot armature (:func:`.bake.write_action`; the
  previous action is kept).
- :func:`write_robot_blend`: a fresh file holding the robot, the baked action and the scene's frame
  rate and range, saved atomically.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

from ..core.errors import ConfigError, MissingBonesError, MocapError, RobotModelError
from ..core.robot.armature import RobotMotion, RobotSkeleton, geometry_mesh_arrays, robot_animation, robot_skeleton
from . import armature

__all__ = ["ROBOT_PROPERTY", "ROBOT_NAME_PROPERTY", "LINK_PROPERTY", "VISUAL_PROPERTY", "RobotImport", "RobotBakeReport",
           "load_robot_model", "is_robot", "robot_model_of", "create_robot", "bake_robot_motion",
           "write_robot_blend"]

#: Custom properties: on the armature, the model file it was built from and the model's name; on each
#: visual mesh object, the link it belongs to and the index of the visual in that link's list.
ROBOT_PROPERTY = "depth_mocap_robot"
ROBOT_NAME_PROPERTY = "depth_mocap_robot_name"
LINK_PROPERTY = "depth_mocap_link"
VISUAL_PROPERTY = "depth_mocap_visual"


def load_robot_model(spec: str):
    """A RobotModel from a model file (``.urdf``, ``.xacro``, MJCF ``.xml``) or a known name (``asimo_like``, ``g1``,
    ``talos``: :data:`core.robot.named.ROBOT_NAMES`). Blender-relative paths (``//``) are resolved."""
    from ..core.robot.named import ROBOT_NAMES, load_robot

    spec = str(spec or "").strip()
    if not spec:
        raise RobotModelError("no robot given: pick a .urdf, .xacro or MJCF .xml file, or one of " + ", ".join(ROBOT_NAMES))
    if spec.lower() in ROBOT_NAMES:
        return load_robot(spec)
    return load_robot(bpy.path.abspath(spec))


def _spec_of(model) -> str:
    """What to store on the armature to reload ``model``: a preset's name (so a file saved with an
    installed extension finds the preset after an update moves it), else the model file."""
    from ..core.robot.named import ROBOT_NAMES
    from ..core.robot.urdf import example_robot_data_dir

    if not model.source:
        return model.name
    src = Path(model.source).resolve()
    erd = example_robot_data_dir()
    for key, rel in ROBOT_NAMES.items():
        p = Path(rel) if Path(rel).is_absolute() else (erd / rel if erd is not None else None)
        if p is not None and p.resolve() == src:
            return key
    return str(src)


def is_robot(obj) -> bool:
    return obj is not None and obj.type == "ARMATURE" and ROBOT_PROPERTY in obj


def robot_model_of(obj):
    """The model a robot armature was built from (reloaded from the file it names)."""
    if not is_robot(obj):
        raise ConfigError(f"{getattr(obj, 'name', obj)!r} is not a robot armature; import a robot first "
                          "(File > Import > Robot)")
    return load_robot_model(obj[ROBOT_PROPERTY])


@dataclass(frozen=True)
class RobotImport:
    """What :func:`create_robot` made: the armature, its collection, bone count, mesh objects and their
    total vertex count, the visuals skipped (``(link, reason)``) and the loader's notices (ignored
    bodies, mesh files missing from the robot's folder)."""

    armature: str
    collection: str
    robot: str
    bones: int
    mesh_objects: tuple[str, ...]
    vertices: int
    skipped: tuple[tuple[str, str], ...] = ()
    notices: tuple[str, ...] = ()

    def summary(self) -> str:
        text = (f"Imported robot {self.robot!r} as {self.armature!r}: {self.bones} bones, "
                f"{len(self.mesh_objects)} visual meshes ({self.vertices} vertices)")
        if self.skipped:
            text += (f"; {len(self.skipped)} visual(s) skipped: "
                     + "; ".join(f"{link}: {why}" for link, why in self.skipped[:3])
                     + (" ..." if len(self.skipped) > 3 else ""))
        for note in self.notices:
            text += f"; {note}"
        return text


def _mesh_datablock(name: str, V: np.ndarray, F: np.ndarray):
    """A Blender mesh of triangles, written in bulk."""
    me = bpy.data.meshes.new(name)
    n_v, n_f = len(V), len(F)
    me.vertices.add(n_v)
    me.vertices.foreach_set("co", np.ascontiguousarray(V, dtype=np.float32).ravel())
    me.loops.add(3 * n_f)
    me.loops.foreach_set("vertex_index", np.ascontiguousarray(F, dtype=np.int32).ravel())
    me.polygons.add(n_f)
    me.polygons.foreach_set("loop_start", np.arange(0, 3 * n_f, 3, dtype=np.int32))
    me.materials.append(None)  # one slot; each object links its own colour to it
    me.update()
    return me


def _material(cache: dict, rgba):
    if rgba is None:
        return None
    key = tuple(round(float(c), 4) for c in rgba)
    mat = cache.get(key)
    if mat is None:
        mat = bpy.data.materials.new("robot_" + "_".join(f"{c:g}" for c in key))
        mat.diffuse_color = key
        cache[key] = mat
    return mat


def _matrix(T: np.ndarray) -> Matrix:
    return Matrix([list(map(float, r)) for r in T])


def create_robot(context, model, name: str | None = None, collection=None, meshes: bool = True,
                 segments: int = 24) -> tuple[object, RobotImport]:
    """Create the armature of ``model`` (a RobotModel) with its visual meshes in a new collection
    (a child of ``collection``, default the scene's collection). Returns (armature object, RobotImport).

    The armature is marked as a robot (``obj["depth_mocap_robot"]`` = the model file, or the preset's
    name: ``asimo_like``, ``g1``, ``talos``) and sits at the
    world origin. Each visual becomes an object parented to the bone of its link with its pose
    ``T_bone_geom`` from the model (bone parenting places children at the bone's tail, which the
    parent-inverse matrix undoes), so its world matrix is ``T_world_link @ T_link_geom`` in every pose.
    """
    rskel: RobotSkeleton = robot_skeleton(model)
    name = name or model.name
    parent_coll = collection or context.scene.collection
    coll = bpy.data.collections.new(name)
    parent_coll.children.link(coll)
    obj = armature.create_armature(context, rskel.skeleton, name, collection=coll)
    obj[ROBOT_PROPERTY] = _spec_of(model)
    obj[ROBOT_NAME_PROPERTY] = model.name
    obj.data.display_type = "STICK"
    obj.show_in_front = True
    made: list[str] = []
    skipped: list[tuple[str, str]] = []
    n_vert = 0
    if meshes:
        data_cache: dict = {}
        mat_cache: dict = {}
        lengths = {n: float(rskel.skeleton.length_m[i]) for i, n in enumerate(rskel.skeleton.names)}
        for k, link in enumerate(model.links):
            bone = rskel.bone_links[rskel.link_bone[link.name]]
            for v_i, geom in enumerate(link.visuals):
                key = (geom.kind, geom.size, geom.mesh_path)
                me = data_cache.get(key)
                if me is None:
                    try:
                        V, F = geometry_mesh_arrays(geom, segments=segments)
                    except RobotModelError as exc:
                        skipped.append((link.name, str(exc)))
                        continue
                    label = Path(geom.mesh_path).stem if geom.mesh_path else geom.kind
                    me = _mesh_datablock(f"{name}_{label}", V, F)
                    data_cache[key] = me
                mat = _material(mat_cache, geom.rgba)
                vis = bpy.data.objects.new(f"{link.name}_visual" + (str(v_i) if v_i else ""), me)
                coll.objects.link(vis)
                if mat is not None:
                    vis.material_slots[0].link = "OBJECT"
                    vis.material_slots[0].material = mat
                vis.parent = obj
                vis.parent_type = "BONE"
                vis.parent_bone = bone
                vis.matrix_parent_inverse = Matrix.Translation((0.0, -lengths[bone], 0.0))
                vis.matrix_basis = _matrix(rskel.T_bone_link[k] @ geom.T_link_geom)
                vis[LINK_PROPERTY] = link.name
                vis[VISUAL_PROPERTY] = v_i
                made.append(vis.name)
                n_vert += len(me.vertices)
    context.view_layer.update()
    return obj, RobotImport(obj.name, coll.name, model.name, len(rskel.skeleton), tuple(made), n_vert,
                            tuple(skipped), tuple(model.notices))


@dataclass(frozen=True)
class RobotBakeReport:
    """What a robot bake wrote (the new action, its frames and keys, seconds) and the motion's figures:
    smallest link-to-link distance (m), smallest joint-limit margin (rad / m), median tracking error (m);
    None when the motion does not carry them."""

    action: str
    armature: str
    frame_start: float
    frame_end: float
    fcurves: int
    keys: int
    seconds: float
    min_link_distance_m: float | None = None
    limit_margin: float | None = None
    tracking_error_m: float | None = None
    diagnostics: dict = field(default_factory=dict)

    def summary(self) -> str:
        figures = []
        if self.min_link_distance_m is not None:
            figures.append(f"closest links {1000 * self.min_link_distance_m:.1f} mm")
        if self.limit_margin is not None:
            figures.append(f"smallest limit margin {self.limit_margin:.3f}")
        if self.tracking_error_m is not None:
            figures.append(f"tracking error median {100 * self.tracking_error_m:.1f} cm")
        return (f"Baked {self.action!r} on {self.armature!r}: frames {self.frame_start:g}-{self.frame_end:g}, "
                f"{self.fcurves} curves, {self.keys} keys in {self.seconds:.2f} s"
                + (f"; {', '.join(figures)}" if figures else ""))


def _figure(report: dict, key: str, how) -> float | None:
    a = report.get(key)
    if a is None:
        return None
    a = np.asarray(a, dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(how(a)) if a.size else None


def _as_motion(motion) -> RobotMotion:
    if isinstance(motion, RobotMotion):
        return motion
    if hasattr(motion, "joint_names") and hasattr(motion, "q"):
        return RobotMotion.from_result(motion)
    if isinstance(motion, (str, os.PathLike)):
        from ..core.robot.motion_files import read_robot_motion

        return RobotMotion.from_arrays(read_robot_motion(bpy.path.abspath(str(motion))))
    return RobotMotion.from_arrays(motion)


def _scene_fps(scene) -> float:
    return scene.render.fps / scene.render.fps_base


def bake_robot_motion(context, arm_obj, motion, model=None, frame_start: int = 1, use_scene_fps: bool = True,
                      name: str | None = None, set_scene_range: bool = True) -> RobotBakeReport:
    """Bake ``motion`` (RobotMotion, a RobotRetargetResult, ``robot_motion.npz`` arrays or its path) onto
    the robot armature ``arm_obj`` as a NEW action (the previous action is kept, unmodified).

    model: the RobotModel (default: reloaded from the file the armature names). Raises ConfigError
    when the motion's joints are not the robot's (listing them) and MissingBonesError when the
    armature lacks bones of the model (nothing is changed then). ``use_scene_fps`` resamples to the
    scene's frame rate (hinge bones turn about one axis, so this is the motion at linearly
    interpolated joint angles); else one key per motion frame."""
    from ..core.anim.bake import fcurve_data

    t0 = time.perf_counter()
    if arm_obj is None or arm_obj.type != "ARMATURE":
        raise ConfigError("pick the robot's armature to bake onto (import a robot first: File > Import > Robot)")
    motion = _as_motion(motion)
    model = robot_model_of(arm_obj) if model is None else model
    armature.check_unscaled(arm_obj)
    rskel = robot_skeleton(model)
    have = {b.name for b in arm_obj.data.bones}
    missing = [n for n in rskel.skeleton.names if n not in have]
    if missing:
        raise MissingBonesError(f"{arm_obj.name!r} has no bones for the links {', '.join(missing)} of robot "
                                f"{model.name!r}; import the robot again (File > Import > Robot)")
    anim = robot_animation(rskel, model, motion)
    scene = context.scene
    fcs = fcurve_data(anim, frame_start=frame_start, scene_fps=_scene_fps(scene) if use_scene_fps else None)
    from .bake import write_action

    action = write_action(arm_obj, fcs, name or f"{model.name}_motion")
    first = min(float(f.co[0, 0]) for f in fcs)
    last = max(float(f.co[-1, 0]) for f in fcs)
    if set_scene_range:
        scene.frame_start, scene.frame_end = int(np.floor(first)), int(np.ceil(last))
    rep = motion.report
    return RobotBakeReport(action.name, arm_obj.name, first, last, len(fcs), sum(len(f.co) for f in fcs),
                           time.perf_counter() - t0, _figure(rep, "min_link_distance_m", np.min),
                           _figure(rep, "limit_margin", np.min), _figure(rep, "tracking_error_m", np.median),
                           {"motion_frames": len(motion), "motion_fps": motion.fps})


def write_robot_blend(robot_model, motion_arrays, path: str | os.PathLike, frame_start: int = 1,
                      meshes: bool = True) -> Path:
    """Write ``path`` (e.g. ``DIR/robot.blend``): a fresh file with the robot armature of ``robot_model``
    and its visual meshes, ``motion_arrays`` (as :func:`bake_robot_motion` takes) baked as its action,
    one key per motion frame at the scene's frame rate set to the motion's, and the scene's range.

    REPLACES the current Blender session's file (like ``depth-mocap convert``): call it from a
    command-line process, not from an open file. Written to a temporary name beside ``path`` and
    renamed when complete, so a failure leaves ``path`` as it was. Returns the path."""
    out = Path(path).resolve()
    if out.suffix.lower() != ".blend":
        raise ConfigError(f"{out}: a Blender file must end in .blend")
    motion = _as_motion(motion_arrays)
    out.parent.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    context = bpy.context
    scene = context.scene
    fps = motion.fps
    scene.render.fps = max(1, round(fps))
    scene.render.fps_base = scene.render.fps / fps
    arm, _ = create_robot(context, robot_model, meshes=meshes)
    bake_robot_motion(context, arm, motion, model=robot_model, frame_start=frame_start, use_scene_fps=False)
    scene.frame_set(scene.frame_start)
    stage = out.parent / f".{out.stem}.{os.getpid()}.part.blend"
    try:
        bpy.ops.wm.save_as_mainfile(filepath=str(stage), check_existing=False, copy=True)
        if not stage.is_file() or stage.stat().st_size == 0:
            raise MocapError(f"Blender wrote nothing to {stage}; check that {out.parent} is writable")
        stage.replace(out)
    finally:
        if stage.exists():
            stage.unlink()
        backup = Path(str(stage) + "1")  # Blender's .blend1 backup of an overwritten file
        if backup.exists():
            backup.unlink()
    return out
