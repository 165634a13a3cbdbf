"""DepthMocap: markerless motion capture from a single depth camera, as a Blender extension.

The repository root is the extension package. This module imports without ``bpy`` (the
test suite and the command line import it); the Blender glue loads inside :func:`register`.
"""

__version__ = "0.1.0"


def register():
    from .addon import registration

    registration.register()


def unregister():
    from .addon import registration

    registration.unregister()
