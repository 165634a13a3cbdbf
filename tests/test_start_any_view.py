"""Every method reports a pose from the first frame a person is seen, whatever the view: no T-pose,
side-on, the back to the camera, legs cut off by the image's bottom edge (simulated clips with
ground truth, so the pose can be checked as well as reported)."""
from __future__ import annotations

import numpy as np
import pytest

from depth_mocap.core.keypoints import KEYPOINT_INDEX as K
from depth_mocap.core.motion import load_motion
from depth_mocap.core.pipeline import TrackConfig, track_job
from depth_mocap.core.progress import drain
from depth_mocap.core.sim import SimulationConfig, simulate_to_clip

METHODS = ("features", "lpicp", "icp", "fused")
TRUNK = [K[n] for n in ("head", "waist", "left_shoulder", "right_shoulder")]

#: (name, simulator settings): a walk from mid-stride (no T-pose), seen from the side, from behind,
#: and from in front with the camera so near and low that the image ends above the knees
VIEWS = {
    "side_on": dict(yaw_deg=90.0),
    "from_behind": dict(yaw_deg=180.0),
    "legs_cut_off": dict(distance_m=1.3, camera_height_m=1.3, pitch_deg=0.0),
}


@pytest.fixture(scope="module", params=sorted(VIEWS))
def view_clip(request, tmp_path_factory, cmu_takes):
    motion = load_motion(cmu_takes / "02_01.amc")
    cfg = SimulationConfig(camera="kinect_v1", scale=0.5, start_s=0.6, duration_s=0.4, tpose_hold_s=0.0,
                           tpose_blend_s=0.0, seed=3, **VIEWS[request.param])
    out = tmp_path_factory.mktemp(request.param) / "clip"
    res = drain(simulate_to_clip(motion, out, cfg))
    return request.param, out, res


def _run(clip, method):
    return drain(track_job(clip, TrackConfig(method=method)))


def _trunk_errors(kp, G):
    """(N, 3) errors of head, waist and the shoulders' midpoint (from behind or side-on the left and
    right of a pair may be taken for each other: the midpoint is what the view decides)."""
    sh = np.linalg.norm(kp[:, TRUNK[2:]].mean(1) - G[:, TRUNK[2:]].mean(1), axis=1)
    return np.column_stack((np.linalg.norm(kp[:, K["head"]] - G[:, K["head"]], axis=1),
                            np.linalg.norm(kp[:, K["waist"]] - G[:, K["waist"]], axis=1), sh))


@pytest.mark.parametrize("method", METHODS)
def test_a_pose_from_the_first_frame_in_any_view(view_clip, method):
    name, clip, res = view_clip
    out = _run(clip, method)
    a = out.arrays
    kp = np.asarray(a["keypoints_m"], dtype=np.float64)
    assert np.asarray(a["pose_valid"], bool).all(), f"{name} {method}: frames without a pose"
    assert np.isfinite(kp).all()
    gt = np.load(clip / "ground_truth.npz")
    G, GV = gt["keypoints_cam_m"], gt["keypoints_visible"]
    e = _trunk_errors(kp, G)
    # the first pose stands on what the first frame shows: the trunk within 15 cm, every method
    assert (e[0] < 0.15).all(), (name, method, e[0])
    if method in ("features", "fused"):
        # the key-point methods keep it there: the trunk within a limb's length on every frame and
        # within a trunk's half-depth in the median. (LP-ICP and ICP alone drift off a walker seen
        # side-on or cut off at the thighs within half a second: the reason the thesis fuses them
        # with the key-points, Ch. 6; they are not held to it here)
        assert (e < 0.20).all(), (name, method, np.round(100 * e).astype(int).T)
        med = np.median(e, axis=0)
        assert med[0] < 0.08 and med[2] < 0.08, (name, method, med)
        # the waist side-on is 8-9 cm off in the median (its depth is taken as the front surface's
        # plus the pelvis' half-depth; side-on the surface seen is the hip's side, half a pelvis
        # width away): a known error of the detector, held here to the trunk's half-depth seen
        # from the front and half its width from the side
        assert med[1] < (0.08 if name != "side_on" else 0.12), (name, method, med)
    if name == "legs_cut_off":
        # what the image does not show is not observed: the ankles are below the bottom edge
        assert not GV[:, [K["left_ankle"], K["right_ankle"]]].any()
        obs = np.asarray(a["observed"], bool)
        assert not obs[:, [K["left_ankle"], K["right_ankle"]]].any(), f"{method}: ankles below the image observed"


@pytest.mark.parametrize("method", METHODS)
def test_frames_without_the_person_are_invalid_and_the_run_goes_on(sample_clip, tmp_path, method):
    """Frames where nothing can be said (here: the sensor gave no depth for three frames mid-clip):
    nothing is observed there and every key-point's confidence is 0; the dense methods mark them
    invalid (null key-points), the key-point method bridges a gap this short by prediction
    (``SolveConfig.max_unobserved_s``); tracking carries on after them with every method."""
    from depth_mocap.core.clip import open_clip, write_canonical_clip

    blank = list(range(40, 43))
    with open_clip(sample_clip) as src:
        frames = [np.zeros_like(src.depth_m(i)) if i in blank else src.depth_m(i) for i in range(60)]
        write_canonical_clip(tmp_path / "gap", frames, src.intrinsics, src.fps)
    a = _run(tmp_path / "gap", method).arrays
    valid, obs = np.asarray(a["pose_valid"], bool), np.asarray(a["observed"], bool)
    conf, kp = np.asarray(a["confidence"]), np.asarray(a["keypoints_m"])
    assert len(valid) == 60
    assert not obs[blank].any() and (conf[blank] == 0).all()
    assert valid[:40].all() and valid[43:].all(), np.flatnonzero(~valid)
    if method != "features":
        assert not valid[blank].any()
    assert np.isfinite(kp[valid]).all() and np.isnan(kp[~valid]).all()
