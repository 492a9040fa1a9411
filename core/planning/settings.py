"""The user's quality parameters, as the planner reads them (the scene properties and the
presets fill them). A bare Settings() is the default preset, what a new scene renders."""
from __future__ import annotations

from dataclasses import dataclass

from ..presets import DEFAULT


EPS = 1e-12


@dataclass
class Settings:
    d_pix: float = DEFAULT.d_pix  # plane spacing, in image pixels (eq. 1-3)
    psi: float = 0.0              # angular footprint of one ray, radians; 0 = one pixel (DEFAULT's)
    phi: float = 0.0              # full lobe spread, radians; 0 = from shine and lobe_cutoff
    lobe_cutoff: float = 0.01     # lobe value, relative to its peak, where the lobe ends
    max_planes: int = DEFAULT.max_planes
    max_rays: int = DEFAULT.max_rays
    per_vertex: bool = DEFAULT.per_vertex   # the paper's per-vertex texture coordinates (multi-pass)
    max_texture_size: int = 16384  # the GPU's limit; the glue passes the real one
    texture_budget_mb: float = 1024.0  # all sample textures of one render together (docs/tuning.md)
    # Look sample textures up at the level of each ray's footprint. Off by default: with LOBE
    # sampling it costs more reads for no lower error (docs/tuning.md); RINGS needs it.
    use_mipmaps: bool = False
    sampling: str = "LOBE"        # "LOBE": rays drawn from the Phong pdf, equal weights, each read
                                  # at the mip level of its solid angle; "RINGS": the ring pattern
    rotate_pattern: bool = True   # LOBE: rotate and shift the pattern per pixel (noise, not rings)
    # LOBE with mip-mapped lookups: footprint = this × √Ω_s × distance, Ω_s = 1/(N·pdf); below
    # Křivánek and Colbert's 1 as the resolve already spreads each pixel's rays (docs/tuning.md).
    lobe_footprint: float = 0.125
    resolve: bool = True          # LOBE, rotated: edge-aware 5×5 average of the reflection
    max_target_groups: int = 8    # slab stacks one reflector pass takes; the glue passes the shader's
    # §4.1's reflector samples: splitting stops past this many triangles (the viewport's draft
    # takes fewer, core.viewport.DRAFT_SAMPLE_TRIANGLES)
    sample_triangles: int = 4096
