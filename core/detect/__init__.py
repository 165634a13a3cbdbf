"""Key-point detection and tracking from depth images (thesis Chapter 3, issue 3).

    from depth_mocap.core.detect import DetectConfig, KeypointDetector, track_clip
    det = KeypointDetector(intrinsics, DetectConfig(body="full"))
    fk = det.process(depth_m, time_s, index)      # -> core.keypoints.FrameKeypoints
    track = drain(track_clip(clip, DetectConfig()))  # -> core.keypoints.KeypointTrack

Modules, in the order of the thesis's Fig. 3.1: :mod:`.grid` (working grid at a metric
resolution), :mod:`.segment` (Sec. 3.2.2), :mod:`.template` (HNT template, Sec. 3.2.3),
:mod:`.skeleton` (Sec. 3.2.4-3.2.5), :mod:`.limbs` (Sec. 3.2.6-3.2.7), :mod:`.keypoint_output` (3D
key-points and prediction), :mod:`.body` (anthropometry and calibration), :mod:`.tracker` (the pipeline),
:mod:`.overlay` (debug images).
"""
from __future__ import annotations

from .body import BodyCalibration
from .config import BODY_MODES, DetectConfig
from .tracker import STAGES, KeypointDetector, track_clip

__all__ = ["DetectConfig", "BODY_MODES", "KeypointDetector", "track_clip", "BodyCalibration", "STAGES"]
