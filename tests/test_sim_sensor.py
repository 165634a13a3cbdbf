"""Sensor error model of core.sim: noise statistics, quantisation, flying pixels, dropouts, range."""
from __future__ import annotations

import numpy as np
import pytest

from depth_mocap.core.camera import camera_preset
from depth_mocap.core.errors import ConfigError
from depth_mocap.core.sim.render import Boxes, Planes, render_depth
from depth_mocap.core.sim.sensor import SENSOR_PRESETS, SensorModel, frame_rng, sensor_preset, standard_normal_f32


def wall(intr, z):
    return render_depth([Planes([0, 0, 1.0], [z], 3)], intr)


def box_scene(intr):
    """A box 1.5 m away in front of a wall at 3 m: one rectangle of depth discontinuities."""
    return render_depth([Planes([0, 0, 1.0], [3.0], 3),
                         Boxes([0.0, 0.0, 1.5], np.eye(3), [0.25, 0.2, 0.1], 4)], intr)


@pytest.mark.parametrize("name", sorted(SENSOR_PRESETS))
def test_noise_std_on_flat_wall_matches_model(name):
    intr = camera_preset(name)
    sensor = sensor_preset(name).replace(dropout_rate=0.0)
    clean = wall(intr, 2.0)
    noisy = sensor.apply(clean.depth_m, frame_rng(1, 0), clean.label)
    ok = noisy > 0
    assert ok.mean() > 0.99
    err = (noisy - clean.depth_m)[ok].astype(np.float64)
    expected = float(sensor.expected_error_std_m(2.0))
    measured = float(err.std())
    print(f"{name}: measured std {1000 * measured:.2f} mm, model {1000 * expected:.2f} mm, "
          f"bias {1000 * err.mean():+.2f} mm")
    assert abs(measured - expected) < 0.2 * expected
    assert abs(err.mean()) < 0.2 * expected + 1e-3
    # the Gaussian part alone (no quantisation) matches sigma(z)
    pure = sensor.replace(depth_unit_m=0.0, kind="tof")
    e2 = (pure.apply(clean.depth_m, frame_rng(2, 0), clean.label) - clean.depth_m).astype(np.float64)
    assert abs(e2.std() - float(sensor.sigma_m(2.0))) < 0.05 * float(sensor.sigma_m(2.0))


def test_kinect_v1_noise_grows_quadratically_and_is_disparity_quantised():
    s = sensor_preset("kinect_v1")
    assert s.sigma_m(4.0) == pytest.approx(4 * s.sigma_m(2.0))
    assert float(s.sigma_m(2.0)) == pytest.approx(1.425e-3 * 4)
    intr = camera_preset("kinect_v1").scaled(0.25)
    quant = s.replace(sigma_quadratic_per_m=0.0, dropout_rate=0.0, depth_unit_m=0.0)
    z = quant.apply(wall(intr, 3.0).depth_m, frame_rng(0, 0))
    levels = np.unique(z[z > 0])
    fb = s.disparity_focal_px * s.baseline_m
    disp = fb / levels.astype(np.float64)
    np.testing.assert_allclose(disp / s.disparity_step_px, np.rint(disp / s.disparity_step_px), atol=1e-3)
    step = float(np.max(np.abs(z[z > 0] - 3.0)))
    assert step <= 0.5 * float(s.quantisation_step_m(3.0)) * 1.05


def test_same_seed_same_frames_and_noiseless_is_exact():
    intr = camera_preset("kinect_v2")
    clean = box_scene(intr)
    s = sensor_preset("kinect_v2")
    a = s.apply(clean.depth_m, frame_rng(7, 3), clean.label)
    b = s.apply(clean.depth_m, frame_rng(7, 3), clean.label)
    c = s.apply(clean.depth_m, frame_rng(8, 3), clean.label)
    d = s.apply(clean.depth_m, frame_rng(7, 4), clean.label)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c) and not np.array_equal(a, d)
    exact = s.noiseless().replace(min_range_m=0.0, max_range_m=100.0).apply(clean.depth_m, frame_rng(0, 0))
    np.testing.assert_array_equal(exact, clean.depth_m)
    assert a.dtype == np.float32


