"""Glossy Planes benchmark (`make bench`): our presets against Mitsuba, Cycles and EEVEE on
three scenes built by code, the viewport's frames, and the scaling of the default preset.

    .venv/bin/python tools/bench.py --out bench_out [--quick] [--scenes demo,sphere,floor_low,room,room_mesh]
                                    [--skip-cycles] [--skip-eevee] [--skip-scaling]
                                    [--skip-viewport] [--viewport-only]

Every method runs in its own worker process (this script with --worker), so that its peak
memory (getrusage maxrss of that worker, bpy and the scene included) is its own; the parent
scores all images against the Mitsuba reference and writes:

    OUT/<scene>/report.{json,md}, error_vs_time.{csv,png}, side_by_side.png, images/
    OUT/bench.json, OUT/bench.md, OUT/scaling.png
    OUT/cache/   Mitsuba references, keyed by the exported scene's hash (reused by reruns)

Timing: warm wall clock. One untimed run first, then 3 timed runs and their median, or a
single timed run where a run takes more than SLOW seconds; each run records how many.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)


SLOW = 5.0          # seconds: runs longer than this are timed once, not three times

CONFIGS = {
    "full": dict(
        res=512, presets=["draft", "low", "default", "high", "multipass"],
        mitsuba_spp=[1, 4, 16, 64, 256], reference_spp=1024, noise_reference=True,
        cycles_spp=[4, 16, 64], eevee_samples=8, split_workers=True,
        scaling_res=512, scaling_repeats=5,
        scaling={"resolution": [256, 512, 1024, 2048],
                 "triangles": [4, 5, 6, 7, 8, 9],          # ico-sphere subdivisions
                 "planes": [4, 8, 16, 32, 64],
                 "rays": [8, 16, 32, 64, 128, 256]},
        worker_timeout=1500, slow=5.0),
    "quick": dict(
        res=64, presets=["draft", "default", "high", "multipass"],
        mitsuba_spp=[1, 16], reference_spp=64, noise_reference=False,
        cycles_spp=[4, 16], eevee_samples=1, split_workers=False,
        scaling_res=64, scaling_repeats=3,
        scaling={"resolution": [32, 64, 128], "triangles": [3, 6], "planes": [4, 8],
                 "rays": [8, 32]},
        worker_timeout=300, slow=1.0),
}

SCALING_X = {
    "resolution": "pixels (W*H)",
    "triangles": "target triangles",
    "planes": "sample planes (all targets)",
    "rays": "sample rays",
}


# =========================================================================== shared helpers

def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # Linux: KiB


def rss_now_mb() -> float:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20
    except OSError:
        return float("nan")


def say(text):
    print("BENCH| " + text, flush=True)


def timed(fn, warm_up=True, slow=None, repeats=3):
    """(result of the median run, median seconds, all timed seconds, warm-up seconds): the
    add-on's own timing protocol (core/comparison.py timed), one run only past SLOW seconds."""
    from glossy_planes.core.comparison import timed as timed_runs
    t = timed_runs(fn, warm_up, SLOW if slow is None else slow, repeats)
    return t.result, t.seconds, t.runs, t.warm_up


def speedup_entry(ours, others, metric):
    """report.equal_error_speedup, and where it is None a bound from the measured curve:
    '>' when the other method never reaches our error (it would need more than its slowest
    measured time), '<' when it beats our error already at its fastest run."""
    from glossy_planes.core.report import equal_error_speedup
    v = equal_error_speedup(ours, others, metric)
    if v is not None:
        return {"value": v, "text": f"{v:.3g}x"}
    e = ours.get(metric)
    pts = sorted((r.seconds, r.get(metric)) for r in others
                 if r.seconds and r.seconds > 0 and r.get(metric) is not None
                 and math.isfinite(r.get(metric)) and r.get(metric) > 0)
    if not pts or e is None or not math.isfinite(e) or e <= 0:
        return {"value": None, "text": "n/a"}
    if all(err > e for _, err in pts):
        b = pts[-1][0] / ours.seconds
        return {"value": None, "lower_bound": b, "text": f">{b:.3g}x (not reached)"}
    if pts[0][1] <= e:
        b = pts[0][0] / ours.seconds
        return {"value": None, "upper_bound": b, "text": f"<{b:.3g}x (beaten at its fastest)"}
    return {"value": None, "text": "n/a"}


def fit_exponent(xs, ys):
    """Slope of log(y) against log(x), least squares; None with fewer than two points."""
    import numpy as np
    pts = [(x, y) for x, y in zip(xs, ys) if x and y and x > 0 and y > 0]
    if len(set(p[0] for p in pts)) < 2:
        return None
    lx, ly = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(lx, ly, 1)[0])


# =========================================================================== worker side

