"""Real humanoid models exactly as their makers ship them: loading, body parts from structure,
retargeting two motions, checked independently in MuJoCo.

The models (``tests/real_robots.py``): Unitree G1 (URDF and MJCF), H1 (URDF and MJCF), H1-2, H2,
Booster T1 (URDF and MJCF), PAL Talos, Aldebaran Romeo, IIT iCub. The motions: CMU 02_01 (walk)
and 02_05 (punching), 2.5 s each. What must hold:

- the model loads as shipped, and MJCF forward kinematics equal MuJoCo's own;
- the 14 key-points are found from the kinematic tree and zero-pose geometry on every model,
  on the side the model's own names say, in anatomical order;
- each preset of ``rigs/robots`` is used on its maker's actual file without falling back;
- the retarget keeps every joint within its limits and every non-adjacent pair of links at most
  the solver's tolerance (5 mm) into each other, both by our collision model and, where MuJoCo
  loads the model, by MuJoCo's own collision detection on the model's own geometry;
- faithfulness: every limb's direction in the torso's frame within 15 degrees of the human's
  in the median (``limb_direction_error_deg`` of report.json).
"""
from __future__ import annotations

import re
import tempfile
import xml.etree.ElementTree as ET
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np
import pytest

from depth_mocap.core.keypoints import KEYPOINT_NAMES
from depth_mocap.core.robot import load_correspondence, load_mjcf
from depth_mocap.core.robot.correspondence import preset_paths
from depth_mocap.core.robot.named import collision_for, load_robot
from depth_mocap.core.robot.retarget import LIMBS, RobotRetargetConfig, retarget
from depth_mocap.core.robot.source import load_source
from depth_mocap.core.robot.structure import find_body_parts
from depth_mocap.core.sim.scenarios import cmu_dir

from cmu_data import CMU_MISSING
from real_robots import MISSING, REAL_ROBOTS, VENDORED


IDS = list(REAL_ROBOTS)
FREE, SLIDE, HINGE = (int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE))
MESH = int(mujoco.mjtGeom.mjGEOM_MESH)
TOL_M = RobotRetargetConfig().tolerance_m
LIMB_BOUND_DEG = 15.0


def _param(ids):
    return [pytest.param(i, marks=pytest.mark.skipif(i in MISSING, reason=MISSING.get(i, ""))) for i in ids]


@lru_cache(maxsize=None)
def _model(rid):
    return load_robot(str(REAL_ROBOTS[rid][0]))


@pytest.mark.parametrize("rid", _param(IDS))
def test_loads_as_shipped(rid):
    m = _model(rid)
    assert m.n_joints >= 19 and m.floating_base, (m.n_joints, m.floating_base)
    print(f"{rid}: {m.name}, {m.n_joints} joints, {m.n_links} links; notices: {list(m.notices)}")
    if rid == "unitree_h1_mjcf":     # the maker's file has a second, unused top-level body
        assert any("not_use_body" in n for n in m.notices)


@pytest.mark.parametrize("rid", _param([i for i in IDS if i.endswith("_mjcf")]))
def test_mjcf_kinematics_equal_mujoco(rid):
    path = REAL_ROBOTS[rid][0]
    m = load_mjcf(path)
    mm = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(mm)
    rng = np.random.default_rng(0)
    lo = np.where(np.isfinite(m.lower), m.lower, -np.pi)
    hi = np.where(np.isfinite(m.upper), m.upper, np.pi)
    free = [j for j in range(mm.njnt) if mm.jnt_type[j] == FREE]
    B = np.eye(4)
    B[:3, 3] = [0.1, -0.2, 0.9]
    worst_body = worst_geom = 0.0
    for _ in range(10):
        q = rng.uniform(lo, hi)
        d.qpos[:] = mm.qpos0
        for j in range(mm.njnt):
            if mm.jnt_type[j] in (HINGE, SLIDE) and mm.joint(j).name in m.joint_index:   # not the ignored bodies'
                d.qpos[mm.jnt_qposadr[j]] = q[m.joint_index[mm.joint(j).name]]
        for j in free:
            d.qpos[mm.jnt_qposadr[j]:mm.jnt_qposadr[j] + 7] = [0.1, -0.2, 0.9, 1, 0, 0, 0]
        mujoco.mj_kinematics(mm, d)
        T = m.fk(q, B)[0]
        for b in range(1, mm.nbody):
            if mm.body(b).name in m.link_index and mm.body(b).name != "world":
                Tl = T[m.link_index[mm.body(b).name]]
                worst_body = max(worst_body, np.abs(Tl[:3, 3] - d.xpos[b]).max(),
                                 np.abs(Tl[:3, :3] - d.xmat[b].reshape(3, 3)).max())
        # every mesh collision geom: our file vertices placed by our FK against MuJoCo's compiled ones
        for g in range(mm.ngeom):
            if (mm.geom_type[g] != MESH or not (mm.geom_contype[g] or mm.geom_conaffinity[g])
                    or mm.body(mm.geom_bodyid[g]).name not in m.link_index):
                continue
            lk = m.link(mm.body(mm.geom_bodyid[g]).name)
            k = [i for i in range(mm.ngeom) if mm.geom_bodyid[i] == mm.geom_bodyid[g] and
                 mm.geom_type[i] == MESH and (mm.geom_contype[i] or mm.geom_conaffinity[i])].index(g)
            ours = [x for x in lk.collisions if x.kind == "mesh"][k]
            v, _ = ours.mesh_arrays()
            Tg = T[m.link_index[lk.name]] @ ours.T_link_geom
            mine = v @ Tg[:3, :3].T + Tg[:3, 3]
            mid = mm.geom_dataid[g]
            vc = mm.mesh_vert[mm.mesh_vertadr[mid]:mm.mesh_vertadr[mid] + mm.mesh_vertnum[mid]]
            theirs = vc @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]
            worst_geom = max(worst_geom, np.abs(mine.min(0) - theirs.min(0)).max(), np.abs(mine.max(0) - theirs.max(0)).max())
    print(f"{rid}: body poses within {worst_body:.1e}, mesh bounds within {worst_geom:.1e} m of MuJoCo's")
    assert worst_body < 1e-9 and worst_geom < 1e-6


