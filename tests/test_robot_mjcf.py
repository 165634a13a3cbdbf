"""MJCF loading (core.robot.mjcf): the ASIMO-like rig in both formats agrees; orientations, classes, errors."""
from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from depth_mocap.core.errors import RobotModelError
from depth_mocap.core.robot import load_mjcf, load_urdf
from depth_mocap.core.robot.model import transform_from_xyz_rpy

RIGS = Path(__file__).resolve().parents[1] / "rigs" / "robots"


@pytest.fixture(scope="module")
def pair():
    return load_urdf(RIGS / "asimo_like.urdf"), load_mjcf(RIGS / "asimo_like.xml")


def test_asimo_like_is_a_plausible_humanoid(pair):
    u, _ = pair
    assert 26 <= u.n_joints <= 30 and u.floating_base
    assert np.all(np.isfinite(u.velocity_limit)) and np.all(u.velocity_limit > 0)
    assert np.all(u.lower < u.upper) and np.all((u.lower <= 0) & (u.upper >= 0))
    B = np.eye(4)
    B[2, 3] = 0.67
    T = u.fk(u.neutral_q(), B)[0]
    sole = min((T[u.link_index[lk.name]] @ np.r_[g.T_link_geom[:3, 3] - [0, 0, g.size[2] / 2], 1])[2]
               for lk in u.links for g in lk.collisions if g.kind == "box" and "foot" in lk.name)
    head = u.link("head").collisions[0]
    top = (T[u.link_index["head"]] @ np.r_[head.T_link_geom[:3, 3], 1])[2] + head.size[0]
    assert abs(sole) < 1e-9 and 1.2 < top < 1.4, (sole, top)


def test_urdf_and_mjcf_agree(pair):
    u, m = pair
    assert u.joint_names == m.joint_names and u.link_names == m.link_names
    assert np.allclose(u.lower, m.lower, atol=1e-8) and np.allclose(u.upper, m.upper, atol=1e-8)
    assert np.array_equal(u.velocity_limit, m.velocity_limit) and np.array_equal(u.effort_limit, m.effort_limit)
    assert np.allclose(m.T_world_base_default[:3, 3], [0, 0, 0.67])
    rng = np.random.default_rng(0)
    q = rng.uniform(u.lower, u.upper, (50, u.n_joints))
    B = np.eye(4)
    assert np.abs(u.fk(q, B) - m.fk(q, B)).max() < 1e-12
    for lu, lm in zip(u.links, m.links):
        assert len(lu.collisions) == len(lm.collisions) and len(lu.visuals) == len(lm.visuals)
        for gu, gm in zip(lu.collisions + lu.visuals, lm.collisions + lm.visuals):
            assert gu.kind == gm.kind and np.allclose(gu.size, gm.size)
            assert _same_placement(gu, gm), lu.name
        for gu, gm in zip(lu.visuals, lm.visuals):
            assert np.allclose(gu.rgba, gm.rgba)


def _same_placement(a, b) -> bool:
    """The same shape in the same place: capsules and cylinders are symmetric about their middle,
    so MuJoCo's compiler may turn a ``fromto`` one end for end (z axis flipped about x)."""
    Ta, Tb = a.T_link_geom, b.T_link_geom
    if np.allclose(Ta, Tb, atol=1e-9):
        return True
    return (a.kind in ("capsule", "cylinder") and np.allclose(Ta[:3, 3], Tb[:3, 3], atol=1e-9)
            and np.allclose(np.abs(Ta[:3, :3].T @ Tb[:3, :3]), np.eye(3), atol=1e-9))


