"""Turns a Plan and the scene arrays into an image with Blender's gpu module.

`render()` runs these passes in order, each on one typed `Frame`:
  sample_textures  one orthographic slab render per non-empty slab, into one texture array
  mip_pyramid      every slab's mip chain, laid out by hand in one atlas
  reflection       fused: one fragment pass over the reflector that loops over rays and slabs;
                   multi-pass: one reflect texture per sample ray, then its k-weighted blend
                   with the environment into an accumulator (the paper's structure); with
                   per_vertex, texture coordinates come from the vertices as in the paper.
                   Both leave the reflected radiance untinted (fused: every reflector in
                   one texture; multi-pass: one accumulator per reflector)
  resolve          the edge-aware average of a per-pixel rotated ray pattern
  composite        through the antialiasing lattice (core/antialias.py): background (only
                   with a world), targets and other meshes, reflectors (their tint is
                   applied here, in every mode); averaged to the output size on the GPU
  mask             the visible reflector pixels, when asked (from the composite's samples)

Never reads bpy.data. A render's offscreens and textures go back to the allocation pool
(pool.py) in `finally`, its framebuffers and batches are dropped; only compiled shaders,
sample textures (slab_cache.py) and the pool outlive it.
"""
from __future__ import annotations

import atexit
import contextlib
import math
import time
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import gpu
import mathutils
import numpy as np
from gpu_extras.batch import batch_for_shader

from ..core import antialias, camera as cam_math
from ..core.stats import ReadCount
from ..core import planning
from ..core.planning import Plan
from ..core.scene_arrays import ROLE_REFLECTOR, MeshArrays, SceneArrays
from . import compat, layout, pool, shaders, shadows, slab_cache

MODES = ("FUSED", "MULTIPASS")


class RenderError(RuntimeError):
    """A render that cannot run on this GPU; the message is for the user."""


def _matrix(m: np.ndarray) -> mathutils.Matrix:
    return mathutils.Matrix(m.tolist())


def _float_buffer(a: np.ndarray):
    a = np.ascontiguousarray(a, dtype=np.float32).ravel()
    return gpu.types.Buffer("FLOAT", a.size, a)


def _data_texture(rows: np.ndarray):
    """(rows, width, 4) float32 → RGBA32F texture read with texelFetch(ivec2(x, row))."""
    rows = np.asarray(rows, np.float32)
    if rows.size == 0:
        rows = np.zeros((1, 1, 4), np.float32)
    h, w = rows.shape[:2]
    return gpu.types.GPUTexture((w, h), format="RGBA32F", data=_float_buffer(rows))


def _image_texture(img: np.ndarray):
    h, w = img.shape[:2]
    limit = gpu.capabilities.max_texture_size_get()
    if max(h, w) > limit:
        raise RenderError(f"an image of {w}×{h} exceeds this GPU's maximum texture size {limit}")
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., : img.shape[2]] = np.nan_to_num(img[..., :4], nan=0.0, posinf=0.0, neginf=0.0)
    return gpu.types.GPUTexture((w, h), format="RGBA32F", data=_float_buffer(rgba))


def wrapped_texture(img: np.ndarray, rows: bool = True):
    """The image with its last column copied before the first and its first after the last
    (and likewise its rows, with `rows`): the GPU's bilinear filter clamps at a texture's
    edges, and this border makes it wrap instead, as Blender's REPEAT extension and an
    equirectangular map's seam u = 0 ≡ 1 do. The shaders read inside the border."""
    img = np.asarray(img, np.float32)
    img = np.concatenate([img[:, -1:], img, img[:, :1]], axis=1)
    if rows:
        img = np.concatenate([img[-1:], img, img[:1]], axis=0)
    return _image_texture(img)


def envmap_texture(env: np.ndarray):
    """Wraps in u only: v clamps at the poles (shaders.WORLD)."""
    return wrapped_texture(env, rows=False)


def read_rgba(fb, width: int, height: int, slot: int = 0) -> np.ndarray:
    """Framebuffer colour attachment → (H, W, 4) float32 with row 0 = top."""
    buf = fb.read_color(0, 0, width, height, 4, slot, "FLOAT")
    # The Buffer exposes Fortran-order strides over C-order memory: read it in memory order.
    flat = np.ravel(np.asarray(buf), order="K")
    return np.array(flat.reshape(height, width, 4)[::-1])


def _sync(fb):
    """Wait for the GPU so the pass timings are honest (a 1-pixel read is a full flush)."""
    fb.read_color(0, 0, 1, 1, 4, 0, "FLOAT")


_live = {"offscreens": 0}     # offscreens a render holds and has not given back, for the leak test
_pool = pool.Pool()           # render targets kept between renders (see pool.py)


def live_offscreens() -> int:
    return _live["offscreens"]


def pooled_objects() -> int:
    """Render targets and sample-texture arrays the pool keeps for the next render."""
    return len(_pool)


def _release(obj):
    if isinstance(obj, gpu.types.GPUOffScreen):
        obj.free()


def _allocate(make, what: str):
    try:
        return make()
    except Exception as exc:  # the driver refuses the size or runs out of memory
        raise RenderError(f"the GPU cannot allocate {what} ({exc})") from exc


class _Scope:
    """Holds every GPU object of one render; `close` gives its render targets back to the
    pool and drops the rest. Sample-texture arrays and shadow atlases (`lasting`) are not the
    scope's: the slab cache and the shadow cache keep them, and give them back to the pool
    when they drop them."""

    def __init__(self):
        self.pooled = []          # (pool key, object) to give back
        self.arrays = []          # (pool key, sample-texture array) for the slab cache
        self.objects = []

    def offscreen(self, w, h, fmt):
        key = ("offscreen", w, h, fmt)
        off = _pool.take(key, lambda: _allocate(lambda: gpu.types.GPUOffScreen(w, h, format=fmt),
                                                f"a {w}×{h} {fmt} buffer"))
        self.pooled.append((key, off))
        _live["offscreens"] += 1
        return off

    def texture(self, w, h, fmt):
        key, tex = self.lasting(w, h, fmt)
        self.pooled.append((key, tex))
        return tex

    def array(self, size, layers: int, fmt):
        """compat.LayeredTarget's allocator: a sample-texture array from the pool (owned by the
        slab cache once stored), or with `layers` 0 a scratch texture of this render."""
        if layers == 0:
            return self.texture(size[0], size[1], fmt)
        key = ("array", tuple(size), layers, fmt)
        tex = _pool.take(key, lambda: _allocate(
            lambda: gpu.types.GPUTexture(size, layers=layers, format=fmt),
            f"{layers} sample textures of {size[0]}×{size[1]}"))
        self.arrays.append((key, tex))
        return tex

    def lasting(self, w, h, fmt):
        """(pool key, texture) from the pool that this render does not give back: a cache
        keeps it, and gives it back to the pool when it drops it."""
        key = ("texture", w, h, fmt)
        return key, _pool.take(key, lambda: _allocate(lambda: gpu.types.GPUTexture((w, h), format=fmt),
                                                      f"a {w}×{h} {fmt} texture"))

    def keep(self, obj):
        self.objects.append(obj)
        return obj

    def close(self):
        for key, obj in self.pooled:
            _pool.give(key, obj)
            if key[0] == "offscreen":
                _live["offscreens"] -= 1
        self.pooled.clear()
        self.arrays.clear()
        self.objects.clear()
        _pool.end_render(_release)


