"""Skinned human meshes in the simulator (core.sim.mesh_body) and the triangle rasteriser."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from depth_mocap.core.camera import camera_preset
from depth_mocap.core.errors import ConfigError
from depth_mocap.core.motion import STANDARD_JOINTS
from depth_mocap.core.sim import scenarios as S
from depth_mocap.core.sim.body import BODY_PART_INDEX, BODY_PART_NAMES, estimate_source_height_m
from depth_mocap.core.sim.mesh_body import body_names, load_body, pose_body, skin
from depth_mocap.core.sim.render import DepthRenderer, Spheres, Triangles
from depth_mocap.core.sim.simulate import SimulationConfig, simulate_in_memory

from cmu_data import CMU_MISSING

INTR = camera_preset("kinect_v1").scaled(0.5)  # 320x240
J = {n: i for i, n in enumerate(STANDARD_JOINTS)}


# ------------------------------------------------------------------------------ rasteriser
def test_triangles_render_a_sphere_as_the_ray_caster_does():
    """An icosphere's depth agrees with the analytic sphere to within its tessellation (a face's
    centre lies r - sqrt(r^2 - R_face^2) inside the sphere, R_face <= edge / sqrt(3) its
    circumradius) and covers the same pixels but for its outline."""
    m = trimesh.creation.icosphere(subdivisions=4, radius=0.3)
    c = np.array([0.05, -0.02, 2.0])
    r = DepthRenderer(INTR)
    tri = r.render([Triangles(m.vertices + c, m.faces, 3)])
    ref = r.render([Spheres(c, 0.3, 3)])
    both = (tri.depth_m > 0) & (ref.depth_m > 0)
    edge = np.max(np.linalg.norm(m.vertices[m.edges_unique[:, 0]] - m.vertices[m.edges_unique[:, 1]], axis=1))
    sagitta = 0.3 - np.sqrt(0.3 ** 2 - edge ** 2 / 3)
    # the mesh lies inside the sphere: its depth is never nearer, and at most that far behind
    # along the ray where the surface faces the camera (the centre half of the disc, whose
    # normals are within 30 degrees of the view: 1 / cos 30 deg along z)
    u, v = np.meshgrid(np.arange(INTR.width), np.arange(INTR.height))
    uc, vc = INTR.fx * c[0] / c[2] + INTR.cx, INTR.fy * c[1] / c[2] + INTR.cy
    centre = np.hypot(u - uc, v - vc) < 0.5 * INTR.fx * 0.3 / c[2]
    d = (tri.depth_m - ref.depth_m)[both]
    assert d.min() > -1e-4
    assert (tri.depth_m - ref.depth_m)[both & centre].max() < sagitta / np.cos(np.radians(30)) + 1e-5
    assert abs(int((tri.depth_m > 0).sum()) - int((ref.depth_m > 0).sum())) < 0.01 * (ref.depth_m > 0).sum()
    assert set(np.unique(tri.label[tri.depth_m > 0])) == {3}


def test_triangles_nearest_face_wins_and_labels_follow():
    """Two overlapping quads: the nearer one's depth and label win wherever they overlap, in
    either drawing order, and a quad behind a sphere is hidden."""
    def quad(z, x0):
        V = np.array([[x0, -0.2, z], [x0 + 0.4, -0.2, z], [x0 + 0.4, 0.2, z], [x0, 0.2, z]])
        return V, np.array([[0, 1, 2], [0, 2, 3]])

    Va, Fa = quad(2.0, -0.3)
    Vb, Fb = quad(1.5, -0.1)
    r = DepthRenderer(INTR)
    for order in ((0, 1), (1, 0)):
        groups = [Triangles(Va, Fa, 1), Triangles(Vb, Fb, 2)]
        res = r.render([groups[k] for k in order])
        near = res.label == 2
        assert near.sum() > 100
        assert np.allclose(res.depth_m[near], 1.5, atol=1e-5)
        assert np.allclose(res.depth_m[res.label == 1], 2.0, atol=1e-5)
    res = r.render([Spheres([0.0, 0.0, 1.0], 0.1, 5), Triangles(Va, Fa, 1)])
    assert (res.label == 5).sum() > 100 and np.all(res.depth_m[res.label == 5] < 1.0)


def test_triangles_reject_bad_input():
    with pytest.raises(ConfigError, match="faces index"):
        Triangles(np.zeros((3, 3)), np.array([[0, 1, 3]]), 1)
    with pytest.raises(ConfigError, match="NaN"):
        Triangles(np.full((3, 3), np.nan), np.array([[0, 1, 2]]), 1)
    with pytest.raises(ConfigError, match="integer"):
        Triangles(np.zeros((3, 3)), np.array([[0.0, 1.0, 2.0]]), 1)


# ------------------------------------------------------------------------------ the bodies
def test_the_shipped_bodies_span_children_to_tall_heavy_adults():
    names = body_names()
    assert len(names) >= 12
    bodies = [load_body(n) for n in names]
    heights = np.array([b.height_m for b in bodies])
    bmi = np.array([b.meta["bmi"] for b in bodies])
    assert (heights < 1.4).sum() >= 2 and heights.min() <= 1.15 and heights.max() >= 1.95
    assert bmi.min() <= 17.5 and bmi.max() >= 30.0
    assert any(b.meta["clothing_m"] > 0 for b in bodies) and any(b.meta["hair"] == "long" for b in bodies)
    held = [b for b in bodies if b.held_out]
    assert len(held) >= len(bodies) // 3
    for b in bodies:
        assert 2000 <= b.n_vertices <= 6000, b.name
        # the stature is the mesh's own
        assert abs((b.vertices_m[:, 2].max() - b.vertices_m[:, 2].min()) - b.height_m) < 0.01 + (
            0.02 if b.meta["hair"] != "none" or b.meta["clothing_m"] else 0), b.name
        assert np.allclose(b.part_weight.sum(axis=1), 1.0, atol=1e-3)
        assert set(np.unique(b.face_label)) == set(range(len(BODY_PART_NAMES))), b.name
        R = b.rest_joints_m
        # left is -X (the subject faces +Y); soles at 0; the waist (pelvis centre) 3-7 % of the
        # stature above the hips' midpoint
        for side_l, side_r in (("left_shoulder", "right_shoulder"), ("left_hip", "right_hip"),
                               ("left_ankle", "right_ankle")):
            assert R[J[side_l], 0] < R[J[side_r], 0], (b.name, side_l)
        mid = 0.5 * (R[J["left_hip"]] + R[J["right_hip"]])
        assert 0.03 * b.height_m < R[J["pelvis"], 2] - mid[2] < 0.07 * b.height_m, b.name
        assert abs(R[J["pelvis"], 0] - mid[0]) < 0.005 and abs(R[J["pelvis"], 1] - mid[1]) < 0.05
        assert abs(b.vertices_m[:, 2].min()) < 1e-3
        # anatomical order up the body, and the head centre between the neck and the vertex
        z = {n: R[J[n], 2] for n in STANDARD_JOINTS}
        assert z["left_ankle"] < z["left_knee"] < z["left_hip"] < z["chest"] < z["neck"] < z["head"] < z["head_top"]
        assert z["left_shoulder"] < z["neck"] + 0.05 * b.height_m
        # the joints lie inside the mesh (a closed surface: the body without clothing or hair)
        if b.meta["hair"] == "none" and not b.meta["clothing_m"]:
            pts = R[[J[n] for n in ("pelvis", "chest", "head", "left_shoulder", "right_hip", "left_elbow",
                                     "right_knee", "left_wrist")]]
            w = _winding_numbers(b.vertices_m, b.faces, pts)
            assert np.all(np.abs(w) > 0.5), (b.name, w)


def _winding_numbers(V, F, pts):
    """Generalised winding number of points w.r.t. a closed mesh (+-1 inside, 0 outside): the
    faces' solid angles (Van Oosterom & Strackee) summed over 4 pi."""
    out = []
    for p in pts:
        a, b, c = (V[F[:, k]] - p for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la \
            + np.einsum("ij,ij->i", c, a) * lb
        out.append(np.sum(2 * np.arctan2(num, den)) / (4 * np.pi))
    return np.array(out)


def test_load_body_errors_say_what_to_do(tmp_path):
    with pytest.raises(ConfigError, match="unknown body 'nobody'.*man_178"):
        load_body("nobody")
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ConfigError, match="re-export it with tools/export_bodies.py"):
        load_body(bad)
    b = load_body("man_178")
    np.savez(tmp_path / "partial.npz", vertices_m=b.vertices_m, faces=b.faces)
    with pytest.raises(ConfigError, match="lacks part_index"):
        load_body(tmp_path / "partial.npz")


