"""Lens distortion: the readers' coefficients, the model against OpenCV, the undistortion map,
bad coefficients, the real Azure Kinect recording, and the gain near the borders in the simulator."""
from __future__ import annotations

import json
import warnings

import cv2
import numpy as np
import pytest

from depth_mocap.core.camera import Intrinsics, camera_preset
from depth_mocap.core.clip import MemoryClip, open_clip, undistort_clip, write_canonical_clip
from depth_mocap.core.clip.convert import to_canonical
from depth_mocap.core.clip.mkv import azure_depth_intrinsics
from depth_mocap.core.errors import CalibrationError, ConfigError
from depth_mocap.core.lens import (AZURE_KINECT_DEPTH_FACTORY, DistortionWarning, LensDistortion,
                                   UnsupportedDistortionError, distort_pixels, ideal_intrinsics, lens_distortion,
                                   undistort_map, undistort_pixels)
from depth_mocap.core.progress import drain

from cmu_data import needs_cmu


AZURE_DICT = {"model": "BrownConrady", "k1": 0.5479397773742676, "k2": -0.020971370860934258,
              "k3": -0.002652231603860855, "k4": 0.8896790742874146, "k5": 0.08613020926713943,
              "k6": -0.013910384848713875, "codx": 0.0, "cody": 0.0, "p2": -7.210415787994862e-05,
              "p1": 2.0557534298859537e-05, "metric_radius": 1.739999771118164}
K1 = np.eye(3)


def _grid(n=2000, r=1.2, seed=0):
    return np.random.default_rng(seed).uniform(-r, r, (n, 2)) / np.sqrt(2)


def _project_cv(xy, coeffs):
    pts = np.c_[xy, np.ones(len(xy))]
    out, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K1, coeffs)
    return out[:, 0]


# -- coefficients of the readers ------------------------------------------------------------
def test_azure_mkv_dict_converts_to_opencv_order_and_matches_cv2():
    lens = lens_distortion(AZURE_DICT, "rec.mkv")
    assert lens.model == "brown_conrady" and lens.max_radius == pytest.approx(1.74, abs=1e-6)
    d = AZURE_DICT
    np.testing.assert_array_equal(lens.opencv_coeffs(),
                                  [d["k1"], d["k2"], d["p1"], d["p2"], d["k3"], d["k4"], d["k5"], d["k6"]])
    assert (lens.coeffs, lens.max_radius) == (AZURE_KINECT_DEPTH_FACTORY.coeffs, AZURE_KINECT_DEPTH_FACTORY.max_radius)
    xy = _grid()
    np.testing.assert_allclose(np.c_[lens.distort(xy[:, 0], xy[:, 1])], _project_cv(xy, lens.opencv_coeffs()),
                               atol=1e-12)
    again = lens_distortion(lens.as_dict())
    assert (again.model, again.coeffs, again.centre, again.max_radius) == (lens.model, lens.coeffs, lens.centre,
                                                                          lens.max_radius)


def test_azure_rational_6kt_has_half_the_opencv_xy_tangential_term():
    lens = lens_distortion({**AZURE_DICT, "model": "Rational6KT", "p1": 3e-3, "p2": -2e-3})
    bc = lens_distortion({**AZURE_DICT, "p1": 3e-3, "p2": -2e-3})
    x, y = _grid(200).T
    dx = np.subtract(*[m.distort(x, y)[0] for m in (bc, lens)])
    dy = np.subtract(*[m.distort(x, y)[1] for m in (bc, lens)])
    np.testing.assert_allclose(dx, 3e-3 * x * y, atol=1e-15)  # Azure SDK: 2 xy p1 (BrownConrady) vs xy p1
    np.testing.assert_allclose(dy, -2e-3 * x * y, atol=1e-15)
    with pytest.raises(CalibrationError, match="no OpenCV equivalent"):
        lens.opencv_coeffs()


