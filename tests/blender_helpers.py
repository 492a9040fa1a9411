"""Small helpers for the tests that run inside bpy."""
import json

import numpy as np


def image_rgba(name="Glossy Planes"):
    """A Blender image's pixels as (H, W, 4) float32, row 0 = top."""
    import bpy
    img = bpy.data.images[name]
    w, h = img.size
    px = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(px)
    return px.reshape(h, w, 4)[::-1]


def render(scene=None, **kw):
    import bpy
    result = bpy.ops.glossy_planes.render(**kw)
    assert result == {"FINISHED"}, result
    scene = scene or bpy.context.scene
    stats = json.loads(scene.glossy_planes.last_stats_json)
    # the pipeline zeroes non-finite pixels and says so: a render that needed it fails here
    assert "nonfinite_pixels_zeroed" not in stats["passes"]
    return image_rgba(), stats


def mirror_pixel(scene, point, plane_z=0.0):
    """Pixel (x, y from the top) where the mirror image of `point` in the plane z = plane_z
    is seen by the scene camera."""
    from glossy_planes.core.camera import project_to_pixel
    from glossy_planes.operators.scene_reader import read_camera
    p = np.array(point, float)
    p[2] = 2 * plane_z - p[2]
    return project_to_pixel(p[None], read_camera(scene))[0]


def edge_width(profile):
    """Pixels between the 10% and 90% levels of a monotone-ish step in `profile`."""
    p = np.asarray(profile, float)
    lo, hi = p.min(), p.max()
    if hi - lo <= 1e-6:
        return float("inf")
    n = (p - lo) / (hi - lo)
    return float(np.count_nonzero((n > 0.1) & (n < 0.9)))


def render_masked(scene=None, no_reflection=False, mode=None):
    """(rgb (H, W, 3), reflector mask (H, W) bool) through the pipeline, as the operator
    renders (viewport depsgraph, the scene's settings). With `no_reflection` every target is
    drawn but reflected by nothing: the error such a render has on the mask is the yardstick
    that reflection bounds are set against."""
    import bpy
    import glossy_planes.operators.pipeline as pipeline
    from glossy_planes.core.scene_arrays import ROLE_OTHER, ROLE_TARGET
    from glossy_planes.operators import scene_reader
    scene = scene or bpy.context.scene
    pipeline.ensure_gpu_context(scene)
    arrays = scene_reader.read_scene(scene, bpy.context.evaluated_depsgraph_get())
    if no_reflection:
        for m in arrays.meshes:
            if m.role == ROLE_TARGET:
                m.role = ROLE_OTHER
    s = scene.glossy_planes
    rgba, _, mask = pipeline.render_arrays(arrays, pipeline.settings_for(scene), mode or s.mode,
                                           supersample=s.supersample, want_mask=True)
    return rgba[..., :3].copy(), mask


def masked_error(a, b, mask):
    """Mean absolute difference (all channels) over the mask's pixels."""
    return float(np.abs(np.asarray(a, float) - np.asarray(b, float))[mask].mean())
