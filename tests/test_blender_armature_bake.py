"""Armature <-> Skeleton round trip and the bulk action writer (pip bpy), independent of tracking."""
import numpy as np
import pytest

from depth_mocap.core.anim.types import FCurveData, Skeleton
from depth_mocap.core.errors import ConfigError, MissingBonesError


def _rot(axis, ang):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K


def _skeleton(seed=0) -> Skeleton:
    """A small branching skeleton with arbitrary rolls; one child connected to its parent's tail."""
    rng = np.random.default_rng(seed)
    names = ("root", "spine", "arm.L", "arm.R", "hand.L", 'we"ird\\name')
    parents = np.array([-1, 0, 1, 1, 2, 0])
    lengths = np.array([0.2, 0.35, 0.3, 0.28, 0.12, 0.05])
    rest = np.zeros((6, 4, 4))
    rest[:, 3, 3] = 1
    for i in range(6):
        rest[i, :3, :3] = _rot(rng.normal(size=3), rng.uniform(-np.pi, np.pi))
        rest[i, :3, 3] = rng.normal(scale=0.3, size=3)
    # hand.L starts exactly at arm.L's tail (a connected bone)
    rest[4, :3, 3] = rest[2, :3, 3] + rest[2, :3, 1] * lengths[2]
    return Skeleton(names, parents, rest, lengths)


def _compare(a: Skeleton, b: Skeleton, atol=1e-5):
    assert set(a.names) == set(b.names)
    for i, n in enumerate(a.names):
        j = b.index(n)
        pa = a.names[a.parents[i]] if a.parents[i] >= 0 else None
        pb = b.names[b.parents[j]] if b.parents[j] >= 0 else None
        assert pa == pb, n
        np.testing.assert_allclose(b.rest_matrix[j], a.rest_matrix[i], atol=atol, err_msg=n)
        assert b.length_m[j] == pytest.approx(a.length_m[i], abs=atol)


def test_armature_round_trip(blender):
    from depth_mocap.addon.armature import create_armature, is_our_rig, skeleton_from_armature

    bpy = blender
    skel = _skeleton()
    obj = create_armature(bpy.context, skel, "Rig")
    assert is_our_rig(obj) and obj.type == "ARMATURE" and bpy.context.mode == "OBJECT"
    assert obj.data.bones["hand.L"].use_connect and not obj.data.bones["arm.R"].use_connect
    back = skeleton_from_armature(obj)
    _compare(skel, back)
    worst = max(np.abs(back.rest_matrix[back.index(n)] - skel.rest_matrix[i]).max() for i, n in enumerate(skel.names))
    print(f"armature round trip: worst rest-matrix difference {worst:.2e}")
    # and back into Blender again: the second generation matches the first
    again = skeleton_from_armature(create_armature(bpy.context, back, "Rig2"))
    _compare(back, again)


def test_reader_orders_parents_first_and_matches_bone_matrices(blender):
    from depth_mocap.addon.armature import skeleton_from_armature

    bpy = blender
    arm = bpy.data.armatures.new("user")
    obj = bpy.data.objects.new("user", arm)
    bpy.context.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    # children created before their parents: Blender keeps creation order, we must not
    c = arm.edit_bones.new("child")
    c.head, c.tail, c.roll = (0, 0, 1), (0, 0.2, 1.5), 0.4
    p = arm.edit_bones.new("parent")
    p.head, p.tail = (0, 0, 0), (0, 0, 1)
    c.parent = p
    bpy.ops.object.mode_set(mode="OBJECT")
    skel = skeleton_from_armature(obj)
    assert skel.names == ("parent", "child") and list(skel.parents) == [-1, 0]
    for i, n in enumerate(skel.names):
        np.testing.assert_allclose(skel.rest_matrix[i], np.array(arm.bones[n].matrix_local), atol=1e-6)
        assert skel.length_m[i] == pytest.approx(arm.bones[n].length, abs=1e-6)


def test_scaled_armature_is_refused(blender):
    from depth_mocap.addon.armature import create_armature, skeleton_from_armature

    bpy = blender
    obj = create_armature(bpy.context, _skeleton(), "Rig")
    obj.scale = (1.0, 2.0, 1.0)
    bpy.context.view_layer.update()
    with pytest.raises(ConfigError, match="apply its scale"):
        skeleton_from_armature(obj)
    obj.scale = (1, 1, 1)
    obj.rotation_euler = (0.3, 0.2, 0.1)  # rotated is fine
    bpy.context.view_layer.update()
    skeleton_from_armature(obj)
    mesh = bpy.data.objects.new("m", bpy.data.meshes.new("m"))
    with pytest.raises(ConfigError, match="not an armature"):
        skeleton_from_armature(mesh)


