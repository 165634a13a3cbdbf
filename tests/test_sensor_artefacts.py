"""Sensor artefacts of core.sim.sensor (docs/sensors.md), each measured on a rendered scene against
its model value: Kinect v1 disparity quantisation and IR shadow, time-of-flight flying pixels,
multipath, low-signal pixels, the Azure Kinect field-of-view masks and error specification,
RealSense D435 RMS error, border band, edge fattening and dark-cloth holes.

Statistical bounds are five standard errors of the model's own prediction and hold for seeds 0-9.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from depth_mocap.core.camera import CAMERA_PRESETS, camera_preset
from depth_mocap.core.errors import ConfigError
from depth_mocap.core.lens import AZURE_KINECT_DEPTH_FACTORY, lens_preset
from depth_mocap.core.sim.render import Boxes, Capsules, Planes, render_depth
from depth_mocap.core.sim.sensor import (ARTEFACT_PRESETS, SENSOR_PRESETS, SensorModel, fov_mask, frame_rng,
                                         sensor_preset)

SEEDS = range(10)
WALL, CLUTTER, CHEST, PERSON = 18, 19, 2, 20  # scene / body-part label ids of core.sim


def quiet(s: SensorModel, **changes) -> SensorModel:
    """The model with noise, quantisation, flying pixels and random dropouts off, artefacts kept."""
    return s.replace(sigma_const_m=0.0, sigma_linear=0.0, sigma_quadratic_per_m=0.0, depth_unit_m=0.0, kind="tof",
                     dropout_rate=0.0, edge_dropout_rate=0.0, flying_pixel_rate=0.0, **changes)


def wall(intr, z):
    return render_depth([Planes([0, 0, 1.0], [z], WALL)], intr)


def box_on_wall(intr, z_front, z_wall, label=CLUTTER):
    """A box (front face at ``z_front``, 0.5 x 0.4 m) centred on the optical axis before a wall."""
    return render_depth([Planes([0, 0, 1.0], [z_wall], WALL),
                         Boxes([0.0, 0.0, z_front + 0.1], np.eye(3), [0.25, 0.2, 0.1], label)], intr)


def corner(intr, z_crease, concave=True):
    """Two planes at +-45 degrees meeting in a vertical crease on the optical axis at ``z_crease``:
    a concave corner (the crease farthest), or with ``concave=False`` a convex box edge towards the camera."""
    if concave:
        c = math.cos(math.radians(45))
        return render_depth([Planes([[c, 0, c], [-c, 0, c]], [c * z_crease] * 2, [WALL, WALL])], intr)
    rot = np.array([[math.cos(math.radians(45)), 0, math.sin(math.radians(45))], [0, 1, 0],
                    [-math.sin(math.radians(45)), 0, math.cos(math.radians(45))]])
    h = 1.0
    return render_depth([Planes([0, 0, 1.0], [z_crease + 3.0], WALL),
                         Boxes([0.0, 0.0, z_crease + h * math.sqrt(2) / 2 * 1.0], rot, [h / 2, 2.0, h / 2], CLUTTER)],
                        intr)


def output_moments(s: SensorModel, z: float) -> tuple[float, float]:
    """Mean and standard deviation of the output on a frontal surface at ``z`` (noise, disparity and
    depth-unit rounding; no dropouts), over the 65536 equally likely values of the noise table
    (:func:`standard_normal_f32`), with the sensor's own float32 operations: the model's prediction,
    which includes the small bias of rounding the discrete disparity levels to ``depth_unit_m``."""
    from depth_mocap.core.sim import sensor as S

    S.standard_normal_f32(np.random.default_rng(0), 1)
    t = S._NORMAL_TABLE
    v = np.float32(z) + np.float32(s.sigma_m(z)) * t
    if s.kind in ("structured_light", "stereo"):
        fb, step = np.float32(s.disparity_focal_px * s.baseline_m), np.float32(s.disparity_step_px)
        disp = np.rint(fb / (v * step)) * step
        v = (fb / disp).astype(np.float32)
    if s.depth_unit_m > 0:
        unit = np.float32(s.depth_unit_m)
        v = np.rint(v * (np.float32(1.0) / unit)) * unit
    e = v.astype(np.float64) - np.float32(z)
    return float(e.mean()), float(e.std())


def interior_rows(label, lab=CLUTTER, margin=3):
    rows = np.flatnonzero((label == lab).any(axis=1))
    return rows[margin:-margin]


# -- presets ------------------------------------------------------------------------------------------
def test_plain_presets_have_no_artefacts_and_artefact_presets_are_named():
    for name, s in SENSOR_PRESETS.items():
        assert not s.has_artefacts, name
        assert name in CAMERA_PRESETS
    assert set(ARTEFACT_PRESETS) == {"kinect_v1", "kinect_v2", "azure_nfov", "azure_wfov", "realsense_d435"}
    for name, s in ARTEFACT_PRESETS.items():
        assert s.has_artefacts and s.name == name + "+artefacts"
        assert sensor_preset(s.name) is s and sensor_preset(name, artefacts=True) is s
        intr = CAMERA_PRESETS[name]  # the native geometry is the camera preset's
        assert (s.native_width_px, s.native_focal_px) == pytest.approx((intr.width, intr.fx))
    assert sensor_preset("azure_kinect_nfov", artefacts=True) is ARTEFACT_PRESETS["azure_nfov"]
    assert sensor_preset("Azure_Kinect_WFOV") is SENSOR_PRESETS["azure_wfov"]
    base = ARTEFACT_PRESETS["azure_nfov"].without_artefacts()
    assert not base.has_artefacts
    assert base.replace(name="azure_nfov", native_width_px=0, native_focal_px=0,
                        multipath_spread_px=SensorModel().multipath_spread_px) == SENSOR_PRESETS["azure_nfov"]
    with pytest.raises(ConfigError, match="realsense_d435"):
        sensor_preset("sr3000", artefacts=True)


@pytest.mark.parametrize("name", sorted(ARTEFACT_PRESETS))
def test_artefact_presets_are_deterministic_and_noiseless_is_exact(name):
    intr = camera_preset(name).scaled(0.5)
    clean = box_on_wall(intr, 1.2, 2.5, label=CHEST)
    s = ARTEFACT_PRESETS[name]
    a = s.apply(clean.depth_m, frame_rng(3, 1), clean.label)
    b = s.apply(clean.depth_m, frame_rng(3, 1), clean.label)
    c = s.apply(clean.depth_m, frame_rng(4, 1), clean.label)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c) and a.dtype == np.float32
    exact = s.noiseless().replace(min_range_m=0.0, max_range_m=100.0).apply(clean.depth_m, frame_rng(0, 0),
                                                                              clean.label)
    np.testing.assert_array_equal(exact, clean.depth_m)


def test_new_settings_are_validated():
    for bad, match in ((dict(fov_mask="square"), "fov_mask"), (dict(dark_labels=("arm",)), "dark_labels"),
                       (dict(dark_labels=(300,)), "dark_labels"), (dict(occlusion_offset_x_m=2.0), "absurd"),
                       (dict(native_width_px=640), "together"), (dict(dark_hole_rate=1.5), "probability"),
                       (dict(fattening_px=-1), "non-negative"), (dict(occlusion_border=1), "True or False"),
                       (dict(systematic_seed=-1), "systematic_seed"), (dict(kind="sonar"), "stereo")):
        with pytest.raises(ConfigError, match=match):
            SensorModel(**bad)
    with pytest.raises(ConfigError, match="focal"):
        SensorModel(occlusion_offset_x_m=0.075).apply(np.ones((8, 8), np.float32), frame_rng(0, 0))
    assert SensorModel(occlusion_offset_x_m=-0.05).occlusion_offset_x_m == -0.05


# -- Kinect v1: disparity quantisation and the IR shadow ------------------------------------------------
@pytest.mark.parametrize("seed", SEEDS)
def test_kinect_v1_depth_steps_grow_with_depth_squared(seed):
    """Outputs lie on the disparity grid ``f b / (k q)``; the step between neighbouring levels at
    1 m and 3 m is ``q z^2 / (f b)`` to first order (exactly ``f b q / (d (d + q))``)."""
    s = sensor_preset("kinect_v1", artefacts=True).replace(depth_unit_m=0.0, dropout_rate=0.0)
    intr = camera_preset("kinect_v1").scaled(0.25)
    fb, q = s.disparity_focal_px * s.baseline_m, s.disparity_step_px
    steps = {}
    for z in (1.0, 3.0):
        out = s.apply(wall(intr, z).depth_m, frame_rng(seed, 0))
        levels = np.unique(out[out > 0]).astype(np.float64)
        k = fb / (levels * q)
        np.testing.assert_allclose(k, np.rint(k), atol=1e-3)  # on the grid
        near = levels[np.argsort(np.abs(levels - z))[:2]]
        steps[z] = float(abs(near[1] - near[0]))
        d = fb / float(near.max())  # the farther level's disparity
        exact = fb * q / (d * (d + q))
        assert steps[z] == pytest.approx(exact, rel=1e-4)
        first_order = q * float(near.max()) ** 2 / fb
        assert abs(steps[z] / first_order - 1) < 1.5 * q / d
    print(f"seed {seed}: steps {1000 * steps[1.0]:.2f} mm at 1 m, {1000 * steps[3.0]:.1f} mm at 3 m, "
          f"ratio {steps[3.0] / steps[1.0]:.2f} (z^2: 9)")
    assert steps[3.0] / steps[1.0] == pytest.approx(9.0, rel=0.05)


@pytest.mark.parametrize("z_front", [1.0, 1.5, 2.2])
def test_kinect_v1_shadow_side_and_width(z_front):
    """The projector sits 7.5 cm along +x: the shadow lies left of a near edge (smaller u),
    ``f b (1/z1 - 1/z2)`` pixels wide, none on the right."""
    intr = camera_preset("kinect_v1").scaled(0.5)
    z_wall = 3.5
    clean = box_on_wall(intr, z_front, z_wall)
    s = sensor_preset("kinect_v1", artefacts=True)
    f = s.image_focal_px(intr.width)
    gap_px = f * s.occlusion_offset_x_m * (1 / z_front - 1 / z_wall)
    expected = math.ceil(gap_px - 0.01) - 1  # background pixels u with u_edge - u < gap
    out = quiet(s).apply(clean.depth_m, frame_rng(0, 0), clean.label)
    rows = interior_rows(clean.label)
    widths_left, widths_right = [], []
    for r in rows:
        cols = np.flatnonzero(clean.label[r] == CLUTTER)
        left, right = out[r, :cols[0]], out[r, cols[-1] + 1:]
        widths_left.append(int(np.argmax(left[::-1] > 0)))
        widths_right.append(int(np.argmax(right > 0)))
    print(f"box at {z_front} m, wall {z_wall} m: shadow {gap_px:.2f} px model, left {set(widths_left)}, "
          f"right {set(widths_right)}")
    assert set(widths_left) == {expected} and set(widths_right) == {0}
    # the full model: the band is empty for every seed; the same band on the right keeps its pixels
    # but for the edge column's dropouts and random dropouts
    p_right = (s.edge_dropout_rate + (expected - 1) * s.dropout_rate) / expected
    for seed in SEEDS:
        full = s.apply(clean.depth_m, frame_rng(seed, 0), clean.label)
        lost_left, lost_right = [], []
        for r in rows:
            cols = np.flatnonzero(clean.label[r] == CLUTTER)
            lost_left.append(full[r, cols[0] - expected:cols[0]] == 0)
            lost_right.append(full[r, cols[-1] + 1:cols[-1] + 1 + expected] == 0)
        lost_left, lost_right = np.concatenate(lost_left), np.concatenate(lost_right)
        n = lost_right.size
        assert lost_left.all()
        assert lost_right.mean() < p_right + 5 * math.sqrt(p_right * (1 - p_right) / n)


def test_shadow_follows_the_projector_side():
    intr = camera_preset("kinect_v1").scaled(0.5)
    clean = box_on_wall(intr, 1.5, 3.0)
    s = quiet(sensor_preset("kinect_v1", artefacts=True))
    mirrored = s.replace(occlusion_offset_x_m=-s.occlusion_offset_x_m)
    z = clean.depth_m
    np.testing.assert_array_equal(mirrored.occlusion_mask(z[:, ::-1]), s.occlusion_mask(z)[:, ::-1])
    r = intr.height // 2
    cols = np.flatnonzero(clean.label[r] == CLUTTER)
    a, b = s.occlusion_mask(z)[r], mirrored.occlusion_mask(z)[r]
    assert a[cols[0] - 1] and not a[cols[-1] + 1]  # projector at +x: shadow on the left
    assert b[cols[-1] + 1] and not b[cols[0] - 1]  # projector at -x: on the right


def test_real_kinect_v1_gaps_of_shadow_width_have_the_near_surface_on_their_right(kinect_v1_frames):
    """In the 12 real libfreenect frames (not mirrored), gaps in a row between two surfaces whose width
    is within 30 % of the shadow model's ``f b (1/z1 - 1/z2)`` have the nearer surface on their right
    (projector at +x) several times as often as on their left."""
    fb = 580.0 * 0.075
    match = {"right": 0, "left": 0}
    for frame in sorted(kinect_v1_frames.glob("*/frames/000000.png")):
        z = cv2.imread(str(frame), cv2.IMREAD_UNCHANGED).astype(np.float64) / 1000.0
        for row in z:
            idx = np.flatnonzero(row > 0)
            for g in np.flatnonzero(np.diff(idx) > 1):
                a, b = idx[g], idx[g + 1]
                za, zb = row[a], row[b]
                if abs(za - zb) < 0.05 or b - a - 1 > 40:
                    continue
                near_right = zb < za
                model = fb * abs(1 / min(za, zb) - 1 / max(za, zb))
                if 0.7 < (b - a - 1) / model < 1.3:
                    match["right" if near_right else "left"] += 1
    print(f"gaps of the model's width: nearer surface right {match['right']}, left {match['left']}")
    assert match["right"] > 2 * match["left"] and match["right"] > 100


# -- time of flight: flying pixels, multipath, low signal ------------------------------------------------
@pytest.mark.parametrize("name", ["kinect_v2", "azure_nfov", "azure_wfov"])
def test_tof_flying_pixels_lie_only_next_to_depth_edges(name):
    intr = camera_preset(name).scaled(0.5)
    clean = box_on_wall(intr, 1.2, 2.4)
    s = ARTEFACT_PRESETS[name]
    z = clean.depth_m
    jump = np.zeros(z.shape, bool)
    for axis in (0, 1):
        dz = np.abs(np.diff(z, axis=axis)) > 0.5
        sl_a = (slice(None), slice(1, None)) if axis else (slice(1, None), slice(None))
        sl_b = (slice(None), slice(None, -1)) if axis else (slice(None, -1), slice(None))
        jump[sl_a] |= dz
        jump[sl_b] |= dz
    near_jump = cv2.dilate(jump.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    systematic = s.systematic_bias_m(z)
    expected = z + (0 if systematic is None else systematic) + s.multipath_bias_m(z, s.edges(z, clean.label)[1])
    # the noise table stops at 4.3 sigma: beyond 5 sigma plus one output step only a mixed pixel remains
    tol = 5 * s.sigma_m(z) + s.depth_unit_m
    for seed in SEEDS:
        out = s.apply(z, frame_rng(seed, 0), clean.label)
        mixed = (out > 0) & (np.abs(out - expected) > tol)
        assert mixed.sum() > 20, name
        assert not np.any(mixed & ~near_jump)
        v = out[mixed]
        assert v.min() > 1.2 - 0.05 and v.max() < 2.4 + 0.05


def test_multipath_pushes_depth_back_in_a_concave_corner_only():
    s = ARTEFACT_PRESETS["kinect_v2"]
    intr = camera_preset("kinect_v2").scaled(0.5)
    size = 2 * max(1, round(s.multipath_spread_px / 2 * intr.width / s.native_width_px)) + 1
    clean = corner(intr, 2.5)
    bias = s.multipath_bias_m(clean.depth_m)
    crease = intr.width // 2  # the crease runs between the two centre columns (cx = (W - 1) / 2)
    rows = slice(size + 2, -size - 2)  # within the spread of the image border the bias fades
    peak = bias[rows, crease - 1:crease + 1].max(axis=1)
    print(f"crease bias {1000 * peak.min():.2f}-{1000 * peak.max():.2f} mm (model {1000 * s.multipath_corner_m} mm, "
          f"spread {size} px)")
    assert np.all(peak <= s.multipath_corner_m * (1 + 1e-4))
    assert np.all(peak >= s.multipath_corner_m * (1 - 1 / size))
    assert np.all(bias >= 0)
    assert not bias[:, :crease - size - 1].any() and not bias[:, crease + size + 1:].any()  # 0 beyond the spread
    convex = corner(intr, 2.0, concave=False)
    assert not s.multipath_bias_m(convex.depth_m, s.edges(convex.depth_m, convex.label)[1]).any()
    # arm against trunk: a concave crease between two touching capsules; one capsule alone is convex
    trunk = Capsules([[-0.12, -0.4, 2.0]], [[-0.12, 0.4, 2.0]], [0.12], CHEST)
    arm = Capsules([[0.03, -0.4, 1.98]], [[0.03, 0.4, 1.98]], [0.06], 5)  # pressed into the trunk's side
    alone = render_depth([trunk], intr)
    both = render_depth([trunk, arm], intr)
    assert not s.multipath_bias_m(alone.depth_m, s.edges(alone.depth_m, alone.label)[1]).any()
    touching = s.multipath_bias_m(both.depth_m, s.edges(both.depth_m, both.label)[1])
    assert touching.max() > 0.3 * s.multipath_corner_m


@pytest.mark.parametrize("seed", SEEDS)
def test_multipath_bias_measured_in_the_corner(seed):
    """The mean error over the crease columns equals the model's bias there (within 5 standard
    errors of the noise), and is zero far from the crease."""
    s = ARTEFACT_PRESETS["kinect_v2"]
    intr = camera_preset("kinect_v2").scaled(0.5)
    clean = corner(intr, 2.5)
    z = clean.depth_m
    model = s.multipath_bias_m(z)
    out = s.apply(z, frame_rng(seed, 0), clean.label)
    crease = intr.width // 2
    for cols in (slice(crease - 1, crease + 1), slice(5, 25)):
        zone = (out[5:-5, cols] > 0)
        err = (out[5:-5, cols] - z[5:-5, cols])[zone].astype(np.float64)
        want = model[5:-5, cols][zone].astype(np.float64)
        se = float(np.sqrt(np.mean(s.expected_error_std_m(z[5:-5, cols][zone]) ** 2) / err.size))
        print(f"seed {seed}, columns {cols.start}-{cols.stop - 1}: mean error {1000 * err.mean():.2f} mm, "
              f"model {1000 * want.mean():.2f} mm (standard error {1000 * se:.2f} mm)")
        assert abs(err.mean() - want.mean()) < 5 * se, (cols, err.mean(), want.mean(), se)
    assert model[:, crease - 1:crease + 1].mean() > 0.9 * s.multipath_corner_m


@pytest.mark.parametrize("angle_deg", [50, 70, 80, 86])
def test_low_signal_pixels_follow_the_incidence_angle(angle_deg):
    """A plane turned ``angle`` about the vertical through (0, 0, 2 m): pixels with
    ``cos(theta) < (z / low_signal_range)^2`` (theta from the plane's true normal) are lost."""
    s = ARTEFACT_PRESETS["azure_nfov"]
    intr = camera_preset("azure_nfov").scaled(0.5)
    a = math.radians(angle_deg)
    n = np.array([math.sin(a), 0.0, math.cos(a)])
    clean = render_depth([Planes(n, [n @ [0, 0, 2.0]], WALL)], intr)
    z = clean.depth_m.astype(np.float64)
    u = (np.arange(intr.width) - intr.cx) / intr.fx
    v = (np.arange(intr.height) - intr.cy) / intr.fy
    ray = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((1, 1))), -1)
    cos = np.abs(ray @ n) / np.linalg.norm(ray, axis=-1)
    thr = (z / s.low_signal_range_m) ** 2
    inner = (z > 0) & (z < 50)
    inner[:2], inner[-2:], inner[:, :2], inner[:, -2:] = False, False, False, False
    lost = s.low_signal_mask(clean.depth_m)
    sure = inner & (np.abs(cos - thr) > 1e-3)
    predicted = cos < thr
    print(f"{angle_deg} deg: {predicted[sure].mean():.3f} of the plane lost (model)")
    np.testing.assert_array_equal(lost[sure], predicted[sure])
    for seed in SEEDS[:3]:
        out = s.apply(clean.depth_m, frame_rng(seed, 0), clean.label)
        assert not out[sure & predicted].any()


