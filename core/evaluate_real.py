"""Checks of a track on real depth frames, where no ground truth exists.

What can be said of a pose on a real frame without knowing the truth:

- :func:`silhouette_fraction`: every reported key-point, projected into the image, falls on the
  subject's silhouette (dilated by ``margin_m`` at the point's depth: a joint centre lies inside
  the body, so its image lies on the body's image up to the body's own half-thickness at an edge);
- :func:`left_right_consistent`: for a subject facing the camera (the images are not mirrored) the
  subject's left shoulder and hip lie to the right of the right ones in the image (larger x in the
  OpenCV camera frame);
- :func:`segment_length_violations`: the model's segment lengths fall within the anthropometric
  range of people 1.0-2.1 m tall (:data:`STATURE_RANGE_M` times each segment's ratio of stature,
  ``rigs.human.LENGTH_RATIOS``, with a margin of :data:`RATIO_SLACK` for individual variation).

:func:`real_frame_report` runs ``depth-mocap track`` (:func:`~.pipeline.track_job`) with each
method on every clip of a folder, applies the checks and writes overlay PNGs (the detector's debug
overlay with the model's skeleton on top) for a person to look at; ``tools/real_frames.py`` calls
it for ``docs/real_frames.md``, ``tests/test_real_frames.py`` asserts the same checks.
"""
from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .camera import Intrinsics, project
from .keypoints import KEYPOINT_INDEX as K

__all__ = ["STATURE_RANGE_M", "RATIO_SLACK", "silhouette_fraction", "left_right_consistent",
           "segment_length_violations", "RealFrameResult", "track_real_clip", "real_frame_report"]

#: statures (m) the segment-length bounds cover: children from 1.0 m to tall adults
STATURE_RANGE_M = (1.0, 2.1)
#: a segment may differ from its population ratio of stature by this fraction either way
RATIO_SLACK = 0.25
#: the segments checked (fields of BodyDimensions measured between joints)
CHECKED_SEGMENTS = ("shoulder_width_m", "torso_m", "head_m", "upper_arm_m", "forearm_m", "hip_width_m",
                    "thigh_m", "shin_m")
#: model edges drawn on the overlays (key-point index pairs)
_EDGES = ((K["head"], K["left_shoulder"]), (K["head"], K["right_shoulder"]), (K["left_shoulder"], K["right_shoulder"]),
          (K["left_shoulder"], K["left_elbow"]), (K["left_elbow"], K["left_wrist"]),
          (K["right_shoulder"], K["right_elbow"]), (K["right_elbow"], K["right_wrist"]),
          (K["left_shoulder"], K["waist"]), (K["right_shoulder"], K["waist"]), (K["waist"], K["left_hip"]),
          (K["waist"], K["right_hip"]), (K["left_hip"], K["left_knee"]), (K["left_knee"], K["left_ankle"]),
          (K["right_hip"], K["right_knee"]), (K["right_knee"], K["right_ankle"]))


def silhouette_fraction(points_cam_m: np.ndarray, mask: np.ndarray, intr: Intrinsics,
                        margin_m: float = 0.06) -> np.ndarray:
    """(N,) bool: whether each point (N, 3) projects onto ``mask`` (H, W) bool dilated by
    ``margin_m`` at the point's depth. Points that are not finite count as outside."""
    m = np.asarray(mask, dtype=bool)
    uv = project(points_cam_m, intr)
    P = np.asarray(points_cam_m, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(uv), dtype=bool)
    ok = np.isfinite(uv).all(1)
    if not ok.any():
        return out
    import cv2

    # distance (px) of every pixel to the silhouette; a point is inside when that distance is under
    # the margin in pixels at its depth
    dist = cv2.distanceTransform((~m).astype(np.uint8), cv2.DIST_L2, 5)
    u = np.clip(np.round(uv[ok, 0]).astype(np.int64), -1, m.shape[1])
    v = np.clip(np.round(uv[ok, 1]).astype(np.int64), -1, m.shape[0])
    inside = (u >= 0) & (u < m.shape[1]) & (v >= 0) & (v < m.shape[0])
    d = np.full(len(u), np.inf)
    d[inside] = dist[v[inside], u[inside]]
    margin_px = margin_m * intr.fx / P[ok, 2]
    out[np.flatnonzero(ok)] = d <= margin_px
    return out


