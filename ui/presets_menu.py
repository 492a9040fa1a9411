"""The Quality presets as Blender users know them from Cycles' sampling presets: the built-in
draft, low, default and high (core/presets.py), the user's own saved through Blender's preset
system (scripts/presets/glossy_planes/quality), a menu that lists both and an add/remove
button. Nothing imports this module but the add-on's registration."""
import bpy
from bl_operators.presets import AddPresetBase
from bpy.props import EnumProperty

from ..core import presets

PRESET_SUBDIR = "glossy_planes/quality"
#: The scene settings a saved preset holds (the properties the built-in ones set, and the
#: other quality parameters).
PRESET_VALUES = [f"scene.glossy_planes.{name}" for name in (
    "d_pix", "psi", "phi", "lobe_cutoff", "max_planes", "max_rays", "mode", "per_vertex",
    "supersample", "sampling", "use_mipmaps")]


def apply_preset(scene, name: str) -> None:
    """Set the scene's quality to a built-in preset; ψ from the preset's pixels and the scene
    camera's pixel angle (0, one pixel, where the preset says one)."""
    p = presets.PRESETS[name]
    s = scene.glossy_planes
    s.d_pix, s.max_rays, s.max_planes = p.d_pix, p.max_rays, p.max_planes
    s.mode, s.per_vertex, s.supersample = p.mode, p.per_vertex, p.supersample
    if p.psi_pixels == 1.0:
        s.psi = 0.0
    else:
        from ..operators.scene_reader import read_camera
        cam = read_camera(scene)
        s.psi = p.psi_pixels * cam.pixel_angle


PRESET_ITEMS = [(n, n.replace("_", " ").title(), f"The {n} preset (core/presets.py)")
                for n in presets.names()]


class GLOSSY_PLANES_OT_apply_preset(bpy.types.Operator):
    """Set the quality parameters to a built-in preset"""
    bl_idname = "glossy_planes.apply_preset"
    bl_label = "Apply Quality Preset"
    bl_options = {"REGISTER", "UNDO"}

    preset: EnumProperty(name="Preset", items=PRESET_ITEMS)

    def execute(self, context):
        try:
            apply_preset(context.scene, self.preset)
        except ValueError as exc:        # scene_reader.SceneError: no camera for ψ
            self.report({"ERROR"}, f"Glossy Planes: {exc}")
            return {"CANCELLED"}
        return {"FINISHED"}


class GLOSSY_PLANES_OT_quality_preset_add(AddPresetBase, bpy.types.Operator):
    """Save the quality parameters as a preset, or remove the selected one"""
    bl_idname = "glossy_planes.quality_preset_add"
    bl_label = "Add Quality Preset"
    preset_menu = "GLOSSY_PLANES_MT_quality_presets"
    preset_defines = ["scene = bpy.context.scene"]
    preset_values = PRESET_VALUES
    preset_subdir = PRESET_SUBDIR


class GLOSSY_PLANES_MT_quality_presets(bpy.types.Menu):
    bl_label = "Quality Presets"
    preset_subdir = PRESET_SUBDIR
    preset_operator = "script.execute_preset"

    def draw(self, context):
        layout = self.layout
        for name in presets.SWEEP:
            layout.operator("glossy_planes.apply_preset", text=name.title()).preset = name
        layout.separator()
        bpy.types.Menu.draw_preset(self, context)


classes = (GLOSSY_PLANES_OT_apply_preset, GLOSSY_PLANES_OT_quality_preset_add,
           GLOSSY_PLANES_MT_quality_presets)
register, unregister = bpy.utils.register_classes_factory(classes)
