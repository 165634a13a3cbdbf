"""The trunk's key-points (thesis Sec. 3.2.3-3.2.5, Table 6.1): shoulders, waist and hips from the
head-neck-trunk template and the trunk's surface depth, and the head's centre from its own pixels.

Image positions are grid-crop pixels (:mod:`.grid`), 3D points camera-frame metres.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..keypoints import KEYPOINT_NAMES
from .body import STATURE_RATIOS, BodyCalibration
from .crop_geometry import _disc_window, _open_grid
from .grid import WorkGrid, pixels_of
from .robust import median, percentile
from .template_model import HNTTemplate
from .trunk_surface import TrunkModel

__all__ = ["TrunkJoints", "trunk_joints", "head_keypoint", "waist_from_head", "hips_from_waist", "cam_point"]

N_KP = len(KEYPOINT_NAMES)
_HEAD, _WAIST, _LSH, _RSH, _LHIP, _RHIP = 0, 1, 2, 3, 8, 9


def cam_point(grid: WorkGrid, uv_grid: np.ndarray, z: float) -> np.ndarray:
    """The camera-frame point (3,) at depth ``z`` (m) on the ray of the grid pixel ``uv_grid`` (2,)."""
    r = grid.ray(np.asarray(uv_grid, np.float64))
    return r * z


@dataclass(frozen=True, eq=False)
class TrunkJoints:
    """The frame's key-points so far (filled in by the later stages): points (14, 3) camera metres
    (NaN = none), observed (14,) bool, sources (14,) list of str; the trunk's source ("tpose",
    "skeleton" or "fit"); yaw_cos: the cosine of the trunk's turn about its axis; the shoulders' and
    hips' image positions (2,) each, grid-crop px."""

    points: np.ndarray
    observed: np.ndarray
    sources: list
    trunk_src: str
    yaw_cos: float
    lsh: np.ndarray
    rsh: np.ndarray
    lhip: np.ndarray
    rhip: np.ndarray


def trunk_joints(grid: WorkGrid, off: np.ndarray, mask: np.ndarray, tp: HNTTemplate, model: TrunkModel,
                 body: BodyCalibration, s: float, trunk_src: str, calibrated: bool, upper_only: bool) -> TrunkJoints:
    """Shoulders, waist and hips (:class:`TrunkJoints`): in the image from the template (the
    shoulder and hip widths foreshortened by the trunk's turn, from the front surface's depth slope
    across the body), in depth the trunk surface's plus the body's half depth there; no hips with
    ``upper_only``. off: the crop's offset in the grid (px); s: grid px per metre."""
    points = np.full((N_KP, 3), np.nan)
    observed = np.zeros(N_KP, bool)
    sources = ["none"] * N_KP
    # the trunk's turn about its axis (the front surface's depth slope across the body): the
    # shoulder and hip widths are foreshortened in the image by its cosine
    lat_slope = float((model.coef[1] * tp.side[0] + model.coef[2] * tp.side[1]) * s)
    yaw_cos = 1.0 / math.sqrt(1.0 + min(lat_slope * lat_slope, 10.0))
    lsh, rsh = tp.shoulders(yaw_cos)
    waist_uv = waist_from_head(mask, tp, body, s, calibrated)
    lhip, rhip = hips_from_waist(tp, waist_uv, body, s, yaw_cos)
    uv_root = {_LSH: lsh, _RSH: rsh, _WAIST: waist_uv, _LHIP: lhip, _RHIP: rhip}
    for j, uv in uv_root.items():
        hd = body.shoulder_depth_m if j in (_LSH, _RSH) else (body.waist_depth_m if j == _WAIST else body.hip_depth_m)
        zc = float(model.depth(np.array(uv[0]), np.array(uv[1]), lateral=False)) + hd
        if upper_only and j in (_LHIP, _RHIP):
            continue
        points[j] = cam_point(grid, uv + off, zc)
        observed[j] = True
        sources[j] = trunk_src
    return TrunkJoints(points, observed, sources, trunk_src, yaw_cos, lsh, rsh, lhip, rhip)


