"""The panels draw against a recording layout with a real bpy context, and show what the
last render did; the role and shine helpers work on real objects."""
import pytest

from blender_helpers import render


class RecordingLayout:
    """Stands in for bpy.types.UILayout: records every prop, operator and label."""

    def __init__(self, log=None):
        self.log = [] if log is None else log
        self.enabled = True

    def _child(self, *a, **k):
        return RecordingLayout(self.log)

    row = column = box = split = _child

    def prop(self, data, name, **kw):
        assert hasattr(data, name), name           # a misspelt property fails here
        self.log.append(("prop", name))

    def operator(self, idname, **kw):
        self.log.append(("operator", idname))

        class Props:
            pass
        return Props()

    def label(self, text="", **kw):
        self.log.append(("label", text))

    def menu(self, idname, **kw):
        self.log.append(("menu", idname))

    def separator(self, **kw):
        pass


def draw(panel_cls, context):
    """Call the panel's own draw() with a recording layout (bpy Panel instances cannot be
    built outside Blender's UI, so `self` is a stand-in holding the layout)."""
    layout = RecordingLayout()
    stand_in = type("P", (), {"layout": layout})()
    panel_cls.draw(stand_in, context)
    return layout.log


def test_sidebar_and_render_panels_draw(demo):
    import bpy
    from glossy_planes.ui import panel
    floor = bpy.data.objects["Floor"]
    bpy.context.view_layer.objects.active = floor
    floor.select_set(True)
    log = draw(panel.VIEW3D_PT_glossy_planes, bpy.context)
    assert log[0] == ("menu", "GLOSSY_PLANES_MT_quality_presets")      # Quality at the top
    props = {n for kind, n in log if kind == "prop"}
    assert {"role", "shine", "auto_targets"} <= props
    advanced = {n for kind, n in draw(panel.VIEW3D_PT_glossy_planes_advanced, bpy.context) if kind == "prop"}
    assert set(panel.ADVANCED) == advanced and len(advanced) == 11
    assert {"lighting", "use_shadows"} <= props
    assert panel.VIEW3D_PT_glossy_planes_advanced.bl_options == {"DEFAULT_CLOSED"}
    ops = {n for kind, n in log if kind == "operator"}
    assert {"glossy_planes.render", "glossy_planes.export_mitsuba", "glossy_planes.compare",
            "glossy_planes.set_role", "glossy_planes.shine_from_roughness"} <= ops
    assert ("label", "No render yet") in draw(panel.VIEW3D_PT_glossy_planes_stats, bpy.context)
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(0, 1, -3))
    bpy.context.active_object.name = "Buried"
    bpy.context.active_object.glossy_planes.role = "TARGET"
    render()
    labels = [t for kind, t in draw(panel.VIEW3D_PT_glossy_planes_stats, bpy.context) if kind == "label"]
    assert any(l.startswith("RedBox:") and "planes" in l for l in labels)
    assert any(l.startswith("Buried: skipped") for l in labels)
    assert any(l.startswith("Floor:") and "rays" in l for l in labels)
    assert any(l.startswith("sample_textures:") and l.endswith("ms") for l in labels)
    log = draw(panel.RENDER_PT_glossy_planes, bpy.context)
    assert ("menu", "GLOSSY_PLANES_MT_quality_presets") in log and any(k == "label" for k, _ in log)
    assert ("prop", "d_pix") in draw(panel.RENDER_PT_glossy_planes_advanced, bpy.context)


def test_role_and_shine_operators(demo):
    import bpy
    for ob in bpy.context.selected_objects:
        ob.select_set(False)
    red = bpy.data.objects["RedBox"]
    red.select_set(True)
    assert bpy.ops.glossy_planes.set_role(role="REFLECTOR") == {"FINISHED"}
    assert red.glossy_planes.role == "REFLECTOR"
    floor = bpy.data.objects["Floor"]
    bpy.context.view_layer.objects.active = floor
    assert bpy.ops.glossy_planes.shine_from_roughness() == {"FINISHED"}
    # roughness 0.2 → α = 0.04 → shine = (2/α² − 2)/4
    assert floor.glossy_planes.shine == pytest.approx((2 / 0.04 ** 2 - 2) / 4, rel=1e-4)
    red.select_set(False)
    bpy.context.view_layer.objects.active = bpy.data.objects["Camera"]
    with pytest.raises(RuntimeError, match="no Principled BSDF"):
        bpy.ops.glossy_planes.shine_from_roughness()
    # a first-time user's slips: no role given, and a camera or lamp selected
    red.select_set(True)
    with pytest.raises(RuntimeError, match="say which role"):
        bpy.ops.glossy_planes.set_role()
    assert red.glossy_planes.role == "REFLECTOR"          # left as it was
    red.select_set(False)
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", "POINT"))
    bpy.context.scene.collection.objects.link(lamp)
    lamp.select_set(True)
    with pytest.raises(RuntimeError, match="Lamp: a light object cannot have a role"):
        bpy.ops.glossy_planes.set_role(role="TARGET")
    lamp.select_set(False)
    with pytest.raises(RuntimeError, match="select one or more geometry objects first"):
        bpy.ops.glossy_planes.set_role(role="TARGET")