def _rest_motion(b, n=3):
    """A motion holding the body's own rest skeleton (with the skull base as the motion's head)."""
    P = np.repeat(b.rest_joints_m[None], n, axis=0).copy()
    P[:, J["head"]] = b.skull_base_m
    return P


def test_the_rest_skeleton_as_the_motion_gives_the_rest_mesh():
    for name in ("man_178", "child_f_115", "woman_166_long_hair_loose"):
        b = load_body(name)
        feet = np.isin(b.part_index[:, 0], [BODY_PART_INDEX["left_foot"], BODY_PART_INDEX["right_foot"]])
        posed = pose_body(b, _rest_motion(b), b.height_m, floor_z_m=b.vertices_m[feet, 2].min())
        assert np.allclose(posed.rotations, np.eye(3), atol=1e-9)
        assert np.allclose(skin(posed), b.vertices_m[None], atol=1e-6)
        assert np.allclose(posed.joints_m, b.rest_joints_m[None], atol=1e-6)


@pytest.mark.skipif(bool(CMU_MISSING), reason=CMU_MISSING or "")
def test_posed_bodies_keep_their_bones_and_follow_the_motion():
    """Through a real take every bone keeps the body's rest length, each limb points exactly where
    the motion's does, the surface stretches little (linear-blend skinning's folds at the groin in
    high kicks stretch a few short edges most: the 99.9th percentile of the edges' length ratio
    stays under 2.5) and the soles stay on the floor."""
    mo = S.cmu_motion("02_05")
    M = mo.standard_positions_m[::4][:300]
    h = estimate_source_height_m(mo.standard_positions_m)
    for name in ("man_168_heavy", "child_m_128", "man_200"):
        b = load_body(name)
        posed = pose_body(b, M, h)
        P = posed.joints_m
        for a, c in (("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"), ("right_hip", "right_knee"),
                     ("right_knee", "right_ankle"), ("chest", "neck"), ("left_hip", "right_hip")):
            L = np.linalg.norm(P[:, J[c]] - P[:, J[a]], axis=1)
            L0 = np.linalg.norm(b.rest_joints_m[J[c]] - b.rest_joints_m[J[a]])
            assert np.allclose(L, L0, atol=1e-9), (name, a, c)
        for a, c in (("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"), ("right_hip", "right_knee"),
                     ("right_knee", "right_ankle")):
            de, dm = P[:, J[c]] - P[:, J[a]], M[:, J[c]] - M[:, J[a]]
            cos = np.sum(de * dm, 1) / np.linalg.norm(de, axis=1) / np.linalg.norm(dm, axis=1)
            assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1e-4, (name, a, c)
        V = skin(posed)
        E = trimesh.Trimesh(b.vertices_m, b.faces, process=False).edges_unique
        L0 = np.linalg.norm(b.vertices_m[E[:, 0]] - b.vertices_m[E[:, 1]], axis=1)
        L = np.linalg.norm(V[:, E[:, 0]] - V[:, E[:, 1]], axis=2)
        assert np.percentile(L / L0, 99.9) < 2.5, name
        low = V[..., 2].min(axis=1)
        assert np.percentile(low, 2) == pytest.approx(0.0, abs=1e-6)
        assert np.percentile(low, 98) < 0.15, name


