"""A humanoid's body parts found from its kinematic tree and zero-pose geometry, not its names.

:func:`find_body_parts` takes any :class:`RobotModel` of a humanoid and returns where the 14
key-points of :data:`~depth_mocap.core.keypoints.KEYPOINT_NAMES` sit on it (a link and a point
in that link's frame each), found as follows in the zero pose (``neutral_q``, world z up):

1. **Legs**: the link whose geometry reaches lowest is one foot; the lowest link whose path
   to the root parts from that foot's is the other. Their lowest common ancestor is the
   pelvis; each leg is the path from the pelvis to its foot.
2. **Arms**: the largest subtrees off the rest of the tree (the upper body) that hold at least
   two movable joints and lie to one side of the body's midline (their geometry's centroid is
   farther out than a quarter of the distance between the feet): on each side the one that
   reaches farthest. Each arm's main path runs from its first joint to the link at the far end
   of its geometry, stopping where the hand branches into fingers.
3. **Joint clusters**: the limb's hinges in order, grouped while their axes still meet within
   1.5 cm (a shoulder's pitch, roll and yaw; an elbow and the forearm twist whose axis runs
   through it; an ankle's pitch and roll), each cluster at the least-squares meeting point of
   its axes.
4. **Elbow / knee**: the cluster that splits the limb into its two longest consecutive pieces
   (upper arm and forearm, thigh and shank) and holds a hinge across both.
   **Shoulder / hip**: the cluster before it (a shoulder girdle joint further in is skipped).
   **Wrist / ankle**: the cluster after it, else the far end of the limb's geometry (a robot
   without a wrist ends in its hand). Each key-point is on the link after its cluster.
5. **Head**: the centre of the geometry above the shoulders that belongs to neither arm (the
   head link and its neck, or the top of a torso mesh that holds the head), on the link that
   holds most of it. **Waist**: as the human model has it (``rigs/human.py``), 0.055 of the
   stature above the hips' middle, on the pelvis.
6. **Left / right**: forward is the way a knee's flexion (its larger joint limit) does not
   move the foot, as for a human knee; else the way the feet point (their geometry's centre
   lies ahead of the ankles). Left is up x forward. When neither says (under 1 cm), the links'
   names do (``left`` / ``l_`` ...), else the root's +x axis (REP 103) is forward. A limb whose
   names disagree with the geometry is reported in ``notes``.

Names are used only to break the left/right tie of step 6. The result is a
:class:`BodyParts` with the notes of what was guessed.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ...rigs.anthropometry import STATURE_RATIOS
from ..errors import RobotModelError
from ..keypoints import KEYPOINT_NAMES
from .model import RobotModel, rotation_about_axis

__all__ = ["BodyParts", "find_body_parts", "link_geometry_points"]

_MEET_TOL_M = 0.015
#: the human model's waist key-point above the hip-joint centres, fraction of the stature
WAIST_ABOVE_HIPS = STATURE_RATIOS["waist_to_hips_m"]


@dataclass(frozen=True)
class BodyParts:
    """Key-point -> (link, point in the link frame (3,), metres), the limbs' links, and notes."""

    points: dict
    chains: dict
    notes: tuple[str, ...]


def link_geometry_points(model: RobotModel, link: str) -> np.ndarray:
    """(P, 3) points on the hull of a link's geometry (collision, else visual), link frame."""
    lk = model.link(link)
    pts = []
    for g in lk.collisions or lk.visuals:
        v = g.outline_points()
        pts.append(v @ g.T_link_geom[:3, :3].T + g.T_link_geom[:3, 3])
    return np.vstack(pts) if pts else np.zeros((0, 3))