# -- Azure Kinect: field-of-view masks, error specification ------------------------------------------------
def _clipped_area(half_width, x0=0.5):
    """Share of the unit frame inside ``|X - x0| <= half_width(Y)``, integrated over 200000 rows."""
    y = (np.arange(200_000) + 0.5) / 200_000
    h = np.maximum(half_width(y), 0)
    return float(np.mean(np.clip(np.minimum(1, x0 + h) - np.maximum(0, x0 - h), 0, 1)))


def test_nfov_hexagon_mask_area_and_shape():
    from depth_mocap.core.sim import sensor as S

    m = fov_mask("nfov_hexagon", (576, 640))
    area = _clipped_area(lambda y: S._HEX_HALF_X - np.where(y < S._HEX_Y0, S._HEX_SLOPE_TOP * (S._HEX_Y0 - y),
                                                             S._HEX_SLOPE_BOTTOM * (y - S._HEX_Y0)), S._HEX_X0)
    print(f"NFOV hexagon: {100 * m.mean():.2f} % of the frame valid (area {100 * area:.2f} %)")
    assert abs(m.mean() - area) < 2 * (2 * 576 + 2 * 640) / (576 * 640)  # pixelisation along the outline
    assert not m[0, 0] and not m[0, -1] and not m[-1, 0] and not m[-1, -1]  # corners cut
    assert m[300].all() and m[:, 333].all()  # the vertex rows span the frame, the centre column too
    # each slanted side is a straight line: the first valid column per row grows linearly
    first = np.argmax(m[:250], axis=1).astype(float)
    fit = np.polyfit(np.arange(250), first, 1)
    assert np.abs(np.polyval(fit, np.arange(250)) - first).max() < 1.0
    assert fit[0] == pytest.approx(-0.559, abs=0.01)
    half = fov_mask("nfov_hexagon", (288, 320))  # the binned mode: the same shape at half size
    assert abs(half.mean() - m.mean()) < 0.01
    out = ARTEFACT_PRESETS["azure_nfov"].apply(wall(camera_preset("azure_nfov"), 2.0).depth_m, frame_rng(0, 0))
    assert not out[~m].any() and (out[m] > 0).mean() > 0.99