def _bone_curves(skel, n=40, start=5.0, seed=1):
    """Quaternion curves for every bone and location curves for the root, (frame, value) keys."""
    rng = np.random.default_rng(seed)
    frames = start + np.arange(n, dtype=float)
    out, want_q = [], {}
    for name in skel.names:
        q = rng.normal(size=4) + np.array([3.0, 0, 0, 0])
        w = np.cumsum(rng.normal(scale=0.05, size=(n, 4)), axis=0) + q
        w /= np.linalg.norm(w, axis=1, keepdims=True)
        want_q[name] = w
        path = f'pose.bones["{name.replace(chr(92), chr(92) * 2).replace(chr(34), chr(92) + chr(34))}"]'
        for k in range(4):
            out.append(FCurveData(path + ".rotation_quaternion", k, name, np.column_stack([frames, w[:, k]])))
    root_loc = np.cumsum(rng.normal(scale=0.01, size=(n, 3)), axis=0)
    for k in range(3):
        out.append(FCurveData(f'pose.bones["root"].location', k, "root", np.column_stack([frames, root_loc[:, k]])))
    return out, want_q, root_loc, frames


def test_write_action_bulk_keys_read_back_and_evaluate(blender):
    from depth_mocap.addon import compat
    from depth_mocap.addon.armature import create_armature
    from depth_mocap.addon.bake import bone_of_path, read_fcurves, write_action

    bpy = blender
    skel = _skeleton()
    obj = create_armature(bpy.context, skel, "Rig")
    curves, want_q, root_loc, frames = _bone_curves(skel)
    action = write_action(obj, curves, "Mocap")
    assert obj.animation_data.action == action
    if compat.action_has_slots():
        assert obj.animation_data.action_slot is not None
    got = read_fcurves(obj)
    assert len(got) == len(curves)
    for c in curves:
        np.testing.assert_allclose(got[(c.data_path, c.index)], c.co, atol=1e-6)
    groups = {fc.data_path: fc.group.name for fc in compat.action_fcurves_of(obj)}
    assert all(groups[p] == bone_of_path(p)[0] for p in groups)
    assert all(kp.interpolation == "LINEAR" for fc in compat.action_fcurves_of(obj) for kp in fc.keyframe_points)
    assert all(pb.rotation_mode == "QUATERNION" for pb in obj.pose.bones)
    for f in (0, 17, 39):
        bpy.context.scene.frame_set(int(frames[f]))
        for name in skel.names:
            q = np.array(obj.pose.bones[name].rotation_quaternion)
            np.testing.assert_allclose(q, want_q[name][f], atol=1e-6)
        np.testing.assert_allclose(np.array(obj.pose.bones["root"].location), root_loc[f], atol=1e-6)


def test_write_action_never_modifies_the_previous_action(blender):
    from depth_mocap.addon.armature import create_armature
    from depth_mocap.addon.bake import read_fcurves, write_action

    bpy = blender
    skel = _skeleton()
    obj = create_armature(bpy.context, skel, "Rig")
    first, *_ = _bone_curves(skel, n=10, seed=3)
    user = write_action(obj, first, "UserAction")
    user.use_fake_user = False
    before = read_fcurves(obj)
    second, *_ = _bone_curves(skel, n=25, seed=4)
    mine = write_action(obj, second, "UserAction")  # same name: still a new action
    assert mine != user and mine.name != user.name and obj.animation_data.action == mine
    assert user.use_fake_user, "the replaced action must survive saving"
    obj.animation_data.action = user
    after = read_fcurves(obj)
    assert before.keys() == after.keys()
    for k in before:
        np.testing.assert_array_equal(before[k], after[k])


def test_write_action_missing_bone_changes_nothing(blender):
    from depth_mocap.addon.armature import create_armature
    from depth_mocap.addon.bake import write_action

    bpy = blender
    obj = create_armature(bpy.context, _skeleton(), "Rig")
    bad = [FCurveData('pose.bones["nope"].rotation_quaternion', 0, "nope", np.array([[1.0, 1.0]])),
           FCurveData('pose.bones["gone"].location', 1, "gone", np.array([[1.0, 0.0]]))]
    with pytest.raises(MissingBonesError, match="gone, nope"):
        write_action(obj, bad, "X")
    assert len(bpy.data.actions) == 0 and obj.animation_data is None
    dup = [FCurveData("location", 0, "Object Transforms", np.array([[1.0, 0.0]]))] * 2
    with pytest.raises(ConfigError, match="twice"):
        write_action(obj, dup, "X")
    assert len(bpy.data.actions) == 0


def test_object_curves_on_an_empty(blender):
    """Object-level channels (root motion on the object, key-point markers) use the same writer."""
    from depth_mocap.addon.bake import read_fcurves, write_action

    bpy = blender
    empty = bpy.data.objects.new("marker", None)
    bpy.context.collection.objects.link(empty)
    frames = np.arange(1, 8, dtype=float)
    curves = [FCurveData("location", k, "Object Transforms", np.column_stack([frames, frames * (k + 1) * 0.1]))
              for k in range(3)]
    curves += [FCurveData("rotation_quaternion", k, "Object Transforms",
                          np.column_stack([frames, np.full(7, [1.0, 0, 0, 0][k])])) for k in range(4)]
    write_action(empty, curves, "marker")
    assert empty.rotation_mode == "QUATERNION"
    assert len(read_fcurves(empty)) == 7
    bpy.context.scene.frame_set(4)
    np.testing.assert_allclose(np.array(empty.location), [0.4, 0.8, 1.2], atol=1e-6)