class _Tree:
    """The model in its zero pose: parents, children, world poses, joint axes and geometry."""

    def __init__(self, model: RobotModel):
        self.m = model
        self.names = model.link_names
        self.T = model.fk(model.neutral_q(), np.eye(4))[0]
        self.parent: dict[str, str | None] = {model.root_link: None}
        self.pjoint = {}
        self.children: dict[str, list[str]] = {n: [] for n in self.names}
        for j in model._topo:
            self.parent[j.child] = j.parent
            self.pjoint[j.child] = j
            self.children[j.parent].append(j.child)
        self.pts = {n: self._world_points(n) for n in self.names}

    def _world_points(self, n):
        """The link's geometry hull points; a moving link without geometry (meshes missing) gets
        its bone: its own origin and its child joints' origins."""
        T = self.T[self.m.link_index[n]]
        p = link_geometry_points(self.m, n)
        if not len(p):
            j = self.pjoint.get(n)
            if self.m.link(n).virtual or (j is not None and not j.movable):
                return p                     # a sensor or tool frame, not a body part
            kids = [self.pose(c)[:3, 3] for c in self.children[n]]
            return np.vstack([T[:3, 3]] + kids)
        return p @ T[:3, :3].T + T[:3, 3]

    def pose(self, n):
        return self.T[self.m.link_index[n]]

    def path_to_root(self, n):
        out = [n]
        while self.parent[out[-1]] is not None:
            out.append(self.parent[out[-1]])
        return out

    def subtree(self, n):
        out, stack = [], [n]
        while stack:
            x = stack.pop()
            out.append(x)
            stack.extend(self.children[x])
        return out

    def movable(self, n) -> bool:
        j = self.pjoint.get(n)
        return j is not None and j.movable and j.mimic is None

    def joint_line(self, n):
        """(anchor (3,), unit axis (3,)) in the world of the movable joint above link ``n``."""
        j = self.pjoint[n]
        Tp = self.pose(j.parent) @ j.T_parent_joint
        return Tp[:3, 3].copy(), Tp[:3, :3] @ j.axis

    def points(self, links):
        arr = [self.pts[n] for n in links if len(self.pts[n])]
        return np.vstack(arr) if arr else np.zeros((0, 3))

    def local(self, n, p):
        T = self.pose(n)
        return T[:3, :3].T @ (np.asarray(p) - T[:3, 3])


def _meeting_point(lines, prior, reg=1e-3):
    """Least-squares point nearest the lines ((anchor, unit axis) pairs), pulled weakly to ``prior``."""
    A = reg * np.eye(3)
    b = reg * np.asarray(prior, dtype=np.float64)
    for a, u in lines:
        P = np.eye(3) - np.outer(u, u)
        A += P
        b += P @ a
    x = np.linalg.solve(A, b)
    worst = max((np.linalg.norm((np.eye(3) - np.outer(u, u)) @ (x - a)) for a, u in lines), default=0.0)
    return x, worst


_SIDE_TOKENS = {"left": ("left", "l", "lft"), "right": ("right", "r", "rgt")}


def _name_side(names) -> str | None:
    votes = {"left": 0, "right": 0}
    for n in names:
        s = re.sub(r"([a-z])([A-Z])", r"\1_\2", n)
        toks = [t for t in re.split(r"[^a-zA-Z0-9]+", s) if t]
        low = [t.lower() for t in toks]
        # single letters count only as a separate token (l_hip, hip_L, AL1 does not)
        for side, opts in _SIDE_TOKENS.items():
            if any(t in opts for t in low) or any(re.fullmatch(rf"{side[0].upper()}\d+|{side[0]}\d+", t) for t in toks):
                votes[side] += 1
    if votes["left"] == votes["right"]:
        return None
    return "left" if votes["left"] > votes["right"] else "right"