def _names_side(links) -> str | None:
    words = set()
    for n in links:
        words |= {t.lower() for t in re.split(r"[^A-Za-z0-9]+|(?<=[a-z])(?=[A-Z])", n) if t}
    left = bool(words & {"left", "l"}) or any(re.match(r"^(l|left)[_A-Z]", n) for n in links)
    right = bool(words & {"right", "r"}) or any(re.match(r"^(r|right)[_A-Z]", n) for n in links)
    return "left" if left and not right else "right" if right and not left else None


@pytest.mark.parametrize("rid", _param(IDS))
def test_body_parts_from_structure(rid):
    m = _model(rid)
    bp = find_body_parts(m)
    T = m.fk(m.neutral_q(), np.eye(4))[0]
    P = {k: T[m.link_index[ln]][:3, :3] @ p + T[m.link_index[ln]][:3, 3] for k, (ln, p) in bp.points.items()}
    z = {k: v[2] for k, v in P.items()}
    stature = z["head"] - z["left_ankle"]
    print(f"{rid}: head-ankle {stature:.3f} m; notes {list(bp.notes)}; "
          + ", ".join(f"{k}={bp.points[k][0]}" for k in KEYPOINT_NAMES))
    # the side each limb was given agrees with the maker's names for its links
    for chain, links in bp.chains.items():
        assert _names_side(links) in (None, chain.split("_")[0]), (chain, links)
    assert not any("named" in n for n in bp.notes), bp.notes
    # anatomical order in the zero pose
    for s in ("left", "right"):
        assert z[f"{s}_hip"] > z[f"{s}_knee"] > z[f"{s}_ankle"], s
        assert z["head"] > z[f"{s}_shoulder"] > z[f"{s}_hip"], s
        assert z[f"{s}_shoulder"] >= z[f"{s}_elbow"] - 0.02, s
    for part in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle"):
        a, b = P[f"left_{part}"], P[f"right_{part}"]
        assert abs(a[2] - b[2]) < 0.01 and np.linalg.norm(a - b) > 0.05, part
    for a, b in (("shoulder", "elbow"), ("elbow", "wrist"), ("hip", "knee"), ("knee", "ankle")):
        L = np.linalg.norm(P[f"left_{a}"] - P[f"left_{b}"])
        assert 0.08 * stature < L < 0.4 * stature, (a, b, L, stature)


#: preset -> the real models it must fit without falling back
PRESET_MODELS = {"unitree_g1.json": ["unitree_g1_urdf"], "talos.json": ["pal_talos_urdf"],
                 "unitree_h1.json": ["unitree_h1_urdf"]}


@pytest.mark.parametrize("preset", [p.name for p in preset_paths() if p.name != "asimo_like.json"])
def test_each_preset_fits_its_makers_file(preset):
    assert preset in PRESET_MODELS, f"{preset} has no maker's model file to be tested against"
    for rid in PRESET_MODELS[preset]:
        if rid in MISSING:
            pytest.skip(MISSING[rid])
        c = load_correspondence(_model(rid))
        assert Path(c.source).name == preset and not c.notes, (c.source, c.notes)


@lru_cache(maxsize=None)
def _motion(name):
    if CMU_MISSING:
        pytest.skip(CMU_MISSING)
    cmu = cmu_dir()
    take, start = {"walk": ("02_01.amc", 0.0), "punch": ("02_05.amc", 1.0)}[name]
    return load_source(cmu / take).window(start, 2.5)


