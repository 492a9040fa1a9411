"""The render-vs-Mitsuba comparison for a Blender scene: export, reference (cached by the
exported scene's hash), our presets, Mitsuba's spp sweep, report. Shared by the Compare
operator and tools/cli.py."""
from __future__ import annotations

import json
import math
import os
import time

import numpy as np

from ..core import comparison, image_io, presets as presets_mod
from ..core.report import ReportIncomplete
from ..core.scene_arrays import ROLE_OTHER
from ..gpu_passes import renderer
from . import pipeline, scene_reader

DEFAULT_SPP_SWEEP = (1, 2, 4, 8, 16, 32, 64, 128, 256)


def preflight(llvm_path: str = ""):
    """Everything the comparison needs, checked before its first render: Mitsuba with a
    working variant, FLIP, the plot, the report images. Returns (reference module, status);
    RenderFailed naming every missing piece otherwise."""
    from ..core import dependencies
    from ..groundtruth import reference
    reference.configure(llvm_path)
    status = reference.mitsuba_status()
    missing = ([] if status.ok else [status.message]) + dependencies.problems(dependencies.COMPARE)
    if missing:
        raise pipeline.RenderFailed(
            "the comparison cannot run: " + "; ".join(missing) +
            ". These modules ship in the Glossy Planes zip for this platform: reinstall it. "
            "Rendering and export work without them.")
    return reference, status


def export(scene, depsgraph, directory: str, spp: int = 256):
    """Scene arrays → Mitsuba scene files; RenderFailed with a message on bad input."""
    from ..groundtruth.mitsuba_scene import UnsupportedCamera, export_scene
    try:
        arrays = scene_reader.read_scene(scene, depsgraph)
    except scene_reader.SceneError as exc:
        raise pipeline.RenderFailed(str(exc)) from exc
    try:
        return arrays, export_scene(arrays, directory, spp=spp)
    except UnsupportedCamera as exc:
        raise pipeline.RenderFailed(str(exc)) from exc
    except OSError as exc:
        raise pipeline.RenderFailed(f"cannot export to '{directory}': {exc}") from exc


def cached_reference(reference, scene_dir: str, cache_dir: str, spp: int, seed: int, progress=None):
    """A reference render, read back from cache_dir when this exact scene was rendered at
    this spp and seed before."""
    key = reference.scene_hash(scene_dir)[:16]
    path = os.path.join(cache_dir, f"reference_{key}_spp{spp}_seed{seed}.pfm")
    if os.path.exists(path):
        return image_io.read_pfm(path), True
    img = reference.render_reference(scene_dir, spp, seed=seed, progress=progress)
    os.makedirs(cache_dir, exist_ok=True)
    image_io.write_pfm(path, img)
    return img, False


def compare(scene, depsgraph, directory: str, reference_spp: int = 1024,
            spp_sweep=DEFAULT_SPP_SWEEP, preset_names=None, repeats: int = 3, progress=None,
            llvm_path: str = ""):
    """Run the whole comparison into `directory`; returns the report paths.
    core.report.ReportIncomplete when a late step failed after the numbers were written."""
    if spp_sweep and max(spp_sweep) >= reference_spp:
        # Scored against a reference no better than itself, a run's error is mostly the
        # reference's own noise: refuse before any work rather than report meaningless numbers.
        raise pipeline.RenderFailed(
            f"the reference ({reference_spp} spp) needs more samples than the largest swept "
            f"Mitsuba render ({max(spp_sweep)} spp): raise the reference or lower the sweep")
    reference, status = preflight(llvm_path)
    directory = os.path.abspath(directory)
    scene_dir = os.path.join(directory, "mitsuba_scene")
    say = progress or (lambda text, fraction: None)
    say("exporting the Mitsuba scene", 0.0)
    arrays, _ = export(scene, depsgraph, scene_dir)
    t0 = time.perf_counter()
    ref, cached = cached_reference(reference, scene_dir, os.path.join(directory, "cache"),
                                   reference_spp, 0, lambda d, n, sec: say(f"reference {d}/{n} spp, {sec:.1f} s", 0.05))
    ref_seconds = time.perf_counter() - t0
    say("second reference (noise estimate)", 0.1)
    ref2, _ = cached_reference(reference, scene_dir, os.path.join(directory, "cache"),
                               reference_spp, 1)
    noise = comparison.reference_noise(ref, ref2)
    pipeline.ensure_gpu_context(scene)
    base = pipeline.settings_for(scene)
    pixel = arrays.camera.pixel_angle
    names = list(preset_names or presets_mod.names())
    mask_holder = {}

    def fast(name):
        # Timed from scratch: no sample textures carried over from the previous render (their
        # allocations are, as a renderer keeps its buffers between frames: gpu_passes/pool.py).
        renderer.free_caches(keep_allocations=True)
        settings, mode, ss = presets_mod.preset(name, base, pixel)
        rgba, stats, mask = pipeline.render_arrays(arrays, settings, mode, supersample=ss, want_mask=True)
        mask_holder.setdefault("mask", mask)
        pipeline.store_stats(scene, stats)
        return rgba, stats

    fast("default")                              # the reflector mask for the metrics
    reference.warm_up(scene_dir)

    def mitsuba(spp, seed):
        return reference.render_reference(scene_dir, spp, seed=seed)

    meta = {
        "scene": scene.name, "resolution": [arrays.camera.width, arrays.camera.height],
        "reference_spp": reference_spp, "reference_seconds": None if cached else round(ref_seconds, 3),
        "reference_cached": cached, "reference_noise": noise,
        "mitsuba_variant": reference.variant_used(scene_dir),
        "mitsuba_variant_cost": status.cost,
        "presets": {n: presets_mod.PRESETS[n]._asdict() for n in names},
        "timing": f"warm wall clock, median of {repeats} after one untimed run",
        # What the two renderers reflect: Mitsuba every mesh, the fast method its targets.
        "automatic_targets": (
            "on: every visible mesh left at role Automatic is a target, so both renderers "
            "reflect the same objects" if scene.glossy_planes.auto_targets else
            "off: only meshes with role Target are reflected by the fast method"),
        "reflected_by_mitsuba_only": sorted({m.name.split("/")[0] for m in arrays.meshes
                                             if m.role == ROLE_OTHER}),
    }
    try:
        return comparison.run(directory, ref, fast, names, mitsuba, list(spp_sweep), meta,
                              mask=mask_holder.get("mask"), repeats=repeats,
                              progress=lambda text, f: say(text, 0.15 + 0.85 * f))
    except ReportIncomplete as exc:
        raise pipeline.RenderFailed(
            f"the comparison is incomplete: {exc}. What was measured is in {exc.paths['json']} "
            f"and {exc.paths['csv']}") from exc
