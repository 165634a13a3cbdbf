"""Clean-up of a bone animation before the bake: smoothing, foot locking, heading, resampling.

- :func:`smooth`: zero-phase low-pass (2nd-order Butterworth run forwards and backwards,
  ``scipy.signal.sosfiltfilt``) of the basis channels of the animated bones (quaternion components
  after hemisphere alignment, renormalised; locations) and of the object motion. Each run of valid
  frames is filtered on its own, so gaps of invalid frames neither leak nor lag. ``amount`` (0..1)
  maps to the cutoff ``f_c = 15 Hz * 0.1 ** amount`` (0 -> off, 0.25 -> 8.4 Hz, 0.5 -> 4.7 Hz,
  0.75 -> 2.7 Hz, 1 -> 1.5 Hz); a cutoff at or above 0.45 x the frame rate filters nothing.
- :func:`lock_feet` (the human rig): foot contacts from the ankle's height above the floor and its
  horizontal speed; during a contact the ankle is held at the contact's median position by analytic
  two-bone IK of thigh and shin (law of cosines) in the knee's bend plane (the knee hinge axis is
  the thigh bone's x axis, :mod:`depth_mocap.rigs.human_armature`), blending in and out over a few
  frames outside the contact; the foot keeps its world orientation.
- :func:`align_heading`: turn the whole motion about the vertical so the subject's initial facing
  (mean over the first second) points to -Y or to the camera.
- :func:`resample`: a new frame rate, slerp of quaternions and linear locations.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ConfigError
from ..kin.so3 import matrix_to_quat_wxyz, quat_wxyz_continuous, quat_wxyz_slerp, quat_wxyz_to_matrix
from .skeleton import bone_basis, partial_pose_matrices, rigid_inverse
from .types import BoneAnimation

__all__ = [
    "CleanupConfig", "CleanupResult", "FootLockStats", "HEADING_MODES", "smoothing_cutoff_hz", "smooth",
    "lock_feet", "align_heading", "resample", "apply_cleanup", "run_cleanup", "valid_runs",
]

HEADING_MODES = ("keep", "face_camera", "face_-y")
_IDENTITY_Q = np.array([1.0, 0.0, 0.0, 0.0])


def _num(v, name: str, lo: float, hi: float, lo_open: bool = False) -> float:
    if isinstance(v, bool):
        raise ConfigError(f"CleanupConfig.{name} must be a number, got {v!r}")
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"CleanupConfig.{name} must be a number, got {v!r}") from None
    if not (np.isfinite(f) and (f > lo if lo_open else f >= lo) and f <= hi):
        raise ConfigError(f"CleanupConfig.{name} = {v!r} is outside {'(' if lo_open else '['}{lo}, {hi}]")
    return f


@dataclass(frozen=True)
class CleanupConfig:
    """Clean-up settings (validated).

    smoothing / smoothing_amount (0..1, see module notes for the cutoff); foot_lock and its contact
    thresholds: ankle within ``foot_height_tol_m`` of its standing height above the floor and slower
    than ``foot_speed_tol_mps`` (horizontal) for at least ``foot_min_contact_s``, blended over
    ``foot_blend_s``; ``floor_z_m`` the floor height in the world (None = estimated from the clip:
    the 5th percentile of the ankle heights); heading: 'keep', 'face_camera' (needs the camera
    position) or 'face_-y'.
    """

    smoothing: bool = True
    smoothing_amount: float = 0.5
    foot_lock: bool = True
    heading: str = "keep"
    foot_height_tol_m: float = 0.04
    foot_speed_tol_mps: float = 0.35
    foot_min_contact_s: float = 0.1
    foot_blend_s: float = 0.1
    floor_z_m: float | None = None

    def __post_init__(self) -> None:
        for name in ("smoothing", "foot_lock"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ConfigError(f"CleanupConfig.{name} must be True or False, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))
        object.__setattr__(self, "smoothing_amount", _num(self.smoothing_amount, "smoothing_amount", 0.0, 1.0))
        object.__setattr__(self, "foot_height_tol_m", _num(self.foot_height_tol_m, "foot_height_tol_m", 0.0, 0.5, True))
        object.__setattr__(self, "foot_speed_tol_mps", _num(self.foot_speed_tol_mps, "foot_speed_tol_mps", 0.0, 5.0, True))
        object.__setattr__(self, "foot_min_contact_s", _num(self.foot_min_contact_s, "foot_min_contact_s", 0.0, 10.0))
        object.__setattr__(self, "foot_blend_s", _num(self.foot_blend_s, "foot_blend_s", 0.0, 2.0))
        if self.floor_z_m is not None:
            object.__setattr__(self, "floor_z_m", _num(self.floor_z_m, "floor_z_m", -100.0, 100.0))
        if self.heading not in HEADING_MODES:
            raise ConfigError(f"CleanupConfig.heading must be one of {HEADING_MODES}, got {self.heading!r}")


@dataclass(frozen=True)
class FootLockStats:
    """What :func:`lock_feet` did. contacts: number of contact intervals (both feet); contact_frames;
    slide_before_m / slide_after_m: horizontal ankle travel summed over the contact frames (m);
    floor_z_m: floor height used; max_reach_error_m: largest distance between a locked ankle and
    its target (non-zero only where the leg could not reach)."""

    contacts: int
    contact_frames: int
    slide_before_m: float
    slide_after_m: float
    floor_z_m: float
    max_reach_error_m: float


@dataclass(frozen=True, eq=False)
class CleanupResult:
    animation: BoneAnimation
    stats: dict = field(default_factory=dict)


# -- runs of valid frames ----------------------------------------------------------------------
def valid_runs(valid: np.ndarray) -> list[tuple[int, int]]:
    """[(start, stop)) index ranges of the runs of True in ``valid`` (N,)."""
    v = np.concatenate([[False], np.asarray(valid, bool), [False]])
    d = np.diff(v.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def _clean_q(anim: BoneAnimation) -> np.ndarray:
    q = np.where(anim.valid[:, None, None], anim.quat_wxyz, _IDENTITY_Q)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    ok = np.isfinite(n) & (n > 1e-12)
    unit = np.abs(n - 1.0) <= 1e-12                      # leave unit quaternions bit-exact
    return np.where(ok, np.where(unit, q, q / np.where(ok, n, 1.0)), _IDENTITY_Q)


# -- smoothing -----------------------------------------------------------------------------------
def smoothing_cutoff_hz(amount: float) -> float:
    """Low-pass cutoff (Hz) of smoothing ``amount`` in (0, 1]: 15 Hz x 0.1 ** amount."""
    return 15.0 * 0.1 ** float(amount)


def _lowpass_runs(x: np.ndarray, valid: np.ndarray, fps: float, fc: float) -> np.ndarray:
    """Zero-phase Butterworth low-pass of ``x`` (N, ...) along axis 0, run by run of valid frames."""
    from scipy.signal import butter, sosfiltfilt

    sos = butter(2, fc / (0.5 * fps), output="sos")
    out = x.copy()
    for a, b in valid_runs(valid):
        n = b - a
        if n < 4:
            continue
        out[a:b] = sosfiltfilt(sos, x[a:b], axis=0, padlen=min(n - 1, 3 * (2 * len(sos) + 1)))
    return out


def smooth(anim: BoneAnimation, amount: float = 0.5) -> BoneAnimation:
    """``anim`` low-passed (zero-phase) with the cutoff of ``amount`` (module notes); amount 0 returns it unchanged."""
    amount = _num(amount, "smoothing_amount", 0.0, 1.0)
    if amount == 0.0:
        return anim
    fc = smoothing_cutoff_hz(amount)
    if fc >= 0.45 * anim.fps:
        return anim
    valid = anim.valid
    q = _clean_q(anim)
    loc = np.nan_to_num(anim.location_m)
    sel = np.flatnonzero(anim.animated)
    qs, ls = q.copy(), loc.copy()
    if len(sel):
        qa = q[:, sel]
        for a, b in valid_runs(valid):                   # hemisphere alignment within each run
            qa[a:b] = quat_wxyz_continuous(qa[a:b], axis=0)
        qf = _lowpass_runs(qa, valid, anim.fps, fc)
        qf /= np.linalg.norm(qf, axis=-1, keepdims=True)
        qs[:, sel] = np.where(valid[:, None, None], qf, q[:, sel])
        ls[:, sel] = np.where(valid[:, None, None], _lowpass_runs(loc[:, sel], valid, anim.fps, fc), loc[:, sel])
    om = anim.object_matrix
    if om is not None:
        om = np.where(valid[:, None, None], om, np.eye(4))
        oq = matrix_to_quat_wxyz(om[:, :3, :3])
        for a, b in valid_runs(valid):
            oq[a:b] = quat_wxyz_continuous(oq[a:b], axis=0)
        oq = _lowpass_runs(oq, valid, anim.fps, fc)
        ot = _lowpass_runs(om[:, :3, 3], valid, anim.fps, fc)
        om = om.copy()
        om[:, :3, :3] = quat_wxyz_to_matrix(oq)
        om[:, :3, 3] = ot
    return replace(anim, quat_wxyz=qs, location_m=ls, object_matrix=om)


# -- resampling ---------------------------------------------------------------------------------
def resample(anim: BoneAnimation, fps: float) -> BoneAnimation:
    """``anim`` at ``fps`` frames per second over the same duration (sample ``i`` at ``i / fps`` s):
    quaternions by slerp, locations and object translations linearly. A new sample is valid when
    the source samples it interpolates between are (a sample that falls on a source sample copies it)."""
    fps = _num(fps, "fps", 0.0, 10000.0, True)
    n = len(anim)
    if abs(fps - anim.fps) <= 1e-12 * fps:
        return anim
    t_end = (n - 1) / anim.fps
    m = int(np.floor(t_end * fps + 1e-9)) + 1
    u = np.arange(m) * (anim.fps / fps)                  # position in source samples
    i0 = np.clip(np.floor(u + 1e-9).astype(np.int64), 0, n - 1)
    frac = u - i0
    frac[np.abs(frac) < 1e-9] = 0.0
    i1 = np.minimum(i0 + 1, n - 1)
    valid = anim.valid[i0] & ((frac == 0.0) | anim.valid[i1])
    q = _clean_q(anim)
    q0, q1 = q[i0], q[i1]
    f = frac[:, None]
    qn = np.where(f[:, :, None] == 0.0, q0, quat_wxyz_slerp(q0, q1, f))
    loc = np.nan_to_num(anim.location_m)
    ln = loc[i0] + f[:, :, None] * (loc[i1] - loc[i0])
    om = anim.object_matrix
    if om is not None:
        om = np.where(anim.valid[:, None, None], om, np.eye(4))
        oq = matrix_to_quat_wxyz(om[:, :3, :3])
        oqn = np.where(f == 0.0, oq[i0], quat_wxyz_slerp(oq[i0], oq[i1], frac))
        new = np.zeros((m, 4, 4))
        new[:, :3, :3] = quat_wxyz_to_matrix(oqn)
        new[:, :3, 3] = om[i0, :3, 3] + f * (om[i1, :3, 3] - om[i0, :3, 3])
        new[:, 3, 3] = 1.0
        om = new
    return BoneAnimation(anim.skeleton, fps, qn, ln, anim.animated, valid, om)


# -- heading ------------------------------------------------------------------------------------
def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def align_heading(anim: BoneAnimation, mode: str = "face_-y", camera_pos_world=None) -> BoneAnimation:
    """Turn the whole motion about the vertical axis through the root's first valid position so that
    the subject's facing, averaged over the first second of valid frames, points along -Y
    ('face_-y') or horizontally at ``camera_pos_world`` (3,) ('face_camera'); 'keep' returns ``anim``.

    Facing: the first root bone's rest -Y direction (a rest pose faces -Y) carried by its pose.
    The turn goes on the object matrix when there is one, else on the root bones.
    """
    if mode not in HEADING_MODES:
        raise ConfigError(f"heading must be one of {HEADING_MODES}, got {mode!r}")
    if mode == "keep":
        return anim
    if not anim.valid.any():
        raise ConfigError("the animation has no valid frame: cannot align its heading")
    skel = anim.skeleton
    roots = np.flatnonzero(skel.parents < 0)
    Pr = partial_pose_matrices(anim, roots)                  # world poses of the root bones
    root = int(roots[0])
    vi = np.flatnonzero(anim.valid)
    first = vi[vi <= vi[0] + max(1, int(round(anim.fps)))]
    fwd_rest = skel.rest_matrix[root, :3, :3].T @ np.array([0.0, -1.0, 0.0])
    f = (Pr[root][first, :3, :3] @ fwd_rest).mean(0)
    if np.hypot(f[0], f[1]) < 1e-6:
        raise ConfigError("the subject faces straight up or down at the start: its heading is undefined")
    pivot = Pr[root][vi[0], :3, 3]
    if mode == "face_-y":
        target = np.array([0.0, -1.0])
    else:
        if camera_pos_world is None:
            raise ConfigError("heading 'face_camera' needs the camera position (T_world_cam of the poses)")
        c = np.asarray(camera_pos_world, dtype=np.float64).reshape(-1)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ConfigError(f"camera_pos_world must be a finite (3,) position, got {c.shape}")
        target = c[:2] - pivot[:2]
        if np.hypot(*target) < 1e-6:
            raise ConfigError("the camera stands where the subject starts: face_camera is undefined")
    ang = np.arctan2(target[1], target[0]) - np.arctan2(f[1], f[0])
    G = np.eye(4)
    G[:3, :3] = _rot_z(ang)
    G[:3, 3] = pivot - G[:3, :3] @ pivot
    if anim.object_matrix is not None:
        return replace(anim, object_matrix=G @ np.where(anim.valid[:, None, None], anim.object_matrix, np.eye(4)))
    qn, ln = np.array(anim.quat_wxyz), np.array(anim.location_m)
    for r in roots:
        qn[:, r], ln[:, r] = bone_basis(skel, int(r), G @ Pr[r], None)
    animated = np.array(anim.animated)
    animated[roots] = True
    return replace(anim, quat_wxyz=qn, location_m=ln, animated=animated)


# -- foot locking -------------------------------------------------------------------------------
_LEGS = (("thigh.L", "shin.L", "foot.L"), ("thigh.R", "shin.R", "foot.R"))


def _runs_of(mask: np.ndarray) -> list[tuple[int, int]]:
    return valid_runs(mask)


def _contacts(z: np.ndarray, speed: np.ndarray, valid: np.ndarray, z_ref: float, cfg: CleanupConfig,
              fps: float) -> np.ndarray:
    c = valid & (z < z_ref + cfg.foot_height_tol_m) & (speed < cfg.foot_speed_tol_mps)
    # close one- and two-frame gaps inside a contact, then drop contacts that are too short
    for a, b in _runs_of(~c):
        if a > 0 and b < len(c) and b - a <= 2 and valid[a:b].all():
            c[a:b] = True
    min_n = max(1, int(round(cfg.foot_min_contact_s * fps)))
    for a, b in _runs_of(c):
        if b - a < min_n:
            c[a:b] = False
    return c


def _slide(A: np.ndarray, contact: np.ndarray) -> float:
    """Horizontal ankle travel (m) between consecutive frames that are both in one contact."""
    both = contact[1:] & contact[:-1]
    d = np.linalg.norm(A[1:, :2] - A[:-1, :2], axis=1)
    return float(d[both].sum())


def lock_feet(anim: BoneAnimation, config: CleanupConfig | None = None) -> tuple[BoneAnimation, FootLockStats]:
    """Hold the human rig's ankles still during floor contacts (module notes). Returns the new
    animation (thigh, shin and foot channels changed in and around contacts, foot bones animated)
    and :class:`FootLockStats` (foot slide before/after, in metres of horizontal ankle travel)."""
    cfg = CleanupConfig() if config is None else config
    if not isinstance(cfg, CleanupConfig):
        raise ConfigError(f"config must be a CleanupConfig, got {type(cfg).__name__}")
    skel = anim.skeleton
    missing = [n for leg in _LEGS for n in leg if n not in skel.names]
    if missing:
        raise ConfigError(f"foot locking works on the human rig; this skeleton lacks {', '.join(missing)} "
                          "(lock the feet before retargeting)")
    valid = anim.valid
    n = len(anim)
    om = anim.object_matrix
    legs = [tuple(skel.index(b) for b in leg) for leg in _LEGS]
    Pd = partial_pose_matrices(anim, [b for leg in legs for b in leg])     # world poses of the legs
    P = np.zeros((n, len(skel), 4, 4))                   # only the legs' bones and ancestors are filled
    for i, m in Pd.items():
        P[:, i] = m
    L = skel.length_m
    ankles = [P[:, sh, :3, 3] + P[:, sh, :3, 1] * L[sh] for _th, sh, _ft in legs]
    if cfg.floor_z_m is None:
        zs = np.concatenate([a[valid, 2] for a in ankles])
        z_ref = float(np.percentile(zs, 5))
        floor = z_ref - float(skel.rest_matrix[legs[0][2], 2, 3] - min(skel.heads_m[:, 2].min(), skel.tails_m[:, 2].min()))
    else:
        floor = cfg.floor_z_m
        sole = min(skel.heads_m[:, 2].min(), skel.tails_m[:, 2].min())
        z_ref = floor + float(skel.rest_matrix[legs[0][2], 2, 3] - sole)
    k_blend = int(round(cfg.foot_blend_s * anim.fps))
    P_new = P.copy()
    stats_contacts = stats_frames = 0
    before = after = 0.0
    reach_err = 0.0
    for (th, sh, ft), A in zip(legs, ankles):
        vel = np.gradient(A, axis=0) * anim.fps if n > 1 else np.zeros_like(A)
        speed = np.linalg.norm(vel[:, :2], axis=1)
        # a speed next to an invalid frame is not measured
        bad = ~valid | np.concatenate([[False], ~valid[:-1]]) | np.concatenate([~valid[1:], [False]])
        speed = np.where(bad & valid, np.inf, speed)
        contact = _contacts(A[:, 2], speed, valid, z_ref, cfg, anim.fps)
        runs = _runs_of(contact)
        if not runs:
            continue
        stats_contacts += len(runs)
        stats_frames += int(contact.sum())
        before += _slide(A, contact)
        weight = np.zeros(n)
        target = A.copy()
        dist = np.full(n, np.inf)
        for a, b in runs:
            lock = np.median(A[a:b], axis=0)
            lo, hi = max(0, a - k_blend), min(n, b + k_blend)
            idx = np.arange(lo, hi)
            w = np.ones(len(idx))
            pre, post = idx < a, idx >= b
            w[pre] = (idx[pre] - (a - k_blend - 1)) / (k_blend + 1.0)
            w[post] = ((b + k_blend) - idx[post]) / (k_blend + 1.0)
            dd = np.where(pre, a - idx, np.where(post, idx - b + 1, 0))
            closer = (dd < dist[idx]) & valid[idx]
            sel = idx[closer]
            weight[sel] = w[closer]
            target[sel] = A[sel] + w[closer][:, None] * (lock - A[sel])
            dist[sel] = dd[closer]
        f = np.flatnonzero(weight > 0)
        H = P[f, th, :3, 3]
        a_len = np.linalg.norm(P[f, sh, :3, 3] - H, axis=1)     # hip -> knee
        b_len = np.full(len(f), L[sh])                          # knee -> ankle
        T = target[f]
        dv = T - H
        d_raw = np.linalg.norm(dv, axis=1)
        u = dv / np.maximum(d_raw, 1e-12)[:, None]
        d = np.clip(d_raw, np.abs(a_len - b_len) + 1e-6, (a_len + b_len) * (1.0 - 1e-6))
        nrm = P[f, th, :3, 0]                                   # knee hinge axis (thigh bone x)
        nrm = nrm - np.sum(nrm * u, axis=1, keepdims=True) * u
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        wdir = np.cross(u, nrm)                                 # towards the knee's front
        cos_a = np.clip((a_len ** 2 + d ** 2 - b_len ** 2) / (2 * a_len * d), -1.0, 1.0)
        sin_a = np.sqrt(1.0 - cos_a ** 2)
        K = H + a_len[:, None] * (cos_a[:, None] * u + sin_a[:, None] * wdir)
        Tr = H + d[:, None] * u
        reach_err = max(reach_err, float(np.abs(d_raw - d).max(initial=0.0)))
        for bone, head, tip, ln in ((th, H, K, a_len), (sh, K, Tr, b_len)):
            y = (tip - head) / ln[:, None]
            R = np.stack([nrm, y, np.cross(nrm, y)], axis=2)
            P_new[f, bone, :3, :3] = R
            P_new[f, bone, :3, 3] = head
        P_new[f, ft, :3, 3] = Tr                                # the foot keeps its world orientation
        A_new = P_new[:, sh, :3, 3] + P_new[:, sh, :3, 1] * L[sh]
        after += _slide(A_new, contact)
    if stats_contacts == 0:
        return anim, FootLockStats(0, 0, 0.0, 0.0, floor, 0.0)
    inv_om = None if om is None else rigid_inverse(np.where(valid[:, None, None], om, np.eye(4)))
    qn, ln_ = np.array(anim.quat_wxyz), np.array(anim.location_m)
    animated = np.array(anim.animated)
    for leg in legs:
        for b in leg:                                    # armature-space poses -> basis of the changed bones
            pb, pp = P_new[:, b], P_new[:, skel.parents[b]]
            if inv_om is not None:
                pb, pp = inv_om @ pb, inv_om @ pp
            q, loc = bone_basis(skel, b, pb, pp)
            qn[:, b] = q
            ln_[:, b] = np.where(np.abs(loc) < 1e-12, 0.0, loc)
            animated[b] = True
    out = replace(anim, quat_wxyz=qn, location_m=ln_, animated=animated)
    return out, FootLockStats(stats_contacts, stats_frames, before, after, float(floor), reach_err)


# -- all together -------------------------------------------------------------------------------
def run_cleanup(anim: BoneAnimation, config: CleanupConfig | None = None, camera_pos_world=None) -> CleanupResult:
    """Heading, then smoothing, then foot locking (so the locks survive), as ``config`` says.
    ``stats``: 'smoothing_cutoff_hz' (None when off), 'foot_lock' (:class:`FootLockStats` as a dict
    or None), 'heading'."""
    cfg = CleanupConfig() if config is None else config
    if not isinstance(cfg, CleanupConfig):
        raise ConfigError(f"config must be a CleanupConfig, got {type(cfg).__name__}")
    if not isinstance(anim, BoneAnimation):
        raise ConfigError(f"expected a BoneAnimation, got {type(anim).__name__}")
    stats: dict = {"heading": cfg.heading, "smoothing_cutoff_hz": None, "foot_lock": None}
    out = align_heading(anim, cfg.heading, camera_pos_world)
    if cfg.smoothing and cfg.smoothing_amount > 0:
        fc = smoothing_cutoff_hz(cfg.smoothing_amount)
        out = smooth(out, cfg.smoothing_amount)
        stats["smoothing_cutoff_hz"] = fc if fc < 0.45 * out.fps else None
    if cfg.foot_lock and all(n in out.skeleton.names for leg in _LEGS for n in leg) and out.animated[
            [out.skeleton.index(leg[0]) for leg in _LEGS]].all():
        out, fl = lock_feet(out, cfg)
        stats["foot_lock"] = fl.__dict__.copy()
    return CleanupResult(out, stats)


def apply_cleanup(anim: BoneAnimation, config: CleanupConfig | None = None, camera_pos_world=None) -> BoneAnimation:
    """:func:`run_cleanup` without the statistics."""
    return run_cleanup(anim, config, camera_pos_world).animation
