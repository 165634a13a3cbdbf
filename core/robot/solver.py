"""The retargeting solver's step (thesis Eq. 4.2-4.3, 4.6-4.7, App. A on a floating-base robot).

One :class:`RetargetSolver` step: the key-point, root-orientation, limb-direction and (in
stance) sole-pinning tasks stacked and solved by weighted damped least squares; joint-limit
weights (WLN); self-collision avoidance as the least-cost correction that keeps every active
pair's approach rate at or above its blended and velocity-damper bounds; the velocity limits;
then the integration with the hard guarantees (joint limits, soles above the floor, a step that
deepens a penetration halved, then refused). The pieces come from :mod:`depth_mocap.core.kin`.
"""
from __future__ import annotations

import numpy as np

from ..errors import SolverError
from ..keypoints import KEYPOINT_INDEX, KEYPOINT_NAMES
from ..kin.collision import approach_removed, blend, hold_min_rates, normal_rate_rows
from ..kin.dls import capped_feedback, damped_solve, normal_equations
from ..kin.limits import clamp_to_limits, clip_rates, limit_gradient, scale_rates, wln_weights
from ..kin.so3 import exp_so3, log_so3, orthonormalize
from .limbs import _LIMB_A, _LIMB_B
from .scaling import _unit

__all__ = ["RetargetSolver"]

N_KP = len(KEYPOINT_NAMES)
_K = KEYPOINT_INDEX
_SIDES = ("left", "right")


def _ancestors(model, links) -> set:
    """``links`` and every link above them in the tree."""
    parent = {j.child: j.parent for j in model.joints}
    out = set()
    for ln in links:
        while ln is not None and ln not in out:
            out.add(ln)
            ln = parent.get(ln)
    return out


def _sole_links(model, corr) -> list:
    """The ankle key-points' links (their soles are pinned in stance)."""
    return [corr.links[KEYPOINT_INDEX["left_ankle"]], corr.links[KEYPOINT_INDEX["right_ankle"]]]


