"""core.sim.simulate: ground truth, visibility, camera placement, clips on disk, real CMU motion."""
from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from depth_mocap.core.camera import CAMERA_PRESETS
from depth_mocap.core.clip import CanonicalClip, open_clip
from depth_mocap.core.errors import CalibrationError, ClipFormatError, ConfigError, MocapError
from depth_mocap.core.progress import collect as drain  # (yielded frames, result)
from depth_mocap.core.keypoints import KEYPOINT_INDEX as K, KEYPOINT_NAMES, KEYPOINTS_FORMAT_ID
from depth_mocap.core.motion import STANDARD_INDEX as J, STANDARD_JOINTS, STANDARD_PARENTS, MotionClip, load_motion
from depth_mocap.core.sim import (
    BODY_PART_NAMES, KEYPOINT_CARRIERS, LABEL_NAMES, BodyShape, ClutterObject, SceneConfig, SimulationConfig,
    build_scene, keypoint_depth_allowance_m, simulate, simulate_cli, simulate_to_clip, tpose_standard_positions,
)
from depth_mocap.core.sim.body import BODY_PART_INDEX

SMALL = dict(camera="kinect_v1", scale=0.5, tpose_hold_s=0.0)


def synthetic_motion(n_still: int = 10, n_swing: int = 30, fps: float = 30.0) -> MotionClip:
    """A 1.75 m T-pose (facing +y) whose right arm then swings forward and across the chest."""
    shape = BodyShape.from_height(1.75)
    P0 = tpose_standard_positions(shape, pelvis_xy_m=(0.5, -0.2))
    frames = [P0] * n_still
    sh = P0[J["right_shoulder"]]
    chain = ["right_elbow", "right_wrist", "right_hand"]
    lengths = [shape.upper_arm_m, shape.forearm_m, shape.hand_m]
    left, fwd, up = np.array([-1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])
    for k in range(n_swing):
        th = math.radians(150.0 * (k + 1) / n_swing)
        ph = math.radians(35.0 * (k + 1) / n_swing)  # and down towards the chest
        d = math.cos(ph) * (math.cos(th) * -left + math.sin(th) * fwd) - math.sin(ph) * up
        P = P0.copy()
        p = sh.copy()
        for name, L in zip(chain, lengths):
            p = p + L * d
            P[J[name]] = p
        frames.append(P)
    S = np.stack(frames)
    n = len(S)
    quat = np.zeros((n, 22, 4))
    quat[..., 0] = 1.0
    return MotionClip(name="synthetic", fps=fps, joint_names=STANDARD_JOINTS, parents=STANDARD_PARENTS,
                      local_quat_wxyz=quat, root_position_m=S[:, 0], positions_m=S, standard_positions_m=S)




@pytest.fixture(scope="module")
def synth_run():
    return drain(simulate(synthetic_motion(), SimulationConfig(**SMALL, noise=False)))


def test_progress_and_result_shapes(synth_run):
    frames, res = synth_run
    n = res.n_frames
    assert n == 40 and [f.index for f in frames] == list(range(n)) and frames[-1].fraction == 1.0
    assert all(f.n_frames == n for f in frames)
    assert res.keypoints_cam_m.shape == (n, 14, 3) and res.keypoints_visible.shape == (n, 14)
    assert res.standard_positions_world_m.shape == (n, 22, 3) and res.joint_quat_wxyz.shape == (n, 22, 4)
    np.testing.assert_allclose(res.time_s, np.arange(n) / 30.0)
    assert res.keypoint_names == KEYPOINT_NAMES and res.T_world_cam.shape == (4, 4)
    assert res.in_view_fraction == 1.0 and res.render_s > 0 and res.total_s >= res.render_s
    assert frames[0].depth_m.shape == (240, 320) and frames[0].label.dtype == np.int8
    # noise=False: the sensor reading is the exact render
    np.testing.assert_array_equal(frames[5].depth_m, frames[5].depth_clean_m)
    assert "synthetic" in res.summary()


