"""Output files of a robot retargeting run (``depth-mocap retarget --out DIR``).

- ``robot_motion.npz``: ``format`` ("depth_mocap.robot_motion/1"), ``robot``, ``fps``,
  ``joint_names`` (J,), ``joint_pos_rad`` (N, J) in the model's joint order (prismatic joints
  in metres), ``root_pos`` (N, 3) m and ``root_quat_wxyz`` (N, 4) of the root link in the
  Blender world (z up, floor z = 0), ``link_names`` (L,), ``link_pos`` (N, L, 3) m, and the
  report arrays ``targets_m`` / ``keypoints_m`` (N, 14, 3), ``keypoint_names``,
  ``tracking_error_m``, ``min_link_distance_m``, ``limit_margin``, ``velocity_use`` (N,),
  ``stance`` (N, 2);
- ``robot_motion.csv``: one row per frame, header ``time_s, root_x, root_y, root_z, root_qw,
  root_qx, root_qy, root_qz`` then the joint names;
- ``report.json``: :meth:`RobotRetargetResult.report` plus the input names.

Every file is written to ``NAME.part`` first and renamed only when all are complete, so an
error leaves ``DIR`` as it was. ``depth-mocap retarget`` then writes ``robot.blend`` (the robot armature
with its meshes and the motion baked, :func:`addon.robot.write_robot_blend`) when Blender's module is there.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..atomic import staged_files
from ..errors import MocapError
from ..keypoints import KEYPOINT_NAMES

__all__ = ["ROBOT_OUTPUTS", "ROBOT_MOTION_FORMAT_ID", "write_robot_outputs", "read_robot_motion"]

ROBOT_OUTPUTS = ("robot_motion.npz", "robot_motion.csv", "report.json")
ROBOT_MOTION_FORMAT_ID = "depth_mocap.robot_motion/1"


def _arrays(result) -> dict:
    return {
        "format": np.array(ROBOT_MOTION_FORMAT_ID), "robot": np.array(result.robot),
        "fps": np.array(float(result.fps)),
        "joint_names": np.array(result.joint_names, dtype=str), "joint_pos_rad": result.q,
        "root_pos": result.root_pos, "root_quat_wxyz": result.root_quat_wxyz,
        "link_names": np.array(result.link_names, dtype=str), "link_pos": result.link_pos,
        "keypoint_names": np.array(KEYPOINT_NAMES, dtype=str), "targets_m": result.targets_m,
        "keypoints_m": result.keypoints_m, "tracking_error_m": result.tracking_error_m,
        "min_link_distance_m": result.min_link_distance_m, "limit_margin": result.limit_margin,
        "velocity_use": result.velocity_use, "stance": result.stance,
    }


def _write_csv(path: Path, result) -> None:
    header = ["time_s", "root_x", "root_y", "root_z", "root_qw", "root_qx", "root_qy", "root_qz", *result.joint_names]
    if any("," in h or '"' in h for h in header):
        raise MocapError("a joint name holds a comma or a quote, which the CSV header cannot carry; rename the joint")
    data = np.column_stack([result.times_s, result.root_pos, result.root_quat_wxyz, result.q])
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(header) + "\n")
        np.savetxt(fh, data, delimiter=",", fmt="%.7g")


def write_robot_outputs(result, out_dir: str | os.PathLike, overwrite: bool = False, extra: dict | None = None) -> list[Path]:
    """Write the three output files of ``result`` (a RobotRetargetResult) into ``out_dir``: all or none."""
    out = Path(out_dir)
    existing = [out / n for n in ROBOT_OUTPUTS if (out / n).exists()]
    if existing and not overwrite:
        raise MocapError(f"{existing[0]} exists; pass overwrite=True (or choose another output folder)",
                         setting="overwrite")
    if out.exists() and not out.is_dir():
        raise MocapError(f"{out} is a file, not a folder; choose another output folder (out_dir)",
                         setting="out_dir")
    out.mkdir(parents=True, exist_ok=True)
    with staged_files() as parts:
        p = out / "robot_motion.npz.part"
        with open(p, "wb") as fh:
            np.savez(fh, **_arrays(result))
        parts.append((p, out / "robot_motion.npz"))
        p = out / "robot_motion.csv.part"
        _write_csv(p, result)
        parts.append((p, out / "robot_motion.csv"))
        p = out / "report.json.part"
        rep = {**result.report(), **(extra or {})}
        p.write_text(json.dumps(rep, indent=2, default=_json_default) + "\n", encoding="utf-8")
        parts.append((p, out / "report.json"))
    return [final for _, final in parts]


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def read_robot_motion(path: str | os.PathLike) -> dict:
    """The arrays of a ``robot_motion.npz`` (checks the format)."""
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as exc:
        raise MocapError(f"{p} cannot be read ({exc}); retarget again") from None
    if str(a.get("format", "")) != ROBOT_MOTION_FORMAT_ID:
        raise MocapError(f"{p} is not a {ROBOT_MOTION_FORMAT_ID} file")
    return a
