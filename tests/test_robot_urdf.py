"""URDF loading (core.robot.urdf): G1 and Talos from example-robot-data, package:// paths, limits, bad input."""
from __future__ import annotations

import math
import re
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest

from depth_mocap.core.errors import MocapError, RobotModelError
from depth_mocap.core.robot import example_robot_data_dir, example_robot_path, load_urdf, resolve_mesh_uri

G1 = "g1_description/urdf/g1_29dof_rev_1_0.urdf"
TALOS = "talos_data/robots/talos_reduced.urdf"
TALOS_FULL = "talos_data/robots/talos_full_v2.urdf"

pytestmark = pytest.mark.skipif(example_robot_data_dir() is None, reason="example-robot-data is not installed")


@pytest.fixture(scope="module")
def g1():
    return load_urdf(example_robot_path(G1))


@pytest.fixture(scope="module")
def talos():
    return load_urdf(example_robot_path(TALOS))


def _file_limits(path):
    """Joint limits read from the file text with a regex, independently of the loader."""
    text = path.read_text()
    out = {}
    for m in re.finditer(r'<joint name="([^"]+)" type="(revolute|prismatic)">(.*?)</joint>', text, re.S):
        lim = re.search(r'<limit ([^>]*)/>', m.group(3))
        attrs = dict(re.findall(r'(\w+)="([^"]*)"', lim.group(1)))
        out[m.group(1)] = {k: float(v) for k, v in attrs.items()}
    return out


def test_g1_structure_and_meshes(g1):
    assert g1.name == "g1_29dof_rev_1_0" and g1.n_joints == 29 and g1.floating_base
    assert g1.root_link == "pelvis" and g1.joint_names[0] == "left_hip_pitch_joint"
    meshes = [g for lk in g1.links for g in lk.visuals + lk.collisions if g.kind == "mesh"]
    assert len(meshes) > 50
    for g in meshes:
        assert g.mesh_path.endswith(".STL")
    v, f = g1.link("pelvis").visuals[0].mesh_arrays()
    assert v.shape[1] == 3 and f.shape[1] == 3 and len(f) > 100
    assert g1.link("pelvis").visuals[0].rgba == (0.2, 0.2, 0.2, 1.0)       # material "dark" by name


def test_g1_limits_match_file_text(g1):
    lim = _file_limits(example_robot_path(G1))
    assert set(lim) == set(g1.joint_names)
    for i, n in enumerate(g1.joint_names):
        assert g1.lower[i] == lim[n]["lower"] and g1.upper[i] == lim[n]["upper"]
        assert g1.velocity_limit[i] == lim[n]["velocity"] and g1.effort_limit[i] == lim[n]["effort"]
    k = g1.joint_index["left_knee_joint"]
    assert (g1.lower[k], g1.upper[k]) == (-0.087267, 2.8798)


def test_talos_limits_and_mimic():
    talos = load_urdf(example_robot_path(TALOS))
    lim = _file_limits(example_robot_path(TALOS))
    for i, n in enumerate(talos.joint_names):
        assert (talos.lower[i], talos.upper[i], talos.velocity_limit[i]) == \
            (lim[n]["lower"], lim[n]["upper"], lim[n]["velocity"])
    assert talos.n_joints == 32
    k = talos.joint_index["arm_left_1_joint"]
    assert math.isclose(talos.lower[k], -1.57079632679) and talos.velocity_limit[k] == 2.7
    # the full model's gripper fingers mimic gripper_*_joint: not actuated, but they move with it
    full = load_urdf(example_robot_path(TALOS_FULL))
    mimics = [j for j in full.joints if j.mimic is not None]
    assert len(mimics) == 12 and full.n_joints == 32
    assert all(j.name not in full.joint_names for j in mimics)
    g = full.joint_index["gripper_left_joint"]
    tip = full.link_index["gripper_left_fingertip_1_link"]
    q = full.neutral_q()
    q1 = q.copy()
    q1[g] = -0.5
    assert np.linalg.norm(full.fk(q1)[0, tip, :3, 3] - full.fk(q)[0, tip, :3, 3]) > 1e-3


