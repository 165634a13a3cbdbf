"""The detector's compiled kernels (core.detect.accel): the numba and numpy backends agree to the bit.

The numba backend is the one the extension bundles (not on macOS x86-64, which has no numba
wheels); the numpy + scipy backend is the fallback. Key-points must not depend on which one runs,
so every test here compares them exactly (equal floats, equal arrays): the pixel graphs and their
geodesic distances (core.detect.graphs), the template scorer (core.detect.template) and whole
simulated clips. The thinning's kernel is tested with the other thinning tests
(test_detect_fastpaths.py).
"""
from __future__ import annotations

import math
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from depth_mocap.core.detect import DetectConfig, KeypointDetector
from depth_mocap.core.detect import template_model as tpl
from depth_mocap.core.detect.body import BodyCalibration
from depth_mocap.core.detect import accel
from depth_mocap.core.detect.accel import BACKENDS, use_backend
from depth_mocap.core.detect.graphs import NO_PREDECESSOR, PixelGraph, geodesic_min, grid_graph, shortest_path_tree
from depth_mocap.core.sim import SimulationConfig, simulate_in_memory
from depth_mocap.core.sim.scenarios import cmu_window


def _blobs(rng, h, w, sigma=2.0, level=0.45):
    return cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), sigma) > level


def _random_graph_inputs(rng):
    h, w = (int(x) for x in rng.integers(3, 60, 2))
    m = _blobs(rng, h, w, float(rng.uniform(1.0, 3.0)), float(rng.uniform(0.4, 0.55)))
    vs, us = np.nonzero(m)
    # depths like a body's (metres), with jumps that max_step cuts
    pts = np.column_stack((us * 0.02, vs * 0.02, 2.0 + rng.normal(0, 0.02, vs.size)
                           + 0.3 * (rng.random(vs.size) < 0.05)))
    labels = rng.integers(1, 4, vs.size)
    return m, vs, us, pts, labels


def test_the_backends_build_the_same_graph_arrays():
    rng = np.random.default_rng(11)
    n_edges = 0
    for trial in range(150):
        m, vs, us, pts, labels = _random_graph_inputs(rng)
        for args in ((), (pts,), (pts, 0.05), (pts, 0.05, labels), (None, np.inf, labels), (pts.astype(np.float32), 0.05)):
            got = {}
            for b in BACKENDS:
                with use_backend(b):
                    got[b] = grid_graph(vs, us, m.shape, *args)
            a, c = got["numba"], got["numpy"]
            assert a.n == c.n == vs.size
            for field in ("indptr", "indices", "data"):
                x, y = getattr(a, field), getattr(c, field)
                assert x.dtype == y.dtype and np.array_equal(x, y), (trial, field, len(args))
            n_edges += a.data.size
    assert n_edges > 100_000  # the graphs were not trivially empty


def test_the_backends_give_the_same_geodesic_distances():
    rng = np.random.default_rng(12)
    n_inf = n_fin = 0
    for trial in range(200):
        m, vs, us, pts, labels = _random_graph_inputs(rng)
        if vs.size == 0:
            continue
        G = grid_graph(vs, us, m.shape, pts, 0.05, labels if trial % 2 else None)
        k = int(rng.integers(0, 6))
        src = np.unique(rng.integers(0, vs.size, k))
        want = dijkstra(G.csr, directed=False, indices=src, min_only=True) if src.size else np.full(vs.size, np.inf)
        for b in BACKENDS:
            with use_backend(b):
                got = geodesic_min(G, src)
            assert got.dtype == np.float64 and np.array_equal(got, want), (trial, b)
        n_inf += int(np.isinf(want).sum())
        n_fin += int(np.isfinite(want).sum())
    assert n_inf > 1000 and n_fin > 10_000  # unreachable nodes and long paths both occurred


