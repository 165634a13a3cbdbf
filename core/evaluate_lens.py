"""What undistortion gains: key-point errors by angle off the optical axis, with and without it.

:func:`lens_errors` tracks one simulated clip rendered through a lens (detection only, the
detector's key-points) twice, undistorted (:func:`core.clip.undistort_clip`) and on the pinhole
model as recorded, and returns per key-point errors against the ground truth with each key-point's
angle off the optical axis and its *geometric* displacement: ``z |(x, y) - distort(x, y)|``, how
far a pinhole back-projection of its distorted pixel lies from it (the error not undistorting
causes by itself). :func:`lens_table` bins them over seeds (``tools/distortion.py``,
``docs/distortion.md``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lens import LensDistortion

__all__ = ["LensErrors", "lens_errors", "lens_table", "ANGLE_BINS_DEG"]

#: off-axis angle bins (degrees) of :func:`lens_table`
ANGLE_BINS_DEG = (0.0, 15.0, 25.0, 35.0, 90.0)


@dataclass(frozen=True, eq=False)
class LensErrors:
    """Per key-point (N, 14) arrays of one clip: ``theta_deg`` angle off the optical axis,
    ``geometric_m`` displacement a pinhole back-projection causes, ``truth_visible``; per mode
    ("undistorted", "pinhole"): ``error_m`` 3D error (NaN where not found) and ``found``."""

    theta_deg: np.ndarray
    geometric_m: np.ndarray
    truth_visible: np.ndarray
    error_m: dict
    found: dict


def lens_errors(clip, result, lens: LensDistortion, skip_frames: int = 0, detect_config=None) -> LensErrors:
    """Track ``clip`` (simulated with ``lens``; ``result`` its SimulationResult) with and without
    undistortion; frames before ``skip_frames`` (the T-pose) are left out of ``truth_visible``."""
    from .clip import undistort_clip
    from .detect import DetectConfig, track_clip
    from .progress import drain

    gt = np.asarray(result.keypoints_cam_m, dtype=np.float64)
    gv = np.asarray(result.keypoints_visible, dtype=bool).copy()
    gv[:skip_frames] = False
    x, y = gt[..., 0] / gt[..., 2], gt[..., 1] / gt[..., 2]
    xd, yd = lens.distort(x, y)
    geo = gt[..., 2] * np.hypot(x - xd, y - yd)
    theta = np.degrees(np.arctan(np.hypot(x, y)))
    errs, found = {}, {}
    for mode, on in (("undistorted", True), ("pinhole", False)):
        c, report = undistort_clip(clip, on)
        assert report.applied == on, report.reason
        track = drain(track_clip(c, DetectConfig() if detect_config is None else detect_config))
        e = np.linalg.norm(track.points() - gt, axis=-1)
        ok = track.visible() & np.isfinite(e)
        errs[mode] = np.where(ok, e, np.nan)
        found[mode] = ok
    return LensErrors(theta, geo, gv, errs, found)


def lens_table(runs: list[LensErrors], bins=ANGLE_BINS_DEG) -> list[dict]:
    """Rows per angle bin over all ``runs``: key-points, median geometric displacement, and per mode
    the median / 90th percentile error of the found ones and the share found (metres, fractions)."""
    rows = []
    for a, b in zip(bins[:-1], bins[1:]):
        row = {"bin_deg": (a, b), "n": 0}
        sel = [r.truth_visible & (r.theta_deg >= a) & (r.theta_deg < b) for r in runs]
        n = int(sum(s.sum() for s in sel))
        if n == 0:
            continue
        row["n"] = n
        row["geometric_median_m"] = float(np.median(np.concatenate([r.geometric_m[s] for r, s in zip(runs, sel)])))
        for mode in ("undistorted", "pinhole"):
            e = np.concatenate([r.error_m[mode][s & r.found[mode]] for r, s in zip(runs, sel)])
            f = sum(int((s & r.found[mode]).sum()) for r, s in zip(runs, sel))
            row[f"{mode}_median_m"] = float(np.median(e)) if e.size else float("nan")
            row[f"{mode}_p90_m"] = float(np.percentile(e, 90)) if e.size else float("nan")
            row[f"{mode}_found"] = f / n
        rows.append(row)
    return rows