def test_nfov_hexagon_matches_the_real_recording(azure_recording):
    from depth_mocap.core.clip import open_clip

    with open_clip(azure_recording) as clip:
        real = np.zeros((clip.intrinsics.height, clip.intrinsics.width), bool)
        for i in range(len(clip)):
            real |= clip.depth_m(i) > 0
    m = fov_mask("nfov_hexagon", real.shape)
    outside = (real & ~m).mean()
    iou = (real & m).sum() / (real | m).sum()
    print(f"real NFOV frame: {100 * real.mean():.1f} % valid, {100 * outside:.2f} % of the frame valid outside "
          f"the model's hexagon, IoU {iou:.3f}")
    assert outside < 0.002 and iou > 0.9


def test_wfov_circle_mask_is_the_60_degree_field_through_the_lens():
    from depth_mocap.core.sim import sensor as S

    r_ideal = AZURE_KINECT_DEPTH_FACTORY.max_radius
    assert math.degrees(math.atan(r_ideal)) == pytest.approx(60.0, abs=0.2)  # the 120 x 120 deg field
    r_px = 252.0 * float(AZURE_KINECT_DEPTH_FACTORY.distort(np.array([r_ideal]), np.zeros(1))[0][0])
    assert S._WFOV_RADIUS_X * 512 == pytest.approx(r_px, abs=0.5)  # the tangential terms move it < 0.2 px
    m = fov_mask("wfov_circle", (512, 512))
    r = S._WFOV_RADIUS_X
    area = _clipped_area(lambda y: np.sqrt(np.maximum(r * r - (y - 0.5) ** 2, 0)))
    print(f"WFOV circle: radius {r_px:.1f} px, {100 * m.mean():.2f} % valid (area {100 * area:.2f} %)")
    assert abs(m.mean() - area) < 2 * 2 * math.pi * r_px / 512 ** 2
    assert not m[0, 0] and m[256].all()


