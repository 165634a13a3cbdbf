"""Rig definitions (human model, robot correspondences): Blender-free data and loaders.

Filled by the human-model and robot issues; kept importable without ``bpy``.
"""
