"""The CPU↔GPU table layout, defined once.

Per-render data the shaders read is kept in tables of vec4 rows: the target and layer tables
in each reflector's uniform block (shaders.FRAME_BLOCK, read with TARGET(j, ...) and
LAYER(l, ...)), the ring pattern's rays in a small RGBA32F data texture. Each table below
names its texels; the renderer fills rows by these names and the GLSL reads them through the
matching #defines (`TARGET_CENTER`, ...), so the two sides cannot drift apart. All positions
are relative to the render's origin (the camera eye); offsets along R̄ are measured from the
target's centre c.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Tuple

import numpy as np


@dataclass(frozen=True)
class DataTable:
    prefix: str                  # GLSL define prefix
    texels: Tuple[str, ...]      # one name per texel of a row, in order
    doc: Tuple[str, ...]         # what each texel holds

    @property
    def width(self) -> int:
        return len(self.texels)

    def index(self, name: str) -> int:
        return self.texels.index(name)

    def rows(self, count: int) -> np.ndarray:
        return np.zeros((max(int(count), 0), self.width, 4), np.float32)

    def set(self, rows: np.ndarray, row: int, name: str, value):
        v = np.asarray(value, np.float32).ravel()
        rows[row, self.index(name), : v.size] = v

    def defines(self) -> Dict[str, str]:
        return {f"{self.prefix}_{n}": str(i) for i, n in enumerate(self.texels)}


# one row per target
#: A target's union rectangle is cut into SLAB_GRID × SLAB_GRID cells, four to a GRID row:
#: per cell the run [first, last) of its layer rows whose rectangles reach it, as first +
#: SLAB_GRID_BASE · last (exact in a float: rows are fewer than shaders.MAX_LAYERS), 0 for none.
#: A ray walks only the run of the cells its uv crosses (renderer._slab_grid, shaders.trace_view).
SLAB_GRID = 8
SLAB_GRID_BASE = 1024
TARGETS = DataTable("TARGET", ("HEAD", "CENTER", "AXIS_R", "AXIS_U", "AXIS_V", "UNION_RECT",
                               "BOX_LO", "BOX_HI") + tuple(f"GRID{k}" for k in range(SLAB_GRID ** 2 // 4)), (
    "(first layer, layer count, 1 / 2λ, 0)",
    "(c - origin, 0)",
    "(R̄, offset of the first plane)",
    "(u axis, offset of the last plane)",
    "(v axis, 0)",
    "uv rectangle (umin, vmin, umax, vmax) of everything the target's slabs hold",
    "(low corner of its box B - origin, how far outside B a lookup may read what its slabs "
    "hold: planning.read_reach)",
    "(high corner of B - origin, 0)",
) + tuple(f"cells {4 * k}..{4 * k + 3} of the slab grid (SLAB_GRID): their runs of layer rows"
          for k in range(SLAB_GRID ** 2 // 4)))

# one row per sample texture (slab), front to back within each target; several slabs may share
# an array layer (TILE)
LAYERS = DataTable("LAYER", ("RANGE", "RECT", "TILE"), (
    "(near offset, far offset, resolution in texels, offset where its rays are read: planning.SlabContents.depths)",
    "uv rectangle of the slab's content (one texel wider), so empty space costs no read",
    "(array layer, x, y of its square's corner in texels, 0): planning.pack_slabs",
))

# one row per sample ray of the ring pattern
RAYS = DataTable("RAY", ("DIR",), ("(offset direction in the lobe frame, k_i)",))

# one row per light (core/lights.py), positions relative to the origin; a light's shadow map
# is its tiles of the atlas, one per face (1 for a sun or a narrow spot, 6 for a cube), from
# its first on, row by row in the atlas's columns (gpu_passes/shadows.py)
SHADOW_FACES = 6
LIGHTS = DataTable("LIGHT", ("HEAD", "COLOR", "POSITION", "DIRECTION", "HIGHLIGHT")
                   + tuple(f"FACE{f}_{c}" for f in range(SHADOW_FACES) for c in range(4)), (
    "(kind, casts a shadow 0/1, cos of a spot's half angle, spot smoothness)",
    "(colour, a shadow-map texel's world size: at unit distance for point and spot lights)",
    "(position - origin, or a sun's anchor, shadows.block_rows; its first tile in the atlas)",
    "(unit direction: towards the sun, or the way a spot shines; face count)",
    "(1 where reflectors show the light in their lobe, else 0; the radius of its stratum as a "
    "sample of a light with a size, core/lights.Light.stratum, which blurs its shadow; a spot "
    "sample's offset from the spot's centre in core/lights._frame of its axis, Light.offset)",
) + tuple(f"column {c} of face {f}'s light view-projection" for f in range(SHADOW_FACES)
          for c in range(4)))

TABLES = (TARGETS, LAYERS, RAYS, LIGHTS)


def defines() -> Dict[str, str]:
    out: Dict[str, str] = {}
    for t in TABLES:
        out.update(t.defines())
    return out
