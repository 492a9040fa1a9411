"""One object, many places: a target mesh whose pieces lie far apart (a joined import, an
Array modifier, a whole room as one mesh) is cut into compact parts, each planned with its
own planes and textures (sized to itself) and then grouped into slab stacks as separate
objects are.

The cut, for a mesh that is not compact: first its islands (triangles connected through
shared corners: the columns of an Array, the walls of an unwelded import); an island that is
still not compact, by its flat pieces (a room modelled as one shell: its walls, its ceiling;
flat_pieces). Then, while the
reflector pass has slab stacks to spare, the least compact part of all is bisected in space
(at the median of its triangles along its box's longest axis, its large triangles split
first so that a wall of two triangles can be bisected too). Parts beyond the stacks a pass
takes are grouped into shared stacks as separate objects are, so cutting further than the
stacks available would only have them merged again, into stacks less compact than the cut
that made them. "Compact" is measured from the eye: a part's λ at most PART_RADIUS_FRACTION
of its centre's apparent distance (core/camera.apparent_distance: from the eye, or an
orthographic view's height).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, List, Optional

import numpy as np

from ..scene_arrays import MeshArrays, face_cross

#: (N,3) centres → (N,) how far each looks (core/camera.apparent_distance for one camera).
Distance = Callable[[np.ndarray], np.ndarray]

#: A part's λ at most this fraction of its centre's distance from the eye (it subtends at
#: most about 2·atan(0.5) = 53° there); what is larger is cut. Measured in docs/tuning.md.
PART_RADIUS_FRACTION = 0.5
#: At most this many islands of one mesh are parts of their own; more are clustered into
#: this many (an import of thousands of pebbles).
MAX_PARTS_PER_MESH = 64
#: Pieces that are not compact are bisected to fill at most this many of a reflector pass's
#: slab stacks (more pass stacks serve crowds of separate objects: every part is one more
#: target for each ray to test, and planning time; docs/tuning.md).
BISECT_STACKS = 8
#: Triangles of a patch are split (each into four) at most this many times before bisection.
MAX_SPLIT_LEVELS = 6
#: A sibling part within this fraction of a part's box diagonal is its neighbour (neighbours).
NEIGHBOUR_MARGIN = 0.02
#: Faces meeting at more than this angle (radians) bound the patches a large island is
#: first cut into (crease_labels; flat_groups merges them into flat pieces).
CREASE_ANGLE = np.radians(30.0)
#: A flat piece's thickness along its normal, at most this fraction of its half diagonal
#: (flat_groups).
FLAT_FRACTION = 0.1
#: More crease patches than this (a faceted model, not a room) are not merged into flat
#: pieces: such an island is bisected as it is.
FLAT_MAX_PATCHES = 256
#: Corners closer than this fraction of the mesh's size are one vertex (welding for islands).
WELD_FRACTION = 1e-7


def _sorted_rows(rows: np.ndarray):
    """(order, first): the rows of an (N, k) integer array in lexicographic order, and where
    each run of equal rows starts in that order. One lexsort: np.unique(axis=0) sorts the
    rows as records of a structured dtype, 3× slower on a mesh's corners."""
    order = np.lexsort(rows.T[::-1])
    s = rows[order]
    first = np.ones(len(s), bool)
    first[1:] = np.any(s[1:] != s[:-1], axis=1)
    return order, first


def row_ids(rows: np.ndarray) -> np.ndarray:
    """(N,) each row's index among the distinct rows in lexicographic order, as
    np.unique(rows, axis=0, return_inverse=True) numbers them."""
    order, first = _sorted_rows(rows)
    ids = np.empty(len(rows), np.int64)
    ids[order] = np.cumsum(first) - 1
    return ids


def unique_rows(rows: np.ndarray) -> np.ndarray:
    """The distinct rows in lexicographic order, as np.unique(rows, axis=0) gives them."""
    order, first = _sorted_rows(rows)
    return rows[order[first]]


def welded_ids(positions: np.ndarray) -> np.ndarray:
    """(3T,) one id per distinct corner position (within WELD_FRACTION of the mesh's size)."""
    span = float(np.max(np.ptp(positions, axis=0))) if len(positions) else 0.0
    tol = max(span * WELD_FRACTION, 1e-12)
    q = np.round((positions - positions.min(axis=0)) / tol).astype(np.int64)
    return row_ids(q)


