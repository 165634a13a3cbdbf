"""The limb candidates of a frame (thesis Sec. 3.2.6-3.2.7): the subject's pixels beside the
head-neck-trunk template (open arms, legs: ``R_1``, ``R_2``) and in front of the trunk (depth
slicing, :mod:`.depth_slicing`), arms hanging against the sides of the trunk inside the template
box, the split into upper and lower body at the crotch line (Sec. 3.2.6), hands hanging below it,
and the looped arms' regions (:mod:`.loops`).

All arrays are on the working-grid crop of the subject (see :mod:`.grid`); ``s`` is grid px per metre.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .body import BodyCalibration
from .crop_geometry import _open_grid, line_maps
from .depth_slicing import depth_slices
from .grid import pixels_of
from .limb_labels import capsule_distances
from .limb_names import LIMBS
from .loops import arm_regions
from .robust import percentile
from .template_model import HNTTemplate
from .trunk_surface import TrunkModel

__all__ = ["LimbCandidates", "limb_candidates", "side_strips", "hands_below_crotch"]

#: how far beyond half the calibrated chest width an arm alongside the trunk starts (m; :func:`side_strips`)
_STRIP_MARGIN_M = 0.015
#: the hands' zone below the crotch line (:func:`hands_below_crotch`): how far beyond half the
#: calibrated pelvis width it starts, how far past a hand's length below the line it reaches, and
#: how far clear of both legs' predicted capsules its pixels lie (m)
_HAND_ZONE_LAT_M, _HAND_ZONE_BELOW_M, _HAND_ZONE_CLEAR_M = 0.02, 0.05, 0.03
_LEGS = ("left_leg", "right_leg")


@dataclass(frozen=True, eq=False)
class LimbCandidates:
    """A frame's limb candidates ((h, w) bool each unless said): cand, all of them; front, those in
    front of the trunk (depth slicing and in front of the head), slice_m the slicing depth reached
    (m in front of the trunk, inf when nothing); strips, the arms against the trunk's sides;
    trunk_dil, the template's trunk dilated by 1.5 cm; groups ``"arms"`` / ``"legs"`` (upper / lower
    body); side_sign per limb its signed offset (grid px, positive on its side; :func:`.line_maps`),
    under the offset below the crotch line, below_sh the offset below the shoulders along the trunk
    axis ((h, w) float each); looped / loop_px the looped arms (:func:`.loops.arm_regions`, or None)
    and their pixels (or None); z_head the head pixels' depth (m, NaN with fewer than 3)."""

    cand: np.ndarray
    front: np.ndarray
    slice_m: float
    strips: np.ndarray
    trunk_dil: np.ndarray
    groups: dict
    side_sign: dict
    under: np.ndarray
    below_sh: np.ndarray
    looped: object
    loop_px: np.ndarray | None
    z_head: float


def limb_candidates(z: np.ndarray, mask: np.ndarray, parts: dict, torso_region: np.ndarray, tp: HNTTemplate,
                    model: TrunkModel, body: BodyCalibration, s: float, yaw_cos: float, loops, noc: bool,
                    shoulders: tuple, cfg) -> LimbCandidates:
    """The frame's :class:`LimbCandidates` (module notes). z: the crop's depth (m); mask: the
    subject's pixels; parts: the template's rasterized parts; torso_region: its torso and waist;
    yaw_cos: the cosine of the trunk's turn; loops: :func:`.loops.find_loops`' (no looped arms in a
    non-occluded frame, ``noc``); shoulders: (left, right) image positions; cfg: the DetectConfig."""
    lsh, rsh = shoulders
    # -- candidates: beside the trunk (open arms, legs) and in front of it (depth slicing)
    trunk_all = parts["trunk"]
    head_mask = parts["head"] & mask
    dil = max(1, int(round(0.015 * s)))
    kern = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dil + 1, 2 * dil + 1))
    trunk_dil = cv2.dilate(trunk_all.view(np.uint8), kern).view(bool)
    outside = mask & ~trunk_dil
    # arms hanging along the trunk inside the template box: its strips beyond the calibrated chest
    strips = side_strips(mask, trunk_dil & ~head_mask, tp, body, s, yaw_cos)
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
                         torso_region, z, model, cfg.slice_min_m) if loops and not noc else None
    loop_px = looped.union(mask.shape) if looped is not None and looped.any else None
    if loop_px is not None:
        cand = cand & ~loop_px
    groups = {"arms": cand & (~below | front)}
    if not cfg.upper_only:
        groups["legs"] = cand & below & ~front
    side_sign = {"left_arm": maps[1], "right_arm": maps[2], "left_leg": maps[3], "right_leg": maps[4]}
    return LimbCandidates(cand, front, slice_m, strips, trunk_dil, groups, side_sign, under, maps[5], looped, loop_px,
                          z_head)


def side_strips(mask: np.ndarray, trunk: np.ndarray, tp: HNTTemplate, body: BodyCalibration, s: float,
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

def hands_below_crotch(legs: np.ndarray, preds: dict, under: np.ndarray, lat_hip: np.ndarray,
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
