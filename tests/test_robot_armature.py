"""core.robot.armature: the robot's skeleton (bones, rest = zero pose), bone channels from robot motion
arrays (round trip through the skeleton's FK against the model's FK), primitive meshes, bad input."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from depth_mocap.core.anim.skeleton import pose_matrices
from depth_mocap.core.errors import ConfigError
from depth_mocap.core.robot import Geometry, example_robot_data_dir, example_robot_path, load_mjcf, load_urdf
from depth_mocap.core.robot.armature import (RobotMotion, geometry_mesh_arrays, link_frames, robot_animation,
                                             robot_skeleton)

ROBOTS = Path(__file__).resolve().parents[1] / "rigs" / "robots"
needs_erd = pytest.mark.skipif(example_robot_data_dir() is None, reason="example-robot-data is not installed")


def _load(spec):
    if spec == "asimo_urdf":
        return load_urdf(ROBOTS / "asimo_like.urdf")
    if spec == "asimo_mjcf":
        return load_mjcf(ROBOTS / "asimo_like.xml")
    return load_urdf(example_robot_path(spec))


SPECS = ["asimo_urdf", "asimo_mjcf", pytest.param("g1_description/urdf/g1_29dof_rev_1_0.urdf", marks=needs_erd),
         pytest.param("talos_data/robots/talos_full_v2.urdf", marks=needs_erd)]   # Talos full: mimic fingers


def _motion(model, n=7, seed=0):
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.lower), model.lower, -3.0)
    hi = np.where(np.isfinite(model.upper), model.upper, 3.0)
    return RobotMotion(30.0, model.joint_names, rng.uniform(lo, hi, (n, model.n_joints)),
                       rng.normal(size=(n, 3)), rng.normal(size=(n, 4)))


@pytest.mark.parametrize("spec", SPECS)
def test_skeleton_rest_is_the_zero_pose(spec):
    model = _load(spec)
    rs = robot_skeleton(model)
    sk = rs.skeleton
    moving = {model.root_link} | {j.child for j in model.joints if j.type != "fixed"}
    assert set(sk.names) == moving and len(sk) == len(moving) and sk.names[0] == model.root_link
    T0 = model.fk(np.zeros(model.n_joints))[0]
    np.testing.assert_allclose(sk.heads_m, T0[[model.link_index[n] for n in sk.names], :3, 3], atol=1e-12)
    # every link's zero-pose frame is reproduced by its bone's rest and the constant T_bone_link
    for k, lk in enumerate(model.link_names):
        np.testing.assert_allclose(sk.rest_matrix[rs.link_bone[lk]] @ rs.T_bone_link[k], T0[k], atol=1e-12)
    # the bone's y axis is its joint's axis (in the world at the zero pose)
    for b, n in enumerate(sk.names[1:], start=1):
        j = model.parent_joint(n)
        a_world = T0[model.link_index[j.parent]][:3, :3] @ j.T_parent_joint[:3, :3] @ j.axis
        np.testing.assert_allclose(sk.rest_matrix[b, :3, 1], a_world, atol=1e-12)
    assert np.all(sk.length_m > 0)


@pytest.mark.parametrize("spec", SPECS)
def test_animation_reproduces_model_fk(spec):
    model = _load(spec)
    rs = robot_skeleton(model)
    motion = _motion(model)
    anim = robot_animation(rs, model, motion)
    assert anim.quat_wxyz.shape == (len(motion), len(rs), 4) and anim.fps == 30.0
    P = pose_matrices(anim)
    T = link_frames(model, motion)
    want = T[:, [model.link_index[n] for n in rs.bone_links]] @ rs.T_link_bone
    err = np.abs(P - want).max()
    print(f"{model.name}: worst pose error through the skeleton {err:.1e}")
    assert err < 1e-9
    # the root link follows the motion's root pose exactly
    np.testing.assert_allclose(T[:, model.link_index[model.root_link], :3, 3], motion.root_pos, atol=1e-12)


def test_hinge_basis_is_a_turn_about_the_bone_y_axis():
    model = _load("asimo_urdf")
    rs = robot_skeleton(model)
    motion = _motion(model, seed=3)
    anim = robot_animation(rs, model, motion)
    q = motion.q_for(model)
    for j, jn in enumerate(model.joint_names):
        b = rs.skeleton.index(model.joint(jn).child)
        w, x, y, z = np.moveaxis(anim.quat_wxyz[:, b], -1, 0)
        s = np.sign(w)
        np.testing.assert_allclose(2 * np.arctan2(s * y, s * w), q[:, j], atol=1e-9)
        assert np.abs(x).max() < 1e-12 and np.abs(z).max() < 1e-12
        assert np.abs(anim.location_m[:, b]).max() < 1e-12


def test_motion_reorders_by_name_and_lists_unknown_joints():
    model = _load("asimo_urdf")
    m = _motion(model)
    perm = np.random.default_rng(1).permutation(model.n_joints)
    shuffled = RobotMotion(m.fps, np.array(m.joint_names)[perm], m.joint_pos_rad[:, perm], m.root_pos, m.root_quat_wxyz)
    np.testing.assert_array_equal(shuffled.q_for(model), m.joint_pos_rad)
    names = list(m.joint_names)
    names[2] = "elbow_of_another_robot"
    with pytest.raises(ConfigError, match=rf"elbow_of_another_robot.*missing from the motion: {m.joint_names[2]}"):
        RobotMotion(m.fps, names, m.joint_pos_rad, m.root_pos, m.root_quat_wxyz).q_for(model)
    short = RobotMotion(m.fps, m.joint_names[:-1], m.joint_pos_rad[:, :-1], m.root_pos, m.root_quat_wxyz)
    with pytest.raises(ConfigError, match=m.joint_names[-1]):
        robot_animation(robot_skeleton(model), model, short)


def test_motion_rejects_malformed_arrays():
    model = _load("asimo_urdf")
    m = _motion(model, n=4)
    J = model.n_joints
    bad_q = m.joint_pos_rad.copy()
    bad_q[1, 2] = np.nan
    with pytest.raises(ConfigError, match="NaN"):
        RobotMotion(30.0, m.joint_names, bad_q, m.root_pos, m.root_quat_wxyz)
    with pytest.raises(ConfigError, match=r"\(N, J\)"):
        RobotMotion(30.0, m.joint_names, m.joint_pos_rad[:, : J - 1], m.root_pos, m.root_quat_wxyz)
    with pytest.raises(ConfigError, match="zero-length"):
        RobotMotion(30.0, m.joint_names, m.joint_pos_rad, m.root_pos, np.zeros((4, 4)))
    with pytest.raises(ConfigError, match="fps"):
        RobotMotion(0.0, m.joint_names, m.joint_pos_rad, m.root_pos, m.root_quat_wxyz)
    with pytest.raises(ConfigError, match="root_quat_wxyz"):
        RobotMotion.from_arrays({"fps": 30.0, "joint_names": np.array(m.joint_names), "joint_pos_rad": m.joint_pos_rad,
                                 "root_pos": m.root_pos})
    # quaternions are normalised
    np.testing.assert_allclose(np.linalg.norm(m.root_quat_wxyz, axis=1), 1.0, atol=1e-12)


def test_primitive_meshes_are_closed_and_sized():
    import trimesh

    I4 = np.eye(4)
    v, f = geometry_mesh_arrays(Geometry("box", (0.1, 0.2, 0.3), I4))
    t = trimesh.Trimesh(v, f, process=False)
    assert t.is_watertight and t.is_winding_consistent and t.volume == pytest.approx(0.006, rel=1e-12)
    np.testing.assert_allclose(np.ptp(v, axis=0), (0.1, 0.2, 0.3))
    n = 24
    v, f = geometry_mesh_arrays(Geometry("cylinder", (0.05, 0.4), I4), segments=n)
    t = trimesh.Trimesh(v, f, process=False)
    prism = 0.5 * n * 0.05 ** 2 * np.sin(2 * np.pi / n) * 0.4       # the inscribed n-gon prism, exactly
    assert t.is_watertight and t.volume == pytest.approx(prism, rel=1e-9)
    for r, length in ((0.1, 0.0), (0.04, 0.3)):
        kind, size = ("sphere", (r,)) if length == 0 else ("capsule", (r, length))
        v, f = geometry_mesh_arrays(Geometry(kind, size, I4), segments=n)
        t = trimesh.Trimesh(v, f, process=False)
        # every vertex at distance r from the capsule's core segment (z in [-length/2, length/2])
        zc = np.clip(v[:, 2], -length / 2, length / 2)
        np.testing.assert_allclose(np.linalg.norm(v - np.column_stack([0 * zc, 0 * zc, zc]), axis=1), r, atol=1e-12)
        exact = 4 / 3 * np.pi * r ** 3 + np.pi * r ** 2 * length
        assert t.is_watertight and t.is_winding_consistent and 0.97 * exact < t.volume < exact


@needs_erd
def test_mesh_files_merge_repeated_vertices():
    model = _load("g1_description/urdf/g1_29dof_rev_1_0.urdf")
    g = model.link("pelvis").visuals[0]
    raw_v, raw_f = g.mesh_arrays()
    v, f = geometry_mesh_arrays(g)
    assert len(v) == len(np.unique(raw_v, axis=0)) < len(raw_v)
    assert f.min() >= 0 and f.max() < len(v) and np.all((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]))
    # the merged triangles are the file's triangles less the ones without area: the same surface area
    assert len(f) <= len(raw_f)
    areas = 0.5 * np.linalg.norm(np.cross(raw_v[raw_f[:, 1]] - raw_v[raw_f[:, 0]], raw_v[raw_f[:, 2]] - raw_v[raw_f[:, 0]]), axis=1)
    merged = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    assert merged.sum() == pytest.approx(areas.sum(), rel=1e-9)