def left_right_consistent(points_cam_m: np.ndarray, visible: np.ndarray) -> bool | None:
    """For a subject facing the camera: left shoulder / hip to the image's right of the right ones
    (larger camera x). None when neither pair is seen."""
    P, V = np.asarray(points_cam_m, dtype=np.float64), np.asarray(visible, dtype=bool)
    verdicts = [bool(P[K[f"left_{j}"], 0] > P[K[f"right_{j}"], 0]) for j in ("shoulder", "hip")
                if V[K[f"left_{j}"]] and V[K[f"right_{j}"]]]
    return None if not verdicts else all(verdicts)


def segment_length_violations(lengths_m: dict) -> list[str]:
    """Names (with values) of the segments outside the anthropometric bounds (module notes)."""
    from ..rigs.human import LENGTH_RATIOS

    lo_h, hi_h = STATURE_RANGE_M
    bad = []
    for name in CHECKED_SEGMENTS:
        if name not in lengths_m:
            continue
        v, r = float(lengths_m[name]), LENGTH_RATIOS[name]
        lo, hi = r * lo_h * (1 - RATIO_SLACK), r * hi_h * (1 + RATIO_SLACK)
        if not (math.isfinite(v) and lo <= v <= hi):
            bad.append(f"{name}={v:.3f} (bounds {lo:.3f}-{hi:.3f})")
    return bad


@dataclass(frozen=True)
class RealFrameResult:
    """One clip tracked with one method: the model's key-points (N, 14, 3) and what the detector
    observed (N, 14), pose_valid (N,), segment lengths, the checks, and the overlay (BGR, first frame)."""

    name: str
    method: str
    keypoints_m: np.ndarray
    observed: np.ndarray
    detections_m: np.ndarray
    pose_valid: np.ndarray
    lengths_m: dict
    inside_model: np.ndarray       # (N, 14) model key-point on the dilated silhouette
    inside_detected: np.ndarray    # (N, 14) observed detection on the dilated silhouette (False where not observed)
    left_right: tuple
    length_violations: tuple
    overlay: np.ndarray | None


