"""The search for the head-neck-trunk template's configuration (thesis Sec. 3.2.3, Eq. 3.4, 3.14):
:func:`fit_template` scores hypotheses by the model of :mod:`.template_model`.

Hypotheses (Sec. 3.2.3): the thesis's initialisation (centre of gravity, minimal oriented segment
through it for torso width and axis, shoulder line where the width drops under 90 %), a
distance-transform initialisation, and while tracking the last frame's configuration with local
samples; each is refined by a small vectorised random search.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from .accel import compiled
from .body import BodyCalibration
from .grid import pixels_of
from .template_model import (_AL, _BE, _C, _HN, _HT, _NP, _PHI, _R0, _WT, _X, _Y, HNTTemplate, _lookup, _priors,
                             _Scorer)

__all__ = ["fit_template", "thesis_initial_params", "dt_initial_params", "top_initial_params"]


def thesis_initial_params(mask: np.ndarray, calib: BodyCalibration, s: float, up_angle: float) -> np.ndarray | None:
    """Initial HNT parameters by the thesis's procedure (Sec. 3.2.3), or None.

    Centre of gravity (COG); oriented segments through it inside the foreground: the shortest
    gives the torso width and (its normal) the torso axis; a segment perpendicular to the axis
    moves up from the COG until it is shorter than 90 % of the torso width: the shoulder line.
    """
    vs, us = pixels_of(mask)
    if vs.size < 20:
        return None
    n = vs.size
    cog = np.array([us.sum() / n, vs.sum() / n])  # = the means (integer sums: exact in any order)
    h, w = mask.shape
    flat_mask = np.append(mask.ravel(), False)  # padded once for the many look-ups below

    def inside_at(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return _lookup(mask, u, v, flat_mask)

    cu, cv = round(float(cog[0])), round(float(cog[1]))  # np.rint's nearest pixel (halves to even)
    if not (0 <= cu < w and 0 <= cv < h and mask[cv, cu]):
        # the COG fell into a gap: start from the foreground pixel nearest to it
        j = int(np.argmin((us - cog[0]) ** 2 + (vs - cog[1]) ** 2))
        cog = np.array([us[j], vs[j]], dtype=np.float64)
    R = int(max(h, w))
    steps = np.arange(R, dtype=np.float64)
    K = min(R, max(16, R // 4))  # most runs end within the first K steps
    ang = up_angle + np.radians(np.arange(-60, 61, 10)) + np.pi / 2  # segment directions near horizontal
    d = np.stack((np.cos(ang), np.sin(ang)), axis=1)  # (A, 2)

    kern = compiled(_run_len_loop)

    def run_len(origin: np.ndarray, dirs: np.ndarray, n_steps: int = K) -> np.ndarray:
        """Steps (< R) from each origin (..., 2) along its direction (..., 2) to the first background
        pixel (0 when there is none within R steps); tried on the first ``n_steps`` steps, and
        on all R for the rays still inside the foreground after them."""
        o, dd = origin.reshape(-1, 2), dirs.reshape(-1, 2)
        if kern is not None:
            return kern(mask, np.ascontiguousarray(o, dtype=np.float64), np.ascontiguousarray(dd, dtype=np.float64),
                        R).astype(np.float64).reshape(origin.shape[:-1])
        st = steps[:n_steps]
        inside = inside_at(o[:, 0, None] + dd[:, 0, None] * st, o[:, 1, None] + dd[:, 1, None] * st)
        inside[:, 0] = True
        first = np.argmin(inside, axis=-1)  # first background step; 0: none yet
        if n_steps < R:
            more = np.flatnonzero(first == 0)
            if more.size:
                first[more] = run_len(o[more], dd[more], R)
        return first.astype(np.float64).reshape(origin.shape[:-1])

    both = run_len(np.broadcast_to(cog, (2 * len(d), 2)), np.concatenate((d, -d)))  # both ways at once
    lens = both[:len(d)] + both[len(d):]
    i = int(np.argmin(lens))
    width = float(lens[i])
    seg_dir = d[i]
    axis = np.array([seg_dir[1], -seg_dir[0]])
    up = np.array([math.sin(up_angle), -math.cos(up_angle)])
    if axis @ up < 0:
        axis = -axis
    # centre the axis point on the segment's middle
    fwd, bwd = run_len(np.broadcast_to(cog, (2, 2)), np.stack((seg_dir, -seg_dir)))
    centre = cog + seg_dir * 0.5 * (fwd - bwd)
    # shoulder line: the first perpendicular segment above the COG shorter than 90 % of the width,
    # skipping the first few rows (the narrowest cross-section is often at the COG itself); the
    # rows are tested in blocks (16, 32, 64 ... rows) from the first eligible one up to a hit
    min_t = 0.15 * calib.torso_height_m * s
    t_sh = calib.torso_height_m * s * 0.6  # no narrowing found
    first = max(math.floor(min_t) + 1, 0)  # the first whole row above min_t (rows 0 .. R - 1)
    rows = compiled(_shoulder_row_loop)
    if rows is not None:
        hit = rows(mask, centre, axis, seg_dir, first, R, 0.9 * width)
    else:
        hit = -1
        pts = centre[None] + axis[None] * np.arange(0, R, dtype=np.float64)[:, None]
        dirs2 = np.stack((seg_dir, -seg_dir))[:, None]  # (2, 1, 2): forward, backward
        lo, block = first, 16
        while lo < R and hit < 0:
            p = pts[lo:lo + block]
            l_fb = run_len(np.broadcast_to(p, (2,) + p.shape), np.broadcast_to(dirs2, (2,) + p.shape))
            found = np.flatnonzero((l_fb[0] + l_fb[1] < 0.9 * width) & inside_at(p[:, 0], p[:, 1]))
            hit = lo + int(found[0]) if found.size else -1
            lo, block = lo + block, 2 * block
    if hit >= 0:
        t_sh = float(hit)
    shoulder_mid = centre + axis * t_sh
    alpha = math.atan2(axis[0], -axis[1]) - up_angle
    alpha = (alpha + math.pi) % (2 * math.pi) - math.pi
    mu, _ = _priors(calib, s, False)
    wT = min(width, mu[1] * 1.15) if width > 0.5 * mu[1] else mu[1]
    return np.array([shoulder_mid[0], shoulder_mid[1], alpha, wT, mu[2], 0.0, mu[3], mu[0], 0.0, mu[4]])


def _run_len_loop(mask, o, d, R):
    """numba kernel of thesis_initial_params' run lengths: for each ray (origin ``o[i]``, direction
    ``d[i]``) the first step t in 1 .. R - 1 whose nearest pixel (``np.rint``, as :func:`_lookup`) is
    background or outside the image, else 0; the positions o + d t in float64 as the array form
    computes them."""
    h, w = mask.shape
    n = o.shape[0]
    out = np.zeros(n, np.int64)
    for i in range(n):
        ox, oy, dx, dy = o[i, 0], o[i, 1], d[i, 0], d[i, 1]
        for t in range(1, R):
            u = ox + dx * np.float64(t)
            v = oy + dy * np.float64(t)
            if not (np.isfinite(u) and np.isfinite(v)):
                out[i] = t
                break
            ui = np.int64(np.rint(u))
            vi = np.int64(np.rint(v))
            if ui < 0 or ui >= w or vi < 0 or vi >= h or not mask[vi, ui]:
                out[i] = t
                break
    return out


def _shoulder_row_loop(mask, centre, axis, seg_dir, first, R, max_len):
    """numba kernel of thesis_initial_params' shoulder line: the first row t (first .. R - 1) whose
    point ``centre + axis t`` is foreground and whose segment along ``seg_dir`` through it, the run
    lengths forward and backward as :func:`_run_len_loop` counts them, is shorter than ``max_len``;
    -1 when there is none. The positions in float64 as the array form computes them."""
    h, w = mask.shape
    for t in range(first, R):
        px = centre[0] + axis[0] * np.float64(t)
        py = centre[1] + axis[1] * np.float64(t)
        if not (np.isfinite(px) and np.isfinite(py)):
            continue
        ui, vi = np.int64(np.rint(px)), np.int64(np.rint(py))
        if ui < 0 or ui >= w or vi < 0 or vi >= h or not mask[vi, ui]:
            continue
        total = 0
        for sign in (1.0, -1.0):
            dx, dy = sign * seg_dir[0], sign * seg_dir[1]
            for k in range(1, R):
                u = px + dx * np.float64(k)
                v = py + dy * np.float64(k)
                if not (np.isfinite(u) and np.isfinite(v)):
                    total += k
                    break
                uk, vk = np.int64(np.rint(u)), np.int64(np.rint(v))
                if uk < 0 or uk >= w or vk < 0 or vk >= h or not mask[vk, uk]:
                    total += k
                    break
        if np.float64(total) < max_len:
            return t
    return -1


def dt_initial_params(mask: np.ndarray, calib: BodyCalibration, s: float, up_angle: float,
                      dt: np.ndarray | None = None) -> np.ndarray | None:
    """Initial parameters from the distance transform: the torso is the thickest part."""
    if dt is None:
        dt = cv2.distanceTransform(mask.view(np.uint8), cv2.DIST_L2, 3)
    mx = float(dt.max())
    if mx < 1.0:
        return None
    thick = dt > 0.65 * mx
    vs, us = pixels_of(thick)
    c = np.array([us.mean(), vs.mean()])
    mu, _ = _priors(calib, s, False)
    up = np.array([math.sin(up_angle), -math.cos(up_angle)])
    # torso centre sits about 45 % of the torso height below the shoulder line
    sm = c + up * 0.5 * mu[2]
    return np.array([sm[0], sm[1], 0.0, min(2 * mx * 1.05, mu[1] * 1.15), mu[2], 0.0, mu[3], mu[0], 0.0, mu[4]])


def top_initial_params(mask: np.ndarray, calib: BodyCalibration, s: float, up_angle: float,
                       dt: np.ndarray | None = None) -> np.ndarray | None:
    """Initial parameters hung from the top of the head: the highest foreground pixel above the
    trunk (a band of half the torso width around the distance-transform centre) is the top of the
    head; the head, neck and torso follow below it with their prior sizes."""
    if dt is None:
        dt = cv2.distanceTransform(mask.view(np.uint8), cv2.DIST_L2, 3)
    mx = float(dt.max())
    if mx < 1.0:
        return None
    vs, us = pixels_of(dt > 0.65 * mx)
    c = np.array([us.mean(), vs.mean()])
    up = np.array([math.sin(up_angle), -math.cos(up_angle)])
    side = np.array([-up[1], up[0]])
    mv, mu_ = pixels_of(mask)
    rel = np.stack((mu_ - c[0], mv - c[1]), axis=1)
    lat = rel @ side
    hgt = rel @ up
    mu, _ = _priors(calib, s, False)
    band = np.abs(lat) <= 0.25 * mu[1]
    if not band.any():
        return None
    top = float(np.max(hgt[band])) + 0.5
    sm = c + up * (top - mu[0] - mu[3] - mu[4])
    return np.array([sm[0], sm[1], 0.0, mu[1], mu[2], 0.0, mu[3], mu[0], 0.0, mu[4]])


_STEP = np.array([1.0, 1.0, 0.08, 0.05, 0.05, 0.12, 0.08, 0.06, 0.12, 0.15])  # relative / absolute step scales


_STEP_L = _STEP.tolist()


def _perturb(rng: np.random.Generator, base: np.ndarray, n: int, scale: float, s_unit: float) -> np.ndarray:
    """(n, 10) random configurations around ``base`` (10,): Gaussian steps of ``_STEP`` (sizes relative
    to the base's, positions in units of ``s_unit`` px) times ``scale``; h_N stays >= 0.5 px."""
    b, st = base.tolist(), _STEP_L  # the step scales in plain floats (same products, no numpy overhead)
    step = np.array((st[_X] * s_unit, st[_Y] * s_unit, st[_AL], st[_WT] * b[_WT], st[_HT] * b[_HT], st[_PHI],
                     st[_C] * b[_C], st[_R0] * b[_R0], st[_BE], st[_HN] * max(b[_HN], 1.0)))
    out = rng.standard_normal((n, _NP))
    out *= step
    out *= scale
    out += base
    np.maximum(out[:, _HN], 0.5, out=out[:, _HN])
    return out


def _head_centre_xy(params: np.ndarray) -> tuple[float, float]:
    """:attr:`HNTTemplate.head_centre` of ``params`` (absolute alpha) by the same arithmetic in plain
    floats (no template object)."""
    p = params.tolist()
    a0, a1 = math.sin(p[_AL]), -math.cos(p[_AL])          # axis
    n0, n1 = p[_X] + a0 * p[_HN], p[_Y] + a1 * p[_HN]     # neck top
    c, s = math.cos(p[_PHI]), math.sin(p[_PHI])           # _rot(axis, phi)
    return n0 + (c * a0 - s * a1) * p[_C], n1 + (s * a0 + c * a1) * p[_C]


def fit_template(mask: np.ndarray, calib: BodyCalibration, px_per_m: float, up_angle: float,
                 previous: np.ndarray | None, measured: bool, accept_logp: float,
                 rng: np.random.Generator, n_iter: int = 2, n_samples: int = 72, fore: float = 1.0,
                 start: np.ndarray | None = None, detect: bool = True) -> HNTTemplate | None:
    """Best HNT configuration for ``mask`` (grid crop, bool) or None when nothing fits at all.

    previous: last frame's parameters (absolute alpha) in this crop's coordinates: a tracking
    hypothesis with local samples around it and the temporal prior (Sec. 3.2.3, Eq. 3.4); when
    they explain the image well the search stays local, else the detection hypotheses (thesis
    initialisation, distance transform, top of the head) are added.
    start: another hypothesis (absolute alpha) without a temporal prior (a refit).
    detect: also generate the detection hypotheses (always when there is nothing to track).
    """
    s = px_per_m
    unit = 0.03 * s  # 3 cm
    predicted = None
    local = []
    if previous is not None:
        prev = np.array(previous, dtype=np.float64)
        prev[_AL] -= up_angle
        predicted = np.concatenate((prev, _head_centre_xy(np.asarray(previous, dtype=np.float64))))
        local.append(prev)
    if start is not None:
        st = np.array(start, dtype=np.float64)
        st[_AL] -= up_angle
        local.append(st)

    # score_params with this call's mask and constants prepared once (the temporal prior may be
    # dropped below)
    score = _Scorer(mask, calib, s, up_angle, measured, predicted, fore)

    def search(starts: list, n_first: int, iters: int):
        S0 = np.stack(starts)
        P = np.concatenate([S0] + [_perturb(rng, p0, max(8, n_first // len(starts)), 1.0, unit) for p0 in starts])
        lp, _ = score(P)
        order = np.argsort(-lp)[:2]
        best, best_lp = P[order], lp[order]
        for it in range(iters):
            scale = 0.5 ** (it + 1)
            Q = np.concatenate([best] + [_perturb(rng, b, n_samples // 3, scale, unit) for b in best])
            lq, _ = score(Q)
            order = np.argsort(-lq)[:2]
            best, best_lp = Q[order], lq[order]
        return best, best_lp

    def refine(p0: np.ndarray, lp0: float, iters: int):
        """Coordinate search: every parameter one step up and down (one vectorised evaluation),
        all improving steps taken together; steps halve each round."""
        cur, cur_lp = p0.copy(), lp0
        for it in range(iters):
            step = _STEP.copy() * (0.5 ** it) * 0.6
            step[[_X, _Y]] *= unit
            for i in (_WT, _HT, _C, _R0):
                step[i] *= cur[i]
            step[_HN] *= max(cur[_HN], 1.0)
            D = np.concatenate((np.diag(step), -np.diag(step)))
            Q = cur[None] + D
            Q[:, _HN] = np.maximum(Q[:, _HN], 0.5)
            lq, _ = score(Q)
            gain = np.maximum(lq[:_NP], lq[_NP:]) - cur_lp
            move = np.where(lq[:_NP] >= lq[_NP:], step, -step) * (gain > 0)
            if not np.any(gain > 0):
                continue
            # candidates: all improving steps together, and the best single step (already scored:
            # a row's score does not depend on the other rows of the batch)
            k = int(np.argmax(lq))
            moved = cur + move
            lc = np.array((score(moved[None])[0][0], lq[k]))
            j = int(np.argmax(lc))
            if lc[j] > cur_lp:
                cur, cur_lp = (moved if j == 0 else Q[k].copy()), float(lc[j])
        return cur, cur_lp

    # Sec. 3.2.3: "During the tracking, we generate the HNT hypotheses both from the above described
    # method and locally sampled HNT configurations based on the tracked configuration"
    inits = []
    if detect or not local:
        dt = cv2.distanceTransform(mask.view(np.uint8), cv2.DIST_L2, 3)
        cands = (thesis_initial_params(mask, calib, s, up_angle), dt_initial_params(mask, calib, s, up_angle, dt),
                 top_initial_params(mask, calib, s, up_angle, dt))
        inits = [p0 for p0 in cands if p0 is not None and np.all(np.isfinite(p0))]
    best = best_lp = None
    if local:
        # one evaluation: the tracked configuration, samples around it and the detection hypotheses
        S0 = np.stack(local)
        Pl = np.concatenate([S0] + [_perturb(rng, p0, max(8, (n_samples // 2) // len(local)), 1.0, unit) for p0 in local]
                            + ([np.stack(inits)] if inits else []))
        lp, _, tmp_lp = score(Pl, with_temporal=True)
        n_inits = len(inits)
        static = lp - tmp_lp  # the image evidence and the body priors, without the tracking prior
        li = static[len(lp) - n_inits:] if n_inits else np.zeros(0)
        lp_loc = lp[: len(lp) - n_inits]
        order = np.argsort(-lp_loc)[:2]
        best, best_lp = Pl[order], lp_loc[order]
        best_static = float(static[order[0]])
        # an initialisation that explains the image better than the tracked configuration (a
        # tracking trap) triggers the full search
        need_full = best_lp[0] < accept_logp * 0.35 or (n_inits and li.max() > best_static - 0.5)
    else:
        need_full = True
        best_static = -np.inf
    if need_full and inits:
        starts = ([best[0]] if best is not None else []) + inits
        best2, lp2 = search(starts, n_samples, n_iter)
        if best is None or lp2[0] > best_lp[0]:
            best, best_lp = best2, lp2
        else:
            _, _, t2 = score(best2[:1], with_temporal=True)
            if float(lp2[0] - t2[0]) > best_static + 2.0:  # much better evidence: leave the trap
                score.set_predicted(None)
                best, best_lp = best2, lp2 - t2
    if best is None:
        return None
    p, lp_final = refine(best[0], float(best_lp[0]), 1)
    p = p.copy()
    p[_AL] = (p[_AL] + math.pi) % (2 * math.pi) - math.pi
    p[_AL] += up_angle  # store the absolute image angle
    return HNTTemplate(p, lp_final, bool(lp_final > accept_logp), s, calib, fore=fore)