def test_default_camera_faces_the_subject_about_3m_1m_high(synth_run):
    _, res = synth_run
    T = res.T_world_cam
    assert T[2, 3] == pytest.approx(1.0)
    assert res.camera_distance_m >= 3.0
    # the subject faces +y, so the camera stands on +y and looks along -y
    assert T[1, 3] > 2.5 and T[1, 2] < -0.9
    # the image's down axis points down in the world
    assert T[2, 1] < -0.9


def test_left_appears_on_the_image_right_in_the_tpose(synth_run):
    frames, res = synth_run
    uv = res.keypoints_uv_px[0]
    for side in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle"):
        assert uv[K[f"left_{side}"], 0] > uv[K[f"right_{side}"], 0], side
    lab = frames[0].label
    cols = np.arange(lab.shape[1])[None, :].repeat(lab.shape[0], 0)
    assert cols[lab == BODY_PART_INDEX["left_forearm"]].mean() > cols[lab == BODY_PART_INDEX["right_forearm"]].mean()
    assert np.all(res.keypoints_visible[:10])  # the T-pose hides nothing


def test_keypoints_project_onto_the_rendered_body(synth_run):
    frames, res = synth_run
    allowance = keypoint_depth_allowance_m(res.body_shape)
    intr = res.intrinsics
    checked = 0
    for f in frames:
        for k, name in enumerate(KEYPOINT_NAMES):
            p = res.keypoints_cam_m[f.index, k]
            u = int(round(intr.fx * p[0] / p[2] + intr.cx))
            v = int(round(intr.fy * p[1] / p[2] + intr.cy))
            assert (u, v) == tuple(np.rint(res.keypoints_uv_px[f.index, k]).astype(int))
            if not res.keypoints_visible[f.index, k]:
                continue
            z = f.depth_clean_m[v, u]
            assert p[2] - allowance[k] - 0.03 <= z <= p[2] + 0.03, (f.index, name, z, p[2])
            assert BODY_PART_NAMES[f.label[v, u]] in KEYPOINT_CARRIERS[name]
            checked += 1
    assert checked > 0.8 * res.keypoints_visible.size
    # ground truth arrays agree with each other
    T_cam_world = np.linalg.inv(res.T_world_cam)
    kw = res.keypoints_world_m
    np.testing.assert_allclose(kw @ T_cam_world[:3, :3].T + T_cam_world[:3, 3], res.keypoints_cam_m, atol=1e-9)
    np.testing.assert_allclose(kw[:, K["left_elbow"]], res.standard_positions_world_m[:, J["left_elbow"]])


def test_arm_crossing_the_torso_is_seen_in_front_of_it(synth_run):
    frames, res = synth_run
    f = frames[-1]  # right hand swung across to the subject's left
    uv = res.keypoints_uv_px[f.index]
    u_r, u_l = uv[K["right_shoulder"], 0], uv[K["left_shoulder"], 0]
    lab = f.label
    arm = np.isin(lab, [BODY_PART_INDEX["right_forearm"], BODY_PART_INDEX["right_hand"]])
    cols = np.nonzero(arm.any(axis=0))[0]
    assert cols.max() > u_l  # the right hand reaches past the left shoulder, in the image
    # where the arm covers the chest region its depth is nearer than the chest
    v_sh = int(uv[K["right_shoulder"], 1])
    region = arm[v_sh:, int(u_r):int(u_l)]
    assert region.sum() > 20
    assert res.keypoints_visible[f.index, K["right_wrist"]]
    chest_z = res.keypoints_cam_m[f.index, K["waist"], 2]
    assert np.median(f.depth_clean_m[v_sh:, int(u_r):int(u_l)][region]) < chest_z - 0.1


