"""Collision-free retargeting onto humanoid robots (thesis Sec. 7.1, App. A): limits, velocities,
self-collision measured independently with fcl, feet on the floor, outputs, the command, bad input."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from depth_mocap.core.errors import MocapError, MotionFormatError, RobotModelError
from depth_mocap.core.robot import RobotCollision, example_robot_data_dir, load_urdf
from depth_mocap.core.robot.motion_files import ROBOT_OUTPUTS, read_robot_motion, write_robot_outputs
from depth_mocap.core.robot.named import collision_for, load_robot
from depth_mocap.core.robot.kinematics import RobotKinematics, base_matrices
from depth_mocap.core.robot.retarget import RobotRetargetConfig, retarget, retarget_job
from depth_mocap.core.robot.source import load_source

needs_erd = pytest.mark.skipif(example_robot_data_dir() is None, reason="example-robot-data is not installed")
TOL = RobotRetargetConfig().tolerance_m  # 5 mm


@pytest.fixture(scope="module")
def g1():
    m = load_robot("g1")
    return m, collision_for(m)


@pytest.fixture(scope="module")
def walk(cmu_takes):
    """Walking (CMU 02_01, 120 Hz), the first 2.5 s: the hands swing past the hips."""
    return load_source(cmu_takes / "02_01.amc").window(0.0, 2.5)


@pytest.fixture(scope="module")
def g1_runs(g1, walk):
    m, c = g1
    on = retarget(m, walk, RobotRetargetConfig(collision=True), collision=c)
    off = retarget(m, walk, RobotRetargetConfig(collision=False), collision=c)
    return on, off


def _independent_min_distance(model, result) -> np.ndarray:
    """(N,) smallest checked-pair distance, from a fresh RobotCollision and the model's own FK."""
    fresh = RobotCollision(model)
    T = model.fk(result.q, base_matrices(result.root_pos, result.root_quat_wxyz))
    return fresh.query(T, cutoff_m=0.02).min_distance_m


def _check_hard_limits(model, r):
    lo, hi = np.asarray(model.lower), np.asarray(model.upper)
    assert np.all(np.isfinite(r.q))
    assert np.all(r.q >= lo) and np.all(r.q <= hi), "a joint left its position limits"
    qd = np.abs(np.diff(r.q, axis=0)) * r.fps
    use = qd / np.asarray(model.velocity_limit)
    print(f"{model.name}: largest joint speed {use.max() * 100:.1f} % of its limit")
    assert np.all(use <= 1.0 + 1e-9), "a joint exceeded its velocity limit"
    assert r.sole_min_z_m.min() >= -1e-9, "a sole went below the floor"


def test_fast_kinematics_match_the_model():
    m = load_robot("asimo_like")
    kin = RobotKinematics(m)
    rng = np.random.default_rng(1)
    for _ in range(3):
        q = np.clip(rng.normal(0, 0.6, m.n_joints), m.lower, m.upper)
        B = base_matrices(rng.normal(0, 0.3, (1, 3)), _unit_quat(rng))[0]
        T = kin.fk(B, q)
        assert np.abs(T - m.fk(q, B)[0]).max() < 1e-12
        link = m.link_names[-1]
        pt = np.array([0.01, -0.02, 0.03])
        p, Jm = m.point_jacobian(q, link, pt, B, with_base=True)
        li = m.link_index[link]
        Jk = kin.jacobian(np.array([li]), (T[li, :3, :3] @ pt + T[li, :3, 3])[None])
        assert np.abs(Jk[0] - Jm[0]).max() < 1e-12


def _unit_quat(rng):
    q = rng.normal(size=(1, 4))
    return q / np.linalg.norm(q)


@needs_erd
def test_g1_walk_within_limits_and_collision_free(g1, g1_runs):
    m, _ = g1
    on, _ = g1_runs
    _check_hard_limits(m, on)
    d = _independent_min_distance(m, on)
    e = on.tracking_error_m
    print(f"G1 walk, avoidance on: min link distance {d.min() * 1000:.1f} mm (solver's view "
          f"{np.nanmin(on.min_link_distance_m) * 1000:.1f} mm), tracking error median {np.median(e) * 100:.1f} cm, "
          f"p90 {np.percentile(e, 90) * 100:.1f} cm; {on.diagnostics['backtracks']} backtracks, "
          f"{on.diagnostics['refused_steps']} refused steps")
    assert d.min() >= -TOL
    assert np.median(e) < 0.05           # avoidance must not cost the tracking: the detector's own aim, 5 cm