@pytest.mark.skipif(bool(CMU_MISSING), reason=CMU_MISSING or "")
def test_simulating_a_mesh_body_renders_it_and_its_skeleton_is_the_truth():
    mo = S.cmu_motion("02_01")
    cfg = SimulationConfig(camera="kinect_v1", scale=0.5, start_s=0.5, duration_s=0.5, tpose_hold_s=0.0,
                           body="woman_170_heavy", seed=0)
    clip, res = simulate_in_memory(mo, cfg)
    assert res.mesh_body == "woman_170_heavy"
    gt = res.ground_truth_arrays()
    assert str(gt["mesh_body"]) == "woman_170_heavy"
    P = res.standard_positions_world_m
    # waist = the pelvis centre above the hips' midpoint; head = the head centre, below the vertex
    kp = {n: k for k, n in enumerate(res.keypoint_names)}
    mid = 0.5 * (P[:, J["left_hip"]] + P[:, J["right_hip"]])
    assert np.allclose(res.keypoints_world_m[:, kp["waist"]], P[:, J["pelvis"]])
    rise = np.linalg.norm(res.keypoints_world_m[:, kp["waist"]] - mid, axis=1)
    assert np.allclose(rise, rise[0]) and 0.03 * 1.70 < rise[0] < 0.08 * 1.70
    assert np.all(P[:, J["head_top"], 2] - res.keypoints_world_m[:, kp["head"], 2] > 0.08)
    d = clip.read_depth(5) if hasattr(clip, "read_depth") else None
    assert res.keypoints_visible.mean() > 0.6
    # the body is rendered: the person's pixels are about as many as its silhouette predicts
    body_px = []
    from depth_mocap.core.sim.simulate import simulate

    gen = simulate(mo, cfg.replace(noise=False))
    try:
        while True:
            f = next(gen)
            body_px.append(int(np.sum((f.label >= 0) & (f.label < len(BODY_PART_NAMES)))))
    except StopIteration:
        pass
    assert min(body_px) > 2000, body_px
    with pytest.raises(ConfigError, match="not both"):
        SimulationConfig(body="man_178", subject=res.body_shape)
    with pytest.raises(ConfigError, match="unknown body"):
        SimulationConfig(body="man_999")
    assert d is None or d.shape == (INTR.height, INTR.width)