def test_rosbag_dicts_convert():
    pb = lens_distortion({"model": "plumb_bob", "D": [0.1, -0.2, 0.001, 0.002, 0.01]}, "rs.bag")
    assert pb.model == "brown_conrady"
    np.testing.assert_array_equal(pb.opencv_coeffs(), [0.1, -0.2, 0.001, 0.002, 0.01, 0, 0, 0])
    rp = lens_distortion({"model": "rational_polynomial", "D": [0.1, -0.2, 0.001, 0.002, 0.01, 0.05, -0.01, 0.002]})
    xy = _grid(500, 0.9)
    for lens in (pb, rp):
        np.testing.assert_allclose(np.c_[lens.distort(*xy.T)], _project_cv(xy, lens.opencv_coeffs()), atol=1e-12)
    rs = lens_distortion({"model": "Brown Conrady", "D": [0.1, -0.2, 0.001, 0.002, 0.01]})  # RealSense's name
    assert rs.coeffs == pb.coeffs
    eq = lens_distortion({"model": "equidistant", "D": [-0.01, 0.02, -0.005, 0.001]})
    assert eq.model == "kannala_brandt"
    pts = np.c_[xy, np.ones(len(xy))][:, None]
    ref, _ = cv2.fisheye.projectPoints(pts, np.zeros(3), np.zeros(3), K1, eq.opencv_coeffs())
    np.testing.assert_allclose(np.c_[eq.distort(*xy.T)], ref[:, 0], atol=1e-10)
    # RealSense D4xx depth streams state Brown Conrady with zeros: nothing to undo
    assert lens_distortion({"model": "Brown Conrady", "D": [0.0] * 5}) is None
    assert lens_distortion({"model": "none", "D": [0.0] * 5}) is None
    assert lens_distortion(None) is None


# -- inverse and map ------------------------------------------------------------------------
@pytest.mark.parametrize("lens", [AZURE_KINECT_DEPTH_FACTORY,
                                  LensDistortion("rational_6kt", AZURE_KINECT_DEPTH_FACTORY.coeffs, (0.01, -0.02), 1.7),
                                  LensDistortion("brown_conrady", (0.1, -0.2, 0.001, 0.002, 0.01, 0, 0, 0)),
                                  LensDistortion("kannala_brandt", (-0.01, 0.02, -0.005, 0.001))])
def test_distort_then_undistort_is_sub_micro_pixel(lens):
    intr = camera_preset("azure_nfov")
    r = min(lens.valid_radius, 1.0)
    uv = np.c_[intr.fx, intr.fy] * _grid(3000, r) + np.c_[intr.cx, intr.cy]
    back = undistort_pixels(distort_pixels(uv, intr, lens), intr, lens)
    err = np.abs(back - uv).max()
    print(f"\n{lens.model}: round trip within {err:.2e} px over {len(uv)} points up to radius {r:.2f}")
    assert err < 1e-6


def test_undistort_agrees_with_cv2_undistort_points():
    intr = camera_preset("azure_nfov")
    K = np.array([[intr.fx, 0, intr.cx], [0, intr.fy, intr.cy], [0, 0, 1.0]])
    lens = AZURE_KINECT_DEPTH_FACTORY
    uv = np.random.default_rng(1).uniform([0, 0], [intr.width - 1, intr.height - 1], (500, 2))
    ours = undistort_pixels(uv, intr, lens)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    ref = cv2.undistortPointsIter(uv[:, None], K, lens.opencv_coeffs(), None, K, crit)[:, 0]
    assert np.abs(ours - ref).max() < 1e-4


