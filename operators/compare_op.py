import bpy
class GLOSSY_PLANES_OT_compare(bpy.types.Operator):
    bl_idname = "glossy_planes.compare"
    bl_label = "Compare"
