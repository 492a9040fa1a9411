"""What a render did, as the JSON stored in scene.glossy_planes.last_stats_json."""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from typing import Dict, Optional

import numpy as np

from .lights import AREA_SAMPLES_PER_SIDE, MAX_LIGHTS
from .planning import Plan, sample_texture_megabytes, slab_packing, slab_resolutions


@dataclass
class ReadCount:
    """Sample-texture (slab) reads per reflector pixel: the device-independent cost of the
    reflection. Bilinear reads; a mip-mapped lookup is two."""
    mean: float
    p99: float
    max: float
    pixels: Optional[int]         # reflector pixels counted (None: the same on every pixel)
    steps_mean: Optional[float] = None   # slab-loop iterations per pixel (read or not)
    # slab stacks within reach of a pixel's lobe, which its rays test (shaders.lobe_targets)
    targets_mean: Optional[float] = None

    @classmethod
    def from_counts(cls, counts: np.ndarray, steps: Optional[np.ndarray] = None,
                    targets: Optional[np.ndarray] = None) -> "ReadCount":
        c = np.asarray(counts, np.float64).ravel()

        def mean(a):
            return None if a is None else (float(np.mean(a)) if c.size else 0.0)
        if c.size == 0:
            return cls(0.0, 0.0, 0.0, 0, mean(steps), mean(targets))
        return cls(float(c.mean()), float(np.percentile(c, 99)), float(c.max()), int(c.size),
                   mean(steps), mean(targets))

    @classmethod
    def uniform(cls, reads: float) -> "ReadCount":
        return cls(float(reads), float(reads), float(reads), None, float(reads))


def plan_stats(plan: Plan, timings: Dict[str, float], total: float, mode: str,
               reads: Optional[ReadCount] = None) -> dict:
    rays = max((r.ray_count for r in plan.reflectors), default=0)
    rays_of = {r.name: int(r.ray_count) for r in plan.reflectors}
    targets = []
    for t in plan.targets:
        entry = {"name": t.name, "skipped": t.skipped, "reason": t.reason,
                 "visible_reflector_triangles": t.visible_triangles, "reflector": t.reflector}
        if t.members != [t.name]:
            entry["members"] = list(t.members)      # the objects sharing this slab stack
        if not t.skipped:
            entry.update({
                "planes": t.slab_count,
                "textures": sum(1 for r in t.resolutions if r),
                "empty_slabs": t.empty_slabs,
                "resolutions": [int(r) for r in t.resolutions],
                "planes_capped": t.planes_capped,
                "texture_clamped": t.texture_clamped,
                "given_up": list(t.given_up),       # what the texture budget took
                "ray_spacing": float(t.spacing) if t.spacing != float("inf") else None,
                "rays": rays_of.get(t.reflector, rays),
                # where its slabs were drawn from (planning/projection.py): the eye's image
                # in the mirror (a plane's E', a curved mirror's apex) or along R̄
                "slab_view": "mirrored eye" if t.eye is not None else "along R̄",
            })
        targets.append(entry)
    reflectors = [{"name": r.name, "rays": int(r.ray_count),
                   "sampling": "LOBE" if r.lobe is not None else "RINGS",
                   "rays_capped": r.lobe.wanted > r.lobe.count if r.lobe is not None else r.rays.capped,
                   "rays_dropped": 0 if r.lobe is not None else r.rays.dropped,
                   "half_angle": r.rays.half_angle,
                   "ray_spacing": r.rays.spacing,
                   **({"per_vertex_triangles": r.refined.triangle_count,
                       "per_vertex_levels": r.refine_levels,
                       "per_vertex_capped": r.refine_capped} if r.refined is not None else {})}
                  for r in plan.reflectors]
    layers = sum(1 for t in plan.active_targets for r in t.resolutions if r)
    return {"mode": mode, "psi": plan.psi, "targets": targets, "reflectors": reflectors,
            "sample_texture_layers": layers,
            # the texture array they are packed into
            "sample_texture_array_layers": slab_packing(slab_resolutions(plan.targets),
                                                        plan.settings.use_mipmaps).layers,
            "sample_texture_megabytes": round(sample_texture_megabytes(plan.targets, plan.settings.use_mipmaps), 3),
            "passes": {k: round(v, 6) for k, v in timings.items()}, "total_seconds": round(total, 6),
            # None where the mode does not count them (multi-pass per-fragment)
            "reads_per_pixel": None if reads is None else asdict(reads),
            "notes": list(plan.notes)}


