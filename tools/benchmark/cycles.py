"""The Cycles worker: its samples sweep of a scene (materials converted by bench_scenes)."""
from __future__ import annotations

import os
import time

from .common import _record, _save, image_size, peak_rss_mb, say, timed

def _render_engine_image(path):
    """bpy.ops.render.render() was called; write the Render Result to a linear EXR and read
    it back with bpy.data.images.load → (H, W, 3) float32, row 0 = top."""
    import bpy
    from glossy_planes.operators.pipeline import read_image
    bpy.data.images["Render Result"].save_render(path)
    return read_image(path)


def worker_cycles(spec, result):
    import bpy
    import bench_scenes
    scene = bench_scenes.build(spec["scene"], image_size(spec["res"]))
    rough = bench_scenes.use_cycles(scene, spec["spp"][0])
    result["roughness"] = rough
    result["baseline_rss_mb"] = round(peak_rss_mb(), 1)

    def render():
        bpy.ops.render.render(write_still=False)

    t0 = time.perf_counter()
    render()                                    # warm-up at the lowest sample count
    warm = time.perf_counter() - t0
    for spp in spec["spp"]:
        scene.cycles.samples = spp
        _, sec, times, _ = timed(render, warm_up=False)
        img = _render_engine_image(os.path.join(spec["raw"], f"cycles_{spp}.exr"))
        _record(result, method="cycles", setting=f"spp={spp}", seconds=sec, times=times,
                warmup_seconds=warm if spp == spec["spp"][0] else None,
                image=_save(spec["raw"], f"cycles_{spp}", img), spp=spp)
        say(f"{spec['scene']}: cycles spp={spp}: {sec:.3f} s (median of {len(times)})")
