"""The lit model's lights on the GPU: the lights' uniform block and their shadow maps.

Every light that casts a shadow gets one row of the shadow atlas (an R32F texture, tiles of
shaders.SHADOW_MAP_SIZE²): a sun one tile, an orthographic view along its direction fitted
to the scene's bounds; a point or spot light six, the faces of a cube around it. Each texel
holds the light-space distance of the nearest surface (along the sun's direction, or from the
light), which shaders.LIGHTING compares with the shading point's. Every mesh casts, the
reflectors included. An unlit scene gets an empty block and a 1 × 1 atlas, so the appearance
shader binds the same resources either way.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import gpu
import numpy as np

from ..core import lights as light_model
from ..core.scene_arrays import SceneArrays
from . import layout, shaders

FAR = 1e30          # the atlas's clear value: nothing between the light and the point


@dataclass
class ShadowSet:
    block: object                 # GPUUniformBuf: shaders.LIGHTS_BLOCK
    atlas: object                 # GPUTexture R32F
    lit: bool                     # the scene uses the lit model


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


def sun_matrix(direction: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """(view-projection, texel size) of an orthographic view along -direction (the way the
    light travels) holding the box [lo, hi], origin-relative coordinates."""
    rot = _look_at(-direction)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    local = corners @ rot.T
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
    return proj @ _view(rot, np.zeros(3)), side / shaders.SHADOW_MAP_SIZE


CUBE_AXES = np.array([(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)], float)


def cube_matrices(position: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """(6 view-projections, texel size at unit distance) of 90° views along ±x, ±y, ±z (the
    order the shader picks a face in) from `position`, reaching the box [lo, hi]."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    far = max(float(np.max(np.linalg.norm(corners - position, axis=1))) * 1.01, 1e-3)
    # standard depth: its resolution at distance d is about 6e-8 d² / near, 1e-3 keeps it to
    # a millimetre per metre of `far`; casters nearer the light than that are not seen
    near = max(far * 1e-3, 1e-6)
    proj = np.zeros((4, 4))
    proj[0, 0] = proj[1, 1] = 1.0                  # tan(45°) = 1
    proj[2, 2] = -(far + near) / (far - near)
    proj[2, 3] = -2.0 * far * near / (far - near)
    proj[3, 2] = -1.0
    mats = [proj @ _view(_look_at(axis), position) for axis in CUBE_AXES]
    return mats, 2.0 / shaders.SHADOW_MAP_SIZE


def block_rows(scene: SceneArrays, origin: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """(the uniform block's floats, each shadowed light's face matrices) for the scene's
    lights, origin-relative; [lo, hi] bounds every mesh."""
    lighting = scene.lighting
    lights = list(lighting.lights)[:light_model.MAX_LIGHTS] if lighting is not None else []
    rows = layout.LIGHTS.rows(light_model.MAX_LIGHTS)
    faces = []
    L = layout.LIGHTS
    for i, light in enumerate(lights):
        shadow = bool(lighting.shadows and light.shadow)
        pos = np.asarray(light.position, np.float64) - origin
        if light.kind == light_model.KIND_SUN:
            m, texel = sun_matrix(light.direction, lo, hi)
            mats = [m]
        else:
            mats, texel = cube_matrices(pos, lo, hi)
        L.set(rows, i, "HEAD", (light.kind, float(shadow), light.spot_cos, min(light.spot_smooth, 1e30)))
        L.set(rows, i, "COLOR", (*light.color, texel))
        L.set(rows, i, "POSITION", (*pos, i))
        L.set(rows, i, "DIRECTION", (*light.direction, len(mats)))
        L.set(rows, i, "HIGHLIGHT", (float(light.highlight),))
        for f, m in enumerate(mats):
            for c in range(4):
                L.set(rows, i, f"FACE{f}_{c}", m[:, c])
        faces.append(mats if shadow else [])
    head = np.zeros(8, np.float32)
    head[0] = len(lights)
    if lighting is not None:
        head[1:4] = lighting.ambient
    head[4] = shaders.SHADOW_MAP_SIZE
    return np.concatenate([head, rows.ravel()]), faces


def build(frame_scope, scene: SceneArrays, origin: np.ndarray, casters, float_buffer) -> ShadowSet:
    """The lights' block and atlas: every batch in `casters` drawn into each shadowed light's
    tiles. `frame_scope` is the render's renderer._Scope (it owns what is made here)."""
    if scene.lighting is None:
        block = frame_scope.keep(gpu.types.GPUUniformBuf(float_buffer(
            np.zeros(8 + layout.LIGHTS.width * 4 * light_model.MAX_LIGHTS, np.float32))))
        return ShadowSet(block, frame_scope.texture(1, 1, "R32F"), False)
    bounds = [m.bounds() for m in scene.meshes if m.triangle_count]
    lo = np.min([b[0] for b in bounds], axis=0) - origin
    hi = np.max([b[1] for b in bounds], axis=0) - origin
    data, faces = block_rows(scene, origin, lo, hi)
    block = frame_scope.keep(gpu.types.GPUUniformBuf(float_buffer(data)))
    size = shaders.SHADOW_MAP_SIZE
    if not any(faces):
        return ShadowSet(block, frame_scope.texture(1, 1, "R32F"), True)
    width = size * max(len(f) for f in faces)
    height = size * len(faces)
    atlas = frame_scope.texture(width, height, "R32F")
    depth = frame_scope.texture(width, height, "DEPTH_COMPONENT32F")
    fb = frame_scope.keep(gpu.types.GPUFrameBuffer(depth_slot=depth, color_slots=atlas))
    sh = shaders.get("shadow")
    with fb.bind():
        fb.clear(color=(FAR, FAR, FAR, 1.0), depth=1.0)
        gpu.state.depth_test_set("LESS_EQUAL")
        gpu.state.depth_mask_set(True)
        sh.bind()
        light_list = scene.lighting.lights
        for i, mats in enumerate(faces):
            light = light_list[i]
            if light.kind == light_model.KIND_SUN:
                ref = (*light.direction, 0.0)
            else:
                ref = (*(np.asarray(light.position) - origin), 1.0)
            for f, m in enumerate(mats):
                gpu.state.viewport_set(f * size, i * size, size, size)
                sh.set(view_proj=_as_matrix(m), light_ref=tuple(float(c) for c in ref))
                for batch in casters:
                    sh.draw(batch)
        gpu.state.depth_test_set("NONE")
        gpu.state.depth_mask_set(False)
    return ShadowSet(block, atlas, True)


def _as_matrix(m: np.ndarray):
    import mathutils
    return mathutils.Matrix([list(row) for row in m])
