"""The per-limb fit (thesis Eq. 3.24-3.25), here in 3D.

:func:`fit_limbs` / :func:`fit_limb_geodesic`: the labelled pixels are ordered by their geodesic
distance (metres, over the 3D points) from the limb's root (:mod:`.limb_start_pixels`) into a medial
polyline (:mod:`.limb_medial_line`: surface points pushed back by the limb radius along their rays),
and the articulated limb (root -> elbow / knee -> wrist / ankle, lengths from the body calibration)
is laid along it (:mod:`.limb_joints`), so foreshortened limbs keep their true segment lengths; the
thesis's 2D criterion ``E = N01 + N10 + w |l1 - l2|`` becomes "the joints lie on the medial line at
the calibrated lengths", with the elbow of an arm pointing at the camera from two-link inverse
kinematics; joints that are only guessed (tip, extrapolation, inverse kinematics) are flagged not
``reliable`` and reported as predicted.

All arrays are on the working-grid crop of the subject (see :mod:`.grid`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from ..vecmath import row_norms
from .graphs import geodesic_min, grid_graph
from .grid import flat_pixels_of
from .limb_joints import (IK_SEEN_M, IK_SEEN_SPAN, _along_segment, _arc_lengths, _elbow_ik, _joints_along_line,
                          _point_along, _point_at_distance, _polyline_locate, _vnorm)
from .limb_medial_line import _axis_polyline, _medial_bins
from .limb_start_pixels import SOURCES_3D, _source_index, _start_in_3d

__all__ = ["LimbFit", "fit_limbs", "fit_limb_geodesic", "BRIDGE_M", "BRIDGE_FAR_M", "BRIDGE_ROUNDS",
           "BRIDGE_MIN_AREA_M2"]


@dataclass(eq=False)
class LimbFit:
    """Result of :func:`fit_limb_geodesic` (camera frame metres; NaN rows where not found).

    joints: (3, 3) root, middle (elbow / knee), end (wrist / ankle) joint centres; tip: (3,)
    found: (3,) bool which joints were observed; polyline: (n, 3) medial axis points;
    polyline_uv: (n, 2) their grid-crop pixels; reach_m: 3D distance from the root to the tip;
    n_px: labelled pixels used; coverage: length of the medial line over the two segments' (<= 1);
    reliable: (3,) bool, joints found by the lengths along a medial line that reaches them, and an
    elbow placed by inverse kinematics where the medial line bends at it (:data:`IK_SEEN_M`)
    (the others, placed at the tip, extrapolated or by inverse kinematics off the line, are kept
    for tracking but not reported as observed: measured on simulated clips they are wrong by over
    15 cm in 40-100 % of the frames).
    """

    joints: np.ndarray
    tip: np.ndarray
    found: np.ndarray
    polyline: np.ndarray
    polyline_uv: np.ndarray
    reach_m: float
    n_px: int
    coverage: float
    depth_hist: np.ndarray | None = None
    bend: float = 0.0
    notes: list = field(default_factory=list)
    reliable: np.ndarray = field(default_factory=lambda: np.ones(3, bool))


#: an arm's labelled pixels that the geodesic from its root does not reach, in blobs of at least
#: BRIDGE_MIN_AREA_M2 (image-plane area at the limb), join its medial line across a 3D gap of at
#: most BRIDGE_M from the reached pixels within BRIDGE_FAR_M (geodesic) of its far end; at most
#: BRIDGE_ROUNDS joins one after another. This is the forearm in front of the trunk. It is cut off
#: from the upper arm beside the trunk where it lies within the slicing's first step of the trunk
#: surface (the elbow and wrist held against the belly): without the join the medial line ends at
#: the trunk and the wrist is not reported. The fit's notes then say "bridged". Measured on the
#: accuracy matrix over five seeds of the template's sampling: found 93.14 -> 94.25 %, limb joints
#: within 10 cm 79.42 -> 80.43 %, more than 15 cm off 3.90 -> 4.35 % (the joined forearms' joints
#: are 10 cm off in the median)
BRIDGE_M, BRIDGE_FAR_M, BRIDGE_ROUNDS, BRIDGE_MIN_AREA_M2 = 0.10, 0.08, 2, 0.002


def _bridges(g: np.ndarray, fin: np.ndarray, lv_all: np.ndarray, pts: np.ndarray, limbs: list, G,
             min_px: float):
    """Edges for :func:`fit_limbs`' graph that join each of ``limbs`` (indices; pixel labels are
    index + 1) to its unreached blobs (see BRIDGE_M): (symmetric sparse matrix of 3D lengths, the
    limbs joined), or None when no blob is within reach."""
    rows, cols, gaps, joined = [], [], [], []
    comp = None
    for i in limbs:
        mine = lv_all == i + 1
        unr = np.flatnonzero(mine & ~fin)
        if unr.size < min_px:
            continue
        rea = np.flatnonzero(mine & fin)
        if rea.size == 0:
            continue
        gr = g[rea]
        far = rea[gr >= gr.max() - BRIDGE_FAR_M]
        d = row_norms(pts[far][:, None, :] - pts[unr][None, :, :])  # (far, unreached) 3D gaps
        near = d < BRIDGE_M
        if not near.any():
            continue
        if comp is None:
            # G is symmetric: its strongly connected components are its connected components,
            # found without the transposed copy that directed=False makes
            comp = connected_components(G.csr, directed=True, connection="strong")[1]
        cu = comp[unr]
        near &= (np.bincount(cu)[cu] >= min_px)[None, :]  # blobs, not stray labelled pixels
        a, b = np.nonzero(near)
        if a.size == 0:
            continue
        rows.append(far[a])
        cols.append(unr[b])
        gaps.append(d[a, b])
        joined.append(i)
    if not rows:
        return None
    r, c = np.concatenate(rows), np.concatenate(cols)
    w = np.maximum(np.concatenate(gaps), 1e-6)
    n = len(lv_all)
    M = csr_matrix((np.concatenate((w, w)), (np.concatenate((r, c)), np.concatenate((c, r)))), shape=(n, n))
    return M, joined


def fit_limbs(masks: dict[str, np.ndarray], P: np.ndarray, roots: dict, lengths: dict, radii: dict,
              grid_px_m: float, depth_jump_m: float, end_lengths: dict | None = None,
              barrier: np.ndarray | None = None, bridge: bool = True) -> dict[str, "LimbFit | None"]:
    """:func:`fit_limb_geodesic` for several limbs with one geodesic-distance computation (disjoint
    masks): masks, roots ((uv, cam) per limb), lengths, radii and end_lengths are keyed by limb.
    barrier: (h, w) bool pixels where a limb region is cut off (the trunk template): a medial line
    ending next to it ends there, not at the finger tips. The geodesic starts at each limb's pixels
    nearest to its root in the image, or in 3D for the limbs of :data:`SOURCES_3D` when the image's
    are far from the root in 3D (:func:`_start_in_3d`). bridge: the arms (the limbs with an end
    length) join their unreached blobs (BRIDGE_M)."""
    names = [k for k in masks if masks[k].any() and np.isfinite(roots[k][1]).all()]
    out: dict = {k: None for k in masks}
    if not names:
        return out
    # every limb's pixels with depth from one label image and one nonzero (raster order, as a
    # nonzero per limb gives them); each limb's start pixels on its pixel lists
    lab = np.zeros(P.shape[:2], np.int32)
    for i, k in enumerate(names):
        lab[masks[k]] = i + 1
    lab *= P[..., 2] > 0  # only pixels with depth
    flat, vs, us = flat_pixels_of(lab)
    lv_all = lab.reshape(-1).take(flat)  # = lab[vs, us]
    pts = np.reshape(P, (-1, P.shape[-1])).take(flat, axis=0).astype(np.float64)  # = P[vs, us]
    src_parts, dropped = [], []
    for i, k in enumerate(names):
        mine = np.flatnonzero(lv_all == i + 1)
        close = _source_index(us[mine], vs[mine], pts[mine, 2], roots[k][0])
        if k in SOURCES_3D:
            close = _start_in_3d(close, pts[mine], roots[k][1], grid_px_m)
        if close is None:
            dropped.append(i + 1)
        else:
            src_parts.append(mine[close])
    if not src_parts:
        return out
    src = np.sort(np.concatenate(src_parts))
    if dropped:  # a limb without start pixels is no part of the graph
        node = ~np.isin(lv_all, dropped)
        src = (np.cumsum(node) - 1)[src]
        vs, us, lv_all, pts = vs[node], us[node], lv_all[node], pts[node]
    # the geodesic distance over the limbs' 3D points, paths within one limb (geodesic_distance on
    # the pixel lists)
    G = grid_graph(vs, us, lab.shape, pts, depth_jump_m, lv_all)
    g = geodesic_min(G, src)
    fin = np.isfinite(g)
    # arms: the blobs of a limb's pixels that the geodesic does not reach join it across a short
    # 3D gap (:func:`_bridges`), at most BRIDGE_ROUNDS times
    arms = [i for i, k in enumerate(names) if end_lengths is not None and end_lengths.get(k) is not None]
    bridged = np.zeros(len(names), bool)
    for _ in range(BRIDGE_ROUNDS if arms and bridge else 0):
        extra = _bridges(g, fin, lv_all, pts, arms, G, BRIDGE_MIN_AREA_M2 / (grid_px_m * grid_px_m))
        if extra is None:
            break
        G = G.plus(extra[0])
        bridged[extra[1]] = True
        g = geodesic_min(G, src)
        fin = np.isfinite(g)
    lv = lv_all[fin] - 1  # limb index of each reached pixel
    n_sel = np.bincount(lv, minlength=len(names))
    ok = n_sel >= 4
    if not ok.any():
        return out
    # the limbs' geodesic bins in one pass (:func:`_medial_bins`), then one fit per limb
    slot = np.cumsum(ok) - 1  # limb index -> its place among the fitted limbs
    take = ok[lv]
    fv, fu, fg, fl = vs[fin][take], us[fin][take], g[fin][take], slot[lv[take]]
    bw = max(0.025, 1.3 * grid_px_m)
    bins = _medial_bins(fv, fu, fg, P, bw, fl, int(ok.sum()), pts[fin][take])
    for i, k in enumerate(names):
        if not ok[i]:
            continue
        bk = bins[slot[i]]
        if bk is None:
            continue
        mine = fl == slot[i]
        out[k] = fit_limb_geodesic(fv[mine], fu[mine], fg[mine], P, roots[k][1], lengths[k], radii[k], grid_px_m,
                                   None if end_lengths is None else end_lengths.get(k), barrier, _bins=bk)
        if bridged[i] and out[k] is not None:
            out[k].notes.insert(0, "bridged")
    return out


def fit_limb_geodesic(gv: np.ndarray, gu: np.ndarray, g: np.ndarray, P: np.ndarray, root_cam: np.ndarray,
                      lengths_m: tuple[float, float], radii_m: tuple[float, float], grid_px_m: float,
                      end_m: float | None = None, barrier: np.ndarray | None = None,
                      _bins: tuple | None = None) -> "LimbFit | None":
    """Articulated fit of one limb (Eq. 3.24-3.25 in 3D, see module notes).

    gv, gu, g: the limb's pixels (crop rows / columns) and their geodesic distance (metres) from
    the limb's root end; P: (h, w, 3) crop points; root_cam: the root joint (shoulder / hip) in the
    camera frame; lengths_m: (upper, lower) segment lengths; radii_m: their radii; grid_px_m: grid
    pixel size at the limb; end_m: hand length (arms: the wrist also from the finger tips, unless
    the medial line ends at the ``barrier``, where the limb region was cut off). _bins: this limb's
    entry of :func:`_medial_bins` when :func:`fit_limbs` binned several limbs at once.
    """
    n_px = int(gv.size)
    bw = max(0.025, 1.3 * grid_px_m)
    line = _medial_polyline(gv, gu, g, P, bw, lengths_m, radii_m, _bins)
    if line is None:
        return None
    poly, uvm = line
    l1, l2 = lengths_m
    joints = np.full((3, 3), np.nan)
    found = np.zeros(3, bool)
    joints[0] = root_cam
    found[0] = True
    tip = poly[-1].copy()
    reach = _vnorm(tip - root_cam)
    notes = []
    E, W = _joints_by_lengths(poly, root_cam, l1, l2, reach, notes)
    truncated = _tip_at_barrier(uvm, barrier, notes)
    if end_m is not None and len(poly) >= 2 and not truncated:
        E, W = _end_from_tip(poly, root_cam, l1, l2, end_m, bw, reach, E, W, notes)
    if E is not None:
        joints[1] = E
        found[1] = True
    if W is not None and E is not None:
        joints[2] = W
        found[2] = True
    # coverage: how much of the two segments the medial line spans (a crude stand-in for N01 + N10)
    coverage = float(min(1.0, len(poly) * bw / max(l1 + l2, 1e-6)))
    reliable = _reliable_joints(poly, root_cam, l1, l2, end_m, reach, E, found, notes)
    if end_m is not None and not (reliable[1] and reliable[2]):
        Es, Ws = _joints_along_line(poly, root_cam, l1, l2)
        if Es is not None and not reliable[1]:
            joints[1] = Es
            found[1] = reliable[1] = True
            notes.append("mid along line")
        if Ws is not None and not reliable[2]:
            joints[2] = Ws
            found[2] = reliable[2] = True
            notes.append("end along line")
    bend = 0.0  # the angle at the middle joint
    if found[1] and found[2]:
        u1, u2 = joints[1] - root_cam, joints[2] - joints[1]
        den = _vnorm(u1) * _vnorm(u2)
        if den > 1e-9:
            bend = math.degrees(math.acos(min(1.0, max(-1.0, float(u1 @ u2) / den))))
    return LimbFit(joints, tip, found, poly, uvm, reach, n_px, coverage, bend=bend, notes=notes, reliable=reliable)


def _medial_polyline(gv: np.ndarray, gu: np.ndarray, g: np.ndarray, P: np.ndarray, bw: float,
                     lengths_m: tuple[float, float], radii_m: tuple[float, float], bins: tuple | None
                     ) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`fit_limb_geodesic`'s medial polyline: the geodesic bins of width ``bw`` (m; ``bins``
    when given, else :func:`_medial_bins` of the pixels) on the limb's axis (:func:`_axis_polyline`),
    without the vertices off their neighbours' depth and a far-end bin of a single stray pixel.
    Returns (poly (n, 3) camera metres, its grid-crop pixels (n, 2)), or None below two vertices."""
    # geodesic bins -> medial polyline (the data of Eq. 3.24 on the limb's own pixels)
    if bins is None:
        bins = _medial_bins(gv, gu, g, P, bw)[0]
        if bins is None:
            return None
    nb, cnt, keep, means = bins
    uvm = means[:, 3:]
    poly, good = _axis_polyline(means, np.flatnonzero(keep), bw, lengths_m[0] * 0.9, radii_m)
    weight = cnt[keep]
    if not good.all():
        poly, uvm, weight = poly[good], uvm[good], weight[good]
    # drop a bin holding a single stray pixel at the far end
    if len(poly) > 3 and weight[-1] <= 1:
        poly, uvm, weight = poly[:-1], uvm[:-1], weight[:-1]
    if len(poly) < 2:
        return None
    return poly, uvm


