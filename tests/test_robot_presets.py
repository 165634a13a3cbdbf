"""The Unitree H1 and Booster T1 correspondence presets (issue 7) on stand-in models.

Neither robot is in example-robot-data, so each test builds a stand-in URDF in ``tmp_path`` from
the tables below: the real robots' link and joint names, tree, joint origins (m), rpy (rad),
axes, position limits (rad) and velocity limits (rad/s) (H1: unitree_ros
robots/h1_description/urdf/h1.urdf; T1: BoosterRobotics/booster_assets robots/T1/T1_23dof.urdf),
with primitive collision shapes chosen to roughly fill each link (no meshes). The checks: the
preset is picked by the robot's name, every key-point resolves, the key-points are anatomical at
the zero pose, and a short CMU walk (02_01) retargets within position and velocity limits and
without self-collision beyond the tolerance, measured with a fresh RobotCollision.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from depth_mocap.core.keypoints import KEYPOINT_INDEX, KEYPOINT_NAMES
from depth_mocap.core.robot import RobotCollision, load_correspondence, load_urdf
from depth_mocap.core.robot.retarget import RobotRetargetConfig, _base_matrices, retarget
from depth_mocap.core.robot.source import load_source

RIGS = Path(__file__).resolve().parents[1] / "rigs" / "robots"
CMU = Path(__file__).resolve().parents[2] / "shared" / "data" / "mocap" / "cmu"
TOL = RobotRetargetConfig().tolerance_m  # 5 mm
HALF_PI = 1.5708

# Joint rows: (name, parent, child, xyz (m), rpy (rad), axis, (lower, upper) rad, velocity rad/s,
# right-side (lower, upper) or None for the same limits). Names with "left_" get a mirrored
# "right_" twin: origins y -> -y, rpy (r, p, y) -> (-r, p, -y) (a reflection in the x-z plane),
# axes kept (the real URDFs keep them and flip the asymmetric limits instead).
# Geometry rows: link -> [(kind, size, xyz, rpy)], sizes as in URDF (box: x y z; sphere: r;
# cylinder: r, length along its own z).
H1_JOINTS = [
    ("left_hip_yaw_joint", "pelvis", "left_hip_yaw_link", (0, 0.0875, -0.1742), (0, 0, 0), "z", (-0.43, 0.43), 23, None),
    ("left_hip_roll_joint", "left_hip_yaw_link", "left_hip_roll_link", (0.039468, 0, 0), (0, 0, 0), "x",
     (-0.43, 0.43), 23, None),
    ("left_hip_pitch_joint", "left_hip_roll_link", "left_hip_pitch_link", (0, 0.11536, 0), (0, 0, 0), "y",
     (-3.14, 2.53), 23, None),
    ("left_knee_joint", "left_hip_pitch_link", "left_knee_link", (0, 0, -0.4), (0, 0, 0), "y", (-0.26, 2.05), 14, None),
    ("left_ankle_joint", "left_knee_link", "left_ankle_link", (0, 0, -0.4), (0, 0, 0), "y", (-0.87, 0.52), 9, None),
    ("torso_joint", "pelvis", "torso_link", (0, 0, 0), (0, 0, 0), "z", (-2.35, 2.35), 23, None),
    ("left_shoulder_pitch_joint", "torso_link", "left_shoulder_pitch_link", (0.0055, 0.15535, 0.42999),
     (0.43633, 0, 0), "y", (-2.87, 2.87), 9, None),
    ("left_shoulder_roll_joint", "left_shoulder_pitch_link", "left_shoulder_roll_link", (-0.0055, 0.0565, -0.0165),
     (-0.43633, 0, 0), "x", (-0.34, 3.11), 9, (-3.11, 0.34)),
    ("left_shoulder_yaw_joint", "left_shoulder_roll_link", "left_shoulder_yaw_link", (0, 0, -0.1343), (0, 0, 0), "z",
     (-1.3, 4.45), 20, (-4.45, 1.3)),
    ("left_elbow_joint", "left_shoulder_yaw_link", "left_elbow_link", (0.0185, 0, -0.198), (0, 0, 0), "y",
     (-1.25, 2.61), 20, None),
]
H1_GEOMETRY = {
    "pelvis": [("sphere", (0.05,), (0, 0, 0), (0, 0, 0))],
    "left_hip_roll_link": [("sphere", (0.045,), (0, 0, 0), (0, 0, 0))],            # ours: the hip motors
    "left_hip_pitch_link": [("cylinder", (0.05, 0.2), (0, 0, -0.2), (0, 0, 0))],    # thigh
    "left_knee_link": [("cylinder", (0.05, 0.2), (0, 0, -0.2), (0, 0, 0))],         # shin
    "left_ankle_link": [("box", (0.28, 0.03, 0.024), (0.05, 0, -0.05), (0, 0, 0))],  # foot
    "torso_link": [("box", (0.08, 0.16, 0.1), (0, 0, 0.15), (0, 0, 0))],
    # ours: chest (y half-width 0.15 m leaves 2.4 cm to the upper arms at the zero pose) and head
    "torso_link+": [("box", (0.14, 0.30, 0.24), (0, 0, 0.33), (0, 0, 0)),
                    ("box", (0.12, 0.12, 0.14), (0.03, 0, 0.6), (0, 0, 0))],
    "left_shoulder_yaw_link": [("cylinder", (0.04, 0.12), (0, 0, -0.1), (0, 0, 0))],  # ours: upper arm
    "left_elbow_link": [("cylinder", (0.03, 0.09), (0.125, 0, 0), (0, 1.57, 0))],     # forearm
}

T1_JOINTS = [
    ("aahead_yaw_joint", "trunk", "aahead_yaw_link", (0.0625, 0, 0.243), (0, 0, 0), "z", (-1.309, 1.309), 41.89, None),
    ("aahead_pitch_joint", "aahead_yaw_link", "aahead_pitch_link", (0, 0, 0.06185), (0, 0, 0), "y",
     (-0.35, 0.96), 41.89, None),
    ("left_shoulder_pitch_joint", "trunk", "left_shoulder_pitch_link", (0.0575, 0.1063, 0.219), (0, 0, 0), "y",
     (-3.276, 1.196), 17.59, None),
    ("left_shoulder_roll_joint", "left_shoulder_pitch_link", "left_shoulder_roll_link", (0, 0.047, 0), (0, 0, 0), "x",
     (-1.623, 1.736), 17.59, (-1.736, 1.623)),
    ("left_elbow_pitch_joint", "left_shoulder_roll_link", "left_elbow_pitch_link", (0.00025, 0.0605, 0), (0, 0, 0),
     "y", (-2.235, 2.235), 17.59, None),
    ("left_elbow_yaw_joint", "left_elbow_pitch_link", "left_elbow_yaw_link", (0, 0.1471, 0), (0, 0, 0), "z",
     (-2.077, 1.658), 17.59, (-1.658, 2.077)),
    ("waist_yaw_joint", "trunk", "waist_yaw_link", (0.0625, 0, -0.1155), (0, 0, 0), "z", (-1.012, 1.012), 14.66, None),
    ("left_hip_pitch_joint", "waist_yaw_link", "left_hip_pitch_link", (0, 0.106, 0), (0, 0, 0), "y",
     (-2.967, 2.191), 15.29, None),
    ("left_hip_roll_joint", "left_hip_pitch_link", "left_hip_roll_link", (0, 0, -0.02), (0, 0, 0), "x",
     (-0.363, 1.536), 14.66, (-1.536, 0.363)),
    ("left_hip_yaw_joint", "left_hip_roll_link", "left_hip_yaw_link", (0, 0, -0.081854), (0, 0, 0), "z",
     (-1.076, 1.062), 14.66, None),
    ("left_knee_pitch_joint", "left_hip_yaw_link", "left_knee_pitch_link", (-0.014, 0, -0.134), (0, 0, 0), "y",
     (0.0, 2.145), 14.76, None),
    ("left_ankle_pitch_joint", "left_knee_pitch_link", "left_ankle_pitch_link", (0, 0, -0.28), (0, 0, 0), "y",
     (-0.87, 0.35), 12.57, None),
    ("left_ankle_roll_joint", "left_ankle_pitch_link", "left_ankle_roll_link", (0, 0.00025, -0.012), (0, 0, 0), "x",
     (-0.44, 0.44), 12.57, None),
]
T1_GEOMETRY = {
    "trunk": [("box", (0.17, 0.18, 0.29), (0.06, 0, 0.12), (0, 0, 0))],
    "aahead_pitch_link": [("sphere", (0.08,), (0.01, 0, 0.11), (0, 0, 0))],                     # head
    "left_shoulder_roll_link": [("sphere", (0.035,), (0, 0, 0), (0, 0, 0))],                  # ours: shoulder
    "left_elbow_pitch_link": [("cylinder", (0.03, 0.19), (0, 0.07, 0), (HALF_PI, 0, 0))],     # upper arm
    "left_elbow_yaw_link": [("cylinder", (0.029, 0.13), (0, 0.12, 0), (HALF_PI, 0, 0))],      # forearm + hand
    "waist_yaw_link": [("cylinder", (0.06, 0.1), (0, 0, 0), (HALF_PI, 0, 0))],
    "left_hip_yaw_link": [("cylinder", (0.055, 0.09), (-0.015, 0, -0.135), (HALF_PI, 0, 0))],  # thigh
    "left_knee_pitch_link": [("box", (0.1, 0.08, 0.14), (0, 0, -0.15), (0, 0, 0))],            # shin
    "left_ankle_roll_link": [("box", (0.224868, 0.1, 0.04366), (0.0101, 0, -0.0214), (0, 0, 0))],  # foot
}

ROBOTS = {
    # robot name, root link, joints, geometry, preset file
    "h1": ("h1_description", "pelvis", H1_JOINTS, H1_GEOMETRY, "unitree_h1.json"),
    "t1": ("T1", "trunk", T1_JOINTS, T1_GEOMETRY, "booster_t1.json"),
}
AXES = {"x": "1 0 0", "y": "0 1 0", "z": "0 0 1"}


def _mirror(name: str) -> str:
    return name.replace("left_", "right_")


def _v(t) -> str:
    return " ".join(f"{float(x):.9g}" for x in t)


def _both_sides(rows):
    """Expand ``left_`` rows with their mirrored ``right_`` twins (joint or geometry rows)."""
    for r in rows:
        yield r
        if "left_" in r[0]:
            yield (_mirror(r[0]),) + tuple(r[1:])


def stand_in_urdf(key: str, folder: Path) -> Path:
    """Write the stand-in URDF of robot ``key`` ("h1" or "t1") into ``folder``; returns its path."""
    name, root, joint_rows, geometry, _ = ROBOTS[key]
    joints = []
    for jn, parent, child, xyz, rpy, axis, lim, vel, right_lim in joint_rows:
        joints.append((jn, parent, child, xyz, rpy, axis, lim, vel))
        if jn.startswith("left_"):
            joints.append((_mirror(jn), _mirror(parent), _mirror(child), (xyz[0], -xyz[1], xyz[2]),
                           (-rpy[0], rpy[1], -rpy[2]), axis, right_lim or lim, vel))
    geo: dict[str, list] = {}
    for link, shapes in geometry.items():
        link = link.rstrip("+")
        geo.setdefault(link, []).extend(shapes)
        if link.startswith("left_"):
            geo.setdefault(_mirror(link), []).extend(
                (k, s, (x[0], -x[1], x[2]), (-r[0], r[1], -r[2])) for k, s, x, r in shapes)
    links = [root] + [j[2] for j in joints]
    assert len(set(links)) == len(links) and set(geo) <= set(links), "the stand-in's tables are inconsistent"
    out = [f'<?xml version="1.0"?>\n<robot name="{name}">']
    for ln in links:
        body = []
        for kind, size, xyz, rpy in geo.get(ln, []):
            attr = (f'size="{_v(size)}"' if kind == "box" else f'radius="{size[0]:.9g}"' if kind == "sphere"
                    else f'radius="{size[0]:.9g}" length="{size[1]:.9g}"')
            body.append(f'<collision><origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/><geometry><{kind} {attr}/></geometry>'
                        '</collision>')
        out.append(f'<link name="{ln}"><inertial><mass value="1"/></inertial>{"".join(body)}</link>')
    for jn, parent, child, xyz, rpy, axis, (lo, hi), vel in joints:
        out.append(f'<joint name="{jn}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
                   f'<origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/><axis xyz="{AXES[axis]}"/>'
                   f'<limit lower="{lo:.9g}" upper="{hi:.9g}" velocity="{vel:.9g}" effort="100"/></joint>')
    out.append("</robot>\n")
    p = folder / f"{key}_stand_in.urdf"
    p.write_text("\n".join(out))
    return p


@pytest.fixture(scope="module", params=sorted(ROBOTS))
def robot(request, tmp_path_factory):
    key = request.param
    m = load_urdf(stand_in_urdf(key, tmp_path_factory.mktemp(key)))
    return key, m


def test_stand_in_matches_the_tables(robot):
    key, m = robot
    _, root, rows, _, _ = ROBOTS[key]
    n = sum(2 if r[0].startswith("left_") else 1 for r in rows)
    assert m.floating_base and m.root_link == root and m.n_joints == n and m.n_links == n + 1
    assert m.n_joints == {"h1": 19, "t1": 23}[key]      # H1 19 DOF; T1 23 DOF
    j = m.joint("right_shoulder_roll_joint")
    left = m.joint("left_shoulder_roll_joint")
    assert np.isclose(j.lower, -left.upper) and np.isclose(j.upper, -left.lower)
    # the zero pose mirrors left onto right: every right link origin is its left twin's with y negated
    P = m.link_positions(m.neutral_q())[0]
    for ln in m.link_names:
        if ln.startswith("left_"):
            assert np.allclose(P[m.link_index[ln]] * [1, -1, 1], P[m.link_index[_mirror(ln)]], atol=1e-9), ln


def test_preset_is_picked_by_the_robot_name(robot):
    key, m = robot
    preset = ROBOTS[key][4]
    c = load_correspondence(m)
    assert Path(c.source).name == preset and c.source.endswith(preset)
    # every key-point resolves to the preset's link, on a link the model has, at a finite point
    doc = json.loads((RIGS / preset).read_text())
    assert c.links == tuple(doc["keypoints"][k]["link"] for k in KEYPOINT_NAMES)
    assert all(m.link_names[i] == ln for i, ln in zip(c.link_indices, c.links))
    assert c.offsets_m.shape == (14, 3) and np.all(np.isfinite(c.offsets_m))
    # named offsets are taken as given; "tip" offsets lie at the far end of the wrist link's forearm
    for k in KEYPOINT_NAMES:
        e = doc["keypoints"][k]
        if "offset_m" in e:
            assert np.allclose(c.offsets_m[KEYPOINT_INDEX[k]], e["offset_m"])
    # the wrist's "tip": the far end of the forearm cylinder's axis, H1 along +x (centre 0.125 m out,
    # half-length 0.045 m), T1 along +y (centre 0.12 m, half-length 0.065 m)
    tip = c.offsets_m[KEYPOINT_INDEX["left_wrist"]]
    assert np.allclose(tip, {"h1": [0.17, 0, 0], "t1": [0, 0.185, 0]}[key], atol=1e-3), tip
    assert np.allclose(c.offsets_m[KEYPOINT_INDEX["right_wrist"]], tip * [1, -1, 1], atol=1e-3)
    print(f"{key}: preset {Path(c.source).name}; left wrist tip offset {np.round(tip, 4).tolist()} m")


def test_preset_points_are_anatomical(robot):
    key, m = robot
    c = load_correspondence(m)
    P = c.points_world(m.fk(m.neutral_q()))[0]
    i = KEYPOINT_INDEX
    for part in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle"):
        left, right = P[i[f"left_{part}"]], P[i[f"right_{part}"]]
        assert left[1] > 0.05 and right[1] < -0.05 and np.allclose(left * [1, -1, 1], right, atol=2e-3), part
    assert abs(P[i["head"], 1]) < 1e-6 and abs(P[i["waist"], 1]) < 1e-6
    z = {k: P[i[k]][2] for k in KEYPOINT_NAMES}
    y = {k: P[i[k]][1] for k in KEYPOINT_NAMES}
    assert z["head"] > z["left_shoulder"] > z["waist"] > z["left_hip"] > z["left_knee"] > z["left_ankle"]
    assert y["left_shoulder"] > y["left_hip"]                       # shoulders wider than the hips
    assert z["left_shoulder"] - z["left_ankle"] > 0.8               # full-size humanoids (T1 1.2 m tall, H1 1.8 m)
    if key == "h1":
        # H1's zero pose: upper arm hanging, forearm pointing forward (elbow at 0 is bent 90 deg)
        assert z["left_shoulder"] > z["left_elbow"] + 0.25
        assert P[i["left_wrist"], 0] > P[i["left_elbow"], 0] + 0.15 and abs(z["left_wrist"] - z["left_elbow"]) < 0.03
    else:
        # T1's zero pose: arms straight out to the sides (a T pose): shoulder, elbow and wrist on a line along y
        assert y["left_wrist"] > y["left_elbow"] + 0.15 > y["left_shoulder"] + 0.15 + 0.15
        assert abs(z["left_elbow"] - z["left_shoulder"]) < 0.01 and abs(z["left_wrist"] - z["left_shoulder"]) < 0.035
    print(f"{key}: shoulder-ankle {z['left_shoulder'] - z['left_ankle']:.3f} m, head {z['head'] - z['left_ankle']:.3f} m "
          f"above the ankle; shoulder half-width {y['left_shoulder']:.3f} m, hip {y['left_hip']:.3f} m")


@pytest.fixture(scope="module")
def walk():
    """Walking (CMU 02_01 with 02.asf, 120 Hz), the first 1.5 s: the hands swing past the hips."""
    return load_source(CMU / "02_01.amc", asf=CMU / "02.asf").window(0.0, 1.5)


_RUNS: dict = {}


def _run(key: str, model, walk, collision: bool):
    """The walk retargeted onto the stand-in (cached per robot and setting; ~1 s each)."""
    if (key, collision) not in _RUNS:
        coll = RobotCollision(model)
        assert coll.n_pairs > 20 and coll.rest_collisions == (), "the stand-in's zero pose must be collision-free"
        _RUNS[key, collision] = retarget(model, walk, RobotRetargetConfig(collision=collision), collision=coll)
    return _RUNS[key, collision]


def _independent_min_distance(model, r) -> np.ndarray:
    """(N,) smallest checked-pair distance (m): a fresh RobotCollision on the model's own FK."""
    T = model.fk(r.q, _base_matrices(r.root_pos, r.root_quat_wxyz))
    return RobotCollision(model).query(T, cutoff_m=0.02).min_distance_m