@pytest.mark.parametrize("name", ["azure_nfov", "azure_wfov"])
def test_azure_error_within_the_specification(name):
    """Random error std <= 17 mm over the operating range; systematic error < 11 mm + 0.1 % of the
    distance (Azure Kinect DK hardware specification), fixed from frame to frame."""
    s = ARTEFACT_PRESETS[name]
    z = np.linspace(s.min_range_m, s.max_range_m, 50)
    assert np.all(s.sigma_m(z) <= 0.017)
    intr = camera_preset(name).scaled(0.5)
    clean = wall(intr, 2.0)
    bound = 0.011 + 0.001 * 2.0
    biases = [quiet(s, fov_mask="").apply(clean.depth_m, frame_rng(seed, 0)) - clean.depth_m for seed in SEEDS]
    for b in biases:
        np.testing.assert_array_equal(b, biases[0])  # a property of the device, not of the frame
    b = biases[0]
    assert np.abs(b).max() <= bound + 1e-6 and np.abs(b).max() > 0.99 * bound
    assert np.abs(np.diff(b, axis=1)).max() < 0.1 * bound  # smooth
    m = fov_mask(s.fov_mask, clean.depth_m.shape)
    for seed in SEEDS:
        out = s.apply(clean.depth_m, frame_rng(seed, 0))
        ok = (out > 0) & m
        resid = (out - clean.depth_m - b)[ok].astype(np.float64)
        want = float(s.expected_error_std_m(2.0))
        assert want == pytest.approx(output_moments(s, 2.0)[1], rel=0.01)
        assert abs(resid.std() / want - 1) < 5 / math.sqrt(2 * resid.size)
        assert abs(resid.mean()) < 5 * want / math.sqrt(resid.size)


