"""One function runs the whole pipeline for the operator, the render engine and the tools:
scene → arrays → plan → passes → image, plus the GPU-context bootstrap for background mode."""
from __future__ import annotations

import threading
import time

import bpy
import gpu
import numpy as np

from ..core import antialias, planning, stats as stats_mod
from ..gpu_passes import renderer
from . import scene_reader

RESULT_IMAGE = "Glossy Planes"
_state = {"gpu_ready": False, "bootstrapping": False}


class RenderFailed(RuntimeError):
    """A clear, user-facing reason a render could not run."""


def gpu_available() -> bool:
    try:
        gpu.types.GPUOffScreen(1, 1).free()
        return True
    except Exception:
        return False


def ensure_gpu_context(scene):
    """Blender's gpu module has no context in background mode until a RenderEngine with
    bl_use_gpu_context has rendered once; run one empty render of our engine to get it. The
    scene's engine is restored afterwards."""
    if _state["gpu_ready"] or gpu_available():
        _state["gpu_ready"] = True
        return
    engine = scene.render.engine
    _state["bootstrapping"] = True
    try:
        scene.render.engine = "GLOSSY_PLANES"
        bpy.ops.render.render(scene=scene.name)
    except RuntimeError as exc:
        raise RenderFailed(f"could not start Blender's GPU context: {exc}") from exc
    finally:
        _state["bootstrapping"] = False
        scene.render.engine = engine
    if not gpu_available():
        raise RenderFailed("Blender's gpu module is not available here (no OpenGL/EGL driver?)")
    _state["gpu_ready"] = True


def settings_for(scene) -> planning.Settings:
    # Half the GPU's limit: the mip atlas holding a slab's levels is twice as wide.
    # More targets than the shader's slab stacks share stacks (planning.group_targets).
    return scene.glossy_planes.to_settings(max_texture_size=gpu.capabilities.max_texture_size_get() // 2,
                                           max_target_groups=renderer.shaders.MAX_TARGETS)


def render_arrays(arrays, settings: planning.Settings, mode: str, progress=None, supersample=1,
                  want_mask=False, plan: planning.Plan = None, trace_step: int = 1,
                  shadow_tile: int = None):
    """(rgba row 0 = top, stats dict[, reflector mask]) for scene arrays; RenderFailed on
    bad input. `supersample` k composites the direct view at k×k samples per pixel and
    box-filters it, as Mitsuba's box filter does; reflections stay at one lookup per pixel,
    or per trace_step × trace_step pixels (a viewport draft's); the shadow maps in tiles of
    shadow_tile² texels (None: the renderer's own, shaders.SHADOW_MAP_SIZE).
    `plan` replaces planning (the viewport passes one that keeps earlier targets' plans)."""
    t0 = time.perf_counter()
    plan = plan if plan is not None else planning.plan_scene(arrays, settings)
    t_plan = time.perf_counter() - t0
    k = max(int(supersample), 1)
    try:
        out = renderer.render(planning.drawn_scene(arrays, plan), plan, mode=mode, progress=progress,
                              want_mask=want_mask, supersample=k, trace_step=trace_step,
                              **({} if shadow_tile is None else {"shadow_tile": int(shadow_tile)}))
    except renderer.RenderError as exc:
        raise RenderFailed(str(exc)) from exc
    rgba, mask = out.rgba, out.mask
    timings = {"plan": t_plan, **out.timings}
    total = time.perf_counter() - t0
    if not np.all(np.isfinite(rgba)):
        rgba = np.nan_to_num(rgba, nan=0.0, posinf=0.0, neginf=0.0)
        timings["nonfinite_pixels_zeroed"] = 1.0
    stats = stats_mod.plan_stats(plan, timings, total, mode, out.reads)
    stats["supersample"] = k
    stats["antialias_samples"] = antialias.Lattice.for_supersample(k, 1, 1).samples
    stats["trace_step"] = max(int(trace_step), 1)
    stats["sample_textures_reused"] = out.textures_reused
    stats["sample_textures_drawn"] = list(out.targets_drawn)
    stats["shadow_maps_reused"] = out.shadows_reused
    stats["lighting"] = arrays.lighting.stats() if arrays.lighting is not None else None
    stats["unlit_lights"] = list(arrays.unlit_lights)
    return (rgba, stats, mask) if want_mask else (rgba, stats)


