"""Real humanoid models as their makers or maintainers publish them, for the tests and the benchmark.

``REAL_ROBOTS``: id -> (path of the model file, maker / source). Four come with
``example-robot-data`` (dev requirements). The makers' own repositories (Unitree's unitree_mujoco
and unitree_ros, Booster's booster_assets, ROBOTIS-OP3-Common) are read from the shared data
folder, ``../shared/data/robots/<set>/`` (or ``$DEPTH_MOCAP_ROBOT_SETS/<set>/``), laid out as in
each repository (model files byte for byte, meshes decimated by ``tools/robot_sets.py``).
``available()`` lists those present here, ``MISSING`` says why the others are not.
"""
from __future__ import annotations

import os
from pathlib import Path

from depth_mocap.core.robot import example_robot_data_dir

VENDORED = Path(os.environ.get("DEPTH_MOCAP_ROBOT_SETS")
                or Path(__file__).resolve().parents[2] / "shared" / "data" / "robots")
_ERD = example_robot_data_dir()


def _erd(rel: str) -> Path | None:
    return None if _ERD is None else _ERD / rel


REAL_ROBOTS: dict[str, tuple[Path | None, str]] = {
    "unitree_g1_urdf": (_erd("g1_description/urdf/g1_29dof_rev_1_0.urdf"), "Unitree G1 29 DOF, example-robot-data"),
    "unitree_g1_mjcf": (VENDORED / "unitree_mujoco/unitree_robots/g1/g1_29dof.xml", "Unitree G1, unitree_mujoco"),
    "unitree_h1_mjcf": (VENDORED / "unitree_mujoco/unitree_robots/h1/h1.xml", "Unitree H1, unitree_mujoco"),
    "unitree_h1_urdf": (VENDORED / "unitree_ros/robots/h1_description/urdf/h1.urdf", "Unitree H1, unitree_ros"),
    "unitree_h1_2_mjcf": (VENDORED / "unitree_mujoco/unitree_robots/h1_2/h1_2_handless.xml", "Unitree H1-2, unitree_mujoco"),
    "unitree_h2_urdf": (VENDORED / "unitree_ros/robots/h2_description/H2.urdf", "Unitree H2, unitree_ros"),
    "booster_t1_urdf": (VENDORED / "booster_assets/robots/T1/T1_23dof.urdf", "Booster T1 23 DOF, booster_assets"),
    "booster_t1_mjcf": (VENDORED / "booster_assets/robots/T1/T1_23dof.xml", "Booster T1 23 DOF, booster_assets"),
    "pal_talos_urdf": (_erd("talos_data/robots/talos_reduced.urdf"), "PAL Talos, example-robot-data"),
    "aldebaran_romeo_urdf": (_erd("romeo_description/urdf/romeo.urdf"), "Aldebaran Romeo, example-robot-data"),
    "iit_icub_urdf": (_erd("icub_description/robots/icub.urdf"), "IIT iCub, example-robot-data"),
}

MISSING = {k: ("example-robot-data is not installed" if p is None else f"{p} is missing")
           for k, (p, _) in REAL_ROBOTS.items() if p is None or not p.is_file()}


def available() -> list[str]:
    return [k for k in REAL_ROBOTS if k not in MISSING]
