"""DepthMocap: markerless motion capture from a single depth camera, as a Blender extension.

The repository root is the extension package and the top layer: ``core`` (Blender-free
algorithms, with the rig data of ``rigs``) < ``addon`` (Blender glue) < ``operators`` < this
package's :func:`register` and the command line ``cli``; every import runs down that order
(``tests/test_layers.py`` checks it). This module imports without ``bpy`` (the test suite and
the command line import it); the Blender glue loads inside :func:`register`. Errors while
registering surface; nothing is swallowed.
"""

__version__ = "0.1.0"

__all__ = ["register", "unregister"]

_registered_classes: tuple = ()
_cli_handle = None


def _classes() -> tuple:
    """Every Blender class of the extension, in registration order (property groups first)."""
    from .addon import preferences, properties, ui
    from .operators import bone_map, export, import_clip, rig_bake, robot, track

    return (*properties.CLASSES, *preferences.CLASSES, *import_clip.CLASSES, *track.CLASSES,
            *rig_bake.CLASSES, *bone_map.CLASSES, *export.CLASSES, *robot.CLASSES, *ui.CLASSES)


def register() -> None:
    global _registered_classes, _cli_handle
    import bpy

    from .addon import compat, pointcloud, properties, ui

    _registered_classes = _classes()
    for cls in _registered_classes:
        bpy.utils.register_class(cls)
    properties.register()
    bpy.types.TOPBAR_MT_file_import.append(ui.menu_import)
    pointcloud.register()
    if compat.cli_commands_supported():
        from . import cli

        _cli_handle = bpy.utils.register_cli_command("depth_mocap", cli.blender_command)


def unregister() -> None:
    global _registered_classes, _cli_handle
    import bpy

    from .addon import pointcloud, properties, ui

    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
    pointcloud.unregister()
    bpy.types.TOPBAR_MT_file_import.remove(ui.menu_import)
    properties.unregister()
    for cls in reversed(_registered_classes):
        bpy.utils.unregister_class(cls)
    _registered_classes = ()
