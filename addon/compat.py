"""Every Blender-version difference DepthMocap depends on, behind intent-named functions.

Features are detected through RNA (``"slots" in bpy.types.Action.bl_rna.properties``), never
with ``hasattr`` on ``bpy.types`` and never by comparing version numbers elsewhere.
Supported: Blender 4.2 LTS to 5.x. ``tests/test_blender_compat.py`` exercises each shim on
every Blender line the suite installs.
"""
from __future__ import annotations

import bpy

__all__ = [
    "blender_version",
    "action_has_legacy_fcurves",
    "action_has_slots",
    "fcurves_for_new_animation",
    "action_fcurves_of",
    "new_fcurve",
    "ensure_bundled_addon",
    "operator_kwargs",
    "set_image_non_color",
    "cli_commands_supported",
    "new_socket",
    "set_modifier_input",
    "get_modifier_input",
    "module_crashes_at_exit",
    "exit_process",
]


def blender_version() -> tuple[int, int, int]:
    return tuple(bpy.app.version)


def action_has_legacy_fcurves() -> bool:
    """True up to 4.5, where ``Action.fcurves`` exists (removed in 5.0)."""
    return "fcurves" in bpy.types.Action.bl_rna.properties


def action_has_slots() -> bool:
    """True from 4.4 on (slotted actions)."""
    return "slots" in bpy.types.Action.bl_rna.properties


def fcurves_for_new_animation(action, id_block):
    """Assign ``action`` to ``id_block`` and return the F-curve collection that animates it.

    4.2-4.5: the action's own ``fcurves`` (4.4/4.5 proxy them to the assigned slot).
    5.0+: the channelbag of a slot made for ``id_block``.
    """
    ad = id_block.animation_data or id_block.animation_data_create()
    if action_has_slots():
        slot = None
        for s in action.slots:
            if s.target_id_type == id_block.id_type:
                slot = s
                break
        if slot is None:
            slot = action.slots.new(id_type=id_block.id_type, name=id_block.name)
        ad.action = action
        ad.action_slot = slot
        if not action_has_legacy_fcurves():
            from bpy_extras import anim_utils

            return anim_utils.action_ensure_channelbag_for_slot(action, slot).fcurves
        return action.fcurves
    ad.action = action
    return action.fcurves


def action_fcurves_of(id_block):
    """F-curves of the action currently animating ``id_block`` ([] when none)."""
    ad = id_block.animation_data
    if ad is None or ad.action is None:
        return []
    action = ad.action
    if action_has_legacy_fcurves():
        return list(action.fcurves)
    from bpy_extras import anim_utils

    bag = anim_utils.action_get_channelbag_for_slot(action, ad.action_slot)
    return list(bag.fcurves) if bag is not None else []


def new_fcurve(fcurves, data_path: str, index: int, group: str):
    """Add an F-curve in action group ``group`` to a collection from :func:`fcurves_for_new_animation`.

    Up to 4.5 the legacy ``Action.fcurves.new(path, index=, action_group=)``; from 5.0 the
    channelbag's ``fcurves.new(path, index=, group_name=)``. Told apart by the function's RNA.
    """
    params = fcurves.bl_rna.functions["new"].parameters
    if "group_name" in params:
        return fcurves.new(data_path, index=index, group_name=group)
    return fcurves.new(data_path, index=index, action_group=group)


def ensure_bundled_addon(module: str) -> None:
    """Enable one of Blender's bundled add-ons (``io_anim_bvh``, ``io_scene_fbx``) if it is not.

    4.2+ ship them in ``scripts/addons_core`` under the same module names on every line.
    """
    import addon_utils

    loaded, enabled = addon_utils.check(module)
    if not enabled:
        if addon_utils.enable(module, default_set=True) is None:
            raise RuntimeError(f"Blender's bundled add-on {module!r} could not be enabled")


def operator_kwargs(op, **kwargs) -> dict:
    """Keep only the keyword arguments operator ``op`` (e.g. ``bpy.ops.export_scene.fbx``) has in
    this Blender line: exporters gain and lose options between versions."""
    props = op.get_rna_type().properties
    return {k: v for k, v in kwargs.items() if k in props}


def set_image_non_color(image) -> None:
    """Mark an image as data (no colour transform): 'Non-Color' in every supported line."""
    items = image.colorspace_settings.bl_rna.properties["name"].enum_items.keys()
    for name in ("Non-Color", "Raw", "Linear"):
        if name in items:
            image.colorspace_settings.name = name
            return
    raise RuntimeError(f"no data colour space among {list(items)}")


def cli_commands_supported() -> bool:
    """``bpy.utils.register_cli_command`` (4.2+) for ``blender --command depth_mocap``."""
    return callable(getattr(bpy.utils, "register_cli_command", None))


def new_socket(node_group, name: str, in_out: str, socket_type: str):
    """Add a group interface socket (``NodeTree.interface``, 4.0+)."""
    return node_group.interface.new_socket(name=name, in_out=in_out, socket_type=socket_type)


def set_modifier_input(modifier, socket_identifier: str, value) -> None:
    """Set a Geometry Nodes modifier input: ID property ``mod["Socket_1"]`` up to 5.1, the typed
    ``mod.properties.inputs.Socket_1.value`` from the line that added ``NodesModifier.properties``."""
    if "properties" in bpy.types.NodesModifier.bl_rna.properties:
        getattr(modifier.properties.inputs, socket_identifier).value = value
    else:
        modifier[socket_identifier] = value


def get_modifier_input(modifier, socket_identifier: str):
    if "properties" in bpy.types.NodesModifier.bl_rna.properties:
        return getattr(modifier.properties.inputs, socket_identifier).value
    return modifier[socket_identifier]


def module_crashes_at_exit() -> bool:
    """The pip ``bpy`` module of the 4.2 line segfaults during interpreter teardown once any
    Python class with methods was registered (seen with bpy 4.2.23; 5.0 and 5.3 exit cleanly).
    Only the stand-alone module is affected: a real Blender binary exits through its own path.
    There is no RNA feature to probe for a crash, so this one check is by version."""
    return bpy.app.version < (4, 3, 0) and not bpy.app.binary_path


def exit_process(status: int) -> None:
    """Flush and end the process with ``status`` without interpreter teardown where the
    module would crash in it (see :func:`module_crashes_at_exit`); otherwise do nothing."""
    if module_crashes_at_exit():
        import os
        import sys

        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