def _give_back(entry):
    """A cache dropped `entry` (slab_cache.CachedSlabs, shadows.CachedAtlas): its textures go
    back to the pool for the next render that needs their size."""
    for key, tex in entry.allocations:
        _pool.give(key, tex)


def _appearance_batch(shader, mesh: MeshArrays, origin: np.ndarray):
    """A target's (or other mesh's) vertex batch: every attribute of the lit appearance."""
    pos = _finite32(mesh.positions - origin)
    uv = mesh.uvs if mesh.uvs is not None else np.zeros((len(pos), 2), np.float32)
    return batch_for_shader(shader, "TRIS", {"pos": pos, "col": _finite32(mesh.colors),
                                             "uv": uv.astype(np.float32), "nrm": _finite32(mesh.normals)})


def _finite32(a: np.ndarray) -> np.ndarray:
    """float32, NaN as 0 and infinities as the largest floats (np.nan_to_num), checked first:
    nan_to_num itself costs a thousand small meshes a fifth of a second."""
    a = np.asarray(a, np.float32)
    return a if np.isfinite(a).all() else np.nan_to_num(a, nan=0.0)


class BatchCache:
    """The vertex batches of the last two renders (a draft's and a final frame's, or a frame's
    and another view's), by mesh, reused while the mesh's arrays (the very ones) and the
    render's origin (the eye) are the same: a viewport hands the same MeshArrays to frame after frame
    while their objects stand still (the scene reader's GeometryCache), and a thousand
    meshes took a tenth of a second to upload each frame."""

    FIELDS = ("positions", "normals", "colors", "uvs")

    def __init__(self):
        self.last: dict = {}         # key → (arrays, batch) of the last render, and the one before
        self.before: dict = {}
        self.next: dict = {}

    def batch(self, mesh: MeshArrays, origin: np.ndarray, make):
        # the arrays are kept with their batch (so their ids stay unique), not the mesh and
        # its image's pixels
        arrays = tuple(getattr(mesh, f) for f in self.FIELDS)
        key = (mesh.name, mesh.role, origin.tobytes()) + tuple(map(id, arrays))
        kept = self.last.get(key) or self.before.get(key)
        if kept is None or any(a is not b for a, b in zip(kept[0], arrays)):
            kept = (arrays, make())
        self.next[key] = kept
        return kept[1]

    def finish(self):
        """End a render's uploads: keep its batches and the last render's, drop older ones."""
        self.before, self.last, self.next = self.last, self.next, {}

    def clear(self):
        for kept in (self.last, self.before, self.next):
            kept.clear()


_batch_cache = BatchCache()


class GpuScene:
    """Vertex batches of every mesh, positions relative to `origin` (float64 → float32)."""

    def __init__(self, scene: SceneArrays, scope: _Scope, origin: np.ndarray):
        app = shaders.get("appearance_lit").gpu      # every attribute; the unlit one uses fewer
        refl = shaders.get("fused").gpu
        self.appearance, self.reflectors, self.images = {}, {}, {}
        self.bounds = {}            # world AABB (lo, hi) of every mesh drawn
        lit = scene.lighting is not None
        self.lit = set()            # meshes the lights shade (not emitters)
        self.shadows: Optional[shadows.ShadowSet] = None    # set by _frame
        for mesh in scene.meshes:
            if mesh.triangle_count == 0:
                continue
            self.bounds[mesh.name] = mesh.bounds()
            if mesh.role == ROLE_REFLECTOR:
                self.reflectors[mesh.name] = _batch_cache.batch(mesh, origin, lambda: batch_for_shader(
                    refl, "TRIS", {"pos": _finite32(mesh.positions - origin), "nrm": _finite32(mesh.normals)}))
                continue
            self.appearance[mesh.name] = _batch_cache.batch(mesh, origin, lambda: _appearance_batch(app, mesh, origin))
            if lit and not mesh.emits:
                self.lit.add(mesh.name)
            if mesh.texture is not None:
                self.images[mesh.name] = scope.keep(wrapped_texture(mesh.texture))
        self.white = scope.keep(_image_texture(np.ones((1, 1, 4), np.float32)))
        _batch_cache.finish()

    def draw_appearances(self, names, view_proj, depth_first=False):
        """Each named mesh's appearance through `view_proj`; a reflector (another reflector's
        occluder in the radiance model's single bounce, planning.black_occluder) is drawn
        black. A shader is bound and given the shared uniforms once per run of meshes that
        use it, and a mesh's own only where they change: a scene of a thousand targets draws
        them for every slab. With `depth_first`, where any of them is lit, their depth is
        drawn first: lit shading is most of a fragment's cost, and then runs only for the
        nearest fragment (the depth test passes equal depths: the `flat` and appearance
        vertex shaders compute the position alike; on llvmpipe the image is the same to 6e-6)."""
        if depth_first and any(name in self.lit for name in names):
            _depth_only([self.appearance[n] for n in names if n in self.appearance], view_proj)
            gpu.state.depth_test_set("LESS_EQUAL")
            gpu.state.depth_mask_set(True)
        current, look = None, None
        for name in names:
            batch = self.appearance.get(name)
            if batch is None:
                if name in self.reflectors:
                    sh = shaders.get("flat").bind()
                    sh.set(view_proj=view_proj, color=(0.0, 0.0, 0.0, 1.0))
                    sh.draw(self.reflectors[name])
                    current = None
                continue
            image = self.images.get(name)
            lit = name in self.lit
            variant = self.shadows.variant("appearance_lit") if lit else "appearance"
            if variant != current:
                sh = shaders.get(variant).bind()
                # a view that mirrors (positive determinant: a GL projection's is negative)
                # swaps front and back faces for the lit shading's facing test
                sh.set(view_proj=view_proj, mirrored=int(view_proj.determinant() > 0),
                       lights_c=self.shadows.block, shadow_atlas=self.shadows.atlas)
                current, look = variant, None
            if look != (id(image), lit):
                sh.set(use_image=int(image is not None), image=image if image is not None else self.white,
                       lit=int(lit))
                look = (id(image), lit)
            sh.draw(batch)



@dataclass
class SlabSet:
    """The sample textures of every active target and the tables that index them."""
    layer_rows: np.ndarray        # layout.LAYERS rows
    target_rows: np.ndarray       # layout.TARGETS rows
    layer_size: int               # side of every array layer (the largest slab)
    resolutions: List[int]        # per slab (a layer table row)
    order: List[Tuple[int, int]]  # (slab row, target) back to front, for per-vertex mode
    key: str                      # what the textures depend on (the cache key)
    reused: bool                  # taken from the last render's cache
    level0: object = None         # the slab renders (None when reused)
    atlas: object = None          # the mip atlas the reflection reads (level 0 alone: S wide)
    levels: int = 1
    layers: Dict[str, List[planning.Tile]] = field(default_factory=dict)   # target key → its slabs' tiles
    drawn: List[str] = field(default_factory=list)   # targets drawn from their meshes, not copied

    @property
    def atlas_width(self) -> int:
        return self.layer_size * (2 if self.levels > 1 else 1)


