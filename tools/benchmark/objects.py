"""The object-count bench: a glossy floor with N small objects, time and error against N."""
from __future__ import annotations

import json
import os
import time

from .common import fit_exponent, peak_rss_mb, say, timed

def object_count_bench(counts, res, spp, out):
    """Issue 11's bench: a glossy floor with N small objects (bench_scenes.build_floor_objects),
    all automatic targets. Per N: our warm time from scratch (median of 3, sample textures
    freed before each), FLIP against a Mitsuba reference at `spp`, the sample-texture memory,
    the slab stacks; then the fitted exponent of time against N. In process, one scene at a
    time; writes out/objects.json and out/objects.md."""
    import addon_loader
    addon_loader.load()
    import bpy
    import bench_scenes
    from glossy_planes.core import metrics
    from glossy_planes.gpu_passes import renderer
    from glossy_planes.operators import compare_run, pipeline, scene_reader
    reference = compare_run.preflight()[0]
    os.makedirs(out, exist_ok=True)
    rows = []
    for n in counts:
        scene = bench_scenes.build_floor_objects(n, (res, res))
        pipeline.ensure_gpu_context(scene)
        arrays = scene_reader.read_scene(scene, bpy.context.evaluated_depsgraph_get())
        settings = pipeline.settings_for(scene)

        def fn():
            renderer.free_caches(keep_allocations=True)
            return pipeline.render_arrays(arrays, settings, scene.glossy_planes.mode,
                                          supersample=scene.glossy_planes.supersample)
        (rgba, stats), sec, times, _ = timed(fn)
        directory = os.path.join(out, f"objects_{n}")
        compare_run.export(scene, bpy.context.evaluated_depsgraph_get(), directory)
        t0 = time.perf_counter()
        ref = reference.render_reference(directory, spp, seed=1)
        t_ref = time.perf_counter() - t0
        flip, _ = metrics.flip(rgba[..., :3], ref)
        active = [t for t in stats["targets"] if not t["skipped"]]
        rows.append({"objects": n, "seconds": sec, "times": times, "flip": flip,
                     "sample_texture_mb": stats["sample_texture_megabytes"],
                     "layers": stats["sample_texture_layers"], "stacks": len(active),
                     "plan_seconds": stats["passes"].get("plan"),
                     "reflection_seconds": stats["passes"].get("reflection"),
                     "mitsuba_seconds": t_ref, "peak_rss_mb": round(peak_rss_mb(), 1)})
        say(f"objects {n}: {sec:.3f} s, FLIP {flip:.4f}, {rows[-1]['sample_texture_mb']} MB, "
            f"{len(active)} stacks, {rows[-1]['layers']} layers")
        renderer.free_caches()
    exponent = fit_exponent([r["objects"] for r in rows], [r["seconds"] for r in rows])
    with open(os.path.join(out, "objects.json"), "w") as f:
        json.dump({"resolution": res, "reference_spp": spp, "rows": rows, "time_exponent": exponent}, f, indent=1)
    from glossy_planes.core.report import md_table
    lines = [f"Floor with N objects, {res}², default settings, Mitsuba reference {spp} spp.", ""]
    lines += md_table(["objects", "seconds", "plan s", "reflection s", "FLIP", "sample textures MB",
                       "layers", "stacks", "Mitsuba s"],
                      [[str(r["objects"]), f"{r['seconds']:.3f}", f"{r['plan_seconds']:.3f}",
                        f"{r['reflection_seconds']:.3f}", f"{r['flip']:.4f}", f"{r['sample_texture_mb']:.1f}",
                        str(r["layers"]), str(r["stacks"]), f"{r['mitsuba_seconds']:.2f}"] for r in rows])
    lines += ["", f"Fitted exponent of time against object count: {exponent:.2f}"]
    with open(os.path.join(out, "objects.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    say("\n".join(lines))
    from glossy_planes.gpu_passes import shaders
    renderer.free_caches()
    shaders.free_all()
    return 0
