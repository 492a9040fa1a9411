"""Turns a Plan and the scene arrays into an image with Blender's gpu module.

Passes (DESIGN.md §8-§10):
  sample textures  one orthographic slab render per non-empty slab, into one texture array
  reflect          fused: one fragment pass over the reflector that loops over rays and slabs;
                   multi-pass: one reflect texture per sample ray, then its k-weighted blend
                   with the environment into an accumulator (the paper's structure); with
                   per_vertex, texture coordinates come from the vertices as in the paper
  composite        background (only with a world), targets and other meshes, reflectors

Never reads bpy.data. Every offscreen, framebuffer, texture and batch of a render is dropped
in `finally`; only compiled shaders are cached (see shaders.py).
"""
from __future__ import annotations

import atexit
import hashlib
import time
from typing import Dict, List

import gpu
import mathutils
import numpy as np
from gpu_extras.batch import batch_for_shader

from ..core import camera as cam_math
from ..core.planning import Plan
from ..core.scene_arrays import ROLE_REFLECTOR, SceneArrays
from . import compat, shaders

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


def read_rgba(fb, width: int, height: int) -> np.ndarray:
    """Framebuffer → (H, W, 4) float32 with row 0 = top."""
    buf = fb.read_color(0, 0, width, height, 4, 0, "FLOAT")
    # The Buffer exposes Fortran-order strides over C-order memory: read it in memory order.
    flat = np.ravel(np.asarray(buf), order="K")
    return np.array(flat.reshape(height, width, 4)[::-1])


def _sync(fb):
    """Wait for the GPU so the pass timings are honest (a 1-pixel read is a full flush)."""
    fb.read_color(0, 0, 1, 1, 4, 0, "FLOAT")


_live = {"offscreens": 0}     # offscreens allocated and not yet freed, for the leak test


def live_offscreens() -> int:
    return _live["offscreens"]


class _Scope:
    """Holds every GPU object of one render; `close` drops them all."""

    def __init__(self):
        self.offscreens = []
        self.objects = []

    def offscreen(self, w, h, fmt):
        try:
            off = gpu.types.GPUOffScreen(w, h, format=fmt)
        except Exception as exc:  # the driver refuses the size or runs out of memory
            raise RenderError(f"the GPU cannot allocate a {w}×{h} {fmt} buffer ({exc})") from exc
        self.offscreens.append(off)
        _live["offscreens"] += 1
        return off

    def keep(self, obj):
        self.objects.append(obj)
        return obj

    def close(self):
        for off in self.offscreens:
            off.free()
            _live["offscreens"] -= 1
        self.offscreens.clear()
        self.objects.clear()


class GpuScene:
    """Vertex batches of every mesh, positions relative to `origin` (float64 → float32)."""

    def __init__(self, scene: SceneArrays, scope: _Scope, origin: np.ndarray):
        app = shaders.get("appearance")
        refl = shaders.get("fused")
        self.appearance, self.reflectors, self.images = {}, {}, {}
        for mesh in scene.meshes:
            if mesh.triangle_count == 0:
                continue
            pos = np.nan_to_num((mesh.positions - origin).astype(np.float32), nan=0.0)
            if mesh.role == ROLE_REFLECTOR:
                self.reflectors[mesh.name] = scope.keep(batch_for_shader(
                    refl, "TRIS", {"pos": pos, "nrm": np.nan_to_num(mesh.normals.astype(np.float32))}))
                continue
            uv = mesh.uvs if mesh.uvs is not None else np.zeros((len(pos), 2), np.float32)
            self.appearance[mesh.name] = scope.keep(batch_for_shader(app, "TRIS", {
                "pos": pos, "col": np.nan_to_num(mesh.colors.astype(np.float32)),
                "uv": uv.astype(np.float32)}))
            if mesh.texture is not None:
                self.images[mesh.name] = scope.keep(wrapped_texture(mesh.texture))
        self.white = scope.keep(_image_texture(np.ones((1, 1, 4), np.float32)))

    def draw_appearance(self, name, view_proj):
        """A mesh's appearance; a reflector (another reflector's occluder in the radiance
        model's single bounce, planning.black_occluder) is drawn black."""
        batch = self.appearance.get(name)
        if batch is None:
            if name in self.reflectors:
                sh = shaders.get("flat")
                sh.bind()
                sh.uniform_float("view_proj", view_proj)
                sh.uniform_float("color", (0.0, 0.0, 0.0, 1.0))
                self.reflectors[name].draw(sh)
            return
        sh = shaders.get("appearance")
        sh.bind()
        sh.uniform_float("view_proj", view_proj)
        image = self.images.get(name)
        sh.uniform_int("use_image", 1 if image is not None else 0)
        sh.uniform_sampler("image", image if image is not None else self.white)
        batch.draw(sh)


