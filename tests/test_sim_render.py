"""Ray-casting renderer of core.sim: analytic depths, z (not ray length), labels, culling."""
from __future__ import annotations

import numpy as np
import pytest

from depth_mocap.core.camera import Intrinsics, camera_preset
from depth_mocap.core.errors import ConfigError, MocapError
from depth_mocap.core.sim.render import (
    BACKGROUND_LABEL, Boxes, Capsules, Cylinders, DepthRenderer, Ellipsoids, Planes, Spheres, render_depth,
)

INTR = camera_preset("kinect_v1").scaled(0.5)  # 320x240


def ray(intr: Intrinsics, u: float, v: float) -> np.ndarray:
    """float64 ray direction with d_z = 1 through pixel (u, v)."""
    return np.array([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, 1.0])


def sphere_t(d, c, r):
    """Nearest root t of |t d - c| = r (float64), or None."""
    a, b, cc = d @ d, d @ c, c @ c - r * r
    disc = b * b - a * cc
    return None if disc < 0 else (b - np.sqrt(disc)) / a


def capsule_t(d, p0, p1, r):
    """Float64 reference: min over the two end spheres and the clipped cylinder body."""
    ts = [t for t in (sphere_t(d, p0, r), sphere_t(d, p1, r)) if t is not None]
    ax = p1 - p0
    L = np.linalg.norm(ax)
    a_hat = ax / L
    dp = d - (d @ a_hat) * a_hat
    w = -p0 - (-p0 @ a_hat) * a_hat
    A, B, C = dp @ dp, 2 * dp @ w, w @ w - r * r
    disc = B * B - 4 * A * C
    if disc >= 0 and A > 1e-12:
        t = (-B - np.sqrt(disc)) / (2 * A)
        y = (t * d - p0) @ a_hat
        if 0 <= y <= L:
            ts.append(t)
    return min(ts) if ts else None


def test_sphere_depth_is_analytic_z_not_ray_length():
    c, r = np.array([0.3, -0.2, 2.5]), 0.4
    out = render_depth([Spheres(c, r, 3)], INTR)
    assert out.depth_m.dtype == np.float32 and out.depth_m.shape == (240, 320)
    u0, v0 = INTR.fx * c[0] / c[2] + INTR.cx, INTR.fy * c[1] / c[2] + INTR.cy
    checked = 0
    for du in (-20, -7, 0, 5, 18):
        for dv in (-15, 0, 12):
            u, v = int(round(u0)) + du, int(round(v0)) + dv
            t = sphere_t(ray(INTR, u, v), c, r)
            assert t is not None
            assert abs(out.depth_m[v, u] - t) < 1e-4, (u, v, out.depth_m[v, u], t)
            checked += 1
    assert checked == 15
    # z along the optical axis: for an off-axis pixel the ray length is longer than z
    u, v = int(round(u0)) + 18, int(round(v0)) + 12
    d = ray(INTR, u, v)
    assert np.linalg.norm(d * out.depth_m[v, u]) > out.depth_m[v, u] + 1e-3


def test_fronto_parallel_plane_gives_constant_z():
    out = render_depth([Planes([0, 0, 1.0], [2.0], 7)], INTR)
    np.testing.assert_allclose(out.depth_m, 2.0, atol=1e-6)  # not 2 / cos(angle)
    assert np.all(out.label == 7)


def test_tilted_plane_matches_analytic():
    n = np.array([0.2, -0.5, 1.0])
    n /= np.linalg.norm(n)
    p0 = np.array([0.1, 0.0, 3.0])
    out = render_depth([Planes(n, n @ p0, 1)], INTR)
    for u, v in ((0, 0), (319, 239), (160, 120), (50, 200), (300, 20)):
        d = ray(INTR, u, v)
        t = (n @ p0) / (n @ d)
        assert abs(out.depth_m[v, u] - t) < 1e-4


def test_plane_behind_camera_is_not_seen():
    out = render_depth([Planes([0, 0, 1.0], [-1.0], 1)], INTR)
    assert np.all(out.depth_m == 0) and np.all(out.label == BACKGROUND_LABEL)


