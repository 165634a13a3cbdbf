"""Accuracy of detected key-points against simulated ground truth.

:func:`evaluate_keypoints` compares a detector's key-points (a :class:`KeypointTrack` or arrays)
with the ground truth of a simulated clip (:func:`load_ground_truth` reads it from the clip
folder) and returns :class:`KeypointErrors`: per key-point, per group and overall

- ``detection_rate``: of the key-point instances the ground truth marks visible, the fraction for
  which the detector gave an *observed* (``visible``) estimate;
- ``median_m`` / ``p90_m`` / ``mean_m``: 3D Euclidean error (OpenCV camera frame, metres) of
  those observed estimates of GT-visible key-points;
- ``bias_xyz_m`` / ``std_xyz_m``: mean and standard deviation of (estimate - truth) per camera
  axis over the same instances (the form of the thesis's Table 3.1);
- ``predicted_*``: the same error statistics of the estimates the detector gave but did *not*
  mark visible (predicted through an occlusion), over every frame that has one, whatever the
  ground truth's visibility;
- ``n_hidden_claimed``: observed estimates of key-points the ground truth marks hidden (their
  error is left out of ``median_m``: the truth is occluded there; see the predicted figures).

Frames without a person (``FrameKeypoints.person_found`` False; for bare arrays, frames with no
estimate at all) are counted in ``frames_without_person``; their key-points count as not found.

Groups (:data:`KEYPOINT_GROUPS`): ``head_torso`` = head, waist, shoulders and hips (located from
the head-neck-trunk template, thesis Sec. 3.2.3), ``arms`` = elbows and wrists, ``legs`` = knees
and ankles (the limbs of Sec. 3.2.7).
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ClipFormatError, ConfigError
from .keypoints import KEYPOINT_INDEX, KEYPOINT_NAMES, KeypointTrack

__all__ = ["ErrorStats", "KeypointErrors", "GroundTruth", "KEYPOINT_GROUPS", "evaluate_keypoints",
           "load_ground_truth"]

#: key-point groups of the summary rows, in :data:`KEYPOINT_NAMES` terms
KEYPOINT_GROUPS: dict[str, tuple[str, ...]] = {
    "head_torso": ("head", "waist", "left_shoulder", "right_shoulder", "left_hip", "right_hip"),
    "arms": ("left_elbow", "right_elbow", "left_wrist", "right_wrist"),
    "legs": ("left_knee", "right_knee", "left_ankle", "right_ankle"),
}


def _nan3() -> np.ndarray:
    return np.full(3, np.nan)


@dataclass(frozen=True)
class ErrorStats:
    """Error statistics of one key-point, one group or all of them (module notes; metres).

    n_visible: GT-visible instances; n_detected: of those, with an observed estimate;
    n_predicted: estimates not marked visible; n_hidden_claimed: observed estimates of GT-hidden
    instances. Statistics over no instance are NaN.
    """

    n_visible: int
    n_detected: int
    median_m: float
    p90_m: float
    mean_m: float
    max_m: float
    bias_xyz_m: np.ndarray = field(default_factory=_nan3)
    std_xyz_m: np.ndarray = field(default_factory=_nan3)
    n_predicted: int = 0
    predicted_median_m: float = math.nan
    predicted_p90_m: float = math.nan
    n_hidden_claimed: int = 0

    def __post_init__(self) -> None:
        for name in ("bias_xyz_m", "std_xyz_m"):
            a = np.array(getattr(self, name), dtype=np.float64).reshape(3)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def detection_rate(self) -> float:
        """n_detected / n_visible (NaN when nothing was visible)."""
        return self.n_detected / self.n_visible if self.n_visible else math.nan

    @classmethod
    def from_errors(cls, n_visible: int, diff_observed_m: np.ndarray, diff_predicted_m: np.ndarray,
                    n_hidden_claimed: int) -> "ErrorStats":
        """Statistics from (M, 3) differences estimate - truth of observed (GT-visible) and
        (P, 3) of predicted estimates."""
        d = np.asarray(diff_observed_m, dtype=np.float64).reshape(-1, 3)
        q = np.asarray(diff_predicted_m, dtype=np.float64).reshape(-1, 3)
        e = np.linalg.norm(d, axis=1)
        ep = np.linalg.norm(q, axis=1)
        has = e.size > 0
        return cls(
            n_visible=int(n_visible), n_detected=int(e.size),
            median_m=float(np.median(e)) if has else math.nan,
            p90_m=float(np.percentile(e, 90)) if has else math.nan,
            mean_m=float(e.mean()) if has else math.nan,
            max_m=float(e.max()) if has else math.nan,
            bias_xyz_m=d.mean(axis=0) if has else _nan3(),
            std_xyz_m=d.std(axis=0) if has else _nan3(),
            n_predicted=int(ep.size),
            predicted_median_m=float(np.median(ep)) if ep.size else math.nan,
            predicted_p90_m=float(np.percentile(ep, 90)) if ep.size else math.nan,
            n_hidden_claimed=int(n_hidden_claimed),
        )

    def as_dict(self) -> dict:
        """JSON-ready (NaN -> None)."""
        def f(x):
            return None if not math.isfinite(x) else round(float(x), 6)

        return {"n_visible": self.n_visible, "n_detected": self.n_detected,
                "detection_rate": f(self.detection_rate), "median_m": f(self.median_m), "p90_m": f(self.p90_m),
                "mean_m": f(self.mean_m), "max_m": f(self.max_m),
                "bias_xyz_m": [f(x) for x in self.bias_xyz_m], "std_xyz_m": [f(x) for x in self.std_xyz_m],
                "n_predicted": self.n_predicted, "predicted_median_m": f(self.predicted_median_m),
                "predicted_p90_m": f(self.predicted_p90_m), "n_hidden_claimed": self.n_hidden_claimed}


@dataclass(frozen=True)
class KeypointErrors:
    """Result of :func:`evaluate_keypoints`.

    names: evaluated key-points; per_keypoint: one :class:`ErrorStats` per name; groups:
    (group name, stats) for each group of :data:`KEYPOINT_GROUPS` with an evaluated member;
    overall: all evaluated key-points pooled. n_frames: frames evaluated (after
    ``skip_frames``); frames_without_person: of those, frames the detector found nobody in.
    """

    names: tuple[str, ...]
    per_keypoint: tuple[ErrorStats, ...]
    groups: tuple[tuple[str, ErrorStats], ...]
    overall: ErrorStats
    n_frames: int
    frames_without_person: int
    skip_frames: int = 0

    # -- shortcuts ---------------------------------------------------------------------------
    @property
    def median_m(self) -> float:
        return self.overall.median_m

    @property
    def p90_m(self) -> float:
        return self.overall.p90_m

    @property
    def detection_rate(self) -> float:
        return self.overall.detection_rate

    def keypoint(self, name: str) -> ErrorStats:
        try:
            return self.per_keypoint[self.names.index(name)]
        except ValueError:
            raise ConfigError(f"key-point {name!r} was not evaluated; evaluated: {', '.join(self.names)}") from None

    def group(self, name: str) -> ErrorStats:
        for g, s in self.groups:
            if g == name:
                return s
        raise ConfigError(f"group {name!r} was not evaluated; evaluated: {', '.join(g for g, _ in self.groups)}")

    # -- reports -----------------------------------------------------------------------------
    def table(self, title: str | None = None) -> str:
        """Printable text table: a row per key-point, per group and overall (errors in cm)."""
        def cm(x):
            return "    -" if not math.isfinite(x) else f"{100 * x:5.1f}"

        def pct(s):
            return "     -" if not s.n_visible else f"{100 * s.detection_rate:5.1f}%"

        head = (f"{'key-point':16s} {'vis':>5s} {'found':>6s} {'med cm':>6s} {'p90 cm':>6s} {'max cm':>6s} "
                f"{'bias x/y/z cm':>17s} {'pred':>5s} {'p.med':>5s} {'p.p90':>5s} {'hid!':>4s}")

        def row(name, s):
            b = "/".join("-" if not math.isfinite(x) else f"{100 * x:+.1f}" for x in s.bias_xyz_m)
            return (f"{name:16s} {s.n_visible:5d} {pct(s)} {cm(s.median_m):>6s} {cm(s.p90_m):>6s} "
                    f"{cm(s.max_m):>6s} {b:>17s} {s.n_predicted:5d} {cm(s.predicted_median_m)} "
                    f"{cm(s.predicted_p90_m)} {s.n_hidden_claimed:4d}")

        lines = []
        if title:
            lines.append(title)
        lines.append(head)
        lines.append("-" * len(head))
        lines += [row(n, s) for n, s in zip(self.names, self.per_keypoint)]
        lines.append("-" * len(head))
        lines += [row(f"[{g}]", s) for g, s in self.groups]
        lines.append(row("[overall]", self.overall))
        lines.append(f"frames evaluated {self.n_frames} (skipped first {self.skip_frames}), "
                     f"without person {self.frames_without_person}")
        return "\n".join(lines)

    def summary(self) -> str:
        """One line: median / p90 error and detection rate overall."""
        o = self.overall
        med = "-" if not math.isfinite(o.median_m) else f"{100 * o.median_m:.1f} cm"
        p90 = "-" if not math.isfinite(o.p90_m) else f"{100 * o.p90_m:.1f} cm"
        rate = "-" if not o.n_visible else f"{100 * o.detection_rate:.1f} %"
        return (f"median {med}, p90 {p90}, found {rate} of {o.n_visible} visible key-points, "
                f"{self.frames_without_person}/{self.n_frames} frames without person")

    def as_dict(self) -> dict:
        """JSON-ready nested dict (NaN -> None)."""
        return {"names": list(self.names), "n_frames": self.n_frames, "skip_frames": self.skip_frames,
                "frames_without_person": self.frames_without_person,
                "overall": self.overall.as_dict(),
                "groups": {g: s.as_dict() for g, s in self.groups},
                "per_keypoint": {n: s.as_dict() for n, s in zip(self.names, self.per_keypoint)}}


# --------------------------------------------------------------------------------------------
def _prediction_arrays(track_or_points, visible, person_found):
    """(points (N,14,3), visible (N,14), person_found (N,)) from a track or arrays."""
    if isinstance(track_or_points, KeypointTrack):
        if visible is not None or person_found is not None:
            raise ConfigError("pass visible= / person_found= only with bare arrays, not with a KeypointTrack")
        pts = track_or_points.points()
        vis = track_or_points.visible()
        found = np.array([f.person_found for f in track_or_points.frames], dtype=bool)
        return pts, vis, found
    pts = np.asarray(track_or_points, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[1:] != (len(KEYPOINT_NAMES), 3):
        raise ConfigError(f"predicted key-points must have shape (N, {len(KEYPOINT_NAMES)}, 3), got {pts.shape}")
    finite = np.all(np.isfinite(pts), axis=2)
    if visible is None:
        vis = finite
    else:
        vis = np.asarray(visible, dtype=bool)
        if vis.shape != pts.shape[:2]:
            raise ConfigError(f"visible must have shape {pts.shape[:2]}, got {vis.shape}")
        if np.any(vis & ~finite):
            raise ConfigError("a key-point marked visible has no finite position")
    if person_found is None:
        found = finite.any(axis=1)
    else:
        found = np.asarray(person_found, dtype=bool).reshape(-1)
        if found.shape != (len(pts),):
            raise ConfigError(f"person_found must have shape ({len(pts)},), got {found.shape}")
    return pts, vis, found


def evaluate_keypoints(track_or_points, gt_points_cam_m, gt_visible, *, names=KEYPOINT_NAMES,
                       skip_frames: int = 0, visible=None, person_found=None) -> KeypointErrors:
    """Errors of detected key-points against ground truth (module notes).

    track_or_points: a :class:`KeypointTrack`, or (N, 14, 3) positions (OpenCV camera frame,
    metres, NaN = no estimate; then ``visible`` (N, 14) bool marks observed estimates, default
    every finite one, and ``person_found`` (N,) bool defaults to "has any estimate").
    gt_points_cam_m: (N, 14, 3) metres; gt_visible: (N, 14) bool. names: the key-points to
    evaluate (e.g. :data:`UPPER_BODY_KEYPOINTS` for the upper-body mode). skip_frames: leave out
    the first frames (e.g. a T-pose initialisation). Raises :class:`ConfigError` on mismatched
    shapes or unknown names.
    """
    pts, vis, found = _prediction_arrays(track_or_points, visible, person_found)
    gt = np.asarray(gt_points_cam_m, dtype=np.float64)
    gv = np.asarray(gt_visible, dtype=bool)
    if gt.shape != pts.shape or gv.shape != pts.shape[:2]:
        raise ConfigError(
            f"ground truth {gt.shape} / visibility {gv.shape} does not match the {pts.shape} predictions; "
            "evaluate a track of the same clip (same frames)"
        )
    if not np.all(np.isfinite(gt)):
        raise ConfigError("ground-truth key-points hold NaN or inf")
    names = tuple(names)
    unknown = [n for n in names if n not in KEYPOINT_INDEX]
    if unknown or not names or len(set(names)) != len(names):
        raise ConfigError(f"names must be distinct key-points of {list(KEYPOINT_NAMES)}, got {list(names)}")
    if isinstance(skip_frames, bool) or not isinstance(skip_frames, (int, np.integer)) or skip_frames < 0:
        raise ConfigError(f"skip_frames must be a whole number >= 0, got {skip_frames!r}")
    s = int(skip_frames)
    pts, vis, found, gt, gv = pts[s:], vis[s:], found[s:], gt[s:], gv[s:]
    vis = vis & found[:, None]  # nothing is observed in a frame without a person
    est = np.all(np.isfinite(pts), axis=2) & found[:, None]
    diff = pts - gt

    def stats(idx):
        idx = np.asarray(idx, dtype=int)
        gvi, vi, ei, di = gv[:, idx], vis[:, idx], est[:, idx], diff[:, idx]
        return ErrorStats.from_errors(int(gvi.sum()), di[gvi & vi], di[ei & ~vi], int((vi & ~gvi).sum()))

    per = tuple(stats([KEYPOINT_INDEX[n]]) for n in names)
    groups = []
    for g, members in KEYPOINT_GROUPS.items():
        sel = [KEYPOINT_INDEX[n] for n in names if n in members]
        if sel:
            groups.append((g, stats(sel)))
    overall = stats([KEYPOINT_INDEX[n] for n in names])
    return KeypointErrors(names, per, tuple(groups), overall, int(len(pts)), int((~found).sum()), s)


# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Ground truth of a simulated clip (``ground_truth.npz``, see :mod:`core.sim.simulate`).

    keypoints_cam_m: (N, 14, 3) OpenCV camera frame metres; keypoints_visible: (N, 14) bool;
    keypoints_uv_px: (N, 14, 2); T_world_cam: (4, 4); time_s: (N,); n_tpose_frames: frames of
    the prepended T-pose hold and blend; body_shape_json / sensor_json: the simulation's
    subject and sensor model as JSON text.
    """

    keypoints_cam_m: np.ndarray
    keypoints_visible: np.ndarray
    keypoints_uv_px: np.ndarray
    T_world_cam: np.ndarray
    fps: float
    time_s: np.ndarray
    n_tpose_frames: int
    body_shape_json: str
    sensor_json: str
    clip_dir: Path

    @property
    def n_frames(self) -> int:
        return int(self.keypoints_cam_m.shape[0])

    @property
    def sensor(self) -> dict | None:
        return json.loads(self.sensor_json)


