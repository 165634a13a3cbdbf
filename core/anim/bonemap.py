"""Bone maps: which bone of a target armature each bone of the human rig drives.

File format (``depth_mocap.bonemap/1``, UTF-8 JSON)::

    {"format": "depth_mocap.bonemap/1", "preset": "mixamo",
     "bones": {"pelvis": "mixamorig:Hips", "thigh.L": "mixamorig:LeftUpLeg", ...}}

keys are the human rig's bone names (:data:`depth_mocap.rigs.human_armature.BONE_NAMES`), values
the target's. The presets in ``rigs/bonemaps/*.json`` use the same format with a list of candidate
names per source bone (first one present wins), an optional ``strip_prefix`` regular expression
(Mixamo's ``mixamorig:``); ``generic`` has no list: it is the body-part detection of
:mod:`core.body_naming`, shared with the mocap readers (:func:`generic_bone_map`). :func:`detect_bone_map` tries every preset and keeps the best.

Required for a retarget (:data:`REQUIRED_SOURCE_BONES`): pelvis, spine or chest, head, and on both
sides upper_arm and forearm, thigh and shin; every other bone is optional.
"""
from __future__ import annotations

import json
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ...rigs import human_armature as arm
from ..body_naming import find_body_parts
from ..errors import ConfigError, MissingBonesError

__all__ = [
    "BoneMap", "BoneMapMatch", "BONEMAP_FORMAT_ID", "PRESETS", "PRESET_DIR", "REQUIRED_SOURCE_BONES",
    "load_bone_map", "save_bone_map", "detect_bone_map", "check_bone_map", "preset_bone_map",
    "generic_bone_map", "missing_required", "bone_map_from_dict",
]

BONEMAP_FORMAT_ID = "depth_mocap.bonemap/1"
PRESET_DIR = Path(__file__).resolve().parents[2] / "rigs" / "bonemaps"
PRESETS: tuple[str, ...] = ("rigify", "rigify_controls", "mixamo", "auto_rig_pro", "generic")
SOURCE_BONES = arm.BONE_NAMES
#: Groups of which at least one source bone must be mapped.
REQUIRED_SOURCE_BONES: tuple[tuple[str, ...], ...] = (
    ("pelvis",), ("spine", "chest"), ("head",),
    ("upper_arm.L",), ("forearm.L",), ("upper_arm.R",), ("forearm.R",),
    ("thigh.L",), ("shin.L",), ("thigh.R",), ("shin.R",),
)


@dataclass(frozen=True)
class BoneMap:
    """Source (human rig) bone -> target bone pairs. pairs: tuple of (source, target), each source
    a human rig bone at most once, each target at most once; preset: where it came from."""

    pairs: tuple[tuple[str, str], ...]
    preset: str = "custom"

    def __post_init__(self) -> None:
        try:
            pairs = tuple((str(s), str(t)) for s, t in self.pairs)
        except (TypeError, ValueError):
            raise ConfigError("BoneMap.pairs must be (source, target) name pairs") from None
        bad = [s for s, _ in pairs if s not in SOURCE_BONES]
        if bad:
            raise ConfigError(f"bone map names unknown source bones {', '.join(bad)}; the human rig's bones are "
                              f"{', '.join(SOURCE_BONES)}")
        src = [s for s, _ in pairs]
        tgt = [t for _, t in pairs]
        if any(not t for t in tgt):
            raise ConfigError("bone map has an empty target name; remove the pair or name a bone")
        for what, names in (("source", src), ("target", tgt)):
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise ConfigError(f"bone map uses {what} bone(s) {', '.join(dup)} more than once")
        order = {n: i for i, n in enumerate(SOURCE_BONES)}
        object.__setattr__(self, "pairs", tuple(sorted(pairs, key=lambda p: order[p[0]])))
        object.__setattr__(self, "preset", str(self.preset))

    def as_dict(self) -> dict[str, str]:
        return dict(self.pairs)

    @property
    def sources(self) -> tuple[str, ...]:
        return tuple(s for s, _ in self.pairs)

    @property
    def targets(self) -> tuple[str, ...]:
        return tuple(t for _, t in self.pairs)

    def target(self, source: str) -> str | None:
        return self.as_dict().get(source)

    def with_pair(self, source: str, target: str | None) -> "BoneMap":
        """A copy with ``source`` mapped to ``target`` (None or '' removes it)."""
        d = self.as_dict()
        d.pop(source, None)
        if target:
            d[source] = target
        return BoneMap(tuple(d.items()), self.preset)


