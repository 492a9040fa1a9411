"""Add-on preferences: where Mitsuba's CPU JIT finds LLVM, and whether the ground truth works.
Only for the installed extension: a checkout loaded by tools/addon_loader.py has no
preferences entry, and then LLVM is auto-detected."""
import bpy
from bpy.props import StringProperty

from .groundtruth import reference
from .groundtruth.render_groundtruth_template import find_libllvm


def llvm_path(context) -> str:
    """The preference's LLVM library path, '' for auto-detection."""
    entry = context.preferences.addons.get(__package__)
    return entry.preferences.llvm_path if entry is not None else ""


def draw_mitsuba_status(layout):
    status = reference.last_status()
    if status is None:
        layout.label(text="Mitsuba: not checked yet", icon="QUESTION")
    elif status.ok:
        layout.label(text=f"Mitsuba {status.version}: {status.variant}", icon="CHECKMARK")
        layout.label(text=status.cost)
    else:
        layout.label(text="Mitsuba unavailable: compare is off", icon="ERROR")
        layout.label(text=status.message[:120])
    layout.operator("glossy_planes.check_mitsuba", icon="FILE_REFRESH")


class GlossyPlanesPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    llvm_path: StringProperty(
        name="LLVM library", subtype="FILE_PATH", default="",
        description="The LLVM shared library (16 or newer) for Mitsuba's llvm_ad_rgb variant; "
                    "empty: the newest found in the usual places. Read when Mitsuba is first "
                    "used in a session: restart Blender after changing it")

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "llvm_path")
        if not self.llvm_path:
            found = find_libllvm()
            layout.label(text=f"Auto-detected: {found}" if found else
                         "No LLVM >= 16 found: Mitsuba uses CUDA or the slow scalar_rgb variant")
        draw_mitsuba_status(layout.box())


class GLOSSY_PLANES_OT_check_mitsuba(bpy.types.Operator):
    """Check that the Mitsuba ground truth runs here, and with which variant"""
    bl_idname = "glossy_planes.check_mitsuba"
    bl_label = "Check Mitsuba"
    bl_options = {"REGISTER"}

    def execute(self, context):
        reference.configure(llvm_path(context))
        status = reference.mitsuba_status()
        self.report({"INFO"} if status.ok else {"WARNING"}, status.message)
        return {"FINISHED"}


classes = (GlossyPlanesPreferences, GLOSSY_PLANES_OT_check_mitsuba)
register, unregister = bpy.utils.register_classes_factory(classes)
