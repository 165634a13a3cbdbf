"""Debug overlay of one analysed frame, in the manner of the thesis figures (Fig. 3.3-3.15).

Depth in grey; the segmented subject tinted; the HNT template outlined (green when accepted by
Eq. 3.14, red when rejected); limb pixels coloured by label (left arm / right arm / left leg /
right leg), brighter where depth slicing found them; the medial polylines of the limb fits; the
key-points as dots, filled when observed, hollow when predicted, coloured by how they were found.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..camera import Intrinsics
from .limb_names import LIMBS

__all__ = ["draw_overlay", "LIMB_COLOURS", "SOURCE_COLOURS"]

#: BGR colour of each limb label
LIMB_COLOURS = {"left_arm": (60, 60, 255), "right_arm": (255, 120, 40), "left_leg": (60, 200, 255),
                "right_leg": (200, 80, 200)}
#: BGR colour of the key-points by source
SOURCE_COLOURS = {"tpose": (0, 255, 0), "skeleton": (0, 255, 255), "fit": (255, 255, 0), "slice": (255, 0, 255),
                  "predicted": (160, 160, 160), "none": (0, 0, 0), "model": (255, 255, 255)}
_EDGES = ((0, 2), (0, 3), (2, 3), (2, 4), (4, 6), (3, 5), (5, 7), (2, 8), (3, 9), (8, 9), (8, 10), (10, 12),
          (9, 11), (11, 13), (1, 8), (1, 9))


def _project(p: np.ndarray, intr: Intrinsics) -> np.ndarray:
    z = p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.stack((intr.fx * p[..., 0] / z + intr.cx, intr.fy * p[..., 1] / z + intr.cy), axis=-1)


def draw_overlay(last: dict, intr: Intrinsics, depth_full: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) uint8 BGR image of the detector's last frame (``last`` = its saved analysis)."""
    H, W = intr.height, intr.width
    grid = last.get("grid")
    d = depth_full if depth_full is not None else (grid.full if grid is not None else None)
    if d is None:
        img = np.zeros((H, W, 3), np.uint8)
    else:
        valid = d > 0
        lo, hi = (float(np.percentile(d[valid], 1)), float(np.percentile(d[valid], 99))) if valid.any() else (0, 1)
        g = np.clip((d - lo) / max(hi - lo, 1e-6), 0, 1)
        g = (255 - 200 * g).astype(np.uint8)
        g[~valid] = 0
        img = cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)
    if grid is None:
        cv2.putText(img, "no person", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 255), 1, cv2.LINE_AA)
        return img
    k = grid.k
    seg = last.get("seg")
    off = last.get("off")
    # grid-label image -> full resolution
    lab = np.zeros(grid.shape, np.uint8)
    if seg is not None and seg.found:
        lab[seg.mask] = 1
    if off is not None and last.get("labels") is not None:
        u0, v0 = int(off[0]), int(off[1])
        labels = last["labels"]
        front = last.get("front")
        for i, limb in enumerate(LIMBS):
            m = labels[limb]
            hgt, wid = m.shape
            sub = lab[v0:v0 + hgt, u0:u0 + wid]
            sub[m] = 2 + 2 * i
            if front is not None:
                sub[m & front] = 3 + 2 * i
    big = cv2.resize(lab, (grid.shape[1] * k, grid.shape[0] * k), interpolation=cv2.INTER_NEAREST)
    full = np.zeros((H, W), np.uint8)
    x0, y0 = grid.origin
    hh, ww = min(big.shape[0], H - y0), min(big.shape[1], W - x0)
    full[y0:y0 + hh, x0:x0 + ww] = big[:hh, :ww]
    tint = img.astype(np.float32)
    person = full == 1
    tint[person] = 0.6 * tint[person] + 0.4 * np.array([80, 160, 80], np.float32)
    for i, limb in enumerate(LIMBS):
        col = np.array(LIMB_COLOURS[limb], np.float32)
        for code, strength in ((2 + 2 * i, 0.55), (3 + 2 * i, 0.85)):
            m = full == code
            tint[m] = (1 - strength) * tint[m] + strength * col
    img = tint.astype(np.uint8)
    sc = 16  # sub-pixel drawing shift

    def P(uv_grid):
        q = grid.to_full_px(uv_grid)
        return (int(round(q[0] * sc)), int(round(q[1] * sc)))

    tp = last.get("template")
    if tp is not None and off is not None:
        col = (0, 220, 0) if tp.accepted else (0, 0, 255)
        polys = tp.polygons()
        for name in ("torso", "neck", "waist"):
            pts = np.array([P(p + off) for p in polys[name]], np.int32)
            cv2.polylines(img, [pts], True, col, 1, cv2.LINE_AA, shift=4)
        hx, hy, r = polys["head"]
        cv2.circle(img, P(np.array([hx, hy]) + off), int(round(r * k * sc)), col, 1, cv2.LINE_AA, shift=4)
    fits = last.get("fits") or {}
    for limb, fit in fits.items():
        if fit is None or off is None or len(fit.polyline_uv) < 2:
            continue
        pts = np.array([P(p + off) for p in fit.polyline_uv], np.int32)
        cv2.polylines(img, [pts], False, LIMB_COLOURS[limb], 1, cv2.LINE_AA, shift=4)
    pts3 = last.get("points")
    if pts3 is not None:
        uv = _project(np.asarray(pts3, np.float64), intr)
        vis = last.get("visible")
        srcs = last.get("sources", ("none",) * len(uv))
        for a, b in _EDGES:
            if np.all(np.isfinite(uv[[a, b]])):
                cv2.line(img, tuple(int(round(x * sc)) for x in uv[a]), tuple(int(round(x * sc)) for x in uv[b]),
                         (230, 230, 230), 1, cv2.LINE_AA, shift=4)
        rad = max(2, int(round(min(H, W) / 120)))
        for j, q in enumerate(uv):
            if not np.all(np.isfinite(q)):
                continue
            c = SOURCE_COLOURS.get(srcs[j], (255, 255, 255))
            centre = (int(round(q[0] * sc)), int(round(q[1] * sc)))
            cv2.circle(img, centre, rad * sc, c, -1 if (vis is not None and vis[j]) else 1, cv2.LINE_AA, shift=4)
    cv2.putText(img, str(last.get("config", "")), (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1,
                cv2.LINE_AA)
    return img
