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

:func:`load_correspondence` takes a file, else the preset whose ``robots`` match the model
(when the model has the links it names), else finds the key-points from the model's kinematic
tree and zero-pose geometry (:mod:`.structure`); names only break left/right ties there.
"""
from __future__ import annotations

import fnmatch
import json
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
    offsets_m: (14, 3) points in the link frames (m); source: the file, or "automatic";
    notes: what was guessed or overridden (shown to the user).
    """

    robot: str
    links: tuple[str, ...]
    link_indices: np.ndarray
    offsets_m: np.ndarray
    source: str
    notes: tuple[str, ...] = ()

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
    from .structure import link_geometry_points
    pts = link_geometry_points(model, link)
    if not len(pts):
        raise RobotModelError(f"link {link!r} has no geometry, so its 'tip' is undefined; give offset_m instead")
    p0, p1, _ = _bounding_capsule(pts)
    return p0 if np.linalg.norm(p0) >= np.linalg.norm(p1) else p1


def _build(model: RobotModel, mapping: dict, source: str, notes: tuple[str, ...] = ()) -> Correspondence:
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
    return Correspondence(model.name, tuple(links), idx, offsets, source, tuple(notes))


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


def automatic_correspondence(model: RobotModel) -> Correspondence:
    """Key-point links found from the model's kinematic tree and zero-pose geometry
    (:func:`~depth_mocap.core.robot.structure.find_body_parts`), not from its names.

    Raises RobotModelError when the model does not look like a humanoid.
    """
    from .structure import find_body_parts
    parts = find_body_parts(model)
    mapping = {k: {"link": ln, "offset_m": [float(v) for v in p]} for k, (ln, p) in parts.points.items()}
    return _build(model, mapping, "automatic", parts.notes)


def load_correspondence(model: RobotModel, path: str | Path | None = None) -> Correspondence:
    """The key-point -> link mapping of ``model``: from ``path``, else a preset whose ``robots``
    patterns match the model's name and whose links the model has, else found from the model's
    structure (:func:`automatic_correspondence`). A matching preset that names links the model
    lacks (another version of the robot) gives way to the structure, with a note saying so.
    """
    if path is not None:
        p = Path(path)
        return _build(model, _read(p)["keypoints"], str(p))
    skipped = []
    for p in preset_paths():
        doc = _read(p)
        pats = doc.get("robots", [])
        if any(fnmatch.fnmatchcase(model.name, pat) for pat in pats):
            absent = sorted({e.get("link") for e in doc["keypoints"].values() if isinstance(e, dict)}
                            - set(model.link_index))
            if absent:
                skipped.append(f"preset {p.name} matches the name {model.name!r} but names links this model "
                               f"lacks ({', '.join(map(str, absent[:3]))}{' ...' if len(absent) > 3 else ''}); "
                               "the key-points were found from the model's structure")
                continue
            return _build(model, doc["keypoints"], str(p))
    auto = automatic_correspondence(model)
    return Correspondence(auto.robot, auto.links, auto.link_indices, auto.offsets_m, auto.source,
                          tuple(skipped) + auto.notes)
