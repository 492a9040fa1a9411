"""The parent process: one worker per method and scene, scored against the reference."""
from __future__ import annotations

import json
import re
import os
import shutil
import subprocess
import sys
import time

from . import common
from .common import BENCH_SCRIPT, CONFIGS, ROOT, SCALING_X, _NOISE, fit_exponent
from .report import BenchReport

DOCS_HEADER = """<!-- Written by `make bench` (tools/bench.py --docs); do not edit by hand. The run's
images and per-scene reports are under {out}/. Measurements made by hand, with their
dates, are in docs/measurements.md. -->

"""


class Bench(BenchReport):
    def __init__(self, args):
        self.args = args
        self.cfg = dict(CONFIGS[args.config])
        if getattr(args, "res", None):
            self.cfg["res"] = list(args.res)
        common.SLOW = self.cfg["slow"]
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
        proc = subprocess.Popen([sys.executable, BENCH_SCRIPT, "--worker", spec_path],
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

    def scene_workers(self, name, cfg=None, label=None, others=True):
        """The workers of one scene: the reference, our presets, Mitsuba's sweep and (with
        `others`) Cycles and EEVEE. `cfg` overrides the bench's configuration (the large
        size's); `label` names the scene's folders and workers (default: its name)."""
        cfg = self.cfg if cfg is None else cfg
        res, label = cfg["res"], label or name
        raw = os.path.join(self.raw, label)
        os.makedirs(raw, exist_ok=True)
        common = {"scene": name, "res": res, "raw": raw}
        scene_dir = os.path.join(self.out, label, "mitsuba_scene")
        cache = os.path.join(self.out, "cache")
        results = []
        mits = dict(common, kind="mitsuba", scene_dir=scene_dir, cache=cache,
                    reference_spp=cfg["reference_spp"], noise_reference=cfg["noise_reference"])
        if cfg["split_workers"]:
            ref = self.run_worker(f"{label} reference", dict(mits, reference=True))
        else:
            ref = None
        groups = ([[p] for p in cfg["presets"]] if cfg["split_workers"] else [cfg["presets"]])
        # the default preset first: it writes the reflector mask
        groups.sort(key=lambda g: "default" not in g)
        for g in groups:
            results.append(self.run_worker(f"{label} ours {'+'.join(g)}",
                                           dict(common, kind="ours", presets=g)))
        if cfg["split_workers"]:
            results.append(self.run_worker(f"{label} mitsuba", dict(mits, sweep=cfg["mitsuba_spp"])))
        else:
            ref = self.run_worker(f"{label} mitsuba", dict(mits, reference=True,
                                                          sweep=cfg["mitsuba_spp"]))
            results.append(ref)
        # Cycles and EEVEE see targets converted to Emission: the unlit model only
        from bench_scenes import LIT_SCENES
        lit = name in LIT_SCENES or not others
        if not self.args.skip_cycles and not lit:
            results.append(self.run_worker(f"{name} cycles", dict(common, kind="cycles",
                                                                  spp=cfg["cycles_spp"])))
        if not self.args.skip_eevee and not lit:
            modes = [[True], [False]] if cfg["split_workers"] else [[True, False]]
            for m in modes:
                results.append(self.run_worker(
                    f"{name} eevee {'+'.join('rt_on' if x else 'rt_off' for x in m)}",
                    dict(common, kind="eevee", raytracing=m, samples=cfg["eevee_samples"])))
        return (ref or {}).get("reference"), [r for r in results if r]

    def score_scene(self, name, reference, results):
        """Score every run of one scene (or of its large-size `label`, its folder's name)
        against the reference; write its report and side-by-side strip."""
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
                      f"timed run where a run takes over {common.SLOW:g} s (column repeats); Cycles: one "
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

    def large_size(self, large, scenes):
        """The configuration's `large` scenes again at its larger size, against Mitsuba
        alone, each in OUT/<scene>_<W>x<H>/: a summary per scene, as for the main size."""
        cfg = dict(self.cfg, **{k: v for k, v in large.items() if k != "scenes"}, split_workers=True)
        w, h = common.image_size(cfg["res"])
        out = {}
        for name in (s for s in large["scenes"] if s in scenes):
            label = f"{name}_{w}x{h}"
            self.log(f"=== scene {name} at {w}x{h}")
            reference, results = self.scene_workers(name, cfg, label, others=False)
            if reference is None:
                self.failures.append({"worker": f"{label} scoring", "why": "no reference image",
                                      "output_tail": []})
                continue
            runs, raws, meta, paths = self.score_scene(label, reference, results)
            out[name] = self.summarise_scene(label, runs, raws, meta)
            self.log(f"{label}: report {paths['md']}")
        return out

    def viewport(self, scenes):
        out = {}
        for name in scenes:
            res = self.run_worker(f"viewport {name}", {"kind": "viewport", "scene": name,
                                                       "res": self.cfg["res"]})
            if res:
                out[name] = res["runs"]
        return out

    def run(self):
        import platform
        os.makedirs(self.out, exist_ok=True)
        load_start = os.getloadavg()[0]
        scenes = [s.strip() for s in self.args.scenes.split(",") if s.strip()]
        doc = {"scenes": {}, "scaling": {}, "failures": self.failures, "warnings": self.warnings}
        gpu, blender, variant = None, None, None
        mode = self.args.config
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
        large = self.cfg.get("large")
        if large and not self.args.skip_large and not self.args.viewport_only:
            doc["large"] = self.large_size(large, scenes)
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
            "resolution": self.cfg["res"], "config": self.cfg, "slow_threshold_s": common.SLOW,
            "timing": f"warm wall clock; one untimed run then median of 3 timed runs, or 1 timed "
                      f"run where a run takes over {common.SLOW:g} s (column repeats)",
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
        if getattr(self.args, "docs", ""):
            # the repository's copy, images linked relative to docs/ (make bench)
            docs = os.path.abspath(self.args.docs)
            rel = os.path.relpath(self.out, os.path.dirname(docs))
            with open(docs, "w") as f:
                f.write(DOCS_HEADER.format(out=rel)
                        + re.sub(r"\]\((?!https?:)([^)]+)\)", lambda m: f"]({rel}/{m.group(1)})", md))
        print()
        print(md)
        shutil.rmtree(self.raw, ignore_errors=True)
        self.log(f"done in {total:.1f} s: {os.path.join(self.out, 'bench.md')}")
        return 1 if self.failures else 0
