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

Each stage's code is in its module, called once per frame by :meth:`KeypointDetector._analyse`:
:func:`.segment.subject_crop`, :func:`.template_tracking.fit_frame_template` (and
:mod:`.skeleton`), :func:`.trunk_surface.trunk_depth_model` and :func:`.trunk_joints.trunk_joints`,
:func:`.limb_candidates.limb_candidates`, :mod:`.limb_tracking` (predictions, labels, fits and
occlusion states), :func:`.trunk_joints.head_keypoint` and
:func:`.keypoint_output.output_keypoints`; the detector keeps the state between frames.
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
from .body import BodyCalibration
from .calibrate import combine, head_top_height, measure_frame
from .config import DetectConfig
from .grid import WorkGrid, reduce_factor, sanitize_depth, sanitize_depth_sampled
from .keypoint_output import KeypointHistory, output_keypoints
from .limb_candidates import limb_candidates
from .limb_names import LIMBS
from .limb_tracking import LimbState, fit_frame_limbs, label_frame_limbs, predict_limb
from .robust import median
from .segment import (_UP_GUESS, FloorPlane, Segmentation, SubjectCrop, SubjectGate, ground_distance, segment_person,
                      subject_crop)
from .skeleton import SkeletonAnalysis, analyse_skeleton
from .template_model import HNTTemplate
from .template_tracking import (FORE_GAIN, FORE_MAX_STEP, FORE_MIN, TEMPLATE_POOR_FRACTION, TEMPLATE_RESTART_AFTER,
                                TEMPLATE_VELOCITY_MAX_GAP_S, fit_frame_template, template_to_crop, template_to_full,
                                trunk_fore, up_angle_at)
from .trunk_joints import head_keypoint, trunk_joints
from .trunk_surface import trunk_depth_model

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
_LSH, _RSH, _LHIP, _RHIP = 2, 3, 8, 9
_LEGS = ("left_leg", "right_leg")


