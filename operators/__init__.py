"""Thin Blender operators (``mocap.*``): gather settings, call one API entry, report one line."""