def _ours_summary(stats):
    targets = [t for t in stats.get("targets", []) if not t.get("skipped")]
    return {
        "planes": int(sum(t.get("planes", 0) for t in targets)),
        "planes_per_target": {t["name"]: t.get("planes") for t in targets},
        "planes_capped": any(t.get("planes_capped") for t in targets),
        "texture_layers": stats.get("sample_texture_layers"),
        "skipped_targets": {t["name"]: t.get("reason") for t in stats.get("targets", [])
                            if t.get("skipped")},
        "rays": {r["name"]: r["rays"] for r in stats.get("reflectors", [])},
        "rays_capped": any(r.get("rays_capped") for r in stats.get("reflectors", [])),
        "passes": stats.get("passes", {}),
        "reads_per_pixel": stats.get("reads_per_pixel"),
    }


def _save(raw, name, arr):
    import numpy as np
    path = os.path.join(raw, name + ".npy")
    np.save(path, np.ascontiguousarray(arr, np.float32))
    return path


def _record(result, **kw):
    kw.setdefault("peak_rss_mb", round(peak_rss_mb(), 1))
    kw.setdefault("rss_mb", round(rss_now_mb(), 1))
    kw.setdefault("load1", round(os.getloadavg()[0], 2))
    result["runs"].append(kw)


def worker_ours(spec, result):
    import bpy
    import bench_scenes
    from glossy_planes.core import presets
    from glossy_planes.operators import pipeline, scene_reader
    import gpu
    scene = bench_scenes.build(spec["scene"], (spec["res"], spec["res"]))
    pipeline.ensure_gpu_context(scene)
    result["gpu"] = f"{gpu.platform.vendor_get()} / {gpu.platform.renderer_get()}"
    arrays = scene_reader.read_scene(scene, bpy.context.evaluated_depsgraph_get())
    result["baseline_rss_mb"] = round(peak_rss_mb(), 1)
    base = pipeline.settings_for(scene)
    pixel = arrays.camera.fov_y / arrays.camera.height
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


def worker_mitsuba(spec, result):
    import bpy
    import bench_scenes
    from glossy_planes.core import comparison
    from glossy_planes.operators import compare_run
    scene = bench_scenes.build(spec["scene"], (spec["res"], spec["res"]))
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
    scene = bench_scenes.build(spec["scene"], (spec["res"], spec["res"]))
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


def worker_eevee(spec, result):
    import bpy
    import bench_scenes
    scene = bench_scenes.build(spec["scene"], (spec["res"], spec["res"]))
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
                                            arrays.camera.fov_y / arrays.camera.height)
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


def worker_viewport(spec, result):
    """Viewport frames (operators/viewport.py) at each quality: a full frame from scratch, a
    frame after the camera orbits by VIEWPORT_ORBIT_DEG (within the R̄ tolerance: the
    sample textures are kept), and one after a target moves (its own textures redrawn)."""
    import bpy
    import mathutils
    import bench_scenes
    from glossy_planes.core.viewport import DRAFT, FINAL
    from glossy_planes.gpu_passes import renderer
    from glossy_planes.operators import pipeline, viewport
    res = spec["res"]
    scene = bench_scenes.build(spec["scene"], (res, res))
    pipeline.ensure_gpu_context(scene)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    cam = scene.camera
    proj = cam.calc_matrix_camera(depsgraph, x=res, y=res)
    targets = [ob for ob in scene.objects if ob.glossy_planes.role == "TARGET" and ob.visible_get()]
    pivot = sum((ob.matrix_world.translation for ob in targets), mathutils.Vector()) / len(targets)

    def view(deg):
        turn = (mathutils.Matrix.Translation(pivot) @ mathutils.Matrix.Rotation(math.radians(deg), 4, "Z")
                @ mathutils.Matrix.Translation(-pivot))
        return (turn @ cam.matrix_world).inverted()

    for quality in (DRAFT, FINAL):
        def full():
            renderer.free_caches(keep_allocations=True)
            return viewport.render_view(depsgraph, view(0.0), proj, res, res, quality)

        session = viewport.ViewportSession()
        session.render(depsgraph, view(0.0), proj, res, res, quality)
        turns = iter(range(10 ** 6))

        def camera_move():
            # back and forth around the primed view, always within the tolerance
            side = 1.0 if next(turns) % 2 == 0 else -1.0
            return session.render(depsgraph, view(side * VIEWPORT_ORBIT_DEG), proj, res, res, quality)

        def target_move():
            # always a new place, so no cached set holds it
            targets[0].location.x += VIEWPORT_TARGET_STEP
            bpy.context.view_layer.update()
            session.scene_changed()
            return session.render(depsgraph, view(0.0), proj, res, res, quality)

        for case, fn in (("full frame", full), ("camera move", camera_move),
                         ("target move", target_move)):
            frame, sec, times, tw = timed(fn)
            st = frame.stats
            _record(result, quality=quality, case=case, seconds=sec, times=times, warmup_seconds=tw,
                    textures_reused=bool(st["sample_textures_reused"]),
                    textures_drawn=st["sample_textures_drawn"], plans_kept=frame.reuse.kept,
                    passes=st["passes"])
            say(f"viewport {spec['scene']} {quality} {case}: {sec:.3f} s "
                f"(drawn {st['sample_textures_drawn']})")
        session.free()


# The viewport bench's camera orbit (about the targets' centre) and target step (metres).
VIEWPORT_ORBIT_DEG = 1.0
VIEWPORT_TARGET_STEP = 0.02

