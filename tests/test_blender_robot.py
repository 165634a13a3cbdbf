"""Robots in Blender (pip bpy): the robot armature with its visual meshes, bakes of robot motions checked
against the model's own FK, bad input, robot.blend, and Retarget to Robot on the sample track."""
from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from depth_mocap.core.errors import ConfigError, MissingBonesError
from depth_mocap.core.robot import example_robot_data_dir

ROBOTS = Path(__file__).resolve().parents[1] / "rigs" / "robots"
needs_erd = pytest.mark.skipif(example_robot_data_dir() is None, reason="example-robot-data is not installed")
MODELS = [str(ROBOTS / "asimo_like.urdf"), str(ROBOTS / "asimo_like.xml"),
          pytest.param("g1", marks=needs_erd)]


def _moving_links(model) -> set[str]:
    """Independently of core.robot.armature: the root and every child of a non-fixed joint."""
    return {model.root_link} | {j.child for j in model.joints if j.type != "fixed"}


def _bone_of_link(model, link: str) -> str:
    """The link's own bone if its parent joint moves, else the nearest moving ancestor's (walking the joints)."""
    parent = {j.child: j for j in model.joints}
    while link in parent and parent[link].type == "fixed":
        link = parent[link].parent
    return link


def _pose_matrices(obj) -> tuple[list[str], np.ndarray]:
    pbs = obj.pose.bones
    flat = np.zeros(16 * len(pbs), np.float32)
    pbs.foreach_get("matrix", flat)
    return [pb.name for pb in pbs], flat.reshape(-1, 4, 4).transpose(0, 2, 1).astype(np.float64)


def _rest_matrices(obj) -> tuple[list[str], np.ndarray]:
    bones = obj.data.bones
    flat = np.zeros(16 * len(bones), np.float32)
    bones.foreach_get("matrix_local", flat)
    return [b.name for b in bones], flat.reshape(-1, 4, 4).transpose(0, 2, 1).astype(np.float64)


def _visuals(bpy, arm):
    return [o for o in bpy.data.objects if o.parent == arm and o.type == "MESH"]


def _stl_unique_vertices(path: str) -> int:
    """Distinct vertex positions of a binary STL file, read with numpy (not trimesh)."""
    raw = Path(path).read_bytes()
    n = int(np.frombuffer(raw, "<u4", 1, 80)[0])
    assert len(raw) == 84 + 50 * n, f"{path} is not a binary STL"
    rec = np.frombuffer(raw, np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")]), n, 84)
    return len(np.unique(rec["v"].reshape(-1, 3), axis=0))


def _random_motion(model, n=12, seed=0, fps=24.0):
    """Joint angles uniform within the limits (+-3 rad where unlimited), a root that travels and turns."""
    from depth_mocap.core.robot.armature import RobotMotion

    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.lower), model.lower, -3.0)
    hi = np.where(np.isfinite(model.upper), model.upper, 3.0)
    q = rng.uniform(lo, hi, (n, model.n_joints))
    t = np.arange(n) / fps
    root = np.column_stack([0.8 * t, 0.3 * np.sin(3 * t), 0.7 + 0.05 * np.cos(5 * t)])
    quat = rng.normal(size=(n, 4))
    return RobotMotion(fps, model.joint_names, q, root, quat, model.name)