def waist_from_head(mask: np.ndarray, tp: HNTTemplate, body: BodyCalibration, s: float, calibrated: bool
                    ) -> np.ndarray:
    """The waist key-point (pelvis centre) hung from the top of the head: (1 - 0.585) of the
    stature below it along the trunk axis, foreshortened by the trunk's lean [92]. The top of
    the head is the highest foreground pixel within the head's width near the head template.
    Once the body is calibrated, the mean of this and the calibrated trunk length below the
    shoulder line; without a head top, the latter alone."""
    hc, r = tp.head_centre, tp.head_radius
    ah = hc - tp.neck_top
    n = float(np.hypot(*ah))
    if n < 1e-9:
        return tp.waist_joint
    ah = ah / n
    y0, y1 = int(max(0, hc[1] - 2.5 * r)), int(min(mask.shape[0], hc[1] + 2.5 * r + 1))
    x0, x1 = int(max(0, hc[0] - 2.5 * r)), int(min(mask.shape[1], hc[0] + 2.5 * r + 1))
    vv, uu = pixels_of(mask[y0:y1, x0:x1])
    du, dv = uu + x0 - hc[0], vv + y0 - hc[1]
    along = du * ah[0] + dv * ah[1]
    lat = du * ah[1] - dv * ah[0]
    sel = (np.abs(lat) <= 0.8 * r) & (along > -0.5 * r) & (along < 2.0 * r)
    if np.count_nonzero(sel) < 4:
        return tp.waist_joint
    top_uv = hc + ah * (float(percentile(along[sel], 97)) + 0.5)
    drop = (1.0 - STATURE_RATIOS["waist_h"]) * body.height_m * s * tp.fore
    from_head = top_uv - tp.axis * drop
    if not calibrated:
        return from_head
    # calibrated: both are measured; their mean halves the head's nodding and the shoulders' shrug
    return 0.5 * (from_head + tp.waist_joint)


def hips_from_waist(tp: HNTTemplate, waist_uv: np.ndarray, body: BodyCalibration, s: float,
                    yaw_cos: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(left, right) hip joints (2,) each, grid-crop px: the calibrated waist-to-hip drop below the
    waist key-point along the waist axis, half the hip width (foreshortened by ``yaw_cos``) to each side."""
    aw = tp.waist_axis
    sw = np.array([-aw[1], aw[0]])
    base = waist_uv - aw * (body.waist_to_hip_m * s * tp.fore)
    half = 0.5 * body.hip_width_m * s * yaw_cos
    return base + tp.facing * sw * half, base - tp.facing * sw * half


def head_keypoint(tj: TrunkJoints, grid: WorkGrid, off: np.ndarray, mask: np.ndarray, z: np.ndarray,
                  front: np.ndarray, labels: dict, tp: HNTTemplate, model: TrunkModel, body: BodyCalibration,
                  s: float, z_head: float) -> None:
    """The head key-point into ``tj`` (observed): the centre of the head's own pixels (near the head
    template, in none of the limbs' ``labels`` nor in ``front`` of the trunk), else, when an arm
    covers it, the template's head centre at the head pixels' depth ``z_head`` (NaN: the trunk
    surface's). z: the crop's depth (m)."""
    # head (Table 6.1 hd): the head's own pixels; its centre lies half a head height below the
    # top of the head along the head axis; depth = median of the pixels + the head's half depth
    hc = tp.head_centre
    ah = hc - tp.neck_top
    ah = ah / max(np.hypot(*ah), 1e-9)
    rad = 1.6 * tp.head_radius
    # on the window holding the disc of radius rad about hc (a pixel more each way): the same
    # per-pixel values as on the whole crop, in the same raster order
    win = _disc_window(hc, rad, mask.shape)
    vv, uu = _open_grid(mask.shape)
    uw, vw, zw = uu[:, win[1]], vv[win[0]], z[win]
    near_head = ((uw - hc[0]) ** 2 + (vw - hc[1]) ** 2 <= rad * rad) & mask[win] & (zw > 0) & ~front[win]
    for lm in labels.values():
        near_head &= ~lm[win]
    lat = (uw - hc[0]) * ah[1] - (vw - hc[1]) * ah[0]
    along = (uw - hc[0]) * ah[0] + (vw - hc[1]) * ah[1]
    head_px = near_head & (np.abs(lat) <= 0.8 * tp.head_radius) & (along > -0.5 * tp.head_radius)
    if np.count_nonzero(head_px) >= 4:
        top = float(percentile(along[head_px], 97)) + 0.5
        centre_uv = hc + ah * (top - body.head_half_height_m * s)
        core_px = head_px & (np.abs(along - (top - body.head_half_height_m * s)) <= 0.6 * body.head_half_height_m * s)
        zsel = zw[core_px] if np.count_nonzero(core_px) >= 3 else zw[head_px]
        zh = float(median(zsel)) + 0.8 * body.head_half_depth_m
        tj.points[_HEAD] = cam_point(grid, centre_uv + off, zh)
        tj.observed[_HEAD] = True
        tj.sources[_HEAD] = tj.trunk_src
    else:  # the head is covered (an arm in front): its template and the trunk's depth
        z_front = float(model.depth(np.array(hc[0]), np.array(hc[1]), lateral=False))
        zh = (z_head if math.isfinite(z_head) else z_front) \
            + body.head_half_depth_m
        tj.points[_HEAD] = cam_point(grid, hc + off, zh)
        tj.observed[_HEAD] = True
        tj.sources[_HEAD] = "fit"