# -- RealSense D435: RMS error, border band, edge fattening, dark cloth --------------------------------------
def test_d435_rms_model_is_intels_formula():
    s = sensor_preset("realsense_d435")
    f = 848 / 2 / math.tan(math.radians(87 / 2))
    for z in (0.5, 1.0, 2.0, 4.0):
        assert s.sigma_m(z) == pytest.approx(z * z * 0.08 / (f * 0.050), rel=1e-9)
    assert s.disparity_step_px == 1 / 32 and s.kind == "stereo"


@pytest.mark.parametrize("seed", SEEDS)
def test_d435_rms_error_grows_with_depth_squared(seed):
    s = ARTEFACT_PRESETS["realsense_d435"]
    intr = camera_preset("realsense_d435").scaled(0.5)
    std = {}
    for z in (1.0, 2.0):
        out = s.apply(wall(intr, z).depth_m, frame_rng(seed, int(10 * z)))
        band = math.ceil(s.image_focal_px(intr.width) * s.occlusion_offset_x_m / z - 0.5)
        assert not out[:, :band].any() and (out[:, band] > 0).mean() > 0.98  # the left border band
        e = (out[:, band:] - np.float32(z))[out[:, band:] > 0].astype(np.float64)
        std[z] = e.std()
        mean, want = output_moments(s, z)
        assert want == pytest.approx(float(s.expected_error_std_m(z)), rel=0.01)  # the closed form
        assert abs(std[z] / want - 1) < 5 / math.sqrt(2 * e.size), (z, std[z], want)
        assert abs(e.mean() - mean) < 5 * want / math.sqrt(e.size), (z, e.mean(), mean)
    model_ratio = float(s.expected_error_std_m(2.0) / s.expected_error_std_m(1.0))
    print(f"seed {seed}: RMS {1000 * std[1.0]:.2f} mm at 1 m, {1000 * std[2.0]:.2f} mm at 2 m, ratio "
          f"{std[2.0] / std[1.0]:.3f} (model {model_ratio:.3f}, z^2: 4)")
    assert model_ratio == pytest.approx(4.0, rel=0.01)


