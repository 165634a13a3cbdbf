"""Motion-capture input (BVH, Acclaim ASF/AMC) for the depth simulator and the retargeter.

:func:`load_motion` reads a file into a :class:`MotionClip`: source joint angles, world
(z-up, metres) positions of the source joints and of the 22 ``STANDARD_JOINTS``.
Coordinate, scaling and T-pose rules are in :mod:`.mocap`; format rules in :mod:`.bvh` and
:mod:`.asf_amc`.
"""
from __future__ import annotations

import re
from pathlib import Path

from ..errors import MotionFormatError
from .asf_amc import CMU_AMC_FPS, load_asf_amc
from .bvh import load_bvh
from .joint_map import JOINT_MAP_FORMAT_ID, JointMap, load_joint_map
from .mocap import (
    DEFAULT_STANDING_HEIGHT_M,
    FOOT_JOINTS,
    KEYPOINT_STANDARD_JOINTS,
    R_WORLD_MOCAP,
    SOLE_OFFSET_M,
    STANDARD_INDEX,
    STANDARD_JOINTS,
    STANDARD_PARENTS,
    MotionClip,
    NamingConvention,
    PointRef,
    Skeleton,
    forward_kinematics,
    heading_yaw_rad,
    standard_positions,
)

__all__ = [
    "load_motion",
    "JointMap",
    "load_joint_map",
    "JOINT_MAP_FORMAT_ID",
    "find_asf_for_amc",
    "MotionClip",
    "Skeleton",
    "NamingConvention",
    "PointRef",
    "STANDARD_JOINTS",
    "STANDARD_PARENTS",
    "STANDARD_INDEX",
    "KEYPOINT_STANDARD_JOINTS",
    "FOOT_JOINTS",
    "R_WORLD_MOCAP",
    "SOLE_OFFSET_M",
    "DEFAULT_STANDING_HEIGHT_M",
    "forward_kinematics",
    "standard_positions",
    "heading_yaw_rad",
]

#: File extensions :func:`load_motion` reads.
MOTION_EXTENSIONS = (".bvh", ".amc")


def find_asf_for_amc(amc_path: str | Path) -> Path:
    """The ``.asf`` next to ``amc_path`` whose name is the AMC's name or a prefix of it.

    ``02_01.amc`` -> ``02.asf`` (the prefix must end at a separator: ``_``, ``-``, ``.`` or
    a space). An ``.asf`` with exactly the AMC's stem wins; otherwise exactly one prefix
    match is required. Raises :class:`MotionFormatError` saying to pass ``asf=`` otherwise.
    """
    amc = Path(amc_path)
    stem = amc.stem.lower()
    folder = amc.parent
    try:
        candidates = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".asf" and p.is_file())
    except OSError as exc:
        raise MotionFormatError(f"{amc}: cannot list its folder to find the .asf ({exc}); pass asf=") from None
    exact = [p for p in candidates if p.stem.lower() == stem]
    if exact:
        return exact[0]
    matches = [p for p in candidates if re.match(re.escape(p.stem.lower()) + r"[_\-. ]", stem)]
    if len(matches) == 1:
        return matches[0]
    if not matches:
        found = [p.name for p in candidates] or "none"
        raise MotionFormatError(
            f"{amc}: no skeleton file found: an AMC needs its subject's .asf (e.g. 02_01.amc -> 02.asf) "
            f"in the same folder ({folder}; .asf files there: {found}); pass asf=<path to the .asf>"
        )
    raise MotionFormatError(
        f"{amc}: several .asf files could be its skeleton ({[p.name for p in matches]}); pass asf= to choose"
    )


def load_motion(
    path: str | Path,
    asf: str | Path | None = None,
    *,
    allow_truncated: bool = False,
    bvh_scale_m_per_unit: float | None = None,
    standing_height_m: float = DEFAULT_STANDING_HEIGHT_M,
    amc_fps: float = CMU_AMC_FPS,
    joint_map=None,
) -> MotionClip:
    """Read a ``.bvh`` or an ``.amc`` (with its ``.asf``) into a :class:`MotionClip`.

    - ``asf``: the skeleton of an ``.amc``; when None, :func:`find_asf_for_amc` looks next to it.
    - ``allow_truncated``: keep the complete frames of a truncated file (recorded in
      ``clip.warnings``) instead of raising.
    - ``bvh_scale_m_per_unit``: metres per BVH length unit when known; otherwise the BVH
      skeleton is scaled to stand ``standing_height_m`` tall. ASF files state their unit.
    - ``amc_fps``: AMC files carry no rate; CMU's is 120 Hz.
    - ``joint_map``: a :class:`.joint_map.JointMap`, or the path of a joint map file, naming the
      joints the detection (:mod:`core.body_naming`) cannot find.

    The clip keeps the file's own floor (file y = 0 -> world z = 0); use
    :meth:`MotionClip.floor_aligned` to put the feet on z = 0. Raises
    :class:`MotionFormatError` for missing, unknown or damaged files.
    """
    p = Path(path)
    ext = p.suffix.lower()
    if joint_map is not None and not isinstance(joint_map, JointMap):
        joint_map = load_joint_map(joint_map)
    if ext == ".bvh":
        return load_bvh(
            p, scale_m_per_unit=bvh_scale_m_per_unit, standing_height_m=standing_height_m,
            allow_truncated=allow_truncated, joint_map=joint_map,
        )
    if ext == ".amc":
        if not p.is_file():
            raise MotionFormatError(f"{p}: no such AMC file; check the path")
        asf_path = find_asf_for_amc(p) if asf is None else Path(asf)
        return load_asf_amc(p, asf_path, fps=amc_fps, allow_truncated=allow_truncated, joint_map=joint_map)
    if ext == ".asf":
        raise MotionFormatError(
            f"{p}: an .asf holds only a skeleton; load one of its .amc motions and pass this file as asf="
        )
    if ext == ".fbx":
        raise MotionFormatError(
            f"{p}: an .fbx is read through Blender's FBX importer, which this Blender-free loader does not use: "
            "read it with depth_mocap.addon.fbx_motion.load_fbx_motion (needs Blender's Python module) and "
            "pass the MotionClip it returns"
        )
    raise MotionFormatError(
        f"{p}: unknown motion file type {ext or '(no extension)'!r}; supported: {', '.join(MOTION_EXTENSIONS)}"
    )