def load_ground_truth(clip_dir: str | os.PathLike) -> GroundTruth:
    """Read ``ground_truth.npz`` of a simulated clip folder; :class:`ClipFormatError` if absent or damaged."""
    d = Path(clip_dir)
    p = d / "ground_truth.npz"
    if not p.is_file():
        raise ClipFormatError(f"{d}: no ground_truth.npz; only clips written by the simulator "
                              "(core.sim.simulate_to_clip) carry ground truth")
    try:
        with np.load(p, allow_pickle=False) as z:
            names = tuple(str(n) for n in z["keypoint_names"])
            if names != KEYPOINT_NAMES:
                raise ClipFormatError(f"{p}: key-point names {list(names)} differ from {list(KEYPOINT_NAMES)}")
            kp = np.asarray(z["keypoints_cam_m"], dtype=np.float64)
            vis = np.asarray(z["keypoints_visible"], dtype=bool)
            uv = np.asarray(z["keypoints_uv_px"], dtype=np.float64)
            gt = GroundTruth(kp, vis, uv, np.asarray(z["T_world_cam"], dtype=np.float64), float(z["fps"]),
                             np.asarray(z["time_s"], dtype=np.float64), int(z["n_tpose_frames"]),
                             str(z["body_shape_json"]), str(z["sensor_json"]), d)
    except ClipFormatError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise ClipFormatError(f"{p}: unreadable ground truth ({type(exc).__name__}: {exc}); re-run the simulation") \
            from None
    n = gt.n_frames
    if kp.shape != (n, 14, 3) or vis.shape != (n, 14) or gt.time_s.shape != (n,):
        raise ClipFormatError(f"{p}: inconsistent ground-truth shapes {kp.shape}, {vis.shape}, {gt.time_s.shape}")
    for a in (kp, vis, uv, gt.time_s, gt.T_world_cam):
        a.setflags(write=False)
    return gt