@needs_erd
def test_g1_walk_collides_without_avoidance(g1, g1_runs):
    m, _ = g1
    on, off = g1_runs
    _check_hard_limits(m, off)
    d_off = _independent_min_distance(m, off)
    k = int(np.argmin(d_off))
    print(f"G1 walk, avoidance off: min link distance {d_off.min() * 1000:.1f} mm at frame {k} "
          f"({off.diagnostics['min_distance_pair']}), tracking error median {np.median(off.tracking_error_m) * 100:.1f} cm")
    assert d_off.min() < -2 * TOL        # the hand passes into the hip, well past the solver's tolerance
    # the two runs are the same motion: avoidance changes the arms, not the clip
    assert on.q.shape == off.q.shape and np.median(off.tracking_error_m) < np.median(on.tracking_error_m)


@needs_erd
def test_g1_feet_stay_on_the_floor_and_heading_follows(g1_runs, walk):
    on, _ = g1_runs
    assert on.stance.any(axis=0).all(), "each foot stands at some point of a walk"
    # in stance the sole is on the floor: its lowest point within 1 cm of z = 0
    assert on.sole_min_z_m.min() >= -1e-9 and np.median(on.sole_min_z_m) < 0.01
    # heading: the robot's forward axis (root x) against the human's from the hips
    from depth_mocap.core.kin.so3 import quat_wxyz_to_matrix
    fwd = quat_wxyz_to_matrix(on.root_quat_wxyz)[:, :, 0]
    yaw_r = np.arctan2(fwd[:, 1], fwd[:, 0])
    P = walk.points_m
    left = P[:, 8] - P[:, 9]
    yaw_h = np.arctan2(left[:, 1], left[:, 0]) - np.pi / 2
    yaw_h = np.interp(on.times_s, walk.times_s, np.unwrap(yaw_h))
    err = np.abs((yaw_r - yaw_h + np.pi) % (2 * np.pi) - np.pi)
    print(f"heading error median {np.degrees(np.median(err)):.1f} deg, max {np.degrees(err.max()):.1f} deg")
    assert np.median(err) < np.radians(10)


@needs_erd
def test_talos_walk_within_limits_and_collision_free(cmu_takes):
    m = load_robot("talos")
    c = collision_for(m)
    src = load_source(cmu_takes / "01_01.bvh").window(1.0, 1.5)
    r = retarget(m, src, RobotRetargetConfig(), collision=c)
    _check_hard_limits(m, r)
    fresh = RobotCollision(m, rest_q=c.rest_q)
    T = m.fk(r.q, base_matrices(r.root_pos, r.root_quat_wxyz))
    d = fresh.query(T, cutoff_m=0.02).min_distance_m
    print(f"Talos 01_01: min link distance {d.min() * 1000:.1f} mm, tracking error median "
          f"{np.median(r.tracking_error_m) * 100:.1f} cm; {r.summary()}")
    assert d.min() >= -TOL


def test_asimo_like_from_a_track_folder(tmp_path, sample_clip):
    """The whole chain: depth clip -> depth-mocap track -> retarget onto our ASIMO-like rig."""
    from depth_mocap.core.pipeline import track_job
    from depth_mocap.core.progress import drain
    outputs = drain(track_job(sample_clip))
    outputs.write(tmp_path / "track")
    src = load_source(tmp_path / "track")
    m = load_robot("asimo_like")
    c = collision_for(m)
    r = retarget(m, src.window(0.0, 2.0), RobotRetargetConfig(), collision=c)
    _check_hard_limits(m, r)
    d = RobotCollision(m).query(m.fk(r.q, base_matrices(r.root_pos, r.root_quat_wxyz)), cutoff_m=0.02).min_distance_m
    print(f"track -> asimo_like: {r.summary()}; independent min distance {d.min() * 1000:.1f} mm")
    assert d.min() >= -TOL
    assert np.median(r.tracking_error_m) < 0.08