def union_labels(n: int, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(n,) a label per element 0..n-1, equal for elements joined by the pairs (u[k], v[k]),
    numbered 0.. in order of each label's smallest element (vectorised union-find: hook roots
    onto the smaller root, then compress)."""
    parent = np.arange(n)
    while len(u):
        pu, pv = parent[u], parent[v]
        differ = pu != pv
        if not differ.any():
            break
        np.minimum.at(parent, np.maximum(pu[differ], pv[differ]), np.minimum(pu[differ], pv[differ]))
        while True:
            nxt = parent[parent]
            if np.array_equal(nxt, parent):
                break
            parent = nxt
    _, labels = np.unique(parent, return_inverse=True)
    return labels.ravel()


def connected_components(corner_ids: np.ndarray) -> np.ndarray:
    """(T,) a label per triangle of (T, 3) corner ids: triangles sharing a corner share a
    label."""
    if len(corner_ids) == 0:
        return np.zeros(0, np.int64)
    u = np.concatenate([corner_ids[:, 0], corner_ids[:, 0]])
    v = np.concatenate([corner_ids[:, 1], corner_ids[:, 2]])
    corner = union_labels(int(corner_ids.max()) + 1, u, v)
    _, labels = np.unique(corner[corner_ids[:, 0]], return_inverse=True)
    return labels.ravel()


#: sharing_pairs pairs an owner with at most this many of the next ones under its key.
SHARING_REACH = 8


def sharing_pairs(keys: np.ndarray, owners: np.ndarray):
    """(u, v): the pairs of owners listed under one key, every pair where a key has up to
    SHARING_REACH + 1 owners (an edge of three faces, a corner of several patches), each with
    its next SHARING_REACH beyond that (a degenerate fan)."""
    order = np.argsort(keys, kind="stable")
    k, o = keys[order], owners[order]
    us, vs = [], []
    for step in range(1, min(len(k), SHARING_REACH + 1)):
        same = k[step:] == k[:-step]
        if not same.any():
            break
        us.append(o[:-step][same])
        vs.append(o[step:][same])
    if not us:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(us), np.concatenate(vs)


def crease_labels(tris: np.ndarray, ids: Optional[np.ndarray] = None) -> np.ndarray:
    """(T,) a label per triangle of (T, 3, 3) corners: triangles sharing an edge share a label
    where their faces meet at CREASE_ANGLE or less (either side up: imports flip faces). A
    degenerate triangle (a sliver where an n-gon's collinear corners were triangulated) joins
    one neighbour, so that it never bridges two walls. `ids`: the corners' welded_ids, (T, 3),
    where the caller has them."""
    t = len(tris)
    if t == 0:
        return np.zeros(0, np.int64)
    ids = welded_ids(tris.reshape(-1, 3)).reshape(-1, 3) if ids is None else ids
    a, b = ids, np.roll(ids, -1, axis=1)
    edges = np.stack([np.minimum(a, b), np.maximum(a, b)], axis=-1).reshape(-1, 2)
    edge = row_ids(edges)
    u, v = sharing_pairs(edge, np.repeat(np.arange(t), 3))
    n = face_cross(tris)
    length = np.linalg.norm(n, axis=1)
    n = n / np.maximum(length, 1e-300)[:, None]
    deg_u, deg_v = length[u] == 0, length[v] == 0
    flat = ~deg_u & ~deg_v & (np.abs(np.sum(n[u] * n[v], axis=1)) >= np.cos(CREASE_ANGLE))
    # each degenerate triangle with its first proper neighbour
    one = deg_u ^ deg_v
    sliver, proper = np.where(deg_u, u, v)[one], np.where(deg_u, v, u)[one]
    _, first = np.unique(sliver, return_index=True)
    return union_labels(t, np.concatenate([u[flat], sliver[first]]), np.concatenate([v[flat], proper[first]]))


def box_excess(lo: np.ndarray, hi: np.ndarray, distance: Distance) -> float:
    """λ / (PART_RADIUS_FRACTION · the centre's apparent distance) of a box: above 1, not
    compact."""
    lam, c = 0.5 * float(np.linalg.norm(hi - lo)), 0.5 * (lo + hi)
    return lam / max(PART_RADIUS_FRACTION * float(distance(c[None])[0]), 1e-12)


def excess(tris: np.ndarray, distance: Distance) -> float:
    """box_excess of the triangles' box; 0 for no triangles or a non-finite corner (such a
    mesh is planned whole, and skipped)."""
    if len(tris) == 0 or not np.all(np.isfinite(tris)):
        return 0.0
    flat = tris.reshape(-1, 3)
    return box_excess(flat.min(axis=0), flat.max(axis=0), distance)


def whole_excess(meshes: List[MeshArrays], distance: Distance) -> np.ndarray:
    """(N,) box_excess of each whole mesh, all at once; 0 for a mesh of fewer than two
    triangles or with a non-finite corner (planned whole, and skipped)."""
    out = np.zeros(len(meshes))
    bounds = [m.bounds() if m.triangle_count >= 2 else None for m in meshes]
    ok = [i for i, b in enumerate(bounds) if b is not None]
    if ok:
        lo = np.array([bounds[i][0] for i in ok], np.float64)
        hi = np.array([bounds[i][1] for i in ok], np.float64)
        finite = np.all(np.isfinite(lo) & np.isfinite(hi), axis=1)
        with np.errstate(invalid="ignore", over="ignore"):
            lam = 0.5 * np.linalg.norm(hi - lo, axis=1)
            dist = distance(0.5 * (lo + hi))
            e = lam / np.maximum(PART_RADIUS_FRACTION * dist, 1e-12)
        out[ok] = np.where(finite, e, 0.0)
    return out


def split_large_triangles(attrs: List[np.ndarray], max_edge: float) -> List[np.ndarray]:
    """Split each triangle whose longest edge exceeds `max_edge` into four (edge midpoints),
    up to MAX_SPLIT_LEVELS times. `attrs` are per-corner arrays (T, 3, k), positions first;
    every one is interpolated linearly."""
    done = [[] for _ in attrs]
    for level in range(MAX_SPLIT_LEVELS + 1):
        tris = attrs[0]
        edge = np.max(np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2), axis=1)
        big = edge > max_edge if level < MAX_SPLIT_LEVELS else np.zeros(len(tris), bool)
        for out, a in zip(done, attrs):
            out.append(a[~big])
        if not big.any():
            break
        nxt = []
        for a in attrs:
            a = a[big]
            m = 0.5 * (a + np.roll(a, -1, axis=1))            # m01, m12, m20
            p0, p1, p2, m01, m12, m20 = a[:, 0], a[:, 1], a[:, 2], m[:, 0], m[:, 1], m[:, 2]
            nxt.append(np.concatenate([np.stack(s, axis=1) for s in
                                       ((p0, m01, m20), (m01, p1, m12), (m20, m12, p2), (m01, m12, m20))]))
        attrs = nxt
    return [np.concatenate(o) for o in done]


@dataclass
class Piece:
    """Part of one target mesh: per-corner arrays (T, 3, k) of its triangles (positions,
    normals, colours[, UVs]), or None for the whole mesh as it is (read only when cut)."""
    source: MeshArrays
    attrs: Optional[List[np.ndarray]] = None

    def arrays(self) -> List[np.ndarray]:
        if self.attrs is not None:
            return self.attrs
        m = self.source
        attrs = [m.triangles().astype(np.float64), m.normals.reshape(-1, 3, 3), m.colors.reshape(-1, 3, 3)]
        return attrs + ([m.uvs.reshape(-1, 3, 2)] if m.uvs is not None else [])

    @property
    def tris(self) -> np.ndarray:
        return self.arrays()[0]

    def excess(self, distance: Distance) -> float:
        if self.attrs is None:
            b = self.source.bounds()
            ok = b is not None and self.source.triangle_count >= 2 and np.all(np.isfinite(b[0])) \
                and np.all(np.isfinite(b[1]))
            return box_excess(b[0], b[1], distance) if ok else 0.0
        return excess(self.tris, distance)

    def select(self, index) -> "Piece":
        return Piece(self.source, [a[index] for a in self.arrays()])


def _members(labels: np.ndarray) -> List[np.ndarray]:
    """The indices of each label's elements, labels in increasing order."""
    order = np.argsort(labels, kind="stable")
    return np.split(order, np.flatnonzero(np.diff(labels[order])) + 1)


def _pieces_of(piece: Piece, labels: np.ndarray) -> List[Piece]:
    """The piece's triangles by label, at most MAX_PARTS_PER_MESH (more are clustered by
    their boxes)."""
    from .grouping import group_targets
    members = _members(labels)
    if len(members) > MAX_PARTS_PER_MESH:
        t = piece.tris
        bounds = [(t[m].reshape(-1, 3).min(axis=0), t[m].reshape(-1, 3).max(axis=0)) for m in members]
        members = [np.concatenate([members[i] for i in g])
                   for g in group_targets(bounds, MAX_PARTS_PER_MESH)]
    return [piece.select(np.sort(m)) for m in members]


def islands(mesh: MeshArrays) -> List[Piece]:
    """The mesh's islands, at most MAX_PARTS_PER_MESH (more are clustered by their boxes)."""
    return _pieces_of(Piece(mesh), connected_components(welded_ids(mesh.positions).reshape(-1, 3)))


def flat_groups(tris: np.ndarray, labels: np.ndarray, ids: Optional[np.ndarray] = None) -> np.ndarray:
    """(T,) a group per triangle: the patches of `labels` merged into flat pieces. In order of
    area, each patch not yet taken seeds a group and takes the patches touching the group
    (sharing a corner) while the group stays within FLAT_FRACTION of its box's half diagonal
    along the seed's normal: a wall's two faces and its edges are one group, two walls at an
    angle are two. `ids` as for crease_labels."""
    k = int(labels.max()) + 1
    if k == 1 or k > FLAT_MAX_PATCHES:
        return np.zeros(len(tris), np.int64)
    ids = welded_ids(tris.reshape(-1, 3)).reshape(-1, 3) if ids is None else ids
    cross = face_cross(tris)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    patch_area = np.bincount(labels, area, minlength=k)
    members = _members(labels)
    points = [tris[m].reshape(-1, 3) for m in members]
    box_lo = np.array([p.min(axis=0) for p in points])
    box_hi = np.array([p.max(axis=0) for p in points])
    # the seed's normal: its largest triangle's (faces within CREASE_ANGLE of their neighbours)
    normal = [cross[m[np.argmax(area[m])]] / max(2.0 * area[m].max(), 1e-300) for m in members]
    # patches touching: sharing a corner
    pairs = unique_rows(np.stack([ids.ravel(), np.repeat(labels, 3)], axis=1))
    a, b = sharing_pairs(pairs[:, 0], pairs[:, 1])
    touching = [[] for _ in range(k)]
    for i, j in unique_rows(np.stack([a, b], axis=1)).tolist():
        touching[i].append(j)
        touching[j].append(i)
    group = np.full(k, -1)
    for seed in np.argsort(-patch_area, kind="stable"):
        if group[seed] >= 0:
            continue
        group[seed] = seed
        n = normal[seed]
        lo, hi = box_lo[seed], box_hi[seed]
        d = points[seed] @ n
        dlo, dhi = float(d.min()), float(d.max())
        along = {}                       # each patch's (min, max) along n, once per seed
        frontier = [seed]
        while frontier:
            nxt = []
            for i in frontier:
                for j in touching[i]:
                    if group[j] >= 0:
                        continue
                    if j not in along:
                        dj = points[j] @ n
                        along[j] = (float(dj.min()), float(dj.max()))
                    a, b = min(dlo, along[j][0]), max(dhi, along[j][1])
                    glo, ghi = np.minimum(lo, box_lo[j]), np.maximum(hi, box_hi[j])
                    if b - a <= FLAT_FRACTION * 0.5 * float(np.linalg.norm(ghi - glo)):
                        group[j] = seed
                        dlo, dhi, lo, hi = a, b, glo, ghi
                        nxt.append(j)
            frontier = nxt
    _, out = np.unique(group[labels], return_inverse=True)
    return out.ravel()


def flat_pieces(piece: Piece) -> List[Piece]:
    """The piece as flat pieces (its crease patches merged by flat_groups), at most
    MAX_PARTS_PER_MESH: a room modelled as one connected shell is its walls and its ceiling,
    each planned with planes along itself, not halves of the shell holding two walls at right
    angles. A piece that is flat already (a wall) stays whole."""
    tris = piece.tris
    ids = welded_ids(tris.reshape(-1, 3)).reshape(-1, 3)      # once for both steps
    return _pieces_of(piece, flat_groups(tris, crease_labels(tris, ids), ids))


def bisect(piece: Piece) -> Optional[List[Piece]]:
    """Two halves of a piece, at the median of its triangles' centroids along the longest
    axis of its box, triangles longer than a quarter of that axis split first; None where
    all centroids coincide (one triangle)."""
    axis_len = np.ptp(piece.tris.reshape(-1, 3), axis=0)
    axis = int(np.argmax(axis_len))
    fine = Piece(piece.source, split_large_triangles(piece.arrays(), 0.25 * float(axis_len[axis])))
    cen = fine.tris.mean(axis=1)[:, axis]
    order = np.argsort(cen, kind="stable")
    half = len(order) // 2
    if half == 0 or cen[order[0]] == cen[order[-1]]:
        return None
    return [fine.select(np.sort(order[:half])), fine.select(np.sort(order[half:]))]


def cut_targets(meshes: List[MeshArrays], distance: Distance, stacks: int) -> List[Piece]:
    """Every target as pieces: a compact mesh whole, any other by its islands, and an island
    that is not compact by its flat patches; then, while there are fewer pieces than
    `stacks` (at most BISECT_STACKS), the least compact piece (if not compact) bisected."""
    pieces: List[Piece] = []
    for m, e in zip(meshes, whole_excess(meshes, distance)):
        if e <= 1.0:
            pieces.append(Piece(m))
            continue
        for island in islands(m):
            pieces += flat_pieces(island) if island.excess(distance) > 1.0 else [island]
    tried = set()
    while len(pieces) < min(stacks, BISECT_STACKS):
        scores = [(-p.excess(distance), i) for i, p in enumerate(pieces) if id(p) not in tried]
        if not scores or -min(scores)[0] <= 1.0:
            break
        i = min(scores)[1]
        halves = bisect(pieces[i])
        if halves is None:
            tried.add(id(pieces[i]))
            continue
        pieces[i:i + 1] = halves
    return pieces


def as_meshes(pieces: List[Piece]) -> dict:
    """{source name: [MeshArrays of its parts, named "<name>/part <k>"]} for every mesh cut in
    more than one piece, in piece order."""
    by_source: dict = {}
    for p in pieces:
        by_source.setdefault(p.source.name, []).append(p)
    out = {}
    for name, ps in by_source.items():
        src = ps[0].source
        if len(ps) == 1:
            continue
        parts = []
        for k, p in enumerate(ps):
            nrm = p.arrays()[1].reshape(-1, 3).astype(np.float64)
            length = np.linalg.norm(nrm, axis=1, keepdims=True)
            nrm = np.where(length > 0, nrm / np.maximum(length, 1e-12), 0.0)
            parts.append(MeshArrays(
                f"{name}/part {k + 1}", src.role, p.tris.reshape(-1, 3), nrm.astype(np.float32),
                p.arrays()[2].reshape(-1, 3).astype(np.float32),
                uvs=p.arrays()[3].reshape(-1, 2).astype(np.float32) if src.uvs is not None else None,
                texture=src.texture, texture_name=src.texture_name, tint=src.tint, shine=src.shine))
        out[name] = parts
    return out


def neighbours(parts: dict) -> dict:
    """{part name: the names of its sibling parts (the same mesh's) whose boxes touch or
    overlap its own, grown by NEIGHBOUR_MARGIN of its size}. A part's sample textures show
    these too, so that a texel on its border is covered where the mesh goes on (the
    bilinear read there would otherwise fade to empty, and a ray along the seam between
    two parts would pass through both: a crack of the world's colour)."""
    out = {}
    for ps in parts.values():
        boxes = [p.bounds() for p in ps]
        ok = np.array([b is not None and bool(np.all(np.isfinite(b[0])) and np.all(np.isfinite(b[1])))
                       for b in boxes])
        lo = np.array([b[0] if k else np.zeros(3) for b, k in zip(boxes, ok)], float).reshape(-1, 3)
        hi = np.array([b[1] if k else np.zeros(3) for b, k in zip(boxes, ok)], float).reshape(-1, 3)
        grow = NEIGHBOUR_MARGIN * np.linalg.norm(hi - lo, axis=1)[:, None]
        touch = np.all(lo[None] <= (hi + grow)[:, None], axis=2) & \
            np.all(hi[None] >= (lo - grow)[:, None], axis=2)            # [i, j]: j near i's box
        touch &= ok[:, None] & ok[None, :]
        np.fill_diagonal(touch, False)
        for i, p in enumerate(ps):
            if ok[i]:
                out[p.name] = [ps[j].name for j in np.flatnonzero(touch[i])]
    return out


def split_parts(meshes: List[MeshArrays], distance: Distance, stacks: int) -> dict:
    """The targets that are cut, as {name: parts}; the others are planned whole. The meshes
    themselves are left as they are."""
    if len(meshes) >= min(stacks, BISECT_STACKS) and not (whole_excess(meshes, distance) > 1.0).any():
        return {}                 # all compact, and enough of them: cut_targets keeps each whole
    return as_meshes(cut_targets(meshes, distance, stacks))
