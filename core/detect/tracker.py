"""The key-point detector and tracker: thesis Fig. 3.1, steps 2-11, frame by frame.

:class:`KeypointDetector` keeps the state between frames (floor plane, the subject's position,
the HNT configuration, each limb's configuration, depth histogram and occlusion state, the body
calibration, key-point histories) and turns one depth frame into a
:class:`~depth_mocap.core.keypoints.FrameKeypoints`. :func:`track_clip` runs it over a clip.

Per frame: segmentation (Sec. 3.2.2) -> HNT template (Sec. 3.2.3) -> skeleton analysis and the
non-occluded-configuration / T-pose test (Sec. 3.2.4-3.2.5; a T-pose or any non-occluded frame
also calibrates the body dimensions and (re-)initialises the limbs) -> otherwise upper / lower body
separation, open-arm regions, depth slicing and two-slice Bayesian labeling with occlusion states
(Sec. 3.2.6-3.2.7) -> per-limb fit (Eq. 3.24-3.25) -> 3D key-points (:mod:`.keypoint_output`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..camera import Intrinsics
from ..errors import ClipFormatError, ConfigError
from ..keypoints import KEYPOINT_NAMES, FrameKeypoints, KeypointTrack
from ..progress import Progress
from .accel import compiled
from .body import STATURE_RATIOS, BodyCalibration
from .calibrate import combine, head_top_height, measure_frame
from .config import DetectConfig
from .keypoint_output import SOURCE_CONFIDENCE, KeypointHistory, border_cut, evidence_factor
from .grid import WorkGrid, pixels_of, reduce_factor, sanitize_depth, sanitize_depth_sampled
from .loops import arm_regions, find_loops, head_on_loop, head_under_loop, template_mask, wrist_at_contact
from .limbs import (LIMB_KEYPOINTS, LIMBS, LimbPrediction, TrunkModel, capsule_distances, depth_histogram, depth_slices,
                    fit_limbs, front_depth_slope, label_limbs, trunk_depth_model)
from .robust import median, percentile
from .segment import _UP_GUESS, FloorPlane, Segmentation, SubjectGate, ground_distance, segment_person
from .skeleton import SkeletonAnalysis, analyse_skeleton
from .template_model import HNTTemplate
from .template_search import fit_template

__all__ = ["KeypointDetector", "track_clip", "STAGES"]

#: Several people (docs/multi_person.md). Until a subject is established, ``DetectConfig.subject``
#: picks among the person candidates whenever there is no prior (the first frame with a person, or
#: after ``lost_after_s`` without one); the subject is established on the first frame whose person
#: passes the head-neck-trunk template test (config not "lost"). From then on it is followed as
#: the same person (every distance here across the floor, segment.ground_distance, so the pieces of
#: one body a person in front cuts apart count as one place): a candidate is never taken when its
#: centroid lies beyond
#: SUBJECT_GATE_M + SUBJECT_GATE_SPEED_M_S * (time since the subject was last seen) of the
#: subject's last centroid, nor when it continues another person's track (within
#: OTHER_GATE_M + SUBJECT_GATE_SPEED_M_S * (time since that person was seen) of one, and nearer to
#: it than to the subject). Other people are every candidate at least OTHER_MIN_SEPARATION_M from
#: the subject (pieces of the subject's own body a person in front cuts off lie nearer), kept
#: OTHER_FORGET_S after they were last seen. After a loss the subject is re-acquired by its last
#: centroid (4 per metre off the score) and its last top above the floor (3 per metre), inside
#: the gate, never by the first-frame rule.
SUBJECT_GATE_M, SUBJECT_GATE_SPEED_M_S = 0.5, 1.5
OTHER_GATE_M, OTHER_MIN_SEPARATION_M, OTHER_FORGET_S = 0.35, 0.6, 2.0

#: timed stages (``diagnostics["timing_s"]``)
STAGES = ("segment", "template", "skeleton", "occlusion", "export")
N_KP = len(KEYPOINT_NAMES)
_HEAD, _WAIST, _LSH, _RSH, _LHIP, _RHIP = 0, 1, 2, 3, 8, 9
_ARMS = ("left_arm", "right_arm")
#: how far beyond half the calibrated chest width an arm alongside the trunk starts (m; :meth:`_side_strips`)
_STRIP_MARGIN_M = 0.015
#: the hands' zone below the crotch line (:meth:`_hands_below_crotch`): how far beyond half the
#: calibrated pelvis width it starts, how far past a hand's length below the line it reaches, and
#: how far clear of both legs' predicted capsules its pixels lie (m)
_HAND_ZONE_LAT_M, _HAND_ZONE_BELOW_M, _HAND_ZONE_CLEAR_M = 0.02, 0.05, 0.03
_LEGS = ("left_leg", "right_leg")


@dataclass
class _LimbState:
    """Last frame's configuration of one limb (camera metres)."""

    chain_cam: np.ndarray | None = None   # (4, 3) root, middle, end, tip
    visible: bool = False                 # O^{t-1} = 0
    hist: np.ndarray | None = None        # depth histogram relative to the root (Eq. 3.17)
    last_seen_s: float = -math.inf


@dataclass
class _Calibrator:
    """Measurements collected from calibration frames (median over frames)."""

    frames: list
    n_tpose: int = 0
    n_open: int = 0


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


def _disc_window(centre: np.ndarray, radius: float, shape: tuple[int, int]) -> tuple[slice, slice]:
    """(rows, columns) slices of an (h, w) image holding every pixel within ``radius`` (px) of
    ``centre`` ((2,) u, v), with a pixel to spare each way; the whole image when they are not finite."""
    h, w = shape
    cu, cv_, r = float(centre[0]), float(centre[1]), float(radius)
    if not (math.isfinite(cu) and math.isfinite(cv_) and math.isfinite(r)):
        return slice(0, h), slice(0, w)
    r = abs(r)
    v0, v1 = min(max(math.floor(cv_ - r) - 1, 0), h), min(max(math.ceil(cv_ + r) + 2, 0), h)
    u0, u1 = min(max(math.floor(cu - r) - 1, 0), w), min(max(math.ceil(cu + r) + 2, 0), w)
    return slice(v0, max(v0, v1)), slice(u0, max(u0, u1))


