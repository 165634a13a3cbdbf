"""Blender glue of DepthMocap: registration, preferences, scene settings, compat shims,
the scriptable scene API (:mod:`.api`) and the viewport preview. Imports ``bpy``."""