@pytest.mark.parametrize("p0,p1,r", [
    ((-0.4, 0.0, 2.0), (0.4, 0.1, 2.2), 0.08),     # across the view
    ((0.0, -0.5, 2.5), (0.1, 0.4, 2.0), 0.05),     # mostly vertical, tilted in depth
    ((0.05, 0.02, 1.5), (0.05, 0.02, 2.5), 0.1),   # pointing straight at the camera
])
def test_capsule_matches_float64_reference(p0, p1, r):
    p0, p1 = np.array(p0), np.array(p1)
    out = render_depth([Capsules(p0, p1, r, 4)], INTR)
    hit = out.depth_m > 0
    assert hit.sum() > 50
    vs, us = np.nonzero(np.ones_like(hit))
    rng = np.random.default_rng(0)
    sel = rng.choice(len(vs), 4000, replace=False)
    worst = 0.0
    for v, u in zip(vs[sel], us[sel]):
        t = capsule_t(ray(INTR, u, v), p0, p1, r)
        if t is None:
            assert out.depth_m[v, u] == 0
        else:
            worst = max(worst, abs(out.depth_m[v, u] - t))
    # every covered pixel, too
    for v, u in zip(*np.nonzero(hit)):
        t = capsule_t(ray(INTR, u, v), p0, p1, r)
        assert t is not None
        worst = max(worst, abs(out.depth_m[v, u] - t))
    assert worst < 1e-4, worst
    # a pointing capsule shows its front cap at the centre
    if p0[2] != p1[2] and np.allclose(p0[:2], p1[:2]):
        u, v = int(round(INTR.fx * p0[0] / 1.5 + INTR.cx)), int(round(INTR.fy * p0[1] / 1.5 + INTR.cy))
        assert abs(out.depth_m[v, u] - (1.5 - r)) < 2e-3


def test_ellipsoid_axis_aligned_and_rotated():
    c, s = np.array([0.0, 0.1, 3.0]), np.array([0.3, 0.15, 0.2])
    out = render_depth([Ellipsoids(c, np.eye(3), s, 2)], INTR)
    u, v = INTR.fx * c[0] / c[2] + INTR.cx, INTR.fy * c[1] / c[2] + INTR.cy
    ui, vi = int(round(u)), int(round(v))
    # brute force float64: scale space
    for du, dv in ((0, 0), (10, 3), (-12, -2), (20, 0)):
        d = ray(INTR, ui + du, vi + dv)
        t = sphere_t(d / s, c / s, 1.0)
        assert abs(out.depth_m[vi + dv, ui + du] - t) < 1e-4
    # rotated 30 deg about y then 20 about x
    a, b = np.radians(30), np.radians(20)
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    R = Rx @ Ry
    out = render_depth([Ellipsoids(c, R, s, 2)], INTR)
    M = (R.T) / s[:, None]
    hit = np.nonzero(out.depth_m > 0)
    assert len(hit[0]) > 100
    for v, u in list(zip(*hit))[::7]:
        d = ray(INTR, u, v)
        t = sphere_t(M @ d, M @ c, 1.0)
        assert t is not None and abs(out.depth_m[v, u] - t) < 1e-4


def test_box_and_cylinder_faces():
    box = Boxes([0.0, 0.0, 2.0], np.eye(3), [0.2, 0.3, 0.1], 5)
    out = render_depth([box], INTR)
    assert abs(out.depth_m[120, 160] - 1.9) < 1e-5  # the front face z = 2 - 0.1
    assert out.label[120, 160] == 5
    # cylinder along z: its front cap is a disc at z = 1.8
    cyl = Cylinders([0.0, 0.0, 1.8], [0.0, 0.0, 2.6], 0.2, 6)
    out = render_depth([cyl], INTR)
    assert abs(out.depth_m[120, 160] - 1.8) < 1e-5
    # disc radius: a pixel just inside / outside 0.2 m at z = 1.8
    du_in, du_out = int(0.19 * INTR.fx / 1.8), int(0.215 * INTR.fx / 1.8) + 1
    assert abs(out.depth_m[120, 160 + du_in] - 1.8) < 1e-5
    # outside the front disc, the side wall is seen farther back (or nothing)
    assert out.depth_m[120, 160 + du_out] == 0 or out.depth_m[120, 160 + du_out] > 1.8 + 1e-3
    # cylinder across the view: side surface z = zc - sqrt(r^2 - x^2)
    cyl = Cylinders([-0.3, 0.0, 2.0], [0.3, 0.0, 2.0], 0.1, 6)
    out = render_depth([cyl], INTR)
    for v in (118, 120, 123):
        d = ray(INTR, 160, v)
        # (t d_y)^2 + (t - 2)^2 = r^2
        a, b, cc = d[1] ** 2 + 1, -4.0, 4.0 - 0.01
        t = (-b - np.sqrt(b * b - 4 * a * cc)) / (2 * a)
        assert abs(out.depth_m[v, 160] - t) < 1e-4