def _open_grid(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``np.ogrid[0:h, 0:w]`` (rows (h, 1), columns (1, w), intp) without its index-trick overhead."""
    h, w = shape
    return np.arange(h, dtype=np.intp)[:, None], np.arange(w, dtype=np.intp)[None, :]


def line_maps(shape: tuple[int, int], points: np.ndarray, dirs: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """Signed offsets of every pixel of an (h, w) crop along directions (grid px): map ``k`` is
    ``scales[k] * ((u - points[k, 0]) * dirs[k, 0] + (v - points[k, 1]) * dirs[k, 1])`` (u the
    column, v the row), (k, h, w) float64. With a unit normal of a line it is the pixel's signed
    distance to that line (the crotch line, the trunk axis, the hip midline of Sec. 3.2.6-3.2.7);
    scales of +-1 give either side. The kernel writes all maps in one pass with the same products
    and sums as the broadcast array form."""
    kern = compiled(_line_maps_loop)
    if kern is not None:
        return kern(shape[0], shape[1], np.ascontiguousarray(points, np.float64), np.ascontiguousarray(dirs, np.float64),
                    np.ascontiguousarray(scales, np.float64))
    vv, uu = _open_grid(shape)
    out = np.empty((len(scales),) + tuple(shape))
    for k in range(len(scales)):
        np.multiply(scales[k], (uu - points[k, 0]) * dirs[k, 0] + (vv - points[k, 1]) * dirs[k, 1], out=out[k])
    return out


def _line_maps_loop(h, w, points, dirs, scales):
    """numba kernel of :func:`line_maps`: per pixel and map the column and row terms, their sum and
    its scaling, in the array form's order."""
    m = scales.shape[0]
    out = np.empty((m, h, w))
    for k in range(m):
        p0, p1, d0, d1, sc = points[k, 0], points[k, 1], dirs[k, 0], dirs[k, 1], scales[k]
        for v in range(h):
            row = (v - p1) * d1
            for u in range(w):
                out[k, v, u] = sc * ((u - p0) * d0 + row)
    return out


def _band_window(origin: np.ndarray, axis: np.ndarray, side: np.ndarray, t_lo: float, t_hi: float, half: float,
                 shape: tuple[int, int]) -> tuple[slice, slice]:
    """(rows, columns) slices of an (h, w) image holding every pixel whose offset ``r`` from
    ``origin`` has ``t_lo < -r . axis < t_hi`` and ``|r . side| < half`` (the corners of that
    parallelogram, two pixels to spare each way); the whole image when it is degenerate or not finite."""
    h, w = shape
    a0, a1, s0, s1 = float(axis[0]), float(axis[1]), float(side[0]), float(side[1])
    det = s0 * a1 - a0 * s1  # of (t, lat) = ((-a0, -a1), (s0, s1)) r
    vals = (a0, a1, s0, s1, det, float(t_lo), float(t_hi), float(half), float(origin[0]), float(origin[1]))
    if not all(math.isfinite(x) for x in vals) or abs(det) < 1e-6:
        return slice(0, h), slice(0, w)
    us_, vs_ = [], []
    for tt in (float(t_lo), float(t_hi)):
        for ll in (-float(half), float(half)):
            us_.append((s1 * tt + a1 * ll) / det)
            vs_.append((-s0 * tt - a0 * ll) / det)
    cu, cv_ = float(origin[0]), float(origin[1])
    u0, u1 = min(max(math.floor(cu + min(us_)) - 2, 0), w), min(max(math.ceil(cu + max(us_)) + 3, 0), w)
    v0, v1 = min(max(math.floor(cv_ + min(vs_)) - 2, 0), h), min(max(math.ceil(cv_ + max(vs_)) + 3, 0), h)
    return slice(v0, max(v0, v1)), slice(u0, max(u0, u1))


def _quarter_points(n: int) -> list[int]:
    """``np.linspace(0, n - 1, 4).round().astype(int)`` as a list (the same products, rounded half
    to even as np.round does)."""
    step = (n - 1) / 3
    return [0, round(step), round(2 * step), n - 1]


class KeypointDetector:
    """Frame-by-frame key-point detection and tracking (module notes).

    intrinsics: the depth camera; config: :class:`DetectConfig`. Call :meth:`process` on the
    frames in order; :attr:`calibration` holds the body dimensions once measured; :meth:`overlay`
    draws the last frame's analysis.
    """

    def __init__(self, intrinsics: Intrinsics, config: DetectConfig | None = None) -> None:
        if not isinstance(intrinsics, Intrinsics):
            raise ConfigError(f"intrinsics must be a core.camera.Intrinsics, got {type(intrinsics).__name__}")
        cfg = DetectConfig() if config is None else config
        if not isinstance(cfg, DetectConfig):
            raise ConfigError(f"config must be a DetectConfig, got {type(cfg).__name__}")
        self.intrinsics = intrinsics
        self.config = cfg
        # segment_person's choose rule and pick pixel (full-image pixels; mapped to the grid per
        # frame) from DetectConfig.subject, parsed once
        mode, uv = cfg.subject_pick
        self._choose = ("pixel", np.asarray(uv, np.float64)) if uv is not None else (mode, None)
        self.calibration: BodyCalibration | None = None
        self._rng = np.random.default_rng(0)
        self.reset()

    # -- state ----------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the subject (tracking restarts; the floor and the calibration are kept)."""
        self._floor: FloorPlane | None = getattr(self, "_floor", None)
        self._person_c: np.ndarray | None = None
        self._roi: tuple[int, int, int, int] | None = None
        self._k: int | None = None
        self._tpl_full: np.ndarray | None = None  # template params in full-image pixels (abs alpha)
        self._tpl_time = -math.inf  # when _tpl_full was fitted (s)
        self._tpl_vel = np.zeros(2)  # its image velocity (full px / s), for the next frame's prediction
        self._limbs = {k: _LimbState() for k in LIMBS}
        self._hist = KeypointHistory()
        self._last_person_s = -math.inf
        self._subject: dict | None = None  # once established: {"c": centroid, "top": m, "t": s}
        self._others: list[tuple[np.ndarray, float]] = []  # other people: (centroid, last seen s)
        self._stature_guess: float | None = None
        self._heights: list = []
        self._fore = 1.0
        self._steady = 0
        self._poor = 0  # template fits in a row below 0.35 of the acceptance log-likelihood
        self._last_config = ""
        self._n_frames = getattr(self, "_n_frames", 0)
        self._axis_cache: np.ndarray | None = None
        if not hasattr(self, "_cal"):
            self._cal = _Calibrator([])
        self._last: dict = {}

    def last_segmentation(self):
        """``(grid, segmentation)`` of the last processed frame: the working grid (``grid.WorkGrid``:
        depth, ray slopes) and the subject's mask on it (``segment.Segmentation``), or ``(None, None)``
        before the first frame. The dense fitting (``core.fit``) takes the subject's points from here."""
        return self._last.get("grid"), self._last.get("seg")

    def overlay(self) -> np.ndarray:
        """(H, W, 3) uint8 BGR debug image of the last processed frame (:mod:`.overlay`)."""
        from .overlay import draw_overlay

        return draw_overlay(self._last, self.intrinsics)

    def _body(self) -> BodyCalibration:
        if self.calibration is not None:
            return self.calibration
        h = self._stature_guess if self._stature_guess is not None else self.config.default_height_m
        return BodyCalibration.from_height(h)

    # -- the per-frame pipeline --------------------------------------------------------------
    def floor_dict(self) -> dict | None:
        """The last fitted floor plane as ``{"up_cam": [x, y, z], "offset_m": d, "area_m2": a}`` (height
        above the floor of a camera-frame point ``p`` is ``p . up_cam + d``), or None when none was seen."""
        f = getattr(self, "_floor", None)
        if f is None:
            return None
        return {"up_cam": [float(v) for v in f.up_cam], "offset_m": float(f.offset_m), "area_m2": float(f.area_m2)}

    def process(self, depth_m: np.ndarray, time_s: float = 0.0, index: int = 0) -> FrameKeypoints:
        """Key-points of one depth frame (H, W) float metres (0 / NaN = invalid); see module notes."""
        cfg = self.config
        intr = self.intrinsics
        timing = {s: 0.0 for s in STAGES}
        t0 = time.perf_counter()
        arr = np.asarray(depth_m) if depth_m is not None else np.zeros((intr.height, intr.width), np.float32)
        if arr.ndim != 2 or arr.shape != (intr.height, intr.width):
            raise ClipFormatError(
                f"depth frame {index} has shape {arr.shape} but the camera is {intr.width}x{intr.height}; "
                "pass frames of the clip the detector was built for"
            )
        if not np.issubdtype(arr.dtype, np.number):
            raise ClipFormatError(f"depth frame {index} must hold numbers (metres), got dtype {arr.dtype}")
        try:
            time_s = float(time_s)
        except (TypeError, ValueError):
            raise ConfigError(f"time_s must be a number of seconds, got {time_s!r}") from None
        if not math.isfinite(time_s):
            time_s = float(index)
        if self._person_c is None:  # no subject to take the depth from: every 7th valid depth's median
            d, ref = sanitize_depth_sampled(arr, cfg.min_depth_m, cfg.max_depth_m, 7)
            has_depth = ref.size > 0
        else:
            d = sanitize_depth(arr, cfg.min_depth_m, cfg.max_depth_m)
            has_depth = bool((d > 0).any())
        if not has_depth:
            timing["segment"] = time.perf_counter() - t0
            return self._no_person(index, time_s, timing, "no valid depth", None)
        zref = float(self._person_c[2]) if self._person_c is not None else float(median(ref))
        k = reduce_factor(intr, zref, cfg.grid_m)
        if self._k is not None and abs(k - self._k) <= 1:
            kk = cfg.grid_m * 0.5 * (intr.fx + intr.fy) / max(zref, 0.3)
            if abs(kk - self._k) < 0.75:
                k = self._k  # hysteresis: keep the grid while the subject stays near
        # while tracking, only a region of interest around the subject (0.4 m of margin)
        roi = None
        if self._roi is not None and self._k is not None and k == self._k:
            roi = self._roi
        grid = WorkGrid.build(d, intr, k, roi)
        self._n_frames += 1
        refit = self._floor is None or self._n_frames % 30 == 0
        prior, gate = self._subject_prior(time_s)
        choose, pick = self._choose
        seg = segment_person(grid, cfg, self._floor, prior, refit, gate, choose,
                             None if pick is None else grid.to_grid_px(pick))
        if roi is not None and (not seg.found or self._touches_border(seg, grid)):
            grid = WorkGrid.build(d, intr, k)  # the subject left the region: the whole image
            seg = segment_person(grid, cfg, self._floor, prior, refit, gate, choose,
                                 None if pick is None else grid.to_grid_px(pick))
        self._note_others(seg, time_s)
        self._floor = seg.floor if seg.floor is not None else self._floor
        self._roi = self._roi_from(seg, grid) if seg.found else None
        timing["segment"] = time.perf_counter() - t0
        if not seg.found:
            return self._no_person(index, time_s, timing, seg.reason, grid, seg)
        if time_s - self._last_person_s > cfg.lost_after_s and self._last_person_s > -math.inf:
            self._restart_tracking()
        self._last_person_s = time_s
        self._k = k
        self._person_c = seg.centroid_cam_m
        fk = self._analyse(grid, seg, index, time_s, timing)
        if self._subject is not None or fk.diagnostics.get("config") != "lost":
            self._subject = {"c": seg.centroid_cam_m, "top": seg.top_above_floor_m, "t": time_s}
        return fk

    # -- several people (module notes at SUBJECT_GATE_M) --------------------------------------
    def _subject_prior(self, time_s: float) -> tuple[np.ndarray | None, SubjectGate | None]:
        """The segmentation's person prior and the gate of an established subject."""
        sub = self._subject
        if sub is None:
            return self._person_c, None
        dt = max(0.0, time_s - sub["t"])
        keep = [(c, t) for c, t in self._others if time_s - t <= OTHER_FORGET_S]
        self._others = keep
        others = np.array([c for c, _ in keep]).reshape(-1, 3)
        radii = np.array([OTHER_GATE_M + SUBJECT_GATE_SPEED_M_S * max(0.0, time_s - t) for _, t in keep])
        reacquire = self._person_c is None
        gate = SubjectGate(sub["c"], SUBJECT_GATE_M + SUBJECT_GATE_SPEED_M_S * dt, others, radii,
                           sub["top"] if reacquire else float("nan"), self._up())
        return (sub["c"] if reacquire else self._person_c), gate

    def _up(self) -> np.ndarray:
        """The floor's up vector (camera frame), or the camera's up without a floor."""
        return self._floor.up_cam if self._floor is not None else _UP_GUESS

    def _note_others(self, seg: Segmentation, time_s: float) -> None:
        """Remember the candidates that are other people (module notes)."""
        if self._subject is None and not seg.found:
            return
        ref = seg.centroid_cam_m if seg.found else self._subject["c"]
        up = self._up()
        seen = [c.centroid_cam_m for c in seg.candidates if c.status != "chosen"
                and float(ground_distance(c.centroid_cam_m, ref, up)) >= OTHER_MIN_SEPARATION_M]
        if not seen:
            return
        kept = [(c, t) for c, t in self._others
                if float(np.min(ground_distance(np.array(seen), c, up))) > OTHER_GATE_M]
        self._others = kept + [(np.asarray(c, np.float64), time_s) for c in seen]

    def _touches_border(self, seg: Segmentation, grid: WorkGrid) -> bool:
        """The subject reaches the edge of a region of interest that is not the image's edge."""
        u0, v0, u1, v1 = seg.bbox
        h, w = grid.shape
        x0, y0 = grid.origin
        W, H = self.intrinsics.width, self.intrinsics.height
        k = grid.k
        return ((u0 <= 0 and x0 > 0) or (v0 <= 0 and y0 > 0) or (u1 >= w and x0 + w * k < W)
                or (v1 >= h and y0 + h * k < H))

    def _cut_below(self, seg: Segmentation, grid: WorkGrid) -> bool:
        """The subject's silhouette reaches the image's bottom edge (the body goes on below it)."""
        return seg.bbox[3] >= grid.shape[0] and grid.origin[1] + grid.shape[0] * grid.k >= \
            self.intrinsics.height - grid.k

    def _roi_from(self, seg: Segmentation, grid: WorkGrid) -> tuple[int, int, int, int]:
        """Full-resolution box around the subject with 0.4 m of margin (at its depth)."""
        u0, v0, u1, v1 = seg.bbox
        m = grid.px_per_m(seg.depth_median_m) * 0.4
        a = grid.to_full_px(np.array([u0 - m, v0 - m]))
        b = grid.to_full_px(np.array([u1 + m, v1 + m]))
        W, H = self.intrinsics.width, self.intrinsics.height
        return (int(max(0, a[0])), int(max(0, a[1])), int(min(W, b[0] + 1)), int(min(H, b[1] + 1)))

    def _restart_tracking(self) -> None:
        self._tpl_full = None
        self._limbs = {k: _LimbState() for k in LIMBS}
        self._hist.reset()

    def _no_person(self, index, time_s, timing, reason, grid, seg=None) -> FrameKeypoints:
        self._roi = None
        if time_s - self._last_person_s > self.config.lost_after_s:
            self._person_c = None
        self._last = {"grid": grid, "seg": seg, "config": "no_person"}
        diag = {"config": "no_person", "reason": reason, "timing_s": timing}
        return FrameKeypoints.empty(index, time_s, person_found=False, **diag)

    # ------------------------------------------------------------------------------------------
    def _analyse(self, grid: WorkGrid, seg: Segmentation, index: int, time_s: float, timing: dict) -> FrameKeypoints:
        cfg = self.config
        t0 = time.perf_counter()
        s = grid.px_per_m(seg.depth_median_m)
        px_m = 1.0 / s
        if self._stature_guess is None and self.calibration is None:
            h = seg.height_m + (cfg.floor_band_m if seg.floor is not None else 0.0)
            self._stature_guess = float(np.clip(h, 1.4, 2.1)) if 0.9 < h < 2.4 else cfg.default_height_m
        body = self._body()
        # crop around the subject
        margin = int(math.ceil(0.25 * s))
        u0, v0, u1, v1 = seg.bbox
        H, W = grid.shape
        u0, v0, u1, v1 = max(0, u0 - margin), max(0, v0 - margin), min(W, u1 + margin), min(H, v1 + margin)
        off = np.array([u0, v0], np.float64)
        mask = np.ascontiguousarray(seg.mask[v0:v1, u0:u1])
        # = np.where(mask, depth, 0).astype(np.float32): cv2.copyTo into a new (zero-filled) array
        z = cv2.copyTo(grid.depth_m[v0:v1, u0:u1], mask.view(np.uint8)).astype(np.float32, copy=False) \
            if mask.size else np.zeros(mask.shape, np.float32)
        P = np.empty(z.shape + (3,), np.float32)  # the crop's points (x, y, z)
        np.multiply(z, grid.ray_x[None, u0:u1], out=P[..., 0])
        np.multiply(z, grid.ray_y[v0:v1, None], out=P[..., 1])
        P[..., 2] = z
        up_angle = self._up_angle(grid, seg)
        # -- HNT template (Sec. 3.2.3) on the mask with its ragged edges and sensor holes closed
        # after TEMPLATE_RESTART_AFTER poor fits in a row the tracked configuration is a trap: the
        # template is detected afresh, without the temporal prior
        prev = self._template_to_crop(grid, off, time_s) if self._poor < TEMPLATE_RESTART_AFTER else None
        mask_t = cv2.morphologyEx(mask.view(np.uint8), cv2.MORPH_CLOSE,
                                  cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))).view(bool)  # 0 / 1 bytes
        # looped arms (Sec. 3.2.7, module loops): the holes of the silhouette and the arm strips
        # around them
        loops = find_loops(mask_t, s, body.upper_arm_r_m, up_angle)
        # the detection hypotheses every frame until tracking is steady, then every third frame
        steady = prev is not None and self._steady >= 5
        tp = fit_template(mask_t, body, s, up_angle, prev, self.calibration is not None, cfg.template_accept_logp,
                          self._rng, fore=self._fore, detect=not steady or index % 3 == 0)
        caught = head_on_loop(loops, tp.head_centre, up_angle) if tp is not None and loops else None
        if caught:
            # the head caught on the arms over it: fitted again without them (module loops); from
            # the detection hypotheses alone when it sits on the hands above the hole (the tracked
            # configuration is the trap there: its temporal prior held the refit on the hands),
            # else from the tracked one; its own random draws: a refit, kept or not, leaves the
            # tracking's sequence alone
            refit = fit_template(template_mask(mask_t, loops, up_angle), body, s, up_angle,
                                 None if caught == "above" else prev, self.calibration is not None,
                                 cfg.template_accept_logp, np.random.default_rng(index), fore=self._fore)
            if refit is not None and head_under_loop(loops, refit.head_centre, refit.head_radius,
                                                                        up_angle):
                tp = refit
                self._tpl_full = None  # the jump off the arms is no motion: no velocity from it
        poor_logp = TEMPLATE_POOR_FRACTION * cfg.template_accept_logp
        self._steady = self._steady + 1 if tp is not None and tp.logp > poor_logp else 0
        self._poor = 0 if self._steady else self._poor + 1
        t1 = time.perf_counter()
        timing["template"] = t1 - t0
        if tp is None:
            return self._lost(grid, seg, index, time_s, timing, "no template")
        parts = tp.rasterize(mask.shape)
        # -- skeleton analysis: non-occluded configuration and T-pose (Sec. 3.2.4-3.2.5)
        # Sec. 3.2.4-3.2.5 each frame while calibrating; later, during a steady occluded stretch,
        # every second frame (the other frames keep the occluded verdict)
        if steady and self.calibration is not None and self._last_config == "occluded" and index % 2 == 1:
            ana = SkeletonAnalysis(np.zeros(mask.shape, bool), None, (), {}, {}, False, False, "skipped")
        else:
            ana = analyse_skeleton(mask_t, parts, tp, body, s, not cfg.upper_only, cfg.tpose_arm_angle_deg)
        t2 = time.perf_counter()
        timing["skeleton"] = t2 - t1
        if not tp.accepted and not ana.noc:
            self._tpl_full = None  # (the next accepted fit starts its velocity afresh)
            self._fore = 1.0
            return self._lost(grid, seg, index, time_s, timing, f"template rejected (log p {tp.logp:.1f})", tp, mask, off)
        full = self._template_to_full(grid, off, tp.params)
        dt = time_s - self._tpl_time
        if self._tpl_full is not None and 0.0 < dt <= TEMPLATE_VELOCITY_MAX_GAP_S:
            # the template's image velocity (the trunk's position; a jump or a crouch moves it
            # faster than the local hypotheses reach from the last frame's position), smoothed
            self._tpl_vel = 0.5 * self._tpl_vel + 0.5 * (full[0:2] - self._tpl_full[0:2]) / dt
        else:
            self._tpl_vel = np.zeros(2)
        self._tpl_full = full
        self._tpl_time = time_s
        configuration = "tpose" if ana.tpose else ("open" if ana.noc else "occluded")
        self._last_config = configuration
        # -- trunk depth and the root joints
        torso_region = parts["torso"] | parts["waist"]
        model = trunk_depth_model(z, torso_region & mask, tp.shoulder_mid, tp.side, s)
        if model is None:
            return self._lost(grid, seg, index, time_s, timing, "no trunk depth", tp, mask, off)
        # lean of the trunk out of the image plane, from the depth slope of the upper trunk (arms in
        # front are outliers of the fit): the trunk's image height is foreshortened by its cosine;
        # refit the template when the foreshortening changed much
        fore = self._trunk_fore(z, mask, tp, s) if tp.accepted else None
        if fore is not None:
            # the lean changes slowly and its estimate is noisy (arms in front of the trunk): a
            # smoothed value, used from the next frame on
            step = min(max(FORE_GAIN * (fore - self._fore), -FORE_MAX_STEP), FORE_MAX_STEP)  # np.clip of a float
            self._fore = min(max(self._fore + step, FORE_MIN), 1.0)
        if self._update_stature(seg, tp, up_angle, grid, off, mask):
            body = self._body()  # this frame's key-points already use the new proportions
        points = np.full((N_KP, 3), np.nan)
        observed = np.zeros(N_KP, bool)
        sources = ["none"] * N_KP
        trunk_src = "tpose" if ana.tpose else ("skeleton" if ana.noc else "fit")
        # the trunk's turn about its axis (the front surface's depth slope across the body): the
        # shoulder and hip widths are foreshortened in the image by its cosine
        lat_slope = float((model.coef[1] * tp.side[0] + model.coef[2] * tp.side[1]) * s)
        yaw_cos = 1.0 / math.sqrt(1.0 + min(lat_slope * lat_slope, 10.0))
        lsh, rsh = tp.shoulders(yaw_cos)
        waist_uv = self._waist_from_head(mask, tp, body, s)
        lhip, rhip = self._hips_from_waist(tp, waist_uv, body, s, yaw_cos)
        uv_root = {_LSH: lsh, _RSH: rsh, _WAIST: waist_uv, _LHIP: lhip, _RHIP: rhip}
        for j, uv in uv_root.items():
            hd = body.shoulder_depth_m if j in (_LSH, _RSH) else (body.waist_depth_m if j == _WAIST else body.hip_depth_m)
            zc = float(model.depth(np.array(uv[0]), np.array(uv[1]), lateral=False)) + hd
            if cfg.upper_only and j in (_LHIP, _RHIP):
                continue
            points[j] = self._cam_point(grid, uv + off, zc)
            observed[j] = True
            sources[j] = trunk_src
        # -- candidates: beside the trunk (open arms, legs) and in front of it (depth slicing)
        trunk_all = parts["trunk"]
        head_mask = parts["head"] & mask
        dil = max(1, int(round(0.015 * s)))
        kern = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dil + 1, 2 * dil + 1))
        trunk_dil = cv2.dilate(trunk_all.view(np.uint8), kern).view(bool)
        outside = mask & ~trunk_dil
        # arms hanging along the trunk inside the template box: its strips beyond the calibrated chest
        strips = self._side_strips(mask, trunk_dil & ~head_mask, tp, body, s, yaw_cos)
        outside |= strips
        max_blob = cfg.max_arm_area_m2 * s * s
        front, slice_m = depth_slices(z, mask, trunk_dil & ~head_mask, model, cfg.slice_min_m, cfg.slice_step_m, max_blob)
        has_z = z > 0
        head_z = z[head_mask & has_z]
        head_front = np.zeros(mask.shape, bool)
        z_head = float("nan")
        if head_z.size >= 3:
            z_head = float(percentile(head_z, 70))
            head_front = head_mask & has_z & (z < z_head - cfg.slice_min_m - 0.02)
        front |= head_front
        cand = outside | front
        # upper / lower body separation at the crotch line (Sec. 3.2.6)
        aw = tp.waist_axis
        crotch = tp.waist - aw * (body.waist_to_hip_m + 0.7 * body.thigh_r_m) * s
        # the crop's offsets (grid px): below the crotch line, beside the shoulders' trunk axis on each
        # arm's side, beside the hip midline on each leg's side, below the shoulders along the axis
        ax, sd, f = tp.axis, tp.side, tp.facing
        sw = np.array([-aw[1], aw[0]])
        sm, wst = tp.shoulder_mid, tp.waist
        maps = line_maps(mask.shape, np.array((crotch, sm, sm, wst, wst, sm)), np.array((aw, sd, sd, sw, sw, ax)),
                         np.array((-1.0, f, -f, f, -f, -1.0)))
        under = maps[0]
        below = under > 0
        # looped arms (R3 / R4, Sec. 3.2.7): labelled by the loop, not by the Bayesian network
        # (not in a non-occluded frame: both arms end in free hands there, a hole is something else)
        looped = arm_regions(loops, tp, (lsh, rsh), crotch, s, body.upper_arm_m, body.shoulder_width_m, mask.shape,
                             torso_region, z, model, cfg.slice_min_m) if loops and not ana.noc else None
        loop_px = looped.union(mask.shape) if looped is not None and looped.any else None
        if loop_px is not None:
            cand = cand & ~loop_px
        groups = {"arms": cand & (~below | front)}
        if not cfg.upper_only:
            groups["legs"] = cand & below & ~front
        side_sign = {"left_arm": maps[1], "right_arm": maps[2], "left_leg": maps[3], "right_leg": maps[4]}
        self._axis_cache = tp.axis if not cfg.upper_only else tp.axis
        # predictions: skeleton branches in a non-occluded frame, else last frame's limbs
        roots = {"left_arm": (lsh, points[_LSH]), "right_arm": (rsh, points[_RSH]),
                 "left_leg": (lhip, points[_LHIP]), "right_leg": (rhip, points[_RHIP])}
        preds = {}
        for limb in LIMBS:
            if cfg.upper_only and limb in _LEGS:
                continue
            preds[limb] = self._predict_limb(limb, grid, off, roots[limb], body, s, ana, f, time_s)
        # in front of the trunk and 15 cm below the shoulders (a forearm held in front, not a hand
        # raised to the face, which recedes towards the face): the side it recedes to, its elbow's
        below_sh = maps[5] > 0.15 * s
        slope = front_depth_slope(z, front & below_sh, f * tp.side)
        if "legs" in groups:
            hands = self._hands_below_crotch(groups["legs"], preds, under, side_sign["left_leg"], body, s)
            if hands is not None:
                groups["legs"] = groups["legs"] & ~hands
                groups["arms"] = groups["arms"] | hands
        labels = label_limbs(cand, z, groups, preds, side_sign, s, cfg.label_gamma_per_m,
                             min_region_px=0.004 * s * s, max_dist_px=0.25 * s, points=P, seed_ok=mask,
                             front_slope={"left_arm": slope, "right_arm": -slope})
        loop_limb = {}
        if loop_px is not None:
            for side_img, reg in looped.regions.items():
                limb = "left_arm" if side_img * f > 0 else "right_arm"  # as side_sign: f * lat is the left's
                labels[limb] = labels[limb] | reg
                loop_limb[limb] = looped.kinds[side_img]
        # -- per-limb fit (Eq. 3.24-3.25) and occlusion states (Eq. 3.22-3.23)
        fits = {}
        limb_info = {}
        lens = {k: (body.upper_arm_m, body.forearm_m) if k in _ARMS else (body.thigh_m, body.shin_m) for k in preds}
        radii = {k: (body.upper_arm_r_m, body.forearm_r_m) if k in _ARMS else (body.thigh_r_m, body.shin_r_m)
                 for k in preds}
        barrier = trunk_dil & ~front & ~strips  # a medial line ending in a strip is not cut off
        if loop_px is not None:
            barrier = barrier | looped.contact  # where two looped arms meet: a contact, not the finger tips
        raw_fits = fit_limbs({k: labels[k] for k in preds}, P, roots, lens, radii, px_m, cfg.depth_jump_m,
                             {k: body.hand_m for k in preds if k in _ARMS}, barrier=barrier,
                             bridge=tp.logp > poor_logp)  # a poor template's trunk is no barrier to trust
        for limb in preds:
            lm = labels[limb]
            root_uv, root_cam = roots[limb]
            fit = raw_fits.get(limb)
            if limb in loop_limb:  # the loop's end is the hand (Fig. 3.6)
                wrist_at_contact(fit, looped.contact if loop_limb[limb] == "two_arms" else None, body.forearm_m)
            pred = preds[limb]
            area = max(pred.area_px if pred is not None else 0.0, 1.0)
            n_lm = int(np.count_nonzero(lm))
            frac = float(n_lm) / area
            vis = fit is not None and frac >= cfg.visible_fraction  # Eq. 3.22-3.23
            fits[limb] = fit if vis else None
            from_front = float(np.count_nonzero(lm & front)) / max(n_lm, 1)
            limb_info[limb] = {"pixels": n_lm, "area_share": round(frac, 3), "visible": bool(vis),
                               "from_slice": round(from_front, 3), "tracked": bool(pred is not None and pred.tracked),
                               "fit": [] if fit is None else list(fit.notes)}
            if limb in loop_limb:
                limb_info[limb]["loop"] = loop_limb[limb]
            st = self._limbs[limb]
            if vis:
                src = trunk_src if ana.noc else ("slice" if from_front > 0.5 else "fit")
                if limb in loop_limb and not ana.noc:
                    src = "skeleton"  # Sec. 3.2.7: a looped arm's label is certain (R3 / R4)
                _, jm, je = LIMB_KEYPOINTS[limb]
                for jj, row in ((jm, 1), (je, 2)):
                    if fit.found[row] and fit.reliable[row]:
                        points[jj] = fit.joints[row]
                        observed[jj] = True
                        sources[jj] = src

                chain = np.array((root_cam, fit.joints[1], fit.joints[2], fit.tip), np.float64)  # = np.stack
                for r in range(1, 3):
                    if not np.isfinite(chain[r]).all():
                        chain[r] = chain[r - 1] + (fit.tip - chain[r - 1]) * 0.5
                st.chain_cam = chain
                st.visible = True
                zz = z[lm & has_z]
                st.hist = depth_histogram(zz - root_cam[2]) if zz.size else None
                st.last_seen_s = time_s
            else:
                st.visible = False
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
            points[_HEAD] = self._cam_point(grid, centre_uv + off, zh)
            observed[_HEAD] = True
            sources[_HEAD] = trunk_src
        else:  # the head is covered (an arm in front): its template and the trunk's depth
            z_front = float(model.depth(np.array(hc[0]), np.array(hc[1]), lateral=False))
            zh = (z_head if math.isfinite(z_head) else z_front) \
                + body.head_half_depth_m
            points[_HEAD] = self._cam_point(grid, hc + off, zh)
            observed[_HEAD] = True
            sources[_HEAD] = "fit"
        t3 = time.perf_counter()
        timing["occlusion"] = t3 - t2
        # -- calibration from T-pose / open frames (Sec. 5.2 "body dimensions are measured")
        if ana.noc:
            self._calibrate(ana, tp, seg, grid, off, s, model, fits, mask, body)
        # -- export with temporal prediction (module keypoint_output)
        if cfg.upper_only:
            observed[8:] = False
        cut = border_cut(points, observed, seg.mask, grid.intr)
        if cut.any():   # the image border is not the body's outline: predicted there, not observed
            observed &= ~cut
            points[cut] = np.nan
        gated = self._hist.gate(time_s, points, observed, 0.25)
        if gated.any():
            observed &= ~gated
            points[gated] = np.nan
        neutral = None if observed[: (8 if cfg.upper_only else N_KP)].all() else \
            self._neutral_pose(points, tp, grid, off, body, model, s)
        out, predicted, scale = self._hist.update(time_s, points, observed, cfg.predict_decay, cfg.predict_max_s, neutral)
        out = self._hist.attach_ends(time_s, out, observed, cfg.predict_max_s, neutral)
        if cfg.upper_only:
            out[8:] = np.nan
            predicted[8:] = False
            scale[8:] = 0.0
        conf = np.zeros(N_KP)
        vis = observed.copy()
        # how it was found, times this frame's evidence (segment lengths, free space; module keypoint_output)
        seg_len = np.full(N_KP, np.nan)
        seg_len[[4, 5]], seg_len[[6, 7]] = body.upper_arm_m, body.forearm_m
        seg_len[[10, 11]], seg_len[[12, 13]] = body.thigh_m, body.shin_m
        gi = grid.intr
        evidence = evidence_factor(points, observed, seg_len, grid.depth_m, gi.fx, gi.fy, gi.cx, gi.cy)
        for j in range(N_KP):
            if vis[j]:
                conf[j] = SOURCE_CONFIDENCE.get(sources[j], 0.7) * (1.0 if tp.accepted else 0.6) * float(evidence[j])
            elif np.isfinite(out[j]).all():
                sources[j] = "predicted"
                conf[j] = min(max(float(scale[j]), 0.0), 1.0) * 0.6  # np.clip of a float
            else:
                sources[j] = "none"
                out[j] = np.nan
        timing["export"] = time.perf_counter() - t3
        self._last = {"grid": grid, "seg": seg, "off": off, "mask": mask, "template": tp, "parts": parts,
                      "analysis": ana, "trunk": model, "labels": labels, "front": front, "fits": fits, "points": out,
                      "visible": vis, "sources": tuple(sources), "config": configuration}
        diag = {"config": configuration, "timing_s": timing, "template_logp": round(float(tp.logp), 3),
                "template_accepted": bool(tp.accepted),
                "template_poor": bool(tp.logp <= poor_logp),
                "grid_factor": int(grid.k),
                "slice_depth_m": None if not math.isfinite(slice_m) else round(slice_m, 3),
                "limbs": limb_info, "loops": None if looped is None else looped.summary(),
                "trunk_yaw_deg": round(math.degrees(math.acos(min(1.0, yaw_cos))), 1),
                "skeleton": ana.reason or ("tpose" if ana.tpose else "noc" if ana.noc else "")}
        return FrameKeypoints(index, time_s, out, vis, conf, tuple(sources), True, diag)

    def _lost(self, grid, seg, index, time_s, timing, reason, tp=None, mask=None, off=None) -> FrameKeypoints:
        """A person is there but the trunk was not found: predictions only (config "lost")."""
        cfg = self.config
        t = time.perf_counter()
        out, predicted, scale = self._hist.update(time_s, np.full((N_KP, 3), np.nan), np.zeros(N_KP, bool),
                                                  cfg.predict_decay, cfg.predict_max_s, None)
        if cfg.upper_only:
            out[8:] = np.nan
        ok = np.all(np.isfinite(out), axis=1)
        conf = np.where(ok, np.clip(scale, 0, 1) * 0.5, 0.0)
        sources = tuple("predicted" if o else "none" for o in ok)
        for st in self._limbs.values():
            st.visible = False
        timing["export"] = time.perf_counter() - t
        self._last = {"grid": grid, "seg": seg, "off": off, "mask": mask, "template": tp, "config": "lost",
                      "points": out, "visible": np.zeros(N_KP, bool), "sources": sources}
        diag = {"config": "lost", "reason": reason, "timing_s": timing}
        return FrameKeypoints(index, time_s, np.where(ok[:, None], out, np.nan), np.zeros(N_KP, bool), conf, sources,
                              True, diag)

    # -- helpers --------------------------------------------------------------------------------
    def _update_stature(self, seg: Segmentation, tp: HNTTemplate, up_angle: float, grid: WorkGrid,
                        off: np.ndarray, mask: np.ndarray) -> bool:
        """Until a T-pose measured it, the stature is the 90th percentile of the subject's height above
        the floor (minus the soles' height when off the floor) over the frames where the trunk stands
        upright (the head is the top, the legs carry the body; crouched frames fall below it). The
        height is the top of the head read from the full-resolution depth (as the T-pose
        calibration reads it), else the top of the silhouette. From the first such frame on: a clip
        without a T-pose, even a single frame, gets its proportions from it. Returns whether the
        stature changed."""
        if self.calibration is not None and self.calibration.source == "tpose":
            return False
        if seg.floor is None or not math.isfinite(seg.top_above_floor_m) or not tp.accepted:
            return False
        tilt = abs(((tp.params[2] - up_angle) + math.pi) % (2 * math.pi) - math.pi)
        if tilt > 0.2 or self._fore < 0.93:
            return False
        # a body cut off by the image's bottom edge stands on the floor below it: its lowest pixel
        # is the border, not a sole in the air
        lifted = seg.bottom_above_floor_m > 0.12 and not self._cut_below(seg, grid)
        sole = seg.bottom_above_floor_m - 0.01 if lifted else 0.0
        top = head_top_height(grid, off, tp, seg.floor, mask)
        h = (top if math.isfinite(top) else seg.top_above_floor_m + 0.01) - sole
        if not 1.0 < h < 2.4:
            return False
        self._heights.append(h)
        if len(self._heights) > 120:
            self._heights.pop(0)
        if len(self._heights) < 10 or len(self._heights) % 10 == 0:
            old = self._stature_guess
            self._stature_guess = float(np.clip(np.percentile(self._heights, 90), 1.0, 2.3))
            if self.calibration is not None:  # "open" calibration: rescale with the better stature
                self.calibration = combine(self._cal.frames, self._stature_guess, self._cal.n_tpose, self._cal.n_open)
            return old is None or abs(self._stature_guess - old) > 1e-9
        return False

    def _waist_from_head(self, mask, tp: HNTTemplate, body: BodyCalibration, s: float) -> np.ndarray:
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
        if self.calibration is None:
            return from_head
        # calibrated: both are measured; their mean halves the head's nodding and the shoulders' shrug
        return 0.5 * (from_head + tp.waist_joint)

    def _hips_from_waist(self, tp: HNTTemplate, waist_uv: np.ndarray, body: BodyCalibration, s: float,
                         yaw_cos: float = 1.0):
        aw = tp.waist_axis
        sw = np.array([-aw[1], aw[0]])
        base = waist_uv - aw * (body.waist_to_hip_m * s * tp.fore)
        half = 0.5 * body.hip_width_m * s * yaw_cos
        return base + tp.facing * sw * half, base - tp.facing * sw * half

    @staticmethod
    def _side_strips(mask: np.ndarray, trunk: np.ndarray, tp: HNTTemplate, body: BodyCalibration, s: float,
                     yaw_cos: float) -> np.ndarray:
        """Pixels of the trunk region (``trunk``, bool, crop) farther from the trunk axis than half
        the calibrated chest width (foreshortened by the trunk's turn, ``yaw_cos``) plus
        ``_STRIP_MARGIN_M``, between the shoulder line and the waist: an arm hanging against the side
        of the trunk that the template box swallowed (the thesis's open-arm step, Sec. 3.2.7, sees
        only arms beside the box). Returns (h, w) bool."""
        h, w = mask.shape
        out = np.zeros((h, w), bool)
        tm = trunk & mask
        x, y, bw, bh = cv2.boundingRect(tm.view(np.uint8))  # every strip pixel lies in this box
        if bw == 0 or bh == 0:
            return out
        vv, uu = _open_grid((h, w))  # (h, 1), (1, w): the same values as full grids, broadcast
        ru, rv = uu[:, x:x + bw] - tp.shoulder_mid[0], vv[y:y + bh] - tp.shoulder_mid[1]
        lat = np.abs(ru * tp.side[0] + rv * tp.side[1])
        along = -(ru * tp.axis[0] + rv * tp.axis[1])
        half = (0.5 * body.torso_width_m * max(yaw_cos, 0.5) + _STRIP_MARGIN_M) * s
        out[y:y + bh, x:x + bw] = tm[y:y + bh, x:x + bw] & (lat > half) & (along > 0.05 * s) & (along < tp.params[4])
        return out

    @staticmethod
    def _hands_below_crotch(legs: np.ndarray, preds: dict, under: np.ndarray, lat_hip: np.ndarray,
                            body: BodyCalibration, s: float) -> np.ndarray | None:
        """Pixels of the legs' group (``legs``, (h, w) bool) that are a hanging hand: the thesis's
        upper / lower body split at the crotch line (Sec. 3.2.6) gives the legs everything below
        it, but hands hanging at the sides reach a hand's length below it, beside the thighs (on the
        simulated walk 53 of the 83 missed wrists were labelled as a leg). A pixel is a hand's when
        it lies beyond half the calibrated pelvis width (+ ``_HAND_ZONE_LAT_M``) from the hip
        midline (``lat_hip``, grid px, either sign), at most a hand's length (+ ``_HAND_ZONE_BELOW_M``) below the
        crotch line (``under``: grid px below it, (h, w) or broadcasting), clear of both legs' predicted
        capsules by ``_HAND_ZONE_CLEAR_M`` and nearer an arm's predicted capsule than a leg's; only
        while both legs are tracked (an untracked leg's neutral capsule says nothing of where a
        raised thigh is). None when there is no such pixel."""
        if not all(preds.get(k) is not None and preds[k].tracked for k in _LEGS):
            return None
        zone = legs & (np.abs(lat_hip) > (0.5 * body.pelvis_width_m + _HAND_ZONE_LAT_M) * s) \
            & (under < (body.hand_m + _HAND_ZONE_BELOW_M) * s)
        zv, zu = pixels_of(zone)
        if zv.size == 0:
            return None
        have = [k for k in LIMBS if preds.get(k) is not None]
        dists = capsule_distances(zu.astype(np.float64), zv.astype(np.float64),
                                  [(preds[k].chain_uv, preds[k].radii_px) for k in have])
        d_leg = np.full(zv.size, np.inf)
        d_arm = np.full(zv.size, np.inf)
        for k, d in zip(have, dists):
            acc = d_leg if k in _LEGS else d_arm
            np.minimum(acc, d, out=acc)
        keep = (d_leg > _HAND_ZONE_CLEAR_M * s) & (d_arm < d_leg)
        if not keep.any():
            return None
        out = np.zeros(legs.shape, bool)
        out[zv[keep], zu[keep]] = True
        return out

    def _trunk_fore(self, z, mask, tp: HNTTemplate, s: float) -> float | None:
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

    def _up_angle(self, grid: WorkGrid, seg: Segmentation) -> float:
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

    def _cam_point(self, grid: WorkGrid, uv_grid: np.ndarray, z: float) -> np.ndarray:
        r = grid.ray(np.asarray(uv_grid, np.float64))
        return r * z

    def _template_to_crop(self, grid: WorkGrid, off: np.ndarray, time_s: float | None = None) -> np.ndarray | None:
        """Last frame's template parameters in this frame's crop (grid px), or None. With ``time_s``
        its position moves on at its image velocity when that is over TEMPLATE_MIN_SPEED_M_S
        (a constant-velocity prediction, at most TEMPLATE_MAX_STEP_M ahead)."""
        if self._tpl_full is None:
            return None
        p = self._tpl_full.copy()
        dt = -1.0 if time_s is None else time_s - self._tpl_time
        if 0.0 < dt <= TEMPLATE_VELOCITY_MAX_GAP_S:
            px_per_m = self.intrinsics.fx / max(float(self._person_c[2]) if self._person_c is not None else 3.0, 0.3)
            step = self._tpl_vel * dt
            n = math.hypot(float(step[0]), float(step[1]))
            if n > TEMPLATE_MIN_SPEED_M_S * px_per_m * dt:
                p[0:2] += step * min(1.0, TEMPLATE_MAX_STEP_M * px_per_m / n)
        k = grid.k
        p[0:2] = grid.to_grid_px(p[0:2]) - off
        p[[3, 4, 6, 7, 9]] /= k
        return p

    def _template_to_full(self, grid: WorkGrid, off: np.ndarray, params: np.ndarray) -> np.ndarray:
        p = np.array(params, dtype=np.float64)
        p[0:2] = grid.to_full_px(p[0:2] + off)
        p[[3, 4, 6, 7, 9]] *= grid.k
        return p

    def _predict_limb(self, limb, grid, off, root, body, s, ana: SkeletonAnalysis, facing,
                      time_s) -> LimbPrediction | None:
        """The limb's expected 2D chain in the crop: the skeleton branch in a non-occluded frame,
        else last frame's chain moved with its root (Eq. 3.16's X~^t)."""
        root_uv, root_cam = root
        is_arm = limb in _ARMS
        r_px = np.array([body.upper_arm_r_m, body.forearm_r_m, body.forearm_r_m * 0.8] if is_arm
                        else [body.thigh_r_m, body.shin_r_m, body.shin_r_m * 0.8]) * s
        seg_len = (body.upper_arm_m + body.forearm_m + body.hand_m) if is_arm else body.leg_m
        full_area = 2 * float(np.add.reduce(r_px) / r_px.size) * seg_len * s  # = np.mean(r_px)
        side = facing if limb in ("left_arm", "left_leg") else -facing
        if ana.noc:
            br = (ana.arms if is_arm else ana.legs).get(side)
            if br is not None:
                path = br.path_uv
                chain = np.vstack((root_uv[None], path[_quarter_points(len(path))[1:]]))
                return LimbPrediction(chain, r_px, None, True, full_area, float(root_cam[2]))
        st = self._limbs[limb]
        if not np.isfinite(root_cam).all():
            return None
        tracked = st.chain_cam is not None and st.visible and (time_s - st.last_seen_s) <= self.config.predict_max_s
        if tracked:
            chain = st.chain_cam - st.chain_cam[0] + root_cam  # moved with the root
            uv = grid.project(chain) - off
        else:
            uv = None
        if uv is None or not np.isfinite(uv).all():
            # neutral guess: hanging from the root along the trunk axis (spatial context only)
            down = -self._axis_cache if self._axis_cache is not None else np.array([0.0, 1.0])
            lens = np.array([0.0, body.upper_arm_m, body.upper_arm_m + body.forearm_m, body.arm_m] if is_arm
                            else [0.0, body.thigh_m, body.thigh_m + body.shin_m, body.leg_m]) * s
            uv = root_uv[None] + down[None] * lens[:, None]
            return LimbPrediction(uv, r_px * 1.5, None, False, full_area, float(root_cam[2]))
        step = uv[1:] - uv[:-1]  # = np.diff(uv, axis=0)
        seglen = np.hypot(step[:, 0], step[:, 1])
        area = float(np.add.reduce(2 * r_px * seglen))  # = np.sum
        return LimbPrediction(uv, r_px, st.hist, True, max(area, 0.25 * full_area), float(root_cam[2]))

    def _neutral_pose(self, points, tp: HNTTemplate, grid, off, body: BodyCalibration, model: TrunkModel,
                      s) -> np.ndarray:
        """Arms and legs hanging along the trunk axis (3D), the fallback of unobserved limbs."""
        out = np.full((N_KP, 3), np.nan)
        a2 = tp.axis
        # 3D "down" along the trunk: from the shoulder line to the waist
        mid_sh = 0.5 * (points[_LSH] + points[_RSH])
        down = points[_WAIST] - mid_sh
        n = np.linalg.norm(down)
        if not np.isfinite(down).all() or n < 1e-6:
            return out
        down /= n
        for limb, (jr, jm, je) in LIMB_KEYPOINTS.items():
            root = points[jr]
            if not np.isfinite(root).all():
                continue
            l1, l2 = (body.upper_arm_m, body.forearm_m) if limb in _ARMS else (body.thigh_m, body.shin_m)
            out[jr] = root
            out[jm] = root + down * l1
            out[je] = root + down * (l1 + l2)
        out[_HEAD] = mid_sh - down * (body.neck_m + body.head_half_height_m + body.shoulder_drop_m)
        out[_WAIST] = points[_WAIST]
        return out

    def _calibrate(self, ana: SkeletonAnalysis, tp: HNTTemplate, seg: Segmentation, grid, off, s, model, fits,
                   mask, body) -> None:
        """Measure body dimensions in T-pose / open frames; the calibration is their median (:mod:`.calibrate`)."""
        c = self._cal
        if len(c.frames) >= 90:
            return
        if ana.tpose:
            c.n_tpose += 1
        else:
            c.n_open += 1
        m = measure_frame(ana.tpose, tp, model, fits, seg.floor, seg, mask, s, lambda uv: grid.ray(uv + off), body,
                          grid, off, cut_below=self._cut_below(seg, grid))
        c.frames.append(m)
        if c.n_tpose == 0 and c.n_open < 3:
            return
        prior_h = self._stature_guess if self._stature_guess is not None else self.config.default_height_m
        self.calibration = combine(c.frames, prior_h, c.n_tpose, c.n_open)


