"""`make mutate`: do the tests catch real bugs? Each mutation below is a deliberate bug, put
into a fresh temporary copy of the repository one at a time; the tests that should notice it
run against that copy, and the mutation is caught when they fail. Every mutation must be
caught: the exit status is 1 otherwise.

    .venv/bin/python tools/mutate.py [--only NAME ...] [--keep]

A mutation whose text is no longer in its file is an error (exit status 2): the code moved
and the mutation must follow it.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import List, Tuple

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass
class Mutation:
    name: str
    what: str
    edits: List[Tuple[str, str, str]]      # (file, text that must occur once, replacement)
    tests: List[str]                       # pytest arguments


ORACLE = "tests/test_cycles_oracle.py"

MUTATIONS = [
    Mutation("flip u", "image textures read at u → 1 - u",
             [("gpu_passes/shaders.py", "(fract(v_uv) * (size - 2.0) + 1.0) / size",
               "(fract(vec2(1.0 - v_uv.x, v_uv.y)) * (size - 2.0) + 1.0) / size")],
             [ORACLE, "tests/test_agreement.py", "-k", "image or slot or parenting or mirror_card"]),
    Mutation("drop a target", "the last target is left out of every reflection ray",
             [("gpu_passes/shaders.py", "int n = min(target_count, MAX_TARGETS);\n  for (int j = 0; j < n; j++) {\n    col[j]",
               "int n = max(min(target_count, MAX_TARGETS) - 1, 0);\n  for (int j = 0; j < n; j++) {\n    col[j]")],
             [ORACLE, "-k", "depth_order or aspect"]),
    Mutation("reverse target order", "targets composited far to near along each ray",
             [("gpu_passes/shaders.py",
               "    float best_d = 2e30;\n    for (int j = 0; j < n; j++) {\n      if (dist[j] < best_d) {",
               "    float best_d = -1.0;\n    for (int j = 0; j < n; j++) {\n      if (dist[j] < 2e30 && dist[j] > best_d) {")],
             [ORACLE, "-k", "depth_order"]),
    Mutation("skip the Lambert term", "use_lights leaves the appearance unlit",
             [("operators/scene_reader.py", "colors = colors * lambert_term(p, n, lights)",
               "colors = colors")],
             [ORACLE, "tests/test_render.py", "-k", "lambert"]),
    Mutation("rotate the environment", "core/envmap.py back to the map turned 180° about Z",
             [("core/envmap.py", "u = -np.arctan2(d[..., 1], d[..., 0]) / TWO_PI + 0.5",
               "u = np.arctan2(d[..., 1], -d[..., 0]) / TWO_PI + 0.5"),
              ("core/envmap.py", "azimuth = -(u - 0.5) * TWO_PI",
               "azimuth = np.pi - (u - 0.5) * TWO_PI"),
              ("core/envmap.py", "float u = -atan(d.y, d.x) / (2.0 * PI) + 0.5;",
               "float u = atan(d.y, -d.x) / (2.0 * PI) + 0.5;")],
             [ORACLE, "-k", "envmap"]),
    Mutation("rotate the environment (Mitsuba only)", "the exported envmap's to_world turned 90°",
             [("groundtruth/mitsuba_scene.py", "return np.round(m.T, 12) + 0.0",
               "return np.round(m.T @ np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), 12) + 0.0")],
             ["tests/test_groundtruth.py", "tests/test_agreement.py", "-k", "envmap or environment"]),
    Mutation("environment seam clamped", "the map's bilinear filter clamps at u = 0 ≡ 1",
             [("gpu_passes/shaders.py", "float x = (fract(uv.x) * (w - 2.0) + 1.0) / w;",
               "float x = clamp(fract(uv.x), 0.5 / w, 1.0 - 0.5 / w);")],
             [ORACLE, "-k", "envmap_convention"]),
    Mutation("sRGB not decoded", "8-bit sRGB images read as linear",
             [("operators/scene_reader.py",
               'if not image.is_float and image.colorspace_settings.name == "sRGB":', "if False:")],
             [ORACLE, "-k", "image_textures"]),
    Mutation("sensor fit ignored", "every camera fits its sensor width horizontally",
             [("operators/scene_reader.py", "    fit = data.sensor_fit\n", '    fit = "HORIZONTAL"\n')],
             [ORACLE, "-k", "aspect"]),
    Mutation("winding kept under negative scale", "mirrored objects keep their winding",
             [("operators/scene_reader.py", "        if flip:\n            order = order[:, [0, 2, 1]]",
               "        if False:\n            order = order[:, [0, 2, 1]]")],
             [ORACLE, "tests/test_render.py", "-k", "parenting or negative_scale"]),
    Mutation("collection switches ignored", "collections disabled for renders are rendered",
             [("operators/scene_reader.py", "    walk(scene.collection, False)\n    return hidden",
               "    return hidden")],
             [ORACLE, "-k", "collections"]),
    Mutation("sun without 1/π", "a sun's strength taken as the radiance it gives",
             [("operators/scene_reader.py", "m[:3, 2] / np.linalg.norm(m[:3, 2]), rgb / math.pi))",
               "m[:3, 2] / np.linalg.norm(m[:3, 2]), rgb))")],
             [ORACLE, "-k", "lambert"]),
    Mutation("stale sample textures", "the reuse key ignores the targets' colours and images",
             [("gpu_passes/slab_cache.py",
               "for a in (mesh.positions, mesh.colors, mesh.uvs, mesh.texture):",
               "for a in (mesh.positions,):")],
             ["tests/test_render.py", "-k", "reuse"]),
    Mutation("first image on every slot", "one image for the whole mesh, as before the split",
             [("operators/scene_reader.py",
               "keys = [(img.name, tuple(np.round(rgb, 6))) if img is not None and uvs is not None else None\n"
               "                for rgb, img in looks]",
               "first = next(((img.name, tuple(np.round(rgb, 6))) for rgb, img in looks if img is not None), None)\n"
               "        keys = [first if uvs is not None else None for _ in looks]")],
             [ORACLE, "-k", "slot"]),
    Mutation("antialiasing samples misplaced", "the downsample reads texels of the lattice that are not the pixel's",
             [("gpu_passes/shaders.py", "texelFetch(src, base + ivec2(i - lattice_g * q, -q), 0)",
               "texelFetch(src, base + ivec2(i, 0), 0)")],
             ["tests/test_render.py", ORACLE, "-k", "demo or aspect"]),
    Mutation("world early-out ignores targets", "pixels whose lobe clears the horizon skip their rays even with a target in reach",
             [("gpu_passes/shaders.py", "if (live == 0 && use_envmap == 0 && dot(R, N) > sin(lobe_half)) {",
               "if (use_envmap == 0 && dot(R, N) > sin(lobe_half)) {")],
             [ORACLE, "tests/test_render.py", "-k", "depth_order or demo"]),
    Mutation("resolve blurs contacts", "the resolve's kernel ignores the lobe's footprint on the image",
             [("gpu_passes/shaders.py", "float s = max(RESOLVE_FOOTPRINT * footprint, 1e-3);",
               "float s = 1e3;")],
             ["tests/test_convergence.py", "-k", "agrees"]),
    Mutation("pooled target not cleared", "the composite draws over what the last render left in its pooled buffer",
             [("gpu_passes/renderer.py",
               "        fb.clear(color=(*frame.world_color[:3], 1.0) if constant_world else (0.0, 0.0, 0.0, 0.0),\n"
               "                 depth=1.0)",
               "        fb.clear(depth=1.0)")],
             ["tests/test_render.py", "tests/test_stability.py", "-k", "reuse or black or world or envmap"]),
]


def source_files() -> List[str]:
    """The checkout's files as git sees them (tracked and untracked, not ignored)."""
    try:
        out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT,
                             capture_output=True, check=True).stdout
        return [f for f in out.decode().split("\0") if f and os.path.isfile(os.path.join(ROOT, f))]
    except (OSError, subprocess.CalledProcessError):
        skip = {".git", ".venv", "dist", "build", "__pycache__", ".pytest_cache", "demo_out", "bench_out"}
        files = []
        for base, dirs, names in os.walk(ROOT):
            dirs[:] = [d for d in dirs if d not in skip]
            files += [os.path.relpath(os.path.join(base, n), ROOT) for n in names]
        return files


