"""Error against run time: score timed renders against a reference and write the report.

Renderers come in as callables, so this module needs neither bpy nor mitsuba:
    fast(name) -> (image, stats)      one Glossy Planes render at a preset
    mitsuba(spp, seed) -> image       one Mitsuba render
Timing (`timed`, shared with tools/bench.py and the ablations) is warm wall clock: one
untimed call first (shader compilation, JIT), then the median of `repeats` timed calls.
"""
from __future__ import annotations

import math
import os
import re
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np

from . import image_io, metrics
from .presets import method_for
from .report import Run, write_report


@dataclass
class Timing:
    """One method's timing: warm wall clock, the median of the timed runs."""
    result: Any                     # what the median run returned
    seconds: float                  # its time
    runs: List[float]               # every timed run's seconds
    warm_up: Optional[float]        # the untimed first call's seconds (None if skipped)


def timed(fn: Callable, warm_up: bool = True, slow: float = math.inf, repeats: int = 3) -> Timing:
    """The one timing protocol of compare, bench and the ablations: one untimed call (unless
    the caller warmed the method up already: shader compilation, JIT), then `repeats` timed
    calls, or one where the first takes more than `slow` seconds; the median run counts."""
    t_warm = None
    if warm_up:
        t0 = time.perf_counter()
        fn()
        t_warm = time.perf_counter() - t0
    times, results = [], []
    for k in range(max(int(repeats), 1)):
        if k == 1 and times[0] > slow:
            break
        t0 = time.perf_counter()
        results.append(fn())
        times.append(time.perf_counter() - t0)
    mid = sorted(range(len(times)), key=lambda i: times[i])[len(times) // 2]
    return Timing(results[mid], times[mid], times, t_warm)


def read_columns(reads: Optional[dict]) -> Dict[str, float]:
    """The stats' slab reads per reflector pixel as flat report columns (none where the
    mode does not count them)."""
    if not reads:
        return {}
    return {"reads_mean": round(reads["mean"], 1), "reads_p99": round(reads["p99"], 1)}


def _file_label(method: str, setting: str) -> str:
    label = method if method.endswith(setting) else f"{method}_{setting}"
    return re.sub(r"[^A-Za-z0-9_.=-]+", "_", label)


def score(method: str, setting: str, seconds: float, image: np.ndarray, reference: np.ndarray,
          directory: str, mask: Optional[np.ndarray] = None, **extra) -> Run:
    """Metrics of one image against the reference; writes its PNG and FLIP error map."""
    rgb = np.asarray(image, np.float32)[..., :3]
    m = metrics.all_metrics(rgb, reference, mask=mask, return_maps=True)
    flip_map = m.pop("flip_map")
    m.pop("ssim_map")
    label = _file_label(method, setting)
    os.makedirs(os.path.join(directory, "images"), exist_ok=True)
    image_io.write_png(os.path.join(directory, "images", label + ".png"), rgb)
    image_io.write_error_map_png(os.path.join(directory, "images", label + "_flip.png"), flip_map)
    return Run.from_metrics(method, setting, seconds, m, image=f"images/{label}.png",
                            error_map=f"images/{label}_flip.png", **extra)


def reference_noise(ref_a: np.ndarray, ref_b: np.ndarray) -> Dict[str, float]:
    """The reference's own noise: its error against a second reference of another seed."""
    m = metrics.all_metrics(ref_b, ref_a)
    return {k: m[k] for k in ("rmse", "relmse", "psnr", "flip")}


def run(directory: str, reference: np.ndarray, fast: Callable, presets: Sequence[str],
        mitsuba: Optional[Callable], spp_sweep: Sequence[int], meta: dict,
        mask: Optional[np.ndarray] = None, repeats: int = 3, progress=None) -> Dict[str, str]:
    """Time and score every preset and every spp, write images, strip and report. A render
    or image step that fails stops the sweep, but what was measured is still written
    (report.ReportIncomplete names the failed step)."""
    runs: List[Run] = []
    failures: List[str] = []
    steps = len(presets) + len(spp_sweep)
    shown = {}
    # (progress label, key of its image in the strip, the timed and scored run)
    jobs = [(f"glossy_planes {n}", n, lambda n=n: _time_preset(n, fast, reference, directory, mask, repeats))
            for n in presets]
    if mitsuba is not None:
        jobs += [(f"mitsuba spp={spp}", f"mitsuba spp={spp}",
                  lambda spp=spp: _time_mitsuba(spp, mitsuba, reference, directory, mask, repeats))
                 for spp in spp_sweep]
    for done, (label, key, job) in enumerate(jobs, 1):
        try:
            run_, image = job()
        except Exception as exc:  # noqa: BLE001 - keep what was measured so far
            failures.append(f"{label} ({type(exc).__name__}: {exc})")
            break
        runs.append(run_)
        shown.setdefault(key, image)
        if progress:
            progress(f"{label}: {run_.seconds * 1000:.0f} ms", done / steps)
    try:
        meta = dict(meta, **_write_strip(directory, reference, runs, shown))
    except Exception as exc:  # noqa: BLE001 - Pillow missing or broken
        failures.append(f"side-by-side images ({type(exc).__name__}: {exc})")
    return write_report(directory, runs, meta, failures)


def _time_preset(name, fast, reference, directory, mask, repeats):
    t = timed(lambda: fast(name), repeats=repeats)
    (image, stats), seconds = t.result, t.seconds
    return score(method_for(name), name, seconds, image, reference, directory, mask,
                 passes_seconds=stats.get("total_seconds"),
                 **read_columns(stats.get("reads_per_pixel"))), image


def _time_mitsuba(spp, mitsuba, reference, directory, mask, repeats):
    t = timed(lambda: mitsuba(spp, 7), repeats=1 if spp > 64 else repeats)
    image, seconds = t.result, t.seconds
    return score("mitsuba", f"spp={spp}", seconds, image, reference, directory, mask), image


def _write_strip(directory, reference, runs, shown) -> dict:
    """images/reference.png and side_by_side.png (reference, our default, Mitsuba's largest
    spp, the default's FLIP map); returns the meta keys naming them."""
    image_io.write_png(os.path.join(directory, "images", "reference.png"), reference)
    pick = [n for n in ("default",) if n in shown] + [k for k in shown if k.startswith("mitsuba")][-1:]
    strip = [reference] + [shown[k] for k in pick]
    best = next((r for r in runs if r.setting == "default"), None)
    labels = ["Mitsuba reference"] + [f"Glossy Planes {k}" if not k.startswith("mitsuba") else k
                                      for k in pick]
    if best is not None:
        strip.append(image_io.read_png_linear(os.path.join(directory, best.extra["error_map"]))[..., :3])
        labels.append("FLIP error (default)")
    image_io.side_by_side_png(os.path.join(directory, "side_by_side.png"), strip, labels)
    return {"side_by_side": "side_by_side.png", "reference_image": "images/reference.png"}
