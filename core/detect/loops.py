"""Looped arms (thesis Sec. 3.2.5 footnote, Sec. 3.2.7 "loop detection", Fig. 3.6, regions R3 / R4).

A hand touching the other hand over the head, the head, or the hip (akimbo) closes a loop: the
silhouette encloses a hole (background between the arm and the body), its skeleton holds a cycle
and there is no free hand end-point, so neither the open-arm step nor depth slicing (the arm is
beside the body, not in front of it) finds the arm. The thesis detects the loop on the distance
transformed skeleton and takes the arc ``q r s`` from the shoulder entry ``q`` to the other end
``s`` as the arm, labelled by the side of the body it lies on.

Here the loop is found from the hole itself, with distance transforms only (no per-pixel Python):

1. holes: background components of the crop that the outside does not reach (4-connected, so an
   8-connected silhouette closes them), of at least ``min_hole_m2``;
2. per hole, ``d_hole`` / ``d_other``: each pixel's distance to that hole and to the background
   outside the silhouette (not to other holes: the head between two holes, the arch over it cut
   in two where the hair touches a forearm, is no arm). A silhouette pixel belongs to a *thin
   strip* bordering the hole when ``d_hole + d_other`` (the strip's width through it) is at most
   an arm's width (:data:`ARM_WIDTH_FACTOR` times the upper arm's diameter, plus a pixel); the
   strip's medial line (the thesis's arc) is where ``d_hole`` and ``d_other`` are equal. The trunk
   or the head beside the hole is no such strip: the head bulges into the hole with background on
   its three sides belonging to the hole itself, the trunk's far side is a trunk's width away; a
   strip component without a medial pixel (the rim of the head across a narrow gap) is dropped;
3. the strips of a hole, with the template (:func:`arm_regions`): an arm loop lies above the
   crotch line, its arc comes within :data:`SHOULDER_REACH` of an upper arm's length of a shoulder
   (a hole between the legs touching at the knees fails both) and lies mostly outside the torso
   and waist templates (:data:`MAX_ARC_IN_TRUNK`: not a sensor hole in the chest). An arc near
   both shoulders reaching more than :data:`TWO_ARM_LAT` of the shoulder width across the trunk
   axis on both sides is two arms meeting (hands together over the head): it is split where it is
   highest along the trunk axis (where the hands meet); otherwise it is one arm closing on the
   body (at most :data:`MAX_ONE_ARM_RIM_SHARE` of the hole's rim is strip), labelled by the side
   of its point farthest from the axis (the thesis's ``r_i``, near the elbow), when it lies
   beside the trunk at its depth (:data:`ONE_ARM_FRONT_M`: a hand on the hip; an arm held
   forward, its loop closed in front of the body by a held tool or the other hand, is the depth
   slicing's). Other loops are left to the Bayesian labelling.

Forearms over the head lie in the head template's buffer region (Eq. 3.12's ``N01H``) and pull the
head onto the hands: when the fitted head centre lies on the strip of a hole at the top of the
silhouette (:data:`UPPER_FRACTION`), or above that hole (:func:`head_on_loop`), the template is
fitted again on the mask without those strips (:func:`template_mask`), and the refit is kept when
its head lies inside the arch (:func:`head_under_loop`). When the tracked head sits above the
hole (on the hands over the head), the refit starts from the detection hypotheses alone, without
the tracked configuration and its temporal prior (that configuration is the trap: its prior held
the refit on the hands); when it only touches a strip, from the tracked configuration (without
the prior there, a swordsman's template jumped off a head that was right). The mask loses what the strips' removal
cuts off above the hole (the hands joined over the head, wider than a strip). Fitting every
such frame on that mask instead moved the sample clip's template off the head for good where one
hand touches the head (its neck and head lie between the hole and the outside, as thin as an arm
on the 2 cm grid), and an unchecked refit sank the head onto the chest on one seed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .grid import pixels_of

__all__ = ["Loop", "LoopArms", "find_loops", "template_mask", "head_on_loop", "head_under_loop", "arm_regions",
           "wrist_at_contact", "MIN_HOLE_M2", "ARM_WIDTH_FACTOR", "ONE_ARM_FRONT_M"]

#: least area of a hole (m^2 at the subject's depth) that can be a loop; the segmentation already
#: fills holes up to DetectConfig.hole_area_m2 (0.004 m^2): sensor drop-outs, not loops
MIN_HOLE_M2 = 0.003
#: widest strip (times the calibrated upper arm's diameter, plus one grid pixel) that is an arm:
#: the upper arm widens to the deltoid and the hands together make a thicker end
ARM_WIDTH_FACTOR = 1.35
#: an arm loop's arc comes within this many upper-arm lengths of a shoulder joint
SHOULDER_REACH = 0.9
#: an arc that comes within SHOULDER_REACH of both shoulders and reaches beyond this fraction of
#: the shoulder width on both sides of the trunk axis is two arms meeting (hands together over
#: the head)
TWO_ARM_LAT = 0.25
#: a hole whose centroid lies within this fraction of the silhouette's height below its top is
#: over the head for :func:`template_mask` (the shoulders lie about 0.18 of the stature below the
#: head top, the arms raised over the head add about 0.1): only there do the arms sit in the
#: template's buffers; lower holes (a hand on the hip, a sensor hole in the chest) are left to it
UPPER_FRACTION = 0.25
#: an arm loop's arc lies mostly outside the torso and waist templates: at most this share inside
#: (a large sensor hole in the chest leaves two thin strips of trunk beside it)
MAX_ARC_IN_TRUNK = 0.5
#: a one-arm loop closes on the body: at most this share of its hole's rim is strip (thin limbs
#: all round, e.g. both hands joined on a sword beside the head, is two arms whose parts the loop
#: cannot tell apart; measured: 0.5-0.7 for hands over the head and on the hips, 1.0 there)
MAX_ONE_ARM_RIM_SHARE = 0.85
#: a one-arm loop is an arm beside the body (R3 / R4) when its strip lies, in the median, no more
#: than the depth slicing's least depth (``DetectConfig.slice_min_m``, passed as ``front_m``) in
#: front of the trunk's front plane: a hand on the hip lies beside the trunk at its depth or
#: behind (measured: 2-9 cm behind); an arm held forward, its loop closed by a held tool or the
#: other hand in front of the body, lies well in front (the sample clip's sword: 9-27 cm) and is
#: the depth slicing's (R5 / R6) and the Bayesian labelling's
ONE_ARM_FRONT_M = 0.03
#: a head refitted without the arms over it lies at most this many head radii under its hole's top
HEAD_UNDER_TOP = 4.5


@dataclass(frozen=True, eq=False)
class Loop:
    """One hole of the silhouette with the thin strips bordering it (crop grid pixels).

    hole_id: its label in :attr:`LoopSet.labels`; area_px; centroid_uv: (2,) the hole's centre;
    strip: (h, w) bool, the strip pixels (the arm's when it is one); arc_uv: (n, 2) float (u, v) of
    the strip's medial pixels (the arc ``q r s``), raster order; upper: the hole lies at the top
    of the silhouette (:data:`UPPER_FRACTION`, no template needed); rim_strip_share: the share of
    the hole's rim (the silhouette pixels next to it) that is strip: near 1 when thin limbs alone
    enclose it (two arms joined away from the body), well below when it closes on the body; top_t:
    the hole's highest pixel along "up" (``u sin(up_angle) - v cos(up_angle)``, crop px); span_l:
    its extent across "up" (``u cos(up_angle) + v sin(up_angle)``: min, max).
    """

    hole_id: int
    area_px: int
    centroid_uv: np.ndarray
    strip: np.ndarray
    arc_uv: np.ndarray
    upper: bool
    rim_strip_share: float = 0.0
    top_t: float = math.inf
    span_l: tuple = (math.inf, -math.inf)


@dataclass(frozen=True, eq=False)
class LoopArms:
    """Looped arms found on one frame (:func:`arm_regions`): ``regions`` image side (+1 right of
    the trunk axis, -1 left; the caller maps it to the left / right arm by the facing) -> (h, w)
    bool arm pixels (R3 / R4); ``contact``: (h, w) bool pixels where the loop closes (two arms
    meeting: where they were split; the arc's ends are where a strip meets the body), the end
    of the arm's medial line there is a contact, not its finger tips; ``kinds``: side -> "two_arms"
    or "one_arm"; ``rejected``: per hole not taken, why."""

    regions: dict
    contact: np.ndarray
    kinds: dict
    rejected: tuple = ()

    @property
    def any(self) -> bool:
        return bool(self.regions)

    def union(self, shape: tuple[int, int]) -> np.ndarray:
        out = np.zeros(shape, bool)
        for r in self.regions.values():
            out |= r
        return out

    def summary(self) -> dict:
        """JSON-serialisable diagnostics."""
        return {"arms": {("right" if k > 0 else "left") + "_of_axis": {"kind": self.kinds[k],
                                                                        "pixels": int(np.count_nonzero(r))}
                         for k, r in self.regions.items()},
                "rejected": list(self.rejected)}


def find_loops(mask: np.ndarray, px_per_m: float, arm_r_m: float, up_angle: float = 0.0,
               min_hole_m2: float = MIN_HOLE_M2) -> tuple[Loop, ...]:
    """The holes of ``mask`` ((h, w) bool crop of the silhouette) with their thin strips (module notes).

    px_per_m: grid pixels per metre at the subject; arm_r_m: the upper arm's radius (m); up_angle:
    the image angle of "up" (0 = towards -v, as :func:`.template.fit_template` takes it), for
    :attr:`Loop.upper`. Holes without a strip are not returned. Cheap when there is no hole: one
    connected-components pass over the crop.
    """
    h, w = mask.shape
    if h < 3 or w < 3:
        return ()
    s = float(px_per_m)
    bg = np.ones((h + 2, w + 2), np.uint8)  # a background frame: the outside is one component
    bg[1:-1, 1:-1] = ~np.asarray(mask, bool)
    n, lab, st, cen = cv2.connectedComponentsWithStats(bg, connectivity=4)
    if n <= 2:
        return ()
    outside = int(lab[0, 0])
    min_px = max(4.0, min_hole_m2 * s * s)
    ids = [j for j in range(1, n) if j != outside and st[j, cv2.CC_STAT_AREA] >= min_px]
    if not ids:
        return ()
    width_px = 2.0 * ARM_WIDTH_FACTOR * arm_r_m * s + 1.0
    m = int(math.ceil(width_px)) + 3
    up = np.array([math.sin(up_angle), -math.cos(up_angle)])
    # the silhouette's extent along "up" (for Loop.upper)
    vs, us = pixels_of(mask)
    t = us * up[0] + vs * up[1]
    t_top, t_bot = float(t.max()), float(t.min())
    out = []
    for j in ids:
        x, y, bw, bh = (int(v) for v in st[j, :4])
        # a window (padded coordinates) around the hole holding every pixel within a strip's width
        x0, y0 = max(x - m, 0), max(y - m, 0)
        x1, y1 = min(x + bw + m, w + 2), min(y + bh + m, h + 2)
        lw = lab[y0:y1, x0:x1]
        hole = lw == j
        other = lw == outside
        d_hole = cv2.distanceTransform((~hole).view(np.uint8), cv2.DIST_L2, 5)
        d_other = cv2.distanceTransform((~other).view(np.uint8), cv2.DIST_L2, 5)
        fg = ~(hole | other)
        tot = d_hole + d_other
        strip = fg & (tot <= width_px) & (d_hole <= width_px)
        if not strip.any():
            continue
        medial = strip & (np.abs(d_hole - d_other) <= 1.0)
        nc, cl = cv2.connectedComponents(strip.view(np.uint8), connectivity=8)
        has = np.bincount(cl[medial], minlength=nc) > 0
        has[0] = False
        if not has.any():
            continue
        strip = has[cl]
        medial &= strip
        # window (padded) -> crop coordinates: one less (the frame is background, never a strip)
        cy0, cx0 = y0 - 1, x0 - 1
        full = np.zeros((h, w), bool)
        sv, su = pixels_of(strip)
        full[sv + cy0, su + cx0] = True
        rim = fg & (d_hole <= 1.0)  # the silhouette's pixels next to the hole
        share = float(np.count_nonzero(rim & strip)) / max(np.count_nonzero(rim), 1)
        mv, mu = pixels_of(medial)
        arc = np.stack((mu + cx0, mv + cy0), axis=-1).astype(np.float64)
        c = np.array([cen[j, 0] - 1.0, cen[j, 1] - 1.0])
        below_top = t_top - float(c @ up)
        upper = below_top < UPPER_FRACTION * max(t_top - t_bot, 1.0)
        hv, hu = pixels_of(hole)
        top = float(((hu + cx0) * up[0] + (hv + cy0) * up[1]).max())  # the hole's highest point along up
        across = (hu + cx0) * -up[1] + (hv + cy0) * up[0]
        out.append(Loop(j, int(st[j, cv2.CC_STAT_AREA]), c, full, arc, bool(upper), share, top,
                        (float(across.min()), float(across.max()))))
    return tuple(out)


def template_mask(mask: np.ndarray, loops: tuple[Loop, ...], up_angle: float = 0.0) -> np.ndarray:
    """``mask`` less the strips of the loops over the head (module notes): the mask the HNT
    template is refitted on; ``mask`` itself when there is none. A loop is over the head when its
    hole lies at the top of the silhouette (:attr:`Loop.upper`) and closes on the body (at most
    :data:`MAX_ONE_ARM_RIM_SHARE` of its rim is strip: the head and the shoulders are the rest
    of it; a hole ringed by limbs alone, both hands joined on a sword held up, is left: taking it
    out moved the trunk template of a crouching swordsman). What the strips' removal cuts off
    from the body and lies above the top of such a hole (to within a pixel; ``up_angle`` as for
    :func:`find_loops`) goes too: the hands joined over the head, wider than an arm's strip,
    would otherwise be the highest blob of the mask, a head for the template."""
    ups = [lp for lp in loops if lp.upper and lp.rim_strip_share <= MAX_ONE_ARM_RIM_SHARE]
    if not ups:
        return mask
    out = mask.copy()
    for lp in ups:
        out &= ~lp.strip
    n, lab, st, _ = cv2.connectedComponentsWithStats(out.view(np.uint8), connectivity=8)
    if n > 2:
        body = 1 + int(np.argmax(st[1:, cv2.CC_STAT_AREA]))
        vs, us = pixels_of(out)
        t = us * math.sin(up_angle) - vs * math.cos(up_angle)
        low = np.full(n, np.inf)
        np.minimum.at(low, lab[vs, us], t)  # each piece's lowest point along "up"
        cut = low >= max(lp.top_t for lp in ups) - 1.0  # (its lowest row may be the hole's top row)
        cut[0] = cut[body] = False
        if cut.any():
            out &= ~cut[lab]
    return out


def head_on_loop(loops: tuple[Loop, ...], head_uv: np.ndarray, up_angle: float = 0.0) -> str | None:
    """Whether the head centre ``head_uv`` ((2,) crop px) of a fitted template is caught on the arms
    of a loop :func:`template_mask` would take out, to be refitted on that mask
    (:func:`head_under_loop` says whether the refit is kept): ``"above"`` when it lies above the top
    of the hole and within its extent across (``up_angle`` as for :func:`find_loops`): the template
    sits on the hands over the head; ``"strip"`` when it lies on (within a pixel of) the strip; else
    None."""
    if not np.all(np.isfinite(head_uv)):
        return None
    hu, hv = float(head_uv[0]), float(head_uv[1])
    t = hu * math.sin(up_angle) - hv * math.cos(up_angle)
    ll = hu * math.cos(up_angle) + hv * math.sin(up_angle)
    u, v = int(round(hu)), int(round(hv))
    on_strip = False
    for lp in loops:
        if not (lp.upper and lp.rim_strip_share <= MAX_ONE_ARM_RIM_SHARE):
            continue
        if t >= lp.top_t and lp.span_l[0] <= ll <= lp.span_l[1]:
            return "above"
        h, w = lp.strip.shape
        on_strip |= bool(lp.strip[max(v - 1, 0):min(v + 2, h), max(u - 1, 0):min(u + 2, w)].any())
    return "strip" if on_strip else None


def head_under_loop(loops: tuple[Loop, ...], head_uv: np.ndarray, head_r: float, up_angle: float = 0.0) -> bool:
    """Whether a refitted template's head centre ``head_uv`` lies under the top of a hole
    :func:`template_mask` takes out, by at most :data:`HEAD_UNDER_TOP` head radii ``head_r``, and
    within its extent across: the head inside the arms' arch. A refit that does not (its head
    sunk onto the chest once the arms were taken out) is not kept."""
    if not np.all(np.isfinite(head_uv)):
        return False
    hu, hv = float(head_uv[0]), float(head_uv[1])
    t = hu * math.sin(up_angle) - hv * math.cos(up_angle)
    ll = hu * math.cos(up_angle) + hv * math.sin(up_angle)
    for lp in loops:
        if lp.upper and lp.rim_strip_share <= MAX_ONE_ARM_RIM_SHARE and lp.span_l[0] <= ll <= lp.span_l[1] \
                and lp.top_t - HEAD_UNDER_TOP * head_r <= t <= lp.top_t:
            return True
    return False


def arm_regions(loops: tuple[Loop, ...], template, shoulders_uv: tuple[np.ndarray, np.ndarray],
                crotch_uv: np.ndarray, px_per_m: float, upper_arm_m: float, shoulder_width_m: float,
                shape: tuple[int, int], trunk: np.ndarray | None = None, z: np.ndarray | None = None,
                trunk_model=None, front_m: float = ONE_ARM_FRONT_M) -> LoopArms:
    """The looped arms among ``loops`` (module notes, step 3): R3 / R4 by image side of the trunk axis.

    template: the fitted :class:`~.template.HNTTemplate` (its ``axis``, ``side``, ``shoulder_mid``,
    ``waist_axis``); shoulders_uv: the two shoulder joints (crop px); crotch_uv: a point on the
    crotch line (crop px; the line is across ``template.waist_axis``); px_per_m; upper_arm_m,
    shoulder_width_m: the body's (m); shape: the crop's (h, w); trunk: (h, w) bool, the torso and
    waist templates' pixels (:data:`MAX_ARC_IN_TRUNK`), or None; z: (h, w) the crop's depths (m,
    0 = none) and trunk_model: the trunk's :class:`~.limbs.TrunkModel`, for a one-arm loop's depth
    against the trunk (:data:`ONE_ARM_FRONT_M`, ``front_m``); without them a one-arm loop is not
    resolved.
    """
    s = float(px_per_m)
    regions: dict = {}
    kinds: dict = {}
    contact = np.zeros(shape, bool)
    rejected = []
    ax, sd, sm = template.axis, template.side, template.shoulder_mid
    aw = template.waist_axis
    sh = np.stack(shoulders_uv).astype(np.float64)
    reach = SHOULDER_REACH * upper_arm_m * s
    two_lat = TWO_ARM_LAT * shoulder_width_m * s
    for lp in loops:
        c = lp.centroid_uv
        if float((c - crotch_uv) @ aw) <= 0.0:
            rejected.append(f"hole {lp.area_px} px below the crotch line")
            continue
        arc = lp.arc_uv
        if trunk is not None:
            ai = arc.astype(np.intp)
            inside = float(np.count_nonzero(trunk[ai[:, 1], ai[:, 0]])) / max(len(arc), 1)
            if inside > MAX_ARC_IN_TRUNK:
                rejected.append(f"hole {lp.area_px} px inside the trunk")
                continue
        d_sh = np.sqrt(((arc[:, None, :] - sh[None]) ** 2).sum(axis=-1)).min()
        if not d_sh <= reach:
            rejected.append(f"hole {lp.area_px} px: its arc is {d_sh / s:.2f} m from the shoulders")
            continue
        lat = (arc - sm) @ sd
        along = (arc - sm) @ ax
        sv, su = pixels_of(lp.strip)
        lat_px = (np.stack((su, sv), axis=-1) - sm) @ sd
        d_each = np.sqrt(((arc[:, None, :] - sh[None]) ** 2).sum(axis=-1)).min(axis=0)
        if bool(np.all(d_each <= reach)) and lat.min() < -two_lat and lat.max() > two_lat:
            # two arms meeting: split where the arc is highest along the trunk axis
            top = along >= along.max() - 1.0
            cut = float(np.median(lat[top]))
            for side, sel in ((1, lat_px > cut), (-1, lat_px <= cut)):
                r = np.zeros(shape, bool)
                r[sv[sel], su[sel]] = True
                regions[side] = regions.get(side, np.zeros(shape, bool)) | r
                kinds[side] = "two_arms"
            near = np.abs(lat_px - cut) <= 1.5
            contact[sv[near], su[near]] = True
        elif lp.rim_strip_share > MAX_ONE_ARM_RIM_SHARE:
            rejected.append(f"hole {lp.area_px} px ringed by limbs alone ({100 * lp.rim_strip_share:.0f} % of its rim)")
        elif z is None or trunk_model is None:
            rejected.append(f"hole {lp.area_px} px: one arm closing on the body (no depth to check it)")
        elif not (dz := _depth_before_trunk(z, trunk_model, sv, su)) <= front_m:
            # an arm held forward (a tool or the other hand closing its loop in front of the body):
            # resolved as a loop, the sample clip's sword arm had its wrist put at the far hand,
            # 10-20 cm off; left to the depth slicing and the labelling
            rejected.append(f"hole {lp.area_px} px: one arm {100 * dz:.0f} cm in front of the trunk" if dz == dz
                            else f"hole {lp.area_px} px: one arm without depth")
        else:
            side = 1 if lat[int(np.argmax(np.abs(lat)))] > 0 else -1
            r = np.zeros(shape, bool)
            r[sv, su] = True
            regions[side] = regions.get(side, np.zeros(shape, bool)) | r
            kinds.setdefault(side, "one_arm")
    return LoopArms(regions, contact, kinds, tuple(rejected))


def _depth_before_trunk(z: np.ndarray, model, sv: np.ndarray, su: np.ndarray) -> float:
    """Median of how far the pixels ``(sv, su)`` with a depth lie in front of the trunk's front
    plane (``model.depth`` without its lateral curvature: the plane, not the receding sides), m;
    NaN when none has a depth."""
    zz = z[sv, su].astype(np.float64)
    ok = zz > 0
    if not ok.any():
        return math.nan
    front = model.depth(su[ok].astype(np.float64), sv[ok].astype(np.float64), lateral=False) - zz[ok]
    return float(np.median(front))


#: a looped arm's wrist placed at the loop's contact is kept when its distance from the elbow is
#: within these fractions of the forearm's length
CONTACT_FOREARM = (0.6, 1.3)


def wrist_at_contact(fit, contact: np.ndarray | None, forearm_m: float) -> bool:
    """Place a looped arm's unreliable wrist where its loop closes (thesis Fig. 3.6: the arc
    ``q r s`` is the arm, ``s`` its end): on the vertex of its medial line nearest to the
    ``contact`` pixels (two arms meeting, (h, w) bool) or, for an arm closing on the body, the
    line's last vertex (the strip ends where the hand rests on the body). ``fit``: the arm's
    :class:`~.limbs.LimbFit`, changed in place (note "end at contact") when the elbow is found
    and the wrist lies within :data:`CONTACT_FOREARM` of a forearm from it. Returns whether it
    was placed."""
    if fit is None or not fit.found[1] or (fit.found[2] and fit.reliable[2]) or len(fit.polyline) < 2:
        return False
    k = len(fit.polyline) - 1
    if contact is not None and contact.any():
        cv_, cu = pixels_of(contact)
        uv = fit.polyline_uv
        d = (uv[:, 0:1] - cu[None]) ** 2 + (uv[:, 1:2] - cv_[None]) ** 2
        k = int(np.argmin(d.min(axis=1)))
    W = fit.polyline[k]
    d_ew = float(np.linalg.norm(W - fit.joints[1]))
    if not CONTACT_FOREARM[0] * forearm_m <= d_ew <= CONTACT_FOREARM[1] * forearm_m:
        return False
    fit.joints[2] = W
    fit.found[2] = True
    fit.reliable[2] = True
    fit.notes.append("end at contact")
    return True
