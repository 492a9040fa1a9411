"""§4.2: each slab's texture resolution, what it holds, and the GPU memory of them all."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, List

import numpy as np
from ..scene_arrays import CameraArrays, MeshArrays
from .planes import distance_to_plane
from .settings import EPS
from .visibility import BoundingVolume

if TYPE_CHECKING:
    from .plan import TargetPlan


# ---------------------------------------------------------------- §4.2 texture resolution
def default_psi(cam: CameraArrays) -> float:
    return cam.fov_y / cam.height


def texel_footprint(l_i: float, psi: float) -> float:
    """w_i = 2 l_i tan(ψ/2)."""
    return 2.0 * l_i * math.tan(psi / 2.0)


def next_pow2(x: float) -> int:
    if not np.isfinite(x) or x <= 1:
        return 1
    return 1 << int(math.ceil(math.log2(x) - 1e-9))


def texture_resolutions(cam, o_bar, bv, direction, offsets, psi, max_size):
    """Per slab: 2λ / w_i texels per side, next power of two, clamped to [8, max_size]."""
    l_eo = float(np.linalg.norm(cam.eye - o_bar))
    res, clamped = [], False
    for s in offsets[:-1]:
        w = texel_footprint(l_eo + distance_to_plane(o_bar, bv, direction, s), psi)
        want = next_pow2(2.0 * bv.radius / max(w, EPS * bv.radius))
        got = int(min(max(want, 8), max_size))
        clamped |= got < want
        res.append(got)
    return res, clamped



def slab_content_rects(mesh: MeshArrays, bv: BoundingVolume, direction, axis_u, axis_v,
                       offsets) -> np.ndarray:
    """Per slab, the uv rectangle (in the planes' [0,1]² square) of the triangles that reach
    it: conservative, so a ray whose crossing lies outside it sees nothing in that slab."""
    tris = mesh.triangles()
    tris = tris[np.all(np.isfinite(tris), axis=(1, 2))]
    rel = tris - bv.center
    s = rel @ direction
    u = rel @ axis_u / (2 * bv.radius) + 0.5
    v = rel @ axis_v / (2 * bv.radius) + 0.5
    smin, smax = s.min(axis=1), s.max(axis=1)
    pad = 1e-6 * bv.radius
    rects = np.tile(np.array([1.0, 1.0, 0.0, 0.0]), (len(offsets) - 1, 1))   # empty: min > max
    umin, umax, vmin, vmax = u.min(axis=1), u.max(axis=1), v.min(axis=1), v.max(axis=1)
    for i in range(len(offsets) - 1):
        hit = (smax >= offsets[i] - pad) & (smin <= offsets[i + 1] + pad)
        if hit.any():
            rects[i] = (umin[hit].min(), vmin[hit].min(), umax[hit].max(), vmax[hit].max())
    return np.clip(rects, 0.0, 1.0)


def occupied_slabs(mesh: MeshArrays, bv: BoundingVolume, direction, offsets) -> np.ndarray:
    """Which slabs any triangle of the mesh reaches (from the mesh's extent along R̄)."""
    s = ((mesh.triangles() - bv.center) @ direction)
    s = s[np.all(np.isfinite(s), axis=1)]
    tmin, tmax = np.sort(s.min(axis=1)), np.sort(s.max(axis=1))
    pad = 1e-6 * bv.radius
    near, far = offsets[:-1] - pad, offsets[1:] + pad
    # A slab is occupied unless every triangle ends before it or starts after it.
    ends_before = np.searchsorted(tmax, near, side="left")
    starts_after = len(tmin) - np.searchsorted(tmin, far, side="right")
    return (ends_before + starts_after) < len(tmin)


SAMPLE_TEXEL_BYTES = 24


def sample_texture_megabytes(targets: List[TargetPlan]) -> float:
    """GPU memory of all sample textures: every slab shares one texture array whose layers
    have the largest slab's size."""
    live = [t for t in targets if not t.skipped]
    if not live:
        return 0.0
    layers = sum(1 for t in live for r in t.resolutions if r)
    side = max(max(t.resolutions) for t in live)
    return layers * side * side * SAMPLE_TEXEL_BYTES / 2 ** 20


def fit_texture_budget(targets: List[TargetPlan], budget_mb: float) -> bool:
    """Halve the largest sample textures until all of them fit the budget. True if it bit."""
    bit = False
    while targets and sample_texture_megabytes(targets) > budget_mb:
        t = max((t for t in targets if not t.skipped), key=lambda t: max(t.resolutions))
        top = max(t.resolutions)
        if top <= 8:
            break
        t.resolutions = [r // 2 if r == top else r for r in t.resolutions]
        t.texture_clamped = bit = True
    return bit
