"""Blender glue of DepthMocap: preferences, scene settings, compat shims, the scriptable scene
API (:mod:`.api`) and the viewport preview. Imports ``bpy``; never the operators or the
command line (the package root registers them all)."""
