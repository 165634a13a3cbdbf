"""Exercise every compat shim in the running Blender and report (used by tests and support).

It creates throw-away data-blocks, checks each shim's effect by reading the data back, and
removes what it made, so running it leaves the file as it was.
"""
from __future__ import annotations

import bpy
import numpy as np

from . import compat

__all__ = ["run"]


def _check_fcurves() -> str:
    obj = bpy.data.objects.new("__depth_mocap_selfcheck", None)
    action = bpy.data.actions.new("__depth_mocap_selfcheck")
    try:
        fcurves = compat.fcurves_for_new_animation(action, obj)
        fc = fcurves.new("location", index=2)
        frames = np.arange(1, 11, dtype=np.float32)
        values = np.sin(frames).astype(np.float32)
        fc.keyframe_points.add(len(frames))
        fc.keyframe_points.foreach_set("co", np.column_stack((frames, values)).ravel())
        fc.update()
        back = compat.action_fcurves_of(obj)
        if len(back) != 1:
            return f"expected 1 F-curve back, got {len(back)}"
        co = np.zeros(2 * len(frames), np.float32)
        back[0].keyframe_points.foreach_get("co", co)
        if not np.allclose(co.reshape(-1, 2)[:, 1], values):
            return "keyframe values differ after foreach_get"
        if abs(back[0].evaluate(3.0) - float(np.sin(3.0))) > 1e-5:
            return "F-curve does not evaluate to the keyed value"
        return ""
    finally:
        bpy.data.objects.remove(obj)
        bpy.data.actions.remove(action)


def _check_non_color() -> str:
    img = bpy.data.images.new("__depth_mocap_selfcheck", 4, 4, float_buffer=True)
    try:
        compat.set_image_non_color(img)
        return "" if img.colorspace_settings.is_data else f"colour space {img.colorspace_settings.name} is not data"
    finally:
        bpy.data.images.remove(img)


def _check_nodes() -> str:
    ng = bpy.data.node_groups.new("__depth_mocap_selfcheck", "GeometryNodeTree")
    mesh = bpy.data.meshes.new("__depth_mocap_selfcheck")
    obj = bpy.data.objects.new("__depth_mocap_selfcheck", mesh)
    try:
        compat.new_socket(ng, "Geometry", "INPUT", "NodeSocketGeometry")
        s = compat.new_socket(ng, "Radius", "INPUT", "NodeSocketFloat")
        compat.new_socket(ng, "Geometry", "OUTPUT", "NodeSocketGeometry")
        if s.name != "Radius":
            return "socket not created"
        mod = obj.modifiers.new("check", "NODES")
        mod.node_group = ng
        compat.set_modifier_input(mod, s.identifier, 0.25)
        got = compat.get_modifier_input(mod, s.identifier)
        return "" if abs(got - 0.25) < 1e-6 else f"modifier input reads back {got}"
    finally:
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)
        bpy.data.node_groups.remove(ng)


def run() -> dict:
    checks = {}
    for name, fn in (("fcurves", _check_fcurves), ("non_color", _check_non_color), ("nodes", _check_nodes)):
        try:
            problem = fn()
        except Exception as exc:  # noqa: BLE001 - a failed shim is the finding being reported
            problem = f"{type(exc).__name__}: {exc}"
        checks[name] = problem or "ok"
    return {"ok": all(v == "ok" for v in checks.values()), "checks": checks,
            "blender": bpy.app.version_string}