def test_shortest_path_trees_are_the_same_in_both_backends_and_valid():
    """Skeleton-like graphs (thinned blobs, pixel steps: many equal path lengths) and 3D-weighted
    ones: equal distances (scipy's) and predecessors in both backends; each predecessor is strictly
    nearer the source and on a shortest path; where several are, the rule's (nearest, then lowest
    index) is taken."""
    from depth_mocap.core.detect.skeleton import thin

    rng = np.random.default_rng(17)
    n_ties = n_nodes = 0
    for trial in range(200):
        m, vs, us, pts, _ = _random_graph_inputs(rng)
        if trial % 2:
            m = thin(m)
            vs, us = np.nonzero(m)
            pts = None
        if vs.size == 0:
            continue
        G = grid_graph(vs, us, m.shape, pts, 0.05) if pts is not None else grid_graph(vs, us, m.shape)
        src = int(rng.integers(0, vs.size))
        out = {}
        for b in BACKENDS:
            with use_backend(b):
                out[b] = shortest_path_tree(G, src)
        (da, pa), (dc, pc) = out["numba"], out["numpy"]
        assert np.array_equal(da, dc) and np.array_equal(pa, pc) and pa.dtype == pc.dtype == np.int32
        assert np.array_equal(dc, dijkstra(G.csr, directed=True, indices=src))
        reach = np.isfinite(dc)
        assert pc[src] == NO_PREDECESSOR and np.all(pc[~reach] == NO_PREDECESSOR)
        A = G.csr.tocsr()
        for v in np.flatnonzero(reach):
            if v == src:
                continue
            nb, w = A.indices[A.indptr[v]:A.indptr[v + 1]], A.data[A.indptr[v]:A.indptr[v + 1]]
            ok = (dc[nb] + w == dc[v]) & (dc[nb] < dc[v])
            cand = nb[ok]
            assert cand.size >= 1 and pc[v] in cand
            best = cand[dc[cand] == dc[cand].min()].min()
            assert pc[v] == best
            n_ties += int(cand.size > 1)
        n_nodes += int(reach.sum())
    assert n_nodes > 20_000 and n_ties > 100


def test_added_edges_join_unreached_nodes_in_both_backends():
    # two blobs far apart: the second is unreached until an edge joins them
    m = np.zeros((10, 30), bool)
    m[2:8, 2:8] = True
    m[2:8, 20:26] = True
    vs, us = np.nonzero(m)
    pts = np.column_stack((us * 0.02, vs * 0.02, np.full(vs.size, 2.0)))
    G = grid_graph(vs, us, m.shape, pts, 0.05)
    a = int(np.flatnonzero((vs == 4) & (us == 7))[0])
    b = int(np.flatnonzero((vs == 4) & (us == 20))[0])
    extra = csr_matrix(([0.26, 0.26], ([a, b], [b, a])), shape=(G.n, G.n))
    G2 = G.plus(extra)
    assert G2.csr.nnz == G.csr.nnz + 2
    for be in BACKENDS:
        with use_backend(be):
            d0 = geodesic_min(G, [0])
            d1 = geodesic_min(G2, [0])
        assert np.isinf(d0[b]) and np.isfinite(d0[a])
        assert d1[b] == d1[a] + 0.26  # the added edge's length, summed in the same order
        assert np.array_equal(d1[us < 10], d0[us < 10])


def test_bad_sources_and_backends_are_refused():
    G = grid_graph(np.array([0, 0]), np.array([0, 1]), (1, 2))
    with pytest.raises(ValueError, match="source nodes"):
        geodesic_min(G, [2])
    with pytest.raises(ValueError, match="numba, numpy"):
        with use_backend("cuda"):
            pass
    empty = PixelGraph(np.zeros(1, np.int32), np.zeros(0, np.int32), np.zeros(0), 0)
    assert geodesic_min(empty, []).shape == (0,)