def test_flying_pixels_appear_only_at_discontinuities():
    intr = camera_preset("kinect_v1").scaled(0.5)
    clean = box_scene(intr)
    s = SensorModel(sigma_const_m=0, sigma_linear=0, depth_unit_m=0, dropout_rate=0, edge_dropout_rate=0,
                    flying_pixel_rate=1.0, max_range_m=10)
    noisy = s.apply(clean.depth_m, frame_rng(0, 0), clean.label)
    changed = np.abs(noisy - clean.depth_m) > 1e-6
    z = clean.depth_m
    # true discontinuities: a neighbour differs by over 0.5 m
    jump = np.zeros_like(changed)
    jump[:, 1:] |= np.abs(np.diff(z, axis=1)) > 0.5
    jump[:, :-1] |= np.abs(np.diff(z, axis=1)) > 0.5
    jump[1:, :] |= np.abs(np.diff(z, axis=0)) > 0.5
    jump[:-1, :] |= np.abs(np.diff(z, axis=0)) > 0.5
    near_jump = jump.copy()
    near_jump[1:, 1:] |= jump[:-1, :-1]
    near_jump[:-1, :-1] |= jump[1:, 1:]
    near_jump[1:, :-1] |= jump[:-1, 1:]
    near_jump[:-1, 1:] |= jump[1:, :-1]
    assert changed.sum() > 100
    assert not np.any(changed & ~near_jump)
    # mixed depths lie between the two surfaces
    v = noisy[changed]
    assert v.min() > 1.4 and v.max() < 3.0
    # the same without labels (discontinuities told from depth alone)
    noisy2 = s.apply(clean.depth_m, frame_rng(0, 0))
    changed2 = np.abs(noisy2 - clean.depth_m) > 1e-6
    assert changed2.sum() > 100 and not np.any(changed2 & ~near_jump)


def test_grazing_floor_is_not_an_edge():
    """A floor seen at a grazing angle changes depth fast from row to row, but has no edges."""
    intr = camera_preset("kinect_v1")
    n = np.array([0.0, -np.cos(np.radians(8)), -np.sin(np.radians(8))])  # camera 1 m above a floor, tilted 8 deg
    clean = render_depth([Planes(-n, 1.0, 20)], intr)  # the floor: n . p = -1 -> (-n) . p = 1
    z = clean.depth_m
    assert z[z > 0].max() > 5  # far floor rows step by many centimetres
    s = sensor_preset("kinect_v1")
    for lab in (clean.label, None):
        edge, jump, _, _ = s.edges(np.where(z < 8, z, 0).astype(np.float32), lab)
        inner = np.zeros_like(jump)
        inner[2:-2, 2:-2] = True
        valid = (z > 0) & (z < 8)
        interior = inner & valid
        interior[:-2] &= valid[2:]  # away from the 8 m cut
        assert jump[interior].mean() < 0.001


def test_dropout_rates():
    intr = camera_preset("kinect_v2")
    clean = wall(intr, 2.0)
    s = SensorModel(sigma_const_m=0, sigma_linear=0, dropout_rate=0.05, edge_dropout_rate=0, flying_pixel_rate=0)
    noisy = s.apply(clean.depth_m, frame_rng(3, 0), clean.label)
    rate = float(np.mean(noisy == 0))
    expected = 1 - np.exp(-0.05)  # draws with replacement
    assert abs(rate - expected) < 0.003, rate
    # edge dropouts remove only edge pixels
    clean = box_scene(intr)
    s = SensorModel(sigma_const_m=0, sigma_linear=0, dropout_rate=0, edge_dropout_rate=0.5, flying_pixel_rate=0,
                    max_range_m=10)
    noisy = s.apply(clean.depth_m, frame_rng(3, 0), clean.label)
    edge, _, _, _ = s.edges(clean.depth_m, clean.label)
    lost = (noisy == 0) & (clean.depth_m > 0)
    assert lost.sum() > 50 and not np.any(lost & ~edge)
    assert 0.4 < lost.sum() / edge.sum() < 0.6


def test_range_limits():
    intr = camera_preset("azure_nfov").scaled(0.25)
    s = sensor_preset("azure_nfov")
    assert not s.apply(wall(intr, 5.0).depth_m, frame_rng(0, 0)).any()  # beyond 3.86 m
    assert not s.apply(wall(intr, 0.3).depth_m, frame_rng(0, 0)).any()  # nearer than 0.5 m
    assert s.apply(wall(intr, 2.0).depth_m, frame_rng(0, 0)).mean() > 1.9


def test_standard_normal_table_statistics():
    x = standard_normal_f32(np.random.default_rng(0), 1_000_000).astype(np.float64)
    assert abs(x.mean()) < 0.005 and abs(x.std() - 1) < 0.005
    assert abs(np.mean(np.abs(x) > 2) - 0.0455) < 0.002


def test_sensor_validation_errors():
    with pytest.raises(ConfigError, match="kind"):
        SensorModel(kind="lidar")
    with pytest.raises(ConfigError, match="non-negative"):
        SensorModel(sigma_const_m=-0.01)
    with pytest.raises(ConfigError, match="probability"):
        SensorModel(dropout_rate=2.0)
    with pytest.raises(ConfigError, match="range"):
        SensorModel(min_range_m=5.0, max_range_m=4.0)
    with pytest.raises(ConfigError, match="absurd"):
        SensorModel(sigma_const_m=3.0)
    with pytest.raises(ConfigError, match="kinect_v1"):
        sensor_preset("kinect_v9")
    with pytest.raises(ConfigError, match="Generator"):
        SensorModel().apply(np.ones((4, 4), np.float32), 0)
