"""The EEVEE worker: a scene with and without ray tracing."""
from __future__ import annotations

import os
import time

from .common import _record, _save, image_size, peak_rss_mb, say, timed
from .cycles import _render_engine_image

def worker_eevee(spec, result):
    import bpy
    import bench_scenes
    scene = bench_scenes.build(spec["scene"], image_size(spec["res"]))
    result["baseline_rss_mb"] = round(peak_rss_mb(), 1)

    def render():
        bpy.ops.render.render(write_still=False)

    for rt in spec["raytracing"]:
        rough = bench_scenes.use_eevee(scene, rt, samples=1)
        result["roughness"] = rough
        t0 = time.perf_counter()
        render()                                # warm-up: shader compilation, 1 sample
        warm = time.perf_counter() - t0
        scene.eevee.taa_render_samples = spec["samples"]
        _, sec, times, _ = timed(render, warm_up=False)
        tag = "on" if rt else "off"
        img = _render_engine_image(os.path.join(spec["raw"], f"eevee_rt_{tag}.exr"))
        _record(result, method=f"eevee_rt_{tag}", setting=f"raytracing {tag}, {spec['samples']} samples",
                seconds=sec, times=times, warmup_seconds=warm, samples=spec["samples"],
                image=_save(spec["raw"], f"eevee_rt_{tag}", img))
        say(f"{spec['scene']}: eevee ray tracing {tag}: {sec:.3f} s (median of {len(times)}; "
            f"warm-up {warm:.1f} s)")
