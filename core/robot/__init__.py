"""Robot models (thesis Ch. 7, App. A): URDF / MJCF import, kinematics, collision geometry, key-point mapping.

Blender-free. A :class:`RobotModel` comes from :func:`load_urdf` or :func:`load_mjcf`;
:class:`RobotCollision` builds python-fcl objects for its links; :func:`load_correspondence`
maps the 14 human key-points to robot links.
"""
from .collision import DistanceReport, ExcludedPair, RobotCollision
from .correspondence import Correspondence, automatic_correspondence, load_correspondence
from .mjcf import load_mjcf
from .model import GEOMETRY_KINDS, JOINT_TYPES, Geometry, Joint, Link, Mimic, RobotModel
from .urdf import example_robot_data_dir, example_robot_path, load_urdf, load_xacro, resolve_mesh_uri

__all__ = [
    "GEOMETRY_KINDS", "JOINT_TYPES", "Geometry", "Joint", "Link", "Mimic", "RobotModel",
    "load_urdf", "load_xacro", "load_mjcf", "resolve_mesh_uri", "example_robot_data_dir", "example_robot_path",
    "RobotCollision", "ExcludedPair", "DistanceReport",
    "Correspondence", "load_correspondence", "automatic_correspondence",
]