def test_shape_changes_the_measured_keypoint_distances():
    motion = synthetic_motion(n_still=3, n_swing=6)
    for spec in ("height=1.6", "height=1.9", "height=1.75,upper_arm=0.36,forearm=0.22,thigh=0.47"):
        shape = BodyShape.from_spec(spec)
        _, res = drain(simulate(motion, SimulationConfig(**SMALL, subject=shape, noise=False)))
        kc = res.keypoints_cam_m

        def dist(a, b):
            return np.linalg.norm(kc[:, K[a]] - kc[:, K[b]], axis=-1)

        np.testing.assert_allclose(dist("left_shoulder", "left_elbow"), shape.upper_arm_m, rtol=1e-6)
        np.testing.assert_allclose(dist("right_elbow", "right_wrist"), shape.forearm_m, rtol=1e-6)
        np.testing.assert_allclose(dist("left_hip", "left_knee"), shape.thigh_m, rtol=1e-6)
        np.testing.assert_allclose(dist("right_knee", "right_ankle"), shape.shin_m, rtol=1e-6)
        assert res.body_shape == shape


def test_seed_determinism_and_noise():
    motion = synthetic_motion(n_still=2, n_swing=3)
    cfg = SimulationConfig(**SMALL, seed=11, scene=SceneConfig(back_wall=True, clutter=2))
    a, ra = drain(simulate(motion, cfg))
    b, _ = drain(simulate(motion, cfg))
    c, _ = drain(simulate(motion, cfg.replace(seed=12)))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.depth_m, y.depth_m)
    assert not np.array_equal(a[0].depth_m, c[0].depth_m)
    assert not np.array_equal(a[0].depth_m, a[0].depth_clean_m)
    assert ra.sensor is not None and ra.sensor.name == "kinect_v1"


@pytest.mark.parametrize("preset", sorted(CAMERA_PRESETS))
def test_whole_body_in_view_for_each_preset(preset):
    motion = synthetic_motion(n_still=2, n_swing=4)
    frames, res = drain(simulate(motion, SimulationConfig(camera=preset, tpose_hold_s=0.0, noise=False,
                                                          scene=SceneConfig(floor=False))))
    assert res.in_view_fraction == 1.0
    for f in frames:
        body = (f.label >= 0) & (f.label < len(BODY_PART_NAMES))
        assert body.sum() > 200
        assert not (body[0].any() or body[-1].any() or body[:, 0].any() or body[:, -1].any()), preset
    print(f"{preset}: camera {res.camera_distance_m:.2f} m away")


def test_explicit_camera_pose_and_config_errors():
    motion = synthetic_motion(n_still=2, n_swing=1)
    T = np.eye(4)
    T[:3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]  # looking along +y, image down = world -z
    T[:3, 3] = [0.5, -3.5, 1.0]
    _, res = drain(simulate(motion, SimulationConfig(**SMALL, T_world_cam=T, noise=False)))
    np.testing.assert_allclose(res.T_world_cam, T)
    # seen from behind: the subject's left is on the image's left
    uv = res.keypoints_uv_px[0]
    assert uv[K["left_wrist"], 0] < uv[K["right_wrist"], 0]
    with pytest.raises(ConfigError, match="rigid"):
        SimulationConfig(T_world_cam=np.ones((4, 4)))
    with pytest.raises(CalibrationError, match="kinect_v1"):
        SimulationConfig(camera="kinect_v7")
    with pytest.raises(ConfigError, match="scale"):
        SimulationConfig(scale=0.0)
    with pytest.raises(ConfigError, match="working area"):
        drain(simulate(motion, SimulationConfig(**SMALL, distance_m=0.4)))
    with pytest.raises(ConfigError, match="skeleton"):  # a T-pose needs the source skeleton
        drain(simulate(motion, SimulationConfig(camera="kinect_v1", scale=0.5, tpose_hold_s=1.0)))
    with pytest.raises(ConfigError, match="past the end"):
        drain(simulate(motion, SimulationConfig(**SMALL, start_s=100.0)))