@dataclass(frozen=True)
class BoneMapMatch:
    """Result of :func:`detect_bone_map`: preset name, the map, source bones left unmapped,
    missing_required: required groups with no mapped bone (as their first name), score in 0..1
    (share of the rig's bones mapped, required ones counting double)."""

    preset: str
    bone_map: BoneMap
    missing: tuple[str, ...]
    missing_required: tuple[str, ...]
    score: float


def missing_required(bone_map: BoneMap) -> tuple[str, ...]:
    """Required source groups (:data:`REQUIRED_SOURCE_BONES`) the map leaves out, as 'spine or chest'."""
    have = set(bone_map.sources)
    return tuple(" or ".join(g) for g in REQUIRED_SOURCE_BONES if not have.intersection(g))


def bone_map_from_dict(data, where: str = "bone map") -> BoneMap:
    """A :class:`BoneMap` from a parsed ``depth_mocap.bonemap/1`` document."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a JSON object with 'format' and 'bones'")
    if data.get("format") != BONEMAP_FORMAT_ID:
        raise ConfigError(f"{where}: 'format' must be {BONEMAP_FORMAT_ID!r}, got {data.get('format')!r}")
    bones = data.get("bones")
    if not isinstance(bones, dict):
        raise ConfigError(f"{where}: 'bones' must be an object of source bone -> target bone names")
    pairs = []
    for s, t in bones.items():
        if isinstance(t, list):
            raise ConfigError(f"{where}: {s!r} lists candidates {t}; that is a preset file, not a bone map "
                              "(use detect_bone_map, or give one target name per bone)")
        if not isinstance(t, str):
            raise ConfigError(f"{where}: the target of {s!r} must be a bone name, got {t!r}")
        pairs.append((s, t))
    preset = data.get("preset", "custom")
    return BoneMap(tuple(pairs), str(preset) if preset is not None else "custom")


def load_bone_map(path: str | os.PathLike) -> BoneMap:
    """Read a ``depth_mocap.bonemap/1`` JSON file (errors say what is wrong with it)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"bone map {p} does not exist") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"cannot read bone map {p}: {e}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"bone map {p} is not valid JSON (line {e.lineno}, column {e.colno}: {e.msg}); "
                          "fix it or save a new one") from None
    return bone_map_from_dict(data, f"bone map {p}")


def save_bone_map(bone_map: BoneMap, path: str | os.PathLike) -> Path:
    """Write ``bone_map`` as ``depth_mocap.bonemap/1`` JSON (temporary file + rename: never half-written)."""
    if not isinstance(bone_map, BoneMap):
        raise ConfigError(f"save_bone_map needs a BoneMap, got {type(bone_map).__name__}")
    p = Path(path)
    if not p.parent.is_dir():
        raise ConfigError(f"cannot save the bone map: folder {p.parent} does not exist")
    doc = {"format": BONEMAP_FORMAT_ID, "preset": bone_map.preset, "bones": bone_map.as_dict()}
    fd, tmp = tempfile.mkstemp(prefix=p.name + ".", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=2)
            f.write("\n")
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return p


# -- presets ---------------------------------------------------------------------------------------
_PRESET_CACHE: dict[str, dict] = {}


def _preset_doc(name: str) -> dict:
    if name not in PRESETS:
        raise ConfigError(f"unknown bone map preset {name!r}; presets: {', '.join(PRESETS)}")
    doc = _PRESET_CACHE.get(name)
    if doc is None:
        path = PRESET_DIR / f"{name}.json"
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as e:
            raise ConfigError(f"bone map preset {path} is unreadable ({e}); reinstall the extension") from None
        if doc.get("format") != BONEMAP_FORMAT_ID or not isinstance(doc.get("bones"), dict):
            raise ConfigError(f"bone map preset {path} is not a {BONEMAP_FORMAT_ID} file")
        _PRESET_CACHE[name] = doc
    return doc


def preset_bone_map(preset: str, target_names, parents=None) -> BoneMap:
    """The map preset ``preset`` gives on a rig with bones ``target_names`` (only bones present)."""
    names = [str(n) for n in target_names]
    if preset == "generic":
        return generic_bone_map(names, parents)
    doc = _preset_doc(preset)
    strip = doc.get("strip_prefix")
    rx = re.compile(strip) if strip else None
    exact = {n: n for n in names}
    folded: dict[str, str] = {}
    for n in names:
        key = rx.sub("", n, count=1) if rx else n
        folded.setdefault(key.lower(), n)
    pairs, used = [], set()
    for src, cands in doc["bones"].items():
        cands = [cands] if isinstance(cands, str) else cands
        for c in cands:
            t = exact.get(c) if rx is None else None
            if t is None:
                t = folded.get(c.lower())
            if t is not None and t not in used:
                pairs.append((src, t))
                used.add(t)
                break
    return BoneMap(tuple(pairs), preset)