def _principled(mesh, lit: bool) -> Tuple[float, float, float, float]:
    """The composite's (metallic, f0, lit, shine) for a reflector: its Principled values in
    the lit model, a pure glossy lobe (metallic 1) in the unlit one."""
    if not lit:
        return (1.0, 0.0, 0.0, 0.0)
    shine = float(mesh.shine) if np.isfinite(mesh.shine) else 1e7
    return (float(mesh.metallic), float(mesh.f0), 1.0, min(max(shine, 0.0), 1e7))


@dataclass
class ReflectorInput:
    name: str
    batch: object
    tint: Tuple[float, float, float, float]
    rays: object                  # layout.RAYS data texture (the ring pattern)
    ray_count: int
    spacing: float                # δ of its ring pattern
    shine: float
    lobe: bool                    # rays drawn from the lobe's pdf on the GPU
    half_angle: float             # the cone every ray stays in
    u_max: float                  # LOBE: the lobe's share inside that cone
    principled: Tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)   # see _principled
    target_count: int = 0         # its own slab stacks (their rows lead its frame block)
    frame_ubo: object = None      # shaders.FRAME_BLOCK for this reflector (Frame.frame_block)
    order: List[Tuple[int, int]] = field(default_factory=list)  # its (layer, target), back to front

    def uniforms(self, settings) -> dict:
        return dict(ray_spacing=self.spacing, ray_count=self.ray_count, rays=self.rays,
                    shine=self.shine, rotate_pattern=int(settings.rotate_pattern),
                    lobe_footprint=float(settings.lobe_footprint), lobe_half=self.half_angle,
                    lobe_u_max=self.u_max)

    def jittered(self, settings) -> bool:
        """Its rays differ from pixel to pixel (lobe sampling, rotated pattern)."""
        return self.lobe and self.ray_count > 1 and settings.rotate_pattern

    def variant(self, base: str, levels: int) -> str:
        """The shader variant for this reflector: `base` [+ _mip] [+ _lobe]."""
        return base + ("_mip" if levels > 1 else "") + ("_lobe" if self.lobe else "")


@dataclass
class RenderOutput:
    rgba: np.ndarray              # (H, W, 4) float32, row 0 = top
    timings: Dict[str, float]     # seconds per pass
    mask: Optional[np.ndarray]    # (H, W) bool visible reflector pixels, when asked
    reads: Optional[ReadCount]    # sample-texture reads per reflector pixel, where counted
    textures_reused: bool
    targets_drawn: Tuple[str, ...] = ()     # targets whose slabs were drawn, not reused or copied
    shadows_reused: bool = False            # the shadow atlas came from the last render's