@pytest.mark.parametrize("spec", MODELS)
def test_import_robot_bones_meshes_and_rest(blender, spec):
    from depth_mocap.addon import api
    from depth_mocap.addon.robot import LINK_PROPERTY, VISUAL_PROPERTY, is_robot, load_robot_model
    from depth_mocap.core.robot.armature import geometry_mesh_arrays

    bpy = blender
    model = load_robot_model(spec)
    arm, result = api.import_robot(spec, bpy.context)
    print(result.summary())
    assert is_robot(arm) and not result.skipped
    # the armature names what to reload: presets by name, other files by path
    assert arm["depth_mocap_robot"] == ({str(ROBOTS / "asimo_like.urdf"): "asimo_like"}.get(spec, spec))
    # one bone per moving link, named after it, parented like the links
    names, rest = _rest_matrices(arm)
    assert set(names) == _moving_links(model) and len(names) == result.bones
    for b in arm.data.bones:
        j = model.parent_joint(b.name)
        assert (b.parent.name if b.parent else None) == (None if j is None else _bone_of_link(model, j.parent))
    # rest heads = FK link origins at the zero pose
    T0 = model.fk(np.zeros(model.n_joints))[0]
    heads = T0[[model.link_index[n] for n in names], :3, 3]
    err = np.abs(rest[:, :3, 3] - heads).max()
    print(f"{model.name}: {len(names)} bones, worst rest-head error {err:.1e} m")
    assert err < 1e-5
    # every visual: a mesh object parented to its link's bone, at T_world_link @ T_link_geom, vertices as the file
    vis = _visuals(bpy, arm)
    n_visuals = sum(len(lk.visuals) for lk in model.links)
    assert len(vis) == n_visuals == len(result.mesh_objects)
    worst = 0.0
    for o in vis:
        link = o[LINK_PROPERTY]
        g = model.link(link).visuals[o[VISUAL_PROPERTY]]
        assert o.parent_type == "BONE" and o.parent_bone == _bone_of_link(model, link)
        worst = max(worst, np.abs(np.array(o.matrix_world) - T0[model.link_index[link]] @ g.T_link_geom).max())
        if g.kind == "mesh" and g.mesh_path.lower().endswith(".stl"):
            assert len(o.data.vertices) == _stl_unique_vertices(g.mesh_path), g.mesh_path
        else:
            v, f = geometry_mesh_arrays(g)
            assert (len(o.data.vertices), len(o.data.polygons)) == (len(v), len(f))
            flat = np.zeros(3 * len(v), np.float32)
            o.data.vertices.foreach_get("co", flat)
            np.testing.assert_allclose(flat.reshape(-1, 3), v, atol=1e-6)
    print(f"{model.name}: {len(vis)} visuals, worst rest world-matrix error {worst:.1e}")
    assert worst < 1e-5


@pytest.mark.parametrize("spec", MODELS)
def test_bake_robot_motion_matches_core_fk(blender, spec):
    """Blender's evaluated pose (bones and the meshes riding on them) equals the model's FK link frames."""
    from depth_mocap.addon import api
    from depth_mocap.addon.bake import read_fcurves
    from depth_mocap.addon.robot import LINK_PROPERTY, VISUAL_PROPERTY, load_robot_model
    from depth_mocap.core.anim.skeleton import rigid_inverse
    from depth_mocap.core.robot.armature import link_frames, robot_skeleton

    bpy = blender
    model = load_robot_model(spec)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    arm, _ = api.import_robot(spec, bpy.context)
    first = api.bake_robot_motion(bpy.context, arm, _random_motion(model, seed=1), frame_start=5)
    first_keys = read_fcurves(arm)
    motion = _random_motion(model, seed=2)
    report = api.bake_robot_motion(bpy.context, arm, motion, frame_start=1)
    print(report.summary())
    assert report.action != first.action and arm.animation_data.action.name == report.action
    # the previous action is kept, with a fake user, and its keys are unchanged
    old = bpy.data.actions[first.action]
    assert old.use_fake_user
    arm.animation_data.action = old
    after = read_fcurves(arm)
    assert after.keys() == first_keys.keys()
    for k in first_keys:
        np.testing.assert_array_equal(after[k], first_keys[k])
    arm.animation_data.action = bpy.data.actions[report.action]
    assert (report.frame_start, report.frame_end) == (1, len(motion))
    assert (scene.frame_start, scene.frame_end) == (1, len(motion))

    T = link_frames(model, motion)                                          # (N, L, 4, 4) core FK
    rs = robot_skeleton(model)
    T_bone_link = {n: rs.T_link_bone[i] for i, n in enumerate(rs.bone_links)}
    vis = _visuals(bpy, arm)
    worst_bone = worst_vis = 0.0
    for i in range(len(motion)):
        scene.frame_set(1 + i)
        names, P = _pose_matrices(arm)
        # the link frame a pose bone carries: PoseBone.matrix @ inv(T_link_bone), the armature at the origin
        links = np.stack([P[k] @ rigid_inverse(T_bone_link[n]) for k, n in enumerate(names)])
        want = T[i, [model.link_index[n] for n in names]]
        worst_bone = max(worst_bone, np.abs(links - want).max())
        for o in vis:
            g = model.link(o[LINK_PROPERTY]).visuals[o[VISUAL_PROPERTY]]
            w = T[i, model.link_index[o[LINK_PROPERTY]]] @ g.T_link_geom
            worst_vis = max(worst_vis, np.abs(np.array(o.matrix_world) - w).max())
    print(f"{model.name}: {len(motion)} frames, worst pose-bone error {worst_bone:.1e}, visual meshes {worst_vis:.1e}")
    assert worst_bone < 1e-4 and worst_vis < 1e-4