def _check_hard_limits(model, r) -> float:
    """Position, velocity and floor limits hold on every frame; returns the largest velocity-limit share."""
    lo, hi = np.asarray(model.lower), np.asarray(model.upper)
    assert np.all(np.isfinite(r.q))
    assert np.all(r.q >= lo) and np.all(r.q <= hi), "a joint left its position limits"
    use = np.abs(np.diff(r.q, axis=0)) * r.fps / np.asarray(model.velocity_limit)
    assert np.all(use <= 1.0 + 1e-9), "a joint exceeded its velocity limit"
    assert r.sole_min_z_m.min() >= -1e-9, "a sole went below the floor"
    return float(use.max())


def test_walk_within_limits_and_collision_free(robot, walk):
    key, m = robot
    r = _run(key, m, walk, collision=True)
    assert r.n_frames == 151 and r.diagnostics["correspondence"].endswith(ROBOTS[key][4])
    use = _check_hard_limits(m, r)
    d = _independent_min_distance(m, r)
    e = r.tracking_error_m
    print(f"{key} stand-in, CMU 02_01 0-1.5 s, avoidance on: min link distance {d.min() * 1000:.1f} mm "
          f"(solver's view {np.nanmin(r.min_link_distance_m) * 1000:.1f} mm, {r.diagnostics['checked_pairs']} pairs), "
          f"tracking error median {np.median(e) * 100:.1f} cm, p90 {np.percentile(e, 90) * 100:.1f} cm, "
          f"first frame {e[0] * 100:.1f} cm; largest joint speed {use * 100:.0f} % of its limit; "
          f"{r.diagnostics['frames_per_second']:.0f} frames/s")
    assert d.min() >= -TOL