@dataclass
class Frame:
    """Everything one render's passes share; each pass reads it and fills in its part."""
    scene: SceneArrays
    plan: Plan
    mode: str
    width: int
    height: int
    supersample: int
    origin: np.ndarray
    view_proj: mathutils.Matrix
    inv_view_proj: mathutils.Matrix
    scope: _Scope
    gscene: GpuScene
    world_color: Tuple[float, float, float, float]
    use_envmap: int
    envmap: object
    progress: object = None
    # the camera's centre relative to the origin (the eye), homogeneous: camera.eye_homogeneous
    eye: Tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    view_proj_np: Optional[np.ndarray] = None
    slabs: Optional[SlabSet] = None
    reflectors: List[ReflectorInput] = field(default_factory=list)
    reflection: Dict[str, object] = field(default_factory=dict)   # untinted, per reflector
    final: object = None          # the composite's offscreen (the antialiasing lattice's size)
    rgba: Optional[np.ndarray] = None
    mask: Optional[np.ndarray] = None
    reflector_coverage: Optional[np.ndarray] = None   # (H, W) share of reflector samples
    hits: object = None           # fused: per pixel (reads, 1 + stacks in reach, steps, nearest hit distance)
    reflector_light: object = None    # lit scenes: the reflectors' own light per pixel (RGBA32F)
    reads: Optional[ReadCount] = None     # slab reads per shaded reflector pixel
    timings: Dict[str, float] = field(default_factory=dict)
    # the reflection is traced at one pixel per trace_step × trace_step of the frame (a
    # viewport draft's); the composite reads it bilinearly, renormalised by its coverage
    trace_step: int = 1
    lit_key: bytes = b""          # slab_cache.lighting_key of the scene

    @property
    def trace_size(self) -> Tuple[int, int]:
        """(width, height) the reflection passes run at."""
        k = self.trace_step
        return max(-(-self.width // k), 1), max(-(-self.height // k), 1)

    def frame_block(self, r: ReflectorInput, target_rows: np.ndarray) -> np.ndarray:
        """shaders.FRAME_BLOCK's std140 contents for reflector r: the per-render constants of
        the slab walk, its own targets' rows (each reflector traces its own slab stacks, so
        the target count is its own) and every layer's row."""
        head = np.zeros(32, np.float32)
        head[:16] = np.asarray(self.view_proj_np, np.float32).T.ravel()   # GLSL: column-major
        head[16:20] = self.eye
        head[20:24] = self.world_color
        head[24:28] = (self.slabs.atlas_width, r.target_count, self.use_envmap, self.slabs.levels)
        head[28] = self.slabs.layer_size
        targets = np.zeros((shaders.MAX_TARGETS, layout.TARGETS.width, 4), np.float32)
        targets[:len(target_rows)] = target_rows[:shaders.MAX_TARGETS]
        layers = np.zeros((shaders.MAX_LAYERS, layout.LAYERS.width, 4), np.float32)
        layers[:len(self.slabs.layer_rows)] = self.slabs.layer_rows
        return np.concatenate([head, targets.ravel(), layers.ravel()])

    def trace_uniforms(self, r: ReflectorInput) -> dict:
        """The uniforms every slab-walk shader takes, for reflector r (planned from its own
        mirror rays)."""
        return dict(frame_c=r.frame_ubo, slabs=self.slabs.atlas, envmap=self.envmap)


def _frame(scene: SceneArrays, plan: Plan, mode: str, supersample: int, scope: _Scope,
           progress, trace_step: int = 1, shadow_tile: int = shaders.SHADOW_MAP_SIZE) -> Frame:
    cam = scene.camera
    width, height = int(cam.width), int(cam.height)
    max_size = gpu.capabilities.max_texture_size_get()
    if width > max_size or height > max_size:
        raise RenderError(f"{width}×{height} exceeds this GPU's maximum texture size {max_size}")
    origin = np.asarray(cam.eye, np.float64)
    vp = cam_math.view_projection(cam, origin)
    world = scene.world
    envmap = scope.keep(envmap_texture(world.envmap if world.envmap is not None
                                       else np.zeros((1, 1, 3), np.float32)))
    t0 = time.perf_counter()
    gscene = GpuScene(scene, scope, origin)
    t_upload = time.perf_counter() - t0
    lit_key = slab_cache.lighting_key(scene)      # the shadow maps' and the slabs' keys share it
    gscene.shadows = shadows.shadow_set(scope, scene, origin, {**gscene.appearance, **gscene.reflectors},
                                        _float_buffer, _shadow_cache,
                                        shadow_tile, lit_key)
    frame = Frame(scene, plan, mode, width, height, max(int(supersample), 1), origin,
                  _matrix(vp), _matrix(np.linalg.inv(vp)), scope, gscene,
                  (*[float(c) * world.strength for c in world.color], float(world.strength)),
                  int(world.envmap is not None), envmap, progress,
                  eye=tuple(float(c) for c in cam_math.eye_homogeneous(cam, origin)), view_proj_np=vp,
                  trace_step=max(int(trace_step), 1), lit_key=lit_key)
    frame.timings["upload"] = t_upload
    if gscene.shadows.lit:
        frame.timings["shadows"] = time.perf_counter() - t0 - t_upload
    return frame


def render(scene: SceneArrays, plan: Plan, mode: str = "FUSED", progress=None, want_mask=False,
           supersample: int = 1, trace_step: int = 1, shadow_tile: int = shaders.SHADOW_MAP_SIZE) -> RenderOutput:
    """Run every pass; the reflection at one pixel per trace_step² of the image (Frame), the
    shadow maps in tiles of shadow_tile² texels."""
    if mode not in MODES:
        raise RenderError(f"unknown mode {mode!r}; use one of {MODES}")
    scope = _Scope()
    gpu.state.blend_set("NONE")
    gpu.state.face_culling_set("NONE")
    try:
        frame = _frame(scene, plan, mode, supersample, scope, progress, trace_step, shadow_tile)
        passes = [pass_sample_textures, pass_mip_pyramid, pass_reflection, pass_resolve,
                  pass_reflector_light, pass_composite]
        if want_mask:
            passes.append(pass_mask)
        for p in passes:
            t0 = time.perf_counter()
            p(frame)
            frame.timings[p.__name__[len("pass_"):]] = time.perf_counter() - t0
        return RenderOutput(frame.rgba, frame.timings, frame.mask, frame.reads, frame.slabs.reused,
                            tuple(frame.slabs.drawn), frame.gscene.shadows.reused)
    finally:
        gpu.state.depth_test_set("NONE")
        gpu.state.depth_mask_set(False)
        gpu.state.blend_set("NONE")
        gpu.state.color_mask_set(True, True, True, True)
        scope.close()


# ------------------------------------------------------------------ pass: sample textures
def pass_sample_textures(frame: Frame):
    """§4.3: every non-empty slab of every active target into one texture-array layer, and
    the layer and target tables (only the tables when the cache holds these textures; a
    target the cache holds in another set is copied from there, see slab_cache.py)."""
    keys = slab_cache.target_keys(frame.scene, frame.plan, frame.lit_key)
    key = slab_cache.set_key(keys, frame.plan.settings.use_mipmaps)
    reuse = _slab_cache.get(key) is not None
    frame.slabs = _sample_textures(frame, key, draw=not reuse, keys=keys)


@dataclass
class _SlabDraw:
    """One slab to draw: its tile, its projection, who is drawn, or the cached tile to copy."""
    tile: planning.Tile
    res: int
    matrix: np.ndarray
    names: List[str]
    source: Optional[Tuple[object, planning.Tile]] = None   # (cached level 0, its tile there)


class _StackReach:
    """The extents along a stack's axis of the meshes its slabs draw (their world boxes
    projected), so that a slab draws only those that reach it: the others lie wholly beyond
    its near or far plane, where its projection clips them anyway. A group of many objects
    has each in one or two of its slabs, not in all."""

    def __init__(self, gscene: GpuScene, names: List[str], center: np.ndarray, direction: np.ndarray):
        self.names = names
        box = [gscene.bounds.get(n) for n in names]
        # a mesh whose box is not known here, or not finite (its batch moves the non-finite
        # corners: _finite32), reaches every slab, as before
        box = [b if b is not None and np.isfinite(b[0]).all() and np.isfinite(b[1]).all() else None
               for b in box]
        known = np.array([b is not None for b in box], bool)
        lo = np.array([b[0] if b is not None else center for b in box], np.float64).reshape(-1, 3)
        hi = np.array([b[1] if b is not None else center for b in box], np.float64).reshape(-1, 3)
        mid = 0.5 * (lo + hi) - center
        s, r = mid @ direction, 0.5 * (hi - lo) @ np.abs(direction)
        self.lo = np.where(known, s - r, -np.inf)
        self.hi = np.where(known, s + r, np.inf)

    def reaching(self, near: float, far: float) -> List[str]:
        keep = (self.hi >= near) & (self.lo <= far)
        return [n for n, k in zip(self.names, keep) if k]


def _slab_array(scope: _Scope, packing: planning.SlabPacking, slab_count: int, draw: bool):
    """The layered target the slabs are drawn into (None where a cached set is reused),
    after the layer table's and the GPU's limits are checked."""
    max_layers = getattr(gpu.capabilities, "max_texture_layers_get", lambda: 256)()
    if slab_count > shaders.MAX_LAYERS or packing.layers > max_layers:
        limit = (f"this GPU's {max_layers} array layers" if packing.layers > max_layers
                 else f"the renderer's table of {shaders.MAX_LAYERS}")
        raise RenderError(f"{slab_count} sample textures exceed {limit}; lower max_planes or raise d_pix")
    if not draw:
        return None
    size, n_layers = packing.layer_size, max(packing.layers, 1)
    try:
        depth = scope.texture(size, size, "DEPTH_COMPONENT32F")
        return compat.LayeredTarget(size, size, n_layers, scope.keep, scope.array, depth)
    except Exception as exc:
        raise RenderError(f"the GPU cannot allocate {n_layers} sample textures of {size}² ({exc})") from exc


def _set_target_head(rows: np.ndarray, j: int, t, first_row: int, origin: np.ndarray, mipmapped: bool):
    """Target j's rows of layout.TARGETS but its UNION_RECT and GRID: its slabs from
    `first_row` on."""
    T = layout.TARGETS
    T.set(rows, j, "HEAD", (first_row, sum(1 for _ in t.slabs()), 1.0 / (2.0 * t.radius)))
    T.set(rows, j, "CENTER", t.center - origin)
    T.set(rows, j, "AXIS_R", (*t.direction, t.offsets[0]))
    T.set(rows, j, "AXIS_U", (*t.axis_u, t.offsets[-1]))
    T.set(rows, j, "AXIS_V", t.axis_v)
    lo, hi = (t.lo, t.hi) if t.lo is not None else (t.center - t.radius, t.center + t.radius)
    T.set(rows, j, "BOX_LO", (*(lo - origin), planning.read_reach(t, mipmapped)))
    T.set(rows, j, "BOX_HI", hi - origin)


def _slab_grid(rows: np.ndarray, j: int, union, rects_of):
    """Target j's GRID rows (layout.SLAB_GRID): per cell of its union rectangle, the run
    [first, last) of its layer rows whose rectangles (`rects_of`: (row, rectangle)) reach the
    cell, a little wider for the shader's single precision; 0 where none does."""
    g = layout.SLAB_GRID
    cells = np.zeros(g * g)
    if rects_of:
        row = np.array([r for r, _ in rects_of])
        rect = np.array([q for _, q in rects_of])                        # (S, 4)
        size = np.maximum(np.asarray(union[2:]) - union[:2], 1e-30)
        slack = 1e-4 * size
        step = np.arange(g + 1) / g
        lo = [union[k] + size[k] * step[:-1] - slack[k] for k in (0, 1)]    # (g,) per axis
        hi = [union[k] + size[k] * step[1:] + slack[k] for k in (0, 1)]
        # (g, S) per axis: the slab's rectangle reaches the column (row) of cells
        cover = [(rect[None, :, k] <= hi[k][:, None]) & (rect[None, :, k + 2] >= lo[k][:, None]) for k in (0, 1)]
        hit = (cover[1][:, None, :] & cover[0][None, :, :]).reshape(g * g, -1)   # (cell y·g+x, S)
        held = hit.any(axis=1)
        first = np.where(hit, row[None], np.iinfo(np.int64).max).min(axis=1)
        last = np.where(hit, row[None], -1).max(axis=1)
        cells = np.where(held, first + layout.SLAB_GRID_BASE * (last + 1), 0).astype(np.float64)
    for k in range(g * g // 4):
        layout.TARGETS.set(rows, j, f"GRID{k}", cells[4 * k:4 * k + 4])


def _sample_textures(frame: Frame, key: str, draw: bool, keys: List[str]) -> SlabSet:
    plan, origin = frame.plan, frame.origin
    active = plan.active_targets
    slabs = [(t, s) for t in active for s in t.slabs()]
    packing = planning.slab_packing([res for _, (_, _, _, res) in slabs], plan.settings.use_mipmaps)
    target = _slab_array(frame.scope, packing, len(slabs), draw)
    L, T = layout.LAYERS, layout.TARGETS
    layer_rows = L.rows(len(slabs))
    target_rows = T.rows(len(active))
    order = []                                    # (distance from Ō, row) for per-vertex mode
    resolutions = []
    row = 0
    layers: Dict[str, List[planning.Tile]] = {}
    drawn: List[str] = []
    jobs: List[_SlabDraw] = []
    for j, t in enumerate(active):
        source = _slab_cache.layers_of(keys[j]) if draw else None
        if draw and source is None:
            drawn.append(t.name)
        layers[keys[j]] = []
        _set_target_head(target_rows, j, t, row, origin, plan.settings.use_mipmaps)
        union = np.array([1.0, 1.0, 0.0, 0.0])
        base = float((t.center - t.o_bar) @ t.direction)
        reach = _StackReach(frame.gscene, t.members + t.neighbours, t.center, t.direction) \
            if draw and source is None else None
        rects_of = []
        for index, near, far, res in t.slabs():
            tile = packing.tiles[row]
            depth = 0.5 * (near + far) if t.content_depths is None else float(t.content_depths[index])
            if draw:
                pad = 1e-5 * t.radius
                matrix = planning.slab_matrix(t.center - origin, t.axis_u, t.axis_v, t.direction, near - pad,
                                              far + pad, depth, t.radius, None if t.eye is None else t.eye - origin)
                jobs.append(_SlabDraw(tile, res, matrix,
                                      reach.reaching(near - 2 * pad, far + 2 * pad) if reach else [],
                                      None if source is None else (source[0], source[1][len(layers[keys[j]])])))
            layers[keys[j]].append(tile)
            L.set(layer_rows, row, "RANGE", (near, far, res, depth))
            # one texel wider than the triangles: bilinear reads reach that far
            rect = np.clip(t.content_rects[index] + np.array([-1.0, -1.0, 1.0, 1.0]) / res, 0.0, 1.0)
            L.set(layer_rows, row, "RECT", rect)
            L.set(layer_rows, row, "TILE", (tile.layer, tile.x, tile.y))
            union = np.concatenate([np.minimum(union[:2], rect[:2]), np.maximum(union[2:], rect[2:])])
            T.set(target_rows, j, "UNION_RECT", union)
            rects_of.append((row, rect))
            order.append((base + 0.5 * (near + far), row, j))
            resolutions.append(int(res))
            row += 1
        _slab_grid(target_rows, j, union, rects_of)
    if draw:
        _draw_slabs(frame, target, jobs, len(slabs))
    gpu.state.depth_test_set("NONE")
    gpu.state.depth_mask_set(False)
    slab_order = [(l, j) for _, l, j in sorted(order, reverse=True)]   # back to front
    return SlabSet(layer_rows, target_rows, packing.layer_size, resolutions, slab_order, key,
                   reused=not draw, level0=target.finish() if target is not None else None,
                   layers=layers, drawn=drawn)


def _draw_slabs(frame: Frame, target, jobs: List[_SlabDraw], total: int):
    """Each slab into its tile, layer by layer (the 4.5 path reads each layer back once):
    a layer cleared once, colour and depth, and each tile's triangles scissored to it, so a
    triangle beyond its square's edge cannot reach a neighbour's, nor its depth another
    tile's (no clear per tile: a scissored clear cost more on llvmpipe than the whole
    layer's)."""
    copier = slab_cache.LayerCopier(frame.scope.keep)
    by_layer: Dict[int, List[_SlabDraw]] = {}
    for job in jobs:
        by_layer.setdefault(job.tile.layer, []).append(job)
    done = 0
    for layer in sorted(by_layer):
        with target.layer(layer) as fb:
            fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            for job in by_layer[layer]:
                x, y, res = job.tile.x, job.tile.y, job.res
                gpu.state.scissor_test_set(True)
                gpu.state.scissor_set(x, y, res, res)
                gpu.state.viewport_set(x, y, res, res)
                if job.source is not None:
                    copier.copy(job.source[0], job.source[1], job.tile, res)
                else:
                    gpu.state.depth_test_set("LESS_EQUAL")
                    gpu.state.depth_mask_set(True)
                    # a group's slab holds all its members (and a part's its neighbours)
                    frame.gscene.draw_appearances(job.names, _matrix(job.matrix), depth_first=True)
                gpu.state.scissor_test_set(False)
                done += 1
                if frame.progress:
                    frame.progress("sample textures", done / max(total, 1))


# ------------------------------------------------------------------ pass: mip pyramid
def pass_mip_pyramid(frame: Frame):
    s = frame.slabs
    if frame.plan.settings.use_mipmaps:
        s.levels = max(1, min(shaders.MIP_LEVELS, int(np.log2(max(s.layer_size, 1))) + 1))
    if s.reused:
        s.atlas = _slab_cache.get(s.key).atlas
        return
    # Without mip levels the lookups read the slab renders themselves: no atlas to build.
    s.atlas = s.level0 if s.levels == 1 else \
        _mip_atlas(s.level0, s.layer_size, s.resolutions, frame.scope, s.levels)
    _slab_cache.store(slab_cache.CachedSlabs(s.key, s.atlas, s.level0, s.layers,
                                             list(frame.scope.arrays)))


def _mip_atlas(level0, size: int, resolutions, scope: _Scope, levels: int):
    """Every slab's box-filtered mip chain in one array texture 2S × S (S = layer size):
    level 0 at x ∈ [0, S), level m ≥ 1 at x = S (2 - 2^(1-m)). One sampler and one read per
    level keep the lookups branch-free (Blender's Python gpu module makes single-level
    textures, so the chain is laid out by hand). Each level is filtered from level 0, so no
    pass reads the texture it writes."""
    n = max(len(resolutions), 1)
    try:
        atlas = compat.LayeredTarget(2 * size, size, n, scope.keep, scope.array)
    except Exception as exc:
        raise RenderError(f"the GPU cannot allocate the mip atlas ({n} × {2 * size}×{size}) ({exc})") from exc
    sh = shaders.get("downsample")
    quad = _quad(scope, sh)
    gpu.state.depth_test_set("NONE")
    gpu.state.blend_set("NONE")
    for layer, res in enumerate(resolutions or [size]):
        with atlas.layer(layer) as fb:
            fb.clear(color=(0.0, 0.0, 0.0, 0.0))
            sh.bind().set(src_size=float(size), layer=layer, src=level0)
            for m in range(levels):
                side = max(int(res) >> m, 1)
                x0 = 0 if m == 0 else int(round(size * (2.0 - 2.0 ** (1 - m))))
                gpu.state.viewport_set(x0, 0, side, side)
                sh.set(region=(float(x0), 0.0, float(res) / side, 0.0))
                sh.draw(quad)
    return atlas.finish()


# ------------------------------------------------------------------ pass: reflection
def pass_reflection(frame: Frame):
    """The reflected radiance of every reflector, untinted, at one lookup per output pixel."""
    s, scope = frame.slabs, frame.scope
    meshes = {m.name: m for m in frame.scene.reflectors}
    for rp in frame.plan.reflectors:
        batch = frame.gscene.reflectors.get(rp.name)
        if batch is None:
            continue
        rows = layout.RAYS.rows(len(rp.rays.weights))
        rows[:, layout.RAYS.index("DIR"), :3] = rp.rays.directions
        rows[:, layout.RAYS.index("DIR"), 3] = rp.rays.weights
        frame.reflectors.append(ReflectorInput(
            rp.name, batch, (*[float(c) for c in meshes[rp.name].tint], 1.0),
            scope.keep(_data_texture(rows)), rp.ray_count, float(rp.rays.spacing),
            float(meshes[rp.name].shine), rp.lobe is not None,
            float(rp.lobe.half_angle if rp.lobe else rp.rays.half_angle),
            float(rp.lobe.u_max if rp.lobe else 1.0),
            principled=_principled(meshes[rp.name], frame.scene.lighting is not None)))
        own = [j for j, t in enumerate(frame.plan.active_targets) if t.reflector in ("", rp.name)]
        r = frame.reflectors[-1]
        r.target_count = len(own)
        r.frame_ubo = scope.keep(gpu.types.GPUUniformBuf(_float_buffer(
            frame.frame_block(r, s.target_rows[own]))))
        r.order = [(layer, own.index(j)) for layer, j in s.order if j in own]
    if not frame.reflectors:
        return
    if frame.mode == "MULTIPASS":
        frame.reflection = {name: off.texture_color for name, off in _multipass(frame).items()}
        if frame.plan.settings.per_vertex:
            # every (ray, layer) pass reads each visible reflector pixel's texture once
            frame.reads = ReadCount.uniform(max(r.ray_count for r in frame.reflectors)
                                            * len(frame.slabs.resolutions))
    else:
        frame.reflection = _fused(frame)


def _fused(frame: Frame) -> Dict[str, object]:
    """One fragment pass per reflector over rays × slabs, all into one target; a second
    attachment takes each fragment's slab-read count."""
    with _reflector_target(frame, 2, frame.trace_size) as (fb, (color, hits)):
        for r in frame.reflectors:
            sh = shaders.get(r.variant("fused", frame.slabs.levels)).bind()
            sh.set(**frame.trace_uniforms(r), **r.uniforms(frame.plan.settings))
            sh.draw(r.batch)
        counts = read_rgba(fb, *frame.trace_size, slot=1)
    frame.hits = hits
    shaded = counts[..., 1] > 0.5
    frame.reads = ReadCount.from_counts(counts[..., 0][shaded], counts[..., 2][shaded],
                                        counts[..., 1][shaded] - 1.0)
    return {r.name: color for r in frame.reflectors}


@contextlib.contextmanager
def _reflector_target(frame: Frame, attachments: int, size: Tuple[int, int]):
    """A bound target of `size` with `attachments` RGBA32F colour textures, cleared, whose
    depth buffer holds the occluders' depth: a reflector drawn into it (depth test on) shades
    only the pixels where it is visible. Yields (framebuffer, textures)."""
    (w, h), scope = size, frame.scope
    colors = tuple(scope.texture(w, h, "RGBA32F") for _ in range(attachments))
    depth = scope.texture(w, h, "DEPTH_COMPONENT32F")
    fb = scope.keep(gpu.types.GPUFrameBuffer(depth_slot=depth, color_slots=colors))
    with fb.bind():
        gpu.state.viewport_set(0, 0, w, h)
        fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
        _occluder_depth(frame.gscene, frame.view_proj)
        gpu.state.depth_test_set("LESS_EQUAL")
        gpu.state.depth_mask_set(True)
        yield fb, colors


def _multipass(frame: Frame) -> Dict[str, object]:
    """One reflect texture per sample ray (fragment or per-vertex coordinates), each blended
    with its weight and the environment into the reflector's accumulator."""
    per_vertex = frame.plan.settings.per_vertex
    scope, (width, height) = frame.scope, frame.trace_size
    reflect = scope.offscreen(width, height, "RGBA16F")
    accum = {}
    total = sum(r.ray_count for r in frame.reflectors) or 1
    done = 0
    for r in frame.reflectors:
        acc = accum[r.name] = scope.offscreen(width, height, "RGBA32F")
        with acc.bind():
            fb = gpu.state.active_framebuffer_get()
            fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            _depth_prepass(frame.gscene, frame.view_proj)
        with reflect.bind():
            fb = gpu.state.active_framebuffer_get()
            fb.clear(depth=1.0)
            _depth_prepass(frame.gscene, frame.view_proj)
        for i in range(r.ray_count):
            with reflect.bind():
                fb = gpu.state.active_framebuffer_get()
                fb.clear(color=(0.0, 0.0, 0.0, 0.0))
                gpu.state.depth_test_set("LESS_EQUAL")
                gpu.state.depth_mask_set(False)
                if per_vertex:
                    gpu.state.blend_set("ALPHA_PREMULT")
                    sh = shaders.get("per_vertex").bind()
                    sh.set(frame_c=r.frame_ubo, ray_index=i, slabs=frame.slabs.atlas, rays=r.rays)
                    for layer, target in r.order:
                        sh.set(layer_index=layer, target_index=target)
                        sh.draw(r.batch)
                    gpu.state.blend_set("NONE")
                else:
                    sh = shaders.get(r.variant("reflect", frame.slabs.levels)).bind()
                    sh.set(**frame.trace_uniforms(r), **r.uniforms(frame.plan.settings), ray_index=i)
                    sh.draw(r.batch)
            with acc.bind():
                gpu.state.depth_test_set("LESS_EQUAL")
                gpu.state.depth_mask_set(False)
                gpu.state.blend_set("ADDITIVE_PREMULT")
                sh = shaders.get(r.variant("blend", 1)).bind()
                sh.set(**frame.trace_uniforms(r), **r.uniforms(frame.plan.settings), ray_index=i,
                       reflect_tex=reflect.texture_color)
                sh.draw(r.batch)
                gpu.state.blend_set("NONE")
            done += 1
            if frame.progress:
                frame.progress("reflect textures", done / total)
        with acc.bind():
            # Coverage for the composite's renormalised lookup: alpha 1 where this
            # reflector is the visible one.
            gpu.state.blend_set("NONE")
            gpu.state.depth_test_set("LESS_EQUAL")
            gpu.state.depth_mask_set(False)
            gpu.state.color_mask_set(False, False, False, True)
            shaders.get("flat").bind().set(view_proj=frame.view_proj, color=(0.0, 0.0, 0.0, 1.0)).draw(r.batch)
            gpu.state.color_mask_set(True, True, True, True)
            _sync(gpu.state.active_framebuffer_get())
    gpu.state.depth_test_set("NONE")
    return accum


# ------------------------------------------------------------------ pass: resolve
def pass_resolve(frame: Frame):
    """Where a reflector's rays were rotated per pixel, an edge-aware 5×5 average of its
    reflection (same surface only: normal and distance from a guide drawn here; in the fused
    mode within the lobe's footprint on the image, from the hit distances the fused pass
    wrote), so the pattern's noise averages out over up to 25× the directions. Nothing to do
    otherwise."""
    settings = frame.plan.settings
    if not settings.resolve or not any(r.jittered(settings) for r in frame.reflectors):
        return
    (w, h), scope = frame.trace_size, frame.scope
    with _reflector_target(frame, 1, (w, h)) as (_, (guide,)):
        sh = shaders.get("guide").bind().set(view_proj=frame.view_proj, eye=frame.eye,
                                             depth_offset=cam_math.depth_offset(frame.scene.camera))
        for r in frame.reflectors:
            sh.set(jittered=int(r.jittered(settings)), shine=r.shine)
            sh.draw(r.batch)
    gpu.state.depth_test_set("NONE")
    gpu.state.depth_mask_set(False)
    sh = shaders.get("resolve")
    quad = _quad(scope, sh)
    resolved = {}
    rays = max([r.ray_count for r in frame.reflectors] + [1])
    resolve_range = shaders.resolve_range(rays)
    cam = frame.scene.camera
    ortho = cam.orthographic     # a pixel's footprint: an angle × distance, or a width
    for name, src in frame.reflection.items():
        if id(src) not in resolved:
            out = scope.texture(w, h, "RGBA32F")
            ofb = scope.keep(gpu.types.GPUFrameBuffer(color_slots=(out,)))
            with ofb.bind():
                gpu.state.viewport_set(0, 0, w, h)
                sh.bind().set(resolve_depth=shaders.RESOLVE_DEPTH, resolve_sigma=shaders.RESOLVE_SIGMA,
                              resolve_range=resolve_range, resolve_floor=shaders.RESOLVE_FLOOR,
                              src=src, guide_tex=guide,
                              use_footprint=int(frame.hits is not None),
                              hit_tex=frame.hits if frame.hits is not None else guide,
                              pixel_angle=0.0 if ortho else cam.pixel_angle * frame.trace_step,
                              pixel_size=cam_math.pixel_footprint(cam, 0.0) * frame.trace_step
                              if ortho else 0.0)
                sh.draw(quad)
                _sync(ofb)
            resolved[id(src)] = out
        frame.reflection[name] = resolved[id(src)]


# ------------------------------------------------------------------ pass: reflector light
# Samples per pixel side of the reflectors' own light: 2 (four per pixel) keeps shadow edges
# on a diffuse floor within 6 % of shading every antialiasing sample (docs/tuning.md).
REFLECTOR_LIGHT_RATE = 2


def pass_reflector_light(frame: Frame):
    """A lit scene's reflectors' own light (their highlights and diffuse part, shaders.
    REFLECTOR_LIGHT_FRAG) at REFLECTOR_LIGHT_RATE² samples per output pixel (one where every
    reflector is a metal, whose light is its highlights alone), fewer than the
    composite's antialiasing samples, which read it bilinearly: it is smooth across a pixel
    but for shadow edges. Shading it at every sample took most of a lit frame's composite on llvmpipe,
    which runs the shadow lookups whatever branch a light takes (docs/measurements.md)."""
    if frame.scene.lighting is None or not frame.reflectors:
        return
    # never more samples than the composite takes (a draft's one per pixel)
    samples = antialias.Lattice.for_supersample(frame.supersample, 1, 1).samples
    # a metal's light is its highlights alone, smooth across a pixel: one sample (the rate
    # is for a diffuse part's shadow edges, docs/tuning.md)
    metal = all(r.principled[0] >= 1.0 for r in frame.reflectors)
    rate = REFLECTOR_LIGHT_RATE if samples > REFLECTOR_LIGHT_RATE ** 2 and not metal else 1
    limit = gpu.capabilities.max_texture_size_get()
    if rate * max(frame.width, frame.height) > limit:
        rate = 1
    block = _composite_block(frame.view_proj_np, frame)
    with _reflector_target(frame, 1, (frame.width * rate, frame.height * rate)) as (fb, (light,)):
        sh = shaders.get(frame.gscene.shadows.variant("reflector_light")).bind()
        sh.set(composite_c=block, lights_c=frame.gscene.shadows.block,
               shadow_atlas=frame.gscene.shadows.atlas)
        for r in frame.reflectors:
            sh.set(tint=r.tint, principled=r.principled)
            sh.draw(r.batch)
        _sync(fb)       # its time is its own, not the composite's (which reads back first)
    gpu.state.depth_test_set("NONE")
    frame.reflector_light = light


def _composite_block(vp: np.ndarray, frame: Frame):
    """shaders.COMPOSITE_BLOCK (std140) for drawing through `vp`."""
    block = np.zeros(36, np.float32)
    block[:16] = vp.astype(np.float32).T.ravel()    # GLSL: column-major
    block[16:32] = np.asarray(frame.view_proj_np, np.float32).T.ravel()
    block[32:36] = frame.eye
    return frame.scope.keep(gpu.types.GPUUniformBuf(_float_buffer(block)))


# ------------------------------------------------------------------ pass: composite
def pass_composite(frame: Frame):
    """Background, targets and other meshes, then the reflectors: each reads its reflection
    and multiplies in its tint. The direct view is drawn once through a rotated camera that
    samples core/antialias.py's lattice (at least k² samples per pixel for supersample k), so
    that silhouettes are box-filtered as Mitsuba's are; reflections stay at one per pixel.
    The lattice image never leaves the GPU: `_downsample` averages each pixel's samples."""
    lattice = antialias.Lattice.for_supersample(frame.supersample, frame.width, frame.height)
    w, h = lattice.target_size
    limit = gpu.capabilities.max_texture_size_get()
    if max(w, h) > limit:
        raise RenderError(f"antialiasing {frame.supersample} at {frame.width}×{frame.height} needs a "
                          f"{w}×{h} buffer, over this GPU's {limit}: lower Antialiasing")
    to_lattice = lattice.clip_matrix()
    vp = to_lattice @ frame.view_proj_np
    view_proj, inv_view_proj = _matrix(vp), _matrix(np.linalg.inv(vp))
    frame.final = final = frame.scope.offscreen(w, h, "RGBA32F")
    with final.bind():
        fb = gpu.state.active_framebuffer_get()
        gpu.state.viewport_set(0, 0, w, h)
        constant_world = not frame.scene.world.is_black and not frame.use_envmap
        # A constant world is the clear colour: no background pass over the whole target.
        fb.clear(color=(*frame.world_color[:3], 1.0) if constant_world else (0.0, 0.0, 0.0, 0.0),
                 depth=1.0)
        # the lattice's rotated frame leaves about a third of the target outside the image:
        # the background covers the frame alone, and the rest is masked off at the nearest
        # depth first, so no mesh is shaded there
        ndc = _frame_corners(to_lattice)
        if lattice.g:                              # one sample a pixel: the frame is the target
            _mask_outside(frame.scope, ndc)
        if frame.use_envmap:
            gpu.state.depth_test_set("NONE")
            gpu.state.depth_mask_set(False)
            sh = shaders.get("background").bind()
            sh.set(inv_view_proj=inv_view_proj, eye=frame.eye, world_color=frame.world_color,
                   use_envmap=frame.use_envmap, envmap=frame.envmap)
            sh.draw(frame.scope.keep(batch_for_shader(sh.gpu, "TRI_STRIP", {"pos": ndc.astype(np.float32)})))
        gpu.state.depth_test_set("LESS_EQUAL")
        gpu.state.depth_mask_set(True)
        frame.gscene.draw_appearances(frame.gscene.appearance, view_proj, depth_first=True)
        light = frame.reflector_light
        sh = shaders.get("accumulate" if light is None else "accumulate_lit").bind()
        sh.set(composite_c=_composite_block(vp, frame))
        own = frame.trace_step == 1
        for r in frame.reflectors:
            sh.set(tint=r.tint, accum_tex=frame.reflection[r.name], principled=r.principled,
                   own_pixel=float(own and r.jittered(frame.plan.settings)),
                   light_tex=light if light is not None else frame.reflection[r.name])
            sh.draw(r.batch)
        # A reflector without a reflection (no plan for it) still counts in the mask.
        drawn = {r.name for r in frame.reflectors}
        rest = [b for n, b in frame.gscene.reflectors.items() if n not in drawn]
        if rest:
            sh = shaders.get("flat").bind().set(view_proj=view_proj,
                                                color=(0.0, 0.0, 0.0, shaders.REFLECTOR_ALPHA))
            for batch in rest:
                sh.draw(batch)
    gpu.state.depth_test_set("NONE")
    gpu.state.depth_mask_set(False)
    frame.rgba, frame.reflector_coverage = _downsample(frame, final.texture_color, lattice)


def _frame_corners(to_lattice: np.ndarray) -> np.ndarray:
    """(4, 2) the image's corners in the lattice target's NDC, in triangle-strip order."""
    corners = np.array([(x, y, 0.0, 1.0) for x, y in shaders.QUAD_STRIP])
    return (corners @ to_lattice.T)[:, :2]


def _mask_outside(scope: _Scope, ndc: np.ndarray):
    """Depth 0 (the nearest) and no colour wherever the target lies outside the image whose
    corners are `ndc` (_frame_corners): one quad over each edge's outer half-plane, whose union
    is the outside of the convex frame. Later draws fail the depth test there before shading.
    Leaves the depth test at ALWAYS with writes on: the caller sets its own next."""
    ring = ndc[[0, 1, 3, 2]]                       # strip order → around the frame
    centre = ring.mean(axis=0)
    far = 8.0                                      # the target is [-1, 1]²: well beyond it
    quads = []
    for a, b in zip(ring, np.roll(ring, -1, axis=0)):
        e = (b - a) / max(np.linalg.norm(b - a), 1e-12)
        m = np.array([e[1], -e[0]])
        m = m if m @ (a - centre) > 0 else -m      # outwards
        p0, p1 = a - far * e, b + far * e
        quads += [p0, p1, p1 + far * m, p0, p1 + far * m, p0 + far * m]
    pos = np.concatenate([np.array(quads), np.full((len(quads), 1), -1.0)], axis=1)
    sh = shaders.get("flat").bind().set(view_proj=_matrix(np.eye(4)), color=(0.0, 0.0, 0.0, 0.0))
    gpu.state.color_mask_set(False, False, False, False)
    gpu.state.depth_test_set("ALWAYS")
    gpu.state.depth_mask_set(True)
    sh.draw(scope.keep(batch_for_shader(sh.gpu, "TRIS", {"pos": pos.astype(np.float32)})))
    gpu.state.color_mask_set(True, True, True, True)


def _quad(scope: _Scope, sh) -> object:
    return scope.keep(batch_for_shader(sh.gpu, "TRI_STRIP", {"pos": shaders.QUAD_STRIP}))


def _downsample(frame: Frame, src, lattice: antialias.Lattice) -> Tuple[np.ndarray, np.ndarray]:
    """The lattice image box-filtered to W × H on the GPU: (rgba, reflector coverage), each
    (H, W) row 0 = top. Alpha is the drawn fraction of a pixel; the reflectors' composite
    alpha (shaders.REFLECTOR_ALPHA) marks their samples, so the mask costs no pass of its own."""
    w, h, scope = frame.width, frame.height, frame.scope
    color, cover = scope.texture(w, h, "RGBA32F"), scope.texture(w, h, "RGBA32F")
    fb = scope.keep(gpu.types.GPUFrameBuffer(color_slots=(color, cover)))
    sh = shaders.get("downsample_lattice")
    with fb.bind():
        gpu.state.viewport_set(0, 0, w, h)
        sh.bind().set(lattice=(lattice.g, lattice.samples, *lattice.origin), src=src)
        sh.draw(_quad(scope, sh))
        rgba = read_rgba(fb, w, h)
        coverage = read_rgba(fb, w, h, slot=1)[..., 0]
    return rgba, coverage


# ------------------------------------------------------------------ pass: mask
def pass_mask(frame: Frame):
    """The visible reflector pixels: those whose samples are mostly reflector samples in the
    composite (its depth test settled which surface each sample shows)."""
    frame.mask = frame.reflector_coverage > 0.5


# Sample textures of the last renders, reused while the targets, their planes and the
# texture sizes are unchanged (a camera move changes R̄ and so the key); per target, see
# slab_cache.py. Freed in unregister().
_slab_cache = slab_cache.SlabCache(on_drop=_give_back)
# The last shadow atlases (a draft's and a final frame's), kept while the lights and the
# meshes stand still (shadows.py).
_shadow_cache = shadows.ShadowCache(on_drop=_give_back)


def free_caches(keep_allocations: bool = False):
    """Forget every cached sample texture, so the next render draws its own. With
    `keep_allocations` their memory and the render targets stay in the pool, as between the
    frames of a running renderer (how the bench and the comparison time a render "from
    scratch"); without, everything is freed (unregister, exit)."""
    _slab_cache.clear()
    _shadow_cache.clear()
    _batch_cache.clear()
    if not keep_allocations:
        _pool.clear(_release)


# A texture still alive when Blender tears its GPU context down crashes the process on exit;
# atexit handlers run last-registered first, so this one runs before bpy's own.
atexit.register(free_caches)


def _depth_only(batches, view_proj):
    """Write the depth of `batches` and nothing else."""
    gpu.state.depth_test_set("LESS_EQUAL")
    gpu.state.depth_mask_set(True)
    gpu.state.color_mask_set(False, False, False, False)
    sh = shaders.get("flat").bind().set(view_proj=view_proj, color=(0.0, 0.0, 0.0, 0.0))
    for batch in batches:
        sh.draw(batch)
    gpu.state.color_mask_set(True, True, True, True)


def _occluder_depth(gscene, view_proj):
    """Depth of everything that is not a reflector, so the expensive reflection shader never
    runs for reflector pixels a target hides (the composite's coverage-renormalised lookup
    does not need them)."""
    _depth_only(gscene.appearance.values(), view_proj)


def _depth_prepass(gscene, view_proj):
    """Depth of every surface, so each reflect pass shades only where its reflector is the
    visible one."""
    _depth_only(list(gscene.reflectors.values()) + list(gscene.appearance.values()), view_proj)
    gpu.state.depth_mask_set(False)