def test_hinge_bones_turn_about_their_own_axis(blender):
    """A revolute joint's bone turns about its y axis by the joint angle: its quaternion keys are
    (cos q/2, 0, sin q/2, 0) (the URDF joint frame sits on the link origin)."""
    from depth_mocap.addon import api
    from depth_mocap.addon.bake import read_fcurves
    from depth_mocap.addon.robot import load_robot_model

    bpy = blender
    spec = str(ROBOTS / "asimo_like.urdf")
    model = load_robot_model(spec)
    arm, _ = api.import_robot(spec, bpy.context, meshes=False)
    motion = _random_motion(model, n=6, seed=3, fps=bpy.context.scene.render.fps)
    api.bake_robot_motion(bpy.context, arm, motion)
    keys = read_fcurves(arm)
    q = motion.q_for(model)
    for j, jn in enumerate(model.joint_names):
        child = model.joint(jn).child
        path = f'pose.bones["{child}"].rotation_quaternion'
        w, y = keys[(path, 0)][:, 1], keys[(path, 2)][:, 1]
        sign = np.sign(w[0]) if w[0] != 0 else 1.0
        np.testing.assert_allclose(2 * np.arctan2(sign * y, sign * w), q[:, j], atol=2e-6, err_msg=jn)
        for idx in (1, 3):
            assert np.abs(keys[(path, idx)][:, 1]).max() < 1e-6


def test_bake_refuses_other_joint_names(blender, tmp_path):
    from depth_mocap.addon import api
    from depth_mocap.addon.robot import load_robot_model
    from depth_mocap.core.robot.armature import RobotMotion

    bpy = blender
    spec = str(ROBOTS / "asimo_like.urdf")
    model = load_robot_model(spec)
    arm, _ = api.import_robot(spec, bpy.context, meshes=False)
    m = _random_motion(model, n=4)
    names = list(m.joint_names)
    names[0], names[3] = "left_hip_pitch_joint_of_g1", "waist_yaw_joint_of_g1"
    other = RobotMotion(m.fps, names, m.joint_pos_rad, m.root_pos, m.root_quat_wxyz)
    n_actions = len(bpy.data.actions)
    with pytest.raises(ConfigError) as info:
        api.bake_robot_motion(bpy.context, arm, other)
    msg = str(info.value)
    assert "left_hip_pitch_joint_of_g1" in msg and "waist_yaw_joint_of_g1" in msg
    assert m.joint_names[0] in msg and m.joint_names[3] in msg            # the robot joints the motion lacks
    assert len(bpy.data.actions) == n_actions and arm.animation_data is None
    # through the operator, from a robot_motion.npz file: the same message as a report, nothing changed
    path = tmp_path / "robot_motion.npz"
    np.savez(path, format=np.array("depth_mocap.robot_motion/1"), robot=np.array("g1"), fps=np.array(30.0),
             joint_names=np.array(names), joint_pos_rad=m.joint_pos_rad, root_pos=m.root_pos,
             root_quat_wxyz=m.root_quat_wxyz)
    bpy.context.scene.depth_mocap.robot_settings.robot = arm
    with pytest.raises(RuntimeError, match="waist_yaw_joint_of_g1"):
        bpy.ops.mocap.bake_robot_motion(filepath=str(path))
    assert len(bpy.data.actions) == n_actions
    # an armature that is not a robot
    from depth_mocap.addon.armature import create_armature
    from depth_mocap.core.anim.types import Skeleton
    plain = create_armature(bpy.context, Skeleton(("a",), [-1], np.eye(4)[None], [0.1]), "plain")
    with pytest.raises(ConfigError, match="not a robot armature"):
        api.bake_robot_motion(bpy.context, plain, m)
    # a robot armature that lost a bone
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    arm.data.edit_bones.remove(arm.data.edit_bones[model.joint(model.joint_names[5]).child])
    bpy.ops.object.mode_set(mode="OBJECT")
    with pytest.raises(MissingBonesError, match=model.joint(model.joint_names[5]).child):
        api.bake_robot_motion(bpy.context, arm, m)