def test_the_template_scorer_is_the_same_in_both_backends():
    """Random hypotheses (one to 44 rows, some NaN or far outside the image) on random masks, with
    and without the temporal prior: equal log posteriors, part fractions and temporal terms."""
    rng = np.random.default_rng(13)
    calib = BodyCalibration.from_height(1.75)
    n_rows = n_pred = 0
    for trial in range(300):
        h, w = int(rng.integers(30, 130)), int(rng.integers(20, 90))
        mask = _blobs(rng, h, w, 3.0, 0.45)
        n = int(rng.integers(1, 45))
        P = np.column_stack([rng.uniform(0, w, n), rng.uniform(0, h, n), rng.normal(0, 0.3, n), rng.uniform(5, 30, n),
                             rng.uniform(5, 40, n), rng.normal(0, 0.3, n), rng.uniform(2, 10, n),
                             rng.uniform(2, 8, n), rng.normal(0, 0.3, n), rng.uniform(1, 5, n)])
        if trial % 7 == 0:
            P[0, 0] = np.nan
        if trial % 5 == 0:
            P[-1, 1] = 1e30
        pred = None if trial % 2 else np.r_[P[0] + rng.normal(0, 1, 10), rng.uniform(0, w), rng.uniform(0, h)]
        scorer = tpl._Scorer(mask, calib, float(rng.uniform(20, 60)), float(rng.normal(0, 0.2)), bool(trial % 3),
                             pred, float(rng.uniform(0.7, 1.0)))
        out = {}
        for b in BACKENDS:
            with use_backend(b):
                out[b] = scorer(P, with_temporal=True)
        for x, y in zip(out["numba"], out["numpy"]):
            assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), trial
        lp, N, temporal = out["numpy"]
        assert np.all((N >= 0) & (N <= 1))
        n_rows += n
        n_pred += int(pred is not None and np.any(temporal != 0))
    assert n_rows > 5000 and n_pred > 100


def test_segmentation_is_the_same_in_both_backends():
    """Cluttered rooms (walls, furniture, a floor) and noise frames: the same person mask, centroid,
    area and every other figure of the segmentation with either backend."""
    from depth_mocap.core.detect.grid import WorkGrid, reduce_factor, sanitize_depth
    from depth_mocap.core.detect.segment import segment_person
    from depth_mocap.core.progress import collect
    from depth_mocap.core.sim import SceneConfig, simulate

    cfg = DetectConfig()
    frames, res = collect(simulate(cmu_window("02_07", 180, 200),
                                   SimulationConfig(camera="kinect_v1", scale=0.5, fps=30.0, tpose_hold_s=0.0,
                                                    seed=5, scene=SceneConfig(back_wall=True, side_walls=True,
                                                                              clutter=5))))
    intr = res.intrinsics
    rng = np.random.default_rng(14)
    depths = [f.depth_m for f in frames] + [rng.random((intr.height, intr.width)).astype(np.float32) * 6]
    n_found = 0
    for depth in depths:
        d = sanitize_depth(depth, cfg.min_depth_m, cfg.max_depth_m)
        grid = WorkGrid.build(d, intr, reduce_factor(intr, 3.0, cfg.grid_m))
        out = {}
        for b in BACKENDS:
            with use_backend(b):
                out[b] = segment_person(grid, cfg)
        a, c = out["numba"], out["numpy"]
        assert a.found == c.found and a.reason == c.reason and a.n_candidates == c.n_candidates
        assert np.array_equal(a.mask, c.mask) and a.bbox == c.bbox
        for name in ("centroid_cam_m", "depth_median_m", "depth_lo_m", "depth_hi_m", "area_m2", "height_m",
                     "top_above_floor_m", "bottom_above_floor_m"):
            assert np.array_equal(getattr(a, name), getattr(c, name), equal_nan=True), name
        n_found += a.found
    assert n_found >= len(frames) - 1


def test_floor_normals_are_the_same_in_both_backends():
    """Eq. 3.7-3.8 normals at scattered pixels (holes, flat and noisy surfaces, pixels at the
    border) and over the whole image: the same float32 normals and validity."""
    from depth_mocap.core.detect.segment import normals_at, surface_normals

    rng = np.random.default_rng(15)
    n_ok = n_bad = 0
    for trial in range(300):
        h, w = int(rng.integers(9, 120)), int(rng.integers(9, 120))
        z = (2 + rng.normal(0, 0.05, (h, w))).astype(np.float32)
        z[rng.random((h, w)) < 0.1] = 0
        if trial % 4 == 0:
            z[:] = 2.0  # a plane facing the camera, degenerate rows of points below
        P = np.dstack((z * rng.normal(0, 1, (1, w)).astype(np.float32), z * rng.normal(0, 1, (h, 1)).astype(np.float32),
                       z)).astype(np.float32)
        vs, us = np.nonzero(rng.random((h, w)) < 0.3)
        step = int(rng.integers(1, 4))
        out = {}
        for b in BACKENDS:
            with use_backend(b):
                out[b] = normals_at(P, z > 0, vs, us, step)
        (na, oka), (nc, okc) = out["numba"], out["numpy"]
        assert na.dtype == nc.dtype == np.float32 and np.array_equal(na, nc, equal_nan=True) and np.array_equal(oka, okc)
        for b in BACKENDS:
            with use_backend(b):
                out[b] = surface_normals(P, z > 0, step)
        (sa, soka), (sc, sokc) = out["numba"], out["numpy"]
        assert sa.dtype == sc.dtype == np.float32 and np.array_equal(sa.view(np.uint32), sc.view(np.uint32))
        assert np.array_equal(soka, sokc)
        n_ok += int(okc.sum())
        n_bad += int((~okc).sum())
    assert n_ok > 10_000 and n_bad > 1000