def test_z_buffer_and_labels():
    groups = [Planes([0, 0, 1.0], [3.0], 9), Spheres([0.0, 0.0, 2.0], 0.3, 1), Spheres([0.0, 0.0, 1.6], 0.1, 2)]
    out = render_depth(groups, INTR)
    assert out.label.dtype == np.int8
    assert out.label[120, 160] == 2 and abs(out.depth_m[120, 160] - 1.5) < 1e-3
    assert out.label[0, 0] == 9 and abs(out.depth_m[0, 0] - 3.0) < 1e-6
    # the big sphere visible around the small one
    v, u = 120, 160 + int(0.2 * INTR.fx / 2.0)
    assert out.label[v, u] == 1
    # order of the groups does not matter
    out2 = render_depth(groups[::-1], INTR)
    np.testing.assert_array_equal(out.depth_m, out2.depth_m)
    np.testing.assert_array_equal(out.label, out2.label)
    assert render_depth(groups, INTR, with_labels=False).label is None


def test_bbox_culling_matches_brute_force_hit_mask():
    """The analytic image boxes never cut a primitive: compare with a float64 full-image cast."""
    intr = camera_preset("sr3000")
    rng = np.random.default_rng(5)
    c = np.column_stack((rng.uniform(-0.8, 0.8, 12), rng.uniform(-0.6, 0.6, 12), rng.uniform(1.0, 4.0, 12)))
    r = rng.uniform(0.05, 0.4, 12)
    out = render_depth([Spheres(c, r, 0)], intr)
    us, vs = np.meshgrid(np.arange(intr.width), np.arange(intr.height))
    d = np.stack(((us - intr.cx) / intr.fx, (vs - intr.cy) / intr.fy, np.ones_like(us, float)), -1)
    ref = np.full(us.shape, np.inf)
    for ck, rk in zip(c, r):
        a = np.sum(d * d, -1)
        b = d @ ck
        disc = b * b - a * (ck @ ck - rk * rk)
        t = np.where(disc >= 0, (b - np.sqrt(np.maximum(disc, 0))) / a, np.inf)
        ref = np.minimum(ref, t)
    ref_hit = np.isfinite(ref)
    mism = (out.depth_m > 0) != ref_hit
    assert mism.sum() <= 2  # only grazing pixels may differ by rounding
    both = ref_hit & (out.depth_m > 0)
    assert np.max(np.abs(out.depth_m[both] - ref[both])) < 2e-3


def test_transform_and_partly_behind_camera():
    T_cam_world = np.eye(4)
    T_cam_world[:3, 3] = [0.0, 0.0, 1.0]  # world origin 1 m in front of the camera
    out = DepthRenderer(INTR).render([Spheres([0, 0, 1.0], 0.25, 1)], T_cam_world)
    assert abs(out.depth_m[120, 160] - 1.75) < 1e-4
    # a capsule reaching behind the camera renders its visible part without error
    cap = Capsules([0.3, 0.0, -1.0], [0.3, 0.0, 3.0], 0.05, 2)
    out = render_depth([cap], INTR)
    assert (out.depth_m > 0).sum() > 20 and out.depth_m[out.depth_m > 0].min() >= 0.05
    # fully behind or outside the image: nothing, no error
    out = render_depth([Spheres([0, 0, -2.0], 0.5, 1), Spheres([30.0, 0, 2.0], 0.5, 1),
                        Boxes([0, 0, -3.0], np.eye(3), [0.5, 0.5, 0.5], 1)], INTR)
    assert not out.depth_m.any()


def test_malformed_primitives_raise_config_error():
    with pytest.raises(ConfigError, match="shape"):
        Spheres(np.zeros((2, 2)), [0.1, 0.1], 0)
    with pytest.raises(ConfigError, match="positive"):
        Spheres([0, 0, 1.0], -0.1, 0)
    with pytest.raises(ConfigError, match="NaN"):
        Capsules([0, 0, np.nan], [0, 0, 1.0], 0.1, 0)
    with pytest.raises(ConfigError, match="labels"):
        Spheres([0, 0, 1.0], 0.1, 300)
    with pytest.raises(ConfigError, match="zero length"):
        Planes([0, 0, 0.0], 1.0, 0)
    with pytest.raises(ConfigError, match="cannot render"):
        render_depth(["sphere"], INTR)
    with pytest.raises(MocapError):
        DepthRenderer("kinect_v1")
