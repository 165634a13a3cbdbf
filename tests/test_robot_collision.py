"""RobotCollision (python-fcl): exclusions, rest poses collision-free, arms driven into the torso collide."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from depth_mocap.core.errors import RobotModelError
from depth_mocap.core.robot import RobotCollision, example_robot_data_dir, example_robot_path, load_urdf
from depth_mocap.core.robot.collision import _segment_distances

ASIMO = Path(__file__).resolve().parents[1] / "rigs" / "robots" / "asimo_like.urdf"
needs_erd = pytest.mark.skipif(example_robot_data_dir() is None, reason="example-robot-data is not installed")


def _pose(m, **joints):
    q = m.neutral_q()
    for k, v in joints.items():
        q[m.joint_index[k]] = v
    assert np.all((q >= m.lower) & (q <= m.upper))
    return q


def test_asimo_like_rest_pose_is_clear_and_arm_into_torso_collides():
    m = load_urdf(ASIMO)
    c = RobotCollision(m)
    reasons = {(e.a, e.b): e.reason for e in c.excluded}
    assert reasons[("left_shoulder_roll_link", "left_upper_arm")].startswith("adjacent")
    assert not any("rest pose" in r for r in reasons.values())   # the rig needs no rest-pose exclusions
    assert c.rest_collisions == () and c.rest_distances_m.min() >= 0.019
    assert ("left_hand", "left_thigh") in c.pairs or ("left_thigh", "left_hand") in c.pairs
    d0 = c.min_distances(m.fk(m.neutral_q()))[0]
    print(f"asimo_like: {c.n_pairs} pairs, zero-pose minimum distance {d0.min() * 1000:.1f} mm")
    assert d0.min() > 0.019
    # forearm across the chest: the hand goes into the torso
    q = _pose(m, left_elbow=-1.57, left_shoulder_yaw=-1.57)
    d = c.min_distances(m.fk(q))[0]
    k = c.pairs.index(("torso", "left_hand"))
    print(f"asimo_like: hand into torso {d[k] * 1000:.1f} mm")
    assert d[k] < -0.01


def test_primitive_distances_are_exact():
    m = load_urdf(ASIMO)
    c = RobotCollision(m)
    T = m.fk(m.neutral_q())
    k = c.pairs.index(("left_thigh", "right_thigh"))
    # parallel vertical capsules of radius 0.06, 0.17 apart (capsule pairs: fcl's closed form, exact;
    # its GJK, which the other shapes go through, is accurate to ~1e-5 m)
    assert abs(c.min_distances(T)[0, k] - (0.17 - 0.12)) < 1e-12
    r = c.query(T, points=True)
    assert np.allclose(np.linalg.norm(r.points_a[0, k] - r.points_b[0, k]), 0.05, atol=1e-12)


def test_cutoff_gives_lower_bounds_and_exact_near_pairs():
    m = load_urdf(ASIMO)
    c = RobotCollision(m)
    rng = np.random.default_rng(0)
    q = rng.uniform(m.lower, m.upper, (30, m.n_joints))
    T = m.fk(q)
    full = c.min_distances(T)
    r = c.query(T, cutoff_m=0.05)
    assert np.all(r.distances_m <= full + 1e-9)
    assert np.allclose(r.distances_m[r.exact], full[r.exact])
    assert np.all(r.exact[full < 0.05])                                # every near pair is exact
    assert np.allclose(r.min_distance_m, full.min(axis=1))
    assert 0 < r.exact.mean() < 1


def test_segment_distance_against_brute_force():
    rng = np.random.default_rng(1)
    a0, a1, b0, b1 = (rng.normal(size=(200, 3)) for _ in range(4))
    b1[:50] = b0[:50]                                                   # degenerate: points
    a1[25:75] = a0[25:75]
    d = _segment_distances(a0, a1, b0, b1)
    s = np.linspace(0, 1, 301)
    pa = a0[:, None] + s[None, :, None] * (a1 - a0)[:, None]
    pb = b0[:, None] + s[None, :, None] * (b1 - b0)[:, None]
    brute = np.linalg.norm(pa[:, :, None] - pb[:, None], axis=-1).min(axis=(1, 2))
    assert np.all(d <= brute + 1e-12) and np.all(brute - d < 2e-3)


@needs_erd
def test_g1_zero_pose_clear_and_arm_into_torso_collides():
    m = load_urdf(example_robot_path("g1_description/urdf/g1_29dof_rev_1_0.urdf"))
    c = RobotCollision(m)
    assert c.rest_collisions == () and len(c.links) == 30 and c.n_pairs > 300
    d0 = c.min_distances(m.fk(m.neutral_q()))[0]
    print(f"G1: {c.n_pairs} pairs, zero-pose minimum {d0.min() * 1000:.1f} mm at {c.pairs[int(np.argmin(d0))]}")
    assert d0.min() > 0.005
    q = _pose(m, left_shoulder_roll_joint=-1.2, left_elbow_joint=0.5)
    d = c.min_distances(m.fk(q))[0]
    k = c.pairs.index(("torso_link", "left_shoulder_yaw_link"))
    print(f"G1: upper arm into torso {d[k] * 1000:.1f} mm")
    assert d[k] < -0.05
    # the triangle-mesh mode agrees that the posture collides (BVH distance is 0 or below when touching)
    cm = RobotCollision(m, simplify="mesh")
    assert cm.min_distances(m.fk(q))[0].min() <= 0.0


@needs_erd
def test_talos_half_sitting_is_clear_but_zero_pose_is_not():
    m = load_urdf(example_robot_path("talos_data/robots/talos_reduced.urdf"))
    srdf = ET.parse(example_robot_path("talos_data/srdf/talos.srdf")).getroot()
    state = next(s for s in srdf.findall("group_state") if s.get("name") == "half_sitting")
    q = m.neutral_q()
    for j in state.findall("joint"):
        if j.get("name") in m.joint_index:
            q[m.joint_index[j.get("name")]] = float(j.get("value"))
    c = RobotCollision(m, rest_q=q)
    by_design = [e for e in c.excluded if "rest pose" in e.reason]
    print("Talos rest-pose exclusions:", [(e.a, e.b) for e in by_design])
    assert ("leg_left_1_link", "leg_left_3_link") in [(e.a, e.b) for e in by_design]
    assert c.rest_collisions == () and c.rest_distances_m.min() > 0
    # in the zero pose the hands hang inside the thighs' convex hulls: checked and reported, not excluded
    z = RobotCollision(m)
    hits = {(a, b) for a, b, _ in z.rest_collisions}
    assert ("arm_left_7_link", "leg_left_3_link") in hits and ("arm_left_7_link", "leg_left_3_link") in z.pairs


def test_bad_input():
    m = load_urdf(ASIMO)
    with pytest.raises(RobotModelError, match="simplify"):
        RobotCollision(m, simplify="voxels")
    with pytest.raises(RobotModelError, match="names a link"):
        RobotCollision(m, exclude=[("torso", "tail")])
    c = RobotCollision(m, exclude=[("torso", "left_hand")])
    assert ("torso", "left_hand") not in c.pairs
    with pytest.raises(RobotModelError, match="fk_T must be"):
        c.min_distances(np.zeros((3, 4, 4)))


_CROSSING_URDF = """<robot name="crossing">
  <link name="base"/>
  <link name="a"><collision><geometry><capsule radius="0.03" length="0.35"/></geometry></collision></link>
  <link name="b"><collision><geometry><capsule radius="0.03" length="0.35"/></geometry></collision></link>
  <joint name="ja" type="prismatic"><parent link="base"/><child link="a"/>
    <origin xyz="0.001 -0.18 2.71" rpy="2.0008 -0.5606 -1.5708"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="jb" type="prismatic"><parent link="base"/><child link="b"/>
    <origin xyz="-0.001 -0.18 2.71" rpy="-2.0008 -0.5606 -1.5708"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""


