"""The lit model's lights on the GPU: the lights' uniform block and their shadow maps.

Every light that casts a shadow gets tiles of the shadow atlas (an R32F texture of square
tiles, shaders.SHADOW_MAP_SIZE² for a final frame, packed row by row in ceil(√tiles)
columns, a light's tiles consecutive from its first, LIGHTS POSITION.w): a sun one tile, an orthographic view along its direction fitted
to the meshes that can cast a shadow (core/lights.sun_casters); a spot one, a perspective
view of its cone (up to SPOT_VIEW_MAX_HALF_ANGLE); a point light, a wider spot or each of
an area light's samples (core/lights.light_samples) six, the faces of a cube around it. Each texel
holds the light-space distance of the nearest surface (along the sun's direction, or from the
light), which shaders.LIGHTING compares with the shading point's. Every mesh that can
shade something from a light casts into its tiles, the reflectors included; a plane with
the whole scene on its lit side (a floor under everything) does not (core/lights.
light_casters). An unlit scene gets an empty block and a 1 × 1 atlas, so the appearance
shader binds the same resources either way.

A sun's distances are measured from an anchor, the centre of the meshes' boxes, not from the
render's origin (the eye), so the atlas does not depend on the camera: `ShadowCache` keeps the
last atlases (a draft's and a final frame's) while the lights and every mesh's positions are
as they were, and a view change draws no shadow map (only the block's matrices, relative to
the new origin, are made anew).
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Optional

import gpu
import numpy as np

from ..core import lights as light_model
from ..core.scene_arrays import SceneArrays, box_distance
from . import layout, shaders, slab_cache

FAR = 1e30          # the atlas's clear value: nothing between the light and the point


@dataclass
class ShadowSet:
    block: object                 # GPUUniformBuf: shaders.LIGHTS_BLOCK
    atlas: object                 # GPUTexture R32F
    lit: bool                     # the scene uses the lit model
    reused: bool = False          # the atlas came from the ShadowCache
    soft: bool = False            # a shadowed light has a size: its penumbra is searched

    def variant(self, name: str) -> str:
        """The lit shader `name`, with the penumbra search where this scene needs it."""
        return name + shaders.SOFT_SUFFIX if self.soft else name


@dataclass
class CachedAtlas:
    key: bytes
    atlas: object
    allocations: list             # (pool key, texture): the atlas


class ShadowCache:
    """The last `entries` shadow atlases by key (the lights and all meshes' positions,
    slab_cache.lighting_key, and the tile size: the viewport's draft and final frames each
    keep theirs); `on_drop(entry)` when one is evicted or cleared (the renderer gives its
    textures back to the pool)."""

    def __init__(self, on_drop=lambda entry: None, entries: int = slab_cache.ENTRIES):
        self.entries: "OrderedDict[bytes, CachedAtlas]" = OrderedDict()
        self.limit = entries
        self.on_drop = on_drop

    def get(self, key: bytes) -> Optional[object]:
        entry = self.entries.get(key)
        if entry is None:
            return None
        self.entries.move_to_end(key)
        return entry.atlas

    def store(self, entry: CachedAtlas):
        self.entries[entry.key] = entry
        while len(self.entries) > self.limit:
            self.on_drop(self.entries.popitem(last=False)[1])

    def clear(self):
        for entry in self.entries.values():
            self.on_drop(entry)
        self.entries.clear()


def _look_at(forward: np.ndarray) -> np.ndarray:
    """3 × 3 world → light rotation looking along `forward` (rows: right, up, -forward)."""
    f = forward / np.linalg.norm(forward)
    helper = np.array([0.0, 0.0, 1.0]) if abs(f[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    r = np.cross(f, helper)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    return np.stack([r, u, -f])


def _view(rot: np.ndarray, eye: np.ndarray) -> np.ndarray:
    v = np.eye(4)
    v[:3, :3] = rot
    v[:3, 3] = -rot @ eye
    return v


def sun_matrix(direction: np.ndarray, corners: np.ndarray, tile: int = shaders.SHADOW_MAP_SIZE):
    """(view-projection, texel size) of an orthographic view along -direction (the way the
    light travels) holding the points `corners` (origin-relative: the casters' box corners)."""
    rot = _look_at(-direction)
    local = np.asarray(corners, np.float64) @ rot.T
    a, b = local.min(axis=0), local.max(axis=0)
    pad = 1e-3 * max(float(np.max(b - a)), 1e-6)
    a, b = a - pad, b + pad
    side = max(b[0] - a[0], b[1] - a[1])
    centre = 0.5 * (a + b)
    proj = np.eye(4)
    proj[0, 0] = proj[1, 1] = 2.0 / side
    proj[0, 3], proj[1, 3] = -2.0 * centre[0] / side, -2.0 * centre[1] / side
    # light-space z from -(b.z) (nearest the sun) to -(a.z), into clip depth -1..1
    near, far = -b[2], -a[2]
    proj[2, 2] = -2.0 / (far - near)
    proj[2, 3] = -(far + near) / (far - near)
    return proj @ _view(rot, np.zeros(3)), side / tile


def sun_corners(direction: np.ndarray, boxes, planes) -> np.ndarray:
    """(8K, 3) the box corners of the meshes a sun's map must hold (core/lights.sun_casters);
    all of them where none casts."""
    keep = light_model.sun_casters(direction, boxes, planes) or range(len(boxes))
    return light_model.corners_of([boxes[i] for i in keep]).reshape(-1, 3)


CUBE_AXES = np.array([(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)], float)


def _perspective(position: np.ndarray, lo: np.ndarray, hi: np.ndarray, tan_half: float) -> np.ndarray:
    """A square perspective projection from `position` of half-angle atan(tan_half),
    reaching the box [lo, hi]."""
    corners = light_model.box_corners(lo, hi)
    far = max(float(np.max(np.linalg.norm(corners - position, axis=1))) * 1.01, 1e-3)
    # standard depth: its resolution at distance d is about 6e-8 d² / near, 1e-3 keeps it to
    # a millimetre per metre of `far`; casters nearer the light than that are not seen
    near = max(far * 1e-3, 1e-6)
    proj = np.zeros((4, 4))
    proj[0, 0] = proj[1, 1] = 1.0 / tan_half
    proj[2, 2] = -(far + near) / (far - near)
    proj[2, 3] = -2.0 * far * near / (far - near)
    proj[3, 2] = -1.0
    return proj


def cube_matrices(position: np.ndarray, lo: np.ndarray, hi: np.ndarray, tile: int = shaders.SHADOW_MAP_SIZE):
    """(6 view-projections, texel size at unit distance) of 90° views along ±x, ±y, ±z (the
    order the shader picks a face in) from `position`, reaching the box [lo, hi]."""
    proj = _perspective(position, lo, hi, 1.0)      # tan(45°) = 1
    mats = [proj @ _view(_look_at(axis), position) for axis in CUBE_AXES]
    return mats, 2.0 / tile


# A spot whose cone is at most this wide (half angle, radians) gets one perspective view
# along its axis instead of a cube: a sixth of the draws, and its texels over the cone only.
SPOT_VIEW_MAX_HALF_ANGLE = math.radians(75.0)


def spot_matrix(position: np.ndarray, direction: np.ndarray, half_angle: float, lo, hi,
                tile: int = shaders.SHADOW_MAP_SIZE):
    """(view-projection, texel size at unit distance) of one square view along a spot's
    axis whose inscribed cone holds the spot's (of `half_angle`), reaching the box [lo, hi]."""
    # one texel more than the cone each side: the bilinear lookup reads its neighbour
    t = math.tan(half_angle) * (1.0 + 2.0 / tile)
    proj = _perspective(position, lo, hi, t)
    return proj @ _view(_look_at(np.asarray(direction, np.float64)), position), 2.0 * t / tile


def _light_views(light, pos, boxes, planes, lo, hi, tile: int = shaders.SHADOW_MAP_SIZE):
    """(face matrices, texel size) of one light: a sun's view fitted to its casters, a
    narrow spot's one view, a cube for the rest."""
    if light.kind == light_model.KIND_SUN:
        m, texel = sun_matrix(light.direction, sun_corners(light.direction, boxes, planes), tile)
        return [m], texel
    half = math.acos(min(max(light.spot_cos, -1.0), 1.0))
    if any(light.offset):
        # a soft spot's sample: the cone is the centre's, which reaches points up to
        # atan(offset / distance) further out as seen from here (none nearer than the box)
        near = float(box_distance(pos, lo, hi))
        half = half + math.atan2(math.hypot(*light.offset), near) if near > 0 else math.pi
    if light.kind == light_model.KIND_SPOT and half <= SPOT_VIEW_MAX_HALF_ANGLE:
        m, texel = spot_matrix(pos, light.direction, half, lo, hi, tile)
        return [m], texel
    return cube_matrices(pos, lo, hi, tile)


@dataclass
class LightTiles:
    """One light of the block as the shadow pass draws it."""
    light: object                 # core.lights.Light
    mats: list                    # its faces' view-projections, none where it casts no shadow
    ref: tuple                    # the shadow shader's light_ref (block_rows)
    first: int                    # its first tile in the atlas (the others follow)


def block_rows(scene: SceneArrays, origin: np.ndarray, boxes, planes=None,
               tile: int = shaders.SHADOW_MAP_SIZE):
    """(the uniform block's floats, [LightTiles] for each of the block's lights, atlas
    columns) for the scene's lights and tiles of `tile`², origin-relative:
    boxes[i] = (lo, hi) of each mesh, planes[i] = (point, normal) of those that are planes
    (None otherwise; all None where `planes` is not given). The reference is where the
    map's distances are measured from, as the shadow shader's light_ref: (light position, 1),
    or a sun's (anchor, 0), the boxes' centre, which does not move with the origin."""
    planes = planes if planes is not None else [None] * len(boxes)
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    lighting = scene.lighting
    # a soft point light's samples face the scene's centre
    focus = 0.5 * (lo + hi) + origin
    lights = light_model.gpu_lights(lighting.lights, focus) if lighting is not None else ()
    rows = layout.LIGHTS.rows(light_model.MAX_LIGHTS)
    faces = []
    L = layout.LIGHTS
    tiles = 0
    for i, light in enumerate(lights):
        shadow = bool(lighting.shadows and light.shadow)
        sun = light.kind == light_model.KIND_SUN
        pos = 0.5 * (lo + hi) if sun else np.asarray(light.position, np.float64) - origin
        mats, texel = _light_views(light, pos, boxes, planes, lo, hi, tile)
        L.set(rows, i, "HEAD", (light.kind, float(shadow), light.spot_cos, min(light.spot_smooth, 1e30)))
        L.set(rows, i, "COLOR", (*light.color, texel))
        L.set(rows, i, "POSITION", (*pos, tiles))
        L.set(rows, i, "DIRECTION", (*light.direction, len(mats)))
        L.set(rows, i, "HIGHLIGHT", (float(light.highlight), light.stratum, *light.offset))
        for f, m in enumerate(mats):
            for c in range(4):
                L.set(rows, i, f"FACE{f}_{c}", m[:, c])
        faces.append(LightTiles(light, mats if shadow else [],
                                (*(float(c) for c in pos), 0.0 if sun else 1.0), tiles))
        tiles += len(mats) if shadow else 0
    head = np.zeros(shaders.LIGHTS_BLOCK_HEAD_FLOATS, np.float32)
    head[0] = len(lights)
    if lighting is not None:
        head[1:4] = lighting.ambient
        if lighting.ambient_map is not None:
            head[5] = 1.0
            head[8:].reshape(-1, 4)[:, :3] = lighting.ambient_map.reshape(-1, 3)
    columns = max(math.ceil(math.sqrt(tiles)), 1)
    head[4] = tile
    head[6] = columns
    return np.concatenate([head, rows.ravel()]), faces, columns


def shadow_set(frame_scope, scene: SceneArrays, origin: np.ndarray, casters, float_buffer,
               cache: Optional[ShadowCache] = None, tile: int = shaders.SHADOW_MAP_SIZE,
               lit_key: Optional[bytes] = None) -> ShadowSet:
    """The lights' block and atlas of `tile`² tiles: the batches of `casters` (mesh name →
    batch) that can shade something from a light (core/lights.light_casters: not a floor
    with the whole scene on its lit side) drawn into that shadowed light's tiles, or the
    `cache`'s atlas where it holds this scene's (`lit_key`: slab_cache.lighting_key(scene),
    where already computed). `frame_scope` is the render's renderer._Scope (it owns what is
    made here, but for an atlas the cache keeps)."""
    if scene.lighting is None:
        block = frame_scope.keep(gpu.types.GPUUniformBuf(float_buffer(
            np.zeros(shaders.LIGHTS_BLOCK_HEAD_FLOATS + layout.LIGHTS.width * 4 * light_model.MAX_LIGHTS,
                     np.float32))))
        return ShadowSet(block, frame_scope.texture(1, 1, "R32F"), False)
    meshes = [m for m in scene.meshes if m.triangle_count]
    boxes = [(m.bounds()[0] - origin, m.bounds()[1] - origin) for m in meshes]
    planes = None
    if scene.lighting.shadows and any(lt.shadow for lt in scene.lighting.lights):
        planes = [_shifted(light_model.plane_of(m.positions), origin) for m in meshes]
    data, faces, columns = block_rows(scene, origin, boxes, planes, tile)
    block = frame_scope.keep(gpu.types.GPUUniformBuf(float_buffer(data)))
    size = int(tile)
    if not any(f.mats for f in faces):
        return ShadowSet(block, frame_scope.texture(1, 1, "R32F"), True)
    soft = any(f.mats and f.light.stratum > 0.0 for f in faces)
    key = (slab_cache.lighting_key(scene) if lit_key is None else lit_key) + str(size).encode()
    kept = cache.get(key) if cache is not None else None
    if kept is not None:
        return ShadowSet(block, kept, True, reused=True, soft=soft)
    tiles = sum(len(f.mats) for f in faces)
    width, height = size * columns, size * -(-tiles // columns)
    if cache is not None:
        akey, atlas = frame_scope.lasting(width, height, "R32F")
        cache.store(CachedAtlas(key, atlas, [(akey, atlas)]))
    else:
        atlas = frame_scope.texture(width, height, "R32F")
    # the depth buffer serves the drawing only: the render's, never the cache's
    depth = frame_scope.texture(width, height, "DEPTH_COMPONENT32F")
    fb = frame_scope.keep(gpu.types.GPUFrameBuffer(depth_slot=depth, color_slots=atlas))
    sh = shaders.get("shadow")
    with fb.bind():
        fb.clear(color=(FAR, FAR, FAR, 1.0), depth=1.0)
        gpu.state.depth_test_set("LESS_EQUAL")
        gpu.state.depth_mask_set(True)
        sh.bind()
        # every light's caster test reads the same corners (an area light has many samples)
        corners = light_model.caster_corners(boxes, planes)
        for lt in faces:
            drawn = _light_casters(lt, meshes, boxes, planes, casters, corners) if lt.mats else []
            for f, m in enumerate(lt.mats):
                k = lt.first + f
                gpu.state.viewport_set((k % columns) * size, (k // columns) * size, size, size)
                sh.set(view_proj=_as_matrix(m), light_ref=lt.ref,
                       light_dir=tuple(float(c) for c in lt.light.direction))
                for batch in drawn:
                    sh.draw(batch)
        gpu.state.depth_test_set("NONE")
        gpu.state.depth_mask_set(False)
    return ShadowSet(block, atlas, True, soft=soft)


def _light_casters(lt: LightTiles, meshes, boxes, planes, casters, corners=None) -> list:
    """The batches of `casters` (mesh name → batch) of the meshes that can shade something
    from this light (core/lights.light_casters): from its direction for a sun, from its
    origin-relative position (its light_ref) otherwise."""
    sun = lt.light.kind == light_model.KIND_SUN
    at = lt.light.direction if sun else np.asarray(lt.ref[:3])
    keep = light_model.light_casters(at, boxes, planes, directional=sun, corners=corners)
    return [casters[meshes[i].name] for i in keep if meshes[i].name in casters]


def _shifted(plane, origin):
    return None if plane is None else (plane[0] - origin, plane[1])


def _as_matrix(m: np.ndarray):
    import mathutils
    return mathutils.Matrix([list(row) for row in m])