@dataclass
class _Calibrator:
    """Measurements collected from calibration frames (median over frames)."""

    frames: list
    n_tpose: int = 0
    n_open: int = 0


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
        self._limbs = {k: LimbState() for k in LIMBS}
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
        self._limbs = {k: LimbState() for k in LIMBS}
        self._hist.reset()

    def _no_person(self, index, time_s, timing, reason, grid, seg=None) -> FrameKeypoints:
        self._roi = None
        if time_s - self._last_person_s > self.config.lost_after_s:
            self._person_c = None
        self._last = {"grid": grid, "seg": seg, "config": "no_person"}
        diag = {"config": "no_person", "reason": reason, "timing_s": timing}
        return FrameKeypoints.empty(index, time_s, person_found=False, **diag)

    # -- the stages of a frame with a person (module notes) ------------------------------------
    def _analyse(self, grid: WorkGrid, seg: Segmentation, index: int, time_s: float, timing: dict) -> FrameKeypoints:
        cfg = self.config
        t0 = time.perf_counter()
        crop = subject_crop(grid, seg)
        s, off, mask, z = crop.s, crop.off, crop.mask, crop.z
        body = self._stature_prior(seg)
        up_angle = up_angle_at(grid, seg)
        # -- HNT template (Sec. 3.2.3)
        tp, mask_t, loops, steady = self._template_stage(grid, crop, body, up_angle, index, time_s)
        poor_logp = TEMPLATE_POOR_FRACTION * cfg.template_accept_logp
        t1 = time.perf_counter()
        timing["template"] = t1 - t0
        if tp is None:
            return self._lost(grid, seg, index, time_s, timing, "no template")
        parts = tp.rasterize(mask.shape)
        # -- skeleton analysis: non-occluded configuration and T-pose (Sec. 3.2.4-3.2.5)
        ana = self._skeleton_stage(mask_t, parts, tp, body, s, steady, index)
        t2 = time.perf_counter()
        timing["skeleton"] = t2 - t1
        if not tp.accepted and not ana.noc:
            self._tpl_full = None  # (the next accepted fit starts its velocity afresh)
            self._fore = 1.0
            return self._lost(grid, seg, index, time_s, timing, f"template rejected (log p {tp.logp:.1f})", tp, mask, off)
        self._track_template(grid, off, tp, time_s)
        configuration = "tpose" if ana.tpose else ("open" if ana.noc else "occluded")
        self._last_config = configuration
        # -- trunk depth and the root joints
        torso_region = parts["torso"] | parts["waist"]
        model = trunk_depth_model(z, torso_region & mask, tp.shoulder_mid, tp.side, s)
        if model is None:
            return self._lost(grid, seg, index, time_s, timing, "no trunk depth", tp, mask, off)
        self._follow_lean(z, mask, tp, s)
        if self._update_stature(seg, tp, up_angle, grid, off, mask):
            body = self._body()  # this frame's key-points already use the new proportions
        trunk_src = "tpose" if ana.tpose else ("skeleton" if ana.noc else "fit")
        tj = trunk_joints(grid, off, mask, tp, model, body, s, trunk_src, self.calibration is not None, cfg.upper_only)
        # -- limbs: candidates, predictions, labels (Sec. 3.2.6-3.2.7), fits and occlusion states
        cands = limb_candidates(z, mask, parts, torso_region, tp, model, body, s, tj.yaw_cos, loops, ana.noc,
                                (tj.lsh, tj.rsh), cfg)
        roots = {"left_arm": (tj.lsh, tj.points[_LSH]), "right_arm": (tj.rsh, tj.points[_RSH]),
                 "left_leg": (tj.lhip, tj.points[_LHIP]), "right_leg": (tj.rhip, tj.points[_RHIP])}
        preds = self._predict_limbs(grid, off, roots, body, s, ana, tp, time_s)
        labels, loop_limb = label_frame_limbs(cands, z, crop.P, mask, tp, preds, body, s, cfg)
        fits, limb_info = fit_frame_limbs(labels, loop_limb, cands, preds, roots, crop.P, z, body, 1.0 / s,
                                          tp.logp > poor_logp, ana.noc, trunk_src, self._limbs, tj.points,
                                          tj.observed, tj.sources, time_s, cfg)
        head_keypoint(tj, grid, off, mask, z, cands.front, labels, tp, model, body, s, cands.z_head)
        t3 = time.perf_counter()
        timing["occlusion"] = t3 - t2
        # -- calibration from T-pose / open frames (Sec. 5.2 "body dimensions are measured")
        if ana.noc:
            self._calibrate(ana, tp, seg, grid, off, s, model, fits, mask, body)
        # -- export with temporal prediction (module keypoint_output)
        out, vis, conf = output_keypoints(self._hist, tj.points, tj.observed, tj.sources, seg.mask, grid, body,
                                          tp.accepted, time_s, cfg)
        timing["export"] = time.perf_counter() - t3
        sources = tuple(tj.sources)
        self._last = {"grid": grid, "seg": seg, "off": off, "mask": mask, "template": tp, "parts": parts,
                      "analysis": ana, "trunk": model, "labels": labels, "front": cands.front, "fits": fits,
                      "points": out, "visible": vis, "sources": sources, "config": configuration}
        slice_m = cands.slice_m
        diag = {"config": configuration, "timing_s": timing, "template_logp": round(float(tp.logp), 3),
                "template_accepted": bool(tp.accepted),
                "template_poor": bool(tp.logp <= poor_logp),
                "grid_factor": int(grid.k),
                "slice_depth_m": None if not math.isfinite(slice_m) else round(slice_m, 3),
                "limbs": limb_info, "loops": None if cands.looped is None else cands.looped.summary(),
                "trunk_yaw_deg": round(math.degrees(math.acos(min(1.0, tj.yaw_cos))), 1),
                "skeleton": ana.reason or ("tpose" if ana.tpose else "noc" if ana.noc else "")}
        return FrameKeypoints(index, time_s, out, vis, conf, sources, True, diag)

    def _stature_prior(self, seg: Segmentation) -> BodyCalibration:
        """The body for this frame; on the first frame with a person and no calibration, the stature
        is guessed from the subject's height."""
        cfg = self.config
        if self._stature_guess is None and self.calibration is None:
            h = seg.height_m + (cfg.floor_band_m if seg.floor is not None else 0.0)
            self._stature_guess = float(np.clip(h, 1.4, 2.1)) if 0.9 < h < 2.4 else cfg.default_height_m
        return self._body()

    def _template_stage(self, grid: WorkGrid, crop: SubjectCrop, body: BodyCalibration, up_angle: float, index: int,
                        time_s: float):
        """The frame's template (:func:`.template_tracking.fit_frame_template`) from last frame's
        configuration, and the counts of steady / poor fits. Returns (template or None, the closed
        mask, the loops, whether tracking was steady)."""
        cfg = self.config
        # after TEMPLATE_RESTART_AFTER poor fits in a row the tracked configuration is a trap: the
        # template is detected afresh, without the temporal prior
        prev = self._template_to_crop(grid, crop.off, time_s) if self._poor < TEMPLATE_RESTART_AFTER else None
        # the detection hypotheses every frame until tracking is steady, then every third frame
        steady = prev is not None and self._steady >= 5
        tp, mask_t, loops, refitted = fit_frame_template(crop.mask, crop.s, body, up_angle, prev,
                                                         self.calibration is not None, cfg.template_accept_logp,
                                                         self._rng, self._fore, not steady or index % 3 == 0, index)
        if refitted:
            self._tpl_full = None  # the jump off the arms is no motion: no velocity from it
        poor_logp = TEMPLATE_POOR_FRACTION * cfg.template_accept_logp
        self._steady = self._steady + 1 if tp is not None and tp.logp > poor_logp else 0
        self._poor = 0 if self._steady else self._poor + 1
        return tp, mask_t, loops, steady

    def _skeleton_stage(self, mask_t: np.ndarray, parts: dict, tp: HNTTemplate, body: BodyCalibration, s: float,
                        steady: bool, index: int) -> SkeletonAnalysis:
        """Sec. 3.2.4-3.2.5 each frame while calibrating; later, during a steady occluded stretch,
        every second frame (the other frames keep the occluded verdict)."""
        cfg = self.config
        if steady and self.calibration is not None and self._last_config == "occluded" and index % 2 == 1:
            return SkeletonAnalysis(np.zeros(mask_t.shape, bool), None, (), {}, {}, False, False, "skipped")
        return analyse_skeleton(mask_t, parts, tp, body, s, not cfg.upper_only, cfg.tpose_arm_angle_deg)

    def _track_template(self, grid: WorkGrid, off: np.ndarray, tp: HNTTemplate, time_s: float) -> None:
        """Keep the template (full-image pixels) and its image velocity for the next frame."""
        full = template_to_full(grid, off, tp.params)
        dt = time_s - self._tpl_time
        if self._tpl_full is not None and 0.0 < dt <= TEMPLATE_VELOCITY_MAX_GAP_S:
            # the template's image velocity (the trunk's position; a jump or a crouch moves it
            # faster than the local hypotheses reach from the last frame's position), smoothed
            self._tpl_vel = 0.5 * self._tpl_vel + 0.5 * (full[0:2] - self._tpl_full[0:2]) / dt
        else:
            self._tpl_vel = np.zeros(2)
        self._tpl_full = full
        self._tpl_time = time_s

    def _follow_lean(self, z: np.ndarray, mask: np.ndarray, tp: HNTTemplate, s: float) -> None:
        """The trunk's foreshortening for the next frames' templates: the lean of the trunk out of
        the image plane from the depth slope of the upper trunk (arms in front are outliers of the
        fit), smoothed (:data:`.template_tracking.FORE_GAIN`)."""
        fore = trunk_fore(z, mask, tp, s) if tp.accepted else None
        if fore is not None:
            # the lean changes slowly and its estimate is noisy (arms in front of the trunk): a
            # smoothed value, used from the next frame on
            step = min(max(FORE_GAIN * (fore - self._fore), -FORE_MAX_STEP), FORE_MAX_STEP)  # np.clip of a float
            self._fore = min(max(self._fore + step, FORE_MIN), 1.0)

    def _predict_limbs(self, grid: WorkGrid, off: np.ndarray, roots: dict, body: BodyCalibration, s: float,
                       ana: SkeletonAnalysis, tp: HNTTemplate, time_s: float) -> dict:
        """Each limb's prediction (:func:`.limb_tracking.predict_limb`): skeleton branches in a
        non-occluded frame, else last frame's limbs."""
        cfg = self.config
        self._axis_cache = tp.axis
        preds = {}
        for limb in LIMBS:
            if cfg.upper_only and limb in _LEGS:
                continue
            preds[limb] = predict_limb(limb, self._limbs[limb], grid, off, roots[limb], body, s, ana, tp.facing, time_s,
                                       self._axis_cache, cfg.predict_max_s)
        return preds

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


    def _template_to_crop(self, grid: WorkGrid, off: np.ndarray, time_s: float | None = None) -> np.ndarray | None:
        """Last frame's template in this frame's crop (:func:`.template_tracking.template_to_crop`)."""
        return template_to_crop(self._tpl_full, self._tpl_time, self._tpl_vel,
                                None if self._person_c is None else self._person_c[2], self.intrinsics.fx, grid, off,
                                time_s)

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
            "body='upper'); detection alone with its overlays (solve=False and a debug_dir) shows what the "
            "detector saw")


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
