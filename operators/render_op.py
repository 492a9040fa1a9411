"""bpy.ops.glossy_planes.render and the small role/shine helpers of the panel."""
import os

import bpy
from bpy.props import EnumProperty, StringProperty

from ..core import stats as stats_mod
from ..properties import ROLE_ITEMS
from .scene_reader import shine_from_material
from . import pipeline, scene_reader
from .reporting import run_reported


class GLOSSY_PLANES_OT_render(bpy.types.Operator):
    """Render the scene camera with glossy reflections by sample planes"""
    bl_idname = "glossy_planes.render"
    bl_label = "Render Glossy Planes"
    bl_options = {"REGISTER"}  # no undo step: rendering changes no user data

    filepath: StringProperty(name="File", subtype="FILE_PATH", default="",
                             description="Also write the result here (.exr linear, .png display)")

    def execute(self, context):
        scene = context.scene
        if self.filepath:
            ext = os.path.splitext(self.filepath)[1].lower()
            if ext not in {".exr", ".png"}:
                self.report({"ERROR"}, f"unsupported output type '{ext}': use .exr or .png")
                return {"CANCELLED"}
        path = bpy.path.abspath(self.filepath) if self.filepath else ""

        def work(progress):
            rgba, stats = pipeline.render_scene(scene, context.evaluated_depsgraph_get(),
                                                lambda stage, f: progress(f))
            pipeline.store_result(rgba)
            if path:
                pipeline.write_image(rgba, path)
            return stats
        ok, stats = run_reported(self, context, work, f"cannot write '{self.filepath}'")
        if not ok:
            return {"CANCELLED"}
        skipped = stats_mod.skipped_targets(stats)
        msg = f"Glossy Planes: rendered in {stats['total_seconds'] * 1000:.0f} ms"
        if skipped:
            msg += "; skipped " + ", ".join(f"{name} ({reason})" for name, reason in skipped)
        if stats.get("unlit_lights"):
            msg += "; unlit, lights left out: " + ", ".join(stats["unlit_lights"])
        elif (stats.get("lighting") or {}).get("left_out"):
            msg += "; lights left out: " + ", ".join(stats["lighting"]["left_out"])
        self.report({"INFO"}, msg)
        return {"FINISHED"}


class GLOSSY_PLANES_OT_set_role(bpy.types.Operator):
    """Give the selected objects a Glossy Planes role"""
    bl_idname = "glossy_planes.set_role"
    bl_label = "Set Role"
    bl_options = {"REGISTER", "UNDO"}

    role: EnumProperty(name="Role", items=ROLE_ITEMS)

    def execute(self, context):
        if not self.properties.is_property_set("role"):
            self.report({"ERROR"}, "say which role: set_role(role='REFLECTOR'), 'TARGET', "
                                   "'AUTO' or 'NONE'")
            return {"CANCELLED"}
        selected = list(context.selected_objects)
        objs = [o for o in selected if scene_reader.can_have_role(o)]
        if not objs:
            if selected:
                kinds = sorted({o.type.lower() for o in selected})
                self.report({"ERROR"}, f"{', '.join(o.name for o in selected[:3])}"
                                       f"{' …' if len(selected) > 3 else ''}: a {' or '.join(kinds)} "
                                       "object cannot have a role; only geometry (meshes, curves, "
                                       "text, surfaces, metaballs) and collection instances can")
            else:
                self.report({"ERROR"}, "select one or more geometry objects first")
            return {"CANCELLED"}
        for o in objs:
            o.glossy_planes.role = self.role
        return {"FINISHED"}


class GLOSSY_PLANES_OT_shine_from_roughness(bpy.types.Operator):
    """Make the reflector's shine follow its material's Principled Roughness again (editing
    Shine overrides it)"""
    bl_idname = "glossy_planes.shine_from_roughness"
    bl_label = "Shine from Roughness"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        ob = context.active_object
        shine = shine_from_material(ob) if ob is not None else None
        if shine is None:
            self.report({"ERROR"}, "the active object has no Principled BSDF to read a roughness from")
            return {"CANCELLED"}
        ob.glossy_planes.shine = shine          # what Shine shows, should it be set by hand later
        ob.glossy_planes.shine_source = "MATERIAL"
        self.report({"INFO"}, f"shine follows the material's Roughness (now {shine:.1f})")
        return {"FINISHED"}
