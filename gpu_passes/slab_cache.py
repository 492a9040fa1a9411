"""Sample textures kept between renders, per render and per target.

A render whose every target is unchanged (same arrays, planes and texture sizes) reuses the
whole slab set. Otherwise the renderer draws a new set, but a target found unchanged in a
cached set has its layers copied from there on the GPU instead of drawn from its mesh: a
moved target redraws its own slabs only. Copying a layer is one full-layer quad; drawing it
is the target's triangles (cheaper only for a target of a few triangles).

The cache holds the last `ENTRIES` slab sets: the viewport alternates a draft and a final
frame, whose planes differ, and each must find its own set. Freed in renderer.free_caches().
"""
from __future__ import annotations

import hashlib
import json
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader

from ..core.planning import Plan, TargetPlan, Tile
from ..core.scene_arrays import SceneArrays
from . import shaders

ENTRIES = 2


def lighting_key(scene: SceneArrays) -> bytes:
    """What the lit model adds to every target's sample textures: the lights, and the
    geometry of every mesh (any of them may cast a shadow on the target). Empty when unlit."""
    if scene.lighting is None:
        return b""
    h = hashlib.blake2b(digest_size=16)
    h.update(json.dumps(scene.lighting.as_dict(), sort_keys=True).encode())
    if scene.lighting.ambient_map is not None:
        h.update(np.ascontiguousarray(scene.lighting.ambient_map, np.float64).tobytes())
    for mesh in scene.meshes:
        h.update(f"{mesh.digest('positions')}{mesh.name}\0{int(mesh.emits)}\0".encode())
    return h.digest()


def target_key(scene: SceneArrays, t: TargetPlan, lit: bytes = b"") -> str:
    """Everything one target's sample textures depend on: the geometry and appearance of
    each of its members (a group's slab stack holds several meshes), its planes and their
    resolutions, the reflector it was planned for, and `lit` (lighting_key). A part's
    neighbours (drawn at its border) count as its members do."""
    by_name = {m.name: m for m in scene.meshes}
    h = hashlib.blake2b(digest_size=16)
    h.update(lit)
    for name in t.members + ["\0neighbours"] + t.neighbours:
        mesh = by_name.get(name)
        if mesh is None:            # the separator
            h.update(name.encode())
            continue
        # lit, the normals shade the slabs too (smooth or flat shading)
        h.update(mesh.digest("positions", "colors", "uvs", "texture", *(("normals",) if lit else ()))
                 .encode() + name.encode() + b"\0")
    for a in (t.center, t.direction, t.axis_u, t.axis_v, t.offsets, np.asarray(t.resolutions), t.radius):
        h.update(np.ascontiguousarray(a).tobytes())
    # drawn in perspective from E' (a camera move changes it) or along R̄
    h.update(b"-" if t.eye is None else np.ascontiguousarray(t.eye, np.float64).tobytes())
    h.update((t.name + "\0" + t.reflector).encode())
    return h.hexdigest()


def target_keys(scene: SceneArrays, plan: Plan, lit: Optional[bytes] = None) -> List[str]:
    """Every active target's key; `lit` the scene's lighting_key where already computed."""
    lit = lighting_key(scene) if lit is None else lit
    return [target_key(scene, t, lit) for t in plan.active_targets]


def set_key(keys: List[str], use_mipmaps: bool) -> str:
    """The key of a whole slab set: its targets in order, and the mip setting."""
    h = hashlib.blake2b(digest_size=16)
    for k in keys:
        h.update(k.encode())
    h.update(repr(use_mipmaps).encode())
    return h.hexdigest()


@dataclass
class CachedSlabs:
    key: str
    atlas: object                          # what the reflection reads
    level0: object                         # the slab renders (the atlas itself without mips)
    layers: Dict[str, List[Tile]]          # target key → its slabs' tiles in level0, in slab order
    allocations: List[Tuple[object, object]] = field(default_factory=list)   # (pool key, array)


class SlabCache:
    """`on_drop(entry)` is called for every entry evicted or cleared (the renderer gives its
    textures back to the allocation pool)."""

    def __init__(self, entries: int = ENTRIES, on_drop=lambda entry: None):
        self.limit = entries
        self.on_drop = on_drop
        self.entries: "OrderedDict[str, CachedSlabs]" = OrderedDict()

    def get(self, key: str) -> Optional[CachedSlabs]:
        entry = self.entries.get(key)
        if entry is not None:
            self.entries.move_to_end(key)
        return entry

    def store(self, entry: CachedSlabs):
        self.entries[entry.key] = entry
        self.entries.move_to_end(entry.key)
        while len(self.entries) > self.limit:
            self.on_drop(self.entries.popitem(last=False)[1])

    def layers_of(self, tkey: str) -> Optional[Tuple[object, List[Tile]]]:
        """(level-0 texture, its slabs' tiles) of a target in the most recent set that holds it."""
        for entry in reversed(self.entries.values()):
            if tkey in entry.layers:
                return entry.level0, entry.layers[tkey]
        return None

    def clear(self):
        for entry in self.entries.values():
            self.on_drop(entry)
        self.entries.clear()


class LayerCopier:
    """Copies one slab's square of a cached level-0 texture into the bound layer, texel for
    texel (the mip shader's level-0 path is a texelFetch)."""

    def __init__(self, keep):
        self.shader = shaders.get("downsample")
        self.quad = keep(batch_for_shader(self.shader.gpu, "TRI_STRIP",
                                          {"pos": shaders.QUAD_STRIP}))

    def copy(self, src, tile, to, res: int):
        """The res² square of `tile` (planning.Tile) in `src` into the bound layer's square
        at `to` (the viewport must be that square)."""
        gpu.state.depth_test_set("NONE")
        gpu.state.depth_mask_set(False)
        self.shader.bind().set(src_size=float(res), layer=tile.layer,
                               region=(float(to.x - tile.x), float(to.y - tile.y), 1.0, 0.0), src=src)
        self.shader.draw(self.quad)