def copy_tree(dest: str, files: List[str]):
    for f in files:
        target = os.path.join(dest, f)
        os.makedirs(os.path.dirname(target), exist_ok=True)
        shutil.copy2(os.path.join(ROOT, f), target)


def apply(tree: str, mutation: Mutation):
    for rel, old, new in mutation.edits:
        path = os.path.join(tree, rel)
        with open(path, encoding="utf-8") as f:
            text = f.read()
        count = text.count(old)
        if count != 1:
            raise SystemExit(f"mutation '{mutation.name}': expected the text once in {rel}, found it "
                             f"{count} times; update tools/mutate.py\n  {old!r}")
        with open(path, "w", encoding="utf-8") as f:
            f.write(text.replace(old, new))


def run_tests(tree: str, args: List[str]):
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *args]
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, env=env, timeout=900)
    lines = [l for l in proc.stdout.splitlines() if l.startswith("FAILED") or l.startswith("ERROR")]
    summary = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else ""
    return proc.returncode, time.perf_counter() - t0, lines, summary


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="*", help="run only the mutations with these names")
    ap.add_argument("--keep", action="store_true", help="keep the temporary copies")
    args = ap.parse_args(argv)
    chosen = [m for m in MUTATIONS if not args.only or m.name in args.only]
    if not chosen:
        raise SystemExit(f"no mutation named {args.only}; known: {[m.name for m in MUTATIONS]}")
    files = source_files()
    results = []
    for m in chosen:
        tree = tempfile.mkdtemp(prefix="glossy_planes_mutant_")
        try:
            copy_tree(tree, files)
            apply(tree, m)
            rc, seconds, failed, summary = run_tests(tree, m.tests)
        finally:
            if not args.keep:
                shutil.rmtree(tree, ignore_errors=True)
        # pytest: 0 all passed (the mutant survived), 1 tests failed (caught); anything
        # else (collection error, no tests) is a broken run and counts as not caught
        caught = rc == 1
        by = failed[0].split(" - ")[0].replace("FAILED ", "") if failed else summary
        results.append((m, caught, rc, seconds, by))
        print(f"{'caught  ' if caught else 'SURVIVED'} {m.name:38s} {seconds:5.1f} s  "
              f"{by if caught else f'(pytest exit {rc}: {summary})'}", flush=True)
    survived = [m.name for m, caught, *_ in results if not caught]
    print(f"\n{len(results) - len(survived)} of {len(results)} mutations caught"
          + (f"; survived: {', '.join(survived)}" if survived else ""))
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
