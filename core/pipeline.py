"""The whole tracking job on one clip: detection, then the human model (features, LP-ICP or fused).

:func:`track_job` is what ``depth-mocap track``, ``depth-mocap convert`` and Blender's *Track*
operator run: a generator yielding :class:`Progress` and returning :class:`TrackOutputs`, which
writes the four track files atomically (:meth:`TrackOutputs.write`) and reads them back
(:func:`load_outputs`), so a bake can start from a saved track.

The outputs carry the camera's pose in the Blender world (``T_world_cam`` in ``poses.npz``):
z up with the floor at z = 0, from the floor plane the detector fitted; without a floor in view,
from the subject (the mean pelvis up axis and the lowest ankles); without either, the level
camera 1 m above the floor of :func:`~.frames.default_T_world_cam`.
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .atomic import staged_files
from .errors import ClipFormatError, ConfigError, MocapError
from .frames import default_T_world_cam
from .human.track import PoseTrack, estimate_T_world_cam
from .keypoints import KeypointTrack, read_keypoints_json
from .progress import Job

__all__ = ["TRACK_OUTPUTS", "METHODS", "DEFAULT_METHOD", "TrackConfig", "TrackOutputs", "track_job",
           "load_outputs", "estimate_T_world_cam"]

TRACK_OUTPUTS = ("keypoints.json", "detections.json", "poses.npz", "animation.bvh")
METHODS = ("features", "lpicp", "icp", "fused")
#: the method ``track``, ``convert`` and Blender's Track use unless told otherwise: the most accurate
#: one that keeps its speed aim (fused: 1.6-2.9 cm median on the simulator's clips against 3.0-5.1 cm
#: for features, about 20 frames per second at 320x240 on one core; features is about 3x faster)
DEFAULT_METHOD = "fused"

@dataclass(frozen=True)
class TrackConfig:
    """What :func:`track_job` runs.

    method: 'features' (key-points + C-CLIK), 'lpicp', 'icp' (baseline) or 'fused'; None (the
    default) = :data:`DEFAULT_METHOD`, or 'features' without the solve; body: 'full' or 'upper';
    subject: whom to follow among several people (``DetectConfig.subject``: 'auto', 'nearest',
    'largest', 'center' or a full-image pixel 'U,V'; docs/multi_person.md);
    solve: False = detection only (no model: ``keypoints.json`` holds the raw detections);
    solver_rate_hz: C-CLIK rate between frames; collision: self-collision avoidance; height_m: the
    subject's stature when neither a T-pose nor the key-points give the segment lengths;
    undistort: remove the lens distortion a clip states before tracking (:mod:`.clip.undistort`;
    False: back-project with the pinhole model, as recorded).
    """

    method: str | None = None
    body: str = "full"
    subject: str = "auto"
    solve: bool = True
    solver_rate_hz: float = 100.0
    collision: bool = True
    height_m: float | None = None
    undistort: bool = True

    def __post_init__(self) -> None:
        if self.method is None:  # detection only is the detector alone
            object.__setattr__(self, "method", DEFAULT_METHOD if self.solve else "features")
        if self.method not in METHODS:
            raise ConfigError(f"method must be one of {', '.join(METHODS)}; got {self.method!r}")
        if self.body not in ("full", "upper"):
            raise ConfigError(f"body must be 'full' or 'upper'; got {self.body!r}")
        from .detect.config import parse_subject

        mode, uv = parse_subject(self.subject)
        object.__setattr__(self, "subject", mode if uv is None else f"{uv[0]:g},{uv[1]:g}")
        if not self.solve and self.method != "features":
            raise ConfigError(f"detection only (no solve) does not combine with the {self.method} method")
        if not (np.isfinite(self.solver_rate_hz) and 10.0 <= self.solver_rate_hz <= 2000.0):
            raise ConfigError(f"solver rate must be 10-2000 Hz; got {self.solver_rate_hz!r}")
        if self.height_m is not None and not (0.5 <= self.height_m <= 2.6):
            raise ConfigError(f"subject height must be 0.5-2.6 m; got {self.height_m!r}")


@dataclass(frozen=True, eq=False)
class TrackOutputs:
    """Result of :func:`track_job` (or of :func:`load_outputs` on a folder it wrote).

    detections: the detector's key-points; keypoints: the model's key-points (None without a solve);
    track: the solved :class:`~.human.track.PoseTrack` (``poses.npz``; None without a solve); solve:
    the :class:`~.human.solve.SolveResult` when just computed (None when loaded from files); text:
    one summary line; folder: where it was read from.
    """

    config: TrackConfig
    detections: KeypointTrack
    keypoints: KeypointTrack | None
    track: PoseTrack | None
    solve: object | None = None
    text: str = ""
    folder: str | None = None
    extra: dict = field(default_factory=dict)

    @property
    def fps(self) -> float:
        return float(self.detections.fps)

    @property
    def model(self):
        """The subject's :class:`~.human.model.HumanModel` (``track.model()``; None without a solve)."""
        return None if self.track is None else self.track.model()

    @property
    def arrays(self) -> dict | None:
        """The ``poses.npz`` content (:meth:`PoseTrack.to_arrays`; None without a solve)."""
        return None if self.track is None else self.track.to_arrays()

    @property
    def T_world_cam(self) -> np.ndarray:
        return default_T_world_cam(1.0) if self.track is None else self.track.T_world_cam

    def summary(self) -> str:
        return self.text

    def write(self, out_dir: str | os.PathLike, overwrite: bool = False, bvh: bool = True) -> list[Path]:
        """Write the track files into ``out_dir`` (created): all of them or none (each goes to a
        ``.part`` file first; they are renamed only once all are written). ``bvh``: also write
        ``animation.bvh`` from the model (:func:`~.motion.bvh_write.human_bvh_text`); ``convert``
        passes False and exports the baked rig's instead."""
        out = Path(out_dir)
        names = (TRACK_OUTPUTS if bvh else tuple(n for n in TRACK_OUTPUTS if n != "animation.bvh")) \
            if self.track is not None else ("keypoints.json",)
        existing = [out / n for n in names if (out / n).exists()]
        if existing and not overwrite:
            raise MocapError(f"{existing[0]} exists; write with overwrite=True (or choose another output folder)",
                             setting="overwrite")
        out.mkdir(parents=True, exist_ok=True)
        with staged_files() as parts:
            if self.track is None:
                self.detections.write(out / "keypoints.json.part")
                parts.append((out / "keypoints.json.part", out / "keypoints.json"))
            else:
                t = self.track
                self.detections.write(out / "detections.json.part")
                parts.append((out / "detections.json.part", out / "detections.json"))
                self.keypoints.write(out / "keypoints.json.part")
                parts.append((out / "keypoints.json.part", out / "keypoints.json"))
                t.to_npz(out / "poses.npz.part")
                parts.append((out / "poses.npz.part", out / "poses.npz"))
                if bvh:
                    from .motion.bvh_write import human_bvh_text

                    (out / "animation.bvh.part").write_text(
                        human_bvh_text(t.model(), t.root_pos_m, t.root_quat_wxyz, t.joint_angles_rad, self.fps),
                        encoding="utf-8")
                    parts.append((out / "animation.bvh.part", out / "animation.bvh"))
        return [final for _, final in parts]