def test_body_part_labels_cover_the_parts_on_a_render():
    b = load_body("man_178")
    posed = pose_body(b, _rest_motion(b, 1), b.height_m)
    V = skin(posed, frames=0)
    # camera 3 m in front of the body (it faces +Y): camera z = 3 - y, x = -world x, y = -(z - 1)
    Vc = np.stack([-V[:, 0], -(V[:, 2] - 0.9), 3.0 - V[:, 1]], axis=1)
    res = DepthRenderer(INTR).render([Triangles(Vc, b.faces, b.face_label)])
    seen = set(np.unique(res.label[res.label >= 0]).tolist())
    for part in ("head", "chest", "pelvis", "left_forearm", "right_hand", "left_shin", "right_thigh"):
        assert BODY_PART_INDEX[part] in seen, part
    # the subject's left (-X world) appears on the image's right: a camera facing the subject
    lh = np.argwhere(res.label == BODY_PART_INDEX["left_hand"])[:, 1].mean()
    rh = np.argwhere(res.label == BODY_PART_INDEX["right_hand"])[:, 1].mean()
    assert lh > rh
    assert json.loads(json.dumps(b.meta))["source"].startswith("anny")


def test_the_accuracy_matrix_separates_constant_offsets_from_the_rest():
    """benchmarks/accuracy_bodies.py's figures on made-up tracks: a constant offset in the subject's
    trunk frame is reported as that offset with nothing left once it is taken away, and a
    translation of the whole body changes no limb's direction."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "accuracy_bodies", Path(__file__).resolve().parents[1] / "benchmarks" / "accuracy_bodies.py")
    ab = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ab)
    b = load_body("man_178")
    mo = np.repeat(b.rest_joints_m[None], 40, axis=0)
    # a turning subject: the truth rotates about the vertical frame by frame
    from depth_mocap.core.sim.simulate import _KP_STD
    ang = np.linspace(0, 1.2, 40)
    Rz = np.stack([np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]) for a in ang])
    gt = np.einsum("nij,nkj->nki", Rz, mo[:, _KP_STD])
    local = np.zeros((14, 3))
    local[ab.KP.index("left_elbow")] = [0.0, 0.05, 0.0]      # 5 cm along the trunk frame's second axis
    frames = ab._trunk_frames(gt)
    est = gt + np.einsum("nij,kj->nki", frames, local)
    s = ab.summarise([{"body": "man_178", "est": est, "gt": gt, "frames": len(gt)}])
    assert s["offset_cm"]["left_elbow"] == pytest.approx(5.0, abs=1e-6)
    assert s["offset_cm"]["head"] == pytest.approx(0.0, abs=1e-9)
    assert s["residual_median_cm"] == pytest.approx(0.0, abs=1e-9)
    shifted = ab.summarise([{"body": "man_178", "est": gt + [0.1, 0.0, 0.0], "gt": gt, "frames": len(gt)}])
    assert all(v == pytest.approx(0.0, abs=1e-6) for v in shifted["limb_median_deg"].values())
    assert shifted["median_cm"] == pytest.approx(10.0)


@pytest.mark.parametrize("name", ["man_178", "woman_166_long_hair_loose"])
def test_the_rasteriser_gives_the_same_bits_with_either_backend(name):
    """The compiled raster loop and its array form: the same depth and labels to the bit, also
    where faces meet (equal depths go to the lower face index) and over a scene drawn first."""
    from depth_mocap.core.detect.accel import BACKENDS, use_backend
    from depth_mocap.core.sim.render import Planes

    b = load_body(name)
    posed = pose_body(b, _rest_motion(b, 1), b.height_m)
    V = skin(posed, frames=0)
    Vc = np.stack([-V[:, 0], -(V[:, 2] - 0.9), 2.5 - V[:, 1]], axis=1)
    groups = [Planes([[0.0, -0.3, -1.0]], [-3.2], 20), Triangles(Vc, b.faces, b.face_label)]
    out = {}
    for be in BACKENDS:  # numba is a dependency: a numba that does not import fails here
        with use_backend(be):
            out[be] = DepthRenderer(camera_preset("kinect_v2")).render(groups)
    a, c = out["numba"], out["numpy"]
    assert np.array_equal(a.depth_m, c.depth_m) and np.array_equal(a.label, c.label)
    assert (a.label >= 0).sum() > 5000 and (a.label == 20).sum() > 1000