def test_undistort_map_round_trip_on_a_synthetic_image():
    """A depth image whose value encodes the source pixel: every ideal pixel must take the value of
    the source pixel nearest to distort(its ray), and be 0 only outside the sensor."""
    intr = camera_preset("azure_nfov").scaled(0.5)
    lens = AZURE_KINECT_DEPTH_FACTORY
    m = undistort_map(intr, lens)
    assert undistort_map(intr, lens) is m  # computed once per (camera, lens)
    v, u = np.mgrid[0:intr.height, 0:intr.width]
    code = (1 + v * intr.width + u).astype(np.float32) * np.float32(1e-4)  # exact in float32
    out = m.apply(code)
    idl = m.ideal
    assert (idl.fx, idl.fy) == (intr.fx, intr.fy) and idl.width > intr.width and idl.height > intr.height
    vv, uu = np.mgrid[0:idl.height, 0:idl.width]
    src = distort_pixels(np.stack(((uu - idl.cx) / idl.fx * intr.fx + intr.cx,
                                   (vv - idl.cy) / idl.fy * intr.fy + intr.cy), -1), intr, lens)
    got = np.rint(out / np.float32(1e-4)).astype(int) - 1
    ok = out > 0
    assert ok.mean() > 0.95 and np.array_equal(ok, m.valid)
    gu, gv = got[ok] % intr.width, got[ok] // intr.width
    assert np.abs(gu - src[ok][:, 0]).max() <= 0.5 + 1e-3 and np.abs(gv - src[ok][:, 1]).max() <= 0.5 + 1e-3
    # the ideal camera sees the sensor's whole centre lines
    row = out[int(round(idl.cy))]
    assert row[0] > 0 and row[-1] > 0


def test_undistorted_plane_is_flat_and_raw_pinhole_is_curved():
    """A wall at 2 m rendered through the lens: z is the same in both images; back-projected as a
    pinhole, the raw frame's wall is 2 m everywhere too (z), but its points lie on wrong rays: the
    undistorted frame's points of a tilted plane fit the plane, the raw ones do not."""
    from depth_mocap.core.camera import backproject
    from depth_mocap.core.sim.render import Planes
    from depth_mocap.core.sim.simulate import _LensSampler, DepthRenderer

    intr = camera_preset("azure_nfov").scaled(0.5)
    n = np.array([0.3, 0.0, 1.0]) / np.linalg.norm([0.3, 0.0, 1.0])  # tilted wall, 2 m away on the axis
    offset = 2.0 * n[2]
    sampler = _LensSampler(intr, AZURE_KINECT_DEPTH_FACTORY, 2)
    res = sampler.sample(DepthRenderer(sampler.canvas).render([Planes(n[None], np.array([offset]), np.array([1]))],
                                                              None, True))
    clip = MemoryClip([res.depth_m], intr, distortion=AZURE_KINECT_DEPTH_FACTORY.as_dict())
    und, report = undistort_clip(clip)
    assert report.applied and und.intrinsics == report.ideal
    p99 = {}
    for name, c in (("undistorted", und), ("raw pinhole", clip)):
        P = backproject(c.depth_m(0), c.intrinsics).astype(np.float64)
        p99[name] = float(np.percentile(np.abs(P @ n - offset), 99))
        print(f"\n{name}: distance of the back-projected points from the wall, 99th percentile {100 * p99[name]:.2f} cm")
    assert p99["undistorted"] < 0.005 and p99["raw pinhole"] > 0.05


# -- bad coefficients ---------------------------------------------------------------------
@pytest.mark.parametrize("bad, match", [
    ({**AZURE_DICT, "k1": float("nan")}, "not all finite"),
    ({"model": "plumb_bob", "D": [0.1, float("nan"), 0, 0, 0]}, "not all finite"),
    ({"model": "plumb_bob", "D": [1e6, 0, 0, 0, 0]}, "absurd"),
    ({"model": "plumb_bob", "D": [-20.0, 0, 0, 0, 0]}, "fold"),
    ({"model": "plumb_bob", "D": [0.1, 0, 0, 0, 0, 0, 0, 0, 0.3]}, "at most 8"),
    ({"model": "plumb_bob", "D": ["x", 0, 0, 0, 0]}, "not numbers"),
])
def test_bad_coefficients_are_a_clear_error(bad, match):
    with pytest.raises(CalibrationError, match=match):
        lens_distortion(bad, "rec")
    clip = MemoryClip([np.ones((48, 64), np.float32)], Intrinsics(64, 48, 50, 50, 31.5, 23.5), distortion=bad)
    with pytest.raises(CalibrationError, match=match):
        undistort_clip(clip)


