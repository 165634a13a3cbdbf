"""Point-cloud preview numerics and the Blender camera model (core side)."""
import numpy as np
import pytest

from depth_mocap.core.camera import CAMERA_PRESETS, Intrinsics, backproject, camera_preset
from depth_mocap.core.errors import CalibrationError, ConfigError
from depth_mocap.core.frames import T_BCAM_CAM, default_T_world_cam, look_at_T_world_cam
from depth_mocap.core.preview import ImportConfig, PreviewConfig, blender_camera_params, preview_points_bcam


def test_backproject_known_pixel():
    intr = Intrinsics(8, 6, 10.0, 12.0, 3.5, 2.5)
    d = np.zeros((6, 8), np.float32)
    d[1, 6] = 2.0
    pts = backproject(d, intr)
    assert pts.shape == (1, 3)
    np.testing.assert_allclose(pts[0], [(6 - 3.5) / 10 * 2, (1 - 2.5) / 12 * 2, 2.0], rtol=1e-6)


def test_preview_points_are_in_blender_camera_frame():
    intr = Intrinsics(8, 6, 10.0, 10.0, 3.5, 2.5)
    d = np.full((6, 8), 2.0, np.float32)
    pts = preview_points_bcam(d, intr, PreviewConfig(stride=1))
    assert pts.shape == (48, 3) and pts.dtype == np.float32
    assert np.all(pts[:, 2] == -2.0)  # Blender cameras look down -z
    # the top-left pixel (v=0, above the centre) is up (+y) in Blender's camera frame
    assert pts[0, 1] > 0 and pts[0, 0] < 0


def test_preview_stride_and_max_depth():
    intr = Intrinsics(8, 6, 10.0, 10.0, 3.5, 2.5)
    d = np.full((6, 8), 2.0, np.float32)
    d[:, 4:] = 5.0
    assert len(preview_points_bcam(d, intr, PreviewConfig(stride=2))) == 12
    assert len(preview_points_bcam(d, intr, PreviewConfig(stride=1, max_depth_m=3.0))) == 24


@pytest.mark.parametrize("bad", [dict(stride=0), dict(stride=1.5), dict(max_depth_m=-1), dict(point_radius_m=0)])
def test_preview_config_rejects_bad_values(bad):
    with pytest.raises(ConfigError):
        PreviewConfig(**bad)


def test_import_config_rejects_bad_values():
    with pytest.raises(ConfigError):
        ImportConfig(camera_height_m=float("nan"))
    with pytest.raises(ConfigError):
        ImportConfig(frame_start=1.5)


def test_intrinsics_validation_messages():
    with pytest.raises(CalibrationError, match="focal"):
        Intrinsics(640, 480, 0.5, 0.5, 320, 240)
    with pytest.raises(CalibrationError, match="finite"):
        Intrinsics(640, 480, float("nan"), 500, 320, 240)
    with pytest.raises(CalibrationError, match="width"):
        Intrinsics(0, 480, 500, 500, 320, 240)
    with pytest.raises(CalibrationError, match="sr3000"):
        camera_preset("nope")


def test_presets_match_their_fields_of_view():
    assert CAMERA_PRESETS["sr3000"].fov_deg == pytest.approx((43.6, 34.6))
    assert (CAMERA_PRESETS["azure_nfov"].width, CAMERA_PRESETS["azure_nfov"].height) == (640, 576)
    half = CAMERA_PRESETS["kinect_v1"].scaled(0.5)
    assert (half.width, half.height) == (320, 240)
    assert half.fov_deg == pytest.approx(CAMERA_PRESETS["kinect_v1"].fov_deg, rel=1e-3)


def test_blender_camera_params_square_pixels():
    intr = Intrinsics(640, 480, 525.0, 525.0, 319.5, 239.5)
    p = blender_camera_params(intr)
    assert p.sensor_fit == "HORIZONTAL"
    assert p.lens_mm == pytest.approx(525.0 * 36.0 / 640)
    assert p.shift_x == pytest.approx(0.0, abs=1e-12) and p.shift_y == pytest.approx(0.0, abs=1e-12)
    assert (p.pixel_aspect_x, p.pixel_aspect_y) == (1.0, 1.0)


def test_frames_conventions():
    np.testing.assert_array_equal(T_BCAM_CAM @ T_BCAM_CAM, np.eye(4))
    T = default_T_world_cam(1.2)
    np.testing.assert_allclose(T[:3, 2], [0, 1, 0])  # optical axis along world +Y
    np.testing.assert_allclose(T[:3, 1], [0, 0, -1])  # image down = world down
    np.testing.assert_allclose(np.linalg.det(T[:3, :3]), 1.0)
    L = look_at_T_world_cam([0, -3, 1], [0, 0, 1])
    np.testing.assert_allclose(L[:3, :3], T[:3, :3], atol=1e-12)