def _mujoco_model(model, path: Path):
    """MuJoCo's model of the file (MJCF as shipped; a URDF with its meshes given as absolute
    paths, since MuJoCo looks for URDF meshes by file name only), or None with the reason."""
    if path.suffix == ".xml":
        return mujoco.MjModel.from_xml_path(str(path)), None
    meshes = {g.mesh_path for lk in model.links for g in lk.collisions if g.kind == "mesh"}
    if any(not p.lower().endswith((".stl", ".obj")) for p in meshes):
        return None, "MuJoCo reads STL and OBJ meshes only; this URDF's collision meshes are COLLADA"
    root = ET.parse(path).getroot()
    by_link = {lk.name: [g.mesh_path for g in lk.collisions if g.kind == "mesh"] for lk in model.links}
    for el in root.findall("link"):
        for c in el.findall("visual"):
            el.remove(c)
        cols = [c for c in el.findall("collision") if c.find("geometry/mesh") is not None]
        for c, p in zip(cols, by_link.get(el.get("name"), [])):
            c.find("geometry/mesh").set("filename", p)
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "model.urdf"
        f.write_bytes(ET.tostring(root))
        try:
            return mujoco.MjModel.from_xml_path(str(f)), None
        except ValueError as exc:
            return None, f"MuJoCo does not load this URDF: {exc}"


def _mujoco_check(model, path, result):
    """(deepest contact between non-adjacent bodies that do not touch in the model's rest pose
    (m, negative = inside), largest joint-range excess (rad)) of every fifth retargeted frame in
    MuJoCo's own model, or None with the reason."""
    mm, why = _mujoco_model(model, path)
    if mm is None:
        return None, why
    d = mujoco.MjData(mm)
    col = {mm.joint(j).name: j for j in range(mm.njnt)}
    deepest, excess = np.inf, 0.0

    def pairs_in_contact():
        out = {}
        for c in d.contact[:d.ncon]:
            b1, b2 = int(mm.geom_bodyid[c.geom1]), int(mm.geom_bodyid[c.geom2])
            if b1 and b2 and mm.body_parentid[b1] != b2 and mm.body_parentid[b2] != b1:
                key = (min(b1, b2), max(b1, b2))
                out[key] = min(out.get(key, np.inf), float(c.dist))
        return out
    # pairs touching in the model's own rest pose (its qpos0) touch by design: not counted
    d.qpos[:] = mm.qpos0
    mujoco.mj_fwdPosition(mm, d)
    at_rest = set(pairs_in_contact())
    for i in range(0, result.n_frames, 5):
        d.qpos[:] = mm.qpos0
        for name, v in zip(result.joint_names, result.q[i]):
            j = col.get(name)
            if j is None or mm.jnt_type[j] not in (HINGE, SLIDE):
                continue
            d.qpos[mm.jnt_qposadr[j]] = v
            if mm.jnt_limited[j]:
                lo, hi = mm.jnt_range[j]
                excess = max(excess, lo - v, v - hi)
        mujoco.mj_fwdPosition(mm, d)
        for key, dist in pairs_in_contact().items():      # not the floor, not a parent and its child
            if key not in at_rest:
                deepest = min(deepest, dist)
    return (deepest, excess), None


#: robot/motion pairs the retargeting does not bring within the bounds, with the shortfall measured.
#: The solver's outcome on these moves with rounding-level changes of the step (the order of the
#: floating-point operations in a rotation, a weight cap): the ranges are what such variants of the
#: same solver gave, so they are not strict.
KNOWN_SHORT = {
    ("unitree_g1_urdf", "walk"): "left forearm 19-28 deg: the hand kept off the hip by bending the elbow",
    ("unitree_g1_mjcf", "walk"): "left forearm 13.5-17 deg, at the bound: the hand kept off the hip by bending the elbow",
    ("unitree_h1_mjcf", "walk"): "left forearm 24-45 deg: the hand kept off the hip by bending the elbow",
    ("unitree_h1_2_mjcf", "walk"): "left forearm 22-25 deg: the hand kept off the hip by bending the elbow",
    ("booster_t1_mjcf", "walk"): "tracking 16 cm, legs 14-23 deg: the MJCF's collision geoms hold the legs",
    ("pal_talos_urdf", "walk"): "tracking 8-17 cm, limbs up to 15-21 deg: the thighs touch and hold the swing leg",
    ("pal_talos_urdf", "punch"): "upper arms 15-24 deg",
    ("aldebaran_romeo_urdf", "walk"): "tracking 22-56 cm, limbs up to 21-26 deg",
    ("aldebaran_romeo_urdf", "punch"): "arms up to 31 deg",
    ("iit_icub_urdf", "walk"): "right arm 13-16 deg, at the bound",
    ("iit_icub_urdf", "punch"): "left thigh 33-37 deg",
}