def test_bake_operator_from_robot_motion_file(blender, tmp_path):
    from depth_mocap.addon.robot import load_robot_model
    from depth_mocap.core.robot.armature import link_frames

    bpy = blender
    spec = str(ROBOTS / "asimo_like.urdf")
    model = load_robot_model(spec)
    s = bpy.context.scene.depth_mocap
    s.robot_settings.preset = "asimo_like"
    assert bpy.ops.mocap.import_robot(use_settings=True) == {"FINISHED"}
    arm = s.robot_settings.robot
    assert arm is not None and len(arm.data.bones) == len(_moving_links(model))
    m = _random_motion(model, n=8, seed=4, fps=bpy.context.scene.render.fps)
    # another joint order in the file: the bake reorders by name
    perm = np.random.default_rng(0).permutation(model.n_joints)
    path = tmp_path / "robot_motion.npz"
    np.savez(path, format=np.array("depth_mocap.robot_motion/1"), robot=np.array(model.name), fps=np.array(m.fps),
             joint_names=np.array(m.joint_names)[perm], joint_pos_rad=m.joint_pos_rad[:, perm], root_pos=m.root_pos,
             root_quat_wxyz=m.root_quat_wxyz, min_link_distance_m=np.full(8, 0.012))
    s.bake_settings.frame_start = 3
    assert bpy.ops.mocap.bake_robot_motion(filepath=str(path)) == {"FINISHED"}
    T = link_frames(model, m)
    bpy.context.scene.frame_set(3 + 5)
    names, P = _pose_matrices(arm)
    k = names.index(model.root_link)
    np.testing.assert_allclose(P[k], T[5, model.link_index[model.root_link]], atol=1e-5)


def test_missing_and_unreadable_meshes(blender, tmp_path):
    """A URDF naming a mesh file that does not exist, or one that cannot be read: the robot imports
    without that mesh, and the report names it. A model file that does not exist: a clear report,
    nothing created."""
    bpy = blender
    (tmp_path / "broken.stl").write_bytes(b"this is not a mesh")
    urdf = textwrap.dedent("""\
        <robot name="two_links">
          <link name="base"><visual><geometry><mesh filename="{mesh}"/></geometry></visual>
            <visual><geometry><box size="0.1 0.2 0.3"/></geometry></visual></link>
          <link name="arm"><visual><geometry><cylinder radius="0.02" length="0.3"/></geometry></visual></link>
          <joint name="j" type="revolute"><parent link="base"/><child link="arm"/>
            <origin xyz="0 0 0.2"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" velocity="2" effort="5"/></joint>
        </robot>""")
    from depth_mocap.addon import api

    for mesh in ("meshes/nowhere.stl", "broken.stl"):
        path = tmp_path / f"robot_{Path(mesh).stem}.urdf"
        path.write_text(urdf.format(mesh=mesh))
        arm, result = api.import_robot(str(path), bpy.context)
        print(result.summary())
        # the robot as far as its files go: the mesh left out and named, the box and the arm there
        assert mesh in result.summary() and len(result.mesh_objects) == 2
        assert sorted(b.name for b in arm.data.bones) == ["arm", "base"]
    n_obj = len(bpy.data.objects)
    with pytest.raises(RuntimeError, match="no such robot model"):
        bpy.ops.mocap.import_robot(filepath=str(tmp_path / "absent.urdf"))
    assert len(bpy.data.objects) == n_obj


def test_write_robot_blend(blender, tmp_path):
    from depth_mocap.addon.bake import read_fcurves
    from depth_mocap.addon.robot import load_robot_model, write_robot_blend
    from depth_mocap.core.robot.armature import link_frames

    bpy = blender
    model = load_robot_model(str(ROBOTS / "asimo_like.xml"))
    m = _random_motion(model, n=10, seed=5, fps=100.0)
    out = write_robot_blend(model, {"fps": m.fps, "joint_names": np.array(m.joint_names),
                                    "joint_pos_rad": m.joint_pos_rad, "root_pos": m.root_pos,
                                    "root_quat_wxyz": m.root_quat_wxyz}, tmp_path / "robot.blend")
    assert out == (tmp_path / "robot.blend").resolve() and out.is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.blend"]          # no staging files left
    bpy.ops.wm.open_mainfile(filepath=str(out))
    scene = bpy.context.scene
    assert scene.render.fps / scene.render.fps_base == pytest.approx(100.0)
    assert (scene.frame_start, scene.frame_end) == (1, 10)
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    assert len(arms) == 1 and len(arms[0].data.bones) == len(_moving_links(model))
    assert len(_visuals(bpy, arms[0])) == sum(len(lk.visuals) for lk in model.links)
    assert all(len(co) in (1, 10) for co in read_fcurves(arms[0]).values())
    T = link_frames(model, m)
    scene.frame_set(7)
    names, P = _pose_matrices(arms[0])
    k = names.index(model.root_link)
    np.testing.assert_allclose(P[k], T[6, model.link_index[model.root_link]], atol=1e-5)
    with pytest.raises(ConfigError, match=".blend"):
        write_robot_blend(model, m, tmp_path / "robot.txt")


@pytest.fixture(scope="module")
def sample_track(sample_clip, tmp_path_factory):
    from depth_mocap.core.pipeline import TrackConfig, track_job
    from depth_mocap.core.progress import drain

    out = tmp_path_factory.mktemp("robot_track")
    drain(track_job(sample_clip, TrackConfig())).write(out)
    return out