#: Human rig bone -> body part of :mod:`core.body_naming` (the rig's ``shoulder`` is the clavicle).
_RIG_BONE_PART = {"pelvis": "pelvis", "spine": "spine", "chest": "chest", "neck": "neck", "head": "head",
                  **{f"{b}.{s}": f"{p}.{s}" for s in ("L", "R") for b, p in (
                      ("shoulder", "clavicle"), ("upper_arm", "upper_arm"), ("forearm", "forearm"), ("hand", "hand"),
                      ("thigh", "thigh"), ("shin", "shin"), ("foot", "foot"))}}


def _parent_indices(names: list[str], parents) -> list[int] | None:
    if parents is None:
        return None
    par = list(parents)
    if len(par) != len(names):
        raise ConfigError(f"parents must give one entry per bone ({len(names)}), got {len(par)}")
    idx = {n: i for i, n in enumerate(names)}
    out = []
    for p in par:
        if p is None:
            out.append(-1)
        elif isinstance(p, int):
            out.append(p if 0 <= p < len(names) else -1)
        else:
            out.append(idx.get(str(p), -1))
    return out


def generic_bone_map(target_names, parents=None) -> BoneMap:
    """The body parts :func:`core.body_naming.find_body_parts` finds in a rig without a preset
    (``LeftUpperArm``, ``upperarm_l``, ``Thigh_R``, ``L_Calf``, ``Bip01 L UpperArm`` ...), using the
    hierarchy when ``parents`` (index or name of each bone's parent, None for a root) is given."""
    names = [str(n) for n in target_names]
    found = find_body_parts(names, _parent_indices(names, parents))
    pairs = [(bone, found.name(part)) for bone, part in _RIG_BONE_PART.items() if found.name(part) is not None]
    return BoneMap(tuple(pairs), "generic")


def detect_bone_map(target_bone_names, parents=None) -> BoneMapMatch:
    """The preset that maps the most of the human rig onto a rig with bones ``target_bone_names``
    (parents: optional parent index or name per bone, used to break ties). Score: mapped bones over
    all, required bones counting double; ties go to the earlier preset in :data:`PRESETS`. A rig with
    Rigify's FK controls (a generated Rigify rig) gets ``rigify_controls`` whenever that maps every
    required bone."""
    names = [str(n) for n in target_bone_names]
    if not names:
        raise ConfigError("the target armature has no bones")
    req = {s for g in REQUIRED_SOURCE_BONES for s in g}
    total = sum(2 if s in req else 1 for s in SOURCE_BONES)
    best = None
    for preset in PRESETS:
        bm = preset_bone_map(preset, names, parents)
        have = set(bm.sources)
        score = sum(2 if s in req else 1 for s in have) / total
        miss_req = missing_required(bm)
        # a generated Rigify rig holds both DEF- bones and the FK controls; its DEF bones follow the
        # controls through constraints (keys on them are overridden), so the controls win there
        key = (-len(miss_req), preset == "rigify_controls" and not miss_req, score)
        if best is None or key > best[0]:
            best = (key, BoneMapMatch(preset, bm, tuple(s for s in SOURCE_BONES if s not in have), miss_req, score))
    return best[1]


def check_bone_map(bone_map: BoneMap, target_names) -> None:
    """Raise :class:`MissingBonesError` when the target rig lacks a bone the map names, or the map
    leaves out a bone a retarget needs; the message lists the names and what to do."""
    if not isinstance(bone_map, BoneMap):
        raise ConfigError(f"expected a BoneMap, got {type(bone_map).__name__}")
    have = {str(n) for n in target_names}
    absent = [t for t in bone_map.targets if t not in have]
    problems = []
    if absent:
        problems.append(f"the armature has no bone(s) named {', '.join(absent)}")
    req = missing_required(bone_map)
    if req:
        problems.append(f"the bone map leaves out required bone(s) {', '.join(req)}")
    if problems:
        raise MissingBonesError("; ".join(problems) + ". Edit the bone map (pick the armature's bones for these "
                                "rows, or clear rows the armature does not have) or detect it again.")