@pytest.mark.parametrize("seed", SEEDS)
def test_d435_edge_fattening_and_shadow_widths(seed):
    """Right of a near box: ``k`` background pixels carry the box's depth, then the wall. Left of it:
    ``k`` fattened pixels, then the rest of the second imager's shadow is empty."""
    s = ARTEFACT_PRESETS["realsense_d435"]
    intr = camera_preset("realsense_d435").scaled(0.5)
    z1, z2 = 1.2, 3.0
    clean = box_on_wall(intr, z1, z2)
    k = max(1, round(s.fattening_px * intr.width / s.native_width_px))
    gap = s.image_focal_px(intr.width) * s.occlusion_offset_x_m * (1 / z1 - 1 / z2)
    shadow = math.ceil(gap - 0.01) - 1
    assert shadow > k
    out = s.apply(clean.depth_m, frame_rng(seed, 0), clean.label)
    tol1 = 5 * s.sigma_m(z1) + float(s.quantisation_step_m(z1)) + s.depth_unit_m
    tol2 = 5 * s.sigma_m(z2) + float(s.quantisation_step_m(z2)) + s.depth_unit_m
    fat_r, next_r, fat_l, hole_l = [], [], [], []
    for r in interior_rows(clean.label):
        cols = np.flatnonzero(clean.label[r] == CLUTTER)
        fat_r.append(out[r, cols[-1] + 1:cols[-1] + 1 + k])
        next_r.append(out[r, cols[-1] + 1 + k])
        fat_l.append(out[r, cols[0] - k:cols[0]])
        hole_l.append(out[r, cols[0] - shadow:cols[0] - k])
    fat = np.concatenate(fat_r + fat_l)
    valid = fat > 0
    assert valid.mean() > 0.95 and np.all(np.abs(fat[valid] - z1) < tol1)
    nxt = np.array(next_r)
    assert np.all((nxt == 0) | (np.abs(nxt - z2) < tol2)) and (nxt > 0).mean() > 0.9
    assert not np.concatenate(hole_l).any()


