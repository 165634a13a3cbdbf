"""Source motions for robot retargeting (thesis Sec. 7.1): human key-point trajectories in the world.

A :class:`SourceMotion` holds the 14 key-points of :data:`core.keypoints.KEYPOINT_NAMES` per frame
in the Blender world (z up, metres, floor at z = 0) with a weight per key-point (0 = not observed).
:func:`load_source` reads one from

- a ``depth-mocap track`` folder (``poses.npz`` + ``keypoints.json``), or a
  :class:`~depth_mocap.core.human.track.PoseTrack` in memory (:func:`source_from_pose_track`):
  the fitted model's key-points ``keypoints_m`` (OpenCV camera frame) mapped to the world by
  ``T_world_cam``; frames without a fitted pose get weight 0 (upper-body tracks: the leg
  key-points too);
- a ``keypoints.json`` file: with a ``poses.npz`` beside it, as the folder above; alone (raw
  detections, confidences as weights), mapped by the level default camera and shifted so the
  ankles rest :data:`ANKLE_HEIGHT_M` above the floor;
- a BVH or CMU ASF/AMC file through :func:`core.motion.load_motion`, put on the floor
  (``floor_aligned``) and reduced to the 14 key-points (the standard joints of Table 6.1:
  waist = pelvis centre, hips = hip joints, ...).

Unknown files, unknown joint names and damaged files raise :class:`MotionFormatError`
(or :class:`ClipFormatError` for broken track folders) saying what to do.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ClipFormatError, ConfigError, MocapError, MotionFormatError
from ..keypoints import KEYPOINT_INDEX, KEYPOINT_NAMES, UPPER_BODY_KEYPOINTS
from ..motion.mocap import KEYPOINT_STANDARD_JOINTS

__all__ = ["SourceMotion", "load_source", "source_from_motion_clip", "source_from_pose_track",
           "source_from_track_folder", "MOTION_SOURCE_EXTENSIONS", "ANKLE_HEIGHT_M", "KEYPOINT_STANDARD_JOINTS"]

N_KP = len(KEYPOINT_NAMES)
#: file types :func:`load_source` reads besides track folders
MOTION_SOURCE_EXTENSIONS = (".bvh", ".amc", ".json", ".npz")
#: ankle-joint height above the floor assumed for raw detections without a floor (metres; about
#: 0.039 of a 1.75 m stature, Drillis & Contini)
ANKLE_HEIGHT_M = 0.07


@dataclass(frozen=True, eq=False)
class SourceMotion:
    """Human key-points over time, Blender world (z up, metres, floor z = 0).

    points_m: (N, 14, 3) in KEYPOINT_NAMES order, NaN where there is no estimate;
    weights: (N, 14) in [0, 1] (0 = not observed; NaN points always have weight 0);
    fps: frames per second (frame k at k / fps s); kind: 'track', 'keypoints', 'bvh' or 'amc';
    name: where it came from; diagnostics: free-form facts (JSON-serialisable).
    """

    name: str
    fps: float
    points_m: np.ndarray
    weights: np.ndarray
    kind: str
    diagnostics: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        fps = float(self.fps)
        if not (math.isfinite(fps) and fps > 0):
            raise MotionFormatError(f"{self.name}: fps must be a positive number, got {self.fps!r}")
        object.__setattr__(self, "fps", fps)
        P = np.array(self.points_m, dtype=np.float64)
        if P.ndim != 3 or P.shape[1:] != (N_KP, 3) or P.shape[0] < 1:
            raise MotionFormatError(f"{self.name}: key-points must be (N >= 1, {N_KP}, 3), got {P.shape}")
        if np.any(np.isinf(P)):
            raise MotionFormatError(f"{self.name}: key-points hold infinite values")
        W = np.array(self.weights, dtype=np.float64)
        if W.shape != P.shape[:2] or not np.all(np.isfinite(W)) or np.any((W < 0) | (W > 1)):
            raise MotionFormatError(f"{self.name}: weights must be (N, {N_KP}) in [0, 1], got {W.shape}")
        W = np.where(np.isfinite(P).all(axis=2), W, 0.0)
        for name, arr in (("points_m", P), ("weights", W)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def n_frames(self) -> int:
        return int(self.points_m.shape[0])

    @property
    def times_s(self) -> np.ndarray:
        """(N,) frame times, seconds."""
        return np.arange(self.n_frames) / self.fps

    @property
    def duration_s(self) -> float:
        return (self.n_frames - 1) / self.fps

    def window(self, start_s: float = 0.0, seconds: float | None = None) -> "SourceMotion":
        """The frames from ``start_s`` for ``seconds`` (None: to the end)."""
        if not (math.isfinite(start_s) and start_s >= 0) or (seconds is not None and not seconds > 0):
            raise ConfigError(f"window needs start_s >= 0 and seconds > 0, got {start_s!r}, {seconds!r}")
        i0 = int(round(start_s * self.fps))
        i1 = self.n_frames if seconds is None else min(self.n_frames, i0 + int(round(seconds * self.fps)) + 1)
        if i0 >= self.n_frames or i1 - i0 < 2:
            raise ConfigError(f"{self.name}: the window {start_s:g} s + {seconds} s holds fewer than 2 frames "
                              f"(the motion lasts {self.duration_s:.2f} s)")
        return SourceMotion(self.name, self.fps, self.points_m[i0:i1], self.weights[i0:i1], self.kind,
                            {**self.diagnostics, "window_s": [float(start_s), None if seconds is None else float(seconds)]})


def source_from_motion_clip(clip, kind: str = "bvh") -> SourceMotion:
    """The 14 key-points of a :class:`core.motion.MotionClip`, floor aligned (feet on z = 0)."""
    from ..motion import STANDARD_INDEX
    clip = clip.floor_aligned()
    idx = [STANDARD_INDEX[KEYPOINT_STANDARD_JOINTS[n]] for n in KEYPOINT_NAMES]
    P = np.asarray(clip.standard_positions_m)[:, idx]
    P, dropped = _drop_leading_jumps(P, float(clip.fps))
    diag = {"source_joints": len(clip.joint_names), "warnings": list(clip.warnings)}
    if dropped:
        diag["dropped_leading_frames"] = dropped
        diag["warnings"].append(f"dropped the first {dropped} frame(s): the motion jumps from them (a calibration "
                                f"pose such as the T-pose frame CMU's BVH files start with)")
    return SourceMotion(clip.name, clip.fps, P, np.ones(P.shape[:2]), kind, diag)


#: a key-point moving faster than this between two frames is a cut, not motion (hands peak near
#: 10 m/s in a punch); within the first ``_LEAD_S`` seconds the frames before such a cut are dropped
_JUMP_MPS = 20.0
_LEAD_S = 0.5


def _drop_leading_jumps(P: np.ndarray, fps: float) -> tuple[np.ndarray, int]:
    """``P`` without leading frames the motion jumps away from (see above), and how many were dropped."""
    n_lead = min(len(P) - 2, int(round(_LEAD_S * fps)))
    if n_lead < 1:
        return P, 0
    step = np.linalg.norm(np.diff(P[: n_lead + 1], axis=0), axis=2)   # (n_lead, 14) metres per frame
    speed = np.nanmax(np.where(np.isfinite(step), step, 0.0), axis=1) * fps
    cuts = np.flatnonzero(speed > _JUMP_MPS)
    if not cuts.size:
        return P, 0
    k = int(cuts[-1]) + 1
    return P[k:], k


def _world(points_cam_m: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    from ..frames import transform_points
    return transform_points(np.asarray(T_world_cam, dtype=np.float64), points_cam_m)


def source_from_pose_track(track, name: str = "track") -> SourceMotion:
    """Key-points of a solved :class:`~depth_mocap.core.human.track.PoseTrack` (the fitted model's,
    ``keypoints_m``) mapped to the world by its ``T_world_cam``; frames without a pose get weight 0
    (upper-body tracks: the leg key-points too)."""
    from ..human.track import PoseTrack
    if not isinstance(track, PoseTrack):
        raise ConfigError(f"track must be a PoseTrack, got {type(track).__name__}")
    P = _world(track.keypoints_m, track.T_world_cam)
    valid = track.pose_valid
    W = np.repeat(valid[:, None].astype(np.float64), N_KP, axis=1)
    if track.body == "upper":
        W[:, [KEYPOINT_INDEX[n] for n in KEYPOINT_NAMES if n not in UPPER_BODY_KEYPOINTS]] = 0.0
    P = np.where(W[:, :, None] > 0, P, np.nan)
    if not valid.any():
        raise ClipFormatError(f"{name}: no frame has a fitted pose; track the clip again")
    return SourceMotion(name, track.fps, P, W, "track",
                        {"body": track.body, "frames_with_pose": track.valid_frames,
                         "T_world_cam_source": track.T_world_cam_source})


def source_from_track_folder(folder: str | os.PathLike) -> SourceMotion:
    """Key-points of a ``depth-mocap track`` folder (the fitted model's), in the world."""
    from ..pipeline import load_outputs
    out = load_outputs(folder)
    return source_from_pose_track(out.track, str(folder))


def _source_from_keypoints_json(path: Path) -> SourceMotion:
    from ..frames import default_T_world_cam
    from ..keypoints import read_keypoints_json
    if (path.parent / "poses.npz").is_file():
        return source_from_track_folder(path.parent)
    track = read_keypoints_json(path)
    if not track.frames:
        raise ClipFormatError(f"{path}: the key-point file has no frames")
    P = _world(track.points(), default_T_world_cam(1.0))
    W = np.where(track.visible(), np.maximum(track.confidence(), 1e-3), 0.0)
    ank = P[:, [KEYPOINT_INDEX["left_ankle"], KEYPOINT_INDEX["right_ankle"]], 2]
    low = np.nanmin(np.where(np.isfinite(ank), ank, np.inf), axis=1)
    low = low[np.isfinite(low)]
    if len(low) == 0:
        raise ClipFormatError(f"{path}: no ankle is ever observed, so the floor is unknown; track the clip and "
                              "pass the tracking result's folder (its poses.npz places the floor)")
    P[..., 2] += ANKLE_HEIGHT_M - float(np.median(low))
    return SourceMotion(str(path), track.fps, P, W, "keypoints", {"floor": "ankles"})


def load_source(path: str | os.PathLike, asf: str | os.PathLike | None = None) -> SourceMotion:
    """Read a source motion: a track folder, ``keypoints.json`` / ``poses.npz``, ``.bvh`` or ``.amc``
    (``asf``: its skeleton, default the ``.asf`` beside it). See the module notes."""
    p = Path(path)
    if not p.exists():
        raise MotionFormatError(f"{p}: no such file or folder; pass a tracking result's folder, a "
                                "keypoints.json, or a .bvh / .amc motion file")
    if p.is_dir():
        return source_from_track_folder(p)
    ext = p.suffix.lower()
    if ext == ".json":
        return _source_from_keypoints_json(p)
    if ext == ".npz":
        return source_from_track_folder(p.parent)
    if ext in (".bvh", ".amc", ".asf"):
        from ..motion import load_motion
        if asf is not None and not Path(asf).is_file():
            raise MotionFormatError(f"{asf}: no such ASF file; check the asf path", setting="asf")
        try:
            clip = load_motion(p, asf=asf)
        except MotionFormatError:
            raise
        except MocapError as exc:  # e.g. a skeleton whose joints the naming tables do not know
            raise MotionFormatError(f"{p}: {exc}") from None
        return source_from_motion_clip(clip, kind=ext[1:])
    raise MotionFormatError(f"{p}: unknown source type {ext or '(no extension)'!r}; use a track folder, "
                            f"keypoints.json, poses.npz, .bvh or .amc (with its .asf)")