def test_clutter_stays_out_of_the_working_area():
    for seed in range(5):
        layout = build_scene(SceneConfig(clutter=12, back_wall=True, side_walls=True), (1.0, 2.0), 0.9, (1.0, 5.5),
                             seed=seed)
        assert len(layout.clutter) >= 8
        for o in layout.clutter:
            d = math.dist(o.position_xy_m, (1.0, 2.0))
            assert d >= 0.9 + o.footprint_radius_m
            # never between the camera and the subject
            to_cam = np.array([0.0, 3.5]) / 3.5
            rel = (np.array(o.position_xy_m) - [1.0, 2.0]) / d
            assert rel @ to_cam <= math.cos(math.radians(60)) + 1e-9
    a = build_scene(SceneConfig(clutter=4), (0, 0), 1.0, (0, 3), seed=3)
    b = build_scene(SceneConfig(clutter=4), (0, 0), 1.0, (0, 3), seed=3)
    assert a.clutter == b.clutter
    with pytest.raises(ConfigError, match="working area"):
        build_scene(SceneConfig(clutter_objects=(ClutterObject("box", (0.5, 0.0), (0.4, 0.4, 0.8)),)),
                    (0, 0), 1.0, (0, 3))
    with pytest.raises(ConfigError, match="kind"):
        ClutterObject("table", (0, 0), (1, 1, 1))


def test_scene_is_rendered_with_labels():
    motion = synthetic_motion(n_still=1, n_swing=1)
    cfg = SimulationConfig(**SMALL, noise=False, scene=SceneConfig(back_wall=True, side_walls=True, clutter=3))
    frames, res = drain(simulate(motion, cfg))
    labs = set(np.unique(frames[0].label)) - {-1}
    names = {LABEL_NAMES[i] for i in labs}
    assert {"floor", "wall", "clutter", "chest", "head"} <= names
    assert len(res.scene.clutter) == 3