def test_key_point_evidence_is_the_same_in_both_backends():
    """The confidence's evidence factor (segment lengths, free space in front of the surface) on
    random key-points, depth images with holes, points off the image, behind the camera and NaN."""
    from depth_mocap.core.detect.keypoint_output import evidence_factor

    rng = np.random.default_rng(16)
    n_low = 0
    for trial in range(500):
        h, w = int(rng.integers(20, 130)), int(rng.integers(20, 130))
        depth = (2.5 + rng.normal(0, 0.3, (h, w))).astype(np.float32)
        depth[rng.random((h, w)) < 0.2] = 0
        fx = fy = float(rng.uniform(50, 150))
        cx, cy = w / 2, h / 2
        P = np.column_stack((rng.normal(0, 0.5, 14), rng.normal(0, 0.5, 14), rng.uniform(1.5, 3.5, 14)))
        P[rng.random(14) < 0.1, 2] = -0.5  # behind the camera
        P[rng.random(14) < 0.1] = np.nan
        P[rng.random(14) < 0.1, 0] = 40.0  # far off the image
        obs = rng.random(14) < 0.85
        seg = np.where(rng.random(14) < 0.8, rng.uniform(0.2, 0.5, 14), np.nan)
        out = {}
        for b in BACKENDS:
            with use_backend(b):
                out[b] = evidence_factor(P, obs, seg, depth, fx, fy, cx, cy)
        assert out["numba"].shape == (14,) and np.array_equal(out["numba"], out["numpy"]), trial
        n_low += int((out["numpy"] < 0.9).sum())
    assert n_low > 500  # both checks lowered many points


def test_the_environment_variable_selects_the_numpy_backend():
    code = "from depth_mocap.core.detect import accel; print(accel.backend())"
    out = {}
    for val in ("0", "1"):
        env = dict(os.environ, DEPTH_MOCAP_NUMBA=val)
        out[val] = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                  check=True).stdout.strip()
    assert out == {"0": "numpy", "1": "numba"}  # numba is a pinned dependency of the test environment


