import bpy
class GLOSSY_PLANES_OT_export_mitsuba(bpy.types.Operator):
    bl_idname = "glossy_planes.export_mitsuba"
    bl_label = "Export Mitsuba"