class _Limb:
    """One limb's main path of links (from its first joint's child to its end) and its key-points."""

    def __init__(self, tree: _Tree, links: list[str], end_point: np.ndarray):
        self.t = tree
        self.links = links
        self.end = np.asarray(end_point, dtype=np.float64)
        self.joints = [n for n in links if tree.movable(n) and tree.pjoint[n].type != "prismatic"]
        if len(self.joints) < 2:
            raise RobotModelError(f"robot {tree.m.name!r}: the limb ending at {links[-1]!r} has fewer than "
                                  "two hinges; write a correspondence file for this robot (docs/formats.md; "
                                  "load_correspondence(model, path))", setting="correspondence")

    def clusters(self) -> list[tuple[list[str], np.ndarray]]:
        """Consecutive hinges whose axes meet (within 1.5 cm) grouped, each with its meeting point."""
        out: list[tuple[list[str], np.ndarray]] = []
        group: list[str] = []
        for n in self.joints:
            trial = group + [n]
            lines = [self.t.joint_line(x) for x in trial]
            if len(trial) >= 2 and _meeting_point(lines, prior=lines[0][0])[1] > _MEET_TOL_M:
                out.append((group, None))
                group = [n]
            else:
                group = trial
        out.append((group, None))
        pts = []
        for g, _ in out:
            lines = [self.t.joint_line(x) for x in g]
            pts.append((g, _meeting_point(lines, prior=lines[0][0])[0]))
        return pts

    def key_points(self):
        """((link, world point) of the root, middle and distal key-points of the limb.

        The middle key-point (elbow, knee) is the cluster that splits the limb into its two
        longest consecutive pieces and holds a hinge across them; the root one (shoulder, hip) the
        cluster before it, the distal one (wrist, ankle) the cluster after it, else the limb's end.
        """
        t = self.t
        cl = self.clusters()
        nodes = [p for _, p in cl] + [self.end]
        best, i_best = -1.0, None
        for i in range(1, len(cl)):
            d0, d1 = nodes[i] - nodes[i - 1], nodes[i + 1] - nodes[i]
            l0, l1 = float(np.linalg.norm(d0)), float(np.linalg.norm(d1))
            if min(l0, l1) < 1e-6:
                continue
            bends = any(abs(float(t.joint_line(n)[1] @ d0)) / l0 < 0.7 and abs(float(t.joint_line(n)[1] @ d1)) / l1 < 0.7
                        for n in cl[i][0])
            if bends and l0 + l1 > best:
                best, i_best = l0 + l1, i
        if i_best is None:
            raise RobotModelError(f"robot {t.m.name!r}: the limb ending at {self.links[-1]!r} has no joint that "
                                  "bends it in the middle (an elbow or knee); write a correspondence file "
                                  "(docs/formats.md; load_correspondence(model, path))", setting="correspondence")
        root_j, mid_j = cl[i_best - 1][0], cl[i_best][0]
        bend = next(n for n in mid_j if abs(float(t.joint_line(n)[1] @ (nodes[i_best] - nodes[i_best - 1]))) <
                    0.7 * np.linalg.norm(nodes[i_best] - nodes[i_best - 1]))
        if i_best + 1 < len(cl):
            distal = (cl[i_best + 1][0][-1], nodes[i_best + 1])
        else:
            distal = (self.links[-1], self.end)
        return (root_j[-1], nodes[i_best - 1]), (bend, nodes[i_best]), distal

    def middle_joint(self) -> str:
        """The elbow's / knee's bending hinge (a link name: the hinge's child)."""
        return self.key_points()[1][0]


def _main_path(tree: _Tree, first: str, start: np.ndarray) -> tuple[list[str], np.ndarray]:
    """Links from ``first`` to the one holding the point farthest from ``start``, and that point;
    the path stops at the first link with two or more children that carry joints (a palm)."""
    sub = tree.subtree(first)
    best, far_link, far_pt = -1.0, first, None
    for n in sub:
        P = tree.pts[n] if len(tree.pts[n]) else tree.pose(n)[None, :3, 3]
        d = np.linalg.norm(P - start, axis=1)
        i = int(np.argmax(d))
        # a tie (a bone's end is its child's origin) goes to the deeper link
        deeper = far_pt is not None and far_link in tree.path_to_root(n)
        if d[i] > best + 1e-6 or (deeper and d[i] > best - 1e-6):
            best, far_link, far_pt = float(d[i]), n, P[i]
    path = tree.path_to_root(far_link)
    path = path[:path.index(first) + 1][::-1]
    for i, n in enumerate(path):
        moving_children = [c for c in tree.children[n] if any(tree.movable(x) for x in tree.subtree(c))]
        if len(moving_children) >= 2 and i + 1 < len(path):
            return path[:i + 1], far_pt
    return path, far_pt


