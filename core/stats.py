"""What a render did, as the JSON stored in scene.glossy_planes.last_stats_json."""
from __future__ import annotations

import json
from typing import Dict

from .planning import Plan


def plan_stats(plan: Plan, timings: Dict[str, float], total: float, mode: str) -> dict:
    rays = max((len(r.rays.weights) for r in plan.reflectors), default=0)
    targets = []
    for t in plan.targets:
        entry = {"name": t.name, "skipped": t.skipped, "reason": t.reason,
                 "visible_reflector_triangles": t.visible_triangles}
        if not t.skipped:
            entry.update({
                "planes": t.slab_count,
                "textures": sum(1 for r in t.resolutions if r),
                "empty_slabs": t.empty_slabs,
                "resolutions": [int(r) for r in t.resolutions],
                "planes_capped": t.planes_capped,
                "texture_clamped": t.texture_clamped,
                "ray_spacing": float(t.spacing) if t.spacing != float("inf") else None,
                "rays": rays,
            })
        targets.append(entry)
    reflectors = [{"name": r.name, "rays": int(len(r.rays.weights)), "rays_capped": r.rays.capped,
                   "rays_dropped": r.rays.dropped, "half_angle": r.rays.half_angle,
                   "ray_spacing": r.rays.spacing,
                   **({"per_vertex_triangles": r.refined.triangle_count,
                       "per_vertex_levels": r.refine_levels,
                       "per_vertex_capped": r.refine_capped} if r.refined is not None else {})}
                  for r in plan.reflectors]
    layers = sum(1 for t in plan.active_targets for r in t.resolutions if r)
    return {"mode": mode, "psi": plan.psi, "targets": targets, "reflectors": reflectors,
            "sample_texture_layers": layers,
            "passes": {k: round(v, 6) for k, v in timings.items()}, "total_seconds": round(total, 6),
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
            lines.append(f"{t['name']}: {t['planes']} planes{cap}, {t['textures']} textures "
                         f"{'/'.join(map(str, res))}px{clamp}")
    for r in stats.get("reflectors", []):
        cap = " (ray cap)" if r["rays_capped"] else ""
        lines.append(f"{r['name']}: {r['rays']} rays{cap}")
    if stats.get("sample_textures_reused"):
        lines.append("sample textures: reused from the last render")
    for name, sec in stats.get("passes", {}).items():
        lines.append(f"{name}: {sec * 1000:.1f} ms")
    lines.append(f"total: {stats.get('total_seconds', 0.0) * 1000:.1f} ms")
    return lines