def test_d435_holes_on_dark_labels():
    s = quiet(ARTEFACT_PRESETS["realsense_d435"], dark_labels=(CLUTTER,), dark_patch_fraction=0.0,
              occlusion_offset_x_m=0.0, fattening_px=0.0)
    intr = camera_preset("realsense_d435").scaled(0.5)
    clean = box_on_wall(intr, 1.2, 3.0)
    dark = clean.label == CLUTTER
    p, n = s.dark_hole_rate, int(dark.sum())
    for seed in SEEDS:
        out = s.apply(clean.depth_m, frame_rng(seed, 0), clean.label)
        rate = float((out[dark] == 0).mean())
        assert abs(rate - p) < 5 * math.sqrt(p * (1 - p) / n)
        assert (out[~dark] > 0).all()


def test_d435_dark_patches_cover_their_share_of_the_people():
    s = ARTEFACT_PRESETS["realsense_d435"]
    intr = camera_preset("realsense_d435").scaled(0.5)
    clean = render_depth([Planes([0, 0, 1.0], [3.0], WALL),
                          Boxes([[-0.3, 0.0, 1.6], [0.35, 0.0, 2.0]], np.stack([np.eye(3)] * 2),
                                [[0.2, 0.5, 0.1], [0.2, 0.5, 0.1]], [CHEST, PERSON])], intr)
    person = np.isin(clean.label, (CHEST, PERSON))
    n = int(person.sum())
    cell = s.dark_patch_px * intr.width / s.native_width_px
    masks = []
    for seed in SEEDS:
        dark = s.dark_mask(clean.label, frame_rng(seed, 0))
        assert not np.any(dark & ~person)
        assert int(dark.sum()) == round(s.dark_patch_fraction * n)
        count, _ = cv2.connectedComponents(dark.view(np.uint8))
        assert dark.sum() / (count - 1) > (cell / 2) ** 2  # patches, not scattered pixels
        masks.append(dark)
        out = quiet(s, occlusion_offset_x_m=0.0, fattening_px=0.0).apply(clean.depth_m, frame_rng(seed, 0),
                                                                          clean.label)
        lost = out == 0
        assert not np.any(lost & ~person)
        p = s.dark_patch_fraction * s.dark_hole_rate
        assert abs(lost[person].mean() - p) < 5 * math.sqrt(s.dark_hole_rate * (1 - s.dark_hole_rate) / dark.sum()) \
            * s.dark_patch_fraction + 1 / n
    assert not np.array_equal(masks[0], masks[1])  # patches drawn afresh every frame


# -- lens distortion --------------------------------------------------------------------------------------
def test_kinect_v2_lens_preset_covers_the_image():
    lens = lens_preset("kinect_v2")
    intr = camera_preset("kinect_v2")
    r_corner = math.hypot(intr.width / 2 / intr.fx, intr.height / 2 / intr.fy)
    assert lens.valid_radius > 1.5 * r_corner
    xd, _ = lens.distort(np.array([0.5, r_corner]), np.zeros(2))
    assert np.all(np.isfinite(xd)) and 0.8 < xd[1] / r_corner < 1.0  # barrel at the corners