def test_without_numba_the_detector_runs_its_numpy_forms():
    """As on macOS x86-64 (no numba wheels): numba does not import, the backend is numpy, the
    detector runs, and asking for the numba backend says what to install."""
    code = (
        "import sys; sys.modules['numba'] = None\n"  # import numba raises ImportError
        "import numpy as np\n"
        "from depth_mocap.core.detect import accel\n"
        "from depth_mocap.core.detect.graphs import geodesic_min, grid_graph\n"
        "print(accel.backend())\n"
        "G = grid_graph(np.array([0, 0, 1]), np.array([0, 1, 1]), (2, 2))\n"
        "print(geodesic_min(G, [0]).tolist())\n"
        "try:\n"
        "    with accel.use_backend('numba'):\n"
        "        pass\n"
        "except RuntimeError as exc:\n"
        "    print(exc)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=dict(os.environ, DEPTH_MOCAP_NUMBA="1"))
    lines = res.stdout.strip().splitlines()
    assert lines[0] == "numpy"
    assert lines[1] == "[0.0, 1.0, 1.4142135623730951]"  # (1, 1) is a diagonal step from (0, 0)
    assert "pip install numba" in lines[2]


def test_key_points_do_not_depend_on_the_backend():
    """A swordplay clip (limbs in front of the trunk: every geodesic search of the detector runs,
    the forearm joins too) tracked with each backend: equal key-points, visibility and confidence."""
    clip, res = simulate_in_memory(cmu_window("02_07", 180, 270),
                                   SimulationConfig(camera="kinect_v1", scale=0.5, fps=30.0, tpose_hold_s=0.3,
                                                    tpose_blend_s=0.3, seed=3))
    out = {}
    for b in BACKENDS:
        with use_backend(b):
            det = KeypointDetector(res.intrinsics, DetectConfig())
            fks = [det.process(clip.depth_m(i), float(clip.timestamps_s[i]), i) for i in range(len(clip))]
        out[b] = (np.array([f.points_cam_m for f in fks]), np.array([f.visible for f in fks]),
                  np.array([f.confidence for f in fks]), [f.source for f in fks],
                  [f.diagnostics.get("config") for f in fks])
    a, c = out["numba"], out["numpy"]
    assert np.array_equal(a[0], c[0], equal_nan=True)
    assert np.array_equal(a[1], c[1]) and np.array_equal(a[2], c[2]) and a[3] == c[3] and a[4] == c[4]
    assert a[1].mean() > 0.7 and "occluded" in a[4]  # the clip was tracked, through occlusions
    assert accel.backend() in BACKENDS


def test_the_backends_reduce_the_depth_grid_to_the_same_bits():
    """The working grid's robust block means (core.detect.grid): both backends, random images with
    holes, flying pixels and every reduction factor the detector uses, and a real Kinect v1 frame."""
    from depth_mocap.core.detect.grid import _block_reduce

    rng = np.random.default_rng(5)
    for trial in range(120):
        k = int(rng.integers(1, 17))
        H, W = (int(x) for x in rng.integers(k, 8 * k + 20, 2))
        d = rng.uniform(0.3, 20.0, (H, W)).astype(np.float32)
        d[rng.random((H, W)) < rng.uniform(0.0, 0.8)] = 0.0
        d[rng.random((H, W)) < 0.05] += np.float32(0.05)   # near the 8 cm window's edge
        messy = d.copy()
        messy[rng.random((H, W)) < 0.03] = np.inf
        messy[rng.random((H, W)) < 0.03] = np.nan
        with use_backend("numpy"):
            a_m = _block_reduce(messy, k)
        with use_backend("numba"):
            assert np.array_equal(a_m, _block_reduce(messy, k)), ("not finite", trial, k)
        with use_backend("numpy"):
            a = _block_reduce(d, k)
        with use_backend("numba"):
            b = _block_reduce(d, k)
        assert a.dtype == b.dtype == np.float32 and a.shape == (H // k, W // k)
        assert np.array_equal(a, b), (trial, k, H, W)
        # what the block mean means: the mean of the depths within 8 cm of the block's nearest
        bi, bj = int(rng.integers(0, H // k)), int(rng.integers(0, W // k))
        blk = d[bi * k:(bi + 1) * k, bj * k:(bj + 1) * k]
        v = blk[blk > 0]
        if 3 * v.size >= k * k:
            near = v[v < v.min() + np.float32(0.08)]
            assert a[bi, bj] == pytest.approx(float(near.astype(np.float64).mean()), rel=1e-6)
        else:
            assert a[bi, bj] == 0.0


def test_the_backends_find_the_same_thesis_initial_template():
    """The thesis's HNT initialisation (Sec. 3.2.3: run lengths through the centre of gravity, the
    shoulder line): the compiled run lengths and shoulder rows and the array form agree to the bit,
    on random blobs at every image angle of "up" and on silhouettes of a body."""
    from depth_mocap.core.detect.template import thesis_initial_params

    rng = np.random.default_rng(17)
    calib = BodyCalibration.from_height(1.75)
    n_found = 0
    for trial in range(120):
        h, w = (int(x) for x in rng.integers(20, 90, 2))
        m = _blobs(rng, h, w, float(rng.uniform(2.0, 6.0)), float(rng.uniform(0.35, 0.5)))
        s = float(rng.uniform(20, 120))
        up = float(rng.uniform(-0.6, 0.6))
        with use_backend("numpy"):
            a = thesis_initial_params(m, calib, s, up)
        with use_backend("numba"):
            b = thesis_initial_params(m, calib, s, up)
        assert (a is None) == (b is None), trial
        if a is not None:
            n_found += 1
            assert np.array_equal(a, b), (trial, a, b)
    assert n_found > 60


def test_elbow_ik_is_the_same_in_both_backends():
    """The two-link elbow (limbs._elbow_ik) over random shoulders, wrists and medial lines (some far
    from the circle, some with NaN vertices): the same elbow to the bit, or None in both."""
    from depth_mocap.core.detect.limb_joints import _elbow_ik

    rng = np.random.default_rng(31)
    n_near = 0
    for trial in range(400):
        S = rng.normal(0, 0.3, 3) + np.array([0.0, 0.0, 2.5])
        W = S + rng.normal(0, 0.25, 3)
        l1, l2 = (float(x) for x in rng.uniform(0.2, 0.35, 2))
        poly = S + np.cumsum(rng.normal(0, 0.06, (int(rng.integers(1, 25)), 3)), axis=0)
        if trial % 5 == 0:
            poly += 1.0  # nothing near the circle: the lowest, farthest candidate
        if trial % 7 == 0 and len(poly) > 1:
            poly[int(rng.integers(0, len(poly)))] = np.nan
        out = {}
        for b in BACKENDS:
            with use_backend(b):
                out[b] = _elbow_ik(S, W, l1, l2, poly)
        a, c = out["numba"], out["numpy"]
        assert (a is None) == (c is None), trial
        if a is not None:
            assert np.array_equal(a, c, equal_nan=True), trial
            n_near += int(np.nanmin(np.linalg.norm(poly - a, axis=1)) < 0.08)
    assert n_near > 50



def test_grid_points_and_the_person_centroid_are_the_same_in_both_backends():
    """WorkGrid.points (the grid's (h, w, 3) float32 camera points) and the person's centroid
    (segment._centroid: np.mean's float32 row-by-row sums, divided in float32) over random grids
    with holes and random pixel selections, large and of one pixel: the same bits."""
    from depth_mocap.core.camera import Intrinsics
    from depth_mocap.core.detect.grid import WorkGrid
    from depth_mocap.core.detect.segment import _centroid

    rng = np.random.default_rng(41)
    intr = Intrinsics(640, 480, 525.0, 525.0, 319.5, 239.5)
    for trial in range(60):
        k = int(rng.integers(2, 12))
        d = rng.uniform(0.5, 6.0, (480, 640)).astype(np.float32)
        d[rng.random(d.shape) < 0.3] = 0.0
        roi = None if trial % 2 else (int(rng.integers(0, 200)), int(rng.integers(0, 150)), 640, 480)
        grid = WorkGrid.build(d, intr, k, roi)
        n = grid.shape[0] * grid.shape[1]
        sels = [np.flatnonzero(rng.random(n) < q) for q in (0.9, 0.3, 0.01)] + [np.array([n - 1])]
        got = {}
        for b in BACKENDS:
            with use_backend(b):
                P = grid.points()
                got[b] = (P, [_centroid(P.reshape(-1, 3), sel) for sel in sels if sel.size])
        (Pa, ca), (Pc, cc) = got["numba"], got["numpy"]
        assert Pa.dtype == Pc.dtype == np.float32 and Pa.shape == grid.shape + (3,), trial
        assert np.array_equal(Pa, Pc), trial
        assert all(a.dtype == np.float64 and np.array_equal(a, c) for a, c in zip(ca, cc)), trial


def test_sanitised_depth_and_its_sample_are_the_same_in_both_backends():
    """grid.sanitize_depth_sampled (a fresh detector's reference depths, every 7th valid one):
    images with NaN, +-inf, negative, out-of-range and no valid depths at all, odd shapes and a
    strided view; the same sanitised bits and the same sample as d[d > 0][::every]."""
    from depth_mocap.core.detect.grid import sanitize_depth, sanitize_depth_sampled

    rng = np.random.default_rng(43)
    n_empty = 0
    for trial in range(80):
        h, w = (int(x) for x in rng.integers(1, 90, 2))
        d = rng.uniform(-1.0, 9.0, (h, w)).astype(np.float32)
        for bad in (np.nan, np.inf, -np.inf, 0.0):
            d[rng.random((h, w)) < 0.05] = bad
        if trial % 10 == 0:
            d[:] = np.nan
        src = d if trial % 3 else np.asarray(d, np.float64)[:, ::-1]   # float64, not contiguous
        every = int(rng.choice([1, 2, 7, 13]))
        got = {}
        for b in BACKENDS:
            with use_backend(b):
                got[b] = sanitize_depth_sampled(src, 0.3, 7.0, every)
        want = sanitize_depth(src, 0.3, 7.0)
        for out, sample in got.values():
            assert out.dtype == sample.dtype == np.float32
            assert np.array_equal(out.view(np.int32), want.view(np.int32)), trial
            assert np.array_equal(sample, want[want > 0][::every]), trial
        n_empty += got["numba"][1].size == 0
    assert n_empty >= 8


def test_crop_line_maps_are_the_same_in_both_backends():
    """tracker.line_maps (the crop's signed offsets to the crotch line, the trunk axis and the hip
    midline) over random crops, points, directions and scales of +-1 and others: the same bits in
    both backends, equal to the plain broadcast expressions they stand for."""
    from depth_mocap.core.detect.crop_geometry import _open_grid, line_maps

    rng = np.random.default_rng(47)
    for trial in range(200):
        shape = (int(rng.integers(1, 90)), int(rng.integers(1, 90)))
        k = int(rng.integers(1, 8))
        pts = rng.uniform(-20, 110, (k, 2))
        dirs = rng.normal(0, 1, (k, 2))
        dirs /= np.linalg.norm(dirs, axis=1)[:, None]
        scales = rng.choice([-1.0, 1.0, 0.37, -2.5], k)
        got = {}
        for b in BACKENDS:
            with use_backend(b):
                got[b] = line_maps(shape, pts, dirs, scales)
        assert got["numba"].shape == (k,) + shape and got["numba"].dtype == np.float64, trial
        assert np.array_equal(got["numba"], got["numpy"]), trial
        vv, uu = _open_grid(shape)
        for j in range(k):
            line = (uu - pts[j, 0]) * dirs[j, 0] + (vv - pts[j, 1]) * dirs[j, 1]
            assert np.array_equal(got["numba"][j], scales[j] * line), (trial, j)
            if scales[j] == -1.0:
                assert np.array_equal(got["numba"][j], -line), (trial, j)


def test_the_compiled_shoulder_rows_follow_their_definition():
    """template._shoulder_row_loop (the thesis initialisation's shoulder line, Sec. 3.2.3) against
    its definition step by step with template._lookup: the first foreground row whose segment
    (background steps forward + backward) is shorter than the limit, or -1; both outcomes occur."""
    from depth_mocap.core.detect.template_search import _lookup, _shoulder_row_loop

    with use_backend("numba"):                        # numba is a dependency: no numba fails here
        kern = accel.compiled(_shoulder_row_loop)
    rng = np.random.default_rng(53)
    outcomes = set()
    for trial in range(150):
        h, w = (int(x) for x in rng.integers(15, 80, 2))
        m = _blobs(rng, h, w, float(rng.uniform(2.0, 6.0)), float(rng.uniform(0.35, 0.5)))
        R = max(h, w)
        centre = rng.uniform(0, 1, 2) * (w, h)
        a = rng.uniform(-np.pi, np.pi)
        axis, seg = np.array([math.cos(a), math.sin(a)]), np.array([math.sin(a), -math.cos(a)])
        first, max_len = int(rng.integers(0, 10)), float(rng.uniform(2, 40))

        def run(p, d):
            steps = np.arange(1, R, dtype=np.float64)
            out = ~_lookup(m, p[0] + d[0] * steps, p[1] + d[1] * steps)
            return int(steps[out.argmax()]) if out.any() else 0

        want = -1
        for t in range(first, R):
            p = centre + axis * float(t)
            if _lookup(m, p[:1], p[1:])[0] and run(p, seg) + run(p, -seg) < max_len:
                want = t
                break
        got = kern(m, centre, axis, seg, first, R, max_len)
        assert got == want, (trial, got, want)
        outcomes.add(want >= 0)
    assert outcomes == {True, False}


def test_a_candidates_values_are_the_same_in_both_backends():
    """segment._member_values (a person candidate's x, z and heights gathered from its components
    inside its box): random label images, member sets, boxes (also empty ones and ones without a
    member): the same float32 values in the same raster order with either backend."""
    from depth_mocap.core.detect.segment import _member_values

    rng = np.random.default_rng(59)
    for trial in range(100):
        h, w = (int(x) for x in rng.integers(1, 70, 2))
        n_lab = int(rng.integers(1, 12))
        labels = rng.integers(0, n_lab, (h, w)).astype(np.int32)
        member = rng.random(n_lab) < 0.4
        P = rng.normal(0, 2, (h, w, 3)).astype(np.float32)
        hgt = rng.normal(1, 0.5, (h, w)).astype(np.float32)
        x0, x1 = sorted(int(x) for x in rng.integers(0, w + 1, 2))
        y0, y1 = sorted(int(x) for x in rng.integers(0, h + 1, 2))
        got = {}
        for b in BACKENDS:
            with use_backend(b):
                got[b] = _member_values(labels, member, P, hgt, (x0, y0, x1, y1))
        for a, c in zip(got["numba"], got["numpy"]):
            assert a.dtype == c.dtype == np.float32 and np.array_equal(a, c), trial


def test_the_limb_axis_polyline_is_the_same_in_both_backends():
    """limbs._axis_polyline (the medial bins' means pushed back to the limb's axis, the vertices off
    both neighbours' depth dropped): one to forty bins, depth outliers, both radii; the same
    vertices and the same kept ones in both backends."""
    from depth_mocap.core.detect.limb_medial_line import _axis_polyline

    rng = np.random.default_rng(61)
    n_dropped = 0
    for trial in range(300):
        n = int(rng.integers(1, 40))
        means = np.empty((n, 5))
        means[:, :3] = np.array([0.1, -0.2, 2.4]) + np.cumsum(rng.normal(0, 0.03, (n, 3)), axis=0)
        means[:, 2] += np.where(rng.random(n) < 0.1, rng.choice([-0.3, 0.3], n), 0.0)  # flying pixels
        means[:, 3:] = rng.uniform(0, 80, (n, 2))
        bins = np.sort(rng.choice(np.arange(n + 10), n, replace=False)).astype(np.int64)
        bw = float(rng.uniform(0.025, 0.05))
        split = float(rng.uniform(0.0, 0.4))
        radii = tuple(float(r) for r in rng.uniform(0.03, 0.08, 2))
        got = {}
        for b in BACKENDS:
            with use_backend(b):
                got[b] = _axis_polyline(means, bins, bw, split, radii)
        (pa, ga), (pc, gc) = got["numba"], got["numpy"]
        assert pa.shape == (n, 3) and ga.dtype == bool and ga.shape == (n,), trial
        assert np.array_equal(pa, pc) and np.array_equal(ga, gc), trial
        n_dropped += int((~ga).sum())
    assert n_dropped > 50


def test_a_segments_own_axis_is_the_same_in_both_backends():
    """limbs._along_segment (a segment's own axis: the mean direction to the vertices in a band of
    distances, Eq. 3.24-3.25 fits) over random medial lines, bands and first indices, also too few
    vertices and directions cancelling out: the same point to the bit, or the fallback in both."""
    from depth_mocap.core.detect.limb_joints import _along_segment
    from depth_mocap.core.vecmath import row_norms

    rng = np.random.default_rng(67)
    n_fit = 0
    for trial in range(2000):
        n = int(rng.integers(1, 40))
        poly = np.cumsum(rng.normal(0, 0.04, (n, 3)), axis=0) + np.array([0.0, 0.0, 2.5])
        start = poly[0] + rng.normal(0, 0.03, 3)
        if trial % 10 == 0:
            start = poly.mean(axis=0)  # vertices on all sides: the mean direction may cancel out
        d = row_norms(poly - start[None])
        length = float(rng.uniform(0.15, 0.4))
        lo, hi = float(rng.uniform(0.0, 0.4)), float(rng.uniform(0.5, 0.95))
        first, fb = int(rng.integers(0, 4)), rng.normal(0, 1, 3)
        got = {}
        for b in BACKENDS:
            with use_backend(b):
                got[b] = _along_segment(poly, start, length, lo, hi, fb, d=d, first=first)
        assert np.array_equal(got["numba"], got["numpy"]), trial
        n_fit += got["numba"] is not fb
    assert 500 < n_fit < 2000
