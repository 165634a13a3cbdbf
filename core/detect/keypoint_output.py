"""Key-point output (thesis Fig. 3.1 step 11, Table 6.1) and temporal prediction.

3D positions are read from the depth robustly: a key-point's depth is the median of many valid
depths on its body part (or the trunk's fitted surface), never one pixel, and it is then moved
*into* the body along its viewing ray (joint centres lie behind the visible surface) by the part's
half depth from the body calibration. A key-point that is not observed in a frame gets the best
estimate available, with ``visible=False``, source ``"predicted"`` and a lower confidence:

- relative to its root (elbows / wrists to the shoulder, knees / ankles to the hip), extrapolated
  at constant velocity that decays by ``predict_decay`` per frame, so a hidden hand follows the
  walking body; a hidden wrist / ankle whose elbow / knee is observed hangs from that joint instead
  (:meth:`KeypointHistory.attach_ends`: its last offset from it, else the neutral lower segment);
- without any history, a neutral pose from the limb geometry (arms and legs hanging along the
  trunk axis with the calibrated lengths).

An observed key-point's confidence is its source's (:data:`SOURCE_CONFIDENCE`) times this frame's
evidence (:func:`evidence_factor`: segment length against the calibration, no floating in front of
the measured surface), so it ranks the 3D error better than the source alone.
"""
from __future__ import annotations

import math

import numpy as np

from ..keypoints import KEYPOINT_NAMES
from ..vecmath import row_norms
from .accel import compiled
from .limb_names import LIMB_KEYPOINTS

__all__ = ["KeypointHistory", "ROOT_OF", "SEGMENT_PARENT", "SOURCE_CONFIDENCE", "evidence_factor", "border_cut",
           "output_keypoints", "neutral_pose"]

N_KP = len(KEYPOINT_NAMES)
_HEAD, _WAIST, _LSH, _RSH = 0, 1, 2, 3
_ARMS = ("left_arm", "right_arm")
#: root key-point of each key-point for relative prediction (-1 = absolute)
ROOT_OF = np.array([-1, -1, -1, -1, 2, 3, 2, 3, -1, -1, 8, 9, 8, 9])
_ROOTS = ROOT_OF.tolist()
_ENDS = ((6, 4), (7, 5), (12, 10), (13, 11))  # (wrist / ankle, its elbow / knee)
#: limb ends (wrists, ankles): at a border the silhouette is cut by, they are where the limb leaves
#: the image, not where it ends
_END_JOINTS = (6, 7, 12, 13)
#: how near (work-grid pixels) an image edge a limb end counts as at the border
BORDER_PX = 1.5
#: an observed key-point with no silhouette pixel within this distance (metres in the image plane at
#: its depth) is off the body: a joint centre lies inside the body, its image on the body's image
OFF_SILHOUETTE_M = 0.06
#: confidence of an observed key-point by how it was found
SOURCE_CONFIDENCE = {"tpose": 0.95, "skeleton": 0.9, "fit": 0.8, "slice": 0.7}


def _finite3(p) -> bool:
    return math.isfinite(p[0]) and math.isfinite(p[1]) and math.isfinite(p[2])