def test_retarget_to_robot_end_to_end(blender, sample_track):
    """The operator on the sample track: D's retargeting with collision avoidance, the files, the bake."""
    from depth_mocap.addon import api
    from depth_mocap.addon.robot import load_robot_model
    from depth_mocap.core.robot.armature import RobotMotion, link_frames
    from depth_mocap.core.robot.motion_files import read_robot_motion

    bpy = blender
    s = bpy.context.scene.depth_mocap
    s.track_dir = str(sample_track)
    s.robot_settings.preset = "asimo_like"
    s.bake_settings.use_scene_fps = False
    assert bpy.ops.mocap.retarget_robot() == {"FINISHED"}
    arm = s.robot_settings.robot
    assert arm is not None and arm.animation_data.action.name.startswith("asimo_like_retarget")
    model = load_robot_model("asimo_like")
    folder = api.robot_motion_folder(str(sample_track), model)
    arrays = read_robot_motion(folder / "robot_motion.npz")
    motion = RobotMotion.from_arrays(arrays)
    q = motion.q_for(model)
    assert np.all(q >= model.lower - 1e-12) and np.all(q <= model.upper + 1e-12)
    d = arrays["min_link_distance_m"]
    print(f"retarget to asimo_like: {len(motion)} frames at {motion.fps:g} Hz, closest links {1000 * np.nanmin(d):.1f} mm, "
          f"smallest limit margin {arrays['limit_margin'].min():.3f}, tracking error median "
          f"{100 * np.nanmedian(arrays['tracking_error_m']):.1f} cm")
    # one key per motion frame (no resampling): the baked pose equals the model's FK of the motion
    T = link_frames(model, motion)
    scene = bpy.context.scene
    assert (scene.frame_start, scene.frame_end) == (1, len(motion))
    worst = 0.0
    for i in (0, len(motion) // 2, len(motion) - 1):
        scene.frame_set(1 + i)
        names, P = _pose_matrices(arm)
        k = names.index(model.root_link)
        worst = max(worst, np.abs(P[k] - T[i, model.link_index[model.root_link]]).max())
        vis = _visuals(bpy, arm)
        for o in vis[:5]:
            g = model.link(o["depth_mocap_link"]).visuals[o["depth_mocap_visual"]]
            w = T[i, model.link_index[o["depth_mocap_link"]]] @ g.T_link_geom
            worst = max(worst, np.abs(np.array(o.matrix_world) - w).max())
    assert worst < 1e-4
    # a second run bakes onto the same robot as a new action, with the key-point map of the panel
    n_arms = len([o for o in bpy.data.objects if o.type == "ARMATURE"])
    first = arm.animation_data.action.name
    s.robot_settings.map_path = str(ROBOTS / "asimo_like.json")
    assert bpy.ops.mocap.retarget_robot() == {"FINISHED"}
    import json
    assert json.loads((folder / "report.json").read_text())["correspondence"] == str(ROBOTS / "asimo_like.json")
    assert len([o for o in bpy.data.objects if o.type == "ARMATURE"]) == n_arms
    assert arm.animation_data.action.name != first and first in bpy.data.actions


def test_retarget_to_robot_needs_a_track(blender):
    bpy = blender
    with pytest.raises(RuntimeError, match="track a clip first"):
        bpy.ops.mocap.retarget_robot()


def test_retarget_command_writes_robot_blend(blender, tmp_path, cmu_takes):
    """``depth-mocap retarget`` (the command, in its own process) adds robot.blend beside its files."""
    import subprocess
    import sys
    from pathlib import Path

    from depth_mocap.addon import compat

    out = tmp_path / "rt"
    r = subprocess.run([str(Path(sys.executable).parent / "depth-mocap"), "retarget", "--motion", str(cmu_takes / "02_01.amc"),
                        "--robot", "asimo_like", "--out", str(out), "--seconds", "0.5", "--rate", "50"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["report.json", "robot.blend", "robot_motion.csv",
                                                      "robot_motion.npz"]
    with np.load(out / "robot_motion.npz") as z:
        n = len(z["joint_pos_rad"])
    blender.ops.wm.open_mainfile(filepath=str(out / "robot.blend"), load_ui=False)
    arms = [o for o in blender.data.objects if o.type == "ARMATURE"]
    assert len(arms) == 1 and arms[0].animation_data.action is not None
    curves = compat.action_fcurves_of(arms[0])
    assert curves and max(len(fc.keyframe_points) for fc in curves) == n
    assert any(o.type == "MESH" and o.parent is arms[0] for o in blender.data.objects)
