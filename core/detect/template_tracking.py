"""The head-neck-trunk template's stage of the detector (thesis Sec. 3.2.3) from frame to frame: the
template fitted on the subject's closed mask with the looped arms' refit (:mod:`.loops`), last
frame's configuration carried into this frame's crop (moved on at its image velocity in fast motion),
the image angle of "up" at the subject, and the trunk's lean out of the image plane that
foreshortens it.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from .crop_geometry import _band_window, _open_grid
from .grid import WorkGrid
from .loops import find_loops, head_on_loop, head_under_loop, template_mask
from .robust import median
from .segment import Segmentation
from .template_model import HNTTemplate
from .template_search import fit_template

__all__ = ["TEMPLATE_MIN_SPEED_M_S", "TEMPLATE_MAX_STEP_M", "TEMPLATE_VELOCITY_MAX_GAP_S", "TEMPLATE_RESTART_AFTER",
           "FORE_GAIN", "FORE_MAX_STEP", "FORE_MIN", "TEMPLATE_POOR_FRACTION", "fit_frame_template",
           "template_to_crop", "template_to_full", "up_angle_at", "trunk_fore"]

#: the template's position is predicted at constant velocity when it moves faster than this in
#: the image plane (m/s at the subject's depth), at most TEMPLATE_MAX_STEP_M ahead of the last
#: frame's: the local hypotheses (3 cm steps) and the temporal prior around the last position
#: cannot follow a jump. Slower, the prediction only amplifies the template's own jitter: with
#: every motion predicted the accuracy matrix lost 0.5 points of found key-points and 1 mm of
#: median; from 0.8 m/s on it gained 0.1 points and 0.3 mm, and the jumps of CMU 01_01 (the
#: Kinect v2 clip) stopped losing the trunk (head, waist and shoulders 15-40 cm off for 25 frames)
TEMPLATE_MIN_SPEED_M_S, TEMPLATE_MAX_STEP_M = 0.8, 0.10
#: frames further apart than this (s) neither measure the template's velocity nor predict by it
TEMPLATE_VELOCITY_MAX_GAP_S = 0.2
#: template fits in a row below 0.35 of the acceptance log-likelihood after which the template is
#: detected afresh, without the last frame's configuration and its prior. Measured on the held-out
#: CMU takes (benchmarks/accuracy_takes.py, frames with the waist over 12 cm off): 02_09 55 -> 2,
#: 02_06 106 -> 58, but 02_10 36 -> 45 and 02_07 19 -> 35; the accuracy matrix and the named
#: scenarios unchanged but for crossing legs (rate 82.6 -> 82.4 %, focus 53.2 -> 55.0 %)
TEMPLATE_RESTART_AFTER = 3
#: the trunk's foreshortening (cosine of its lean out of the image plane) follows each frame's
#: estimate by this gain, at most this step a frame, and never below this
FORE_GAIN, FORE_MAX_STEP, FORE_MIN = 0.3, 0.05, 0.3
#: a template fit whose log posterior is below this fraction of the acceptance threshold (Eq. 3.14)
#: is poor: it counts towards TEMPLATE_RESTART_AFTER, and the frame's diagnostics say
#: ``template_poor`` (the dense tracker then labels the points without the detection)
TEMPLATE_POOR_FRACTION = 0.35


def fit_frame_template(mask: np.ndarray, s: float, body, up_angle: float, prev: np.ndarray | None, measured: bool,
                       accept_logp: float, rng: np.random.Generator, fore: float, detect: bool, index: int):
    """The frame's template (:func:`.template_search.fit_template`) on ``mask`` (the subject's crop,
    (h, w) bool) with its ragged edges and sensor holes closed; ``prev``: last frame's configuration
    in this crop (or None); ``s`` grid px per metre; ``detect``: also the detection hypotheses.
    When the head is caught on looped arms over it, it is fitted again without them (module loops).
    Returns (template or None, the closed mask, the loops, whether the refit was taken)."""
    mask_t = cv2.morphologyEx(mask.view(np.uint8), cv2.MORPH_CLOSE,
                              cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))).view(bool)  # 0 / 1 bytes
    # looped arms (Sec. 3.2.7, module loops): the holes of the silhouette and the arm strips
    # around them
    loops = find_loops(mask_t, s, body.upper_arm_r_m, up_angle)
    tp = fit_template(mask_t, body, s, up_angle, prev, measured, accept_logp, rng, fore=fore, detect=detect)
    caught = head_on_loop(loops, tp.head_centre, up_angle) if tp is not None and loops else None
    refitted = False
    if caught:
        # the head caught on the arms over it: fitted again without them (module loops); from
        # the detection hypotheses alone when it sits on the hands above the hole (the tracked
        # configuration is the trap there: its temporal prior held the refit on the hands),
        # else from the tracked one; its own random draws: a refit, kept or not, leaves the
        # tracking's sequence alone
        refit = fit_template(template_mask(mask_t, loops, up_angle), body, s, up_angle,
                             None if caught == "above" else prev, measured, accept_logp,
                             np.random.default_rng(index), fore=fore)
        if refit is not None and head_under_loop(loops, refit.head_centre, refit.head_radius, up_angle):
            tp = refit
            refitted = True
    return tp, mask_t, loops, refitted


def template_to_crop(tpl_full: np.ndarray | None, tpl_time: float, tpl_vel: np.ndarray, person_z: float | None,
                     fx: float, grid: WorkGrid, off: np.ndarray, time_s: float | None = None) -> np.ndarray | None:
    """Last frame's template parameters ``tpl_full`` (full-image pixels, fitted at ``tpl_time`` s,
    image velocity ``tpl_vel`` full px / s) in this frame's crop (grid px, crop offset ``off``), or
    None. With ``time_s`` its position moves on at its image velocity when that is over
    TEMPLATE_MIN_SPEED_M_S at the subject's depth ``person_z`` (m; 3 m when None; ``fx`` the
    camera's focal length, px): a constant-velocity prediction, at most TEMPLATE_MAX_STEP_M ahead."""
    if tpl_full is None:
        return None
    p = tpl_full.copy()
    dt = -1.0 if time_s is None else time_s - tpl_time
    if 0.0 < dt <= TEMPLATE_VELOCITY_MAX_GAP_S:
        px_per_m = fx / max(float(person_z) if person_z is not None else 3.0, 0.3)
        step = tpl_vel * dt
        n = math.hypot(float(step[0]), float(step[1]))
        if n > TEMPLATE_MIN_SPEED_M_S * px_per_m * dt:
            p[0:2] += step * min(1.0, TEMPLATE_MAX_STEP_M * px_per_m / n)
    k = grid.k
    p[0:2] = grid.to_grid_px(p[0:2]) - off
    p[[3, 4, 6, 7, 9]] /= k
    return p


