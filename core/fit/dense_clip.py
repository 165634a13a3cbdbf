"""Dense tracking of a whole clip (``depth-mocap track --method lpicp|icp|fused``).

:func:`dense_track_clip` runs :class:`~.track.DenseTracker` over every frame and returns a
:class:`DenseResult`: the detector's key-point track, the poses in the same
:class:`~depth_mocap.core.human.solve.SolveResult` form as the key-point solver (so every writer of
``track`` serves all methods), and the per-frame diagnostics of the dense methods (fitting
residual, LP integrality, hypotheses, chosen source) that ``poses.npz`` also stores
(:class:`~depth_mocap.core.human.track.DenseDiagnostics`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..human.track import DenseDiagnostics, PoseTrack
from ..kin.limits import limit_margin
from ..human.model import HumanPose
from ..human.solve import SolveResult
from ..keypoints import KeypointTrack
from ..progress import Progress
from .track import DenseConfig, DenseTracker

__all__ = ["DenseResult", "dense_track_clip", "NoPersonError"]


class NoPersonError(ConfigError):
    """No frame of the clip showed a person (so nothing could be tracked)."""


@dataclass(frozen=True, eq=False)
class DenseResult:
    """detections: the detector's :class:`KeypointTrack`; solve: the poses as a
    :class:`SolveResult`; method; per frame: fit_residual_m (RMS point-to-surface distance after
    the fit, NaN where none), fit_iterations, lp_integral (1 integral, 0 rounded, -1 no LP),
    n_hypotheses (fused), source (str: 'init', 'fit', 'none' or the winning fused hypothesis);
    timing_s per stage (totals)."""

    detections: KeypointTrack
    solve: SolveResult
    method: str
    fit_residual_m: np.ndarray
    fit_iterations: np.ndarray
    lp_integral: np.ndarray
    n_hypotheses: np.ndarray
    source: tuple[str, ...]
    timing_s: dict

    def dense_diagnostics(self) -> DenseDiagnostics:
        """The per-frame diagnostics as ``poses.npz`` stores them (:attr:`PoseTrack.dense`)."""
        return DenseDiagnostics(self.fit_residual_m, self.fit_iterations, self.lp_integral, self.n_hypotheses,
                                self.source)

    def summary_dict(self) -> dict:
        s = self.solve.summary_dict()
        lp = self.lp_integral[self.lp_integral >= 0]
        r = self.fit_residual_m[np.isfinite(self.fit_residual_m)]
        s.update({"method": self.method, "lp_integral_fraction": float(lp.mean()) if lp.size else float("nan"),
                  "fit_residual_median_m": float(np.median(r)) if r.size else float("nan"),
                  "frames_per_second": len(self.source) / max(sum(self.timing_s.values()), 1e-9)})
        return s


def _carry_poses(poses: list, models: list, new, clik_config) -> list:
    """``poses`` (each of the model ``models[i]`` it was solved with, or None) as poses of ``new``: for
    those of another model, C-CLIK from the same joint angles towards the key-points their model
    had (every key-point ``new`` has, equal weights); one solver for all of them."""
    from ..human.clik import ClikSolver
    from ..human.kinematics import forward_kinematics

    solver = None
    out = []
    for p, m in zip(poses, models):
        if p is not None and m is not new:
            solver = ClikSolver(new, clik_config) if solver is None else solver
            solver.reset(p)
            solver.solve(forward_kinematics(m, p).keypoints_m, new.keypoint_active.astype(np.float64),
                         iterations=40, tol_m=1e-4)
            p = solver.pose
        out.append(p)
    return out


def dense_track_clip(clip, config: DenseConfig | None = None, detect_config=None, debug_dir=None):
    """Track ``clip`` (a :class:`~depth_mocap.core.clip.DepthClip`) with LP-ICP, plain ICP or the
    fusion. A generator: yields :class:`Progress` ("track", frames done, total), returns a
    :class:`DenseResult`. Raises :class:`ConfigError` if the subject is never found well enough to
    initialise the model (a frame with head, shoulders and most key-points visible). With
    ``debug_dir`` the detector's overlay PNG of each frame is written there, as
    :func:`~depth_mocap.core.detect.track_clip` writes it."""
    cfg = DenseConfig() if config is None else config
    tr = DenseTracker(clip.intrinsics, cfg, detect_config)
    out_dir = None
    if debug_dir is not None:
        from ..detect.tracker import write_overlay

        out_dir = Path(debug_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
    n = len(clip)
    ts = np.asarray(clip.timestamps_s, dtype=np.float64)
    frames, poses, fits, labs, hyps, srcs, models = [], [], [], [], [], [], []
    timing: dict[str, float] = {}
    t_start = time.perf_counter()
    for i in range(n):
        t = float(ts[i]) if i < len(ts) else i / clip.fps
        f = tr.process(clip.depth_m(i), t, i)
        frames.append(f.detection)
        poses.append(f.pose)
        models.append(tr.model)
        fits.append(f.fit)
        labs.append(f.labeling)
        hyps.append(len(f.hypotheses))
        srcs.append(f.source)
        for k, v in f.timing_s.items():
            timing[k] = timing.get(k, 0.0) + v
        if out_dir is not None:
            write_overlay(tr.detector, out_dir, i)
        yield Progress("track", i + 1, n)
    seconds = time.perf_counter() - t_start
    valid = np.array([p is not None for p in poses])
    if not any(f.person_found for f in frames):
        from ..detect.tracker import no_person_message

        raise NoPersonError(no_person_message(n, tr.detector.config), setting="debug_dir")
    if not valid.any():
        raise ConfigError("the dense tracker never initialised: no frame showed the subject's head, shoulders "
                          "and most key-points; start the clip with the subject in full view (a T-pose is best)")
    cal = tr.detector.calibration
    det_track = KeypointTrack(float(clip.fps), clip.intrinsics, tuple(frames), cfg.body,
                              diagnostics={"calibration": None if cal is None else cal.as_dict(),
                                           "floor": tr.detector.floor_dict()})
    model = tr.model
    # the model is rebuilt once the subject is seen in full (or measured): the poses solved before
    # with the first model are carried onto the final one (the same key-points, as near as its
    # proportions allow), so the whole track is one body
    poses = _carry_poses(poses, models, model, tr.clik_config)
    first = int(np.flatnonzero(valid)[0])
    # frames without a pose hold the nearest earlier pose (the first valid one before it)
    filled: list[HumanPose] = []
    last = poses[first]
    for p in poses:
        last = p if p is not None else last
        filled.append(last)
    from ..human.kinematics import forward_kinematics
    from ..human.collision import capsule_distances

    kp = np.empty((n, 14, 3))
    dmin, margin = np.empty(n), np.empty(n)
    for i, p in enumerate(filled):
        st = forward_kinematics(model, p)
        kp[i] = st.keypoints_m
        dmin[i] = float(capsule_distances(model, st).distance_m.min()) if len(model.collision_pairs) else np.inf
        margin[i] = limit_margin(p.joint_angles_rad, *model.limits_rad.T, model.active_dof[6:])
    resid = np.array([f.rms_m if f is not None else np.nan for f in fits])
    iters = np.array([f.iterations if f is not None else 0 for f in fits], dtype=np.int64)
    track = PoseTrack(
        times_s=np.array([fr.time_s for fr in frames]), root_pos_m=np.stack([p.root_pos_m for p in filled]),
        root_quat_wxyz=np.stack([p.root_quat_wxyz for p in filled]),
        joint_angles_rad=np.stack([p.joint_angles_rad for p in filled]), keypoints_m=kp, min_distance_m=dmin,
        limit_margin_rad=margin, solver_steps=iters, residual_m=resid, dims=model.dims, body=cfg.body,
        diagnostics={"rate_hz": float("nan"), "fps": float(clip.fps), "method": cfg.method})
    obs = np.stack([fr.visible for fr in frames])
    conf = np.stack([fr.confidence for fr in frames])
    solve = SolveResult(poses=track, model=model, dims_source="calibration" if cal is not None else "height",
                        start_frame=first, pose_valid=valid, observed=obs, confidence=conf,
                        init_residual_m=float("nan"), seconds=seconds, steps=int(iters.sum()),
                        tracking_seconds=seconds)
    lp = np.array([-1 if L is None else int(L.integral) for L in labs], dtype=np.int64)
    return DenseResult(det_track, solve, cfg.method, resid, iters, lp, np.array(hyps, dtype=np.int64), tuple(srcs),
                       timing)