def no_person_message(n_frames: int, config: DetectConfig) -> str:
    """What to tell the user when no frame of a clip showed a person."""
    return (f"no person found in any of the {n_frames} frames; the subject must stand in view, "
            f"{config.min_depth_m:g}-{config.max_depth_m:g} m from the camera, whole (or the upper body with "
            "--body upper); 'depth-mocap track --no-solve --debug' shows what the detector saw")


def write_overlay(det: KeypointDetector, out_dir: Path, index: int) -> None:
    """The overlay of the detector's last frame as ``out_dir/<index:06d>.png``."""
    ok, enc = cv2.imencode(".png", det.overlay())
    if ok:
        enc.tofile(out_dir / f"{index:06d}.png")


def track_clip(clip, config: DetectConfig | None = None, debug_dir=None):
    """Detect key-points in every frame of ``clip`` (a :class:`~depth_mocap.core.clip.DepthClip`).

    A generator: yields :class:`Progress` ("detect", frames done, total) and returns a
    :class:`KeypointTrack` (camera frame metres) with ``diagnostics = {"timing_s": per-stage
    totals, "frames_without_person": [...], "configs": counts, "calibration": ...}``. With
    ``debug_dir`` an overlay PNG per frame (``000000.png`` ...) is written there.
    """
    cfg = DetectConfig() if config is None else config
    if not isinstance(cfg, DetectConfig):
        raise ConfigError(f"config must be a DetectConfig, got {type(cfg).__name__}")
    det = KeypointDetector(clip.intrinsics, cfg)
    n = len(clip)
    out_dir = None
    if debug_dir is not None:
        out_dir = Path(debug_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
    frames = []
    totals = {s: 0.0 for s in STAGES}
    missing = []
    configs: dict[str, int] = {}
    ts = np.asarray(clip.timestamps_s, dtype=np.float64)
    for i in range(n):
        fk = det.process(clip.depth_m(i), float(ts[i]) if i < len(ts) else i / clip.fps, i)
        frames.append(fk)
        for st, v in fk.diagnostics.get("timing_s", {}).items():
            totals[st] = totals.get(st, 0.0) + float(v)
        if not fk.person_found:
            missing.append(i)
        c = fk.diagnostics.get("config", "?")
        configs[c] = configs.get(c, 0) + 1
        if out_dir is not None:
            write_overlay(det, out_dir, i)
        yield Progress("detect", i + 1, n)
    cal = det.calibration
    diag = {"timing_s": totals, "frames_without_person": missing, "configs": configs,
            "calibration": None if cal is None else cal.as_dict(), "floor": det.floor_dict()}
    return KeypointTrack(float(clip.fps), clip.intrinsics, tuple(frames), cfg.body, diagnostics=diag)