def track_real_clip(clip_dir: Path, method: str, body: str = "full", overlay: bool = False) -> RealFrameResult:
    """Track ``clip_dir`` with ``method`` and apply the checks. The silhouette is the clip's own
    valid depth (the recorder removed the background of these frames)."""
    import cv2

    from .clip import open_clip
    from .pipeline import TrackConfig, track_job

    with tempfile.TemporaryDirectory() as dbg:
        job = track_job(clip_dir, TrackConfig(method=method, body=body), debug_dir=dbg if overlay else None)
        try:
            while True:
                next(job)
        except StopIteration as stop:
            out = stop.value
        ov = cv2.imread(str(Path(dbg) / "000000.png")) if overlay else None
    a = out.arrays
    kp = np.asarray(a["keypoints_m"], dtype=np.float64)
    obs = out.detections.visible()
    det = out.detections.points()
    with open_clip(clip_dir) as clip:
        intr = clip.intrinsics
        masks = [np.asarray(clip.depth_m(i)) > 0 for i in range(len(clip))]
    n = len(kp)
    act = out.model.keypoint_active
    inside_m = np.zeros((n, 14), dtype=bool)
    inside_d = np.zeros((n, 14), dtype=bool)
    lr = []
    for i in range(n):
        inside_m[i] = silhouette_fraction(kp[i], masks[i], intr) | ~act
        inside_d[i] = silhouette_fraction(np.where(obs[i][:, None], det[i], np.nan), masks[i], intr)
        lr.append(left_right_consistent(kp[i], act))
    lengths = {str(k): float(v) for k, v in zip(a["segment_names"], a["segment_lengths_m"])}
    if body == "upper":
        lengths = {k: v for k, v in lengths.items() if k not in ("thigh_m", "shin_m", "hip_width_m")}
    if ov is not None:
        uv = project(kp[0], intr)
        for i, j in _EDGES:
            if act[i] and act[j] and np.isfinite(uv[[i, j]]).all():
                cv2.line(ov, tuple(int(x) for x in np.round(uv[i])), tuple(int(x) for x in np.round(uv[j])),
                         (0, 200, 255), 2, cv2.LINE_AA)
        for k in np.flatnonzero(act):
            if np.isfinite(uv[k]).all():
                cv2.circle(ov, tuple(int(x) for x in np.round(uv[k])), 5, (0, 140, 255) if obs[0, k] else (0, 0, 255),
                           -1 if obs[0, k] else 1, cv2.LINE_AA)
        cv2.putText(ov, f"{Path(clip_dir).name} {method}: model orange (filled: observed, ring: predicted)",
                    (8, ov.shape[0] - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return RealFrameResult(Path(clip_dir).name, method, kp, obs, det, np.asarray(a["pose_valid"], bool), lengths,
                           inside_m, inside_d, tuple(lr), tuple(segment_length_violations(lengths)), ov)


def real_frame_report(data_dir: Path, png_dir: Path, methods=("fused", "features", "lpicp", "icp")) -> str:
    """Track every clip under ``data_dir`` with each method; write ``png_dir/<clip>.png`` (the first
    method's overlay of each clip's first frame); return the markdown table of the checks."""
    import cv2

    clips = sorted(p for p in Path(data_dir).iterdir() if (p / "camera.json").is_file())
    if not clips:
        from .errors import ClipFormatError

        raise ClipFormatError(f"{data_dir} holds no clip folders (camera.json + frames/)")
    png_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for c in clips:
        for mi, m in enumerate(methods):
            r = track_real_clip(c, m, overlay=mi == 0)
            if r.overlay is not None:
                cv2.imwrite(str(png_dir / f"{c.name}.png"), r.overlay)
            seen = r.observed[0]
            rows.append((c.name, m, bool(r.pose_valid.all()), int(seen.sum()), int(r.inside_model[0].sum()),
                         int(r.inside_detected[0].sum()), r.left_right[0], "; ".join(r.length_violations) or "ok"))
    lines = [
        "# Real Kinect v1 frames: what can be checked without ground truth",
        "",
        "Reproduce: `.venv/dev/bin/python tools/real_frames.py` (writes this page and `docs/real_frames/*.png`).",
        "",
        "Data: the 12 real Kinect v1 frames of a person in `../shared/data/sensors/kinect_v1_people/` (Skeltrack's",
        "test captures, upper body at 0.9-2 m, background removed by the recorder; no ground truth). Each frame is",
        "a one-frame clip tracked by `depth-mocap track` in full-body mode. Columns: a pose was reported;",
        "key-points the detector observed (of 14: the legs are out of the image); model key-points (of those the",
        "model has) and observed detections that project onto the silhouette dilated by 6 cm; the subject's left",
        "shoulder / hip to the image's right of the right ones (subjects face the camera, images not mirrored);",
        "model segment lengths within the bounds of statures 1.0-2.1 m (+-25 %).",
        "",
        "| frame | method | pose | observed | model on silhouette | detections on silhouette | left/right | segment lengths |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, m, ok, seen, im, idet, lr, seg in rows:
        lines.append(f"| {name} | {m} | {'yes' if ok else 'NO'} | {seen} | {im}/14 | {idet}/{seen} | "
                     f"{'-' if lr is None else ('ok' if lr else 'SWAPPED')} | {seg} |")
    lines += ["", "Overlays (fused; detector labels in colour, model skeleton in orange):", ""]
    lines += [f"![{c.name}](real_frames/{c.name}.png)" for c in clips]
    return "\n".join(lines) + "\n"