def test_a_reflector_without_faces_is_named(demo):
    """A reflector whose mesh has vertices and edges only: the render is refused with its
    name and the cause, not a 'mirror rays reach nothing' for every target."""
    import bpy
    floor = bpy.data.objects["Floor"]
    me = bpy.data.meshes.new("Edges")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (1, 1, 0)], [(0, 1), (1, 2)], [])
    floor.data = me
    bpy.context.view_layer.update()
    with pytest.raises(RuntimeError, match="reflector 'Floor' has no faces"):
        bpy.ops.glossy_planes.render()


def test_panel_and_preferences_name_the_mitsuba_variant(demo):
    """Before a check the panel says so; after the Check Mitsuba operator it names the
    variant in use and what it costs; the preferences show the LLVM auto-detection."""
    import bpy
    from glossy_planes import preferences
    from glossy_planes.groundtruth import reference
    from glossy_planes.ui import panel
    reference._last.clear()
    labels = [t for k, t in draw(panel.VIEW3D_PT_glossy_planes, bpy.context) if k == "label"]
    assert "Mitsuba: not checked yet" in labels
    assert bpy.ops.glossy_planes.check_mitsuba() == {"FINISHED"}
    status = reference.last_status()
    assert status.ok and status.variant == "llvm_ad_rgb"
    labels = [t for k, t in draw(panel.VIEW3D_PT_glossy_planes, bpy.context) if k == "label"]
    assert f"Mitsuba {status.version}: llvm_ad_rgb" in labels and status.cost in labels
    prefs = type("Prefs", (), {"llvm_path": "", "layout": RecordingLayout()})()
    preferences.GlossyPlanesPreferences.draw(prefs, bpy.context)
    text = [t for k, t in prefs.layout.log if k == "label"]
    assert any(t.startswith("Auto-detected: ") and "LLVM" in t for t in text), text
    assert preferences.llvm_path(bpy.context) == ""     # a checkout has no preferences entry


def test_quality_presets_from_the_menu(demo, tmp_path, monkeypatch):
    """The menu lists the built-in presets; choosing one sets the scene's parameters to the
    preset's values (ψ in the units the property takes: radians from the preset's pixels);
    the user's own preset is saved and listed through Blender's preset system."""
    import bpy
    from glossy_planes.core import presets
    from glossy_planes.ui import presets_menu
    menu_cls = presets_menu.GLOSSY_PLANES_MT_quality_presets
    layout = RecordingLayout()
    listed = []
    stand_in = type("M", (), {"layout": layout, "preset_subdir": menu_cls.preset_subdir,
                              "preset_operator": menu_cls.preset_operator,
                              "path_menu": lambda self, paths, op, **kw: listed.append((paths, op))})()
    menu_cls.draw(stand_in, bpy.context)
    assert [n for k, n in layout.log if k == "operator"] == ["glossy_planes.apply_preset"] * 4
    assert listed and listed[0][1] == "script.execute_preset"     # then the user's own presets
    s = bpy.context.scene.glossy_planes
    assert bpy.ops.glossy_planes.apply_preset(preset="draft") == {"FINISHED"}
    p = presets.PRESETS["draft"]
    assert (s.d_pix, s.max_rays, s.max_planes, s.supersample) == (p.d_pix, p.max_rays, p.max_planes, p.supersample)
    from glossy_planes.operators.scene_reader import read_camera
    c = read_camera(bpy.context.scene)
    assert s.psi == pytest.approx(p.psi_pixels * c.fov_y / c.height, rel=1e-6)
    assert bpy.ops.glossy_planes.apply_preset(preset="default") == {"FINISHED"}
    assert s.psi == 0.0 and s.max_rays == presets.DEFAULT.max_rays
    # a preset of the user's own, in a temporary scripts folder
    monkeypatch.setattr(bpy.utils, "user_resource", lambda kind, path="", create=False:
                        str(tmp_path / path) if not create else
                        (tmp_path / path).mkdir(parents=True, exist_ok=True) or str(tmp_path / path))
    s.max_rays = 21
    assert bpy.ops.glossy_planes.quality_preset_add(name="Mine") == {"FINISHED"}
    saved = list((tmp_path / "presets" / "glossy_planes" / "quality").glob("*.py"))
    assert [f.name for f in saved] == ["Mine.py"]
    assert "scene.glossy_planes.max_rays = 21" in saved[0].read_text()
    s.max_rays = 5
    assert bpy.ops.script.execute_preset(filepath=str(saved[0]),
                                         menu_idname="GLOSSY_PLANES_MT_quality_presets") == {"FINISHED"}
    assert s.max_rays == 21
