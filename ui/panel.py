"""The "Glossy Planes" sidebar tab and the render engine's panel. Draws and calls operators;
nothing imports this module."""
import json

import bpy

from ..core.stats import summary_lines
from ..preferences import draw_mitsuba_status


#: The method's parameters, drawn in the collapsed Advanced sub-panels.
ADVANCED = ("d_pix", "psi", "phi", "lobe_cutoff", "max_planes", "max_rays", "supersample",
            "sampling", "use_mipmaps", "mode", "per_vertex")


def draw_shine(row, ob, active: bool):
    """A reflector's shine and where it comes from: its material's Roughness (live, the
    value shown) or Shine, set by hand (editing it makes it the override)."""
    from ..operators.scene_reader import shine_from_material
    follows = shine_from_material(ob) if ob.glossy_planes.shine_source == "MATERIAL" else None
    if follows is not None:
        row.label(text=f"Shine {follows:.4g} from Roughness")
        row.prop(ob.glossy_planes, "shine_source", text="")
        return
    row.prop(ob.glossy_planes, "shine")
    if active:
        row.operator("glossy_planes.shine_from_roughness", text="", icon="MATERIAL")


def draw_lighting(layout, scene):
    """The radiance model: lit by the scene's lights (with shadows) and world, or unlit."""
    row = layout.row(align=True)
    row.prop(scene.glossy_planes, "lighting", text="")
    sub = row.row(align=True)
    sub.active = scene.glossy_planes.lighting != "UNLIT"
    sub.prop(scene.glossy_planes, "use_shadows", toggle=True)


def draw_quality_menu(layout):
    """Quality: the presets menu (built-in and the user's own) with add and remove."""
    row = layout.row(align=True)
    row.menu("GLOSSY_PLANES_MT_quality_presets", text="Quality")
    row.operator("glossy_planes.quality_preset_add", text="", icon="ADD")
    row.operator("glossy_planes.quality_preset_add", text="", icon="REMOVE").remove_active = True


def draw_advanced(layout, settings):
    col = layout.column(align=True)
    for name in ADVANCED:
        sub = col.row()
        sub.enabled = name != "per_vertex" or settings.mode == "MULTIPASS"
        sub.prop(settings, name)


def draw_stats(layout, settings):
    if not settings.last_stats_json:
        layout.label(text="No render yet")
        return
    try:
        stats = json.loads(settings.last_stats_json)
    except ValueError:
        layout.label(text="Statistics unreadable", icon="ERROR")
        return
    col = layout.column(align=True)
    for line in summary_lines(stats):
        col.label(text=line)


class GlossyPlanesSidebar:
    """What the sidebar's panels share (as Cycles' panels share CyclesButtonsPanel)."""
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Glossy Planes"


class VIEW3D_PT_glossy_planes(GlossyPlanesSidebar, bpy.types.Panel):
    bl_label = "Glossy Planes"

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        draw_quality_menu(layout)
        layout.prop(scene.glossy_planes, "auto_targets")
        draw_lighting(layout, scene)
        box = layout.box()
        box.label(text="Selected objects")
        row = box.row(align=True)
        for role, label in (("REFLECTOR", "Reflector"), ("TARGET", "Target"), ("AUTO", "Auto"),
                            ("NONE", "None")):
            row.operator("glossy_planes.set_role", text=label).role = role
        for ob in [o for o in context.selected_objects if hasattr(o, "glossy_planes")][:8]:
            row = box.row(align=True)
            row.prop(ob.glossy_planes, "role", text=ob.name)
            if ob.glossy_planes.role == "REFLECTOR":
                draw_shine(row, ob, ob == context.active_object)
        layout.operator("glossy_planes.render", icon="RENDER_STILL")
        row = layout.row(align=True)
        row.operator("glossy_planes.export_mitsuba", icon="EXPORT")
        row.operator("glossy_planes.compare", icon="GRAPH")
        draw_mitsuba_status(layout.box())


class AdvancedParameters:
    """The collapsed sub-panel of the method's parameters, in the sidebar and the render
    properties alike."""
    bl_label = "Advanced"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        draw_advanced(self.layout, context.scene.glossy_planes)


class VIEW3D_PT_glossy_planes_advanced(AdvancedParameters, GlossyPlanesSidebar, bpy.types.Panel):
    bl_parent_id = "VIEW3D_PT_glossy_planes"


class VIEW3D_PT_glossy_planes_stats(GlossyPlanesSidebar, bpy.types.Panel):
    bl_label = "Last Render"
    bl_parent_id = "VIEW3D_PT_glossy_planes"

    def draw(self, context):
        draw_stats(self.layout, context.scene.glossy_planes)


class GlossyPlanesRenderProperties:
    """The render engine's panels in Properties > Render."""
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    COMPAT_ENGINES = {"GLOSSY_PLANES"}

    @classmethod
    def poll(cls, context):
        return context.engine in cls.COMPAT_ENGINES


class RENDER_PT_glossy_planes(GlossyPlanesRenderProperties, bpy.types.Panel):
    bl_label = "Glossy Planes"

    def draw(self, context):
        draw_quality_menu(self.layout)
        self.layout.prop(context.scene.glossy_planes, "auto_targets")
        draw_lighting(self.layout, context.scene)
        draw_stats(self.layout.box(), context.scene.glossy_planes)


class RENDER_PT_glossy_planes_advanced(AdvancedParameters, GlossyPlanesRenderProperties, bpy.types.Panel):
    bl_parent_id = "RENDER_PT_glossy_planes"


classes = (VIEW3D_PT_glossy_planes, VIEW3D_PT_glossy_planes_advanced, VIEW3D_PT_glossy_planes_stats,
           RENDER_PT_glossy_planes, RENDER_PT_glossy_planes_advanced)
register, unregister = bpy.utils.register_classes_factory(classes)
