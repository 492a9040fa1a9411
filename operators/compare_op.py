"""bpy.ops.glossy_planes.compare: our presets against Mitsuba's spp sweep, into a report."""
import bpy
from bpy.props import IntProperty, StringProperty

from . import compare_run
from .reporting import run_reported
from ..preferences import llvm_path


class GLOSSY_PLANES_OT_compare(bpy.types.Operator):
    """Render a Mitsuba reference, time our presets and Mitsuba's spp sweep, write a report"""
    bl_idname = "glossy_planes.compare"
    bl_label = "Compare with Mitsuba"
    bl_options = {"REGISTER"}

    directory: StringProperty(name="Directory", subtype="DIR_PATH", default="")
    reference_spp: IntProperty(name="Reference spp", default=1024, min=1)
    max_spp: IntProperty(name="Largest swept spp", default=256, min=1)
    repeats: IntProperty(name="Timed repeats", default=3, min=1, max=20)

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        if not self.directory:
            self.report({"ERROR"}, "choose a directory for the report")
            return {"CANCELLED"}
        sweep = [s for s in compare_run.DEFAULT_SPP_SWEEP if s <= self.max_spp]

        def work(progress):
            return compare_run.compare(
                context.scene, context.evaluated_depsgraph_get(), bpy.path.abspath(self.directory),
                reference_spp=self.reference_spp, spp_sweep=sweep, repeats=self.repeats,
                llvm_path=llvm_path(context),
                progress=lambda text, f: (progress(f), print(f"[compare] {text}")))
        ok, paths = run_reported(self, context, work, "cannot write the report")
        if not ok:
            return {"CANCELLED"}
        self.report({"INFO"}, f"report written: {paths['md']}")
        return {"FINISHED"}