def test_h1_walk_collides_without_avoidance(tmp_path_factory, walk):
    """With avoidance off the same walk drives H1's links into each other, so the test above bites."""
    m = load_urdf(stand_in_urdf("h1", tmp_path_factory.mktemp("h1_off")))
    off = _run("h1_off", m, walk, collision=False)
    _check_hard_limits(m, off)
    d = _independent_min_distance(m, off)
    print(f"h1 stand-in, avoidance off: min link distance {d.min() * 1000:.1f} mm at frame {int(np.argmin(d))} "
          f"({off.diagnostics['min_distance_pair']}), tracking error median {np.median(off.tracking_error_m) * 100:.1f} cm")
    assert d.min() < -2 * TOL            # measured about -18 mm


def test_walk_tracking_error(robot, walk):
    key, m = robot
    r = _run(key, m, walk, collision=True)
    e = r.tracking_error_m
    print(f"{key}: tracking error median {np.median(e) * 100:.1f} cm; first-frame (init) residual "
          f"{r.diagnostics['init_residual_m'] * 100:.1f} cm")
    # measured: H1 2.1 cm, T1 1.6 cm (T1 was 17.8 cm before the first frame's initialisation was fixed: root
    # placed |sole height| too high, one start only, arms left raised); G1 1.9 cm in tests/test_robot_retarget.py
    assert np.median(e) < 0.05
    assert r.diagnostics["init_residual_m"] < 0.12
