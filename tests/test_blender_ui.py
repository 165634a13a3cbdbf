"""The Mocap sidebar panels and the bone-map list (pip bpy cannot show a UI: draw into a recorder)."""


def test_panels_draw_only_existing_properties_and_operators(blender):
    """Draw every Mocap panel into a recording layout: each property and operator it names exists."""
    from depth_mocap.addon import ui

    bpy = blender
    seen = {"prop": [], "operator": []}

    class Layout:
        enabled = True

        def __getattr__(self, name):
            if name in ("row", "column", "box", "split"):
                return lambda *a, **k: Layout()
            if name in ("label", "separator"):
                return lambda *a, **k: None
            raise AttributeError(name)

        def prop(self, data, name, **kw):
            assert name in data.bl_rna.properties, (type(data).__name__, name)
            seen["prop"].append(name)

        def prop_search(self, data, name, search_data, search_name, **kw):
            assert name in data.bl_rna.properties and search_name in search_data.bl_rna.properties

        def operator(self, idname, **kw):
            mod, op = idname.split(".")
            assert op in dir(getattr(bpy.ops, mod)), idname
            seen["operator"].append(idname)

        def template_list(self, list_id, _id, data, prop, active_data, active_prop, **kw):
            assert getattr(bpy.types, list_id, None) is not None
            assert prop in data.bl_rna.properties and active_prop in active_data.bl_rna.properties

    s = bpy.context.scene.depth_mocap
    s.track_dir = "/tmp/x"
    s.bone_map.pairs.add().source = "head"
    for cls in (ui.DEPTHMOCAP_PT_main, ui.DEPTHMOCAP_PT_track, ui.DEPTHMOCAP_PT_bake, ui.DEPTHMOCAP_PT_retarget,
                ui.DEPTHMOCAP_PT_export):
        cls.draw(type("P", (), {"layout": Layout()})(), bpy.context)
    item = s.bone_map.pairs[0]
    ui.DEPTHMOCAP_UL_bone_map.draw_item(None, bpy.context, Layout(), s.bone_map, item, 0, s.bone_map, "active_index")
    for op in ("mocap.import_clip", "mocap.track", "mocap.create_rig", "mocap.bake", "mocap.show_keypoints",
               "mocap.retarget", "mocap.bone_map_detect", "mocap.bone_map_load", "mocap.bone_map_save",
               "mocap.bone_map_add", "mocap.bone_map_remove", "mocap.export_bvh", "mocap.export_fbx"):
        assert op in seen["operator"], op
    for prop in ("method", "smoothing", "smoothing_amount", "foot_lock", "heading", "root_motion", "target_rig", "rig"):
        assert prop in seen["prop"], prop