def test_outputs_written_atomically_and_read_back(tmp_path, cmu_takes):
    m = load_robot("asimo_like")
    src = load_source(cmu_takes / "02_01.amc").window(0.0, 0.5)
    r = retarget(m, src, RobotRetargetConfig(rate_hz=50.0), collision=collision_for(m))
    out = tmp_path / "out"
    write_robot_outputs(r, out)
    a = read_robot_motion(out / "robot_motion.npz")
    assert float(a["fps"]) == 50.0 and list(a["joint_names"]) == list(m.joint_names)
    assert a["joint_pos_rad"].shape == (r.n_frames, m.n_joints) and np.array_equal(a["joint_pos_rad"], r.q)
    assert a["link_pos"].shape == (r.n_frames, m.n_links, 3) and list(a["link_names"]) == list(m.link_names)
    assert a["root_quat_wxyz"].shape == (r.n_frames, 4)
    with open(out / "robot_motion.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:8] == ["time_s", "root_x", "root_y", "root_z", "root_qw", "root_qx", "root_qy", "root_qz"]
    assert rows[0][8:] == list(m.joint_names) and len(rows) == r.n_frames + 1
    assert np.allclose(np.array(rows[1:], dtype=float)[:, 8:], r.q, atol=1e-5)
    rep = json.loads((out / "report.json").read_text())
    for k in ("min_link_distance_m", "largest_limit_range_used", "tracking_error_median_m", "tracking_error_p90_m",
              "velocity_limit_use_max", "penetration_tolerance_m"):
        assert k in rep
    with pytest.raises(MocapError, match="overwrite"):
        write_robot_outputs(r, out)
    # a failure mid-way leaves nothing half-written
    out2 = tmp_path / "out2"

    class Broken:
        def __getattr__(self, name):
            if name == "report":
                raise MocapError("boom")
            return getattr(r, name)
    with pytest.raises(MocapError, match="boom"):
        write_robot_outputs(Broken(), out2)
    assert sorted(p.name for p in out2.iterdir()) == []


def test_command_line(tmp_path, capsys, cmu_takes):
    from depth_mocap.cli import main
    out = tmp_path / "rt"
    st = main(["retarget", "--motion", str(cmu_takes / "02_01.amc"), "--robot", "asimo_like", "--out", str(out),
               "--seconds", "0.5", "--rate", "50", "--no-blend"])  # robot.blend: tests/test_blender_robot.py
    text = capsys.readouterr().out
    print(text)
    assert st == 0 and "tracking error median" in text and "closest links" in text
    assert sorted(p.name for p in out.iterdir()) == sorted(ROBOT_OUTPUTS)


def test_bad_input_clear_errors_nothing_written(tmp_path, capsys, cmu_takes):
    from depth_mocap.cli import main
    bad = tmp_path / "odd.bvh"
    bad.write_text("HIERARCHY\nROOT Foo\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation "
                   "Yrotation Xrotation\n JOINT Bar\n {\n  OFFSET 0 1 0\n  CHANNELS 3 Zrotation Yrotation Xrotation\n"
                   "  End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.033\n"
                   "0 0 0 0 0 0 0 0 0\n")
    with pytest.raises(MotionFormatError, match="Foo"):
        load_source(bad)
    cases = [
        (["--motion", str(bad)], "unknown joint naming"),
        (["--motion", str(tmp_path / "missing.amc")], "no such"),
        (["--keypoints", str(tmp_path / "nothing_here")], "no such"),
    ]
    for k, (argv, want) in enumerate(cases):
        out = tmp_path / f"o{k}"
        st = main(["retarget", *argv, "--robot", "asimo_like", "--out", str(out), "--no-blend"])
        err = capsys.readouterr().err
        assert st == 2 and want in err, err
        assert not out.exists() or not any(out.iterdir())
    out = tmp_path / "o_robot"
    st = main(["retarget", "--motion", str(cmu_takes / "02_01.amc"), "--robot", str(tmp_path / "nope.urdf"),
               "--out", str(out), "--no-blend"])
    assert st == 2 and "no such robot model" in capsys.readouterr().err and not out.exists()


def test_model_without_arms_is_refused(tmp_path, cmu_takes):
    legs = tmp_path / "legs.urdf"
    box = '<collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision>'
    links = ["base", "left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle"]
    joints = []
    for side, y in (("left", 0.1), ("right", -0.1)):
        joints += [(f"{side}_hip_joint", "base", f"{side}_hip", f"0 {y} -0.1"),
                   (f"{side}_knee_joint", f"{side}_hip", f"{side}_knee", "0 0 -0.4"),
                   (f"{side}_ankle_joint", f"{side}_knee", f"{side}_ankle", "0 0 -0.4")]
    text = '<robot name="legs_only">' + "".join(f'<link name="{n}">{box}</link>' for n in links)
    text += "".join(f'<joint name="{j}" type="revolute"><parent link="{p}"/><child link="{c}"/>'
                    f'<origin xyz="{o}"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" velocity="5" effort="1"/></joint>'
                    for j, p, c, o in joints) + "</robot>"
    legs.write_text(text)
    m = load_urdf(legs)
    src = load_source(cmu_takes / "02_01.amc").window(0.0, 0.2)
    with pytest.raises(RobotModelError, match="left_shoulder"):
        retarget(m, src, RobotRetargetConfig(collision=False, measure_distances=False))
    from depth_mocap.cli import main
    out = tmp_path / "o"
    assert main(["retarget", "--motion", str(cmu_takes / "02_01.amc"), "--robot", str(legs), "--out", str(out), "--no-blend"]) == 2
    assert not out.exists() or not any(out.iterdir())


def test_config_validation():
    from depth_mocap.core.errors import ConfigError
    for kw in (dict(rate_hz=5.0), dict(gain=500.0), dict(velocity_scale=0.0), dict(keypoint_weights=(1.0,) * 3),
               dict(safety_distance_m=0.1), dict(collision="yes"), dict(filter_hz=80.0)):
        with pytest.raises(ConfigError):
            RobotRetargetConfig(**kw)
    m = load_robot("asimo_like")
    with pytest.raises(ConfigError, match="SourceMotion"):
        list(retarget_job(m, np.zeros((3, 14, 3))))
