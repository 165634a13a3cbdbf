"""DepthMocap core: every algorithm, Blender-free (numpy, scipy, OpenCV, trimesh, python-fcl).

Nothing under ``core`` imports ``bpy``/``mathutils``; a test enforces it.
"""
