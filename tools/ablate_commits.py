"""Ablation by commit: each commit's default preset on the bench scenes, measured one after
another in one run, so that the rows of README's second-round table compare on one machine.

    .venv/bin/python tools/ablate_commits.py COMMIT [COMMIT ...] [--res 512] [--repeats 5]
        [--cache DIR] [--scenes demo,sphere,floor_low]

Each commit is checked out into a temporary git worktree and run by this venv's Python with
that commit's add-on, bench scenes and Mitsuba export (the references are cached in --cache
by scene hash, so commits whose export agrees share them). Per scene it prints the median of
`repeats` warm runs from scratch (core/comparison.py timed; the sample-texture cache freed
before each; allocations kept where the commit has the pool), the mean slab reads per
reflector pixel, FLIP and relMSE against the 1024-spp reference, and the passes.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Run inside the worktree: argv = worktree, cache, res, repeats, scenes, this checkout (whose
# core/comparison.py times every commit alike).
CHILD = r'''
import os, sys
root, cache, res, repeats, scenes = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
sys.path.insert(0, sys.argv[6])
from core.comparison import timed
sys.path.insert(0, os.path.join(root, "tools"))
import addon_loader; addon_loader.load()
import bpy, bench_scenes
from glossy_planes.core import metrics, presets
from glossy_planes.gpu_passes import renderer
from glossy_planes.operators import compare_run, pipeline, scene_reader
mod = compare_run.preflight()[0]
for name in scenes.split(","):
    scene = bench_scenes.build(name, (res, res))
    depsgraph = bpy.context.evaluated_depsgraph_get()
    scene_dir = os.path.join(cache, "scenes", os.path.basename(root), name)
    compare_run.export(scene, depsgraph, scene_dir)
    ref, _ = compare_run.cached_reference(mod, scene_dir, cache, 1024, 0)
    pipeline.ensure_gpu_context(scene)
    arrays = scene_reader.read_scene(scene, depsgraph)
    settings, mode, ss = presets.preset("default", pipeline.settings_for(scene),
                                        arrays.camera.pixel_angle)
    def fn():
        try:
            renderer.free_caches(keep_allocations=True)
        except TypeError:                     # a commit before the allocation pool
            renderer.free_caches()
        return pipeline.render_arrays(arrays, settings, mode, supersample=ss)
    t = timed(fn, repeats=repeats)            # this tree's protocol, whatever the commit's
    (rgba, stats), sec = t.result, t.seconds
    reads = stats.get("reads_per_pixel") or {}
    passes = " ".join(f"{k} {v:.3f}" for k, v in stats["passes"].items() if isinstance(v, float) and v > 5e-4)
    print(f"RESULT {name} {sec:.3f} s  reads {reads.get('mean', float('nan')):.1f}  "
          f"FLIP {metrics.flip(rgba[..., :3], ref)[0]:.5f}  relMSE {metrics.relmse(rgba[..., :3], ref):.5f}  | {passes}",
          flush=True)
    bpy.ops.wm.read_homefile(use_empty=True)
renderer.free_caches()
'''


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("commits", nargs="+")
    ap.add_argument("--res", type=int, default=512)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cache", default=os.path.join(ROOT, "bench_out", "cache"))
    ap.add_argument("--scenes", default="demo,sphere,floor_low")
    args = ap.parse_args(argv)
    cache = os.path.abspath(args.cache)
    os.makedirs(cache, exist_ok=True)
    status = 0
    with tempfile.TemporaryDirectory() as tmp:
        for commit in args.commits:
            tree = os.path.join(tmp, commit.replace("/", "_"))
            subprocess.run(["git", "worktree", "add", "-q", "--detach", tree, commit], cwd=ROOT, check=True)
            try:
                out = subprocess.run([sys.executable, "-c", CHILD, tree, cache, str(args.res),
                                      str(args.repeats), args.scenes, ROOT],
                                     capture_output=True, text=True)
                lines = [l[len("RESULT "):] for l in out.stdout.splitlines() if l.startswith("RESULT ")]
                for line in lines:
                    print(f"{commit:10s} {line}", flush=True)
                if out.returncode != 0 or not lines:
                    print(f"{commit}: failed (exit {out.returncode})\n{out.stderr[-2000:]}", file=sys.stderr)
                    status = 1
            finally:
                subprocess.run(["git", "worktree", "remove", "--force", tree], cwd=ROOT)
    return status


if __name__ == "__main__":
    sys.exit(main())