class KeypointHistory:
    """Last observations of the 14 key-points and their velocities (mutable, owned by the detector).

    pos: (14, 3) last estimate (camera metres, NaN = none); offset: (14, 3) last observed offset
    from the root key-point (:data:`ROOT_OF`); vel: (14, 3) metres / second of the offset (or of the
    position for absolute key-points); last_seen_s: (14,) time of the last observation;
    n_missed: (14,) frames since then.
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.pos = np.full((N_KP, 3), np.nan)
        self.offset = np.full((N_KP, 3), np.nan)
        self.vel = np.zeros((N_KP, 3))
        self.last_seen_s = np.full(N_KP, -np.inf)
        self.n_missed = np.zeros(N_KP, np.int64)
        self.last_t = None
        self.end_offset = np.full((N_KP, 3), np.nan)   # wrist - elbow, ankle - knee when both were seen
        self.end_seen_s = np.full(N_KP, -np.inf)

    def gate(self, t: float, points: np.ndarray, observed: np.ndarray, max_jump_m: float) -> np.ndarray:
        """Observations that jump implausibly far from their prediction (relative to the root, so a
        moving body does not count) since the last frame: (14,) bool, True = rejected. A key-point is
        gated at most once in a row, so a real sudden change is accepted on the next frame."""
        out = np.zeros(N_KP, bool)
        if self.last_t is None:
            return out
        dt = float(np.clip(t - self.last_t, 0.0, 1.0))
        rel = ROOT_OF >= 0
        roots = np.where(rel, ROOT_OF, 0)
        off = points - points[roots]
        pred = self.offset + self.vel * dt
        jump = row_norms(off - pred)  # = np.linalg.norm(..., axis=1)
        limit = max_jump_m + 2.0 * row_norms(self.vel) * dt
        ok = rel & observed & (self.n_missed == 0) & np.all(np.isfinite(self.offset), axis=1) \
            & np.all(np.isfinite(off), axis=1)
        out[ok] = jump[ok] > limit[ok]
        return out

    def update(self, t: float, points: np.ndarray, observed: np.ndarray, decay: float, max_predict_s: float,
               neutral: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Merge this frame's observations; returns (points, predicted, confidence scale).

        points: (14, 3) observed positions (NaN where not observed); observed: (14,) bool;
        neutral: (14, 3) geometric fallback (or None). Predicted rows get the decayed
        constant-velocity estimate, or the neutral pose when there is no history.
        """
        dt = 0.0 if self.last_t is None else float(np.clip(t - self.last_t, 0.0, 1.0))
        # 14 rows of 3: plain Python floats are much faster here than numpy's per-call overhead
        # (same IEEE operations, same results)
        out = np.array(points, dtype=np.float64).tolist()
        obs = [bool(o) for o in observed]
        nrm = None if neutral is None else np.asarray(neutral, dtype=np.float64).tolist()
        off, vel = self.offset.tolist(), self.vel.tolist()
        seen, missed = self.last_seen_s.tolist(), self.n_missed.tolist()
        predicted = [False] * N_KP
        conf_scale = [1.0] * N_KP
        fin = _finite3
        # absolute key-points first, then the ones relative to them
        for pass_roots in (True, False):
            for j in range(N_KP):
                root = _ROOTS[j]
                if (root < 0) != pass_roots:
                    continue
                root_now = None if root < 0 else out[root]
                if obs[j]:
                    new_off = out[j] if root < 0 else [a - b for a, b in zip(out[j], root_now)]
                    if fin(new_off) and fin(off[j]) and dt > 0 and missed[j] == 0:
                        vel[j] = [0.5 * w + 0.5 * ((a - b) / dt) for w, a, b in zip(vel[j], new_off, off[j])]
                    elif missed[j] > 0:
                        vel[j] = [0.0, 0.0, 0.0]
                    off[j] = list(new_off)
                    seen[j] = t
                    missed[j] = 0
                    continue
                predicted[j] = True
                missed[j] += 1
                have = fin(off[j]) and (t - seen[j]) <= max_predict_s + 1e-9
                if have and (root < 0 or fin(root_now)):
                    vel[j] = [w * decay for w in vel[j]]
                    off[j] = [o + w * dt for o, w in zip(off[j], vel[j])]
                    out[j] = list(off[j]) if root < 0 else [r + o for r, o in zip(root_now, off[j])]
                    conf_scale[j] = float(0.5 * decay ** np.int64(min(missed[j], 30)))  # numpy's power, as before
                elif nrm is not None and fin(nrm[j]):
                    out[j] = list(nrm[j])
                    if root >= 0 and fin(root_now) and fin(nrm[root]):
                        out[j] = [r + (a - b) for r, a, b in zip(root_now, nrm[j], nrm[root])]
                    conf_scale[j] = 0.1
                elif fin(off[j]) and (root < 0 or fin(root_now)):
                    out[j] = list(off[j]) if root < 0 else [r + o for r, o in zip(root_now, off[j])]  # hold
                    conf_scale[j] = 0.05
                else:
                    out[j] = [math.nan, math.nan, math.nan]
                    conf_scale[j] = 0.0
        self.offset = np.array(off, dtype=np.float64)
        self.vel = np.array(vel, dtype=np.float64)
        self.last_seen_s = np.array(seen, dtype=np.float64)
        self.n_missed = np.array(missed, dtype=np.int64)
        out = np.array(out, dtype=np.float64)
        predicted = np.array(predicted)
        conf_scale = np.array(conf_scale)
        self.pos = out.copy()
        self.last_t = t
        return out, predicted, conf_scale

    def attach_ends(self, t: float, out: np.ndarray, observed: np.ndarray, max_predict_s: float,
                    neutral: np.ndarray | None) -> np.ndarray:
        """After :meth:`update`: a hidden wrist / ankle whose elbow / knee is observed this frame hangs
        from that joint: its last seen offset from it (within ``max_predict_s``), else the neutral
        pose's lower segment; not from the shoulder / hip as :meth:`update` predicts it, which can
        leave it far from an elbow that moved while the hand was hidden (an arm coming back from
        behind the back). Updates the remembered offsets; returns ``out`` with those rows replaced."""
        for j, p in _ENDS:
            if not observed[p] or not np.all(np.isfinite(out[p])):
                continue
            if observed[j]:
                self.end_offset[j] = out[j] - out[p]
                self.end_seen_s[j] = t
            elif np.all(np.isfinite(self.end_offset[j])) and t - self.end_seen_s[j] <= max_predict_s + 1e-9:
                out[j] = out[p] + self.end_offset[j]
            elif neutral is not None and np.all(np.isfinite(neutral[j])) and np.all(np.isfinite(neutral[p])):
                out[j] = out[p] + (neutral[j] - neutral[p])
        return out