def find_body_parts(model: RobotModel) -> BodyParts:
    """The 14 key-points on ``model`` from its structure (see the module docstring).

    Raises RobotModelError when the model does not look like a humanoid (no two feet, no two
    arms), saying to write a correspondence file.
    """
    t = _Tree(model)
    notes: list[str] = []
    legs, pelvis, stature = _find_legs(t, model)
    leg_links = set(t.subtree(legs["a"][0])) | set(t.subtree(legs["b"][0]))
    foot_pts = {k: t.points([v[-1]]) for k, v in legs.items()}
    feet_c = {k: p.mean(axis=0) for k, p in foot_pts.items()}
    lateral = feet_c["a"] - feet_c["b"]
    lateral[2] = 0.0
    feet_apart = float(np.linalg.norm(lateral))
    if feet_apart < 1e-3:
        raise RobotModelError(f"robot {model.name!r}: its two feet are at the same place; write a correspondence file")
    lateral /= feet_apart
    mid = 0.5 * (feet_c["a"] + feet_c["b"])
    arm_roots = _find_arms(t, model, leg_links, lateral, mid, max(0.25 * feet_apart, 0.03 * stature))

    def limb(root_link: str) -> _Limb:
        first = next(x for x in t.subtree(root_link) if t.movable(x) and x not in leg_links)
        start = t.joint_line(first)[0]
        main, end = _main_path(t, first, start)
        return _Limb(t, main, end)

    limbs = {("arm", s): limb(r) for s, r in arm_roots.items()}
    for k, v in legs.items():
        P = foot_pts[k]
        sole = P[P[:, 2] < P[:, 2].min() + 0.01].mean(axis=0)
        limbs[("leg", 1 if k == "a" else -1)] = _Limb(t, v, sole)
    kp = {key: lb.key_points() for key, lb in limbs.items()}
    a_is_left, how = _left_side(t, model, limbs, kp, legs, feet_c, lateral, notes)
    # lateral points from foot b to foot a; arms with sign +1 are on foot a's side
    side_of = {1: "left" if a_is_left else "right", -1: "right" if a_is_left else "left"}
    for (kind, s), lb in limbs.items():
        named = _name_side(lb.links)
        if named is not None and named != side_of[s] and how in ("the knees' bend", "the feet"):
            notes.append(f"the {kind} ending at {lb.links[-1]!r} is on the robot's {side_of[s]} by its geometry "
                         f"but named {named}")

    points = {}
    chains = {}
    for (kind, s), (r, m_, d) in kp.items():
        side = side_of[s]
        names = ("shoulder", "elbow", "wrist") if kind == "arm" else ("hip", "knee", "ankle")
        for nm, (ln, p) in zip(names, (r, m_, d)):
            points[f"{side}_{nm}"] = (ln, t.local(ln, p))
        chains[f"{side}_{kind}"] = tuple(limbs[(kind, s)].links)
    hip_l = t.pose(points["left_hip"][0])[:3, :3] @ points["left_hip"][1] + t.pose(points["left_hip"][0])[:3, 3]
    hip_r = t.pose(points["right_hip"][0])[:3, :3] @ points["right_hip"][1] + t.pose(points["right_hip"][0])[:3, 3]
    # the waist key-point as the human model places it: 0.055 of the stature above the hips' middle
    points["waist"] = (pelvis, t.local(pelvis, 0.5 * (hip_l + hip_r) + [0.0, 0.0, WAIST_ABOVE_HIPS * stature]))
    points["head"] = _head(t, points, leg_links, set().union(*[set(t.subtree(r)) for r in arm_roots.values()]), notes)
    missing = [k for k in KEYPOINT_NAMES if k not in points]
    assert not missing, missing
    return BodyParts({k: points[k] for k in KEYPOINT_NAMES}, chains, tuple(notes))