@pytest.mark.parametrize("rel,sole_links,height", [
    (G1, ("left_ankle_roll_link", "right_ankle_roll_link"), (1.1, 1.45)),
    (TALOS, ("left_sole_link", "right_sole_link"), (1.5, 1.9)),
])
def test_zero_pose_heights_and_symmetry(rel, sole_links, height):
    m = load_urdf(example_robot_path(rel))
    P = m.link_positions(m.neutral_q())[0]
    li = m.link_index
    feet = P[[li[sole_links[0]], li[sole_links[1]]]]
    assert abs(feet[0, 2] - feet[1, 2]) < 1e-9 and feet[0, 1] > 0.05 and feet[1, 1] < -0.05
    top = max(P[:, 2].max(), max(
        (m.fk(m.neutral_q())[0, li[lk.name]] @ np.r_[g.T_link_geom[:3, 3], 1.0])[2]
        for lk in m.links for g in lk.visuals))
    assert height[0] < top - feet[0, 2] < height[1], f"robot height {top - feet[0, 2]:.3f} m"
    # mirror symmetry: every left_* link has a right_* twin at mirrored y (Talos' two grippers
    # are the same part turned over, not mirrored, so their fingers are not)
    n_pairs = 0
    for name in m.link_names:
        twin = name.replace("left", "right")
        if "left" in name and twin in li and "gripper" not in name:
            a, b = P[li[name]], P[li[twin]]
            assert np.allclose(a * [1, -1, 1], b, atol=2e-3), (name, a, b)
            n_pairs += 1
    assert n_pairs >= 10


def test_package_uri_resolution(tmp_path):
    robots = example_robot_data_dir()
    src = robots / "g1_description" / "meshes" / "pelvis.STL"
    # 1. ancestor named like the package
    pkg = tmp_path / "my_robot" / "urdf"
    pkg.mkdir(parents=True)
    (tmp_path / "my_robot" / "meshes").mkdir()
    shutil.copy(src, tmp_path / "my_robot" / "meshes" / "body.stl")
    assert resolve_mesh_uri("package://my_robot/meshes/body.stl", pkg) == str(tmp_path / "my_robot" / "meshes" / "body.stl")
    # 2. package_dirs, 3. example-robot-data (also the 'package:///' spelling of talos_full_v2)
    other = tmp_path / "elsewhere"
    other.mkdir()
    assert resolve_mesh_uri("package://my_robot/meshes/body.stl", other, [tmp_path]).endswith("body.stl")
    assert resolve_mesh_uri("package://g1_description/meshes/pelvis.STL", other) == str(src)
    assert resolve_mesh_uri("package:///example-robot-data/robots/g1_description/meshes/pelvis.STL", other) == str(src)
    with pytest.raises(RobotModelError, match="no_such_pkg.*searched"):
        resolve_mesh_uri("package://no_such_pkg/meshes/x.stl", other)


def _write(tmp_path, body, name="r.urdf"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(body))
    return p


def test_missing_mesh_is_a_clear_error_or_left_out(tmp_path):
    p = _write(tmp_path, """\
        <robot name="r"><link name="base"><visual><geometry>
          <mesh filename="package://my_robot/meshes/missing.stl"/></geometry></visual></link></robot>""")
    (tmp_path / "my_robot").mkdir()
    with pytest.raises(RobotModelError, match=r"missing\.stl.*not found.*searched:.*my_robot"):
        load_urdf(p, missing_meshes="error")
    p2 = _write(tmp_path, """\
        <robot name="r"><link name="base"><collision><geometry>
          <mesh filename="meshes/gone.stl"/></geometry></collision>
          <collision><geometry><box size="0.1 0.2 0.3"/></geometry></collision></link></robot>""", "r2.urdf")
    with pytest.raises(RobotModelError, match=r"gone\.stl"):
        load_urdf(p2, missing_meshes="error")
    m = load_urdf(p2)                         # the default: left out, the link keeps its box
    assert [g.kind for g in m.link("base").collisions] == ["box"]
    assert len(m.notices) == 1 and "meshes/gone.stl" in m.notices[0]