def test_unknown_model_warns_naming_it_and_runs_on_the_pinhole():
    with pytest.raises(UnsupportedDistortionError, match="'fov'"):
        lens_distortion({"model": "fov", "D": [0.9]})
    clip = MemoryClip([np.ones((48, 64), np.float32)], Intrinsics(64, 48, 50, 50, 31.5, 23.5),
                      distortion={"model": "Inverse Brown Conrady", "D": [0.1, 0, 0, 0, 0]})
    with pytest.warns(DistortionWarning, match="Inverse Brown Conrady"):
        out, report = undistort_clip(clip)
    assert out is clip and not report.applied and "not supported" in report.reason
    with pytest.raises(UnsupportedDistortionError, match="Polynomial3K"):
        lens_distortion({**AZURE_DICT, "model": "Polynomial3K"})


def test_simulator_lens_setting_is_checked():
    from depth_mocap.core.sim import SimulationConfig

    with pytest.raises(ConfigError, match="azure_kinect"):
        SimulationConfig(lens="kinect_v9")
    with pytest.raises(ConfigError, match="lens_oversample"):
        SimulationConfig(lens="azure_kinect", lens_oversample=9)


# -- the real Azure Kinect recording ------------------------------------------------------
def test_real_azure_recording_is_undistorted(tmp_path, capsys, azure_recording):
    with open_clip(azure_recording) as clip:
        lens = lens_distortion(clip.distortion, str(azure_recording))
        assert lens.model == "brown_conrady" and lens.coeffs == AZURE_KINECT_DEPTH_FACTORY.coeffs
        und, report = undistort_clip(clip)
        assert report.applied and report.source == clip.intrinsics and und.distortion is None
        i = und.intrinsics
        assert (i.fx, i.fy) == (clip.intrinsics.fx, clip.intrinsics.fy)
        assert 700 < i.width < 800 and 600 < i.height < 700  # the sensor's ~75 x 65 deg field as a pinhole
        assert 70 < i.fov_deg[0] < 80 and 62 < i.fov_deg[1] < 72
        raw, d = clip.depth_m(0), und.depth_m(0)
        m = und.undistort_map
        # every ideal pixel holds the raw depth of the pixel nearest to its distorted position
        vv, uu = np.nonzero(m.valid)
        src = distort_pixels(np.c_[(uu - i.cx) / i.fx * clip.intrinsics.fx + clip.intrinsics.cx,
                                   (vv - i.cy) / i.fy * clip.intrinsics.fy + clip.intrinsics.cy], clip.intrinsics, lens)
        su, sv = np.rint(src).astype(int).T
        inside = (su >= 0) & (su < raw.shape[1]) & (sv >= 0) & (sv < raw.shape[0])
        agree = d[vv[inside], uu[inside]] == raw[sv[inside], su[inside]]
        assert agree.mean() > 0.999  # (ties at exactly half a pixel may round either way)
        valid_raw, valid_und = (raw > 0).sum(), (d > 0).sum()
        print(f"\nreal recording: {report.reason}; valid pixels {valid_raw} raw, {valid_und} undistorted")
        assert valid_und > 0.9 * valid_raw
    # conversion keeps the lens with the recorded frames, and the canonical clip undistorts the same way
    with open_clip(azure_recording) as clip:
        conv = drain(to_canonical(clip, tmp_path / "conv"))
    assert conv.distortion["model"] == "BrownConrady" and lens_distortion(conv.distortion).coeffs == lens.coeffs
    und2, rep2 = undistort_clip(conv)
    assert rep2.applied and und2.intrinsics == i
    np.testing.assert_array_equal(und2.depth_m(0), d)
    # the command line says it is applied
    from depth_mocap.cli import main

    assert main(["info", str(azure_recording)]) == 0
    out = capsys.readouterr().out
    assert "applied when tracking" in out and "not applied" not in out


