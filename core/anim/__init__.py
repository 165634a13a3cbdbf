"""Animation data for Blender, without Blender: skeletons, bone animations, retargeting onto other
rigs, clean-up (smoothing, foot locking, heading) and the F-curve arrays a bake writes.

Modules: :mod:`.types` (the contract with the Blender side), :mod:`.skeleton` (basis <-> pose FK),
:mod:`.human` (the human rig and solved poses), :mod:`.bonemap`, :mod:`.retarget`, :mod:`.cleanup`,
:mod:`.bake`.
"""
from __future__ import annotations

from .types import BoneAnimation, FCurveData, Skeleton

__all__ = ["Skeleton", "BoneAnimation", "FCurveData"]