WORKERS = {"ours": worker_ours, "mitsuba": worker_mitsuba, "cycles": worker_cycles,
           "eevee": worker_eevee, "scaling": worker_scaling, "viewport": worker_viewport}


def worker_main(spec_path):
    global SLOW
    with open(spec_path) as f:
        spec = json.load(f)
    SLOW = float(spec.get("slow", SLOW))
    import addon_loader
    addon_loader.load()
    import bpy
    result = {"kind": spec["kind"], "runs": [], "blender": bpy.app.version_string}
    try:
        WORKERS[spec["kind"]](spec, result)
        result["ok"] = True
    finally:
        # GPU objects left in module caches at interpreter exit crash the process (SIGSEGV)
        try:
            from glossy_planes.gpu_passes import renderer, shaders
            renderer.free_caches()
            shaders.free_all()
        except Exception as exc:  # noqa: BLE001
            result["free_caches_error"] = repr(exc)
        result["final_peak_rss_mb"] = round(peak_rss_mb(), 1)
        with open(spec["result"], "w") as f:
            json.dump(result, f, indent=1)
    return 0


# =========================================================================== parent side

_NOISE = ("Push constants have a minimum", "EGL Error", "Consider using UBO")


class Bench:
    def __init__(self, args):
        global SLOW
        self.args = args
        self.cfg = CONFIGS["quick" if args.quick else "full"]
        SLOW = self.cfg["slow"]
        self.out = os.path.abspath(args.out)
        self.raw = os.path.join(self.out, ".raw")
        self.t0 = time.perf_counter()
        self.failures = []
        self.warnings = []
        self.worker_log = []

    def elapsed(self):
        return time.perf_counter() - self.t0

    def log(self, text):
        print(f"[{self.elapsed():7.1f} s] {text}", flush=True)

    def run_worker(self, label, spec):
        os.makedirs(self.raw, exist_ok=True)
        tag = label.replace(" ", "_").replace(":", "_")
        spec_path = os.path.join(self.raw, f"{tag}.spec.json")
        spec["result"] = os.path.join(self.raw, f"{tag}.result.json")
        spec["slow"] = self.cfg["slow"]
        with open(spec_path, "w") as f:
            json.dump(spec, f)
        if os.path.exists(spec["result"]):
            os.remove(spec["result"])
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--worker", spec_path],
                                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, bufsize=1)
        tail = []
        killed = []

        def kill():
            killed.append(True)
            proc.kill()

        import threading
        timer = threading.Timer(self.cfg["worker_timeout"], kill)
        timer.start()
        try:
            for line in proc.stdout:
                line = line.rstrip("\n")
                if line.startswith("BENCH| "):
                    self.log(line[7:])
                elif line and not any(n in line for n in _NOISE):
                    tail = (tail + [line])[-40:]
            rc = proc.wait()
        finally:
            timer.cancel()
        timed_out = bool(killed)
        wall = time.perf_counter() - t0
        result = None
        if os.path.exists(spec["result"]):
            with open(spec["result"]) as f:
                result = json.load(f)
        self.worker_log.append({"worker": label, "wall_seconds": round(wall, 2), "rc": rc,
                                "final_peak_rss_mb": (result or {}).get("final_peak_rss_mb")})
        if rc != 0 and not timed_out and result is not None and result.get("ok"):
            self.warnings.append({"worker": label, "why": f"finished its work, then exit status {rc}",
                                  "output_tail": tail[-15:]})
            self.log(f"WARNING {label}: finished, then exit status {rc}; its results are kept")
        elif rc != 0 or timed_out or result is None or not result.get("ok"):
            why = "timed out" if timed_out else f"exit status {rc}"
            self.failures.append({"worker": label, "why": why, "output_tail": tail[-15:]})
            self.log(f"FAILED {label} ({why}); last output:")
            for line in tail[-15:]:
                print("    " + line, flush=True)
        return result

    # ------------------------------------------------------------------ one scene

    def scene_workers(self, name):
        cfg, res = self.cfg, self.cfg["res"]
        raw = os.path.join(self.raw, name)
        os.makedirs(raw, exist_ok=True)
        common = {"scene": name, "res": res, "raw": raw}
        scene_dir = os.path.join(self.out, name, "mitsuba_scene")
        cache = os.path.join(self.out, "cache")
        results = []
        mits = dict(common, kind="mitsuba", scene_dir=scene_dir, cache=cache,
                    reference_spp=cfg["reference_spp"], noise_reference=cfg["noise_reference"])
        if cfg["split_workers"]:
            ref = self.run_worker(f"{name} reference", dict(mits, reference=True))
        else:
            ref = None
        groups = ([[p] for p in cfg["presets"]] if cfg["split_workers"] else [cfg["presets"]])
        # the default preset first: it writes the reflector mask
        groups.sort(key=lambda g: "default" not in g)
        for g in groups:
            results.append(self.run_worker(f"{name} ours {'+'.join(g)}",
                                           dict(common, kind="ours", presets=g)))
        if cfg["split_workers"]:
            results.append(self.run_worker(f"{name} mitsuba", dict(mits, sweep=cfg["mitsuba_spp"])))
        else:
            ref = self.run_worker(f"{name} mitsuba", dict(mits, reference=True,
                                                          sweep=cfg["mitsuba_spp"]))
            results.append(ref)
        if not self.args.skip_cycles:
            results.append(self.run_worker(f"{name} cycles", dict(common, kind="cycles",
                                                                  spp=cfg["cycles_spp"])))
        if not self.args.skip_eevee:
            modes = [[True], [False]] if cfg["split_workers"] else [[True, False]]
            for m in modes:
                results.append(self.run_worker(
                    f"{name} eevee {'+'.join('rt_on' if x else 'rt_off' for x in m)}",
                    dict(common, kind="eevee", raytracing=m, samples=cfg["eevee_samples"])))
        return (ref or {}).get("reference"), [r for r in results if r]

    def score_scene(self, name, reference, results):
        import numpy as np
        from glossy_planes.core import comparison, image_io
        from glossy_planes.core.report import write_report
        directory = os.path.join(self.out, name)
        ref = np.load(reference["image"])
        mask_path = os.path.join(self.raw, name, "mask.npy")
        mask = np.load(mask_path) > 0.5 if os.path.exists(mask_path) else None
        runs, shown = [], {}
        for res in results:
            for r in res["runs"]:
                img = np.load(r["image"])
                extra = {"repeats": len(r["times"]), "peak_rss_mb": r["peak_rss_mb"],
                         "load1": r["load1"]}
                if r["method"].startswith("glossy_planes"):
                    extra.update(planes=r["planes"], rays=sum(r["rays"].values()),
                                 **comparison.read_columns(r.get("reads_per_pixel")))
                run = comparison.score(r["method"], r["setting"], r["seconds"], img, ref,
                                       directory, mask, **extra)
                run.extra["_raw"] = r
                runs.append(run)
                shown[(r["method"], r["setting"])] = img
        order = ["glossy_planes", "glossy_planes_multipass", "mitsuba", "cycles", "eevee_rt_on",
                 "eevee_rt_off"]
        pre = list(self.cfg["presets"])
        runs.sort(key=lambda r: (order.index(r.method) if r.method in order else 99,
                                 pre.index(r.setting) if r.setting in pre else 0, r.seconds))
        image_io.write_png(os.path.join(directory, "images", "reference.png"), ref)
        # side-by-side: reference, our default, the best of each other method, FLIP of default
        strip, labels = [ref], [f"Mitsuba {reference['spp']} spp (reference)"]
        for method in ("glossy_planes", "mitsuba", "cycles", "eevee_rt_on", "eevee_rt_off"):
            cands = [r for r in runs if r.method == method]
            if method == "glossy_planes":
                cands = [r for r in cands if r.setting == "default"] or cands
            if cands:
                r = max(cands, key=lambda r: r.seconds) if method != "glossy_planes" else cands[0]
                strip.append(shown[(r.method, r.setting)])
                labels.append(f"{method} {r.setting}")
        d = next((r for r in runs if r.method == "glossy_planes" and r.setting == "default"), None)
        if d is not None:
            strip.append(image_io.read_png_linear(os.path.join(directory, d.extra["error_map"]))[..., :3])
            labels.append("FLIP error, default")
        image_io.side_by_side_png(os.path.join(directory, "side_by_side.png"), strip, labels)
        raws = {id(r): r.extra.pop("_raw") for r in runs}
        from bench_scenes import ROUGHNESS_MAPPING
        rough = next((res.get("roughness") for res in results if res.get("roughness")), None)
        meta = {
            "scene": name, "resolution": [int(ref.shape[1]), int(ref.shape[0])],
            "reference_spp": reference["spp"], "reference_seconds": reference["seconds"],
            "reference_cached": reference["cached"],
            "mitsuba_variant": reference["variant"] or next(
                (res.get("variant") for res in results if res.get("variant")), None),
            "reference_noise": reference.get("noise_vs_seed1"),
            "timing": f"warm wall clock: one untimed run, then the median of 3 timed runs, or 1 "
                      f"timed run where a run takes over {SLOW:g} s (column repeats); Cycles: one "
                      f"warm-up render at the lowest spp per process; EEVEE: one 1-sample warm-up "
                      f"render per mode",
            "peak_rss_mb": "getrusage maxrss of the method's own worker process after that run "
                           "(bpy, the scene and earlier runs of the same worker included)",
            "cycles": "CPU, box filter 1 px, max_bounces 1 (glossy 1, others 0), no denoising, "
                      "no adaptive sampling, Standard view, EXR read back; targets as Emission "
                      "(base colour, strength 1); " + ROUGHNESS_MAPPING,
            "cycles_roughness": rough,
            "eevee": f"BLENDER_EEVEE, {self.cfg['eevee_samples']} render samples, "
                     f"screen-space ray tracing on/off, filter 1 px, same materials as Cycles",
            "side_by_side": "side_by_side.png", "reference_image": "images/reference.png",
        }
        paths = write_report(directory, runs, meta)
        return runs, raws, meta, paths

    def summarise_scene(self, name, runs, raws, meta):
        by = {}
        for r in runs:
            by.setdefault(r.method, []).append(r)
        ours = [r for r in runs if r.method == "glossy_planes"]
        speed = {}
        for r in ours:
            speed[r.setting] = {}
            for other in ("mitsuba", "cycles"):
                if other in by:
                    speed[r.setting][other] = {m: speedup_entry(r, by[other], m)
                                               for m in ("flip", "relmse")}
        get = lambda m, s: next((r for r in runs if r.method == m and r.setting == s), None)
        fused, multi = get("glossy_planes", "default"), get("glossy_planes_multipass", "multipass")
        ratio = None
        if fused and multi:
            ratio = {"fused_seconds": fused.seconds, "multipass_seconds": multi.seconds,
                     "multipass_over_fused": multi.seconds / fused.seconds,
                     "fused_flip": fused.flip, "multipass_flip": multi.flip}
        passes = None
        if fused:
            rp = raws[id(fused)]["passes"]
            slowest = max(rp, key=rp.get) if rp else None
            passes = {"passes_seconds": rp, "slowest": slowest,
                      "slowest_share": rp[slowest] / max(sum(rp.values()), 1e-12) if slowest else None,
                      "note": "stats['passes'] of the median timed run",
                      "cached_rerun": raws[id(fused)].get("cached_rerun")}
        table = []
        for r in runs:
            raw = raws[id(r)]
            row = {"method": r.method, "setting": r.setting, "seconds": r.seconds,
                   "repeats": len(raw["times"]), "times": raw["times"],
                   "warmup_seconds": raw.get("warmup_seconds"), "flip": r.flip,
                   "relmse": r.relmse, "rmse": r.rmse, "psnr": r.psnr, "ssim": r.ssim,
                   "flip_reflector": r.extra.get("flip_reflector"),
                   "relmse_reflector": r.extra.get("relmse_reflector"),
                   "peak_rss_mb": raw["peak_rss_mb"], "rss_mb": raw["rss_mb"], "load1": raw["load1"],
                   "image": os.path.join(name, r.extra["image"])}
            if r.method.startswith("glossy_planes"):
                row.update({k: raw.get(k) for k in ("planes", "planes_per_target", "rays",
                                                     "rays_capped", "planes_capped", "texture_layers",
                                                     "skipped_targets", "passes", "supersample",
                                                     "sample_textures_reused", "cached_rerun",
                                                     "reads_per_pixel")})
            table.append(row)
        from glossy_planes.core.presets import SWEEP
        from glossy_planes.core.report import sweep_check
        sweep = sweep_check(runs, meta.get("reference_noise"), order=SWEEP)
        return {"runs": table, "equal_error_speedup": speed, "fused_vs_multipass": ratio,
                "default_passes": passes, "meta": meta, "sweep": sweep,
                "report": os.path.join(name, "report.md")}

    # ------------------------------------------------------------------ scaling

    def scaling(self):
        out = {}
        for series, points in self.cfg["scaling"].items():
            res = self.run_worker(f"scaling {series}",
                                  {"kind": "scaling", "series": series, "points": points,
                                   "res": self.cfg["scaling_res"],
                                   "repeats": self.cfg["scaling_repeats"]})
            if not res:
                continue
            pts = res["runs"]
            out[series] = {
                "x_label": SCALING_X[series],
                "points": [{k: p[k] for k in ("point", "x", "seconds", "times", "planes", "rays",
                                              "target_triangles", "resolution", "read_scene_seconds",
                                              "planes_capped", "rays_capped", "passes",
                                              "peak_rss_mb", "load1")} for p in pts],
                "exponent": fit_exponent([p["x"] for p in pts], [p["seconds"] for p in pts]),
                "exponent_of_min_times": fit_exponent([p["x"] for p in pts],
                                                      [min(p["times"]) for p in pts]),
            }
        return out

    def viewport(self, scenes):
        out = {}
        for name in scenes:
            res = self.run_worker(f"viewport {name}", {"kind": "viewport", "scene": name,
                                                       "res": self.cfg["res"]})
            if res:
                out[name] = res["runs"]
        return out

    def plot_scaling(self, scaling, path):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        import numpy as np
        series = [s for s in ("resolution", "triangles", "planes", "rays") if s in scaling]
        if not series:
            return None
        fig = Figure(figsize=(4.2 * len(series), 4.0), dpi=100)
        FigureCanvasAgg(fig)
        axes = fig.subplots(1, len(series), squeeze=False)[0]
        for ax, s in zip(axes, series):
            d = scaling[s]
            xs = np.array([p["x"] for p in d["points"]], float)
            ys = np.array([p["seconds"] for p in d["points"]], float)
            ax.loglog(xs, ys, "o-", color="C3", label="measured")
            k = d["exponent"]
            if k is not None and len(xs) > 1:
                c = np.polyfit(np.log(xs), np.log(ys), 1)
                xx = np.geomspace(xs.min(), xs.max(), 20)
                ax.loglog(xx, np.exp(np.polyval(c, np.log(xx))), "--", color="0.4",
                          label=f"fit: t ~ x^{k:.2f}")
            ax.set_xlabel(d["x_label"])
            ax.set_ylabel("seconds (default preset)")
            ax.set_title(f"vs {s}")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=8)
        fig.suptitle("Glossy Planes default preset, demo scene: time scaling")
        fig.tight_layout()
        fig.savefig(path)
        return path

    # ------------------------------------------------------------------ output

    def markdown(self, doc):
        L = ["# Glossy Planes benchmark", ""]
        m = doc["meta"]
        L += [f"- command: `{m['command']}`",
              f"- total time: {m['total_seconds']:.1f} s ({m['total_seconds'] / 60:.1f} min)",
              f"- machine: {m['machine']}; GPU module: {m.get('gpu')}",
              f"- Blender {m.get('blender')}, mitsuba variant {m.get('mitsuba_variant')}",
              f"- timing: {m['timing']}",
              f"- peak memory: {m['peak_memory']}",
              f"- Cycles: {m['cycles']}",
              f"- EEVEE: {m['eevee']}",
              "- Cycles converges to its own material model (GGX with Fresnel), not to the Phong "
              "lobe of the Mitsuba reference, so its error flattens with more samples; a '>' "
              "bound against Cycles says only that Cycles did not reach our error within its "
              "largest sample count.",
              f"- load average (1 min) at start / end: {m['load_start']} / {m['load_end']} "
              f"(another process may have used the CPU; each run's `load1` is in bench.json)",
              ""]
        for name, s in doc["scenes"].items():
            sm = s["meta"]
            L += [f"## Scene `{name}` ({sm['resolution'][0]}x{sm['resolution'][1]})", "",
                  f"Reference: Mitsuba {sm['mitsuba_variant']} {sm['reference_spp']} spp ("
                  + ("read from OUT/cache" if sm["reference_cached"]
                     else f"rendered in {sm['reference_seconds']:.1f} s") + ")"
                  + (f", its own noise vs another seed: FLIP {sm['reference_noise']['flip']:.4f}, "
                     f"relMSE {sm['reference_noise']['relmse']:.5f}" if sm.get("reference_noise") else "")
                  + f". Report: [{s['report']}]({s['report']}), "
                  f"![error vs time]({name}/error_vs_time.png)", "",
                  "| method | setting | seconds | repeats | FLIP | relMSE | FLIP reflector | peak RSS MB | planes | rays "
                  "| slab reads/px mean | p99 |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
            for r in s["runs"]:
                rd = r.get("reads_per_pixel") or {}
                L.append(f"| {r['method']} | {r['setting']} | {r['seconds']:.3f} | {r['repeats']} | "
                         f"{r['flip']:.4f} | {r['relmse']:.5f} | "
                         f"{'' if r['flip_reflector'] is None else '%.4f' % r['flip_reflector']} | "
                         f"{r['peak_rss_mb']:.0f} | {r.get('planes', '')} | "
                         f"{sum(r['rays'].values()) if isinstance(r.get('rays'), dict) else ''} | "
                         f"{'%.0f' % rd['mean'] if rd else ''} | {'%.0f' % rd['p99'] if rd else ''} |")
            L += ["", "Equal-error speed-up of our presets (report.equal_error_speedup: the time "
                  "the other method needs to reach our error, log-log interpolated on its "
                  "measured curve, over our time; > 1 means we are faster). Where our error is "
                  "off its measured curve, a bound: '>' it never reaches our error (bound = its "
                  "slowest run / our time), '<' it beats our error at its fastest run:", "",
                  "| preset | vs Mitsuba (FLIP) | vs Mitsuba (relMSE) | vs Cycles (FLIP) | vs Cycles (relMSE) |",
                  "|---|---|---|---|---|"]
            f = lambda v: "" if v is None else v["text"]
            for p, d in s["equal_error_speedup"].items():
                mi, cy = d.get("mitsuba", {}), d.get("cycles", {})
                L.append(f"| {p} | {f(mi.get('flip'))} | {f(mi.get('relmse'))} | "
                         f"{f(cy.get('flip'))} | {f(cy.get('relmse'))} |")
            sw = s.get("sweep") or {}
            if len(sw.get("settings", [])) > 1:
                L += [""] + ([f"- **Preset sweep warning:** {w}" for w in sw["flags"]] or
                             [f"Preset sweep {' → '.join(sw['settings'])}: FLIP and relMSE fall at "
                              f"every step."])
            fm = s["fused_vs_multipass"]
            if fm:
                L += ["", f"Fused vs multi-pass (default quality): fused {fm['fused_seconds']:.3f} s, "
                      f"multi-pass {fm['multipass_seconds']:.3f} s, multi-pass / fused = "
                      f"{fm['multipass_over_fused']:.2f}"]
            dp = s["default_passes"]
            if dp:
                L += ["", "Per-pass seconds of the default preset (median run): "
                      + ", ".join(f"{k} {v:.4f}" for k, v in dp["passes_seconds"].items())
                      + f". Slowest: **{dp['slowest']}** ({dp['slowest_share'] * 100:.0f} %)."]
                cr = dp.get("cached_rerun")
                if cr:
                    L += ["", f"All our timings above are from scratch (sample-texture cache freed "
                          f"before each run). The default preset re-rendered with nothing changed, "
                          f"reusing the previous render's sample textures "
                          f"({'reused' if cr['reused'] else 'NOT reused'}): {cr['seconds']:.3f} s "
                          f"(median of {len(cr['times'])})."]
            L.append("")
        if doc["scaling"]:
            n = self.cfg["scaling_repeats"]
            L += ["## Scaling of the default preset (demo scene)", "",
                  f"Each series: one untimed warm-up at its first point, then per point the median "
                  f"of {n} timed runs (1 where a run takes over {SLOW:g} s). Sample textures are "
                  f"rebuilt for every run. Exponent = least-squares slope of log(seconds) against "
                  f"log(x), fitted to the medians and, less sensitive to other load on the CPU, "
                  f"to the fastest run of each point. Resolution: {self.cfg['scaling_res']}² "
                  f"except in the resolution series. Planes: d_pix 0.01 px, max_planes = point "
                  f"(per target, two targets). Rays: max_rays = point.", "",
                  "| series | x | exponent (medians) | exponent (fastest runs) |", "|---|---|---|---|"]
            e = lambda k: "" if k is None else f"{k:.2f}"
            for sname, d in doc["scaling"].items():
                L.append(f"| {sname} | {d['x_label']} | {e(d['exponent'])} | "
                         f"{e(d.get('exponent_of_min_times'))} |")
            L += ["", "| series | setting | x | seconds (median) | fastest | repeats | planes | rays "
                  "| target triangles | slowest pass |", "|---|---|---|---|---|---|---|---|---|---|"]
            for sname, d in doc["scaling"].items():
                for p in d["points"]:
                    ps = p.get("passes") or {}
                    sl = max(ps, key=ps.get) if ps else ""
                    L.append(f"| {sname} | {p['point']} | {p['x']} | {p['seconds']:.3f} | "
                             f"{min(p['times']):.3f} | {len(p['times'])} | {p['planes']} | "
                             f"{sum(p['rays'].values())} | {p['target_triangles']} | "
                             f"{sl} {ps.get(sl, 0):.3f} s |")
            L += ["", "![scaling](scaling.png)", ""]
        if doc.get("viewport"):
            L += ["## Viewport frames", "",
                  f"`operators/viewport.py` at {self.cfg['res']}², warm: a full frame from scratch, "
                  f"a frame after the view orbits {VIEWPORT_ORBIT_DEG:g}° about the targets' centre "
                  f"(sample textures kept), a frame after one target moves "
                  f"{VIEWPORT_TARGET_STEP:g} m (scene re-read, its own textures redrawn).", "",
                  "| scene | quality | case | seconds (median) | fastest | textures drawn | slowest pass |",
                  "|---|---|---|---|---|---|---|"]
            for sname, runs in doc["viewport"].items():
                for r in runs:
                    ps = {k: v for k, v in (r.get("passes") or {}).items() if k != "read_scene"}
                    sl = max(ps, key=ps.get) if ps else ""
                    drawn = ", ".join(r["textures_drawn"]) or ("none (reused)" if r["textures_reused"]
                                                               else "none (copied)")
                    L.append(f"| {sname} | {r['quality']} | {r['case']} | {r['seconds']:.3f} | "
                             f"{min(r['times']):.3f} | {drawn} | {sl} {ps.get(sl, 0):.3f} s |")
            L.append("")
        if doc.get("warnings"):
            L += ["## Warnings", ""]
            for w in doc["warnings"]:
                L.append(f"- {w['worker']}: {w['why']}")
            L.append("")
        if doc["failures"]:
            L += ["## Failures", ""]
            for fl in doc["failures"]:
                L.append(f"- {fl['worker']}: {fl['why']}")
                for line in fl["output_tail"][-5:]:
                    L.append(f"    - `{line}`")
            L.append("")
        return "\n".join(L) + "\n"

    def run(self):
        import platform
        os.makedirs(self.out, exist_ok=True)
        load_start = os.getloadavg()[0]
        scenes = [s.strip() for s in self.args.scenes.split(",") if s.strip()]
        doc = {"scenes": {}, "scaling": {}, "failures": self.failures, "warnings": self.warnings}
        gpu, blender, variant = None, None, None
        mode = "quick" if self.args.quick else "full"
        self.log(f"benchmark ({mode}): scenes {', '.join(scenes)}; output {self.out}")
        for name in scenes if not self.args.viewport_only else []:
            self.log(f"=== scene {name}")
            reference, results = self.scene_workers(name)
            for r in results:
                gpu = gpu or r.get("gpu")
                blender = blender or r.get("blender")
                variant = variant or r.get("variant")
            if reference is None:
                self.failures.append({"worker": f"{name} scoring", "why": "no reference image",
                                      "output_tail": []})
                self.log(f"{name}: no reference, not scored")
                continue
            runs, raws, meta, paths = self.score_scene(name, reference, results)
            doc["scenes"][name] = self.summarise_scene(name, runs, raws, meta)
            self.log(f"{name}: report {paths['md']}")
        if not self.args.skip_viewport:
            self.log("=== viewport frames")
            doc["viewport"] = self.viewport(scenes)
        if not self.args.skip_scaling and not self.args.viewport_only:
            self.log("=== scaling (demo scene, default preset)")
            doc["scaling"] = self.scaling()
            self.plot_scaling(doc["scaling"], os.path.join(self.out, "scaling.png"))
        from bench_scenes import ROUGHNESS_MAPPING
        total = self.elapsed()
        doc["meta"] = {
            "command": " ".join([os.path.relpath(sys.executable, ROOT)] + sys.argv),
            "mode": mode, "total_seconds": round(total, 1),
            "machine": f"{os.cpu_count()} CPUs, {platform.processor() or platform.machine()}, "
                       f"{platform.platform()}",
            "gpu": gpu, "blender": blender, "mitsuba_variant": variant,
            "resolution": self.cfg["res"], "config": self.cfg, "slow_threshold_s": SLOW,
            "timing": f"warm wall clock; one untimed run then median of 3 timed runs, or 1 timed "
                      f"run where a run takes over {SLOW:g} s (column repeats)",
            "peak_memory": "getrusage(RUSAGE_SELF).ru_maxrss of the method's own worker process "
                           "after the run, in MiB: includes bpy, the scene and earlier runs of the "
                           "same worker (each of our presets, the Mitsuba reference and each EEVEE "
                           "mode has a worker of its own in the full run)",
            "cycles": "CPU; " + ROUGHNESS_MAPPING + "; targets Emission(base colour, strength 1); "
                      "box filter width 1 px; max_bounces 1 (glossy 1, diffuse/transmission/"
                      "volume/transparent 0); no denoising; no adaptive sampling; Standard view; "
                      "EXR (32-bit float) written from the Render Result and read back with "
                      "bpy.data.images.load",
            "eevee": f"BLENDER_EEVEE, {self.cfg['eevee_samples']} render samples, "
                     "scene.eevee.use_raytracing on/off (ray_tracing_method SCREEN, "
                     "trace_max_roughness 0.5), film filter 1 px, same materials as Cycles",
            "load_start": round(load_start, 2), "load_end": round(os.getloadavg()[0], 2),
            "workers": self.worker_log,
        }
        from glossy_planes.core.report import _jsonable
        with open(os.path.join(self.out, "bench.json"), "w") as f:
            json.dump(_jsonable(doc), f, indent=1, allow_nan=False)
        md = self.markdown(doc)
        with open(os.path.join(self.out, "bench.md"), "w") as f:
            f.write(md)
        print()
        print(md)
        shutil.rmtree(self.raw, ignore_errors=True)
        self.log(f"done in {total:.1f} s: {os.path.join(self.out, 'bench.md')}")
        return 1 if self.failures else 0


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
    lines = [f"Floor with N objects, {res}², default settings, Mitsuba reference {spp} spp.", "",
             "| objects | seconds | plan s | reflection s | FLIP | sample textures MB | layers | stacks | Mitsuba s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['objects']} | {r['seconds']:.3f} | {r['plan_seconds']:.3f} | "
                     f"{r['reflection_seconds']:.3f} | {r['flip']:.4f} | {r['sample_texture_mb']:.1f} | "
                     f"{r['layers']} | {r['stacks']} | {r['mitsuba_seconds']:.2f} |")
    lines += ["", f"Fitted exponent of time against object count: {exponent:.2f}"]
    with open(os.path.join(out, "objects.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    say("\n".join(lines))
    from glossy_planes.gpu_passes import shaders
    renderer.free_caches()
    shaders.free_all()
    return 0


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        return worker_main(argv[1])
    import bench_scenes  # noqa: F401  (fails early if bpy is missing)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="bench_out")
    ap.add_argument("--quick", action="store_true", help="tiny resolution, fewest settings (~1 min)")
    ap.add_argument("--scenes", default=",".join(bench_scenes.SCENES),
                    help="comma-separated subset of " + ",".join(bench_scenes.SCENES))
    ap.add_argument("--skip-cycles", action="store_true")
    ap.add_argument("--skip-eevee", action="store_true")
    ap.add_argument("--skip-scaling", action="store_true")
    ap.add_argument("--objects", default="",
                    help="only issue 11's bench: a floor with these object counts, e.g. 1,4,16,64,256")
    ap.add_argument("--objects-res", type=int, default=256)
    ap.add_argument("--objects-spp", type=int, default=256)
    ap.add_argument("--skip-viewport", action="store_true")
    ap.add_argument("--viewport-only", action="store_true",
                    help="only the viewport frames (no references, other renderers or scaling)")
    args = ap.parse_args(argv)
    if args.objects:
        return object_count_bench([int(c) for c in args.objects.split(",")], args.objects_res,
                                  args.objects_spp, os.path.abspath(args.out))
    for s in args.scenes.split(","):
        if s.strip() and s.strip() not in bench_scenes.SCENES:
            ap.error(f"unknown scene {s!r}; choose from {', '.join(bench_scenes.SCENES)}")
    import addon_loader
    addon_loader.load(register=False)
    return Bench(args).run()


if __name__ == "__main__":
    sys.exit(main())
