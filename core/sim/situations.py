"""Situation tests on a motion's 22 standard joints (world, z up, metres; (N, 22, 3)): when the
feet or the forearms cross, a wrist is behind the trunk, the hands touch over the head, the hands
are on the hips (akimbo), how far the trunk leans; each returns a per-frame mask or value. The
scenarios of :mod:`.scenarios` find their windows with them and the tests check their clips.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from ..motion import STANDARD_INDEX, heading_yaw_rad

__all__ = ["body_axes", "feet_crossed", "wrists_crossed_in_front", "wrist_behind_torso",
           "hands_over_head_together", "akimbo", "trunk_lean_deg"]

_J = STANDARD_INDEX


def body_axes(standard_positions_m: np.ndarray, yaw_rad: float | None = None) -> np.ndarray:
    """(3, 3) rows = the body's left, forward, up (world) at ``yaw_rad`` (None = frame 0's heading)."""
    P = np.asarray(standard_positions_m, dtype=np.float64)
    y = float(heading_yaw_rad(P[0])) if yaw_rad is None else float(yaw_rad)
    return np.array([[-math.sin(y), math.cos(y), 0.0], [math.cos(y), math.sin(y), 0.0], [0.0, 0.0, 1.0]])


def _local(P: np.ndarray, name: str, axes: np.ndarray) -> np.ndarray:
    """(N, 3) (left, forward, up) of joint ``name`` relative to the chest."""
    return (P[:, _J[name]] - P[:, _J["chest"]]) @ axes.T


def feet_crossed(standard_positions_m: np.ndarray, yaw_rad: float | None = None) -> np.ndarray:
    """(N,) bool: the left ankle is right of the right ankle in the camera's body frame."""
    P = np.asarray(standard_positions_m, dtype=np.float64)
    ax = body_axes(P, yaw_rad)
    return _local(P, "left_ankle", ax)[:, 0] < _local(P, "right_ankle", ax)[:, 0]


def wrists_crossed_in_front(standard_positions_m: np.ndarray, yaw_rad: float | None = None) -> np.ndarray:
    """(N,) bool: wrists crossed (left right of right), both >= 8 cm before the chest, below the neck."""
    P = np.asarray(standard_positions_m, dtype=np.float64)
    ax = body_axes(P, yaw_rad)
    lw, rw = _local(P, "left_wrist", ax), _local(P, "right_wrist", ax)
    neck = _local(P, "neck", ax)[:, 2]
    return (lw[:, 0] < rw[:, 0]) & (lw[:, 1] > 0.08) & (rw[:, 1] > 0.08) & (lw[:, 2] < neck) & (rw[:, 2] < neck)


def wrist_behind_torso(standard_positions_m: np.ndarray, side: str = "right",
                       yaw_rad: float | None = None) -> np.ndarray:
    """(N,) bool: the ``side`` wrist is >= 6 cm behind the chest centre and within 15 cm of the midline."""
    if side not in ("left", "right"):
        raise ConfigError(f"side must be 'left' or 'right', got {side!r}")
    P = np.asarray(standard_positions_m, dtype=np.float64)
    w = _local(P, f"{side}_wrist", body_axes(P, yaw_rad))
    return (w[:, 1] < -0.06) & (np.abs(w[:, 0]) < 0.15)


def hands_over_head_together(standard_positions_m: np.ndarray, max_gap_m: float = 0.12) -> np.ndarray:
    """(N,) bool: both wrists above the top of the head and less than ``max_gap_m`` apart."""
    P = np.asarray(standard_positions_m, dtype=np.float64)
    top = P[:, _J["head_top"], 2]
    gap = np.linalg.norm(P[:, _J["left_wrist"]] - P[:, _J["right_wrist"]], axis=1)
    return (P[:, _J["left_wrist"], 2] > top) & (P[:, _J["right_wrist"], 2] > top) & (gap < max_gap_m)


def akimbo(standard_positions_m: np.ndarray, yaw_rad: float | None = None) -> np.ndarray:
    """(N,) bool: hands on the hips: each wrist within 10 cm of the pelvis height, 10-25 cm to its own side of
    the pelvis, its elbow at least 8 cm farther out (in the camera's body frame)."""
    P = np.asarray(standard_positions_m, dtype=np.float64)
    ax = body_axes(P, yaw_rad)
    pel = _local(P, "pelvis", ax)
    ok = np.ones(len(P), bool)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        w = _local(P, f"{side}_wrist", ax) - pel
        e = _local(P, f"{side}_elbow", ax) - pel
        ok &= (np.abs(w[:, 2]) < 0.10) & (sign * w[:, 0] > 0.10) & (sign * w[:, 0] < 0.25) \
            & (sign * e[:, 0] > sign * w[:, 0] + 0.08)
    return ok


def trunk_lean_deg(standard_positions_m: np.ndarray) -> np.ndarray:
    """(N,) angle (degrees) of the line from the pelvis to the neck from the world's up (+z)."""
    t = standard_positions_m[:, _J["neck"]] - standard_positions_m[:, _J["pelvis"]]
    cos = t[:, 2] / np.maximum(np.linalg.norm(t, axis=1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _span(mask: np.ndarray, what: str) -> tuple[int, int]:
    """[first, last + 1) of the True frames; ConfigError when there are none."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        raise ConfigError(f"internal: the scenario's motion never shows {what}")  # pragma: no cover
    return int(idx[0]), int(idx[-1]) + 1
