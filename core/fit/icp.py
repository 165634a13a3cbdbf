"""Model fitting as local optimisation (thesis Sec. 5.2.3, Eq. 5.7, Fig. 5.7) under the joint limits
and the self-collision constraint of C-CLIK.

Each data point is paired with the closest point of the skin (:mod:`.skin`) *on the part it was
labelled with* (Sec. 5.2.2), so correspondences never jump between an arm and the chest. The pose
update is the damped least-squares step of Fig. 5.7,

    dq = (J^T W J + lambda^2 I)^-1 J^T W dE,

on point-to-plane residuals ``n^T (p - v)`` (faster convergence than the point-to-point form of the
figure; the two agree at the optimum), with Huber weights ``W`` against outliers and rows that push
apart overlapping collision capsules (App. A). After each step the joint angles are clamped into
their limits (a returned pose never leaves them) and a step that would deepen a penetration
beyond ``tolerance_m`` is halved until it does not. Iterations stop when no key-point moves more
than ``tol_m``.

:func:`nearest_part_labels` gives the plain-ICP baseline of Sec. 5.3 (correspondences with the
nearest part, no labeling), so the benefit of labeling is measured, not claimed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, SolverError
from ..human.collision import capsule_distances
from ..human.kinematics import _fk, forward_kinematics, point_jacobian
from ..human.model import HumanModel, HumanPose
from ..kin.so3 import exp_so3, matrix_to_quat_wxyz
from ..vecmath import cross
from .skin import SkinModel

__all__ = ["FitConfig", "FitResult", "fit_pose", "nearest_part_labels", "normal_rows"]


@dataclass(frozen=True)
class FitConfig:
    """Settings of :func:`fit_pose`."""

    iterations: int = 6                  # at most, per frame (warm-started from the prediction)
    damping: float = 0.003               # lambda of Fig. 5.7 on the normalised (mean-row) problem
    huber_m: float = 0.02                # residuals beyond this are down-weighted
    outlier_m: float = 0.15              # points farther than this from their part are ignored
    max_step_rad: float = 0.3            # largest joint change per iteration
    max_step_m: float = 0.10             # largest root translation per iteration
    tol_m: float = 0.001                 # converged when no key-point moves more than this
    collision: bool = True               # push apart overlapping capsules, refuse deeper penetration
    tolerance_m: float = 0.01            # deepest penetration a returned pose may add
    collision_weight: float = 0.5        # weight of one separation row against all data rows together
    keypoint_weight: float = 0.0         # weight of all key-point rows together against all data rows

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if k == "collision":
                if not isinstance(v, bool):
                    raise ConfigError("FitConfig.collision must be True or False")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise ConfigError(f"FitConfig.{k} must be a non-negative number, got {v!r}")
        if not isinstance(self.iterations, int) or self.iterations < 1:
            raise ConfigError(f"FitConfig.iterations must be a positive int, got {self.iterations!r}")


@dataclass(frozen=True, eq=False)
class FitResult:
    """pose; iterations used; rms_m: RMS point-to-surface distance of the inliers after the fit;
    inlier_fraction; min_distance_m: smallest capsule distance of the pose (negative = overlap);
    converged."""

    pose: HumanPose
    iterations: int
    rms_m: float
    inlier_fraction: float
    min_distance_m: float
    converged: bool


def nearest_part_labels(skin: SkinModel, model: HumanModel, pose: HumanPose, points_m: np.ndarray) -> np.ndarray:
    """(N,) label of the nearest part of the skin: the correspondences of plain ICP."""
    st = forward_kinematics(model, pose)
    return np.argmin(skin.part_distances(st, points_m), axis=1)


def normal_rows(model: HumanModel, state, bodies: np.ndarray, points_m: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(M, 25) rows ``n^T J(p)`` of points ``points_m`` on ``bodies`` with unit ``normals``, without
    forming the (M, 3, 25) Jacobians: for a hinge with axis a through o, n . (a x (p - o)) =
    (p x n) . a + n . (o x a); for the root rotation n . (w x (p - p_root)) = ((p - p_root) x n) . w."""
    p = np.asarray(points_m, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    out = np.empty((len(p), 25))
    out[:, :3] = n
    out[:, 3:6] = cross(p - state.origin_m[0], n)  # the same products as np.cross, without its overhead
    A = state.axis_world
    B = cross(state.hinge_origin_m, A)
    out[:, 6:] = (cross(p, n) @ A.T + n @ B.T) * model.body_dof_mask[np.asarray(bodies, dtype=np.int64)][:, 6:]
    out *= model.active_dof
    return out


def _pose_from(p, R, q) -> HumanPose:
    u, _, vt = np.linalg.svd(R)
    return HumanPose(p, matrix_to_quat_wxyz(u @ vt), q)


def fit_pose(model: HumanModel, skin: SkinModel, pose: HumanPose, points_m: np.ndarray, labels: np.ndarray,
             config: FitConfig | None = None, keypoints_m: np.ndarray | None = None,
             keypoint_weights: np.ndarray | None = None) -> FitResult:
    """Fit ``pose`` to ``points_m`` (N, 3) labelled ``labels`` (N,) part indices (Eq. 5.7).

    Optional ``keypoints_m`` (14, 3) with ``keypoint_weights`` (14,) add key-point rows scaled by
    ``config.keypoint_weight`` (used by the fusion of Ch. 6; 0 = the thesis's pure dense fit).
    """
    cfg = FitConfig() if config is None else config
    P = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    lab = np.asarray(labels, dtype=np.int64).reshape(-1)
    if len(lab) != len(P):
        raise ConfigError(f"fit_pose: {len(P)} points but {len(lab)} labels")
    if not np.all(np.isfinite(P)):
        raise ConfigError("fit_pose: points must be finite")
    if len(lab) and (lab.min() < 0 or lab.max() >= skin.n_parts):
        raise ConfigError(f"fit_pose: labels must index the {skin.n_parts} parts {list(skin.part_names)}")
    act = np.flatnonzero(model.active_dof)
    p_root, R, q = pose.root_pos_m.copy(), pose.R_world_pelvis.copy(), model.clamp_joints(pose.joint_angles_rad)
    st = _fk(model, p_root, R, q)
    dres = capsule_distances(model, st) if cfg.collision and len(model.collision_pairs) else None
    use_kp = keypoints_m is not None and cfg.keypoint_weight > 0
    if use_kp:
        kp_t = np.asarray(keypoints_m, dtype=np.float64).reshape(14, 3)
        kp_w = np.ones(14) if keypoint_weights is None else np.asarray(keypoint_weights, dtype=np.float64).reshape(14)
        kp_w = np.where(np.isfinite(kp_t).all(1) & model.keypoint_active, kp_w, 0.0)
        kp_t = np.nan_to_num(kp_t)
    it, converged = 0, False
    rms, inl = float("nan"), 0.0
    tables = skin.match_tables(lab)                                        # the labels stay fixed
    for it in range(1, cfg.iterations + 1):
        m = skin.match(st, P, lab, tables)
        r = m.distance_m                                                   # n^T (p - v), point-to-plane
        ok = np.abs(r) < cfg.outlier_m
        inl = float(ok.mean()) if len(ok) else 0.0
        if ok.sum() < 10 and not use_kp:
            break
        a = np.abs(r[ok])
        w = np.where(a <= cfg.huber_m, 1.0, cfg.huber_m / np.maximum(a, 1e-12))   # Huber IRLS weights
        rms = float(np.sqrt(np.mean(r[ok] ** 2))) if ok.any() else float("nan")
        Jn = normal_rows(model, st, m.body[ok], m.point_m[ok], m.normal[ok])[:, act]   # rows n^T J
        sw = max(float(w.sum()), 1e-9)
        H = (Jn * (w / sw)[:, None]).T @ Jn
        g = (Jn * (w / sw)[:, None]).T @ r[ok]
        if use_kp:
            Jk = point_jacobian(model, st, model.keypoint_body, st.keypoints_m).reshape(-1, 25)[:, act]
            wk = np.repeat(kp_w * cfg.keypoint_weight / max(float(kp_w.sum()), 1.0), 3)
            ek = (kp_t - st.keypoints_m).reshape(-1)
            H += (Jk * wk[:, None]).T @ Jk
            g += (Jk * wk[:, None]).T @ ek
        if dres is not None:
            pen = np.flatnonzero(dres.distance_m < 0)
            if pen.size:
                ia, ib = model.collision_pairs[pen, 0], model.collision_pairs[pen, 1]
                Ja = point_jacobian(model, st, model.capsule_body[ia], dres.point_a_m[pen])
                Jb = point_jacobian(model, st, model.capsule_body[ib], dres.point_b_m[pen])
                Jd = np.einsum("pk,pkd->pd", dres.normal[pen], Jb - Ja)[:, act]
                wc = cfg.collision_weight
                H += wc * Jd.T @ Jd
                g += wc * Jd.T @ (-dres.distance_m[pen])
        H[np.diag_indices_from(H)] += cfg.damping ** 2
        dq_a = np.linalg.solve(H, g)
        if not np.all(np.isfinite(dq_a)):
            raise SolverError("LP-ICP fitting produced a non-finite update; check the input points")
        dq = np.zeros(25)
        dq[act] = dq_a
        # step limits
        sj = np.abs(dq[3:]).max() / cfg.max_step_rad if cfg.max_step_rad > 0 else 0.0
        st_ = np.linalg.norm(dq[:3]) / cfg.max_step_m if cfg.max_step_m > 0 else 0.0
        scale = 1.0 / max(1.0, sj, st_)
        h = scale
        old_d = dres.distance_m if dres is not None else None
        for _ in range(6):
            p_new = p_root + dq[:3] * h
            R_new = exp_so3(dq[3:6] * h) @ R
            q_new = model.clamp_joints(q + dq[6:] * h)                       # limits: always inside
            st_new = _fk(model, p_new, R_new, q_new)
            if dres is None:
                d_new = None
                break
            d_new = capsule_distances(model, st_new)
            bad = (d_new.distance_m < -cfg.tolerance_m) & (d_new.distance_m < old_d - 1e-9)
            if not bad.any():
                break
            h *= 0.5
        else:
            break                                                           # no admissible step
        moved = float(np.abs(st_new.keypoints_m - st.keypoints_m).max())
        p_root, R, q, st, dres = p_new, R_new, q_new, st_new, d_new
        if moved < cfg.tol_m:
            converged = True
            break
    m = skin.match(st, P, lab, tables) if len(P) else None
    if m is not None:
        ok = np.abs(m.distance_m) < cfg.outlier_m
        inl = float(ok.mean())
        rms = float(np.sqrt(np.mean(m.distance_m[ok] ** 2))) if ok.any() else float("nan")
    dmin = float(dres.distance_m.min()) if dres is not None else float("inf")
    return FitResult(_pose_from(p_root, R, q), it, rms, inl, dmin, converged)
