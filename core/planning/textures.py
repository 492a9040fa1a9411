"""§4.2: each slab's texture resolution, what it holds, and the GPU memory of them all."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, List

import numpy as np
from ..camera import ray_footprint
from ..scene_arrays import CameraArrays, MeshArrays, face_cross
from .planes import distance_to_plane
from .projection import projected_uv
from .settings import EPS
from .visibility import BoundingVolume

if TYPE_CHECKING:
    from .plan import TargetPlan


# ---------------------------------------------------------------- §4.2 texture resolution
def default_psi(cam: CameraArrays) -> float:
    return cam.pixel_angle


def texel_footprint(l_i: float, psi: float) -> float:
    """w_i = 2 l_i tan(ψ/2) (a perspective camera's; camera.ray_footprint takes either)."""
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
        w = ray_footprint(cam, l_eo + distance_to_plane(o_bar, bv, direction, s), psi)
        want = next_pow2(2.0 * bv.radius / max(w, EPS * bv.radius))
        got = int(min(max(want, 8), max_size))
        clamped |= got < want
        res.append(got)
    return res, clamped



@dataclass
class SlabContents:
    """What each slab of a stack holds, from the triangles that reach it."""
    rects: np.ndarray      # (slabs, 4) uv rectangle (umin, vmin, umax, vmax) in the planes' [0,1]² square
    depths: np.ndarray     # (slabs,) offset along R̄ where its rays are read: its middle, or with
    #                        at_faces the area-weighted mean depth of the triangles' parts inside it
    areas: np.ndarray      # (slabs,) the weight of that mean: the triangles' area inside it (0 without at_faces)


def slab_contents(mesh: MeshArrays, bv: BoundingVolume, direction, axis_u, axis_v,
                  offsets, at_faces: bool = False, eye=None) -> SlabContents:
    """Per slab, the uv rectangle of the triangles' parts inside it (conservative, so a ray whose
    crossing lies outside it sees nothing in that slab) and the depth where a ray reads it.
    With `at_faces` (planes along a flat target's face) that is the depth of what it holds,
    the face itself: a wall's slab is thin, but the floor's rays meet it at a slant, and half
    the slab off is tan θ times that sideways. Otherwise its middle: a box's faces along the
    planes would be read exactly, and its sides, edge-on in every slab's texture, vanish;
    read at the middle, each face's image stands in for the sides half a slab deep. The
    rectangles are of the slab's texture: projected from `eye` (E' or an apex,
    projection.slab_eye) onto the plane at that depth, or along R̄."""
    tris = mesh.triangles()
    tris = tris[np.all(np.isfinite(tris), axis=(1, 2))]
    rel = tris - bv.center
    s = rel @ direction
    smin, smax = _corner_range(s)
    pad = 1e-6 * bv.radius
    n = len(offsets) - 1
    rects = np.tile(np.array([1.0, 1.0, 0.0, 0.0]), (n, 1))   # empty: min > max
    depths = 0.5 * (offsets[:-1] + offsets[1:])
    areas = np.zeros(n)
    # each triangle's run of slabs [first, last]: it reaches slab i where it ends after the
    # slab's near plane and starts before its far one
    first = np.searchsorted(offsets[1:] + pad, smin, side="left")
    last = np.minimum(np.searchsorted(offsets[:-1] - pad, smax, side="right") - 1, n - 1)
    counts = np.maximum(last - first + 1, 0)
    if counts.sum() == 0:
        return SlabContents(rects, depths, areas)
    tri = np.repeat(np.arange(len(first)), counts)
    slab = first[tri] + np.arange(len(tri)) - np.repeat(np.cumsum(counts) - counts, counts)
    order = np.argsort(slab, kind="stable")
    slab, tri = slab[order], tri[order]
    if at_faces:
        _face_depths(rel, smin, smax, tri, slab, offsets, pad, depths, areas)
    # the slab's texture holds its triangles' parts inside it, projected onto its read depth:
    # each part's corners (in perspective w > 0 over the whole target, so they bound it),
    # clipped a little wider than the range the renderer draws (it pads it by 1e-5 λ)
    corners, inside = _clipped_corners(rel[tri], s[tri], offsets[slab] - 20 * pad, offsets[slab + 1] + 20 * pad)
    # only the corners that bound a part, each with its slab (in slab order, as the parts are)
    part, k = np.nonzero(inside)
    if len(part):
        at = slab[part]
        eye_rel = None if eye is None else np.asarray(eye, np.float64) - bv.center
        uv = projected_uv(corners[part, k], eye_rel, axis_u, axis_v, direction, depths[at], bv.radius)
        starts, held = _runs(at)
        rects[held, :2] = np.minimum.reduceat(uv, starts, axis=0)
        rects[held, 2:] = np.maximum.reduceat(uv, starts, axis=0)
    return SlabContents(np.clip(rects, 0.0, 1.0), depths, areas)


def read_reach(t: "TargetPlan", mipmapped: bool) -> float:
    """How far outside its box B a ray's lookup in the target's slabs can lie and still read
    what they hold. A slab is read at one depth, so content up to the rest of its thickness
    away shows there (drawn from an eye, along the eye's ray through the texel: farther by
    1 / cos of that ray's angle to R̄), and a bilinear read reaches a texel (2λ / res) round,
    counted twice; a mip-mapped lookup's footprint may cover the square (2λ)."""
    if mipmapped:
        return 2.0 * t.radius
    slabs = list(t.slabs())
    if not slabs:
        return 0.0
    index, near, far, res = (np.array(c, np.float64) for c in zip(*slabs))
    depth = 0.5 * (near + far) if t.content_depths is None else np.asarray(t.content_depths, np.float64)[index.astype(int)]
    along = np.maximum(np.maximum(depth - near, far - depth), 0.0)
    if t.eye is not None:
        along = along / _eye_cos(t, depth)
    return float((along + 4.0 * t.radius / np.maximum(res, 1.0)).max())


#: the least cos read_reach divides by (an eye seeing a slab's square edge-on)
MIN_EYE_COS = 1e-3


def _eye_cos(t: "TargetPlan", depth: np.ndarray) -> np.ndarray:
    """(S,) per read depth, the least cos, over the corners of the planes' square there, of
    the angle between the eye's ray to the corner and R̄."""
    lam = t.radius
    square = np.array([su * lam * t.axis_u + sv * lam * t.axis_v for su in (-1, 1) for sv in (-1, 1)])
    to = (t.center - np.asarray(t.eye, np.float64) + depth[:, None, None] * t.direction) + square  # (S, 4, 3)
    cos = (to @ t.direction) / np.maximum(np.linalg.norm(to, axis=2), EPS)
    return np.maximum(cos.min(axis=1), MIN_EYE_COS)


#: a triangle's edges, as corner pairs
_EDGES = np.array([[0, 1], [1, 2], [2, 0]])


def _clipped_corners(tris: np.ndarray, s: np.ndarray, near: np.ndarray, far: np.ndarray):
    """(corners (P, 9, 3), inside (P, 9)) of each triangle's part between offsets near and far
    along R̄ (s: its corners' offsets, (P, 3)): its corners inside the range, and where each
    edge crosses either bound. A part wholly inside keeps its three corners."""
    a, b = tris[:, _EDGES[:, 0]], tris[:, _EDGES[:, 1]]            # (P, 3, 3) edge ends
    sa, sb = s[:, _EDGES[:, 0]], s[:, _EDGES[:, 1]]
    ds = sb - sa
    crosses = np.abs(ds) > 0
    points, valid = [tris], [(s >= near[:, None]) & (s <= far[:, None])]
    for bound in (near, far):
        t = (bound[:, None] - sa) / np.where(crosses, ds, np.inf)
        points.append(a + t[..., None] * (b - a))
        valid.append((t >= 0.0) & (t <= 1.0) & crosses)
    return np.concatenate(points, axis=1), np.concatenate(valid, axis=1)


def _corner_range(s: np.ndarray):
    """(min, max) over each triangle's three corners of s (T, 3), by hand: a ufunc's reduce
    over an axis of 3 is several times slower."""
    a, b, c = s[:, 0], s[:, 1], s[:, 2]
    return np.minimum(np.minimum(a, b), c), np.maximum(np.maximum(a, b), c)


def _runs(keys: np.ndarray):
    """(starts, values) of the runs of equal values in sorted `keys`, for ufunc.reduceat."""
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    return starts, keys[starts]


def _face_depths(rel, smin, smax, tri, slab, offsets, pad, depths, areas):
    """slab_contents' at_faces depths (filled in place): per slab the area-weighted mean depth
    of its triangles' parts inside it (tri, slab: the parts, in slab order)."""
    starts, rows = _runs(slab)
    # a triangle's share of its area inside the slab: the share of its depth range there
    # (exact for area spread evenly over the range; all of it for one parallel to the planes)
    lo = np.maximum(smin[tri], offsets[slab])
    hi = np.minimum(smax[tri], offsets[slab + 1])
    span = smax[tri] - smin[tri]
    share = np.where(span > pad, np.clip(hi - lo, 0.0, None) / np.maximum(span, pad), 1.0)
    area = 0.5 * np.linalg.norm(face_cross(rel), axis=1)
    w = area[tri] * share
    mid = np.clip(0.5 * (lo + hi), offsets[slab], offsets[slab + 1])
    areas[rows] = np.add.reduceat(w, starts)
    weighted = np.add.reduceat(w * mid, starts)
    held = areas[rows] > 0
    depths[rows[held]] = weighted[held] / areas[rows[held]]


def occupied_slabs(mesh: MeshArrays, bv: BoundingVolume, direction, offsets) -> np.ndarray:
    """Which slabs any triangle of the mesh reaches (from the mesh's extent along R̄)."""
    s = ((mesh.triangles() - bv.center) @ direction)
    s = s[np.all(np.isfinite(s), axis=1)]
    tmin, tmax = (np.sort(x) for x in _corner_range(s))
    pad = 1e-6 * bv.radius
    near, far = offsets[:-1] - pad, offsets[1:] + pad
    # A slab is occupied unless every triangle ends before it or starts after it.
    ends_before = np.searchsorted(tmax, near, side="left")
    starts_after = len(tmin) - np.searchsorted(tmin, far, side="right")
    return (ends_before + starts_after) < len(tmin)


@dataclass(frozen=True)
class Tile:
    """Where one slab's texture lies in the sample-texture array: its layer and the texel
    offset of its res × res square in that layer."""
    layer: int
    x: int
    y: int


@dataclass
class SlabPacking:
    """The slabs' squares packed into one texture array of `layers` layers of
    layer_size² (the largest slab's side): a layer holds (layer_size / res)² slabs of one
    resolution, so the array's memory follows the texels the slabs have, not the slab count
    times the largest (tiles[i] is slab i's place, in the order given)."""
    layer_size: int
    layers: int
    tiles: List[Tile]


def pack_slabs(resolutions: List[int], tiled: bool = True) -> SlabPacking:
    """Pack slabs of these resolutions (powers of two, 0 = no texture: no tile, None) into
    layers of the largest: largest first, each resolution's slabs filling rows of
    consecutive layers of their own. `tiled` False: one slab per layer (the mip atlas
    builds each layer's levels from its corner)."""
    side = max([r for r in resolutions if r], default=8)
    tiles: List = [None] * len(resolutions)
    layer = 0
    by_size = sorted({r for r in resolutions if r}, reverse=True)
    for res in by_size:
        per_row = side // res if tiled else 1
        per_layer = per_row * per_row
        slot = 0
        for i, r in enumerate(resolutions):
            if r != res:
                continue
            if slot == per_layer:
                layer, slot = layer + 1, 0
            tiles[i] = Tile(layer, (slot % per_row) * res, (slot // per_row) * res)
            slot += 1
        layer += 1
    return SlabPacking(side, layer, tiles)


def slab_packing(resolutions: List[int], use_mipmaps: bool) -> SlabPacking:
    """How the renderer packs these slabs: several to a layer, or with mip-mapped lookups one
    a layer (the atlas builds each layer's levels from its corner). The one place that
    decides, for the renderer, the stats and the texture budget alike."""
    return pack_slabs(resolutions, tiled=not use_mipmaps)


def slab_resolutions(targets: List[TargetPlan]) -> List[int]:
    """Every drawn slab's texture side, target by target, in slab order (the renderer's
    layer table)."""
    return [r for t in targets if not t.skipped for r in t.resolutions if r]


#: GPU bytes per texel: the RGBA16F array the slabs are drawn into (gpu_passes/compat.FORMAT);
#: with mip-mapped lookups also its 2S × S RGBA16F atlas of levels, one slab a layer.
LEVEL0_TEXEL_BYTES = 8
MIP_TEXEL_BYTES = 24


def _array_megabytes(resolutions: List[int], use_mipmaps: bool) -> float:
    p = slab_packing(resolutions, use_mipmaps)
    per_texel = MIP_TEXEL_BYTES if use_mipmaps else LEVEL0_TEXEL_BYTES
    return p.layers * p.layer_size * p.layer_size * per_texel / 2 ** 20


def sample_texture_megabytes(targets: List[TargetPlan], use_mipmaps: bool) -> float:
    """GPU memory of all sample textures: the slabs packed into one texture array
    (slab_packing; with mip-mapped lookups one slab a layer, and the atlas of their levels)."""
    return _array_megabytes(slab_resolutions(targets), use_mipmaps)


#: Budget fitting merges a stack's slabs down to this many planes at the fewest.
MIN_BUDGET_PLANES = 4


def merge_slab_pairs(t: "TargetPlan") -> None:
    """Halve a stack's planes on purpose: every other inner plane goes, each pair of slabs
    becomes one (its texture the finer of the two, its content the union)."""
    n = t.slab_count
    keep = list(range(0, n, 2)) + [n]
    res = [max(t.resolutions[i:i + 2]) for i in range(0, n, 2)]
    rects = t.content_rects
    merged = np.array([[rects[i:i + 2, 0].min(), rects[i:i + 2, 1].min(),
                        rects[i:i + 2, 2].max(), rects[i:i + 2, 3].max()] for i in range(0, n, 2)])
    if t.eye is not None:
        # projected from the eye onto each slab's own depth, the pair's rectangles do not bound
        # the merged slab's image: the whole square (the walk reads it wherever a ray crosses)
        merged[:] = (0.0, 0.0, 1.0, 1.0)
    if t.content_depths is not None:
        # the pair's content depth: the mean of both, by the area each holds
        d, a = t.content_depths, t.content_areas
        pairs = [slice(i, i + 2) for i in range(0, n, 2)]
        t.content_areas = np.array([a[p].sum() for p in pairs])
        t.content_depths = np.array([(d[p] * a[p]).sum() / a[p].sum() if a[p].sum() > 0
                                     else 0.5 * (t.offsets[p.start] + t.offsets[min(p.stop, n)])
                                     for p in pairs])
    t.offsets = t.offsets[keep]
    t.resolutions, t.content_rects = res, merged
    t.empty_slabs = sum(1 for r in res if r == 0)


#: A stack's planes halved counts as this many texture halvings (measured on the box room
#: at 512², docs/tuning.md: merging the walls' planes cost more FLIP than halving textures).
MERGE_COST = 2
#: fit_texture_budget tries at most this many halvings of the finest textures.
MAX_BUDGET_HALVINGS = 12


def _halve_finest(stacks: List[List[int]]) -> int:
    """Halve every layer of the largest side (lists of slab resolutions, in place); returns
    that side (0 when nothing is left above 8 texels)."""
    side = max((max(r) for r in stacks if r), default=0)
    if side <= 8:
        return 0
    for r in stacks:
        r[:] = [x // 2 if x == side else x for x in r]
    return side


def _merged_pairs(res: List[int]) -> List[int]:
    return [max(res[i:i + 2]) for i in range(0, len(res), 2)]


def _plan_fit(stacks: List[List[int]], budget_mb: float, halvings: int, use_mipmaps: bool):
    """(max doublings, memory, order of merged stacks) for `halvings` of the finest
    textures, then the deepest stack merged until the budget holds; None if it cannot."""
    trial = [list(r) for r in stacks]
    for _ in range(halvings):
        if not _halve_finest(trial):
            return None
    merges = [0] * len(trial)
    order = []
    mb = lambda: _array_megabytes([x for r in trial for x in r if x], use_mipmaps)
    while mb() > budget_mb:
        deep = max(range(len(trial)), key=lambda i: len(trial[i]))
        if len(trial[deep]) <= MIN_BUDGET_PLANES:
            return None
        trial[deep] = _merged_pairs(trial[deep])
        merges[deep] += 1
        order.append(deep)
    return max([halvings] + [MERGE_COST * m for m in merges]), mb(), order


def fit_texture_budget(targets: List["TargetPlan"], budget_mb: float, use_mipmaps: bool) -> List[str]:
    """Make all sample textures (sample_texture_megabytes) fit `budget_mb`. Two things can
    give: the finest textures halved (the array's layers have the largest slab's size) or a stack's every
    other plane dropped (its slabs merged in pairs). Each doubles an error in image pixels,
    the texel or the slab thickness that parallax reads across, so of every number of
    halvings, each followed by merging the deepest stack until the budget holds, the plan
    with the fewest doublings is taken (a merge counting MERGE_COST; then the one keeping
    more memory).
    Returns what was given up, one line per target, and records it (TargetPlan.given_up)."""
    live = [t for t in targets if not t.skipped]
    if not live or sample_texture_megabytes(live, use_mipmaps) <= budget_mb:
        return []
    stacks = [list(t.resolutions) for t in live]
    plans = [(p, k) for k in range(MAX_BUDGET_HALVINGS + 1)
             for p in [_plan_fit(stacks, budget_mb, k, use_mipmaps)] if p is not None]
    if not plans:
        return []
    (_, _, order), halvings = min(plans, key=lambda pk: (pk[0][0], -pk[0][1]))
    for _ in range(halvings):
        side = max(max(t.resolutions) for t in live)
        for t in live:
            if side in t.resolutions:
                t.resolutions = [r // 2 if r == side else r for r in t.resolutions]
                t.texture_clamped = True
                t.given_up.append(f"textures {side} → {side // 2} px")
    for i in order:
        before = live[i].slab_count
        merge_slab_pairs(live[i])
        live[i].given_up.append(f"planes {before} → {live[i].slab_count}")
    for t in live:
        t.given_up = _squeeze(t.given_up)
    return [f"{t.name}: {', '.join(t.given_up)}" for t in live if t.given_up]


def _squeeze(steps: List[str]) -> List[str]:
    """'planes 32 → 16', 'planes 16 → 8' → 'planes 32 → 8' (and alike for textures): each
    kind from its first value to its last."""
    first, last = {}, {}
    for step in steps:               # "<kind> <from> → <to>[ px]"
        kind, start, _, rest = step.split(" ", 3)
        first.setdefault(kind, start)
        last[kind] = rest
    return [f"{kind} {first[kind]} → {last[kind]}" for kind in first]
