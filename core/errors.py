"""The one error family of DepthMocap.

Every error that bad input, a bad file or a failed solve can cause is a :class:`MocapError`.
Its message says what is wrong and what to do next; the Blender operators and the command
line catch only this family. Anything else escaping from core is a bug.
"""
from __future__ import annotations

__all__ = [
    "MocapError",
    "ClipFormatError",
    "CalibrationError",
    "MotionFormatError",
    "ConfigError",
    "MissingBonesError",
    "SolverError",
    "RobotModelError",
]


class MocapError(Exception):
    """Base class of every error DepthMocap reports to the user.

    Messages speak of the API (config fields, argument names), never of one front end's
    controls. ``setting``, when given, names the config field or argument the advice is about
    (e.g. ``"overwrite"``, ``"joint_map"``), so a front end can add its own name for it (the
    command line adds its flag).
    """

    def __init__(self, *args, setting: str | None = None):
        super().__init__(*args)
        self.setting = setting


class ClipFormatError(MocapError):
    """A depth clip (folder or file) is missing, unreadable, truncated or of an unknown format."""


class CalibrationError(MocapError):
    """Camera intrinsics are missing, inconsistent or absurd."""


class MotionFormatError(MocapError):
    """A motion-capture file (BVH, ASF/AMC) cannot be read."""


class ConfigError(MocapError):
    """A setting is out of its valid range."""


class MissingBonesError(MocapError):
    """An armature lacks bones a mapping needs."""


class SolverError(MocapError):
    """A solver diverged or produced non-finite values."""


class RobotModelError(MocapError):
    """A robot model (URDF, MJCF, correspondence file) is malformed, incomplete or its meshes are missing."""
