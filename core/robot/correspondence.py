"""Human key-point -> robot link correspondence (which robot point tracks which key-point).

A correspondence file (``depth_mocap.robot_correspondence/1`` JSON, presets in
``rigs/robots/``) maps each of the 14 key-points of :data:`core.keypoints.KEYPOINT_NAMES` to a
link and a point on it::

    {"format": "depth_mocap.robot_correspondence/1", "robots": ["g1_29dof*"],
     "keypoints": {"head": {"link": "head_link", "offset_m": [0.004, 0.0, 0.428]},
                   "left_wrist": {"link": "left_elbow_link", "offset": "tip"}, ...}}

``offset_m`` is the point in the link's frame (metres, default the link origin); ``"offset":
"tip"`` is the end of the link's geometry farthest from its origin (the end of its bounding
capsule), for robots without a link at that joint. ``robots`` are shell patterns matched
against the model's name.

:func:`load_correspondence` takes a file, else the preset whose ``robots`` match the model,
else maps automatically from link and joint names (``left``/``right`` or ``l_``/``r_`` and
words like shoulder, elbow, wrist/hand, hip, knee, ankle/foot, head/neck, pelvis/base).
"""
from __future__ import annotations

import fnmatch
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RobotModelError
from ..keypoints import KEYPOINT_NAMES
from .model import RobotModel

__all__ = ["CORRESPONDENCE_FORMAT_ID", "PRESET_DIR", "Correspondence", "load_correspondence",
           "automatic_correspondence", "preset_paths"]

CORRESPONDENCE_FORMAT_ID = "depth_mocap.robot_correspondence/1"
PRESET_DIR = Path(__file__).resolve().parents[2] / "rigs" / "robots"


@dataclass(frozen=True, eq=False)
class Correspondence:
    """Per key-point (:data:`KEYPOINT_NAMES` order) the robot link and the point on it.

    links: 14 link names; link_indices: (14,) indices into ``RobotModel.links``;
    offsets_m: (14, 3) points in the link frames (m); source: the file, or "automatic".
    """

    robot: str
    links: tuple[str, ...]
    link_indices: np.ndarray
    offsets_m: np.ndarray
    source: str

    def points_world(self, fk_T: np.ndarray) -> np.ndarray:
        """(N, 14, 3) world key-points of link poses ``fk_T`` ((N, L, 4, 4), RobotModel.fk)."""
        T = np.asarray(fk_T)[..., self.link_indices, :, :]
        return np.einsum("...kij,kj->...ki", T[..., :3, :3], self.offsets_m) + T[..., :3, 3]


def preset_paths() -> list[Path]:
    """The preset correspondence files shipped in ``rigs/robots``."""
    return sorted(PRESET_DIR.glob("*.json"))


def _tip(model: RobotModel, link: str) -> np.ndarray:
    """End of the link's geometry (collision, else visual) farthest from its origin, link frame."""
    from .collision import _bounding_capsule
    from .meshes import convex_hull_arrays
    lk = model.link(link)
    pts = []
    for g in lk.collisions or lk.visuals:
        s = np.asarray(g.size)
        if g.kind == "mesh":
            v = convex_hull_arrays(g.mesh_path, g.size)[0]
        elif g.kind == "box":
            v = 0.5 * s * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        elif g.kind == "sphere":
            v = s[0] * np.vstack([np.eye(3), -np.eye(3)])
        else:
            v = np.array([[0, 0, -0.5 * s[1] - s[0]], [0, 0, 0.5 * s[1] + s[0]],
                          [s[0], 0, 0], [-s[0], 0, 0], [0, s[0], 0], [0, -s[0], 0]])
        pts.append(v @ g.T_link_geom[:3, :3].T + g.T_link_geom[:3, 3])
    if not pts:
        raise RobotModelError(f"link {link!r} has no geometry, so its 'tip' is undefined; give offset_m instead")
    p0, p1, _ = _bounding_capsule(np.vstack(pts))
    return p0 if np.linalg.norm(p0) >= np.linalg.norm(p1) else p1


