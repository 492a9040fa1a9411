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
