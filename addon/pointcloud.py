"""The animated point-cloud preview of an imported clip.

A mesh object (vertices only, turned into points by a small Geometry Nodes modifier) parented
to the clip's camera, in the Blender camera frame. A persistent ``frame_change_pre`` handler
reads the clip frame for the scene frame and writes all vertices in one ``foreach_set``; the
clip is opened once per session and cached. The object remembers its clip in custom
properties, so a saved .blend shows the preview again when reopened with the extension on.
"""
from __future__ import annotations

import bpy
import numpy as np
from bpy.app.handlers import persistent

from ..core.clip import CanonicalClip
from ..core.errors import MocapError
from ..core.preview import PreviewConfig, preview_points_bcam
from . import compat

__all__ = ["create_cloud_object", "update_cloud", "register", "unregister", "NODE_GROUP"]

NODE_GROUP = "DepthMocap Points"
MATERIAL = "DepthMocap Depth Colours"
DEPTH_ATTRIBUTE = "depth_m"  # per-point distance from the camera plane, metres (drives the colours)
PROP_CLIP = "depth_mocap_clip"
_clips: dict[str, CanonicalClip | None] = {}
_shown: dict[int, int] = {}  # id(object data) -> clip frame shown


def _points_node_group():
    ng = bpy.data.node_groups.get(NODE_GROUP)
    if ng is not None:
        return ng
    ng = bpy.data.node_groups.new(NODE_GROUP, "GeometryNodeTree")
    compat.new_socket(ng, "Geometry", "INPUT", "NodeSocketGeometry")
    radius = compat.new_socket(ng, "Radius", "INPUT", "NodeSocketFloat")
    radius.default_value = 0.006
    compat.new_socket(ng, "Geometry", "OUTPUT", "NodeSocketGeometry")
    n_in = ng.nodes.new("NodeGroupInput")
    n_out = ng.nodes.new("NodeGroupOutput")
    to_pts = ng.nodes.new("GeometryNodeMeshToPoints")
    set_mat = ng.nodes.new("GeometryNodeSetMaterial")
    set_mat.inputs["Material"].default_value = _depth_material()
    n_in.location, to_pts.location, set_mat.location, n_out.location = (-300, 0), (0, 0), (200, 0), (400, 0)
    ng.links.new(n_in.outputs["Geometry"], to_pts.inputs["Mesh"])
    ng.links.new(n_in.outputs["Radius"], to_pts.inputs["Radius"])
    ng.links.new(to_pts.outputs["Points"], set_mat.inputs["Geometry"])
    ng.links.new(set_mat.outputs["Geometry"], n_out.inputs["Geometry"])
    return ng


def _depth_material():
    """Emission coloured by the points' ``depth_m`` attribute: near warm, far cool (0.5-6 m)."""
    mat = bpy.data.materials.get(MATERIAL)
    if mat is not None:
        return mat
    mat = bpy.data.materials.new(MATERIAL)
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    attr = nt.nodes.new("ShaderNodeAttribute")
    attr.attribute_name = DEPTH_ATTRIBUTE
    rng = nt.nodes.new("ShaderNodeMapRange")
    rng.inputs["From Min"].default_value = 0.5
    rng.inputs["From Max"].default_value = 6.0
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    stops = ramp.color_ramp.elements
    stops[0].color = (1.0, 0.25, 0.05, 1.0)
    stops[1].color = (0.1, 0.2, 1.0, 1.0)
    mid = stops.new(0.35)
    mid.color = (0.2, 1.0, 0.3, 1.0)
    emit = nt.nodes.new("ShaderNodeEmission")
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    for i, n in enumerate((attr, rng, ramp, emit, out)):
        n.location = (i * 220 - 440, 0)
    nt.links.new(attr.outputs["Fac"], rng.inputs["Value"])
    nt.links.new(rng.outputs["Result"], ramp.inputs["Fac"])
    nt.links.new(ramp.outputs["Color"], emit.inputs["Color"])
    nt.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    mat.diffuse_color = (0.3, 0.7, 1.0, 1.0)  # solid-mode display colour
    return mat


def create_cloud_object(name: str, canonical_path: str, frame_start: int, preview: PreviewConfig, parent=None):
    mesh = bpy.data.meshes.new(name)
    obj = bpy.data.objects.new(name, mesh)
    obj[PROP_CLIP] = canonical_path
    obj["depth_mocap_frame_start"] = int(frame_start)
    obj["depth_mocap_stride"] = int(preview.stride)
    obj["depth_mocap_max_depth_m"] = float(preview.max_depth_m)
    mod = obj.modifiers.new("DepthMocap Points", "NODES")
    ng = _points_node_group()
    mod.node_group = ng
    for item in ng.interface.items_tree:
        if getattr(item, "in_out", None) == "INPUT" and item.name == "Radius":
            compat.set_modifier_input(mod, item.identifier, float(preview.point_radius_m))
    if parent is not None:
        obj.parent = parent
    return obj


def _clip_for(path: str) -> CanonicalClip | None:
    if path not in _clips:
        try:
            _clips[path] = CanonicalClip(bpy.path.abspath(path))
        except MocapError as exc:
            print(f"DepthMocap: preview unavailable for {path}: {exc}")
            _clips[path] = None
    return _clips[path]


def update_cloud(obj, scene_frame: int) -> bool:
    """Show the clip frame that belongs to ``scene_frame``; False if the object has no clip."""
    clip = _clip_for(obj.get(PROP_CLIP, ""))
    if clip is None:
        return False
    i = int(scene_frame) - int(obj.get("depth_mocap_frame_start", 1))
    mesh = obj.data
    key = mesh.as_pointer()
    if _shown.get(key) == i:
        return True
    if 0 <= i < len(clip):
        cfg = PreviewConfig(stride=int(obj.get("depth_mocap_stride", 2)),
                            max_depth_m=float(obj.get("depth_mocap_max_depth_m", 0.0)))
        try:
            pts = preview_points_bcam(clip.depth_m(i), clip.intrinsics, cfg)
        except MocapError as exc:
            print(f"DepthMocap: {exc}")
            pts = np.zeros((0, 3), np.float32)
    else:
        pts = np.zeros((0, 3), np.float32)
    mesh.clear_geometry()
    mesh.vertices.add(len(pts))
    mesh.vertices.foreach_set("co", pts.ravel())
    attr = mesh.attributes.get(DEPTH_ATTRIBUTE) or mesh.attributes.new(DEPTH_ATTRIBUTE, "FLOAT", "POINT")
    attr.data.foreach_set("value", -pts[:, 2])  # Blender camera looks down -z
    mesh.update()
    _shown[key] = i
    return True


@persistent
def _on_frame_change(scene, depsgraph=None):
    for obj in scene.objects:
        if PROP_CLIP in obj and obj.type == "MESH":
            update_cloud(obj, scene.frame_current)


@persistent
def _on_load(*_args):
    _clips.clear()
    _shown.clear()


def register() -> None:
    bpy.app.handlers.frame_change_pre.append(_on_frame_change)
    bpy.app.handlers.load_post.append(_on_load)


def unregister() -> None:
    for lst, fn in ((bpy.app.handlers.frame_change_pre, _on_frame_change), (bpy.app.handlers.load_post, _on_load)):
        while fn in lst:
            lst.remove(fn)
    _clips.clear()
    _shown.clear()