def test_canonical_clip_round_trips_its_distortion(tmp_path):
    intr = Intrinsics(64, 48, 50, 50, 31.5, 23.5)
    c = write_canonical_clip(tmp_path / "c", [np.ones((48, 64), np.float32)], intr, 30.0)
    assert c.distortion is None and not undistort_clip(c)[1].applied
    from depth_mocap.core.clip import CanonicalClipWriter

    w = CanonicalClipWriter(tmp_path / "d", intr, 30.0, distortion=AZURE_KINECT_DEPTH_FACTORY.as_dict())
    w.write(np.ones((48, 64), np.float32))
    c = open_clip(tmp_path / "d")
    assert json.loads((tmp_path / "d" / "camera.json").read_text())["distortion"]["model"] == "brown_conrady"
    assert lens_distortion(c.distortion).coeffs == AZURE_KINECT_DEPTH_FACTORY.coeffs
    assert undistort_clip(c)[1].applied


# -- the gain near the borders, in the simulator ------------------------------------------
@needs_cmu
def test_distorted_clip_carries_its_lens_and_keypoint_pixels_are_distorted():
    from depth_mocap.core.sim import scenarios as S, simulate_in_memory

    sc = S.build_scenario("subject_near_border", camera="azure_wfov", distance_m=2.2)
    m = sc.motion.slice(0, 3)
    clip, res = simulate_in_memory(m, sc.config.replace(tpose_hold_s=0.0, tpose_blend_s=0.0))
    assert lens_distortion(clip.distortion).coeffs == AZURE_KINECT_DEPTH_FACTORY.coeffs and res.lens is not None
    kp = res.keypoints_cam_m
    pin = np.stack((res.intrinsics.fx * kp[..., 0] / kp[..., 2] + res.intrinsics.cx,
                    res.intrinsics.fy * kp[..., 1] / kp[..., 2] + res.intrinsics.cy), -1)
    np.testing.assert_allclose(res.keypoints_uv_px, distort_pixels(pin, res.intrinsics, res.lens), atol=1e-9)
    assert res.keypoints_visible.mean() > 0.8
    off_axis = np.degrees(np.arctan(np.hypot(kp[..., 0], kp[..., 1]) / kp[..., 2]))
    assert off_axis.max() > 35  # far out in the 120 degree field


@needs_cmu
@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_undistortion_is_more_accurate_near_the_borders(seed):
    """WFOV 2x2 binned at half size (256x256), the subject's outer joint 14 px from the right border.

    Bound from the geometry: without undistortion, a border key-point is back-projected on the ray
    of its distorted pixel, ``geometric_m`` away from where it is; the undistorted track must beat the
    pinhole one there by at least half that (the detector's own error, a few cm, may eat the rest)."""
    from depth_mocap.core.evaluate_lens import lens_errors
    from depth_mocap.core.sim import scenarios as S, simulate_in_memory

    sc = S.build_scenario("subject_near_border", camera="azure_wfov", distance_m=2.2, tpose_hold_s=0.3,
                          tpose_blend_s=0.3)
    m = sc.motion.slice(0, 24)
    clip, res = simulate_in_memory(m, sc.config.replace(seed=seed))
    e = lens_errors(clip, res, sc.config.lens_model, skip_frames=sc.n_tpose_frames)
    border = e.truth_visible & (e.theta_deg >= 30.0)
    assert border.sum() >= 50
    med = {k: float(np.nanmedian(np.where(border & e.found[k], e.error_m[k], np.nan))) for k in e.error_m}
    geo = float(np.median(e.geometric_m[border]))
    print(f"\nseed {seed}: {border.sum()} key-points >= 30 deg off axis, lens displacement {100 * geo:.1f} cm; "
          f"median error undistorted {100 * med['undistorted']:.1f} cm, not undistorted {100 * med['pinhole']:.1f} cm")
    assert geo > 0.10
    assert med["pinhole"] - med["undistorted"] >= 0.5 * geo
