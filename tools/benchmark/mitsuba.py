"""The Mitsuba worker: the reference and the spp sweep of a scene."""
from __future__ import annotations

import time

from .common import _record, _save, image_size, peak_rss_mb, say, timed

def worker_mitsuba(spec, result):
    import bpy
    import bench_scenes
    from glossy_planes.core import comparison
    from glossy_planes.operators import compare_run
    scene = bench_scenes.build(spec["scene"], image_size(spec["res"]))
    ref_mod = compare_run.preflight()[0]
    scene_dir = spec["scene_dir"]
    compare_run.export(scene, bpy.context.evaluated_depsgraph_get(), scene_dir)
    result["baseline_rss_mb"] = round(peak_rss_mb(), 1)
    if spec.get("reference"):
        spp = spec["reference_spp"]
        t0 = time.perf_counter()
        ref, cached = compare_run.cached_reference(
            ref_mod, scene_dir, spec["cache"], spp, 0,
            lambda d, n, s: say(f"{spec['scene']}: reference {d}/{n} spp, {s:.1f} s"))
        result["reference"] = {"spp": spp, "seed": 0, "cached": cached,
                               "seconds": None if cached else round(time.perf_counter() - t0, 3),
                               "image": _save(spec["raw"], "reference", ref),
                               "variant": ref_mod.variant_used(scene_dir),
                               "peak_rss_mb": round(peak_rss_mb(), 1)}
        if spec.get("noise_reference"):
            ref2, _ = compare_run.cached_reference(ref_mod, scene_dir, spec["cache"], spp, 1)
            result["reference"]["noise_vs_seed1"] = comparison.reference_noise(ref, ref2)
        say(f"{spec['scene']}: reference {spp} spp "
            f"{'(cached)' if cached else 'rendered in %.1f s' % result['reference']['seconds']}")
    if spec.get("sweep"):
        ref_mod.warm_up(scene_dir)
        result["variant"] = ref_mod.variant_used(scene_dir)
        for spp in spec["sweep"]:
            img, sec, times, tw = timed(lambda: ref_mod.render_reference(scene_dir, spp, seed=7))
            _record(result, method="mitsuba", setting=f"spp={spp}", seconds=sec, times=times,
                    warmup_seconds=tw, image=_save(spec["raw"], f"mitsuba_{spp}", img), spp=spp)
            say(f"{spec['scene']}: mitsuba spp={spp}: {sec:.3f} s (median of {len(times)})")
