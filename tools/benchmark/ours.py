"""Glossy Planes' workers: the presets on a scene, and the default preset's scaling."""
from __future__ import annotations

import os
import time

from .common import _ours_summary, _record, _save, image_size, peak_rss_mb, say, timed

def worker_ours(spec, result):
    import bpy
    import bench_scenes
    from glossy_planes.core import presets
    from glossy_planes.operators import pipeline, scene_reader
    import gpu
    scene = bench_scenes.build(spec["scene"], image_size(spec["res"]))
    pipeline.ensure_gpu_context(scene)
    result["gpu"] = f"{gpu.platform.vendor_get()} / {gpu.platform.renderer_get()}"
    arrays = scene_reader.read_scene(scene, bpy.context.evaluated_depsgraph_get())
    result["baseline_rss_mb"] = round(peak_rss_mb(), 1)
    base = pipeline.settings_for(scene)
    pixel = arrays.camera.pixel_angle
    raw = spec["raw"]
    from glossy_planes.gpu_passes import renderer
    for name in spec["presets"]:
        settings, mode, ss = presets.preset(name, base, pixel)

        def fn():
            # from scratch, as compare_run times it: no sample textures kept from the last run
            # (their allocations are: gpu_passes/pool.py)
            renderer.free_caches(keep_allocations=True)
            return pipeline.render_arrays(arrays, settings, mode, supersample=ss, want_mask=True)

        (rgba, stats, mask), sec, times, tw = timed(fn)
        cached = None
        if name == "default":
            # the same render again with the sample textures of the previous one reused
            (_, cstats, _), csec, ctimes, _ = timed(
                lambda: pipeline.render_arrays(arrays, settings, mode, supersample=ss, want_mask=True))
            cached = {"seconds": csec, "times": ctimes,
                      "reused": bool(cstats.get("sample_textures_reused")),
                      "passes": cstats.get("passes", {})}
            renderer.free_caches()
        image = _save(raw, f"ours_{name}", rgba[..., :3])
        # the visible reflector pixels of the output (at any antialiasing: coverage > 1/2)
        if mask is not None and (name == "default" or not os.path.exists(os.path.join(raw, "mask.npy"))):
            _save(raw, "mask", mask.astype("float32"))
        _record(result, method=presets.method_for(name), setting=name, seconds=sec, times=times,
                warmup_seconds=tw, image=image, mode=mode, supersample=ss,
                sample_textures_reused=bool(stats.get("sample_textures_reused")),
                cached_rerun=cached, **_ours_summary(stats))
        say(f"{spec['scene']}: glossy_planes {name}: {sec:.3f} s (median of {len(times)})")


def worker_scaling(spec, result):
    """One series of the default preset's scaling on the demo scene."""
    import bpy
    import bench_scenes
    from dataclasses import replace
    from glossy_planes.core import presets
    from glossy_planes.operators import pipeline, scene_reader
    series, res = spec["series"], spec["res"]

    def arrays_for(point):
        if series == "resolution":
            scene = bench_scenes.build("demo", (point, point))
        elif series == "triangles":
            scene = bench_scenes.build_triangle_scaling(point, (res, res))
        else:
            scene = bench_scenes.build("demo", (res, res))
        pipeline.ensure_gpu_context(scene)
        t0 = time.perf_counter()
        arrays = scene_reader.read_scene(scene, bpy.context.evaluated_depsgraph_get())
        t_read = time.perf_counter() - t0
        settings, mode, ss = presets.preset("default", pipeline.settings_for(scene),
                                            arrays.camera.pixel_angle)
        if series == "planes":
            settings = replace(settings, d_pix=0.01, max_planes=point)
        elif series == "rays":
            settings = replace(settings, max_rays=point)
        tris = sum(m.triangle_count for m in arrays.targets)
        return arrays, settings, mode, ss, t_read, tris

    warmed = False
    for point in spec["points"]:
        arrays, settings, mode, ss, t_read, tris = arrays_for(point)

        def fn():
            from glossy_planes.gpu_passes import renderer
            renderer.free_caches(keep_allocations=True)
            return pipeline.render_arrays(arrays, settings, mode, supersample=ss)

        (rgba, stats), sec, times, tw = timed(fn, warm_up=not warmed, repeats=spec["repeats"])
        warmed = True
        summ = _ours_summary(stats)
        x = {"resolution": arrays.camera.width * arrays.camera.height, "triangles": tris,
             "planes": summ["planes"], "rays": sum(summ["rays"].values())}[series]
        _record(result, series=series, point=point, x=x, seconds=sec, times=times,
                warmup_seconds=tw, read_scene_seconds=round(t_read, 4), target_triangles=tris,
                resolution=[arrays.camera.width, arrays.camera.height], **summ)
        say(f"scaling {series} {point}: x={x} {sec:.3f} s (median of {len(times)})")
        del arrays
        bpy.ops.wm.read_homefile(use_empty=True)