def _find_legs(t: "_Tree", model: RobotModel):
    """The two legs (link paths pelvis -> foot, keyed "a" and "b": foot a the lowest link), the
    pelvis (where the legs meet) and the stature (the geometry's height). Raises RobotModelError
    when there is no geometry, one leg, or no second foot near the floor."""
    alln = [n for n in t.names if len(t.pts[n])]
    if not alln:
        raise RobotModelError(f"robot {model.name!r} has no geometry, so its body parts cannot be found; "
                              "write a correspondence file (docs/formats.md; load_correspondence(model, path))",
                              setting="correspondence")
    low = {n: float(t.pts[n][:, 2].min()) for n in alln}
    foot_a = min(low, key=low.get)
    path_a = set(t.path_to_root(foot_a))
    # the other foot: the lowest link off foot A's branch below their common ancestor
    cands = []
    for n in alln:
        if n in path_a or foot_a in t.path_to_root(n):
            continue
        cands.append(n)
    if not cands:
        raise RobotModelError(f"robot {model.name!r}: only one leg found; write a correspondence file "
                              "(docs/formats.md; load_correspondence(model, path))", setting="correspondence")
    # prefer a link whose branch point is not far down foot A's own leg
    foot_b = min(cands, key=lambda n: low[n])
    pelvis = next(x for x in t.path_to_root(foot_b) if x in path_a)
    z_min = min(low.values())
    z_max = max(float(t.pts[n][:, 2].max()) for n in alln)
    stature = z_max - z_min
    if low[foot_b] - z_min > 0.15 * stature:
        raise RobotModelError(f"robot {model.name!r}: no second foot near the floor (lowest links {foot_a!r} and "
                              f"{foot_b!r}); is it a humanoid standing in its zero pose? write a correspondence "
                              "file (docs/formats.md; load_correspondence(model, path))", setting="correspondence")

    def leg_path(foot):
        p = t.path_to_root(foot)
        return p[:p.index(pelvis)][::-1]

    legs = {"a": leg_path(foot_a), "b": leg_path(foot_b)}
    return legs, pelvis, stature


def _find_arms(t: "_Tree", model: RobotModel, leg_links: set, lateral: np.ndarray, mid: np.ndarray,
               side_min: float) -> dict:
    """The arms' root links, keyed by side (+1 on foot a's side of ``lateral``, -1 the other): the
    maximal one-sided subtrees of the upper body with two or more joints whose centroid lies more
    than ``side_min`` (m) from the feet's middle ``mid``, the farthest-reaching on each side."""
    # arms: maximal one-sided subtrees of the upper body with >= 2 hinges
    upper = [n for n in t.names if n not in leg_links]
    one_sided = {}
    for n in upper:
        if n == model.root_link:
            continue
        sub = [x for x in t.subtree(n) if x not in leg_links]
        if sum(t.movable(x) for x in sub) < 2:
            continue
        P = t.points(sub)
        if not len(P):
            continue
        lat = float((P.mean(axis=0) - mid) @ lateral)
        if abs(lat) > side_min:
            one_sided[n] = (lat, sub, P)
    maximal = [n for n in one_sided if t.parent[n] not in one_sided]
    arm_roots = {}
    for sign in (1, -1):
        side = [n for n in maximal if np.sign(one_sided[n][0]) == sign]
        if side:
            def reach(n):
                P = one_sided[n][2]
                first = next(x for x in one_sided[n][1] if t.movable(x))
                return float(np.linalg.norm(P - t.joint_line(first)[0], axis=1).max())
            arm_roots[sign] = max(side, key=reach)
    if len(arm_roots) != 2:
        raise RobotModelError(
            f"robot {model.name!r}: found {len(arm_roots)} arm(s) (branches of the upper body with two or more "
            "joints on one side), so left_shoulder, right_shoulder, left_elbow, right_elbow, left_wrist and "
            "right_wrist have no place; write a correspondence file (docs/formats.md; "
            "load_correspondence(model, path))", setting="correspondence")
    return arm_roots


