"""The GLOSSY_PLANES render engine: F12, `blender -b file.blend -E GLOSSY_PLANES -f 1`,
bpy.ops.render.render(). It owns the GPU context Blender gives render engines, which is also
how background scripts get one (see pipeline.ensure_gpu_context).

The viewport's Rendered shading: view_update and view_draw are glue over
operators/viewport.ViewportSession, which does everything testable without a window."""
import blf
import bpy
import gpu
import numpy as np

from . import pipeline, viewport

MESSAGE_SIZE = 13     # points, the viewport's overlay text size


class GLOSSY_PLANES_RE_engine(bpy.types.RenderEngine):
    bl_idname = "GLOSSY_PLANES"
    bl_label = "Glossy Planes"
    bl_use_gpu_context = True
    bl_use_preview = False
    bl_use_postprocess = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.viewport = None
        self.redraw_pending = False

    def __del__(self):
        session = getattr(self, "viewport", None)
        if session is not None:
            session.free()

    def view_update(self, context, depsgraph):
        if self.viewport is None:
            self.viewport = viewport.ViewportSession()
        updates = [viewport.Update(u.id.id_type, u.id.original.name, bool(u.is_updated_geometry))
                   for u in depsgraph.updates]
        if updates:
            self.viewport.scene_changed(updates)

    def view_draw(self, context, depsgraph):
        region, rv3d = context.region, context.region_data
        if self.viewport is None:
            self.viewport = viewport.ViewportSession()
        box = gpu.state.viewport_get()
        try:
            step = self.viewport.step(depsgraph, rv3d.view_matrix, rv3d.window_matrix,
                                      region.width, region.height)
        finally:
            gpu.state.viewport_set(*box)      # the passes set their own
        if step.frame is not None:
            stats = step.frame.stats
            self.update_stats("Glossy Planes", f"{step.frame.quality}, "
                                               f"{stats['total_seconds'] * 1000:.0f} ms")
        if step.wait is not None:
            self._redraw_after(step.wait)
        if self.viewport.display.texture is not None:
            gpu.state.blend_set("ALPHA_PREMULT")
            self.bind_display_space_shader(depsgraph.scene)
            self.viewport.display.draw(region.width, region.height)
            self.unbind_display_space_shader()
            gpu.state.blend_set("NONE")
        if step.message:
            gpu.state.blend_set("ALPHA")
            blf.size(0, MESSAGE_SIZE)
            blf.color(0, 1.0, 0.45, 0.35, 1.0)
            blf.position(0, 12, max(region.height - 3 * MESSAGE_SIZE, 0), 0)
            blf.draw(0, step.message)
            gpu.state.blend_set("NONE")

    def _redraw_after(self, seconds: float):
        """One timer at a time asks for the redraw that refines the draft."""
        if self.redraw_pending:
            return
        self.redraw_pending = True

        def fire():
            try:
                self.redraw_pending = False
                self.tag_redraw()
            except ReferenceError:     # the viewport closed: its engine is gone
                pass
            return None
        bpy.app.timers.register(fire, first_interval=max(seconds, 0.01))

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