def render_scene(scene, depsgraph, progress=None):
    """The shared entry: read the evaluated scene, plan, draw. Stores the stats JSON."""
    t0 = time.perf_counter()
    try:
        arrays = scene_reader.read_scene(scene, depsgraph)
    except scene_reader.SceneError as exc:
        raise RenderFailed(str(exc)) from exc
    t_read = time.perf_counter() - t0
    ensure_gpu_context(scene)
    rgba, stats = render_arrays(arrays, settings_for(scene), scene.glossy_planes.mode, progress,
                                supersample=scene.glossy_planes.supersample)
    stats["passes"] = {"read_scene": round(t_read, 6), **stats["passes"]}
    stats["total_seconds"] = round(time.perf_counter() - t0, 6)
    store_stats(scene, stats)
    return rgba, stats


def store_stats(scene, stats: dict):
    """last_stats_json, written on the main thread: F12 runs the engine in a render thread,
    where changing RNA data is not safe, so the write waits for a main-thread timer there."""
    text = stats_mod.to_json(stats)
    if bpy.app.background or threading.current_thread() is threading.main_thread():
        scene.glossy_planes.last_stats_json = text
        return
    name = scene.name

    def apply():
        target = bpy.data.scenes.get(name)
        if target is not None:
            target.glossy_planes.last_stats_json = text
        return None
    bpy.app.timers.register(apply)


def store_result(rgba: np.ndarray):
    """The linear float result in bpy.data.images['Glossy Planes'] (Blender rows bottom-up)."""
    h, w = rgba.shape[:2]
    img = bpy.data.images.get(RESULT_IMAGE)
    if img is not None and (tuple(img.size) != (w, h) or not img.is_float):
        bpy.data.images.remove(img)
        img = None
    if img is None:
        img = bpy.data.images.new(RESULT_IMAGE, w, h, alpha=True, float_buffer=True)
        img.colorspace_settings.name = "Linear Rec.709"
    img.pixels.foreach_set(np.ascontiguousarray(rgba[::-1], np.float32).ravel())
    img.update()
    return img


def read_image(filepath: str) -> np.ndarray:
    """An image file through Blender's readers → (H, W, 3) float32, row 0 = top; the
    temporary datablock is removed again."""
    img = bpy.data.images.load(filepath)
    try:
        w, h = img.size
        px = np.empty(w * h * img.channels, np.float32)
        img.pixels.foreach_get(px)
        return px.reshape(h, w, img.channels)[::-1, :, :3].copy()
    finally:
        bpy.data.images.remove(img)


def _save_through_blender(pixels: np.ndarray, filepath: str, file_format: str, float_buffer: bool):
    """Save (H, W, 4) pixels, row 0 = top, with Blender's own image writer; the temporary
    datablock is removed again. Colour space 'Non-Color' for floats: measured with Blender
    5.0.1, Image.save() display-encodes a 'Linear Rec.709' float image into the EXR and writes
    'Non-Color' values as they are. Byte pixels are written as given."""
    h, w = pixels.shape[:2]
    tmp = bpy.data.images.new("Glossy Planes (export)", w, h, alpha=True, float_buffer=float_buffer)
    try:
        tmp.colorspace_settings.name = "Non-Color" if float_buffer else "sRGB"
        tmp.pixels.foreach_set(np.ascontiguousarray(pixels[::-1], np.float32).ravel())
        tmp.filepath_raw = filepath
        tmp.file_format = file_format
        try:
            tmp.save()
        except RuntimeError as exc:
            raise RenderFailed(f"cannot write '{filepath}': {exc}") from exc
    finally:
        bpy.data.images.remove(tmp)


def write_image(rgba: np.ndarray, filepath: str):
    """.exr linear float, .png display-encoded 8-bit sRGB (core.image_io.to_display_uint8),
    both through Blender's writers: no wheel is needed to save a render."""
    import os
    from ..core.image_io import to_display_uint8
    # Blender's writer resolves a plain relative path against the .blend, not the working
    # directory, and fails without one: hand it the absolute path.
    filepath = os.path.abspath(filepath)
    ext = os.path.splitext(filepath)[1].lower()
    os.makedirs(os.path.dirname(filepath), exist_ok=True)
    if ext == ".png":
        rgba = np.asarray(rgba, np.float32)
        if rgba.shape[2] == 3:
            rgba = np.concatenate([rgba, np.ones(rgba.shape[:2] + (1,), np.float32)], axis=2)
        _save_through_blender(to_display_uint8(rgba).astype(np.float32) / 255.0, filepath, "PNG", False)
    elif ext == ".exr":
        _save_through_blender(rgba, filepath, "OPEN_EXR", True)
    else:
        raise RenderFailed(f"unsupported output type '{ext}': use .exr or .png")
