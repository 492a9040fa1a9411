"""The GLOSSY_PLANES render engine: F12, `blender -b file.blend -E GLOSSY_PLANES -f 1`,
bpy.ops.render.render(). It owns the GPU context Blender gives render engines, which is also
how background scripts get one (see pipeline.ensure_gpu_context)."""
import bpy
import numpy as np

from . import pipeline


class GLOSSY_PLANES_RE_engine(bpy.types.RenderEngine):
    bl_idname = "GLOSSY_PLANES"
    bl_label = "Glossy Planes"
    bl_use_gpu_context = True
    bl_use_preview = False
    bl_use_postprocess = True

    def render(self, depsgraph):
        if pipeline._state["bootstrapping"]:
            return  # only here to create the GPU context for a background operator
        scene = depsgraph.scene
        r = scene.render
        w = max(int(round(r.resolution_x * r.resolution_percentage / 100)), 1)
        h = max(int(round(r.resolution_y * r.resolution_percentage / 100)), 1)

        def progress(stage, fraction):
            self.update_stats("Glossy Planes", stage)
            self.update_progress(float(fraction))

        self.update_stats("Glossy Planes", "reading scene")
        try:
            rgba, stats = pipeline.render_scene(scene.original if hasattr(scene, "original") else scene,
                                                depsgraph, progress)
        except pipeline.RenderFailed as exc:
            self.report({"ERROR"}, f"Glossy Planes: {exc}")
            return
        result = self.begin_result(0, 0, w, h)
        try:
            pixels = np.ascontiguousarray(rgba[::-1], np.float32).reshape(-1, 4)
            result.layers[0].passes["Combined"].rect.foreach_set(pixels.ravel())
        finally:
            self.end_result(result)
        self.update_stats("Glossy Planes", f"done in {stats['total_seconds'] * 1000:.0f} ms")
        self.update_progress(1.0)


def engine_panels():
    """Built-in panels that make sense for our engine (output, dimensions, format)."""
    wanted = {"RENDER_PT_format", "RENDER_PT_frame_range", "RENDER_PT_output", "RENDER_PT_encoding",
              "RENDER_PT_color_management", "DATA_PT_lens", "DATA_PT_camera", "DATA_PT_camera_display",
              "WORLD_PT_context_world", "MATERIAL_PT_preview"}
    return [p for p in bpy.types.Panel.__subclasses__()
            if getattr(p, "COMPAT_ENGINES", None) is not None and p.__name__ in wanted]


def register():
    bpy.utils.register_class(GLOSSY_PLANES_RE_engine)
    for p in engine_panels():
        p.COMPAT_ENGINES.add("GLOSSY_PLANES")


def unregister():
    for p in engine_panels():
        p.COMPAT_ENGINES.discard("GLOSSY_PLANES")
    bpy.utils.unregister_class(GLOSSY_PLANES_RE_engine)