def _write(tmp_path, body, name="m.xml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(body))
    return p


def test_orientations_defaults_and_offset_hinges(tmp_path):
    p = _write(tmp_path, """\
        <mujoco model="t">
          <compiler angle="radian" eulerseq="zyx"/>
          <default>
            <geom contype="0" conaffinity="0"/>
            <default class="coll"><geom contype="1" group="3" type="capsule"/>
              <default class="coll_big"><geom size="0.2 0.1"/></default></default>
            <joint range="-1 1" actuatorfrcrange="-7 7"/>
          </default>
          <worldbody>
            <geom type="plane" size="1 1 1"/>
            <body name="a" pos="1 2 3" quat="0.5 0.5 0.5 0.5">
              <geom type="box" size="0.1 0.2 0.3"/>
              <body name="b" euler="0.3 -0.2 0.1" childclass="coll">
                <joint name="j1" pos="0.1 0 0" axis="0 1 0"/>
                <joint name="j2" type="slide" axis="1 0 0" range="0 0.5"/>
                <geom class="coll_big" axisangle="1 0 0 0.5"/>
                <body name="c" axisangle="0 0 1 1.2" pos="0 0 0.4">
                  <joint name="j3" limited="false"/>
                  <geom fromto="0 0 0 0.3 0 0" size="0.05"/>
                </body>
              </body>
            </body>
          </worldbody>
        </mujoco>""")
    m = load_mjcf(p)
    assert not m.floating_base and m.root_link == "world"
    assert m.joint_names == ("j1", "j2", "j3")
    assert m.joint("j3").type == "continuous" and m.joint("j2").type == "prismatic"
    assert (m.lower[0], m.upper[0], m.effort_limit[0]) == (-1.0, 1.0, 7.0)
    assert (m.lower[1], m.upper[1]) == (0.0, 0.5) and m.velocity_limit[0] == math.inf
    assert m.link("b/j1").virtual
    # quat (w x y z) = 120 deg about (1,1,1): x -> y, y -> z, z -> x
    Ta = m.fk(np.zeros(3))[0, m.link_index["a"]]
    assert np.allclose(Ta[:3, :3], [[0, 0, 1], [1, 0, 0], [0, 1, 0]]) and np.allclose(Ta[:3, 3], [1, 2, 3])
    # euler "zyx" with rotating axes: Rz(0.3) Ry(-0.2) Rx(0.1) == URDF rpy (0.1, -0.2, 0.3)
    Tb = m.fk(np.zeros(3))[0, m.link_index["b"]]
    assert np.allclose(Tb, Ta @ transform_from_xyz_rpy((0, 0, 0), (0.1, -0.2, 0.3)), atol=1e-12)
    # geom classes: nested class inheritance (type from "coll", size from "coll_big"); the world plane ignored
    g = m.link("b").collisions[0]
    assert g.kind == "capsule" and g.size == (0.2, 0.2)
    assert np.allclose(g.T_link_geom, transform_from_xyz_rpy((0, 0, 0), (0.5, 0, 0)), atol=1e-12)
    assert m.link("b").visuals == () and m.link("a").collisions == () and len(m.link("a").visuals) == 1
    gc = m.link("c").collisions[0]
    assert np.allclose(gc.T_link_geom[:3, 3], [0.15, 0, 0]) and np.allclose(np.abs(gc.T_link_geom[:3, 2]), [1, 0, 0])
    # the hinge at pos (0.1, 0, 0) of body b rotates b about that point
    q = np.array([0.7, 0.0, 0.0])
    Tb_q = m.fk(q)[0, m.link_index["b"]]
    anchor = Tb @ np.array([0.1, 0, 0, 1])
    assert np.allclose(Tb_q @ np.array([0.1, 0, 0, 1]), anchor)
    assert not np.allclose(Tb_q[:3, 3], Tb[:3, 3])
    # the slide moves b along its x axis after the hinge
    Tb_s = m.fk(np.array([0.0, 0.25, 0.0]))[0, m.link_index["b"]]
    assert np.allclose(Tb_s[:3, 3] - Tb[:3, 3], 0.25 * Tb[:3, 0])


def test_mesh_assets_and_meshdir(tmp_path):
    import trimesh
    (tmp_path / "assets").mkdir()
    trimesh.creation.box((0.2, 0.2, 0.2)).export(tmp_path / "assets" / "cube.stl")
    p = _write(tmp_path, """\
        <mujoco><compiler meshdir="assets"/>
          <asset><mesh name="cube" file="cube.stl" scale="2 1 1"/></asset>
          <worldbody><body name="base"><freejoint/><geom type="mesh" mesh="cube"/></body></worldbody>
        </mujoco>""")
    m = load_mjcf(p)
    g = m.link("base").collisions[0]
    assert m.floating_base and g.kind == "mesh" and g.size == (2.0, 1.0, 1.0)
    v, _ = g.mesh_arrays()
    assert np.allclose(v.max(axis=0), [0.2, 0.1, 0.1])


@pytest.mark.parametrize("body,match", [
    ("<mujoco><worldbody><body name='a'>", "not well-formed XML"),
    ("<robot/>", "not <mujoco>"),
    ("<mujoco><worldbody><body name='a'><joint type='screw'/></body></worldbody></mujoco>",
     "MuJoCo cannot read.*invalid keyword: 'screw'"),
    ("<mujoco><worldbody><body name='a'><geom type='mesh' mesh='nope'/></body></worldbody></mujoco>",
     "mesh 'nope' not found"),
    ("<mujoco><worldbody><body name='a'><geom class='nope' size='0.1'/></body></worldbody></mujoco>",
     "unknown default class name 'nope'"),
    ("<mujoco><worldbody><body name='a' quat='1 0 0 0' euler='0 0 1'/></worldbody></mujoco>",
     "multiple orientation specifiers"),
    ("<mujoco><include file='nothere.xml'/><worldbody/></mujoco>", "Error opening file 'nothere.xml'"),
    ("<mujoco><worldbody/></mujoco>", "holds no body"),
])
def test_bad_mjcf_is_a_clear_error(tmp_path, body, match):
    with pytest.raises(RobotModelError, match=match) as err:
        load_mjcf(_write(tmp_path, body))
    assert "\n" not in str(err.value)


def test_missing_mesh_files_fall_back_to_primitives(tmp_path):
    p = _write(tmp_path, """\
        <mujoco><asset><mesh name="m" file="missing.stl"/></asset>
          <worldbody><body name="a"><freejoint/><geom type="mesh" mesh="m"/><geom size="0.1"/></body></worldbody>
        </mujoco>""")
    m = load_mjcf(p)
    assert [g.kind for g in m.link("a").collisions] == ["sphere"]
    assert len(m.notices) == 1 and "missing.stl" in m.notices[0]
    with pytest.raises(RobotModelError, match=r"missing.*missing\.stl.*meshdir"):
        load_mjcf(p, missing_meshes="error")


def test_compiled_by_mujoco_include_ball_joint_degrees_two_bodies(tmp_path):
    """What MuJoCo's own compiler reads: an <include>d default class, angles in degrees, a ball joint
    (three hinges x, y, z at its anchor), a hinge with a reference angle, and a second top-level
    body (ignored, named in a notice). Forward kinematics equal mj_kinematics."""
    import mujoco
    from scipy.spatial.transform import Rotation
    (tmp_path / "defaults.xml").write_text(textwrap.dedent("""\
        <mujoco><default><default class="limb"><joint range="-90 90" damping="1"/>
          <geom type="capsule" size="0.03" rgba="1 0 0 1"/></default></default></mujoco>"""))
    p = _write(tmp_path, """\
        <mujoco model="ball">
          <compiler angle="degree"/>
          <include file="defaults.xml"/>
          <worldbody>
            <body name="prop" pos="2 0 0"><geom type="box" size="0.1 0.1 0.1"/></body>
            <body name="base" pos="0 0 1"><freejoint/><geom type="sphere" size="0.1"/>
              <body name="upper" pos="0.1 0.2 0" euler="10 20 30" childclass="limb">
                <joint name="shoulder" type="ball" pos="0 0 0.02" range="0 120"/>
                <geom fromto="0 0 0 0 0 -0.3"/>
                <body name="lower" pos="0 0 -0.3">
                  <joint name="elbow" axis="0 1 0" ref="15" pos="0 0 0.01"/>
                  <geom fromto="0 0 0 0 0 -0.25"/>
                </body>
              </body>
            </body>
          </worldbody>
        </mujoco>""")
    m = load_mjcf(p)
    assert m.floating_base and m.root_link == "base"
    assert m.joint_names == ("shoulder_x", "shoulder_y", "shoulder_z", "elbow")
    assert any("prop" in n for n in m.notices)
    assert np.allclose([m.lower[3], m.upper[3]], np.radians([-90, 90]))
    mm = mujoco.MjModel.from_xml_path(str(p))
    d = mujoco.MjData(mm)
    rng = np.random.default_rng(3)
    B = np.eye(4)
    for _ in range(20):
        q = rng.uniform(-1.2, 1.2, 4)
        d.qpos[:] = mm.qpos0
        d.qpos[:7] = [0, 0, 0, 1, 0, 0, 0]
        ball = Rotation.from_matrix(Rotation.from_euler("XYZ", q[:3]).as_matrix()).as_quat()   # x y z w
        adr = mm.jnt_qposadr[mm.joint("shoulder").id]
        d.qpos[adr:adr + 4] = [ball[3], ball[0], ball[1], ball[2]]
        d.qpos[mm.jnt_qposadr[mm.joint("elbow").id]] = q[3]
        mujoco.mj_kinematics(mm, d)
        T = m.fk(q, B)[0]
        for name in ("upper", "lower"):
            b = mm.body(name).id
            assert np.allclose(T[m.link_index[name]][:3, 3], d.xpos[b], atol=1e-12), name
            assert np.allclose(T[m.link_index[name]][:3, :3], d.xmat[b].reshape(3, 3), atol=1e-12), name
