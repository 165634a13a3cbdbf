"""Unit tests of the key-point detector's pieces (core/detect, thesis Ch. 3)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from depth_mocap.core.progress import collect, drain

from depth_mocap.core.camera import Intrinsics, camera_preset
from depth_mocap.core.clip import open_clip, write_canonical_clip
from depth_mocap.core.detect import BodyCalibration, DetectConfig, KeypointDetector, track_clip
from depth_mocap.core.detect.grid import WorkGrid, reduce_factor, sanitize_depth
from depth_mocap.core.detect.segment import segment_person
from depth_mocap.core.detect.skeleton import SkeletonGraph, thin
from depth_mocap.core.detect.template import fit_template
from depth_mocap.core.errors import ClipFormatError, ConfigError, MocapError
from depth_mocap.core.keypoints import KEYPOINT_INDEX, FrameKeypoints, KeypointTrack
from depth_mocap.core.sim import BODY_PART_NAMES, SceneConfig, SimulationConfig, simulate

from cmu_data import CMU_MISSING as _CMU_ABSENT
from depth_mocap.core.sim.scenarios import cmu_dir as _cmu_dir

#: the CMU takes beside the checkout (core.sim.scenarios.cmu_dir), as a path prefix
CMU = "" if _CMU_ABSENT else f"{_cmu_dir()}/"


# -- helpers ----------------------------------------------------------------------------------------
def _sim_frames(motion_name: str = "02_07", n: int = 3, start_s: float = 3.0, **cfg):
    """(frames, result) of a short simulation (in memory)."""
    from depth_mocap.core.motion import load_motion

    motion = load_motion(CMU + motion_name + ".amc")
    kw = dict(camera="kinect_v1", scale=0.5, start_s=start_s, duration_s=n / 30.0, tpose_hold_s=0.0, seed=3)
    kw.update(cfg)
    return collect(simulate(motion, SimulationConfig(**kw)))


@pytest.fixture(scope="module")
def tpose_sim():
    """Two T-pose frames with floor, walls and clutter, at 320x240."""
    return _sim_frames(n=2, start_s=0.0, tpose_hold_s=1.0,
                       scene=SceneConfig(back_wall=True, side_walls=True, clutter=4))


@pytest.fixture(scope="module")
def sample_frames(sample_clip):
    clip = open_clip(sample_clip)
    gt = np.load(sample_clip / "ground_truth.npz")
    return clip, gt


def _grid(depth, intr, cfg=DetectConfig(), z_ref=3.0):
    d = sanitize_depth(depth, cfg.min_depth_m, cfg.max_depth_m)
    return WorkGrid.build(d, intr, reduce_factor(intr, z_ref, cfg.grid_m))


# -- configuration --------------------------------------------------------------------------------
def test_config_defaults_are_metric_and_frozen():
    cfg = DetectConfig()
    assert cfg.body == "full" and 0 < cfg.grid_m < 0.1
    with pytest.raises(Exception):
        cfg.grid_m = 0.5  # frozen
    assert DetectConfig(body="upper").upper_only


@pytest.mark.parametrize("changes, words", [
    ({"body": "legs"}, "full, upper"),
    ({"grid_m": 3.0}, "metres"),
    ({"max_depth_m": -1.0}, "max_depth_m"),
    ({"min_depth_m": 4.0, "max_depth_m": 3.0}, "below"),
    ({"slice_min_m": float("nan")}, "slice_min_m"),
    ({"floor_angle_deg": "ten"}, "number"),
    ({"open_m": True}, "number"),
])
def test_config_rejects_bad_values_with_guidance(changes, words):
    with pytest.raises(ConfigError) as err:
        DetectConfig(**changes)
    assert isinstance(err.value, MocapError)
    assert words in str(err.value)


def test_detector_rejects_bad_arguments():
    intr = camera_preset("sr3000")
    with pytest.raises(ConfigError):
        KeypointDetector("sr3000")
    with pytest.raises(ConfigError):
        KeypointDetector(intr, {"body": "full"})
    det = KeypointDetector(intr)
    with pytest.raises(ClipFormatError, match="176x144"):
        det.process(np.zeros((10, 10), np.float32), 0.0, 0)


def test_body_calibration_prior_and_validation():
    cal = BodyCalibration.from_height(1.75)
    assert cal.source == "prior"
    assert cal.arm_m == pytest.approx((0.186 + 0.146 + 0.108) * 1.75)
    assert 0.05 < cal.shoulder_depth_m < 0.2
    with pytest.raises(ConfigError, match="metres"):
        cal.replace(thigh_m=-0.2)
    with pytest.raises(ConfigError):
        cal.replace(source="guess")


# -- segmentation (Sec. 3.2.2) --------------------------------------------------------------------
def _body_mask_on_grid(label, grid):
    k = grid.k
    body = (label >= 0) & (label < len(BODY_PART_NAMES))
    h, w = grid.shape
    return body[: h * k, : w * k].reshape(h, k, w, k).mean(axis=(1, 3)) >= 0.5


def test_segmentation_removes_floor_and_walls_and_keeps_the_person(tpose_sim):
    frames, res = tpose_sim
    f = frames[0]
    cfg = DetectConfig()
    grid = _grid(f.depth_m, res.intrinsics, cfg)
    seg = segment_person(grid, cfg)
    assert seg.found
    assert seg.floor is not None
    # the fitted floor is horizontal in the world: its normal is the camera's up (+z world)
    up_world = res.T_world_cam[:3, :3] @ seg.floor.up_cam
    assert up_world[2] > math.cos(math.radians(3))
    truth = _body_mask_on_grid(f.label, grid)
    inter = np.count_nonzero(seg.mask & truth)
    precision = inter / np.count_nonzero(seg.mask)
    recall = inter / np.count_nonzero(truth)
    print(f"segmentation precision {precision:.3f} recall {recall:.3f}")
    assert precision > 0.97  # no floor, wall or clutter pixels to speak of
    assert recall > 0.85     # the feet lose their soles to the floor band
    assert 1.45 < seg.top_above_floor_m < 1.75


@pytest.fixture(scope="module")
def motion_sim():
    """Two mid-motion frames (arms near the body) without a scene, at 320x240."""
    return _sim_frames(n=2, start_s=4.5, scene=SceneConfig(floor=False))


def test_segmentation_picks_the_near_central_person_of_two(motion_sim):
    frames, res = motion_sim
    intr = res.intrinsics
    near = frames[0].depth_m
    # a second person: the same frame shifted sideways and pushed 1.5 m farther (depth + 1.5,
    # image scaled down about its own centre would be exact; a shift + depth offset is enough)
    body = (frames[0].label >= 0) & (frames[0].label < len(BODY_PART_NAMES))
    far = np.zeros_like(near)
    shift = intr.width // 3
    far[:, shift:] = np.where(body[:, :-shift], near[:, :-shift] + 1.5, 0)
    scene = np.where(body, near, 0)
    both = np.where((far > 0) & ((scene == 0) | (far < scene)), far, scene)
    cfg = DetectConfig()
    seg = segment_person(_grid(both, intr, cfg), cfg)
    assert seg.found
    assert abs(seg.depth_median_m - float(np.median(near[body]))) < 0.2
    # and the central one when both stand at one depth, one at the image border
    side = np.zeros_like(near)
    side[:, shift:] = np.where(body[:, :-shift], near[:, :-shift], 0)
    both2 = np.where(side > 0, side, scene)
    seg2 = segment_person(_grid(both2, intr, cfg), cfg)
    u = seg2.centroid_cam_m[0] / seg2.centroid_cam_m[2] * intr.fx + intr.cx
    u_true = float(np.mean(np.nonzero(body)[1]))
    assert abs(u - u_true) < 0.08 * intr.width


@pytest.mark.parametrize("depth", [
    np.zeros((240, 320), np.float32),
    np.full((240, 320), np.nan, np.float32),
    np.full((240, 320), np.inf, np.float32),
    np.full((240, 320), 3.0, np.float32),           # a flat wall
    np.random.default_rng(0).random((240, 320)).astype(np.float32) * 6,  # noise
])
def test_bad_frames_report_no_person(depth):
    det = KeypointDetector(camera_preset("kinect_v1").scaled(0.5))
    fk = det.process(depth, 0.0, 7)
    assert isinstance(fk, FrameKeypoints)
    assert not fk.person_found and fk.diagnostics["config"] == "no_person"
    assert np.all(np.isnan(fk.points_cam_m)) and not fk.visible.any()
    assert set(fk.diagnostics["timing_s"]) >= {"segment", "template", "skeleton", "occlusion", "export"}
    img = det.overlay()
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8


# -- HNT template (Sec. 3.2.3) --------------------------------------------------------------------
def test_template_finds_head_and_torso(sample_frames):
    clip, gt = sample_frames
    det = KeypointDetector(clip.intrinsics)
    fk = det.process(clip.depth_m(0), 0.0, 0)
    tp = det._last["template"]
    assert tp is not None and tp.accepted
    # torso axis upright, head above the shoulders above the waist (image v grows downwards)
    assert abs(tp.axis[0]) < 0.15 and tp.axis[1] < -0.95
    assert tp.head_centre[1] < tp.shoulder_mid[1] < tp.waist[1]
    g = gt["keypoints_cam_m"][0]
    for name in ("head", "left_shoulder", "right_shoulder", "waist"):
        err = np.linalg.norm(fk.points_cam_m[KEYPOINT_INDEX[name]] - g[KEYPOINT_INDEX[name]])
        print(f"{name}: {100 * err:.1f} cm")
        assert err < 0.08, name


def test_template_search_is_vectorised_and_resolution_free():
    """The same synthetic trunk at two grid scales gives the same metric template."""
    cal = BodyCalibration.from_height(1.7)
    fits = []
    for s in (30.0, 60.0):  # grid pixels per metre
        h, w = int(2.0 * s), int(1.0 * s)
        yy, xx = np.mgrid[0:h, 0:w]
        cx = w / 2
        m = np.zeros((h, w), bool)
        top = 0.1 * s
        m |= (xx - cx) ** 2 + (yy - (top + 0.11 * s)) ** 2 <= (0.075 * s) ** 2            # head
        m |= (np.abs(xx - cx) <= 0.05 * s) & (yy >= top + 0.17 * s) & (yy < top + 0.27 * s)  # neck
        m |= (np.abs(xx - cx) <= 0.16 * s) & (yy >= top + 0.25 * s) & (yy < top + 0.8 * s)   # trunk
        m |= (np.abs(np.abs(xx - cx) - 0.09 * s) <= 0.07 * s) & (yy >= top + 0.8 * s) & (yy < top + 1.7 * s)
        tp = fit_template(m, cal, s, 0.0, None, False, -14.0, np.random.default_rng(1))
        fits.append((tp.head_centre / s, tp.shoulder_mid / s, tp.params[3] / s))
    (h1, s1, w1), (h2, s2, w2) = fits
    assert np.linalg.norm(h1 - h2) < 0.03 and np.linalg.norm(s1 - s2) < 0.03 and abs(w1 - w2) < 0.04
    assert abs(h1[0] - 0.5) < 0.03  # centred


# -- skeleton (Sec. 3.2.4) ------------------------------------------------------------------------
def test_thinning_gives_one_pixel_skeleton_with_end_points():
    m = np.zeros((60, 60), bool)
    m[27:34, 5:55] = True    # horizontal bar
    m[5:55, 27:34] = True    # vertical bar: a plus sign with four arms
    sk = thin(m)
    assert sk.any() and np.all(m[sk])
    # one pixel wide: no 2x2 block fully set
    assert not np.any(sk[:-1, :-1] & sk[1:, :-1] & sk[:-1, 1:] & sk[1:, 1:])
    g = SkeletonGraph.build(sk, np.array([30.0, 30.0]))
    ends = g.endpoints(10)
    assert len(ends) == 4
    tips = g.uv(ends)
    for target in ((5, 30), (54, 30), (30, 5), (30, 54)):
        assert np.min(np.hypot(tips[:, 0] - target[0], tips[:, 1] - target[1])) < 6
    # the distance along the skeleton from the centre reaches ~25 px at the tips
    assert np.all(g.dist[ends] > 18)


def test_tpose_detected_on_tpose_frames_only(sample_frames):
    clip, gt = sample_frames
    n_tpose = int(gt["n_tpose_frames"])
    det = KeypointDetector(clip.intrinsics)
    configs = [det.process(clip.depth_m(i), float(clip.timestamps_s[i]), i).diagnostics["config"]
               for i in range(len(clip))]
    hold = configs[: n_tpose - 15]  # the still hold (the blend into the motion follows)
    assert sum(c == "tpose" for c in hold) >= 0.9 * len(hold)
    assert all(c != "tpose" for c in configs[n_tpose + 5:])
    assert det.calibration is not None and det.calibration.source == "tpose"
    shape = __import__("json").loads(str(gt["body_shape_json"]))
    assert abs(det.calibration.height_m - shape["height_m"]) < 0.06
    assert abs(det.calibration.arm_m - (shape["upper_arm_m"] + shape["forearm_m"] + shape["hand_m"])) < 0.06


# -- whole detector ------------------------------------------------------------------------------
def test_frame_keypoints_contract(sample_frames):
    clip, gt = sample_frames
    det = KeypointDetector(clip.intrinsics, DetectConfig())
    for i in range(3):
        fk = det.process(clip.depth_m(i), float(clip.timestamps_s[i]), i)
    assert fk.person_found and fk.points_cam_m.shape == (14, 3)
    assert fk.diagnostics["config"] in ("tpose", "open", "occluded", "lost")
    assert set(fk.diagnostics["timing_s"]) == {"segment", "template", "skeleton", "occlusion", "export"}
    assert np.all((fk.confidence >= 0) & (fk.confidence <= 1))
    assert fk.visible.sum() >= 12
    assert all(s in ("tpose", "skeleton", "slice", "fit", "predicted", "none") for s in fk.source)
    img = det.overlay()
    assert img.shape == (clip.intrinsics.height, clip.intrinsics.width, 3) and img.dtype == np.uint8
    assert img.std() > 5


def test_upper_body_mode_leaves_legs_empty(sample_frames):
    clip, _ = sample_frames
    det = KeypointDetector(clip.intrinsics, DetectConfig(body="upper"))
    for i in (0, 1, 60):
        fk = det.process(clip.depth_m(i), i / 30.0, i)
        assert np.all(np.isnan(fk.points_cam_m[8:])) and not fk.visible[8:].any()
        assert all(s == "none" for s in fk.source[8:])
        assert np.all(np.isfinite(fk.points_cam_m[:4]))


def test_single_frame_clip_mid_motion_gives_keypoints(tmp_path, sample_frames):
    """Initialisation on any frame where the trunk is found, not only a T-pose: a one-frame clip
    cut from the middle of the motion (no calibration, no history) still yields key-points.
    Bounds: the head within 5 cm (the detector's aim: it needs no calibration), the median of the 14
    key-points within 14 cm (the uncalibrated body's limb lengths are guessed from its stature)."""
    clip, gt = sample_frames
    i = 100
    path = tmp_path / "one"
    write_canonical_clip(path, [clip.depth_m(i)], clip.intrinsics, fps=30.0)
    track = drain(track_clip(open_clip(path)))
    assert isinstance(track, KeypointTrack) and len(track.frames) == 1
    fk = track.frames[0]
    assert fk.person_found and fk.visible.sum() >= 10
    assert np.all(np.isfinite(fk.points_cam_m))
    err = np.linalg.norm(fk.points_cam_m - gt["keypoints_cam_m"][i], axis=1)
    print("single frame errors (cm):", np.round(100 * err, 1))
    assert err[KEYPOINT_INDEX["head"]] < 0.05
    assert np.median(err) < 0.14
    assert track.diagnostics["frames_without_person"] == []
    assert set(track.diagnostics["timing_s"]) >= {"segment", "template", "skeleton", "occlusion", "export"}


def test_tracking_resumes_after_the_person_is_gone(sample_frames):
    clip, gt = sample_frames
    det = KeypointDetector(clip.intrinsics)
    blank = np.zeros((clip.intrinsics.height, clip.intrinsics.width), np.float32)
    seq = [(i, clip.depth_m(i)) for i in range(0, 10)] + [(i, blank) for i in range(10, 40)] \
        + [(i, clip.depth_m(i)) for i in range(40, 50)]
    out = [det.process(d, i / 30.0, i) for i, d in seq]
    assert all(not f.person_found for f in out[10:40])
    assert all(f.person_found for f in out[42:])
    err = np.linalg.norm(out[-1].points_cam_m - gt["keypoints_cam_m"][49], axis=1)
    assert np.median(err) < 0.08


def test_unobserved_keypoints_are_predicted(sample_frames):
    clip, gt = sample_frames
    det = KeypointDetector(clip.intrinsics)
    preds = 0
    for i in range(len(clip)):
        fk = det.process(clip.depth_m(i), float(clip.timestamps_s[i]), i)
        for j in range(14):
            if not fk.visible[j] and fk.source[j] == "predicted":
                preds += 1
                assert np.all(np.isfinite(fk.points_cam_m[j]))
                assert fk.confidence[j] <= 0.6
    assert preds > 0


def test_resolution_independence(tpose_sim):
    """The same T-pose at 176x144 and 640x480 gives the same key-points (parameters in metres)."""
    from depth_mocap.core.motion import load_motion

    motion = load_motion(CMU + "02_07.amc")
    results = []
    for cam, scale in (("sr3000", 1.0), ("kinect_v1", 1.0)):
        det = KeypointDetector(SimulationConfig(camera=cam, scale=scale).intrinsics)
        last = []

        def track(f):
            last[:] = [det.process(f.depth_m, f.time_s, f.index)]

        res = drain(simulate(motion, SimulationConfig(camera=cam, scale=scale, duration_s=0.1, tpose_hold_s=0.5,
                                                      distance_m=3.0, seed=2)), track)
        fk = last[0]
        err = np.linalg.norm(fk.points_cam_m - res.keypoints_cam_m[-1], axis=1)
        print(cam, "errors (cm):", np.round(100 * err, 1))
        results.append(err)
    for err in results:
        assert np.median(err) < 0.06



# -- trunk depth model ----------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(5))
def test_trunk_surface_stays_on_the_trunk_behind_the_arms(seed):
    """The trunk's front surface (limbs.trunk_depth_model) against the simulator's true trunk
    pixels, on a clip where a broad subject's arms and hands cover much of the trunk (swordplay):
    the arms in front must not pull the surface towards the camera, or depth slicing misses the
    forearms lying on it and the shoulders', waist's and hips' depths follow the arms. On every seed
    0-4 of the sensor noise and of the detector's template sampling."""
    from depth_mocap.core.sim import BodyShape
    from depth_mocap.core.sim import scenarios as S

    frames, res = collect(simulate(S.cmu_window("02_07", 180, 300), SimulationConfig(
        camera="kinect_v1", scale=0.5, fps=30.0, tpose_hold_s=0.5, tpose_blend_s=0.5,
        subject=BodyShape.from_height(1.92, 1.3), noise=True, seed=seed)))
    det = KeypointDetector(res.intrinsics)
    det._rng = np.random.default_rng(seed)
    trunk_ids = [BODY_PART_NAMES.index(n) for n in ("chest", "abdomen", "pelvis")]
    bias = []
    for f in frames:
        det.process(f.depth_m, f.time_s, f.index)
        last = det._last
        if last is None or "trunk" not in last:
            continue
        grid, (u0, v0), mask = last["grid"], last["off"].astype(int), last["mask"]
        h, w = mask.shape
        vv, uu = np.mgrid[0:h, 0:w]
        k, (ox, oy) = grid.k, grid.origin  # grid pixel -> the full image pixel at its centre
        fv, fu = oy + (vv + v0) * k + (k - 1) // 2, ox + (uu + u0) * k + (k - 1) // 2
        on_trunk = mask & np.isin(f.label[fv, fu], trunk_ids) & (f.depth_clean_m[fv, fu] > 0)
        if on_trunk.sum() < 10:
            continue
        model = last["trunk"]
        r = model.depth(uu[on_trunk].astype(float), vv[on_trunk].astype(float)) - f.depth_clean_m[fv, fu][on_trunk]
        bias.append(float(np.median(r)))  # metres; < 0: the surface in front of the true trunk
    bias = np.abs(np.array(bias))
    print(f"\nseed {seed}: trunk surface bias on {bias.size} frames: p90 {100 * np.percentile(bias, 90):.1f} cm, "
          f"max {100 * bias.max():.1f} cm")
    assert bias.size >= 50
    # the fitted surface lies on the true trunk within the sensor's depth noise and the skin's
    # curvature (p90 2.5 cm, at most 3.5 cm): the arms in front of it must not pull it forward
    assert np.percentile(bias, 90) < 0.025 and bias.max() < 0.035


def test_template_position_is_predicted_in_fast_motion_only():
    """KeypointDetector._template_to_crop: last frame's template moved on at its image velocity
    when that is over TEMPLATE_MIN_SPEED_M_S, at most TEMPLATE_MAX_STEP_M ahead; slower, or
    without a time, it stays where it was."""
    from depth_mocap.core.detect.template_tracking import TEMPLATE_MAX_STEP_M, TEMPLATE_MIN_SPEED_M_S

    intr = camera_preset("kinect_v1")
    det = KeypointDetector(intr)
    grid = WorkGrid.build(np.zeros((intr.height, intr.width), np.float32), intr, 1)
    det._tpl_full = np.array([100.0, 80.0, 0.0, 20, 30, 0, 10, 8, 0, 5])
    det._tpl_time, det._person_c = 1.0, np.array([0.0, 0.0, 3.0])
    px_per_m = intr.fx / 3.0
    off = np.zeros(2)
    slow = 0.5 * TEMPLATE_MIN_SPEED_M_S * px_per_m  # px / s
    det._tpl_vel = np.array([0.0, -slow])
    assert np.allclose(det._template_to_crop(grid, off, 1.0 + 1 / 30)[:2], [100, 80])
    det._tpl_vel = np.array([0.0, -2.0 * px_per_m])  # rising at 2 m/s (a jump)
    got = det._template_to_crop(grid, off, 1.0 + 1 / 30)
    assert np.allclose(got[:2], [100, 80 - 2.0 * px_per_m / 30])
    assert np.allclose(det._template_to_crop(grid, off)[:2], [100, 80])  # no time: no prediction
    det._tpl_vel = np.array([0.0, -20.0 * px_per_m])  # absurd: capped
    got = det._template_to_crop(grid, off, 1.0 + 1 / 30)
    assert np.isclose(80 - got[1], TEMPLATE_MAX_STEP_M * px_per_m)
    assert np.allclose(det._template_to_crop(grid, off, 1.5)[:2], [100, 80])  # a gap: no prediction