#: parent key-point of each limb key-point for the segment-length check (-1 = none): elbows ->
#: shoulders, wrists -> elbows, knees -> hips, ankles -> knees
SEGMENT_PARENT = np.array([-1, -1, -1, -1, 2, 3, 4, 5, -1, -1, 8, 9, 10, 11])
#: 3 x 3 pixel neighbourhood (column, row offsets) of the free-space check
_NB_U, _NB_V = (a.ravel()[None] for a in np.meshgrid(np.arange(-1, 2), np.arange(-1, 2)))


def evidence_factor(points: np.ndarray, observed: np.ndarray, segment_m: np.ndarray, depth_m: np.ndarray,
                    fx: float, fy: float, cx: float, cy: float, *, length_tol_m: float = 0.03,
                    length_scale_m: float = 0.05, front_tol_m: float = 0.04, front_scale_m: float = 0.08,
                    floor: float = 0.25) -> np.ndarray:
    """Per-frame evidence that each observed key-point is where it was put: (14,) factor in
    [floor, 1] that scales its source confidence (:data:`SOURCE_CONFIDENCE`).

    points: (14, 3) camera metres (NaN where not observed); observed: (14,) bool; segment_m: (14,)
    expected length of the segment to :data:`SEGMENT_PARENT` (calibrated upper arm, forearm, thigh,
    shin; NaN = no check); depth_m: (h, w) depth image the points were read from (0 = invalid),
    with pinhole fx, fy, cx, cy in its pixels. Two cheap checks, each a Cauchy-like weight
    ``1 / (1 + (excess / scale)^2)`` that stays 1 within its tolerance:

    - segment length: ``| |p_j - p_parent| - L_j |`` beyond ``length_tol_m`` (both observed);
    - free space: a joint centre lies on or behind the visible surface (Sec. 3.2.8 reads depth and
      moves it into the body), so the nearest surface around its pixel (3 x 3 neighbourhood, so a
      point on the silhouette's edge is not punished) lying more than ``front_tol_m`` *behind*
      it means the point floats in empty space in front of what the camera saw.
    A point off the image or without valid depth around it gets no free-space evidence (1).
    """
    P = np.asarray(points, dtype=np.float64)
    obs = np.asarray(observed, dtype=bool) & np.all(np.isfinite(P), axis=1)
    kern = compiled(_evidence_loop)
    if kern is not None:
        return kern(np.ascontiguousarray(P), obs, np.asarray(segment_m, dtype=np.float64), depth_m, float(fx), float(fy),
                    float(cx), float(cy), length_tol_m, length_scale_m, front_tol_m, front_scale_m, floor, SEGMENT_PARENT)
    f = np.ones(N_KP)
    # (a) segment-length consistency
    par = SEGMENT_PARENT
    has = (par >= 0) & obs & obs[np.where(par >= 0, par, 0)] & np.isfinite(segment_m)
    if has.any():
        L = row_norms(P[has] - P[par[has]])  # = np.linalg.norm(..., axis=1)
        excess = np.maximum(np.abs(L - segment_m[has]) - length_tol_m, 0.0)
        f[has] *= 1.0 / (1.0 + (excess / length_scale_m) ** 2)
    # (b) free space in front of the measured surface
    h, w = depth_m.shape
    z = P[:, 2]
    front = obs & (z > 1e-3)
    if front.any():
        zf = z[front]
        u = np.rint(fx * P[front, 0] / zf + cx).astype(np.int64)
        v = np.rint(fy * P[front, 1] / zf + cy).astype(np.int64)
        uu, vv = u[:, None] + _NB_U, v[:, None] + _NB_V
        inside = (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
        d = np.where(inside, depth_m[np.clip(vv, 0, h - 1), np.clip(uu, 0, w - 1)], 0.0).astype(np.float64)
        d = np.where(d > 0, d, np.inf).min(axis=1)     # nearest valid surface around the pixel
        excess = np.where(np.isfinite(d), np.maximum(d - zf - front_tol_m, 0.0), 0.0)
        f[front] *= 1.0 / (1.0 + (excess / front_scale_m) ** 2)
    return floor + (1.0 - floor) * f


def _evidence_loop(P, obs, segment_m, depth_m, fx, fy, cx, cy, length_tol_m, length_scale_m, front_tol_m,
                   front_scale_m, floor, parent):
    """numba kernel of :func:`evidence_factor`, key-point by key-point, each value by the array
    form's operations in its order."""
    n = P.shape[0]
    h, w = depth_m.shape
    f = np.ones(n)
    for j in range(n):  # (a) segment-length consistency
        p = parent[j]
        if p >= 0 and obs[j] and obs[p] and np.isfinite(segment_m[j]):
            dx = P[j, 0] - P[p, 0]
            dy = P[j, 1] - P[p, 1]
            dz = P[j, 2] - P[p, 2]
            L = math.sqrt((dx * dx + dy * dy) + dz * dz)
            excess = abs(L - segment_m[j]) - length_tol_m
            if not excess > 0.0:
                excess = 0.0
            q = excess / length_scale_m
            f[j] = f[j] * (1.0 / (1.0 + q * q))
    for j in range(n):  # (b) free space in front of the measured surface
        z = P[j, 2]
        if not (obs[j] and z > 1e-3):
            continue
        ru = np.rint(fx * P[j, 0] / z + cx)
        rv = np.rint(fy * P[j, 1] / z + cy)
        d = np.inf
        for dv in range(-1, 2):
            for du in range(-1, 2):
                uu = ru + du
                vv = rv + dv
                if uu >= 0 and uu < w and vv >= 0 and vv < h:
                    val = np.float64(depth_m[int(vv), int(uu)])
                    if val > 0 and val < d:
                        d = val
        excess = 0.0
        if np.isfinite(d):
            excess = d - z - front_tol_m
            if not excess > 0.0:
                excess = 0.0
        q = excess / front_scale_m
        f[j] = f[j] * (1.0 / (1.0 + q * q))
    out = np.empty(n)
    for j in range(n):
        out[j] = floor + (1.0 - floor) * f[j]
    return out



def border_cut(points: np.ndarray, observed: np.ndarray, mask: np.ndarray, intr) -> np.ndarray:
    """(14,) bool: observed key-points the image border makes unreliable (Sec. 3.2.2 takes the
    silhouette's outline for the body's; at the image border it is not):

    - any key-point that projects outside the image (a trunk cut off at the bottom edge puts the
      hips below it: the template ran down to the border);
    - any key-point whose pixel has no silhouette pixel within :data:`OFF_SILHOUETTE_M` at its depth
      (a joint centre lies inside the body, so its image lies on the body's image);
    - a wrist or ankle within :data:`BORDER_PX` work-grid pixels of an edge that the silhouette
      (``mask`` (H, W) bool, the work grid ``intr``'s size) touches there: the limb leaves the frame,
      it does not end in a hand or foot.
    """
    P = np.asarray(points, dtype=np.float64)
    out = np.zeros(len(P), dtype=bool)
    obs = np.asarray(observed, dtype=bool) & np.isfinite(P).all(1) & (P[:, 2] > 0)
    if not obs.any():
        return out
    idx = np.flatnonzero(obs)
    u = intr.fx * P[idx, 0] / P[idx, 2] + intr.cx
    v = intr.fy * P[idx, 1] / P[idx, 2] + intr.cy
    w, h = intr.width, intr.height
    outside = (u < -0.5) | (u > w - 0.5) | (v < -0.5) | (v > h - 0.5)
    out[idx[outside]] = True
    m = np.asarray(mask, dtype=bool)
    touches = (m[:, 0].any(), m[:, -1].any(), m[0].any(), m[-1].any())   # left, right, top, bottom
    r_px = np.maximum(np.ceil(OFF_SILHOUETTE_M * intr.fx / P[idx, 2]), 1).astype(np.int64)
    for k, j in enumerate(idx):
        if outside[k]:
            continue
        # a joint centre lies inside the body: its image lies on the silhouette (up to r pixels at an
        # edge); one that does not is contradicted by what the camera saw there
        ui, vi, r = int(round(u[k])), int(round(v[k])), int(r_px[k])
        if not m[max(vi - r, 0):vi + r + 1, max(ui - r, 0):ui + r + 1].any():
            out[j] = True
            continue
        if j not in _END_JOINTS:
            continue
        near = (touches[0] and u[k] < BORDER_PX, touches[1] and u[k] > w - 1 - BORDER_PX,
                touches[2] and v[k] < BORDER_PX, touches[3] and v[k] > h - 1 - BORDER_PX)
        out[j] = any(near)
    return out

def output_keypoints(hist: KeypointHistory, points: np.ndarray, observed: np.ndarray, sources: list,
                     seg_mask: np.ndarray, grid, body, accepted: bool, time_s: float, cfg
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The frame's key-points as the detector reports them (module notes): the observed ``points``
    (14, 3) camera metres / ``observed`` (14,) less those cut by the image border (of the subject's
    mask ``seg_mask`` on the working grid ``grid``) or jumping away from their history, the others
    predicted by ``hist`` (or the :func:`neutral_pose`), the confidences from each source times the
    frame's evidence (a template not ``accepted``: 0.6 of it). ``points``, ``observed`` and
    ``sources`` (the observed ones' sources; "predicted" / "none" written for the others) are
    updated in place. Returns (points (14, 3), visible (14,), confidence (14,))."""
    # -- with temporal prediction (module notes)
    if cfg.upper_only:
        observed[8:] = False
    cut = border_cut(points, observed, seg_mask, grid.intr)
    if cut.any():   # the image border is not the body's outline: predicted there, not observed
        observed &= ~cut
        points[cut] = np.nan
    gated = hist.gate(time_s, points, observed, 0.25)
    if gated.any():
        observed &= ~gated
        points[gated] = np.nan
    neutral = None if observed[: (8 if cfg.upper_only else N_KP)].all() else \
        neutral_pose(points, body)
    out, predicted, scale = hist.update(time_s, points, observed, cfg.predict_decay, cfg.predict_max_s, neutral)
    out = hist.attach_ends(time_s, out, observed, cfg.predict_max_s, neutral)
    if cfg.upper_only:
        out[8:] = np.nan
        predicted[8:] = False
        scale[8:] = 0.0
    conf = np.zeros(N_KP)
    vis = observed.copy()
    # how it was found, times this frame's evidence (segment lengths, free space; module notes)
    seg_len = np.full(N_KP, np.nan)
    seg_len[[4, 5]], seg_len[[6, 7]] = body.upper_arm_m, body.forearm_m
    seg_len[[10, 11]], seg_len[[12, 13]] = body.thigh_m, body.shin_m
    gi = grid.intr
    evidence = evidence_factor(points, observed, seg_len, grid.depth_m, gi.fx, gi.fy, gi.cx, gi.cy)
    for j in range(N_KP):
        if vis[j]:
            conf[j] = SOURCE_CONFIDENCE.get(sources[j], 0.7) * (1.0 if accepted else 0.6) * float(evidence[j])
        elif np.isfinite(out[j]).all():
            sources[j] = "predicted"
            conf[j] = min(max(float(scale[j]), 0.0), 1.0) * 0.6  # np.clip of a float
        else:
            sources[j] = "none"
            out[j] = np.nan
    return out, vis, conf


def neutral_pose(points: np.ndarray, body) -> np.ndarray:
    """Arms and legs hanging along the trunk axis (3D), the fallback of unobserved limbs: (14, 3)
    camera metres from the observed trunk ``points`` (14, 3) and the body's segment lengths
    (``body``, a BodyCalibration); NaN rows where there is no root."""
    out = np.full((N_KP, 3), np.nan)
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