def to_json(stats: dict) -> str:
    return json.dumps(stats, sort_keys=True)


def summary_lines(stats: dict):
    """Short human lines for the panel and the command line."""
    lines = []
    for t in stats.get("targets", []):
        if t["skipped"]:
            lines.append(f"{t['name']}: skipped, {t['reason']}")
        else:
            res = sorted({r for r in t["resolutions"] if r}, reverse=True)
            cap = " (plane cap)" if t["planes_capped"] else ""
            clamp = " (clamped)" if t["texture_clamped"] else ""
            budget = f" (budget: {', '.join(t['given_up'])})" if t.get("given_up") else ""
            view = " from the mirrored eye" if t.get("slab_view") == "mirrored eye" else ""
            lines.append(f"{t['name']}: {t['planes']} planes{cap}{view}, {t['textures']} textures "
                         f"{'/'.join(map(str, res))}px{clamp}{budget}")
    for r in stats.get("reflectors", []):
        cap = " (ray cap)" if r["rays_capped"] else ""
        lines.append(f"{r['name']}: {r['rays']} rays{cap}")
    reads = stats.get("reads_per_pixel")
    if reads:
        lines.append(f"slab reads per reflector pixel: mean {reads['mean']:.0f}, "
                     f"p99 {reads['p99']:.0f}")
    if stats.get("antialias_samples"):
        lines.append(f"antialiasing: {stats['antialias_samples']} samples per pixel")
    light = stats.get("lighting")
    if light:
        names = ", ".join(light["lights"]) or "none"
        lines.append(f"lights: {names}{'' if light['shadows'] else ' (no shadows)'}")
        if light["left_out"]:
            lines.append(f"lights left out (over the shaders' {MAX_LIGHTS} slots, an area light taking "
                         f"{AREA_SAMPLES_PER_SIDE ** 2}, or not finite): {', '.join(light['left_out'])}")
        if light.get("spread_ignored"):
            lines.append("area lights shining over the whole half space, their Spread ignored "
                         f"(as in the Mitsuba export): {', '.join(light['spread_ignored'])}")
        if light.get("hard_shadows"):
            lines.append(f"hard shadows (no slots left for their {AREA_SAMPLES_PER_SIDE ** 2} "
                         f"samples): {', '.join(light['hard_shadows'])}")
    if stats.get("unlit_lights"):
        lines.append(f"unlit: no light the lit model takes; left out: {', '.join(stats['unlit_lights'])}")
    if stats.get("sample_textures_reused"):
        lines.append("sample textures: reused from the last render")
    for name, sec in stats.get("passes", {}).items():
        lines.append(f"{name}: {sec * 1000:.1f} ms")
    lines.append(f"total: {stats.get('total_seconds', 0.0) * 1000:.1f} ms")
    return lines


def skipped_targets(stats: dict) -> list:
    """[(name, reason)] of the targets no reflector drew: a target is planned once per
    reflector, and is skipped only when every one of those plans skipped it. Reflectors,
    which stand in each other's plans as black occluders, are not targets."""
    reflectors = {r["name"] for r in stats.get("reflectors", [])}
    plans: dict = {}
    for t in stats.get("targets", []):
        if t["name"] not in reflectors:
            plans.setdefault(t["name"], []).append(t)
    return [(name, ts[0].get("reason") or "skipped") for name, ts in plans.items()
            if all(t["skipped"] for t in ts)]