def test_simulate_to_clip_writes_a_readable_clip_with_ground_truth(tmp_path):
    motion = synthetic_motion(n_still=3, n_swing=5)
    out = tmp_path / "clip"
    cfg = SimulationConfig(**SMALL, seed=3)
    frames, res = drain(simulate_to_clip(motion, out, cfg, write_labels=True))
    assert res.clip_dir == out
    clip = open_clip(out)
    assert isinstance(clip, CanonicalClip) and len(clip) == res.n_frames == len(frames)
    assert clip.fps == 30.0 and clip.intrinsics == res.intrinsics
    np.testing.assert_allclose(clip.depth_m(4), frames[4].depth_m, atol=0.0006)
    gt = np.load(out / "ground_truth.npz")
    assert gt["keypoints_cam_m"].shape == (len(clip), 14, 3)
    assert list(gt["keypoint_names"]) == list(KEYPOINT_NAMES)
    assert gt["keypoints_visible"].dtype == bool and gt["keypoints_visible"].shape == (len(clip), 14)
    assert list(gt["joint_names"]) == list(STANDARD_JOINTS) and gt["joint_quat_wxyz"].shape == (len(clip), 22, 4)
    assert gt["standard_positions_world_m"].shape == (len(clip), 22, 3)
    assert gt["T_world_cam"].shape == (4, 4) and float(gt["fps"]) == 30.0
    np.testing.assert_allclose(gt["time_s"], clip.timestamps_s)
    assert BodyShape.from_json(str(gt["body_shape_json"])) == res.body_shape
    doc = json.loads((out / "ground_truth_keypoints.json").read_text())
    assert doc["format"] == KEYPOINTS_FORMAT_ID and doc["names"] == list(KEYPOINT_NAMES)
    assert doc["camera"] == {k: getattr(clip.intrinsics, k) for k in ("width", "height", "fx", "fy", "cx", "cy")}
    assert len(doc["frames"]) == len(clip) and doc["frames"][2]["index"] == 2
    f = doc["frames"][2]
    np.testing.assert_allclose(f["points"], gt["keypoints_cam_m"][2], atol=1e-5)
    assert f["visible"] == list(gt["keypoints_visible"][2]) and f["confidence"] == [1.0] * 14
    lab = cv2.imread(str(out / "labels" / "000004.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(lab.astype(int) - 1, frames[4].label)
    # refuses to overwrite unless asked
    with pytest.raises(ClipFormatError, match="not empty"):
        drain(simulate_to_clip(motion, out, cfg))
    _, res2 = drain(simulate_to_clip(motion, out, cfg.replace(seed=4), overwrite=True))
    assert len(open_clip(out)) == res2.n_frames


# -------------------------------------------------------------------------- real CMU motion
def hands_in_front_of_torso(P: np.ndarray) -> np.ndarray:
    """(N, 2) bool: left / right wrist in front of the torso (within its width, between pelvis
    and neck height, over 5 cm in front of the trunk axis), measured from standard positions."""
    left = (P[:, J["left_shoulder"]] - P[:, J["right_shoulder"]]) + (P[:, J["left_hip"]] - P[:, J["right_hip"]])
    left[:, 2] = 0
    left /= np.linalg.norm(left, axis=1, keepdims=True)
    fwd = np.cross(left, [0.0, 0.0, 1.0])
    centre = 0.5 * (P[:, J["pelvis"]] + P[:, J["neck"]])
    out = []
    for side in ("left", "right"):
        w = P[:, J[f"{side}_wrist"]]
        rel = w - centre
        z_ok = (w[:, 2] > P[:, J["pelvis"], 2]) & (w[:, 2] < P[:, J["neck"], 2])
        out.append((np.abs(np.sum(rel * left, 1)) < 0.15) & (np.sum(rel * fwd, 1) > 0.05) & z_ok)
    return np.stack(out, axis=1)


def test_cmu_takes_with_hands_in_front_of_the_torso(cmu_takes):
    """02_07-02_09 (swordplay) bring the hands in front of the torso; walks and runs never do."""
    share = {}
    for name in ("01_01.bvh", "02_01.amc", "02_03.amc", "02_07.amc", "02_09.amc"):
        share[name] = hands_in_front_of_torso(load_motion(cmu_takes / name).standard_positions_m).any(axis=1).mean()
    print({k: round(float(v), 3) for k, v in share.items()})
    assert share["02_07.amc"] > 0.3 and share["02_09.amc"] > 0.3
    assert share["01_01.bvh"] < 0.01 and share["02_01.amc"] < 0.01 and share["02_03.amc"] < 0.01


def test_simulate_real_cmu_swordplay_with_tpose_hold(cmu_takes):
    motion = load_motion(cmu_takes / "02_07.amc")
    cfg = SimulationConfig(camera="kinect_v1", scale=0.5, start_s=3.0, duration_s=2.0, tpose_hold_s=1.0,
                           scene=SceneConfig(floor=True))
    frames, res = drain(simulate(motion, cfg))
    assert res.n_tpose_frames == 45 and res.n_frames == 45 + 61
    assert res.in_view_fraction == 1.0 and not res.warnings
    assert res.body_shape.height_m == pytest.approx(motion.skeleton.standing_height(), abs=0.06)
    vis = res.keypoints_visible
    assert vis[:30].all()  # the still T-pose
    front = hands_in_front_of_torso(res.standard_positions_world_m)[res.n_tpose_frames:]
    assert front[:, 1].mean() > 0.1
    # when the right wrist is in front of the torso it is seen, and it hides parts of the body
    later = vis[res.n_tpose_frames:]
    assert later[front[:, 1], K["right_wrist"]].mean() > 0.7
    assert later.mean() < vis[:30].mean()
    # measured on the image: the right wrist projects between the shoulders
    uv = res.keypoints_uv_px[res.n_tpose_frames:]
    between = (uv[:, K["right_wrist"], 0] > uv[:, K["right_shoulder"], 0]) & \
        (uv[:, K["right_wrist"], 0] < uv[:, K["left_shoulder"], 0])
    assert between.any()
    print(f"02_07: {res.summary()}; right wrist in front of torso {front[:, 1].mean():.2f}, "
          f"visible then {later[front[:, 1], K['right_wrist']].mean():.2f}")


def test_simulate_cli_on_bvh_and_amc(tmp_path, cmu_takes):
    gen = simulate_cli(cmu_takes / "01_01.bvh", tmp_path / "a", camera="sr3000", subject_spec="girth=1.1", seconds=0.5,
                       tpose_hold_s=0.5, clutter=2, walls=True, seed=1)
    frames, res = drain(gen)
    assert res.n_frames == len(open_clip(tmp_path / "a")) == 15 + 15 + 16  # 0.5 s hold + 0.5 s blend + 0.5 s at 30 fps
    assert res.body_shape.thigh_r_m == pytest.approx(BodyShape.from_height(res.body_shape.height_m, 1.1).thigh_r_m)
    _, res = drain(simulate_cli(cmu_takes / "02_01.amc", tmp_path / "b", fps=15.0, seconds=1.0, noise=False,
                                tpose_hold_s=0.0))
    assert res.fps == 15.0 and res.n_frames == 16 and res.sensor is None
    with pytest.raises(MocapError):
        simulate_cli(cmu_takes / "02_01.amc", tmp_path / "c", camera="nope")
    with pytest.raises(MocapError):
        simulate_cli(cmu_takes / "missing.bvh", tmp_path / "d")
    with pytest.raises(ConfigError, match="valid keys"):
        simulate_cli(cmu_takes / "02_01.amc", tmp_path / "e", subject_spec="arms=2")


def test_simulate_cli_with_the_cameras_artefacts(tmp_path, cmu_takes):
    """--artefacts: the camera's own artefact model (docs/sensors.md) renders the clip; a camera
    without one, or no noise at all, is refused with what to do."""
    _, res = drain(simulate_cli(cmu_takes / "02_01.amc", tmp_path / "a", camera="kinect_v1", scale=0.5, seconds=0.2,
                                tpose_hold_s=0.0, artefacts=True))
    assert res.sensor.name == "kinect_v1+artefacts"
    plain = open_clip(tmp_path / "a")
    _, res2 = drain(simulate_cli(cmu_takes / "02_01.amc", tmp_path / "b", camera="kinect_v1", scale=0.5, seconds=0.2,
                                 tpose_hold_s=0.0))
    assert res2.sensor.name == "kinect_v1"
    # the frames are those of the artefact model (its effects are measured in test_sensor_artefacts.py)
    assert not np.array_equal(plain.depth_m(3), open_clip(tmp_path / "b").depth_m(3))
    with pytest.raises(ConfigError, match="no artefact model for camera 'sr3000'"):
        simulate_cli(cmu_takes / "02_01.amc", tmp_path / "c", camera="sr3000", artefacts=True)
    with pytest.raises(ConfigError, match="keep noise=True"):
        simulate_cli(cmu_takes / "02_01.amc", tmp_path / "d", noise=False, artefacts=True)


def test_sample_clip_matches_its_ground_truth(sample_clip):
    """sample_depth/clip (tools/make_sample.py): frames, ground truth and README agree."""
    clip = open_clip(sample_clip)
    gt = np.load(sample_clip / "ground_truth.npz")
    n = len(clip)
    assert 90 <= n <= 150 and clip.fps == 30.0 and (clip.intrinsics.width, clip.intrinsics.height) == (320, 240)
    assert gt["keypoints_cam_m"].shape == (n, 14, 3) and len(list((sample_clip / "labels").glob("*.png"))) == n
    n_tpose = int(gt["n_tpose_frames"])
    assert n_tpose == 45 and gt["keypoints_visible"][:30].all()
    size = sum(p.stat().st_size for p in sample_clip.parent.rglob("*") if p.is_file())
    assert size < 6 * 2**20
    assert "tools/make_sample.py" in (sample_clip.parent / "README.md").read_text()
    # the visible key-points lie on the measured surface (noisy depth, so allow the noise too)
    intr = clip.intrinsics
    allowance = keypoint_depth_allowance_m(BodyShape.from_json(str(gt["body_shape_json"])))
    hits = []
    for i in range(0, n, 9):
        d = clip.depth_m(i)
        for k in np.nonzero(gt["keypoints_visible"][i])[0]:
            p = gt["keypoints_cam_m"][i, k]
            u, v = np.rint(gt["keypoints_uv_px"][i, k]).astype(int)
            if d[v, u] > 0:
                hits.append(p[2] - allowance[k] - 0.08 <= d[v, u] <= p[2] + 0.08)
    assert len(hits) > 100 and np.mean(hits) > 0.97