def _slab_matrix(center, u, v, r, near, far, radius, origin) -> np.ndarray:
    """Orthographic camera on the plane: clip x, y = (x - c)·u/λ, (x - c)·v/λ; depth maps
    [near, far] along R̄ (nearest to the reflector first) onto [-1, 1]."""
    c = center - origin
    depth = max(far - near, 1e-12)
    m = np.zeros((4, 4))
    m[0, :3], m[0, 3] = u / radius, -(u @ c) / radius
    m[1, :3], m[1, 3] = v / radius, -(v @ c) / radius
    m[2, :3] = 2.0 * r / depth
    m[2, 3] = -2.0 * (r @ c) / depth - 2.0 * near / depth - 1.0
    m[3, 3] = 1.0
    return m


def render(scene: SceneArrays, plan: Plan, mode: str = "FUSED", progress=None, want_mask=False,
           supersample: int = 1):
    """Run every pass. Returns (rgba (H, W, 4) float32 row 0 = top, per-pass seconds, and
    the visible reflector pixels as a (H, W) bool mask when asked, else None)."""
    if mode not in MODES:
        raise RenderError(f"unknown mode {mode!r}; use one of {MODES}")
    cam = scene.camera
    width, height = int(cam.width), int(cam.height)
    origin = np.asarray(cam.eye, np.float64)
    max_size = gpu.capabilities.max_texture_size_get()
    if width > max_size or height > max_size:
        raise RenderError(f"{width}×{height} exceeds this GPU's maximum texture size {max_size}")
    timings: Dict[str, float] = {}
    scope = _Scope()
    gpu.state.blend_set("NONE")
    gpu.state.face_culling_set("NONE")
    try:
        t0 = time.perf_counter()
        gscene = GpuScene(scene, scope, origin)
        timings["upload"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        key = _slab_key(scene, plan)
        reuse = _slab_cache.get("key") == key
        slab_tex, layer_rows, target_rows, layer_size, slab_order = _sample_textures(
            scene, plan, gscene, scope, origin, progress, draw=not reuse)
        timings["sample_textures"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        levels = 1
        if plan.settings.use_mipmaps:
            levels = max(1, min(shaders.MIP_LEVELS, int(np.log2(max(layer_size, 1))) + 1))
        if reuse:
            slab_tex = _slab_cache["atlas"]
        else:
            _slab_cache.clear()
            slab_tex = _mip_atlas(slab_tex, layer_size,
                                  [int(r) for r in layer_rows[:, 0, 2]] if len(slab_order) else [],
                                  scope, levels)
            _slab_cache.update(key=key, atlas=slab_tex)
        timings["mip_levels"] = time.perf_counter() - t0
        reused_textures = reuse

        view_proj = _matrix(cam_math.view_projection(cam, origin))
        inv_view_proj = _matrix(np.linalg.inv(cam_math.view_projection(cam, origin)))
        eye = (0.0, 0.0, 0.0)
        layers_tex = scope.keep(_data_texture(layer_rows))
        # Each reflector traces its own targets' slab stacks (planned from its mirror rays).
        own = {rp.name: [j for j, t in enumerate(plan.active_targets) if t.reflector in ("", rp.name)]
               for rp in plan.reflectors}
        targets_tex = {name: scope.keep(_data_texture(target_rows[rows])) for name, rows in own.items()}
        target_count = {name: len(rows) for name, rows in own.items()}
        slab_order = {name: [(layer, rows.index(j)) for layer, j in slab_order if j in rows]
                      for name, rows in own.items()}
        world = scene.world
        env_tex = scope.keep(envmap_texture(world.envmap if world.envmap is not None
                                            else np.zeros((1, 1, 3), np.float32)))
        world_color = (*[float(c) * world.strength for c in world.color], float(world.strength))
        common_f = {"view_proj": view_proj, "eye": eye, "world_color": world_color,
                    "layer_size": float(layer_size)}
        common_i = {"use_envmap": int(world.envmap is not None),
                    "mip_levels": levels}
        common_s = {"slabs": slab_tex, "layers": layers_tex, "envmap": env_tex}
        spacing = {rp.name: float(rp.rays.spacing) for rp in plan.reflectors}
        refl_meshes = {m.name: m for m in scene.reflectors}
        ray_tex = {rp.name: scope.keep(_data_texture(np.concatenate(
            [rp.rays.directions, rp.rays.weights[:, None]], axis=1)[:, None, :]))
            for rp in plan.reflectors}
        ray_count = {rp.name: len(rp.rays.weights) for rp in plan.reflectors}

        # Reflections once per output pixel (the expensive pass), the direct view at k×k
        # samples per pixel so silhouettes are box-filtered as Mitsuba's are.
        k = max(int(supersample), 1)
        refl_tex = {}
        if gscene.reflectors:
            t0 = time.perf_counter()
            if mode == "MULTIPASS":
                accum = _multipass(gscene, plan, scope, width, height, common_f, common_i, common_s,
                                   ray_tex, ray_count, spacing, slab_order, progress, targets_tex,
                                   target_count)
                refl_tex = {name: off.texture_color for name, off in accum.items()}
                timings["reflect_and_blend"] = time.perf_counter() - t0
            else:
                fused = scope.offscreen(width, height, "RGBA32F")
                with fused.bind():
                    fb = gpu.state.active_framebuffer_get()
                    fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
                    _occluder_depth(gscene, view_proj)
                    gpu.state.depth_test_set("LESS_EQUAL")
                    gpu.state.depth_mask_set(True)
                    sh = shaders.get("fused_mip" if levels > 1 else "fused")
                    sh.bind()
                    for name, batch in gscene.reflectors.items():
                        tint = (*[float(c) for c in refl_meshes[name].tint], 1.0)
                        shaders.set_uniforms(sh, {**common_f, "tint": tint, "ray_spacing": spacing[name]},
                                             {**common_i, "ray_count": ray_count[name], "ray_index": 0,
                                              "target_count": target_count[name]},
                                             {**common_s, "rays": ray_tex[name], "targets": targets_tex[name]})
                        batch.draw(sh)
                    _sync(fb)
                refl_tex = {name: fused.texture_color for name in gscene.reflectors}
                timings["reflectors"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        final = scope.offscreen(width * k, height * k, "RGBA32F")
        with final.bind():
            fb = gpu.state.active_framebuffer_get()
            fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            if not world.is_black:
                gpu.state.depth_test_set("NONE")
                gpu.state.depth_mask_set(False)
                sh = shaders.get("background")
                sh.bind()
                shaders.set_uniforms(sh, {"inv_view_proj": inv_view_proj, "eye": eye,
                                          "world_color": world_color},
                                     {"use_envmap": common_i["use_envmap"]}, {"envmap": env_tex})
                scope.keep(batch_for_shader(sh, "TRI_STRIP", {"pos": [(-1, -1), (1, -1), (-1, 1), (1, 1)]})).draw(sh)
            gpu.state.depth_test_set("LESS_EQUAL")
            gpu.state.depth_mask_set(True)
            for name in gscene.appearance:
                gscene.draw_appearance(name, view_proj)
            sh = shaders.get("accumulate")
            sh.bind()
            for name, batch in gscene.reflectors.items():
                tint = (1.0, 1.0, 1.0, 1.0) if mode != "MULTIPASS" else \
                    (*[float(c) for c in refl_meshes[name].tint], 1.0)
                shaders.set_uniforms(sh, {"view_proj": view_proj, "eye": eye, "tint": tint,
                                          "inv_target_size": (1.0 / (width * k), 1.0 / (height * k))},
                                     samplers={"accum_tex": refl_tex[name]})
                batch.draw(sh)
            rgba = read_rgba(fb, width * k, height * k)
            mask = None
            if want_mask:
                # The depth buffer holds every surface: reflector fragments that pass EQUAL
                # are the visible reflector pixels.
                fb.clear(color=(0.0, 0.0, 0.0, 0.0))
                gpu.state.depth_test_set("LESS_EQUAL")
                gpu.state.depth_mask_set(False)
                sh = shaders.get("flat")
                sh.bind()
                sh.uniform_float("view_proj", view_proj)
                sh.uniform_float("color", (1.0, 1.0, 1.0, 1.0))
                for batch in gscene.reflectors.values():
                    batch.draw(sh)
                mask = read_rgba(fb, width * k, height * k)[..., 0]
        if k > 1:
            rgba = rgba.reshape(height, k, width, k, 4).mean(axis=(1, 3))
            if mask is not None:
                mask = mask.reshape(height, k, width, k).mean(axis=(1, 3))
        if mask is not None:
            mask = mask > 0.5
        timings["composite"] = time.perf_counter() - t0
        timings["sample_textures_reused"] = float(reused_textures)
        return rgba, timings, mask
    finally:
        gpu.state.depth_test_set("NONE")
        gpu.state.depth_mask_set(False)
        gpu.state.blend_set("NONE")
        gpu.state.color_mask_set(True, True, True, True)
        scope.close()


# Sample textures of the last render, reused while the targets, their planes and the
# texture sizes are unchanged (a camera move changes R̄ and so the key). Freed in unregister().
_slab_cache: Dict[str, object] = {}


def free_caches():
    _slab_cache.clear()


# A texture still alive when Blender tears its GPU context down crashes the process on exit;
# atexit handlers run last-registered first, so this one runs before bpy's own.
atexit.register(free_caches)


def _slab_key(scene: SceneArrays, plan: Plan):
    """Everything the sample textures depend on: each active target's geometry and
    appearance, its planes and resolutions, and the mip setting."""
    h = hashlib.blake2b(digest_size=16)
    by_name = {m.name: m for m in scene.meshes}
    for t in plan.active_targets:
        for name in t.members:
            mesh = by_name[name]
            for a in (mesh.positions, mesh.colors, mesh.uvs, mesh.texture):
                if a is not None:
                    h.update(np.ascontiguousarray(a).tobytes())
            h.update(name.encode())
        for a in (t.center, t.direction, t.axis_u, t.axis_v, t.offsets, np.asarray(t.resolutions),
                  t.radius):
            h.update(np.ascontiguousarray(a).tobytes())
        h.update((t.name + "\0" + t.reflector).encode())
    h.update(repr(plan.settings.use_mipmaps).encode())
    return h.hexdigest()


def _sample_textures(scene, plan: Plan, gscene: GpuScene, scope: _Scope, origin, progress, draw=True):
    """§4.3: every non-empty slab of every active target into one texture-array layer
    (with draw=False only the layer tables, for textures reused from the cache)."""
    active = plan.active_targets
    slabs = [(t, s) for t in active for s in t.slabs()]
    layer_size = max([res for _, (_, _, _, res) in slabs], default=8)
    max_layers = getattr(gpu.capabilities, "max_texture_layers_get", lambda: 256)()
    if len(slabs) > max_layers:
        raise RenderError(f"{len(slabs)} sample textures exceed this GPU's {max_layers} array layers;"
                          " lower max_planes or raise d_pix")
    n_layers = max(len(slabs), 1)
    target = None
    try:
        if draw:
            depth = scope.keep(gpu.types.GPUTexture((layer_size, layer_size), format="DEPTH_COMPONENT32F"))
            target = compat.LayeredTarget(layer_size, layer_size, n_layers, scope.keep, depth)
    except Exception as exc:
        raise RenderError(f"the GPU cannot allocate {n_layers} sample textures of {layer_size}² ({exc})") from exc
    layer_rows = np.zeros((n_layers, 2, 4), np.float32)
    target_rows = np.zeros((len(active), 6, 4), np.float32)
    order = []                                    # (distance from Ō, layer) for per-vertex mode
    layer = 0
    for j, t in enumerate(active):
        target_rows[j, 0, :3] = (layer, sum(1 for _ in t.slabs()), 1.0 / (2.0 * t.radius))
        target_rows[j, 1, :3] = t.center - origin
        target_rows[j, 2] = (*t.direction, t.offsets[0])
        target_rows[j, 3] = (*t.axis_u, t.offsets[-1])
        target_rows[j, 4, :3] = t.axis_v
        union = np.array([1.0, 1.0, 0.0, 0.0])
        base = float((t.center - t.o_bar) @ t.direction)
        for index, near, far, res in t.slabs():
            pad = 1e-5 * t.radius
            m = _slab_matrix(t.center, t.axis_u, t.axis_v, t.direction, near - pad, far + pad,
                             t.radius, origin)
            if draw:
                with target.layer(layer) as fb:
                    fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
                    gpu.state.viewport_set(0, 0, res, res)
                    gpu.state.depth_test_set("LESS_EQUAL")
                    gpu.state.depth_mask_set(True)
                    for name in t.members:          # a group's slab holds all its members
                        gscene.draw_appearance(name, _matrix(m))
            layer_rows[layer, 0, :3] = (near, far, res)
            # one texel wider than the triangles: bilinear reads reach that far
            rect = t.content_rects[index] + np.array([-1.0, -1.0, 1.0, 1.0]) / res
            layer_rows[layer, 1] = np.clip(rect, 0.0, 1.0)
            union = np.concatenate([np.minimum(union[:2], layer_rows[layer, 1, :2]),
                                    np.maximum(union[2:], layer_rows[layer, 1, 2:])])
            target_rows[j, 5] = union
            order.append((base + 0.5 * (near + far), layer, j))
            layer += 1
            if progress:
                progress("sample textures", layer / max(len(slabs), 1))
    gpu.state.depth_test_set("NONE")
    gpu.state.depth_mask_set(False)
    slab_order = [(l, j) for _, l, j in sorted(order, reverse=True)]   # back to front
    tex = target.finish() if target is not None else None
    return tex, layer_rows, target_rows, layer_size, slab_order


def _mip_atlas(level0, size: int, resolutions, scope: _Scope, levels: int):
    """Every slab's box-filtered mip chain in one array texture 2S × S (S = layer size):
    level 0 at x ∈ [0, S), level m ≥ 1 at x = S (2 - 2^(1-m)). One sampler and one read per
    level keep the lookups branch-free (Blender's Python gpu module makes single-level
    textures, so the chain is laid out by hand). Each level is filtered from level 0, so no
    pass reads the texture it writes."""
    n = max(len(resolutions), 1)
    try:
        atlas = compat.LayeredTarget(2 * size, size, n, scope.keep)
    except Exception as exc:
        raise RenderError(f"the GPU cannot allocate the mip atlas ({n} × {2 * size}×{size}) ({exc})") from exc
    sh = shaders.get("downsample")
    quad = scope.keep(batch_for_shader(sh, "TRI_STRIP", {"pos": [(-1, -1), (1, -1), (-1, 1), (1, 1)]}))
    gpu.state.depth_test_set("NONE")
    gpu.state.blend_set("NONE")
    for layer, res in enumerate(resolutions or [size]):
        with atlas.layer(layer) as fb:
            fb.clear(color=(0.0, 0.0, 0.0, 0.0))
            sh.bind()
            sh.uniform_float("src_size", float(size))
            sh.uniform_int("layer", layer)
            sh.uniform_sampler("src", level0)
            for m in range(levels):
                side = max(int(res) >> m, 1)
                x0 = 0 if m == 0 else int(round(size * (2.0 - 2.0 ** (1 - m))))
                gpu.state.viewport_set(x0, 0, side, side)
                sh.uniform_float("region", (float(x0), 0.0, float(res) / side, 0.0))
                quad.draw(sh)
    return atlas.finish()


def _multipass(gscene, plan, scope, width, height, common_f, common_i, common_s, ray_tex,
               ray_count, spacing, slab_order, progress, targets_tex, target_count) -> Dict[str, object]:
    """One reflect texture per sample ray (fragment or per-vertex coordinates), each blended
    with its weight and the environment into the reflector's accumulator."""
    per_vertex = plan.settings.per_vertex
    reflect = scope.offscreen(width, height, "RGBA16F")
    accum = {}
    total = sum(ray_count.values()) or 1
    done = 0
    for name, batch in gscene.reflectors.items():
        acc = accum[name] = scope.offscreen(width, height, "RGBA32F")
        own_i = {**common_i, "target_count": target_count[name]}
        own_s = {**common_s, "targets": targets_tex[name]}
        with acc.bind():
            fb = gpu.state.active_framebuffer_get()
            fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            _depth_prepass(gscene, common_f)
        with reflect.bind():
            fb = gpu.state.active_framebuffer_get()
            fb.clear(depth=1.0)
            _depth_prepass(gscene, common_f)
        for i in range(ray_count.get(name, 0)):
            with reflect.bind():
                fb = gpu.state.active_framebuffer_get()
                fb.clear(color=(0.0, 0.0, 0.0, 0.0))
                gpu.state.depth_test_set("LESS_EQUAL")
                gpu.state.depth_mask_set(False)
                if per_vertex:
                    gpu.state.blend_set("ALPHA_PREMULT")
                    sh = shaders.get("per_vertex")
                    sh.bind()
                    for layer, target in slab_order[name]:
                        shaders.set_uniforms(sh, {"view_proj": common_f["view_proj"], "eye": common_f["eye"],
                                                  "layer_size": common_f["layer_size"]},
                                             {"ray_index": i, "layer_index": layer, "target_index": target},
                                             {"slabs": common_s["slabs"], "layers": common_s["layers"],
                                              "targets": targets_tex[name], "rays": ray_tex[name]})
                        batch.draw(sh)
                    gpu.state.blend_set("NONE")
                else:
                    sh = shaders.get("reflect_mip" if common_i["mip_levels"] > 1 else "reflect")
                    sh.bind()
                    shaders.set_uniforms(sh, {**common_f, "tint": (1.0, 1.0, 1.0, 1.0),
                                              "ray_spacing": spacing[name]},
                                         {**own_i, "ray_count": ray_count[name], "ray_index": i},
                                         {**own_s, "rays": ray_tex[name]})
                    batch.draw(sh)
            with acc.bind():
                gpu.state.depth_test_set("LESS_EQUAL")
                gpu.state.depth_mask_set(False)
                gpu.state.blend_set("ADDITIVE_PREMULT")
                sh = shaders.get("blend")
                sh.bind()
                shaders.set_uniforms(sh, {**common_f, "tint": (1.0, 1.0, 1.0, 1.0)},
                                     {**own_i, "ray_count": ray_count[name], "ray_index": i},
                                     {**own_s, "rays": ray_tex[name], "reflect_tex": reflect.texture_color})
                batch.draw(sh)
                gpu.state.blend_set("NONE")
            done += 1
            if progress:
                progress("reflect textures", done / total)
        with acc.bind():
            # Coverage for the composite's renormalised lookup: alpha 1 where this
            # reflector is the visible one.
            gpu.state.blend_set("NONE")
            gpu.state.depth_test_set("LESS_EQUAL")
            gpu.state.depth_mask_set(False)
            gpu.state.color_mask_set(False, False, False, True)
            sh = shaders.get("flat")
            sh.bind()
            sh.uniform_float("view_proj", common_f["view_proj"])
            sh.uniform_float("color", (0.0, 0.0, 0.0, 1.0))
            batch.draw(sh)
            gpu.state.color_mask_set(True, True, True, True)
            _sync(gpu.state.active_framebuffer_get())
    gpu.state.depth_test_set("NONE")
    return accum


def _depth_only(batches, view_proj):
    """Write the depth of `batches` and nothing else."""
    gpu.state.depth_test_set("LESS_EQUAL")
    gpu.state.depth_mask_set(True)
    gpu.state.color_mask_set(False, False, False, False)
    sh = shaders.get("flat")
    sh.bind()
    sh.uniform_float("view_proj", view_proj)
    sh.uniform_float("color", (0.0, 0.0, 0.0, 0.0))
    for batch in batches:
        batch.draw(sh)
    gpu.state.color_mask_set(True, True, True, True)


def _occluder_depth(gscene, view_proj):
    """Depth of everything that is not a reflector, so the expensive reflection shader never
    runs for reflector pixels a target hides (the composite's coverage-renormalised lookup
    does not need them)."""
    _depth_only(gscene.appearance.values(), view_proj)


def _depth_prepass(gscene, common_f):
    """Depth of every surface, so each reflect pass shades only where its reflector is the
    visible one."""
    _depth_only(list(gscene.reflectors.values()) + list(gscene.appearance.values()),
                common_f["view_proj"])
    gpu.state.depth_mask_set(False)