def _left_side(t: "_Tree", model: RobotModel, limbs: dict, kp: dict, legs: dict, feet_c: dict,
               lateral: np.ndarray, notes: list) -> tuple[bool, str]:
    """Whether foot a's side is the robot's left, and how that was told (appending a note when
    neither the knees nor the feet show which way is forward)."""
    # forward: a knee bends the foot backwards (a human knee; its larger joint limit is the
    # flexion), else the feet's centres lie ahead of the ankles, else names, else the root's +x
    def horizontal(d):
        d = np.array(d, dtype=np.float64)
        d[2] = 0.0
        return d - (d @ lateral) * lateral

    up = np.array([0.0, 0.0, 1.0])
    fwd, how = np.zeros(3), None
    for s_ in (1, -1):
        knee = limbs[("leg", s_)].middle_joint()
        j = t.pjoint[knee]
        flex = max((j.lower, j.upper), key=abs) if np.isfinite(j.lower) and np.isfinite(j.upper) else 0.0
        if abs(flex) > 0.2:
            a, u = t.joint_line(knee)
            ankle = kp[("leg", s_)][2][1]
            fwd -= horizontal(a + rotation_about_axis(u, np.clip(flex, -0.5, 0.5)) @ (ankle - a) - ankle)
    if np.linalg.norm(fwd) >= 0.01:
        how = "the knees' bend"
    else:
        fwd = sum(horizontal(feet_c[k] - kp[("leg", s_)][2][1]) for k, s_ in (("a", 1), ("b", -1)))
        if np.linalg.norm(fwd) >= 0.01:
            how = "the feet"
    if how is not None:
        fwd /= np.linalg.norm(fwd)
        a_is_left = float(lateral @ np.cross(up, fwd)) > 0
    else:
        named = _name_side(legs["a"])
        if named is not None:
            a_is_left, how = named == "left", "the link names"
        else:
            x_root = t.pose(model.root_link)[:3, 0]
            a_is_left, how = float(lateral @ np.cross(up, x_root)) > 0, "the root's +x axis"
        notes.append(f"left and right from {how} (neither the knees nor the feet show which way is forward)")
    return a_is_left, how


def _head(t: _Tree, points, leg_links, arm_links, notes):
    def world(k):
        ln, p = points[k]
        T = t.pose(ln)
        return T[:3, :3] @ p + T[:3, 3]
    sh_l, sh_r = world("left_shoulder"), world("right_shoulder")
    sh_z = max(sh_l[2], sh_r[2])
    width = float(np.linalg.norm(sh_l - sh_r))
    rest = [n for n in t.names if n not in leg_links and n not in arm_links]
    P_all, owners = [], []
    for n in rest:
        P = t.pts[n]
        if not len(P) or not (t.m.link(n).collisions or t.m.link(n).visuals):
            continue
        above = P[P[:, 2] > sh_z + 0.1 * width]
        if len(above):
            P_all.append(above)
            owners.append((len(above), n))
    if not P_all:
        torso = t.parent[points["left_shoulder"][0]] or t.m.root_link
        notes.append("no geometry above the shoulders: the head is put 0.6 shoulder widths above their middle")
        p = 0.5 * (sh_l + sh_r) + np.array([0, 0, 0.6 * width])
        return torso, t.local(torso, p)
    # the head link: the deepest link of a neck (a movable chain up from the torso) holding part of
    # it, else the link holding most of it (a torso mesh with the head); its own points give the centre
    owners.sort(reverse=True)
    torso_path = set(t.path_to_root(points["left_shoulder"][0]))
    necked = [n for c, n in owners if t.movable(n) and n not in torso_path]
    link = max(necked, key=lambda n: (len(t.path_to_root(n)), -necked.index(n))) if necked else owners[0][1]
    P = t.pts[link]
    P = P[P[:, 2] > sh_z + 0.1 * width]
    centre = 0.5 * (P.min(axis=0) + P.max(axis=0))
    return link, t.local(link, centre)
