"""Quality presets: the sweep the comparison and the benchmark run, from draft to high.

ψ is given in image pixels (multiples of the default one-pixel footprint), d_pix in pixels;
supersample k composites the direct view with at least k×k samples per pixel, on the rotated
lattice of core/antialias.py (reflections stay at one).
The ray counts are for lobe sampling (the scene's default); the paper's per-vertex mode uses
the ring pattern. The lobe's rays form a Fibonacci lattice, at its best where the count is a
Fibonacci number. Why each value: docs/tuning.md (PRESETS).
"""
from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Dict, List, NamedTuple

if TYPE_CHECKING:       # planning's Settings take their defaults from DEFAULT below
    from .planning import Settings

class Preset(NamedTuple):
    d_pix: float          # plane spacing, image pixels
    psi_pixels: float     # ray footprint, image pixels
    max_rays: int
    max_planes: int
    mode: str
    per_vertex: bool
    supersample: int      # antialiasing: at least supersample² samples per pixel


PRESETS: Dict[str, Preset] = {
    "draft":   Preset(16.0, 4.0, 5, 8, "FUSED", False, 2),
    "low":     Preset(8.0, 2.0, 8, 16, "FUSED", False, 2),
    "default": Preset(8.0, 1.0, 20, 32, "FUSED", False, 3),
    "high":    Preset(2.0, 0.5, 32, 64, "FUSED", False, 4),
    "multipass": Preset(8.0, 1.0, 20, 32, "MULTIPASS", False, 3),
    "paper_per_vertex": Preset(4.0, 1.0, 64, 32, "MULTIPASS", True, 3),
}
# What a new scene starts with (properties.py): the default preset.
DEFAULT = PRESETS["default"]
SWEEP = ["draft", "low", "default", "high"]
EXTRA = ["multipass", "paper_per_vertex"]


def preset(name: str, base: "Settings", pixel_angle: float):
    """(Settings, mode, supersample) for a preset, on top of `base` (lobe cutoff and caps
    the user set stay)."""
    d_pix, psi_px, rays, planes, mode, per_vertex, ss = PRESETS[name]
    s = replace(base, d_pix=d_pix, psi=psi_px * pixel_angle, max_rays=rays, max_planes=planes,
                per_vertex=per_vertex)
    return s, mode, ss


def names(include_extra=True) -> List[str]:
    return SWEEP + (EXTRA if include_extra else [])


def method_for(name: str) -> str:
    """Report method of a preset: the fused sweep is one curve, each other mode its own."""
    return "glossy_planes" if name in SWEEP else f"glossy_planes_{name}"
