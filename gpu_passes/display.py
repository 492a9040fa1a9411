"""The viewport's finished frame as a texture Blender draws through its display transform
(RenderEngine.bind_display_space_shader, then gpu_extras' textured quad). Never reads
bpy.data. One texture per viewport, replaced when the frame's size changes; counted, as the
renderer counts its offscreens, so the tests can assert that redraws leak nothing."""
from __future__ import annotations

from typing import Optional

import gpu
import numpy as np
from gpu_extras.presets import draw_texture_2d

_live = {"textures": 0}


def live_textures() -> int:
    return _live["textures"]


class DisplayImage:
    """A linear RGBA frame (row 0 = top) held on the GPU for redraws."""

    def __init__(self):
        self.texture: Optional[gpu.types.GPUTexture] = None
        self.size = (0, 0)

    def upload(self, rgba: np.ndarray):
        h, w = rgba.shape[:2]
        # GPU rows start at the bottom; premultiplied alpha, as the viewport blends it
        pixels = np.ascontiguousarray(rgba[::-1], np.float32).ravel()
        buf = gpu.types.Buffer("FLOAT", pixels.size, pixels)
        self.free()
        # RGBA32F, not 16F: the display transform gets the renderer's values unrounded
        self.texture = gpu.types.GPUTexture((w, h), format="RGBA32F", data=buf)
        _live["textures"] += 1
        self.size = (w, h)

    def draw(self, width: int, height: int):
        """A quad from pixel (0, 0) to (width, height) in the current pixel-space matrices."""
        if self.texture is not None:
            draw_texture_2d(self.texture, (0, 0), width, height)

    def free(self):
        if self.texture is not None:
            self.texture = None
            _live["textures"] -= 1
        self.size = (0, 0)
