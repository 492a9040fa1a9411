"""Glossy Planes: fast glossy reflections of nearby objects by sample planes (Yamada, Dobashi
and Yamamoto), with a Mitsuba 3 ground truth to measure them against."""
import bpy

from . import preferences, properties
from .gpu_passes import renderer, shaders
from .operators import compare_op, engine, export_op, render_op
from .ui import panel, presets_menu

classes = (
    render_op.GLOSSY_PLANES_OT_render,
    render_op.GLOSSY_PLANES_OT_set_role,
    render_op.GLOSSY_PLANES_OT_shine_from_roughness,
    export_op.GLOSSY_PLANES_OT_export_mitsuba,
    compare_op.GLOSSY_PLANES_OT_compare,
)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    preferences.register()
    properties.register()
    _register_classes()
    engine.register()
    presets_menu.register()
    panel.register()


def unregister():
    panel.unregister()
    presets_menu.unregister()
    engine.unregister()
    _unregister_classes()
    properties.unregister()
    preferences.unregister()
    renderer.free_caches()
    shaders.free_all()
