"""bpy.ops.glossy_planes.export_mitsuba: the scene as Mitsuba 3 files, user data untouched."""
import bpy
from bpy.props import IntProperty, StringProperty

from . import compare_run
from .reporting import run_reported


class GLOSSY_PLANES_OT_export_mitsuba(bpy.types.Operator):
    """Export the scene for a Mitsuba 3 ground-truth render (scene.xml, PLY meshes, script)"""
    bl_idname = "glossy_planes.export_mitsuba"
    bl_label = "Export Mitsuba"
    bl_options = {"REGISTER"}

    directory: StringProperty(name="Directory", subtype="DIR_PATH", default="")
    spp: IntProperty(name="Samples per pixel", default=256, min=1)

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        if not self.directory:
            self.report({"ERROR"}, "choose a directory to export to")
            return {"CANCELLED"}
        ok, result = run_reported(self, context, lambda progress: compare_run.export(
            context.scene, context.evaluated_depsgraph_get(), bpy.path.abspath(self.directory),
            spp=self.spp))
        if not ok:
            return {"CANCELLED"}
        _, info = result
        from ..groundtruth import reference
        status = reference.mitsuba_status()          # never raises, even for a broken wheel
        for name, reason in info["skipped"]:
            self.report({"WARNING"}, f"not exported: {name} ({reason})")
        if not status.ok:
            self.report({"WARNING"}, f"exported; to render it: {status.message}")
        self.report({"INFO"}, f"exported {len(info['files'])} files to {info['directory']}")
        return {"FINISHED"}
