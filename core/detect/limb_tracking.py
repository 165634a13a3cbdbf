"""The limbs from frame to frame (thesis Sec. 3.2.6-3.2.7, Eq. 3.16-3.25): each limb's prediction from
the skeleton or last frame's chain (:func:`predict_limb`), the frame's labelling of the candidates
(:func:`label_frame_limbs`: the hands below the crotch line, the front slope, the Bayesian labels of
:func:`.limb_labels.label_limbs` and the looped arms), and the per-limb fit with the occlusion states
of Eq. 3.22-3.23 that update each limb's :class:`LimbState` (:func:`fit_frame_limbs`).

Image positions are grid-crop pixels (:mod:`.grid`), 3D points camera-frame metres; ``s`` is grid
px per metre.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .body import BodyCalibration
from .crop_geometry import _quarter_points
from .grid import WorkGrid
from .limb_candidates import LimbCandidates, hands_below_crotch
from .limb_fit import fit_limbs
from .limb_labels import LimbPrediction, depth_histogram, front_depth_slope, label_limbs
from .limb_names import LIMB_KEYPOINTS
from .loops import wrist_at_contact
from .skeleton import SkeletonAnalysis

__all__ = ["LimbState", "predict_limb", "label_frame_limbs", "fit_frame_limbs"]

_ARMS = ("left_arm", "right_arm")


@dataclass
class LimbState:
    """Last frame's configuration of one limb (camera metres)."""

    chain_cam: np.ndarray | None = None   # (4, 3) root, middle, end, tip
    visible: bool = False                 # O^{t-1} = 0
    hist: np.ndarray | None = None        # depth histogram relative to the root (Eq. 3.17)
    last_seen_s: float = -math.inf


def predict_limb(limb: str, state: LimbState, grid: WorkGrid, off: np.ndarray, root: tuple, body: BodyCalibration,
                 s: float, ana: SkeletonAnalysis, facing: int, time_s: float, axis: np.ndarray | None,
                 predict_max_s: float) -> LimbPrediction | None:
    """The limb's expected 2D chain in the crop: the skeleton branch in a non-occluded frame,
    else last frame's chain (``state``) moved with its root (Eq. 3.16's X~^t), while it was seen
    within ``predict_max_s``; else hanging from the root along the trunk ``axis`` (image up, (2,);
    None: the image's up). root: (grid-crop px (2,), camera point (3,)); s: grid px per metre."""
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
    st = state
    if not np.isfinite(root_cam).all():
        return None
    tracked = st.chain_cam is not None and st.visible and (time_s - st.last_seen_s) <= predict_max_s
    if tracked:
        chain = st.chain_cam - st.chain_cam[0] + root_cam  # moved with the root
        uv = grid.project(chain) - off
    else:
        uv = None
    if uv is None or not np.isfinite(uv).all():
        # neutral guess: hanging from the root along the trunk axis (spatial context only)
        down = -axis if axis is not None else np.array([0.0, 1.0])
        lens = np.array([0.0, body.upper_arm_m, body.upper_arm_m + body.forearm_m, body.arm_m] if is_arm
                        else [0.0, body.thigh_m, body.thigh_m + body.shin_m, body.leg_m]) * s
        uv = root_uv[None] + down[None] * lens[:, None]
        return LimbPrediction(uv, r_px * 1.5, None, False, full_area, float(root_cam[2]))
    step = uv[1:] - uv[:-1]  # = np.diff(uv, axis=0)
    seglen = np.hypot(step[:, 0], step[:, 1])
    area = float(np.add.reduce(2 * r_px * seglen))  # = np.sum
    return LimbPrediction(uv, r_px, st.hist, True, max(area, 0.25 * full_area), float(root_cam[2]))


def label_frame_limbs(cands: LimbCandidates, z: np.ndarray, P: np.ndarray, mask: np.ndarray, tp, preds: dict,
                      body: BodyCalibration, s: float, cfg) -> tuple[dict, dict]:
    """The limbs' labels ((h, w) bool per limb) from the frame's candidates ``cands`` and the limbs'
    predictions ``preds``, and which arms are looped (limb -> the loop's kind). z, P: the crop's
    depth (m) and camera points; mask: the subject's pixels; cfg: the DetectConfig."""
    front, groups, side_sign, under = cands.front, dict(cands.groups), cands.side_sign, cands.under
    below_sh, looped, loop_px, cand = cands.below_sh, cands.looped, cands.loop_px, cands.cand
    f = tp.facing
    # in front of the trunk and 15 cm below the shoulders (a forearm held in front, not a hand
    # raised to the face, which recedes towards the face): the side it recedes to, its elbow's
    below_sh = below_sh > 0.15 * s
    slope = front_depth_slope(z, front & below_sh, f * tp.side)
    if "legs" in groups:
        hands = hands_below_crotch(groups["legs"], preds, under, side_sign["left_leg"], body, s)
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
    return labels, loop_limb


def fit_frame_limbs(labels: dict, loop_limb: dict, cands: LimbCandidates, preds: dict, roots: dict, P: np.ndarray,
                    z: np.ndarray, body: BodyCalibration, px_m: float, bridge: bool, noc: bool, trunk_src: str,
                    states: dict, points: np.ndarray, observed: np.ndarray, sources: list, time_s: float, cfg
                    ) -> tuple[dict, dict]:
    """Each predicted limb's fit (:func:`.limb_fit.fit_limbs`) and occlusion state (Eq. 3.22-3.23: a
    limb is visible when enough of its predicted area is labelled): a visible limb's reliable joints go
    into ``points`` / ``observed`` / ``sources``, its chain and depth histogram into its
    :class:`LimbState` (``states``), an occluded one's state says not visible. bridge: the arms may
    join their unreached blobs (a trusted trunk); noc: a non-occluded frame; px_m: grid pixel size (m).
    Returns (fits of the visible limbs, else None; per limb its diagnostics)."""
    front, strips, trunk_dil, looped, loop_px = cands.front, cands.strips, cands.trunk_dil, cands.looped, cands.loop_px
    has_z = z > 0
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
                         bridge=bridge)  # a poor template's trunk is no barrier to trust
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
        st = states[limb]
        if vis:
            src = trunk_src if noc else ("slice" if from_front > 0.5 else "fit")
            if limb in loop_limb and not noc:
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
    return fits, limb_info
