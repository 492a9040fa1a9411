"""Many targets share a few slab stacks: clustering of their bounding boxes."""
from __future__ import annotations

from typing import List

import numpy as np

from ..scene_arrays import ROLE_TARGET, MeshArrays
from .parts import row_ids


# ------------------------------------------------------------------- grouping of targets
def _merged_radius(lo_a, hi_a, lo_b, hi_b) -> np.ndarray:
    """λ of the AABB holding both boxes (broadcasting over the leading axes)."""
    return 0.5 * np.linalg.norm(np.maximum(hi_a, hi_b) - np.minimum(lo_a, lo_b), axis=-1)


GROUPING_UNITS = 256      # more targets than this are first binned on a grid (the pairwise step is O(n²))

#: A slab stack that several targets share has its planes' spacing and its texels' footprint
#: this much finer than one target's: its members are small beside the stack, and objects
#: standing close together on a reflector are seen in it mostly where they touch it, sharp.
#: At one target's fineness 1,000 boxes on a floor were 12–44 % too bright where their floor
#: is dim (docs/tuning.md).
GROUP_FINENESS = 0.5


def group_targets(bounds: List[tuple], max_groups: int) -> List[List[int]]:
    """Nearby targets share one bounding volume and one slab stack, so one reflector pass
    takes any number of them: agglomerative clustering of the targets' AABBs into at most
    `max_groups` groups, always merging the two groups whose union has the smallest λ (the
    sample textures of a group grow with λ², and their slab count with its depth). With no
    more targets than groups each keeps its own. Returns lists of indices into `bounds`,
    each sorted, groups in order of their first member."""
    n = len(bounds)
    max_groups = max(int(max_groups), 1)
    if n <= max_groups:
        return [[i] for i in range(n)]
    lo = np.array([b[0] for b in bounds], float)
    hi = np.array([b[1] for b in bounds], float)
    groups = [[i] for i in range(n)]
    if n > GROUPING_UNITS:
        # Bin the centres on a grid of about GROUPING_UNITS cells first; each occupied cell
        # starts as one group.
        c = (lo + hi) / 2
        span = np.maximum(c.max(axis=0) - c.min(axis=0), 1e-12)
        cell = np.maximum(span / np.ceil(GROUPING_UNITS ** (1 / 3)), span.max() * 1e-9)
        inverse = row_ids(np.floor((c - c.min(axis=0)) / cell).astype(np.int64))
        # each cell's members in index order (a stable sort by cell), and its box
        order = np.argsort(inverse, kind="stable")
        starts = np.flatnonzero(np.r_[True, np.diff(inverse[order]) > 0])
        groups = [list(g) for g in np.split(order, starts[1:])]
        lo = np.minimum.reduceat(lo[order], starts)
        hi = np.maximum.reduceat(hi[order], starts)
    m = len(groups)
    alive = np.ones(m, bool)
    cost = _merged_radius(lo[:, None], hi[:, None], lo[None], hi[None])
    np.fill_diagonal(cost, np.inf)
    # Each row's minimum, kept up to date: a merge only grows λ, so only the rows whose
    # minimum was one of the two merged groups need it again (O(m²) in all, not O(m³)).
    rarg = np.argmin(cost, axis=1)
    rmin = cost[np.arange(m), rarg]
    for _ in range(m - max_groups):
        a = int(np.argmin(rmin))
        a, b = min(a, int(rarg[a])), max(a, int(rarg[a]))
        groups[a] += groups[b]
        groups[b] = []
        lo[a], hi[a] = np.minimum(lo[a], lo[b]), np.maximum(hi[a], hi[b])
        alive[b] = False
        cost[b, :] = cost[:, b] = np.inf
        row = _merged_radius(lo[a], hi[a], lo, hi)
        row[~alive] = np.inf
        row[a] = np.inf
        cost[a, :] = cost[:, a] = row
        stale = np.flatnonzero(alive & ((rarg == a) | (rarg == b)))
        stale = np.union1d(stale, [a])
        rarg[stale] = np.argmin(cost[stale], axis=1)
        rmin[stale] = cost[stale, rarg[stale]]
        rmin[b] = np.inf
    return sorted(sorted(int(i) for i in g) for g in groups if g)


# The 12 triangles of a box, as indices into its corners (bit 0: x, bit 1: y, bit 2: z at hi).
BOX_TRIANGLES = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                          [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]])


def box_triangles(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(12M, 3, 3) the triangles of M boxes [lo, hi] ((M, 3) each)."""
    bits = (np.arange(8)[:, None] >> np.arange(3)[None, :]) & 1          # (8, 3)
    corners = np.where(bits[None].astype(bool), hi[:, None, :], lo[:, None, :])   # (M, 8, 3)
    return corners[:, BOX_TRIANGLES].reshape(-1, 3, 3)


def group_proxy(name: str, meshes: List[MeshArrays]) -> MeshArrays:
    """What a group's slab stack is planned on: its members' bounding boxes as triangles.
    Planning reads only geometry, and the boxes hold their members, so the planes, the
    occupied slabs and their content rectangles stay conservative; a thousand small objects
    then plan as 12 000 triangles instead of their own hundreds of thousands. The renderer
    draws each member, with its own appearance."""
    bounds = [m.bounds() for m in meshes if m.triangle_count]
    lo = np.array([b[0] for b in bounds], np.float64).reshape(-1, 3)
    hi = np.array([b[1] for b in bounds], np.float64).reshape(-1, 3)
    pos = box_triangles(lo, hi).reshape(-1, 3)
    zeros = np.zeros(pos.shape, np.float32)
    return MeshArrays(name, meshes[0].role, pos, zeros, zeros)


# Candidate groups per final group, for the visibility test of many targets: finer than the
# final groups so a group of objects the reflectors do not see is dropped as a whole.

def black_occluder(reflector: MeshArrays) -> MeshArrays:
    """A reflector as another reflector's target: its geometry, drawn black (the renderer
    draws a reflector member of a slab stack black)."""
    zeros = np.zeros(reflector.positions.shape, np.float32)
    return MeshArrays(reflector.name, ROLE_TARGET, reflector.positions, zeros, zeros)