def track_job(clip_path: str | os.PathLike, config: TrackConfig | None = None,
              debug_dir: str | os.PathLike | None = None) -> "Job[TrackOutputs]":
    """Track one clip: yields :class:`Progress` ('detect', then 'solve' or the dense method's
    stage), returns :class:`TrackOutputs`. Writes nothing (but ``debug_dir``'s overlays)."""
    from .clip import open_clip, undistort_clip
    from .detect import DetectConfig, track_clip
    from .detect.tracker import no_person_message

    cfg = TrackConfig() if config is None else config
    det_cfg = DetectConfig(body=cfg.body, subject=cfg.subject)
    dense_result = None
    with open_clip(clip_path) as raw_clip:
        clip, lens_report = undistort_clip(raw_clip, cfg.undistort)  # the one place frames get undistorted
        if cfg.method == "features":
            track = yield from track_clip(clip, det_cfg, debug_dir=debug_dir)
        else:
            from .fit import DenseConfig, FitConfig, dense_track_clip
            from .fit.dense_clip import NoPersonError

            dense = DenseConfig(method=cfg.method, body=cfg.body, fit=FitConfig(collision=cfg.collision))
            try:
                dense_result = yield from dense_track_clip(clip, dense, det_cfg, debug_dir=debug_dir)
            except NoPersonError as exc:
                raise MocapError(f"{clip_path}: {exc}") from None
            track = dense_result.detections
    if not track.frames:
        raise ClipFormatError(f"{clip_path}: the clip has no frames")
    track = dataclasses.replace(track, diagnostics={**track.diagnostics, "undistortion": lens_report.as_dict()})
    vis = track.visible()
    lost = track.diagnostics.get("frames_without_person", [])
    busy_s = sum(track.diagnostics.get("timing_s", {}).values())
    rate = f", {len(track.frames) / busy_s:.1f} frames/s" if busy_s > 0 else ""
    detected = (f"{len(track.frames)} frames, {100 * vis.mean() if vis.size else 0:.1f} % of key-points "
                f"observed, {len(lost)} frames without a person{rate}")
    if lens_report.model is not None:
        detected += f" (lens distortion {lens_report.model}: {'undistorted' if lens_report.applied else 'not applied'})"
    if not cfg.solve:
        return TrackOutputs(cfg, track, None, None, text=detected)
    if len(lost) == len(track.frames):
        raise MocapError(f"{clip_path}: {no_person_message(len(track.frames), det_cfg)}", setting="debug_dir")
    if dense_result is None:
        from .human.clik import ClikConfig
        from .human.solve import SolveConfig, solve_keypoints

        clik = ClikConfig(rate_hz=cfg.solver_rate_hz, gain=min(ClikConfig.gain, cfg.solver_rate_hz), body=cfg.body,
                          collision=cfg.collision)
        result = yield from solve_keypoints(track, SolveConfig(clik=clik, body=cfg.body, height_m=cfg.height_m))
        dense = None
    else:
        result = dense_result.solve
        dense = dense_result.dense_diagnostics()
    poses = result.to_track(cfg.method, dense, lens_report.to_json(), track.diagnostics.get("calibration"))
    if not np.any(poses.pose_valid):
        raise MocapError(f"{clip_path}: no frame could be fitted (no person found, or too few key-points); "
                         "check that the subject is in view and within the depth range")
    T, source = estimate_T_world_cam(track.diagnostics.get("floor"), poses)
    poses = dataclasses.replace(poses, T_world_cam=T, T_world_cam_source=source)
    s = result.summary_dict()
    if dense_result is not None:
        d = dense_result.summary_dict()
        lp = d["lp_integral_fraction"]
        lp_text = f", LP integral in {100 * lp:.0f} % of frames" if np.isfinite(lp) else ""
        text = (f"{detected}; {cfg.method} fitted {s['valid_frames']} frames, surface residual median "
                f"{100 * d['fit_residual_median_m']:.1f} cm{lp_text}, closest segments "
                f"{1000 * s['min_distance_m']:.0f} mm, {d['frames_per_second']:.1f} frames/s")
    else:
        text = (f"{detected}; model fitted to {s['valid_frames']} frames (segment lengths from "
                f"{s['dims_source']}), residual median {100 * s['residual_median_m']:.1f} cm, p90 "
                f"{100 * s['residual_p90_m']:.1f} cm, closest segments {1000 * s['min_distance_m']:.0f} mm, "
                f"{s['steps'] / max(s['tracking_seconds'], 1e-9):.0f} solver steps/s")
    return TrackOutputs(cfg, track, result.model_track(track), poses, solve=result, text=text)


def load_outputs(folder: str | os.PathLike) -> TrackOutputs:
    """Read a folder written by :meth:`TrackOutputs.write` (``depth-mocap track``) back; ``poses.npz``
    through :meth:`PoseTrack.from_npz` (raises :class:`ClipFormatError` saying what is wrong)."""
    d = Path(folder)
    if not (d / "poses.npz").is_file() or not (d / "keypoints.json").is_file():
        raise ClipFormatError(f"{d} holds no tracking result (poses.npz and keypoints.json); track the clip "
                              "into this folder first (the track command, or Track in Blender)")
    poses = PoseTrack.from_npz(d / "poses.npz")
    keypoints = read_keypoints_json(d / "keypoints.json")
    detections = read_keypoints_json(d / "detections.json") if (d / "detections.json").is_file() else keypoints
    method = poses.method
    cfg = TrackConfig(method=method if method in METHODS else "features", body=poses.body)
    return TrackOutputs(cfg, detections, keypoints, poses,
                        text=f"{d}: {len(poses)} frames, {poses.valid_frames} with a pose ({method})", folder=str(d))