def template_to_full(grid: WorkGrid, off: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Template parameters of the crop (grid px, crop offset ``off``) in full-image pixels."""
    p = np.array(params, dtype=np.float64)
    p[0:2] = grid.to_full_px(p[0:2] + off)
    p[[3, 4, 6, 7, 9]] *= grid.k
    return p


def up_angle_at(grid: WorkGrid, seg: Segmentation) -> float:
    """Image angle of "up" at the subject (0 = towards -v) from the floor normal."""
    if seg.floor is None:
        return 0.0
    c = seg.centroid_cam_m
    a = grid.project(c)
    b = grid.project(c + 0.3 * seg.floor.up_cam)
    d = b - a
    if not np.isfinite(d).all() or np.hypot(*d) < 1e-6:
        return 0.0
    return float(math.atan2(d[0], -d[1]))


def trunk_fore(z: np.ndarray, mask: np.ndarray, tp: HNTTemplate, s: float) -> float | None:
    """Cosine of the trunk's lean out of the image plane: the depth slope along the trunk axis of
    the upper trunk's surface (per row across the axis the farthest central depth: arms in front
    are nearer and drop out), by a robust line fit."""
    hT = tp.params[4]
    # on the window holding the band's parallelogram (the same per-pixel values, raster order)
    rows_w, cols_w = _band_window(tp.shoulder_mid, tp.axis, tp.side, 0.08 * hT, 0.65 * hT, 0.35 * tp.params[3],
                                  mask.shape)
    vv, uu = _open_grid(mask.shape)
    rel_u, rel_v = uu[:, cols_w] - tp.shoulder_mid[0], vv[rows_w] - tp.shoulder_mid[1]
    t = -(rel_u * tp.axis[0] + rel_v * tp.axis[1])
    lat = rel_u * tp.side[0] + rel_v * tp.side[1]
    zw = z[rows_w, cols_w]
    band = mask[rows_w, cols_w] & (zw > 0) & (t > 0.08 * hT) & (t < 0.65 * hT) & (np.abs(lat) < 0.35 * tp.params[3])
    tb = np.rint(t[band]).astype(np.int64)
    if tb.size < 12:
        return None
    tb -= tb.min()
    zmax = np.full(tb.max() + 1, -np.inf)
    np.maximum.at(zmax, tb, zw[band].astype(np.float64))
    rows = np.nonzero(np.isfinite(zmax))[0]
    if rows.size < 4:
        return None
    zr = zmax[rows]
    A = np.empty((rows.size, 2))  # columns 1, row (as np.stack of them)
    A[:, 0] = 1.0
    A[:, 1] = rows
    keep = np.ones(rows.size, bool)
    for _ in range(2):
        coef = np.linalg.lstsq(A[keep], zr[keep], rcond=None)[0]
        r = zr - A @ coef
        keep = np.abs(r) < max(0.03, 2.5 * 1.4826 * median(np.abs(r)))
        if np.count_nonzero(keep) < 4:
            return None
    tan = float(coef[1] * s)
    return 1.0 / math.sqrt(1.0 + min(tan * tan, 8.0))