def test_package_found_by_its_package_xml(tmp_path):
    """package://NAME resolves to the folder whose package.xml declares NAME, whatever the folder is called."""
    import trimesh
    pkg = tmp_path / "ws" / "src" / "robot_description_ros2"      # another package of the workspace
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "package.xml").write_text("<package format='3'><name>my_robot_description</name></package>")
    trimesh.creation.box((0.1, 0.1, 0.1)).export(pkg / "meshes" / "b.stl")
    (tmp_path / "ws" / "src" / "my_bringup" / "urdf").mkdir(parents=True)
    p = _write(tmp_path / "ws" / "src" / "my_bringup" / "urdf", """\
        <robot name="r"><link name="base"><collision><geometry>
          <mesh filename="package://my_robot_description/meshes/b.stl"/></geometry></collision></link></robot>""")
    m = load_urdf(p, missing_meshes="error")
    assert Path(m.link("base").collisions[0].mesh_path) == (pkg / "meshes" / "b.stl").resolve()


@pytest.mark.parametrize("body,match", [
    ("<robot name='r'><link name='a'></robot>", r"not well-formed XML \(line 1"),
    ("<sdf/>", "not <robot>"),
    ("<robot name='r'><link name='a'/><link name='b'/><joint name='j' type='ball'><parent link='a'/>"
     "<child link='b'/></joint></robot>", "unknown type 'ball'"),
    ("<robot name='r'><link name='a'/><link name='b'/><joint name='j' type='planar'><parent link='a'/>"
     "<child link='b'/></joint></robot>", "planar"),
    ("<robot name='r'><link name='a'/><link name='b'/><joint name='j' type='revolute'><parent link='a'/>"
     "<child link='c'/><limit lower='0' upper='1' velocity='1' effort='1'/></joint></robot>", "unknown link 'c'"),
    ("<robot name='r'><link name='a'/><link name='b'/><joint name='j' type='revolute'><parent link='a'/>"
     "<child link='b'/><axis xyz='0 0'/></joint></robot>", "axis"),
    ("<robot name='r'><link name='a'/><link name='b'/><joint name='j' type='revolute'><parent link='a'/>"
     "<child link='b'/><limit lower='1' upper='0' velocity='1' effort='1'/></joint></robot>", "lower limit"),
    ("<robot name='r'><link name='a'/><link name='b'/></robot>", "one tree"),
    ("<robot name='r'><link name='a'><visual><geometry><cone/></geometry></visual></link></robot>", "unknown geometry"),
])
def test_bad_urdf_is_a_clear_error(tmp_path, body, match):
    with pytest.raises(RobotModelError, match=match) as ei:
        load_urdf(_write(tmp_path, body))
    assert isinstance(ei.value, MocapError)


