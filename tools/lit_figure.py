"""The README's lit figure, docs/lit_side_by_side.png: the bench's lit scenes (metal and
dielectric floor) at 320², each Mitsuba's lit ground truth (512 spp), Glossy Planes at the
default preset (its time: the second of two renders, sample textures redrawn) and the FLIP
map between them.

    .venv/bin/python tools/lit_figure.py [--out docs/lit_side_by_side.png] [--res 320] [--spp 512]
"""
import argparse
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=os.path.join("docs", "lit_side_by_side.png"))
    ap.add_argument("--res", type=int, default=320)
    ap.add_argument("--spp", type=int, default=512)
    args = ap.parse_args(argv)
    import addon_loader
    addon_loader.load()
    import bpy
    import bench_scenes
    from glossy_planes.core import image_io, metrics
    from glossy_planes.gpu_passes import renderer
    from glossy_planes.operators import compare_run, pipeline
    reference = compare_run.preflight()[0]
    images, labels = [], []
    for name, what in (("lit", "metal floor"), ("lit_floor", "dielectric floor")):
        bench_scenes.build(name, (args.res, args.res))
        scene = bpy.context.scene
        with tempfile.TemporaryDirectory() as tmp:
            compare_run.export(scene, bpy.context.evaluated_depsgraph_get(), tmp)
            ref = reference.render_reference(tmp, args.spp, seed=7)
        for _ in range(2):
            renderer.free_caches(keep_allocations=True)
            rgba, stats = pipeline.render_scene(scene, bpy.context.evaluated_depsgraph_get())
        flip, fmap = metrics.flip(rgba[..., :3], ref)
        print(f"{name}: FLIP {flip:.4f}, {stats['total_seconds']:.2f} s")
        images += [ref, rgba[..., :3], fmap]
        labels += [f"{what}: Mitsuba {args.spp} spp", f"Glossy Planes {stats['total_seconds']:.2f} s",
                   f"FLIP {flip:.4f}"]
    image_io.side_by_side_png(args.out, images, labels)
    print(args.out)


if __name__ == "__main__":
    main()
