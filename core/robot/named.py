"""Robots by name for the command line: ``g1``, ``talos``, ``asimo_like`` or a model file.

:func:`load_robot` returns the :class:`RobotModel` and the :class:`RobotCollision` settings
that suit it (Talos: its SRDF ``half_sitting`` as the rest pose, since its zero pose has the
hands inside the thighs).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import RobotModelError
from .model import RobotModel

__all__ = ["ROBOT_NAMES", "load_robot", "collision_for"]

_RIGS = Path(__file__).resolve().parents[2] / "rigs" / "robots"
#: names :func:`load_robot` knows (besides .urdf / .xml paths)
ROBOT_NAMES = {
    "g1": "g1_description/urdf/g1_29dof_rev_1_0.urdf",
    "talos": "talos_data/robots/talos_reduced.urdf",
    "asimo_like": str(_RIGS / "asimo_like.urdf"),
}


def load_robot(spec: str) -> RobotModel:
    """A model from a name of :data:`ROBOT_NAMES` or a ``.urdf``, ``.xacro`` or ``.xml`` (MJCF) path."""
    from .mjcf import load_mjcf
    from .urdf import example_robot_path, load_urdf, load_xacro
    key = str(spec).strip().lower()
    if key in ROBOT_NAMES:
        rel = ROBOT_NAMES[key]
        return load_urdf(rel if Path(rel).is_absolute() else example_robot_path(rel))
    p = Path(spec)
    if not p.is_file():
        raise RobotModelError(f"{spec}: no such robot model; pass a .urdf, .xacro or MJCF .xml file, or one of "
                              f"{', '.join(ROBOT_NAMES)}")
    if p.suffix.lower() == ".urdf":
        return load_urdf(p)
    if p.suffix.lower() == ".xacro":
        return load_xacro(p)
    if p.suffix.lower() == ".xml":
        return load_mjcf(p)
    raise RobotModelError(f"{p}: unknown robot file type {p.suffix!r}; use .urdf, .xacro or MJCF .xml")


def _talos_half_sitting(model: RobotModel) -> np.ndarray | None:
    from .urdf import example_robot_path
    try:
        srdf = ET.parse(example_robot_path("talos_data/srdf/talos.srdf")).getroot()
    except (RobotModelError, OSError, ET.ParseError):
        return None
    q = model.neutral_q()
    for s in srdf.findall("group_state"):
        if s.get("name") == "half_sitting":
            for j in s.findall("joint"):
                if j.get("name") in model.joint_index:
                    q[model.joint_index[j.get("name")]] = float(j.get("value"))
            return np.clip(q, model.lower, model.upper)
    return None


def collision_for(model: RobotModel):
    """A :class:`RobotCollision` for ``model`` (Talos: rest pose half_sitting)."""
    from .collision import RobotCollision
    rest = _talos_half_sitting(model) if model.name.lower().startswith("talos") else None
    return RobotCollision(model, rest_q=rest)
