"""Ablation runs: our renderer under named setting variants on the bench scenes, scored
against a cached Mitsuba reference, in one process (no workers, no other renderers).

    .venv/bin/python tools/ablate.py --out ablate_out [--res 256] [--scenes demo,sphere,floor_low]
        [--variants default,default+sampling=RINGS,...] [--reference-spp 1024] [--repeats 3]
        [--save-npy]          also write each image as OUT/<scene>/<variant>.npy
        [--compare-to DIR]    mean |difference| of every image against DIR's .npy of the same name

Prints one line per (scene, variant): seconds (warm, median and fastest of `repeats`, each
from scratch: no sample textures kept),
reads per reflector pixel (mean, p99), FLIP, relMSE; writes OUT/ablation.json and, per
scene, the images and FLIP error maps under OUT/<scene>/images/.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))
from groundtruth.render_groundtruth_template import setup_llvm_path  # noqa: E402

setup_llvm_path()           # the newest LLVM found (find_libllvm), as the add-on does

# A variant is a preset name with optional overrides, "PRESET+field=value+...", e.g.
# "default+sampling=RINGS" or "default+max_rays=16+rotate_pattern=0"; the fields are
# planning.Settings fields, plus mode, supersample and trace_step (the viewport draft's). "per_vertex" names the paper preset.
ALIASES = {"per_vertex": "paper_per_vertex"}


def parse_variant(name):
    from glossy_planes.core import presets
    preset, *pairs = name.split("+")
    preset = ALIASES.get(preset, preset)
    if preset not in presets.PRESETS:
        raise ValueError(f"unknown preset {preset!r} in {name!r}")
    over = {}
    for pair in pairs:
        key, _, text = pair.partition("=")
        for cast in (int, float):
            try:
                over[key] = cast(text)
                break
            except ValueError:
                pass
        else:
            over[key] = text
    return preset, over


def variant_settings(name, base, pixel):
    from glossy_planes.core import presets
    preset, over = parse_variant(name)
    settings, mode, ss = presets.preset(preset, base, pixel)
    over = dict(over)
    mode = over.pop("mode", mode)
    ss = over.pop("supersample", ss)
    trace_step = over.pop("trace_step", 1)
    for flag in ("rotate_pattern", "resolve", "use_mipmaps"):
        if flag in over:
            over[flag] = bool(over[flag])
    return replace(settings, **over), mode, ss, trace_step


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="ablate_out")
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--scenes", default="demo,sphere,floor_low")
    ap.add_argument("--variants", default="default")
    ap.add_argument("--reference-spp", type=int, default=1024)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--save-npy", action="store_true")
    ap.add_argument("--compare-to")
    ap.add_argument("--no-reference", action="store_true", help="images only, no Mitsuba")
    ap.add_argument("--cache", help="reference cache folder (default OUT/cache; tools/bench.py "
                                    "keeps its references in BENCH_OUT/cache)")
    args = ap.parse_args(argv)
    import addon_loader
    addon_loader.load()
    import bpy
    import numpy as np
    import bench_scenes
    from glossy_planes.core import comparison
    from glossy_planes.core.comparison import timed
    from glossy_planes.gpu_passes import renderer
    from glossy_planes.operators import compare_run, pipeline, scene_reader

    out = os.path.abspath(args.out)
    names = [v for v in args.variants.split(",") if v]
    for v in names:
        try:
            parse_variant(v)
        except ValueError as exc:
            ap.error(str(exc))
    rows = []
    for scene_name in [s for s in args.scenes.split(",") if s]:
        scene = bench_scenes.build(scene_name, (args.res, args.res))
        depsgraph = bpy.context.evaluated_depsgraph_get()
        directory = os.path.join(out, scene_name)
        os.makedirs(directory, exist_ok=True)
        ref = None
        if not args.no_reference:
            mod = compare_run.preflight()[0]
            scene_dir = os.path.join(directory, "mitsuba_scene")
            compare_run.export(scene, depsgraph, scene_dir)
            ref, _ = compare_run.cached_reference(mod, scene_dir, args.cache or os.path.join(out, "cache"),
                                                  args.reference_spp, 0)
            from glossy_planes.core import image_io
            os.makedirs(os.path.join(directory, "images"), exist_ok=True)
            image_io.write_png(os.path.join(directory, "images", "reference.png"), ref)
        pipeline.ensure_gpu_context(scene)
        arrays = scene_reader.read_scene(scene, depsgraph)
        base = pipeline.settings_for(scene)
        pixel = arrays.camera.pixel_angle
        mask = None
        for v in names:
            settings, mode, ss, step = variant_settings(v, base, pixel)

            def fn():
                renderer.free_caches(keep_allocations=True)
                return pipeline.render_arrays(arrays, settings, mode, supersample=ss, want_mask=True,
                                             trace_step=step)

            t = timed(fn, repeats=args.repeats)      # the warm-up compiles the shaders
            (rgba, stats, m), sec, fastest = t.result, t.seconds, min(t.runs)
            mask = m if mask is None else mask
            row = {"scene": scene_name, "variant": v, "seconds": sec, "fastest": fastest,
                   "reads": stats.get("reads_per_pixel"),
                   "rays": {r["name"]: r["rays"] for r in stats.get("reflectors", [])},
                   "passes": stats.get("passes")}
            if args.save_npy:
                np.save(os.path.join(directory, v + ".npy"), rgba[..., :3].astype(np.float32))
                np.save(os.path.join(directory, "mask.npy"), mask)
            if args.compare_to:
                other = os.path.join(args.compare_to, scene_name, v + ".npy")
                if os.path.exists(other):
                    d = np.abs(np.load(other) - rgba[..., :3])
                    row["diff_mean"], row["diff_max"] = float(d.mean()), float(d.max())
            if ref is not None:
                run = comparison.score("glossy_planes", v, sec, rgba, ref, directory, mask)
                row.update(flip=run.flip, relmse=run.relmse)
            rows.append(row)
            reads = row["reads"] or {}
            print(f"{scene_name:10s} {v:22s} {sec:7.3f} s (min {fastest:6.3f})  reads mean {reads.get('mean', float('nan')):7.1f}"
                  f" p99 {reads.get('p99', float('nan')):7.1f} steps {reads.get('steps_mean') or float('nan'):7.1f}  FLIP {row.get('flip', float('nan')):.4f}"
                  f"  relMSE {row.get('relmse', float('nan')):.5f}"
                  + (f"  diff {row['diff_mean']:.2e} (max {row['diff_max']:.2e})" if "diff_mean" in row else ""),
                  flush=True)
        bpy.ops.wm.read_homefile(use_empty=True)
    with open(os.path.join(out, "ablation.json"), "w") as f:
        json.dump(rows, f, indent=1, default=float)
    renderer.free_caches()
    from glossy_planes.gpu_passes import shaders
    shaders.free_all()
    return 0


if __name__ == "__main__":
    sys.exit(main())
