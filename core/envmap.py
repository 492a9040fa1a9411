"""The one equirectangular convention of the project: world direction ↔ (u, v) of the world's
Environment Texture. Pure numpy; the GLSL of the same formula sits beside it (GLSL_ENVMAP_UV),
and the Mitsuba export derives its envmap `to_world` from `envmap_uv` itself.

Blender's ShaderNodeTexEnvironment, projection EQUIRECTANGULAR (Cycles'
`direction_to_equirectangular`, EEVEE's `node_tex_environment_equirectangular`):

    u = -atan2(d.y, d.x) / (2π) + 0.5
    v =  atan2(d.z, hypot(d.x, d.y)) / π + 0.5

with u = 0 the image's left edge and v = 0 its bottom row (row 0 of Blender's pixels).
Measured against Cycles 5.0.1 (tests/test_cycles_oracle.py does it again on every run):
looking along +X shows the image's centre u = 0.5, +Y shows u = 0.25, -Y u = 0.75, -X the
seam u = 0 ≡ 1, straight up v = 1: u grows clockwise seen from above (+X, then -Y).
"""
from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def envmap_uv(d: np.ndarray):
    """(…, 3) directions (any length > 0) → (u, v), u in (0, 1], v in [0, 1]."""
    d = np.asarray(d, dtype=np.float64)
    u = -np.arctan2(d[..., 1], d[..., 0]) / TWO_PI + 0.5
    v = np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1])) / np.pi + 0.5
    return u, v


def envmap_direction(u, v) -> np.ndarray:
    """The inverse of envmap_uv: (u, v) → (…, 3) unit directions."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    azimuth = -(u - 0.5) * TWO_PI          # atan2(d.y, d.x)
    elevation = (v - 0.5) * np.pi          # atan2(d.z, hypot(d.x, d.y))
    c = np.cos(elevation)
    return np.stack([c * np.cos(azimuth), c * np.sin(azimuth), np.sin(elevation)], axis=-1)


# The same formula for the shaders (PI is defined by the shader's preamble).
GLSL_ENVMAP_UV = """
vec2 envmap_uv(vec3 d)
{
  /* core/envmap.py: Blender's equirectangular Environment Texture */
  float u = -atan(d.y, d.x) / (2.0 * PI) + 0.5;
  float v = atan(d.z, length(d.xy)) / PI + 0.5;
  return vec2(u, v);
}
"""
