"""Depth-camera simulator: a parameterised body driven by motion capture, rendered by ray casting.

- :mod:`.body`: :class:`BodyShape` (anthropometric proportions), retargeting of a motion's
  standard joints onto it, capsule / ellipsoid geometry;
- :mod:`.render`: vectorised ray casting of analytic primitives into depth and label images;
- :mod:`.sensor`: per-camera noise, quantisation, flying pixels, dropouts, range;
- :mod:`.scene`: floor, walls and clutter around the subject's working area, and an optional
  second person behind the subject (:class:`SecondPerson`);
- :mod:`.scenarios`: named, deterministic test scenarios built from CMU takes;
- :mod:`.simulate`: :func:`simulate` / :func:`simulate_to_clip` / :func:`simulate_cli`
  (generators yielding progress, returning a :class:`SimulationResult` with ground truth).
"""
from __future__ import annotations

from .body import BODY_PART_NAMES, BodyGeometry, BodyShape, body_geometry, estimate_source_height_m, \
    retarget_positions, tpose_standard_positions
from .render import BACKGROUND_LABEL, Boxes, Capsules, Cylinders, DepthRenderer, Ellipsoids, Planes, \
    RenderResult, Spheres, render_depth
from .scene import LABEL_NAMES, SCENE_LABELS, ClutterObject, SceneConfig, SceneLayout, SecondPerson, build_scene
from .sensor import SENSOR_PRESETS, SensorModel, frame_rng, sensor_preset
from .simulate import KEYPOINT_CARRIERS, KEYPOINT_JOINTS, SimulationConfig, SimulationFrame, SimulationResult, \
    keypoint_depth_allowance_m, keypoint_visibility, simulate, simulate_cli, simulate_in_memory, simulate_to_clip

__all__ = [
    "BodyShape", "BodyGeometry", "BODY_PART_NAMES", "body_geometry", "retarget_positions",
    "estimate_source_height_m", "tpose_standard_positions",
    "DepthRenderer", "RenderResult", "render_depth", "Spheres", "Ellipsoids", "Capsules", "Cylinders",
    "Boxes", "Planes", "BACKGROUND_LABEL",
    "SceneConfig", "SceneLayout", "ClutterObject", "SecondPerson", "build_scene", "LABEL_NAMES", "SCENE_LABELS",
    "SensorModel", "SENSOR_PRESETS", "sensor_preset", "frame_rng",
    "SimulationConfig", "SimulationFrame", "SimulationResult", "simulate", "simulate_in_memory", "simulate_to_clip", "simulate_cli",
    "KEYPOINT_JOINTS", "KEYPOINT_CARRIERS", "keypoint_depth_allowance_m", "keypoint_visibility",
]
