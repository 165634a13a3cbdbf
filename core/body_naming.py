"""Which joint or bone of a skeleton is which part of the human body, found from the names.

One module for every reader of skeletons: the mocap readers (BVH, FBX through Blender) and the
Blender bone maps (:func:`core.anim.bonemap.generic_bone_map`) call :func:`find_body_parts`.

Names
-----
A name is cut into lower-case words (:func:`name_words`): a ``namespace:`` prefix goes
(``mixamorig:``), then camelCase, separators (``_ . - space``) and digits split it, and a short
capital run starting with L or R before a capitalised word is a side letter
(``LUArm`` -> ``l u arm``, ``LHipJoint`` -> ``l hip joint``). Side words (``l left r right``) give
the side, noise words (``bip01 def mch joint`` ...) are dropped, and the remaining words joined
(``upper arm`` -> ``upperarm``) are looked up in :data:`PART_WORDS`. Twist/roll bones, finger
bones and tips (``end nub top``) are flagged.

Parts
-----
:data:`PARTS`: ``pelvis spine chest neck head`` and per side ``clavicle upper_arm forearm hand
thigh shin foot toe`` (``.L`` / ``.R``, the subject's own left and right). A part is a bone, so
for a BVH joint the part is the joint where that bone starts (``upper_arm.L`` starts at the left
shoulder).

With the parent structure (:func:`find_body_parts`)
---------------------------------------------------
1. Per side the hand is the sided hand/wrist joint nearest the root, the foot the sided
   foot/ankle joint nearest the root (so ``L_Wrist`` above ``L_Hand`` and ``L_Ankle`` above
   ``L_Foot`` work).
2. The pelvis is the deepest joint named hips/pelvis at or above the lowest common ancestor
   of the feet and the head, else that ancestor: joints above it (``joint_Root``, ``root``) are
   ignored.
3. The head is the unsided head joint nearest the root; the torso is the path pelvis -> head,
   the neck the first neck-named joint on it (else the head's parent), the spine the joints
   between pelvis and neck (``spine`` the first, ``chest`` a chest-named one or the last).
4. Each limb is the path from the torso down to the hand (foot), twist/roll bones and segments
   that repeat their parent's name (``forearm``, ``forearm.001``) left out. Counted up from the
   hand: the forearm (a forearm-named joint, else the hand's parent), the upper arm above it,
   the clavicle above that; legs alike (shin, thigh). So ``LeftShoulder`` -> ``LeftArm`` (Mixamo,
   LAFAN1), ``L_Collar`` -> ``L_Shoulder`` (SMPL) and ``lCollar`` -> ``lShldr`` (Poser) all
   come out right. The toe is the foot's toe-named child, else its only child.
5. What the hierarchy cannot place is taken from the names alone (next section).

Names only (no parents)
-----------------------
Each part takes the joint whose joined words are one of its words (ties: the joint nearest the
root, then the shorter name); among several spine-named joints the lowest number is the spine
and the highest the chest.

Rest geometry
-------------
With rest positions (z up), left and right are checked: the toes point forward, and the joints
named left must lie on the body's left (``up x forward``). If both the hips and the shoulders
say otherwise the sides are swapped and :attr:`BodyParts.warnings` says so.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

__all__ = [
    "SIDE_WORDS", "NOISE_WORDS", "PART_WORDS", "TORSO_PARTS", "LIMB_PARTS", "PARTS", "REQUIRED_PARTS",
    "NameInfo", "BodyParts", "name_words", "describe_name", "find_body_parts",
]

#: Words that give the side of a joint (the subject's own left and right).
SIDE_WORDS: Mapping[str, tuple[str, ...]] = {"L": ("l", "left", "lft"), "R": ("r", "right", "rt", "rgt")}

#: Words that say nothing about the body part.
NOISE_WORDS: frozenset[str] = frozenset((
    "def", "org", "mch", "bip", "bip001", "bip01", "b", "bn", "bone", "jnt", "joint", "j", "sk", "mixamorig",
    "cc", "base", "ik", "fk", "deform", "bend", "jt", "ctrl", "bind",
))

#: Joined body words of each part (without the side).
PART_WORDS: Mapping[str, tuple[str, ...]] = {
    "pelvis": ("hips", "hip", "pelvis", "roothips"),
    "spine": ("spine", "waist", "abdomen", "abdomenlower", "lowerback", "spinelower", "lowerspine", "torso", "ab",
              "abdomenupper", "back"),
    "chest": ("chest", "upperchest", "chestlower", "chestupper", "thorax", "spineupper", "upperspine", "ribcage"),
    "neck": ("neck", "necklower", "neckupper"),
    "head": ("head", "skull"),
    "clavicle": ("clavicle", "clav", "collar", "collarbone", "shoulder"),
    "upper_arm": ("upperarm", "arm", "uparm", "uarm", "humerus", "bicep", "shldr", "armupper"),
    "forearm": ("forearm", "lowerarm", "elbow", "loarm", "lowarm", "farm", "radius", "armlower"),
    "hand": ("hand", "wrist"),
    "thigh": ("thigh", "upleg", "upperleg", "femur", "hip", "uleg", "legupper"),
    "shin": ("shin", "calf", "lowerleg", "leg", "knee", "tibia", "loleg", "lowleg", "lleg", "leglower"),
    "foot": ("foot", "ankle"),
    "toe": ("toe", "toes", "toebase", "ball", "toe0"),
}

TORSO_PARTS: tuple[str, ...] = ("pelvis", "spine", "chest", "neck", "head")
LIMB_PARTS: tuple[str, ...] = ("clavicle", "upper_arm", "forearm", "hand", "thigh", "shin", "foot", "toe")
#: Every part, sided ones as ``upper_arm.L`` / ``upper_arm.R``.
PARTS: tuple[str, ...] = TORSO_PARTS + tuple(f"{p}.{s}" for s in ("L", "R") for p in LIMB_PARTS)
#: The parts a human skeleton must show for motion to be read from it.
REQUIRED_PARTS: tuple[str, ...] = ("pelvis", "head") + tuple(
    f"{p}.{s}" for s in ("L", "R") for p in ("upper_arm", "forearm", "hand", "thigh", "shin", "foot"))

_TWIST = frozenset(("twist", "roll", "tw"))
_FINGER = frozenset(("thumb", "index", "middle", "ring", "pinky", "pinkie", "little", "finger", "fingers", "digit",
                     "metacarpal", "carpal", "mid"))
_TIP = frozenset(("end", "nub", "top", "tip", "site", "dummy"))
_SIDED = frozenset(LIMB_PARTS)
_SIDE_OF = {w: s for s, ws in SIDE_WORDS.items() for w in ws}
_WORD_PART: dict[str, list[str]] = {}
for _part, _words in PART_WORDS.items():
    for _w in _words:
        _WORD_PART.setdefault(_w, []).append(_part)

_CAMEL = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")


def name_words(name: str) -> list[str]:
    """Lower-case words of a joint name (module docstring): ``'mixamorig:LeftUpLeg'`` ->
    ``['left', 'up', 'leg']``, ``'Bip01 L UpperArm'`` -> ``['bip', '01', 'l', 'upper', 'arm']``."""
    base = re.sub(r"^.*:", "", str(name))
    out: list[str] = []
    for tok in _CAMEL.findall(base):
        if 2 <= len(tok) <= 3 and tok.isupper() and tok[0] in "LR" and tok.lower() not in _SIDE_OF \
                and not tok.isdigit():
            out.extend([tok[0].lower(), tok[1:].lower()])     # LUArm -> l u arm, RFArm -> r f arm
        else:
            out.append(tok.lower())
    return out


@dataclass(frozen=True)
class NameInfo:
    """What a name says: ``side`` ('L', 'R' or None), ``body`` (joined body words), ``number``
    (its last number, 0 if none), ``parts`` (parts whose words ``body`` is, possibly several:
    ``hip`` is the pelvis unsided and a thigh sided), flags ``twist``, ``finger``, ``tip``, and
    ``two_sides`` (the name holds both a left and a right word: no side)."""

    name: str
    side: str | None
    body: str
    number: int
    parts: tuple[str, ...]
    twist: bool
    finger: bool
    tip: bool
    two_sides: bool

    def is_part(self, part: str) -> bool:
        """True if this name names ``part`` (a part of :data:`LIMB_PARTS` needs a side, a torso part none)."""
        if part not in self.parts or self.twist or self.finger or self.tip or self.two_sides:
            return False
        return (self.side is not None) == (part in _SIDED)


def describe_name(name: str) -> NameInfo:
    """The :class:`NameInfo` of one joint name."""
    words = name_words(name)
    sides = {_SIDE_OF[w] for w in words if w in _SIDE_OF}
    nums = [int(w) for w in words if w.isdigit()]
    plain = [w for w in words if w not in _SIDE_OF and w not in NOISE_WORDS and not w.isdigit()]
    flags = set(plain)
    body_words = [w for w in plain if w not in _TWIST and w not in _TIP]
    body = "".join(body_words)
    parts = tuple(_WORD_PART.get(body, ()))
    if not parts and len(body_words) > 1:      # 'LeftHandIndex1' -> finger; 'HeadTop' -> head tip
        parts = tuple(_WORD_PART.get(body_words[0], ()))
    return NameInfo(
        name=str(name), side=sides.pop() if len(sides) == 1 else None, body=body, number=nums[-1] if nums else 0,
        parts=parts, twist=bool(flags & _TWIST), finger=bool(flags & _FINGER), tip=bool(flags & _TIP),
        two_sides=len(sides) > 1,
    )


@dataclass(frozen=True)
class BodyParts:
    """Result of :func:`find_body_parts`.

    - ``names``: the joint names searched; ``parts``: part (:data:`PARTS`) -> joint index, only
      parts found; ``spine_chain``: indices of the spine joints from the pelvis's child up to the
      neck (empty without parents); ``method``: ``'hierarchy'`` or ``'names'``;
      ``warnings``: e.g. sides swapped by the rest geometry.
    """

    names: tuple[str, ...]
    parts: Mapping[str, int]
    spine_chain: tuple[int, ...] = ()
    method: str = "names"
    warnings: tuple[str, ...] = field(default=())

    def index(self, part: str) -> int | None:
        return self.parts.get(part)

    def name(self, part: str) -> str | None:
        i = self.parts.get(part)
        return None if i is None else self.names[i]

    def missing(self, required: Sequence[str] = REQUIRED_PARTS) -> tuple[str, ...]:
        """The parts of ``required`` not found."""
        return tuple(p for p in required if p not in self.parts)


def _depths(parents: Sequence[int]) -> list[int]:
    depth = []
    for i in range(len(parents)):
        j, k = parents[i], 0
        while 0 <= j < len(parents) and k <= len(parents):     # k bounds a cyclic parent list
            j, k = parents[j], k + 1
        depth.append(k)
    return depth


def _names_only(info: Sequence[NameInfo], depth: Sequence[int], taken: set[int]) -> dict[str, int]:
    """Parts from the names alone (module docstring), skipping joints in ``taken``."""
    cand: dict[str, list[tuple]] = {}
    for i, nf in enumerate(info):
        for part in nf.parts:
            if nf.is_part(part):
                key = f"{part}.{nf.side}" if part in _SIDED else part
                cand.setdefault(key, []).append((depth[i], len(nf.name), nf.number, i))
    out: dict[str, int] = {}
    used = set(taken)

    def take(part: str, options) -> None:
        for *_k, i in options:
            if i not in used:
                out[part] = i
                used.add(i)
                return

    for part in ("pelvis", "neck", "head"):
        take(part, sorted(cand.get(part, [])))
    spines = sorted(cand.get("spine", []), key=lambda c: (c[2], c[0], c[1]))
    take("spine", spines)
    if cand.get("chest"):
        take("chest", sorted(cand["chest"]))
    elif len(spines) > 1:
        take("chest", sorted(spines, key=lambda c: (-c[2], -c[0], c[1])))
    for side in ("L", "R"):
        for part in LIMB_PARTS:
            take(f"{part}.{side}", sorted(cand.get(f"{part}.{side}", [])))
    return out


def _path_up(i: int, parents: Sequence[int], stop: set[int]) -> list[int]:
    """Joints from ``parents[i]`` up to (not including) the first joint in ``stop``, root-first;
    None-like empty list when the walk reaches the root without meeting ``stop``."""
    out, j = [], parents[i]
    while j >= 0 and j not in stop:
        out.append(j)
        j = parents[j]
    return out[::-1] if j >= 0 else []


def _limb(chain: list[int], info: Sequence[NameInfo], parts: tuple[str, str, str]) -> dict[str, int]:
    """Counted up from the end joint: (near, mid, far) = (forearm, upper_arm, clavicle) or (shin, thigh, -)."""
    kept: list[int] = []
    for j in chain:
        nf = info[j]
        if nf.twist or nf.finger or nf.tip:
            continue
        if kept and info[kept[-1]].body and info[kept[-1]].body == nf.body and info[kept[-1]].side == nf.side:
            continue                                     # forearm.001 below forearm: a segment of it
        kept.append(j)
    out: dict[str, int] = {}
    rest = kept
    for part in parts:
        if not part or not rest:
            break
        named = [k for k, j in enumerate(rest) if info[j].is_part(part)]
        k = named[-1] if named else len(rest) - 1
        out[part] = rest[k]
        rest = rest[:k]
    return out


def _lca(a: int, b: int, parents: Sequence[int]) -> int:
    up = set()
    j = a
    while j >= 0:
        up.add(j)
        j = parents[j]
    j = b
    while j >= 0 and j not in up:
        j = parents[j]
    return j


def _from_hierarchy(info: Sequence[NameInfo], parents: Sequence[int], depth: Sequence[int]) -> tuple[dict, tuple]:
    J = len(info)
    children: list[list[int]] = [[] for _ in range(J)]
    for i, p in enumerate(parents):
        if p >= 0:
            children[p].append(i)

    def nearest(part: str, side: str | None) -> int | None:
        c = [i for i in range(J) if info[i].is_part(part) and info[i].side == side]
        return min(c, key=lambda i: (depth[i], len(info[i].name))) if c else None

    hands = {s: nearest("hand", s) for s in "LR"}
    feet = {s: nearest("foot", s) for s in "LR"}
    out: dict[str, int] = {}
    if feet["L"] is not None and feet["R"] is not None:
        lca = _lca(feet["L"], feet["R"], parents)
        head0 = nearest("head", None)
        if head0 is not None:                     # legs under a 'pelvis' bone beside the spine (DAZ)
            lca = _lca(lca, head0, parents)
        j = lca
        while j >= 0 and not info[j].is_part("pelvis"):
            j = parents[j]
        pelvis = j if j >= 0 else lca
        if pelvis >= 0:
            out["pelvis"] = pelvis
    pelvis = out.get("pelvis", nearest("pelvis", None))
    if pelvis is None:
        return out, ()
    out["pelvis"] = pelvis
    below = set()
    stack = [pelvis]
    while stack:
        j = stack.pop()
        below.add(j)
        stack.extend(children[j])
    heads = [i for i in below if info[i].is_part("head") and i != pelvis]
    chain: tuple[int, ...] = ()
    torso = {pelvis}
    if heads:
        head = min(heads, key=lambda i: (depth[i], len(info[i].name)))
        out["head"] = head
        path = _path_up(head, parents, {pelvis})          # pelvis's child .. head's parent
        necks = [j for j in path if info[j].is_part("neck")]
        neck = necks[0] if necks else (path[-1] if path else None)
        if neck is not None:
            out["neck"] = neck
            chain = tuple(path[: path.index(neck)])
        torso |= set(path) | {head}
        if chain:
            out["spine"] = chain[0]
            chests = [j for j in chain[1:] if info[j].is_part("chest")]
            if chests or len(chain) > 1:
                out["chest"] = chests[-1] if chests else chain[-1]
    for s in "LR":
        h, f = hands[s], feet[s]
        if h is not None and h in below:
            out[f"hand.{s}"] = h
            for part, j in _limb(_path_up(h, parents, torso), info, ("forearm", "upper_arm", "clavicle")).items():
                out[f"{part}.{s}"] = j
        if f is not None and f in below:
            out[f"foot.{s}"] = f
            for part, j in _limb(_path_up(f, parents, torso), info, ("shin", "thigh", "")).items():
                out[f"{part}.{s}"] = j
            kids = [c for c in children[f] if not (info[c].twist or info[c].tip or info[c].finger)]
            toes = [c for c in kids if info[c].is_part("toe")]
            if toes or len(kids) == 1:
                out[f"toe.{s}"] = (toes or kids)[0]
    return out, chain


def _check_sides(parts: dict[str, int], rest: np.ndarray, up: np.ndarray) -> str | None:
    """Swap the sides in ``parts`` (in place) when the rest geometry contradicts the names."""
    need = ("foot.L", "foot.R", "toe.L", "toe.R", "thigh.L", "thigh.R", "upper_arm.L", "upper_arm.R")
    if any(p not in parts for p in need):
        return None
    fwd = (rest[parts["toe.L"]] - rest[parts["foot.L"]]) + (rest[parts["toe.R"]] - rest[parts["foot.R"]])
    fwd = fwd - up * float(fwd @ up)
    if np.linalg.norm(fwd) < 1e-9:
        return None
    left = np.cross(up, fwd)
    hips = float((rest[parts["thigh.L"]] - rest[parts["thigh.R"]]) @ left)
    arms = float((rest[parts["upper_arm.L"]] - rest[parts["upper_arm.R"]]) @ left)
    if hips < 0 and arms < 0:
        for p in LIMB_PARTS:
            a, b = parts.pop(f"{p}.L", None), parts.pop(f"{p}.R", None)
            if a is not None:
                parts[f"{p}.R"] = a
            if b is not None:
                parts[f"{p}.L"] = b
        return ("the joints named left lie on the body's right in the rest pose (the toes point forward), so "
                "left and right were swapped; give a joint map if that is wrong")
    return None


def find_body_parts(names: Sequence[str], parents: Sequence[int] | None = None,
                    rest_positions: np.ndarray | None = None, up=(0.0, 0.0, 1.0)) -> BodyParts:
    """Find the body parts (:data:`PARTS`) among joint ``names`` (module docstring).

    ``parents``: parent index per joint (-1 for a root), enables the hierarchy rules;
    ``rest_positions`` (J, 3): joint starts in the rest pose, any unit, with ``up`` the up axis:
    enables the left/right check. Parts not found are absent from :attr:`BodyParts.parts`.
    """
    names = tuple(str(n) for n in names)
    info = [describe_name(n) for n in names]
    if parents is None:
        depth = [0] * len(names)
        return BodyParts(names, _names_only(info, depth, set()), (), "names")
    par = [int(p) for p in parents]
    if len(par) != len(names):
        raise ValueError(f"parents must give one entry per joint ({len(names)}), got {len(par)}")
    par = [p if 0 <= p < len(par) else -1 for p in par]
    depth = _depths(par)
    parts, chain = _from_hierarchy(info, par, depth)
    for part, j in _names_only(info, depth, set(parts.values())).items():
        parts.setdefault(part, j)
    warnings: list[str] = []
    if rest_positions is not None:
        rest = np.asarray(rest_positions, dtype=np.float64).reshape(len(names), 3)
        u = np.asarray(up, dtype=np.float64)
        msg = _check_sides(parts, rest, u / np.linalg.norm(u))
        if msg:
            warnings.append(msg)
    order = {p: k for k, p in enumerate(PARTS)}
    parts = dict(sorted(parts.items(), key=lambda kv: order[kv[0]]))
    return BodyParts(names, parts, chain, "hierarchy", tuple(warnings))
