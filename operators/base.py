"""The shared shape of the thin operators: run one API call, report one line, catch only MocapError."""
from __future__ import annotations

from ..addon import api
from ..core.errors import ConfigError, MocapError

__all__ = ["MocapOperator", "scene_outputs", "bake_armature", "target_armature"]


class MocapOperator:
    """Mixin: subclasses implement ``run(context) -> str`` (the summary line)."""

    def run(self, context) -> str:  # pragma: no cover - abstract
        raise NotImplementedError

    def execute(self, context):
        try:
            text = self.run(context)
        except MocapError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, text)
        return {"FINISHED"}


def scene_outputs(context):
    """The track result the scene points at (``scene.depth_mocap.track_dir``)."""
    return api.load_track(context.scene.depth_mocap.track_dir)


def bake_armature(context):
    """The DepthMocap rig to bake onto: the scene's rig setting, else the active armature."""
    s = context.scene.depth_mocap
    obj = s.rig or context.active_object
    if obj is None or obj.type != "ARMATURE":
        raise ConfigError("no rig to bake onto: create one with Create Rig (or pick it in Rig & Bake)")
    return obj


def target_armature(context):
    """The user's character armature: the Retarget setting, else the active armature."""
    obj = context.scene.depth_mocap.target_rig or context.active_object
    if obj is None or obj.type != "ARMATURE":
        raise ConfigError("pick your character's armature in Retarget > Character (or make it the active object)")
    return obj