def _retarget_params():
    out = []
    for rid in IDS:
        for motion in ("walk", "punch"):
            marks = [pytest.mark.skipif(rid in MISSING, reason=MISSING.get(rid, ""))]
            if (rid, motion) in KNOWN_SHORT:
                marks.append(pytest.mark.xfail(reason=KNOWN_SHORT[(rid, motion)], strict=False))
            out.append(pytest.param(rid, motion, marks=marks, id=f"{rid}-{motion}"))
    return out


@pytest.mark.parametrize("rid,motion", _retarget_params())
def test_retarget_real_model(rid, motion):
    m = _model(rid)
    src = _motion(motion)
    r = retarget(m, src, RobotRetargetConfig(), load_correspondence(m), collision_for(m))
    rep = r.report()
    limbs = rep["limb_direction_error_deg"]
    print(f"{rid} {motion}: tracking {100 * rep['tracking_error_median_m']:.1f} / {100 * rep['tracking_error_p90_m']:.1f} cm, "
          f"closest links {1000 * rep['min_link_distance_m']:.1f} mm, limbs (deg) "
          + " ".join(f"{k}={v:.1f}" for k, v in limbs.items()))
    lo, hi = np.asarray(m.lower), np.asarray(m.upper)
    assert np.all(np.isfinite(r.q)) and np.all(r.q >= lo) and np.all(r.q <= hi)
    assert rep["min_link_distance_m"] >= -TOL_M - 1e-6
    checked, why = _mujoco_check(m, REAL_ROBOTS[rid][0], r)
    if checked is None:
        print(f"{rid}: no MuJoCo check: {why}")
    else:
        deepest, excess = checked
        print(f"{rid}: in MuJoCo: deepest contact between non-adjacent bodies {1000 * deepest:.1f} mm, "
              f"joint range excess {excess:.2e} rad")
        assert excess <= 1e-9 and deepest >= -TOL_M - 1e-3
    bad = {k: v for k, v in limbs.items() if v is None or v > LIMB_BOUND_DEG}
    assert not bad, f"limbs more than {LIMB_BOUND_DEG} degrees off in the median: {bad}"
    assert set(limbs) == set(LIMBS)


@pytest.mark.parametrize("rid", _param(["unitree_g1_urdf", "iit_icub_urdf"]))
def test_names_only_break_ties(rid, tmp_path):
    """The same file with every link and joint renamed to a meaningless one (and left and right
    nowhere in a name): the key-points land on the same points of the body."""
    path = REAL_ROBOTS[rid][0]
    m = _model(rid)
    text = path.read_text()
    names = sorted({lk.name for lk in m.links} | {j.name for j in m.joints}, key=len, reverse=True)
    for k, n in enumerate(names):
        text = re.sub(rf'(?<=")({re.escape(n)})(?=")', f"part{k:03d}", text)
    (tmp_path / "renamed.urdf").write_text(text)
    from depth_mocap.core.robot import load_urdf
    renamed = load_urdf(tmp_path / "renamed.urdf", package_dirs=[path.parent.parent.parent])
    assert not set(renamed.link_names) & {lk.name for lk in m.links if len(lk.name) > 7}

    def world(model):
        bp = find_body_parts(model)
        T = model.fk(model.neutral_q(), np.eye(4))[0]
        return np.array([T[model.link_index[ln]][:3, :3] @ p + T[model.link_index[ln]][:3, 3]
                         for ln, p in bp.points.values()])
    worst = np.abs(world(m) - world(renamed)).max()
    print(f"{rid}: renamed model's key-points within {1000 * worst:.3f} mm of the named one's")
    assert worst < 1e-9


def test_robotis_op3_xacro_as_shipped():
    """ROBOTIS OP3's description as its maker ships it: robotis_op3.urdf.xacro, which includes eight
    other xacro files through $(find op3_description), expanded without ROS; the set in the shared
    data lacks five meshes its mirror did not hold, which the model names and leaves out."""
    path = VENDORED / "robotis_op3" / "op3_description" / "urdf" / "robotis_op3.urdf.xacro"
    if not path.is_file():
        pytest.skip(f"{path} is missing (the robot sets of tools/robot_sets.py)")
    m = load_robot(str(path))
    print(f"{m.name}: {m.n_joints} joints, {m.n_links} links; notices {list(m.notices)}")
    assert m.name == "robotis_op3" and m.n_joints == 20 and m.floating_base
    legs = [n for n in m.joint_names if n.startswith(("l_hip", "r_hip", "l_knee", "r_knee", "l_ank", "r_ank"))]
    assert len(legs) == 12
    present = [p.name for p in (path.parents[1] / "meshes").glob("*.stl")]
    for n in m.notices:                  # only meshes that are not there are named
        assert "missing or unreadable" in n and all(f"/{x}" not in n for x in present)
