"""Where Blender's Python `gpu` module differs between the releases Glossy Planes supports
(4.5 LTS to 5.3), in one place: the passes call these and never test versions themselves.

Differences handled here, each found by probing the running Blender, not its version number:
- Drawing into one layer of an array texture. From 5.0 a framebuffer attachment can be
  `{"texture": tex, "layer": i}`; 4.5's parser rejects that dict ("'GPUTexture' object
  cannot be interpreted as an integer"). There each layer is drawn into a 2D scratch
  texture, read back, and the array texture is uploaded once at the end: the same pixels,
  one round trip through the CPU per layer.
- Integer push constants. Under bpy 5.3.1 an INT push constant that the driver placed at
  uniform location 0 reads 0 in the shader (the lattice downsample's `g`: found by
  `make test-matrix`; 4.5 to 5.2 read it). No probe here: the shader specs avoid the case
  by passing such integers together as one IVEC4 (shaders.py, `downsample_lattice`).
"""
from __future__ import annotations

import contextlib

import gpu
import numpy as np

_probe = {}


def layer_attachments_work() -> bool:
    """Whether GPUFrameBuffer takes a {"texture", "layer"} attachment here (probed once)."""
    if "layers" not in _probe:
        tex = gpu.types.GPUTexture((1, 1), layers=1, format="RGBA16F")
        try:
            gpu.types.GPUFrameBuffer(color_slots={"texture": tex, "layer": 0})
            _probe["layers"] = True
        except TypeError:
            _probe["layers"] = False
    return _probe["layers"]


FORMAT = "RGBA16F"


class LayeredTarget:
    """An RGBA16F array texture of `layers` layers of width × height, drawn one layer at a
    time through `layer(i)`; `finish()` returns the texture. `allocate(size, layers, format)`
    makes the array and the scratch texture (layers 0); other GPU objects go to `keep` (the
    render's scope), so they are dropped with it."""

    def __init__(self, width: int, height: int, layers: int, keep, allocate, depth=None):
        self.size, self.layers, self.keep, self.depth = (width, height), layers, keep, depth
        self.direct = layer_attachments_work()
        if self.direct:
            self.texture = allocate(self.size, layers, FORMAT)
        else:
            self.texture = None
            self.scratch = allocate(self.size, 0, FORMAT)
            self.scratch_fb = keep(gpu.types.GPUFrameBuffer(depth_slot=depth, color_slots=self.scratch))
            self.pixels = np.zeros((layers, height, width, 4), np.float32)

    @contextlib.contextmanager
    def layer(self, index: int):
        """Bind a framebuffer that draws into layer `index`; yields it (for clear())."""
        if self.direct:
            fb = gpu.types.GPUFrameBuffer(depth_slot=self.depth,
                                          color_slots={"texture": self.texture, "layer": index})
        else:
            fb = self.scratch_fb
        with fb.bind():
            yield fb
            if not self.direct:
                w, h = self.size
                buf = fb.read_color(0, 0, w, h, 4, 0, "FLOAT")
                self.pixels[index] = np.ravel(np.asarray(buf), order="K").reshape(h, w, 4)

    def finish(self):
        if self.texture is None:
            data = gpu.types.Buffer("FLOAT", self.pixels.size, self.pixels.ravel())
            self.texture = self.keep(gpu.types.GPUTexture(self.size, layers=self.layers,
                                                          format=FORMAT, data=data))
        return self.texture