def test_crossing_mirror_image_capsules_use_the_closed_form(tmp_path):
    """Two mirror-image capsules (forearms) sliding through each other: capsule pairs are measured by
    fcl's closed form, not its generic signed distance (libccd's EPA), which aborted the process on
    such a pair on an AMD EPYC; the distance is the segments' distance minus the radii to 1e-12 and
    the nearest points say which way the pair separates."""
    p = tmp_path / "crossing.urdf"
    p.write_text(_CROSSING_URDF)
    m = load_urdf(p)
    c = RobotCollision(m, rest_q=np.array([0.5, -0.5]))
    assert c.pairs == (("a", "b"),)
    qs = np.linspace(-0.2, 0.2, 241)
    T = m.fk(np.stack([qs, np.zeros_like(qs)], 1))                    # a slides through b
    r = c.query(T, points=True)
    ends = []
    for name in ("a", "b"):
        Tl = T[:, m.link_index[name]]
        ends.append((Tl[:, :3, 3] - 0.175 * Tl[:, :3, 2], Tl[:, :3, 3] + 0.175 * Tl[:, :3, 2]))
    want = _segment_distances(ends[0][0], ends[0][1], ends[1][0], ends[1][1]) - 0.06
    assert want.min() < -0.05 and want.max() > 0.0                   # through each other and apart
    np.testing.assert_allclose(r.distances_m[:, 0], want, rtol=0, atol=1e-12)
    sep = r.points_b[:, 0] - r.points_a[:, 0]
    assert np.allclose(np.linalg.norm(sep, axis=1), np.abs(want), atol=1e-9)