def _build(model: RobotModel, mapping: dict, source: str) -> Correspondence:
    missing = [k for k in KEYPOINT_NAMES if k not in mapping]
    if missing:
        raise RobotModelError(f"robot {model.name!r}: no link for key-points {', '.join(missing)} ({source}); "
                              "add them to a correspondence file (rigs/robots/*.json) and pass it")
    unknown = sorted(set(mapping) - set(KEYPOINT_NAMES))
    if unknown:
        raise RobotModelError(f"{source}: unknown key-points {unknown}; key-points are {', '.join(KEYPOINT_NAMES)}")
    links, offs = [], []
    for k in KEYPOINT_NAMES:
        e = mapping[k]
        if not isinstance(e, dict) or not isinstance(e.get("link"), str):
            raise RobotModelError(f"{source}: key-point {k!r} needs {{\"link\": name}}")
        if e["link"] not in model.link_index:
            raise RobotModelError(f"{source}: key-point {k!r} names link {e['link']!r}, which robot "
                                  f"{model.name!r} does not have; links: {', '.join(model.link_names)}")
        if e.get("offset") == "tip":
            off = _tip(model, e["link"])
        elif "offset" in e:
            raise RobotModelError(f"{source}: key-point {k!r}: offset must be \"tip\" (or use offset_m)")
        else:
            off = np.asarray(e.get("offset_m", (0.0, 0.0, 0.0)), dtype=np.float64)
            if off.shape != (3,) or not np.all(np.isfinite(off)):
                raise RobotModelError(f"{source}: key-point {k!r}: offset_m must be 3 numbers (metres)")
        links.append(e["link"])
        offs.append(off)
    idx = np.array([model.link_index[n] for n in links], dtype=np.int64)
    offsets = np.array(offs, dtype=np.float64)
    idx.setflags(write=False)
    offsets.setflags(write=False)
    return Correspondence(model.name, tuple(links), idx, offsets, source)


def _read(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        raise RobotModelError(f"cannot read correspondence file {path}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise RobotModelError(f"correspondence file {path} is not valid JSON ({exc}); fix the file") from None
    if not isinstance(doc, dict) or doc.get("format") != CORRESPONDENCE_FORMAT_ID:
        raise RobotModelError(f"{path} is not a {CORRESPONDENCE_FORMAT_ID} file (its \"format\" must say so)")
    if not isinstance(doc.get("keypoints"), dict):
        raise RobotModelError(f"{path}: \"keypoints\" must be an object of key-point -> {{\"link\": ...}}")
    return doc


_SIDE = {"left": ("left", "l"), "right": ("right", "r")}
_PARTS = {
    "shoulder": ("shoulder", "upper_arm", "upperarm"),
    "elbow": ("elbow", "forearm", "lower_arm", "lowerarm"),
    "wrist": ("wrist", "hand", "palm"),
    "hip": ("hip", "thigh", "upper_leg", "upperleg"),
    "knee": ("knee", "shank", "shin", "calf", "lower_leg", "lowerleg"),
    "ankle": ("ankle", "foot"),
}


def _tokens(name: str) -> list[str]:
    name = re.sub(r"([a-z])([A-Z])", r"\1_\2", name)
    return [t for t in re.split(r"[^a-z0-9]+", name.lower()) if t]


def automatic_correspondence(model: RobotModel) -> Correspondence:
    """Key-point links guessed from link and parent-joint names (see the module docstring).

    For each side and part the link nearest the root whose name (or its joint's) has the side
    and a part word; the head is the deepest link named head (else neck), the waist the root.
    Raises RobotModelError naming the key-points it could not map.
    """
    depth: dict[str, int] = {model.root_link: 0}
    for j in model._topo:
        depth[j.child] = depth[j.parent] + 1
    words: dict[str, tuple[set, str]] = {}
    for lk in model.links:
        pj = model.parent_joint(lk.name)
        toks = _tokens(lk.name) + (_tokens(pj.name) if pj is not None else [])
        joined = "_".join(toks)
        words[lk.name] = (set(toks), joined)
    mapping: dict[str, dict] = {}

    def has(name, opts):
        toks, joined = words[name]
        return any(o in toks or ("_" in o and o in joined) for o in opts)

    cands = [lk.name for lk in model.links if not lk.virtual]
    for side, side_words in _SIDE.items():
        for part, pw in _PARTS.items():
            hits = [n for n in cands if has(n, side_words) and has(n, pw)
                    and not has(n, _SIDE["right" if side == "left" else "left"])]
            if hits:
                mapping[f"{side}_{part}"] = {"link": min(hits, key=lambda n: (depth[n], model.link_index[n]))}
    for opts in (("head",), ("neck",)):
        hits = [n for n in cands if has(n, opts)]
        if hits:
            mapping["head"] = {"link": max(hits, key=lambda n: (depth[n], -model.link_index[n]))}
            break
    mapping["waist"] = {"link": model.root_link}
    missing = [k for k in KEYPOINT_NAMES if k not in mapping]
    if missing:
        raise RobotModelError(
            f"robot {model.name!r}: cannot map key-points {', '.join(missing)} from its link names "
            f"(no link named like them); write a correspondence file (see rigs/robots/*.json) and pass it")
    return _build(model, mapping, "automatic")


def load_correspondence(model: RobotModel, path: str | Path | None = None) -> Correspondence:
    """The key-point -> link mapping of ``model``: from ``path``, else a matching preset, else automatic."""
    if path is not None:
        p = Path(path)
        return _build(model, _read(p)["keypoints"], str(p))
    for p in preset_paths():
        doc = _read(p)
        pats = doc.get("robots", [])
        if any(fnmatch.fnmatchcase(model.name, pat) for pat in pats):
            return _build(model, doc["keypoints"], str(p))
    return automatic_correspondence(model)
