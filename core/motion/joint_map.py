"""From a source skeleton's body parts to the 22 standard joints, and the joint map file (``--map``).

A skeleton whose naming has no table of its own (:data:`bvh.BVH_CONVENTIONS`) is read through
:func:`core.body_naming.find_body_parts`; :func:`convention_from_parts` then places each standard
joint on that skeleton from its rest geometry (world axes, z up):

- pelvis, neck, shoulders, elbows, wrists, hips, knees, ankles: the start of the part's joint;
- spine and chest: the spine joints' starts and the midpoints of spine bones that have an end,
  whichever lies nearest 1/2 (spine) and 3/4 (chest) of the way from the pelvis up to the neck;
- head and head_top: the middle and end of the head bone when it has an end at least
  ``0.2 x`` the pelvis-neck length away, else beyond the head joint along the neck, by 0.22 and
  0.43 of the pelvis-neck length (the proportions of the CMU skeleton);
- hands: the hand bone's end when it has one, else 0.37 of the forearm length beyond the wrist;
- toes: the toe bone's end, else its start, else the foot bone's end.

Joint map (``depth_mocap.jointmap/1``, UTF-8 JSON)::

    {"format": "depth_mocap.jointmap/1",
     "joints": {"pelvis": "Bip01 Pelvis", "left_shoulder": "Bip01 L UpperArm", ...}}

Keys are standard joint names (:data:`.clip.STANDARD_JOINTS`), values the file's joint names
(exact, or differing only in case or a ``namespace:`` prefix). Each names the joint that sits at
that point: ``left_shoulder`` is the upper arm's joint, ``left_hip`` the thigh's, ``head`` the
head's own joint (its centre and top are then placed as above). Joints the map leaves out are
detected; the map wins where both say something.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..body_naming import BodyParts, find_body_parts
from ..errors import MotionFormatError
from .mocap import STANDARD_JOINTS, STANDARD_INDEX, NamingConvention, PointRef

__all__ = ["JOINT_MAP_FORMAT_ID", "JointMap", "load_joint_map", "joint_map_from_dict", "convention_from_parts",
           "PART_OF_JOINT", "detect_parts", "resolve_joint_map"]

JOINT_MAP_FORMAT_ID = "depth_mocap.jointmap/1"

#: Standard joint -> the body part (:data:`core.body_naming.PARTS`) that starts there.
PART_OF_JOINT: Mapping[str, str] = {
    "pelvis": "pelvis", "neck": "neck", "head": "head",
    **{f"{side}_{joint}": f"{part}.{s}" for side, s in (("left", "L"), ("right", "R"))
       for joint, part in (("shoulder", "upper_arm"), ("elbow", "forearm"), ("wrist", "hand"), ("hip", "thigh"),
                           ("knee", "shin"), ("ankle", "foot"), ("toe", "toe"))},
}

_HEAD_CENTRE, _HEAD_TOP, _HAND = 0.22, 0.43, 0.37
P = PointRef


@dataclass(frozen=True)
class JointMap:
    """Standard joint -> source joint name pairs; ``source`` names the file it came from."""

    joints: tuple[tuple[str, str], ...]
    source: str = "joint map"

    def __post_init__(self) -> None:
        pairs = tuple((str(k), str(v)) for k, v in self.joints)
        bad = [k for k, _ in pairs if k not in STANDARD_INDEX]
        if bad:
            raise MotionFormatError(f"{self.source}: unknown standard joint(s) {', '.join(bad)}; the keys must be "
                                    f"among {', '.join(STANDARD_JOINTS)}")
        empty = [k for k, v in pairs if not v.strip()]
        if empty:
            raise MotionFormatError(f"{self.source}: no joint name given for {', '.join(empty)}")
        object.__setattr__(self, "joints", pairs)

    def as_dict(self) -> dict[str, str]:
        return dict(self.joints)


def joint_map_from_dict(data, where: str = "joint map") -> JointMap:
    """A :class:`JointMap` from a parsed ``depth_mocap.jointmap/1`` document."""
    if not isinstance(data, dict):
        raise MotionFormatError(f"{where}: expected a JSON object with 'format' and 'joints'")
    if data.get("format") != JOINT_MAP_FORMAT_ID:
        raise MotionFormatError(f"{where}: 'format' must be {JOINT_MAP_FORMAT_ID!r}, got {data.get('format')!r}")
    joints = data.get("joints")
    if not isinstance(joints, dict) or not joints:
        raise MotionFormatError(f"{where}: 'joints' must be an object of standard joint -> the file's joint name")
    for k, v in joints.items():
        if not isinstance(v, str):
            raise MotionFormatError(f"{where}: the joint of {k!r} must be a name, got {v!r}")
    return JointMap(tuple(joints.items()), where)


def load_joint_map(path: str | os.PathLike) -> JointMap:
    """Read a joint map file (format in the module docstring)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MotionFormatError(f"joint map {p} does not exist; check its path",
                                setting="joint_map") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MotionFormatError(f"cannot read joint map {p}: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MotionFormatError(f"joint map {p} is not valid JSON (line {exc.lineno}, column {exc.colno}: "
                                f"{exc.msg})") from None
    return joint_map_from_dict(data, f"joint map {p}")


def _norm(name: str) -> str:
    return name.rsplit(":", 1)[-1].strip().lower()


def resolve_joint_map(joint_map: JointMap, joint_names: Sequence[str], where: str) -> dict[str, int]:
    """Standard joint -> joint index; :class:`MotionFormatError` naming every joint the file lacks."""
    exact = {n: i for i, n in enumerate(joint_names)}
    folded: dict[str, int] = {}
    for i, n in enumerate(joint_names):
        folded.setdefault(_norm(n), i)
    out, absent = {}, []
    for std, name in joint_map.joints:
        i = exact.get(name, folded.get(_norm(name)))
        if i is None:
            absent.append(f"{std} -> {name!r}")
        else:
            out[std] = i
    if absent:
        raise MotionFormatError(f"{where}: {joint_map.source} names joint(s) the file does not have "
                                f"({', '.join(absent)}); the file's joints are {list(joint_names)}. Fix the map.")
    return out


def detect_parts(joint_names: Sequence[str], parents: Sequence[int], rest_world: np.ndarray | None = None,
                 joint_map: JointMap | None = None, where: str = "skeleton") -> tuple[BodyParts, dict[str, int]]:
    """The body parts of a skeleton (:func:`core.body_naming.find_body_parts`; ``rest_world``: rest
    joint starts, z up) with a joint map's joints put in place, and the map's standard joints that
    are no part's start (spine, chest, head_top, hands) as ``{standard joint: joint index}``."""
    mapped = {} if joint_map is None else resolve_joint_map(joint_map, joint_names, where)
    found = find_body_parts(joint_names, parents, rest_world)
    parts = dict(found.parts)
    for std, j in mapped.items():
        part = PART_OF_JOINT.get(std)
        if part is not None:
            for k in [k for k, v in parts.items() if v == j and k != part]:
                del parts[k]                      # the map moved this joint to another part
            parts[part] = j
    fixed = {std: j for std, j in mapped.items() if std not in PART_OF_JOINT}
    chain = found.spine_chain
    top = parts.get("neck", parts.get("head"))
    if mapped and "pelvis" in parts and top is not None:    # the map may have moved the torso's ends
        chain, j = [], parents[top]
        while j >= 0 and j != parts["pelvis"]:
            chain.append(j)
            j = parents[j]
        chain = tuple(chain[::-1]) if j >= 0 else ()
    return BodyParts(found.names, parts, chain, found.method, found.warnings), fixed


def convention_from_parts(
    parts: BodyParts,
    parents: Sequence[int],
    starts: np.ndarray,
    ends: np.ndarray,
    spine_chain: Sequence[int],
    fixed: Mapping[str, int] | None = None,
) -> tuple[NamingConvention | None, list[str]]:
    """Place the standard joints on a skeleton (module docstring).

    ``starts`` / ``ends`` (J, 3): rest joint starts and bone ends (NaN: no end), world axes;
    ``fixed``: standard joint -> joint whose start it is (a joint map's spine, chest, hands,
    head_top). Returns the convention (None if incomplete) and the standard joints not placed.
    """
    fixed = dict(fixed or {})
    idx = parts.parts
    size = float(np.nanmax(np.linalg.norm(starts - starts.mean(axis=0), axis=1))) or 1.0

    def end_ok(j: int, min_len: float = 0.0) -> bool:
        e = ends[j]
        return bool(np.all(np.isfinite(e))) and float(np.linalg.norm(e - starts[j])) > max(min_len, 1e-6 * size)

    def start(part: str):
        j = idx.get(part)
        return None if j is None else P.start(parts.names[j])

    def beyond(j: int, length: float):
        """``length`` beyond joint j along its parent -> j direction."""
        p = parents[j]
        if p < 0:
            return None
        d = float(np.linalg.norm(starts[j] - starts[p]))
        return None if d < 1e-6 * size else P.extrapolate(parts.names[j], length / d)

    pts: dict[str, PointRef | None] = {}
    pts["pelvis"] = start("pelvis")
    pts["neck"] = start("neck") if "neck" in idx else start("head")
    for std, part in PART_OF_JOINT.items():
        if std not in ("pelvis", "neck", "head"):
            pts[std] = start(part)
    torso = None
    if "pelvis" in idx and ("neck" in idx or "head" in idx):
        neck_j = idx.get("neck", idx.get("head"))
        axis = starts[neck_j] - starts[idx["pelvis"]]
        torso = float(np.linalg.norm(axis))
    # spine and chest along the pelvis -> neck path
    if torso and torso > 1e-6 * size:
        u = axis / torso
        base = starts[idx["pelvis"]]
        cands = []
        for j in spine_chain:
            cands.append((float((starts[j] - base) @ u) / torso, P.start(parts.names[j])))
            if end_ok(j):
                cands.append((float((0.5 * (starts[j] + ends[j]) - base) @ u) / torso, P.mid(parts.names[j])))
        cands = [c for c in cands if 0.05 < c[0] < 0.95]
        if cands:
            t_s, pts["spine"] = min(cands, key=lambda c: abs(c[0] - 0.5))
            above = [c for c in cands if c[0] > t_s + 0.02]
            if above:
                pts["chest"] = min(above, key=lambda c: abs(c[0] - 0.75))[1]
    # head centre and top
    if "head" in idx and torso:
        h = idx["head"]
        if end_ok(h, 0.2 * torso):
            pts["head"], pts["head_top"] = P.mid(parts.names[h]), P.end(parts.names[h])
        else:
            pts["head"], pts["head_top"] = beyond(h, _HEAD_CENTRE * torso), beyond(h, _HEAD_TOP * torso)
    for s, side in (("L", "left"), ("R", "right")):
        h, f = idx.get(f"hand.{s}"), idx.get(f"forearm.{s}")
        if h is not None:
            if end_ok(h):
                pts[f"{side}_hand"] = P.end(parts.names[h])
            elif f is not None:
                pts[f"{side}_hand"] = beyond(h, _HAND * float(np.linalg.norm(starts[h] - starts[f])))
        t, ft = idx.get(f"toe.{s}"), idx.get(f"foot.{s}")
        if t is not None:
            pts[f"{side}_toe"] = P.end(parts.names[t]) if end_ok(t) else P.start(parts.names[t])
        elif ft is not None and end_ok(ft):
            pts[f"{side}_toe"] = P.end(parts.names[ft])
    for std, j in fixed.items():
        pts[std] = P.start(parts.names[j])
    missing = [s for s in STANDARD_JOINTS if pts.get(s) is None]
    if missing:
        return None, missing
    return NamingConvention("detected", {s: (pts[s],) for s in STANDARD_JOINTS}), []
