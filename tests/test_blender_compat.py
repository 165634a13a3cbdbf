"""The compat shims (addon/compat.py) on this Blender line; the zip smoke runs the same code paths
(track, rig, bake through the operators) on 4.2, 5.0 and 5.3."""


def test_fcurve_and_exporter_shims(blender):
    """new_fcurve (legacy action_group vs channelbag group_name), operator_kwargs, ensure_bundled_addon."""
    from depth_mocap.addon import compat

    bpy = blender
    obj = bpy.data.objects.new("o", None)
    action = bpy.data.actions.new("a")
    fcs = compat.fcurves_for_new_animation(action, obj)
    fc = compat.new_fcurve(fcs, "location", 1, "Grp")
    assert fc.group.name == "Grp" and fc.array_index == 1
    assert [f.data_path for f in compat.action_fcurves_of(obj)] == ["location"]
    compat.ensure_bundled_addon("io_anim_bvh")
    compat.ensure_bundled_addon("io_anim_bvh")  # twice is fine
    kw = compat.operator_kwargs(bpy.ops.export_anim.bvh, filepath="x.bvh", no_such_option=3)
    assert kw == {"filepath": "x.bvh"}


def test_action_shims_match_the_line(blender):
    """Legacy F-curves up to 4.5, slots from 4.4: the detected features agree with the version."""
    from depth_mocap.addon import compat

    v = blender.app.version
    assert compat.action_has_legacy_fcurves() == (v < (5, 0, 0))
    assert compat.action_has_slots() == (v >= (4, 4, 0))