def _joints_by_lengths(poly: np.ndarray, root_cam: np.ndarray, l1: float, l2: float, reach: float,
                       notes: list) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(middle, end) joint (3,) each or None, laid along the medial line ``poly`` by the segment
    lengths ``l1``, ``l2`` (m) from the root ``root_cam``; ``reach``: the root's distance to the line's
    tip. Appends "mid at tip" / "end extrapolated" to ``notes`` when so placed."""
    # (a) by lengths from the root: the elbow / knee where the medial line is l1 from the root,
    # along the upper segment's own axis; the end joint l2 further along the lower segment's axis
    d_root = row_norms(poly - root_cam[None])
    E, j = _point_at_distance(poly, root_cam, l1, 0, d_root)
    if E is None:
        if reach >= 0.75 * l1:
            E, j = poly[-1].copy(), len(poly) - 1  # the lower segment is hidden or folded back
            notes.append("mid at tip")
    else:
        E = _along_segment(poly, root_cam, l1, 0.4, 0.95, E, d=d_root)
    W = None
    if E is not None:
        d_mid = row_norms(poly - E[None])
        W, _ = _point_at_distance(poly, E, l2, max(j, 0), d_mid)
        beyond = max(j, 0)  # the vertices from the middle joint's on
        if W is None:
            far = _vnorm(poly[-1] - E)
            if far >= 0.6 * l2:
                W = _along_segment(poly, E, l2, 0.15, min(0.75, 0.85 * far / l2), poly[-1].copy(), d=d_mid,
                                   first=beyond)
                notes.append("end extrapolated")
        else:
            # the lower segment's direction from 15-75 % of its length: hands and feet, which bend
            # away from the segment, do not pull the end joint
            W = _along_segment(poly, E, l2, 0.15, 0.75, W, d=d_mid, first=beyond)
    return E, W


def _tip_at_barrier(uvm: np.ndarray, barrier: np.ndarray | None, notes: list) -> bool:
    """Whether the medial line's last vertex (``uvm[-1]``, grid-crop pixels) lies within two pixels
    of the ``barrier`` (where the limb region was cut off); appends "tip at trunk" to ``notes`` then."""
    truncated = False
    if barrier is not None and len(uvm):
        tu, tv = int(round(uvm[-1][0])), int(round(uvm[-1][1]))
        h, w = barrier.shape
        win = barrier[max(0, tv - 2):min(h, tv + 3), max(0, tu - 2):min(w, tu + 3)]
        truncated = bool(win.any())
        if truncated:
            notes.append("tip at trunk")
    return truncated


def _end_from_tip(poly: np.ndarray, root_cam: np.ndarray, l1: float, l2: float, end_m: float, bw: float,
                  reach: float, E: np.ndarray | None, W: np.ndarray | None, notes: list
                  ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """An arm's (elbow, wrist) with the wrist also from the finger tips (``end_m``: the hand's length,
    m; ``bw`` the bin width) and the elbow then by inverse kinematics; ``E``, ``W``: the joints by
    lengths. Appends "end from tip" / "mid by IK" to ``notes`` when they change."""
    # (b) arms: the wrist a hand's length back from the finger tips along the medial line; when the
    # hand is seen (the line reaches far enough) it decides, and the elbow follows from the two
    # segment lengths (the elbow of an arm pointing at the camera is hidden behind its hand)
    rp = poly[::-1]
    arc = _arc_lengths(rp)
    back = end_m - 0.5 * bw
    if arc[-1] > back:
        Wb = _point_along(rp, arc, back)
        hand_seen = reach >= l1 + 0.6 * l2
        if W is None or (hand_seen and _vnorm(Wb - W) > 0.06):
            W = Wb
            notes.append("end from tip")
        elif _vnorm(Wb - W) <= 0.06:
            W = 0.5 * (W + Wb)
    if W is not None:
        Ei = _elbow_ik(root_cam, W, l1, l2, poly)
        if Ei is not None and (E is None or abs(_vnorm(W - E) - l2) > 0.06):
            E = Ei
            notes.append("mid by IK")
    return E, W


def _reliable_joints(poly: np.ndarray, root_cam: np.ndarray, l1: float, l2: float, end_m: float | None,
                     reach: float, E: np.ndarray | None, found: np.ndarray, notes: list) -> np.ndarray:
    """(3,) bool: which of the ``found`` joints :func:`fit_limb_geodesic` reports as observed (see
    :class:`LimbFit`), from how they were placed (``notes``)."""
    reliable = found.copy()
    if end_m is None:  # legs: the feet make the extrapolated ankle reliable
        notes_checked = [n for n in notes if n != "end extrapolated"]
    else:
        notes_checked = notes
    if "mid at tip" in notes_checked:
        reliable[1:] = False
    if "mid by IK" in notes:
        # an elbow on the circle of the two lengths that the medial line passes through is seen
        # there (the line bends at it); elsewhere the circle's point is a guess
        dist, before, total = _polyline_locate(poly, E)
        lead = _vnorm(poly[0] - root_cam)  # the line should start at the root
        if dist > IK_SEEN_M or lead > IK_SEEN_SPAN * l1 or before < IK_SEEN_SPAN * l1 \
                or total - before < IK_SEEN_SPAN * l2:
            reliable[1] = False
        if "end from tip" in notes and reach < l1 + 0.8 * l2:
            reliable[2] = False
    if "end extrapolated" in notes_checked:
        reliable[2] = False
    return reliable