def test_primitives_capsule_and_fixed_world(tmp_path):
    p = _write(tmp_path, """\
        <robot name="arm">
          <link name="world"/>
          <link name="base"><collision><origin xyz="0 0 0.1" rpy="0 0 1.5707963267948966"/>
            <geometry><box size="0.1 0.2 0.3"/></geometry></collision></link>
          <link name="upper"><collision><geometry><capsule radius="0.05" length="0.3"/></geometry></collision>
            <visual><geometry><cylinder radius="0.04" length="0.2"/></geometry></visual></link>
          <joint name="mount" type="fixed"><parent link="world"/><child link="base"/></joint>
          <joint name="slide" type="prismatic"><parent link="base"/><child link="upper"/>
            <origin xyz="0 0 0.5"/><axis xyz="0 0 2"/><limit lower="-0.1" upper="0.2" velocity="0.5" effort="30"/></joint>
          <joint name="spin" type="continuous"><parent link="upper"/><child link="tip"/></joint>
          <link name="tip"><visual><geometry><sphere radius="0.02"/></geometry></visual></link>
        </robot>""")
    m = load_urdf(p)
    assert not m.floating_base and m.root_link == "world" and m.joint_names == ("slide", "spin")
    assert m.lower[1] == -math.inf and m.upper[1] == math.inf and m.velocity_limit[1] == math.inf
    g = m.link("base").collisions[0]
    assert g.kind == "box" and g.size == (0.1, 0.2, 0.3)
    assert np.allclose(g.T_link_geom[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    assert m.link("upper").collisions[0].size == (0.05, 0.3)
    assert np.allclose(m.joint("slide").axis, [0, 0, 1])                     # normalised
    P = m.link_positions([0.15, 0.3])[0]
    assert np.allclose(P[m.link_index["upper"]], [0, 0, 0.65])


def test_xacro_with_find_and_include_without_ros(tmp_path):
    """A xacro package as ROS packages lay it out: $(find pkg) resolves to the folder whose package.xml
    names pkg (not the folder's own name), <xacro:include> and macros expand, package:// meshes load."""
    import trimesh

    from depth_mocap.core.robot import load_xacro
    pkg = tmp_path / "ws" / "src" / "arm_description_pkg"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "meshes").mkdir()
    (pkg / "package.xml").write_text("<package format='3'><name>arm_description</name></package>")
    trimesh.creation.box((0.05, 0.05, 0.3)).export(pkg / "meshes" / "link.stl")
    (pkg / "urdf" / "parts.xacro").write_text(textwrap.dedent("""\
        <robot xmlns:xacro="http://www.ros.org/wiki/xacro">
          <xacro:macro name="segment" params="name parent z">
            <link name="${name}"><collision><geometry>
              <mesh filename="package://arm_description/meshes/link.stl"/></geometry></collision></link>
            <joint name="${name}_joint" type="revolute"><parent link="${parent}"/><child link="${name}"/>
              <origin xyz="0 0 ${z}"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" velocity="2" effort="3"/></joint>
          </xacro:macro>
        </robot>"""))
    (pkg / "urdf" / "arm.urdf.xacro").write_text(textwrap.dedent("""\
        <robot name="arm" xmlns:xacro="http://www.ros.org/wiki/xacro">
          <xacro:include filename="$(find arm_description)/urdf/parts.xacro"/>
          <xacro:property name="L" value="0.3"/>
          <link name="base"/>
          <xacro:segment name="upper" parent="base" z="0.1"/>
          <xacro:segment name="lower" parent="upper" z="${L}"/>
        </robot>"""))
    m = load_xacro(pkg / "urdf" / "arm.urdf.xacro", missing_meshes="error")
    assert m.name == "arm" and m.joint_names == ("upper_joint", "lower_joint")
    assert np.allclose(m.joint("lower_joint").T_parent_joint[:3, 3], [0, 0, 0.3])
    assert Path(m.link("lower").collisions[0].mesh_path) == (pkg / "meshes" / "link.stl").resolve()
    from depth_mocap.core.robot.named import load_robot
    assert load_robot(str(pkg / "urdf" / "arm.urdf.xacro")).joint_names == m.joint_names
    (pkg / "urdf" / "bad.urdf.xacro").write_text(
        '<robot name="b" xmlns:xacro="http://www.ros.org/wiki/xacro">'
        '<xacro:include filename="$(find no_such_pkg)/x.xacro"/></robot>')
    with pytest.raises(RobotModelError, match="no_such_pkg.*package.xml"):
        load_xacro(pkg / "urdf" / "bad.urdf.xacro")
