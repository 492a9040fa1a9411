"""The "Glossy Planes" sidebar tab and the render engine's panel. Draws and calls operators;
nothing imports this module."""
import json

import bpy

from ..core.stats import summary_lines
from ..preferences import draw_mitsuba_status


def draw_quality(layout, settings):
    col = layout.column(align=True)
    col.prop(settings, "auto_targets")
    col.prop(settings, "mode")
    sub = col.row()
    sub.enabled = settings.mode == "MULTIPASS"
    sub.prop(settings, "per_vertex")
    col.separator()
    col.prop(settings, "d_pix")
    col.prop(settings, "psi")
    col.prop(settings, "phi")
    col.prop(settings, "lobe_cutoff")
    col.prop(settings, "max_planes")
    col.prop(settings, "max_rays")
    col.prop(settings, "supersample")
    col.prop(settings, "sampling")
    col.prop(settings, "use_mipmaps")
    col.prop(settings, "use_lights")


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


class VIEW3D_PT_glossy_planes(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Glossy Planes"
    bl_label = "Glossy Planes"

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        ob = context.active_object
        box = layout.box()
        box.label(text="Selected objects")
        row = box.row(align=True)
        for role, label in (("REFLECTOR", "Reflector"), ("TARGET", "Target"), ("AUTO", "Auto"),
                            ("NONE", "None")):
            row.operator("glossy_planes.set_role", text=label).role = role
        if ob is not None and hasattr(ob, "glossy_planes"):
            box.prop(ob.glossy_planes, "role", text=f"{ob.name}")
            if ob.glossy_planes.role == "REFLECTOR":
                row = box.row(align=True)
                row.prop(ob.glossy_planes, "shine")
                row.operator("glossy_planes.shine_from_roughness", text="", icon="MATERIAL")
        layout.separator()
        draw_quality(layout, scene.glossy_planes)
        layout.operator("glossy_planes.render", icon="RENDER_STILL")
        row = layout.row(align=True)
        row.operator("glossy_planes.export_mitsuba", icon="EXPORT")
        row.operator("glossy_planes.compare", icon="GRAPH")
        draw_mitsuba_status(layout.box())


class VIEW3D_PT_glossy_planes_stats(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Glossy Planes"
    bl_label = "Last Render"
    bl_parent_id = "VIEW3D_PT_glossy_planes"

    def draw(self, context):
        draw_stats(self.layout, context.scene.glossy_planes)


class RENDER_PT_glossy_planes(bpy.types.Panel):
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    bl_label = "Glossy Planes"
    COMPAT_ENGINES = {"GLOSSY_PLANES"}

    @classmethod
    def poll(cls, context):
        return context.engine in cls.COMPAT_ENGINES

    def draw(self, context):
        draw_quality(self.layout, context.scene.glossy_planes)
        draw_stats(self.layout.box(), context.scene.glossy_planes)


classes = (VIEW3D_PT_glossy_planes, VIEW3D_PT_glossy_planes_stats, RENDER_PT_glossy_planes)
register, unregister = bpy.utils.register_classes_factory(classes)