class RetargetSolver:
    """The solver's state (root pose, joints, link poses, collision query) and one step; built by
    :func:`~.retarget.retarget_job`."""


    def __init__(self, model, corr, config, collision, kin):
        self.model, self.corr, self.cfg, self.coll, self.kin = model, corr, config, collision, kin
        self.n = 6 + model.n_joints
        self.lo, self.hi = np.array(model.lower), np.array(model.upper)
        self.finite = np.isfinite(self.lo) & np.isfinite(self.hi) & (self.hi > self.lo)
        v = np.array(model.velocity_limit) * config.velocity_scale
        self.vmax = v
        self.kp_links = np.asarray(corr.link_indices)
        self.kp_off = np.asarray(corr.offsets_m)
        if collision is not None:
            li = model.link_index
            self.pair_links = np.array([[li[a], li[b]] for a, b in collision.pairs], dtype=np.int64).reshape(-1, 2)
            # pairs that are close by design in the rest pose (a wrist's short links, the upper arm
            # beside the torso) get their critical and safety distances shrunk to fit, so the
            # avoidance does not hold them where they already are
            rest = np.asarray(collision.rest_distances_m, dtype=np.float64)
            # (a pair colliding in the rest pose although far apart in the tree keeps the full d_c)
            self.pair_dc = np.where(rest < 0, config.influence_distance_m,
                                    np.clip(rest, 2e-3, config.influence_distance_m))
            self.pair_ds = np.minimum(config.safety_distance_m, 0.5 * self.pair_dc)
        # joints no task drives (fingers, grippers, a wrist beyond the wrist key-point: nothing tracked
        # lies beyond them) have zero task columns, so the damping keeps them still unless collision
        # avoidance turns them (a hand kept off a thigh by the wrist: freezing them instead, base
        # weight 1e8, took H2's walk from 3 to 38 cm); pairs that only such joints move relative to
        # each other are not checked
        driven_links = _ancestors(model, [model.link_names[i] for i in self.kp_links] + list(_sole_links(model, corr)))
        self.driven = np.array([j.child in driven_links for j in model.actuated_joints], dtype=bool)
        if collision is not None:
            undriven = {j.name for j, d in zip(model.actuated_joints, self.driven) if not d}
            self.pair_use = np.array([any(j.mimic is None and j.name not in undriven for j in model.joints_on_path(a, b))
                                      for a, b in collision.pairs], dtype=bool)
        self.stats = {"backtracks": 0, "refused_steps": 0, "active_pair_steps": 0, "steps": 0, "floor_lifts": 0}
        self.pins = [None, None]
        self.base_w = np.ones(self.n)
        self.base_w[:6] = config.root_weight

    # state
    def set_state(self, p, R, q):
        self.p, self.R, self.q = np.array(p, float), np.array(R, float), np.clip(np.array(q, float), self.lo, self.hi)
        self._fk_state()
        self.dres = self._query(self.T) if self.coll is not None and self.cfg.collision else None

    def _base_T(self, p, R):
        B = np.eye(4)
        B[:3, :3], B[:3, 3] = R, p
        return B

    def _fk_state(self):
        self.T = self.kin.fk(self._base_T(self.p, self.R), self.q)

    def _query(self, T):
        return self.coll.query(T, cutoff_m=self.cfg.influence_distance_m, points=True)

    def keypoints(self, T=None):
        T = self.T if T is None else T
        Tl = T[self.kp_links]
        return np.einsum("kij,kj->ki", Tl[:, :3, :3], self.kp_off) + Tl[:, :3, 3]

    def soles_world(self, T, f):
        li, pts = self.soles[f]
        return pts @ T[li, :3, :3].T + T[li, :3, 3]

    # first frame
    def initialise(self, tg, q0: np.ndarray, T_root0: np.ndarray, r0: np.ndarray, rest_q=None) -> float:
        """Settle on the first frame of the scaled targets ``tg``: root at the waist target, facing
        the human; converge from several starts (the zero pose ``q0``, the collision model's rest pose
        ``rest_q``, and seeded in-limit perturbations of the zero pose) without collision rows and
        without velocity limits, keep the start that fits best, then polish it with the full solver.
        One start alone can settle in a wrong branch (a T-pose robot's arm raised instead of lowered)
        that the clip then takes a second to leave. ``T_root0``: the root link's zero-pose transform;
        ``r0``: the zero-pose key-points. Returns the RMS key-point error after it (m)."""
        cfg, model = self.cfg, self.model
        waist_off = r0[_K["waist"]] - T_root0[:3, 3]          # root -> waist key-point, zero pose, root frame axes
        R_d0 = tg.R_world_root[0]
        p_init = tg.points_m[0, _K["waist"]] - R_d0 @ (T_root0[:3, :3].T @ waist_off)
        zero_v = np.zeros((N_KP, 3))
        dt0 = 1.0 / cfg.rate_hz

        def converge(iterations: int, tol: float = 1e-5) -> None:
            for it in range(iterations):
                before = self.q.copy()
                # no stance pins while converging: the feet go to their targets first
                self.step(tg.points_m[0], zero_v, tg.weights[0], (False, False), R_d0, dt0, velocity_limits=False)
                if it > 20 and np.abs(self.q - before).max() < tol:
                    break

        def residual() -> float:
            d = np.sum((self.keypoints() - tg.points_m[0]) ** 2, axis=1)
            w0 = tg.weights[0] > 0
            return float(np.sqrt(np.mean(d[w0]))) if w0.any() else 0.0

        starts = [q0]
        if rest_q is not None and np.abs(np.asarray(rest_q) - q0).max() > 1e-6:
            starts.append(np.asarray(rest_q, dtype=np.float64))
        lo_j, hi_j = np.asarray(model.lower), np.asarray(model.upper)
        span = np.where(np.isfinite(hi_j - lo_j), hi_j - lo_j, 2.0 * np.pi)
        rng = np.random.default_rng(0)
        for _ in range(cfg.init_starts - len(starts)):
            starts.append(np.clip(q0 + rng.uniform(-0.35, 0.35, size=q0.shape) * span, lo_j, hi_j))
        coll_on = self.coll
        best = None
        n_each = max(30, cfg.init_iterations // 5)
        self.coll = None                                   # the starts converge without collision rows
        try:
            for q_start in starts:
                self.set_state(p_init, R_d0, q_start)
                converge(n_each)
                r = residual()
                if best is None or r < best[0]:
                    best = (r, self.p.copy(), self.R.copy(), self.q.copy())
        finally:
            self.coll = coll_on
        self.set_state(best[1], best[2], best[3])
        converge(cfg.init_iterations)
        self.pins = [None, None]
        return float(np.sqrt(np.nanmean(np.sum((self.keypoints() - tg.points_m[0]) ** 2, axis=1))))

    # one step
    def step(self, target, vel, w, stance, R_d, dt, velocity_limits=True):
        cfg = self.cfg
        kp = self.keypoints()
        wk = w * np.asarray(cfg.keypoint_weights)
        links, pts, vd, roww = [self.kp_links], [kp], [], []
        e = np.where(wk[:, None] > 0, target - kp, 0.0)
        vd.append(capped_feedback(e, cfg.gain, cfg.max_feedback_speed_mps) + vel * (wk[:, None] > 0))
        for f, side in enumerate(_SIDES):
            if stance[f]:
                sp = self.soles_world(self.T, f)
                if self.pins[f] is None:
                    pin = sp.copy()
                    pin[:, 2] = 0.0
                    self.pins[f] = pin
                wk[_K[f"{side}_ankle"]] = 0.0
                links.append(np.full(len(sp), self.soles[f][0]))
                pts.append(sp)
                vd.append(np.clip(cfg.gain * (self.pins[f] - sp), -cfg.max_feedback_speed_mps, cfg.max_feedback_speed_mps))
                roww.append(np.full(len(sp), cfg.foot_weight))
            else:
                self.pins[f] = None
        row_w = np.concatenate([wk] + roww)
        Jp = self.kin.jacobian(np.concatenate(links), np.vstack(pts)).reshape(-1, self.n)
        Wr = np.repeat(row_w, 3)
        # root orientation task (heading from the human pelvis)
        e_R = log_so3(R_d @ self.R.T)
        ow = np.array([cfg.orientation_weight, cfg.orientation_weight, cfg.heading_weight])
        J_o = np.zeros((3, self.n))
        J_o[:, 3:6] = np.eye(3)
        v_o = np.clip(cfg.gain * e_R, -5.0, 5.0)
        J_l, v_l, w_l = self._limb_direction_rows(Jp, kp, target, wk)
        J = np.vstack([Jp, J_o, J_l])
        Wrows = np.concatenate([Wr, ow, w_l])
        vdes = np.concatenate([np.concatenate(vd).reshape(-1), v_o, v_l])
        JtJ, rhs = normal_equations(J, Wrows, vdes)
        Wd = self.base_w.copy()
        xd = damped_solve(JtJ, rhs, cfg.damping, Wd)                        # Eq. 4.3 (n x n form)
        if cfg.joint_limits and self.finite.any():                          # Eq. 4.6-4.7 (WLN)
            f = self.finite
            g = limit_gradient(self.q[f], self.lo[f], self.hi[f])
            Wd[6:][f] *= wln_weights(g, xd[6:][f])
            xd = damped_solve(JtJ, rhs, cfg.damping, Wd)
        active = 0
        if self.dres is not None:
            xd, active = self._redirect(xd, JtJ + cfg.damping ** 2 * np.diag(Wd))
        if velocity_limits and cfg.velocity_limits:                         # |q_dot| <= v_max, per joint
            clipped = xd.copy()
            clipped[6:] = clip_rates(xd[6:], self.vmax)
            if active and not self._constraints_hold(clipped):
                clipped = scale_rates(xd, xd[6:], self.vmax)               # keep the direction: safe rows stay safe
            xd = clipped
        if not np.all(np.isfinite(xd)):
            raise SolverError("the robot retargeting solver produced non-finite velocities; check the source "
                              "motion (NaN key-points?) and the RobotRetargetConfig (gain, damping)")
        self._integrate(xd, dt)
        self.stats["steps"] += 1
        self.stats["active_pair_steps"] += int(active > 0)
        return kp

    def _collision_rows(self, dres):
        ex = dres.exact[0] & (dres.distances_m[0] < self.cfg.influence_distance_m) & self.pair_use
        idx = np.flatnonzero(ex)
        if idx.size == 0:
            return None
        d = dres.distances_m[0, idx]
        pa, pb = dres.points_a[0, idx], dres.points_b[0, idx]
        diff = pb - pa
        nrm = np.linalg.norm(diff, axis=1)
        n = np.where(d[:, None] < 0, -diff, diff) / np.maximum(nrm, 1e-12)[:, None]
        small = nrm < 1e-7
        if small.any():  # touching exactly: the direction between the link origins
            la, lb = self.pair_links[idx[small], 0], self.pair_links[idx[small], 1]
            n[small] = _unit(self.T[lb, :3, 3] - self.T[la, :3, 3])
        la, lb = self.pair_links[idx, 0], self.pair_links[idx, 1]
        Ja = self.kin.jacobian(la, pa)
        Jb = self.kin.jacobian(lb, pb)
        return d, normal_rate_rows(n, Ja, Jb), idx                          # d_dot = n^T (p_dot_b - p_dot_a)

    def _limb_direction_rows(self, Jp, kp, target, wk):
        """Limb-direction tasks (rows, desired rates, weights): each limb's unit vector towards the
        target's, d u = (I - u u^T) / L (J_b - J_a) dq. A small weight beside the key-point tasks;
        it decides between postures that fit the key-points about equally (a hand kept off a
        thigh by the shoulder rather than by bending the elbow), as the faithfulness figure asks."""
        cfg = self.cfg
        if cfg.limb_direction_weight <= 0:
            return np.zeros((0, self.n)), np.zeros(0), np.zeros(0)
        a, b = _LIMB_A, _LIMB_B
        d = kp[b] - kp[a]
        L = np.maximum(np.linalg.norm(d, axis=1), 1e-6)
        u = d / L[:, None]
        dt_ = target[b] - target[a]
        ut = dt_ / np.maximum(np.linalg.norm(dt_, axis=1), 1e-6)[:, None]
        Jk = Jp[:3 * N_KP].reshape(N_KP, 3, self.n)
        P = (np.eye(3)[None] - u[:, :, None] * u[:, None, :]) / L[:, None, None]
        J_l = np.einsum("lij,ljn->lin", P, Jk[b] - Jk[a]).reshape(-1, self.n)
        v_l = np.clip(cfg.gain * (ut - u), -5.0, 5.0).reshape(-1)
        w = cfg.limb_direction_weight * ((wk[a] > 0) & (wk[b] > 0))
        return J_l, v_l, np.repeat(w, 3)

    def _redirect(self, xd, H):
        """App. A: remove the approaching part of each active pair's normal velocity (Eq. A.2, blended
        by b(d), Eq. A.6-A.7), never below the damper bound. The correction is the one that costs the
        weighted tasks of Eq. 4.3 least (``H`` is that objective's Hessian, so the KKT step of the
        constrained least squares): a hand brushing a thigh is moved by the arm, whose task gives way
        more cheaply, rather than by stopping the swing leg."""
        cfg = self.cfg
        rows = self._collision_rows(self.dres)
        if rows is None:
            self._rows = None
            return xd, 0
        d, Jd, idx = rows
        b = blend(d, self.pair_dc[idx], cfg.blend_alpha, cfg.blend_delta)
        floor = -cfg.damper_gain * (d - self.pair_ds[idx])                   # velocity damper
        self._rows = (Jd, floor)
        xd = hold_min_rates(xd, Jd, lambda rate: np.maximum(approach_removed(rate, b), floor), H, cfg.collision_damping)
        return xd, int(len(d))

    def _constraints_hold(self, xd):
        if getattr(self, "_rows", None) is None:
            return True
        Jd, floor = self._rows
        return bool(np.all(Jd @ xd >= floor - 1e-6))

    def _integrate(self, xd, dt):
        cfg = self.cfg
        old = self.dres
        h = dt
        for k in range(5):
            p = self.p + xd[:3] * h
            R = exp_so3(xd[3:6] * h) @ self.R
            q = clamp_to_limits(self.q + xd[6:] * h, self.lo, self.hi)
            T = self.kin.fk(self._base_T(p, R), q)
            if cfg.feet:                                                     # soles never below the floor
                zmin = min(float(self.soles_world(T, f)[:, 2].min()) for f in (0, 1))
                if zmin < 0.0:
                    p = p + np.array([0.0, 0.0, -zmin])
                    T[:, 2, 3] -= zmin
                    self.stats["floor_lifts"] += 1
            if old is None:
                break
            dres = self._query(T)
            dn, do = dres.distances_m[0], old.distances_m[0]
            bad = (dn < -cfg.tolerance_m) & (dn < do - 1e-9)
            if not bad.any():
                break
            h *= 0.5
            self.stats["backtracks"] += 1
        else:
            self.stats["refused_steps"] += 1
            self.kin.fk(self._base_T(self.p, self.R), self.q)                # restore the kinematic state
            return
        self.p, self.R, self.q, self.T = p, orthonormalize(R), q, T
        if old is not None:
            self.dres = dres
