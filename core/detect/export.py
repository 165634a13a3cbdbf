"""Key-point export (thesis Fig. 3.1 step 11, Table 6.1) and temporal prediction.

3D positions are read from the depth robustly: a key-point's depth is the median of many valid
depths on its body part (or the trunk's fitted surface), never one pixel, and it is then moved
*into* the body along its viewing ray (joint centres lie behind the visible surface) by the part's
half depth from the body calibration. A key-point that is not observed in a frame gets the best
estimate available, with ``visible=False``, source ``"predicted"`` and a lower confidence:

- relative to its root (elbows / wrists to the shoulder, knees / ankles to the hip), extrapolated
  at constant velocity that decays by ``predict_decay`` per frame, so a hidden hand follows the
  walking body;
- without any history, a neutral pose from the limb geometry (arms and legs hanging along the
  trunk axis with the calibrated lengths).
"""
from __future__ import annotations

import numpy as np

from ..keypoints import KEYPOINT_NAMES

__all__ = ["KeypointHistory", "ROOT_OF", "SOURCE_CONFIDENCE"]

N_KP = len(KEYPOINT_NAMES)
#: root key-point of each key-point for relative prediction (-1 = absolute)
ROOT_OF = np.array([-1, -1, -1, -1, 2, 3, 2, 3, -1, -1, 8, 9, 8, 9])
#: confidence of an observed key-point by how it was found
SOURCE_CONFIDENCE = {"tpose": 0.95, "skeleton": 0.9, "fit": 0.8, "slice": 0.7}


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
        jump = np.linalg.norm(off - pred, axis=1)
        limit = max_jump_m + 2.0 * np.linalg.norm(self.vel, axis=1) * dt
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
        out = np.array(points, dtype=np.float64)
        predicted = np.zeros(N_KP, bool)
        conf_scale = np.ones(N_KP)
        # absolute key-points first, then the ones relative to them
        for pass_roots in (True, False):
            for j in range(N_KP):
                root = ROOT_OF[j]
                if (root < 0) != pass_roots:
                    continue
                root_now = None if root < 0 else out[root]
                if observed[j]:
                    new_off = out[j] if root < 0 else out[j] - root_now
                    if np.all(np.isfinite(new_off)) and np.all(np.isfinite(self.offset[j])) and dt > 0 \
                            and self.n_missed[j] == 0:
                        v = (new_off - self.offset[j]) / dt
                        self.vel[j] = 0.5 * self.vel[j] + 0.5 * v
                    elif self.n_missed[j] > 0:
                        self.vel[j] = 0.0
                    self.offset[j] = new_off
                    self.last_seen_s[j] = t
                    self.n_missed[j] = 0
                    continue
                predicted[j] = True
                self.n_missed[j] += 1
                have = np.all(np.isfinite(self.offset[j])) and (t - self.last_seen_s[j]) <= max_predict_s + 1e-9
                if have and (root < 0 or np.all(np.isfinite(root_now))):
                    self.vel[j] *= decay
                    self.offset[j] = self.offset[j] + self.vel[j] * dt
                    out[j] = self.offset[j] if root < 0 else root_now + self.offset[j]
                    conf_scale[j] = 0.5 * decay ** min(self.n_missed[j], 30)
                elif neutral is not None and np.all(np.isfinite(neutral[j])):
                    out[j] = neutral[j]
                    if root >= 0 and np.all(np.isfinite(root_now)) and np.all(np.isfinite(neutral[root])):
                        out[j] = root_now + (neutral[j] - neutral[root])
                    conf_scale[j] = 0.1
                elif np.all(np.isfinite(self.offset[j])) and (root < 0 or np.all(np.isfinite(root_now))):
                    out[j] = self.offset[j] if root < 0 else root_now + self.offset[j]  # hold
                    conf_scale[j] = 0.05
                else:
                    out[j] = np.nan
                    conf_scale[j] = 0.0
        self.pos = out.copy()
        self.last_t = t
        return out, predicted, conf_scale
