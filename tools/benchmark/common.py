"""Shared by the bench's modules: its configurations, timing, memory and summaries."""
from __future__ import annotations

import math
import os
import resource

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))   # tools/
BENCH_SCRIPT = os.path.join(HERE, "bench.py")      # what runs a worker (--worker SPEC)
ROOT = os.path.dirname(HERE)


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
        # the same scenes again at 1080p, against Mitsuba alone: time against pixels and
        # the equal-error ratio at the larger size (a 512-spp reference and a shorter sweep:
        # each Mitsuba run costs 7.9 times its 512² time)
        large=dict(res=[1920, 1080], scenes=["demo", "sphere", "floor_low"], presets=["default"],
                   mitsuba_spp=[1, 4, 16, 64, 128], reference_spp=512, noise_reference=False),
        worker_timeout=1500, slow=5.0),
    "quick": dict(
        res=64, presets=["draft", "default", "high", "multipass"],
        mitsuba_spp=[1, 16], reference_spp=64, noise_reference=False,
        cycles_spp=[4, 16], eevee_samples=1, split_workers=False,
        scaling_res=64, scaling_repeats=3,
        scaling={"resolution": [32, 64, 128], "triangles": [3, 6], "planes": [4, 8],
                 "rays": [8, 32]},
        large=dict(res=[96, 54], scenes=["demo"], presets=["default"], mitsuba_spp=[1, 4],
                   reference_spp=16, noise_reference=False),
        worker_timeout=300, slow=1.0),
    # tools/gpu_bench.sh on an NVIDIA card: 1080p, our presets against Mitsuba's fastest
    # variant (cuda_ad_rgb there), no other renderers, scaling or viewport
    "gpu": dict(
        res=[1920, 1080], presets=["draft", "low", "default", "high"],
        mitsuba_spp=[4, 16, 64, 256], reference_spp=1024, noise_reference=False,
        cycles_spp=[], eevee_samples=1, split_workers=True,
        scaling_res=512, scaling_repeats=3, scaling={},
        worker_timeout=400, slow=5.0),
}


def image_size(res):
    """(width, height) of a config's `res`: one side (a square) or [width, height]."""
    return (int(res), int(res)) if isinstance(res, (int, float)) else (int(res[0]), int(res[1]))


def size_label(res) -> str:
    w, h = image_size(res)
    return f"{w}²" if w == h else f"{w}×{h}"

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


_NOISE = ("Push constants have a minimum", "EGL Error", "Consider using UBO")
