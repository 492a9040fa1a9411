"""§4.1: the target's bounding volume, and which reflector points' mirror rays reach it (n,
Ō and R̄)."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import List, Optional

import numpy as np
from ..camera import toward_eye, triangles_in_frustum
from ..scene_arrays import CameraArrays, MeshArrays, face_cross
from .settings import EPS, Settings


# ---------------------------------------------------------------- §4.1 bounding volume
@dataclass
class BoundingVolume:
    lo: np.ndarray
    hi: np.ndarray
    center: np.ndarray
    radius: float                 # λ: centre to farthest corner

    def corners(self) -> np.ndarray:
        return np.array([[x, y, z] for x in (self.lo[0], self.hi[0])
                         for y in (self.lo[1], self.hi[1])
                         for z in (self.lo[2], self.hi[2])])


def box_volume(lo: np.ndarray, hi: np.ndarray) -> Optional[BoundingVolume]:
    """B of an axis-aligned box; None if a corner is not finite."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return None
    c = (lo + hi) / 2.0
    lam = float(np.linalg.norm(hi - c))
    # A point-like target still needs a square of non-zero size.
    lam = max(lam, 1e-9 * max(1.0, float(np.abs(c).max())))
    return BoundingVolume(lo, hi, c, lam)


def bounding_volume(mesh: MeshArrays) -> Optional[BoundingVolume]:
    b = mesh.bounds()
    return None if b is None else box_volume(*b)


# ---------------------------------------------------------- §4.1 visible reflector triangles
def reflector_corner_rays(reflector: MeshArrays):
    """Per-corner geometry of a reflector: (tris (T,3,3), normals (T,3,3), face normals (T,3)).
    Zero-length or NaN corner normals fall back to the face normal."""
    tris = reflector.triangles().astype(np.float64)
    fn = face_cross(tris)
    fl = np.linalg.norm(fn, axis=1, keepdims=True)
    fn = np.where(fl > 0, fn / np.maximum(fl, EPS), 0.0)
    cn = reflector.normals.reshape(-1, 3, 3).astype(np.float64)
    cl = np.linalg.norm(cn, axis=2, keepdims=True)
    bad = ~np.isfinite(cl) | (cl < 1e-8)
    cn = np.where(bad, fn[:, None, :], cn / np.where(bad, 1.0, cl))
    return tris, cn, fn


# Where refining stops although triangles are still larger than the size asked for (a floor
# of two triangles under a small target): more samples cost planning time for the same image
# (measurements: docs/tuning.md).
MAX_SAMPLE_TRIANGLES = Settings.sample_triangles


def longest_edges(tris: np.ndarray) -> np.ndarray:
    """(T,) each triangle's longest edge, of (T, 3, 3) corners."""
    return np.max(np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2), axis=1)


def subdivide_large(tris: np.ndarray, nrms: np.ndarray, size: float, max_level: int = 5,
                    max_triangles: int = MAX_SAMPLE_TRIANGLES):
    """Split triangles longer than `size` into four, up to max_level times, so the per-vertex
    visibility test of §4.1 also works on a reflector made of a few huge triangles."""
    return _subdivision(tris, nrms, size, max_level, max_triangles)[:2]


def _subdivision(tris, nrms, size, max_level, max_triangles):
    """subdivide_large's (tris, normals), and the sizes that split alike, as [lo, hi)
    intervals. A level splits the triangles whose longest edge exceeds the size: any size at
    least every kept one's edge and below every split one's makes the same cuts. The last
    level keeps its triangles in order whether none exceeds the size or, past max_triangles
    (the cap), all do: there a size past its longest edge and one below its shortest agree."""
    out_t, out_n = [], []
    lo, hi = 0.0, math.inf
    sizes = None
    for _ in range(max_level):
        edges = longest_edges(tris)
        big = edges > size
        out_t.append(tris[~big])
        out_n.append(nrms[~big])
        split = int(big.sum())
        if split == 0 or split > max_triangles:
            top, bottom = (float(edges.max()), float(edges.min())) if len(edges) else (0.0, math.inf)
            if split in (0, len(tris)):
                sizes = ((max(lo, top), hi),) + (((lo, min(hi, bottom)),) if len(tris) > max_triangles else ())
            else:       # capped with some kept: only the same cut keeps that order
                sizes = ((max(lo, float(edges[~big].max())), min(hi, float(edges[big].min()))),)
            tris, nrms = tris[big], nrms[big]
            break
        if split < len(tris):
            lo = max(lo, float(edges[~big].max()))
        hi = min(hi, float(edges[big].min()))
        tris, nrms = tris[big], nrms[big]
        mt = (tris + np.roll(tris, -1, axis=1)) / 2        # m01, m12, m20
        mn = nrms + np.roll(nrms, -1, axis=1)
        mn /= np.maximum(np.linalg.norm(mn, axis=2, keepdims=True), EPS)

        def pick(src, mid):
            a, b, c = src[:, 0], src[:, 1], src[:, 2]
            m01, m12, m20 = mid[:, 0], mid[:, 1], mid[:, 2]
            return np.concatenate([np.stack(s, axis=1) for s in
                                   ((a, m01, m20), (m01, b, m12), (m20, m12, c), (m01, m12, m20))])
        tris, nrms = pick(tris, mt), pick(nrms, mn)
    out_t.append(tris)
    out_n.append(nrms)
    return np.concatenate(out_t), np.concatenate(out_n), sizes or ((lo, hi),)


@dataclass
class Visibility:
    count: int                       # n: sample triangles with a corner whose ray meets B
    mean_point: Optional[np.ndarray]  # Ō
    mean_direction: Optional[np.ndarray]  # R̄
    spread: float = 0.0              # radians: weighted 90th percentile of those rays' angles from R̄
    rays: Optional[np.ndarray] = None     # (N, 3) the counted corners' mirror rays
    weights: Optional[np.ndarray] = None  # (N,) their share of the image (sum 1)
    points: Optional[np.ndarray] = None   # (N, 3) those corners, where the rays start


def mirror(v: np.ndarray, n: np.ndarray) -> np.ndarray:
    return v - 2.0 * np.sum(v * n, axis=-1, keepdims=True) * n


@dataclass
class MirrorSamples:
    """A reflector cut finer than one size, as seen from the camera: the corners of its
    front-facing triangles in the frustum (T, 3, 3), their normals and mirror rays (T, 3, 3)."""
    points: np.ndarray
    normals: np.ndarray
    rays: np.ndarray
    coarse: bool = False     # the triangle cap stopped the splitting above `size`
    sizes: tuple = ()        # [lo, hi) intervals: the sizes that cut the reflector into these samples
    longest: float = 0.0     # the longest edge among them

    def at_size(self, size: float) -> "MirrorSamples":
        """These samples, as made for another `size` within `sizes` (the same cuts; only
        whether the cap left them coarser than that size differs). Arrays shared."""
        out = replace(self, coarse=bool(len(self.points)) and self.longest > size * (1.0 + 1e-9))
        out._distinct = getattr(self, "_distinct", None)
        return out

    def distinct_corners(self) -> "DistinctCorners":
        """The sample corners each once (computed once, kept)."""
        if getattr(self, "_distinct", None) is None:
            p, r = self.points.reshape(-1, 3), self.rays.reshape(-1, 3)
            # one float key per corner (a 1-D sort, where rows would need a lexicographic one)
            key = p @ np.array([1.0, 0.7548776662, 0.5698402910]) + r @ np.array([0.4, 0.3, 0.2])
            _, first, row, count = np.unique(key, return_index=True, return_inverse=True, return_counts=True)
            self._distinct = DistinctCorners(p[first], r[first], self.normals.reshape(-1, 3)[first],
                                             row.ravel(), count)
        return self._distinct


@dataclass
class DistinctCorners:
    """A MirrorSamples' corners each once: neighbouring sample triangles share most of theirs
    (a corner and its ray make it one; its normal follows from them)."""
    points: np.ndarray     # (N, 3)
    rays: np.ndarray       # (N, 3) their mirror rays
    normals: np.ndarray    # (N, 3)
    row: np.ndarray        # (3T,) each sample corner's row here
    count: np.ndarray      # (N,) the sample corners each row stands for


def seen_triangles(reflector: MeshArrays, cam: CameraArrays):
    """(tris (T, 3, 3), corner normals (T, 3, 3)) of the reflector's triangles that face the
    camera and lie in the frustum, or None: what mirror_samples splits, at any size."""
    if reflector.triangle_count == 0:
        return None
    tris, cn, fn = reflector_corner_rays(reflector)
    finite = np.all(np.isfinite(tris), axis=(1, 2))
    front = np.einsum("ij,ij->i", fn, toward_eye(cam, tris[:, 0])) > 0
    keep = finite & front & (np.linalg.norm(fn, axis=1) > 0)
    keep &= triangles_in_frustum(np.where(finite[:, None, None], tris, 0.0), cam)
    return (tris[keep], cn[keep]) if keep.any() else None


def mirror_samples(reflector: MeshArrays, cam: CameraArrays, size: float,
                   max_triangles: int = MAX_SAMPLE_TRIANGLES, seen=False) -> Optional[MirrorSamples]:
    """§4.1 step 2's per-vertex mirror rays R = reflect(v, n) of the reflector's triangles that
    face the camera and lie in the frustum, split until no edge is longer than `size`.
    `seen`: seen_triangles(reflector, cam), where already computed."""
    seen = seen_triangles(reflector, cam) if seen is False else seen
    if seen is None:
        return None
    st, sn, sizes = _subdivision(*seen, size, 8, max_triangles)
    # the frustum test again, on the pieces: a floor's few large triangles reach behind the
    # camera, and their pieces there would send mirror rays to a wall it never shows
    inside = triangles_in_frustum(st, cam)
    if not inside.any():
        return None
    st, sn = st[inside], sn[inside]
    v = -toward_eye(cam, st.reshape(-1, 3)).reshape(st.shape)
    v /= np.maximum(np.linalg.norm(v, axis=2, keepdims=True), EPS)
    longest = float(longest_edges(st).max()) if len(st) else 0.0
    return MirrorSamples(st, sn, mirror(v, sn), sizes=sizes, longest=longest).at_size(size)


def sample_size(radius: float) -> float:
    """The subdivision size for a target of radius λ: a quarter of λ (the mirror image of a
    patch may be magnified a few times, and several corners' rays must meet the box), rounded down to a power of two so that targets of similar size
    share one subdivided reflector (MirrorSamples are cached per size in plan_scene)."""
    return 2.0 ** math.floor(math.log2(max(radius / 4.0, 1e-300)))


def ray_box_hits(points: np.ndarray, rays: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N,) whether the ray x = p + t r, t ≥ 0, meets the box [lo, hi] (slab method); boxes
    (B, 1, 3) against rays (N, 3) give (B, N). A ray
    that starts inside the box meets it; a component of r that is 0 keeps the ray inside its
    slab or outside it for good: 1/0 is ±inf, so that slab's interval is all t or none, and
    a point on a face (0 · inf, NaN) lies in that slab: NaN is left out of the max and min."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    t_near = t_far = None
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # axis by axis on contiguous arrays of the broadcast shape (many boxes against many
        # rays is (B, N) each), not on (..., 3) ones reduced over their last axis
        for k in range(3):
            p, inv = np.ascontiguousarray(points[..., k]), 1.0 / np.ascontiguousarray(rays[..., k])
            t0, t1 = (lo[..., k] - p) * inv, (hi[..., k] - p) * inv
            near, far = np.minimum(t0, t1), np.maximum(t0, t1)
            t_near = near if t_near is None else np.fmax(t_near, near)
            t_far = far if t_far is None else np.fmin(t_far, far)
        # a ray outside a slab it runs parallel to enters at +inf: a miss
        return ~((t_far < np.fmax(t_near, 0.0)) | (t_near == np.inf))


def lobe_reaches(points: np.ndarray, rays: np.ndarray, center: np.ndarray, radius: float,
                 half_angle: float) -> np.ndarray:
    """(N,) whether the cone of half-angle `half_angle` around each ray meets the sphere of
    `radius` about `center`. Conservative: a cone that misses the sphere misses all in it."""
    d = center - points
    dist = np.linalg.norm(d, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cos = np.einsum("ij,ij->i", d, rays) / np.maximum(dist * np.linalg.norm(rays, axis=-1), EPS)
        angular = np.arcsin(np.clip(radius / np.maximum(dist, EPS), 0.0, 1.0))
    return (dist <= radius) | (np.arccos(np.clip(cos, -1.0, 1.0)) <= half_angle + angular)


#: lobe_reaches_box cuts a box into at most this many cells along its longest axis, and
#: along each other axis in proportion to its extent (a square wall: LOBE_CELLS² cells, one thick).
LOBE_CELLS = 4


def box_cells(lo: np.ndarray, hi: np.ndarray, cells: int = LOBE_CELLS):
    """(centres (K, 3), radius) of the near-cubic cells a box [lo, hi] is cut into, at most
    `cells` along its longest axis: spheres far tighter than the box's own where the box is
    long or flat, whose one sphere would hold the floor in front of a wall."""
    ext = np.maximum(np.asarray(hi, float) - np.asarray(lo, float), 0.0)
    longest = float(ext.max())
    if not longest > 0:
        return ((np.asarray(lo, float) + hi) / 2.0)[None], 0.0
    n = np.clip(np.ceil(ext / longest * cells - 1e-9), 1, cells).astype(int)
    step = ext / n
    axes = [lo[k] + step[k] * (np.arange(n[k]) + 0.5) for k in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3), float(np.linalg.norm(step) / 2.0)


def lobe_reaches_box(points: np.ndarray, rays: np.ndarray, bv: "BoundingVolume",
                     half_angle: float) -> np.ndarray:
    """(N,) whether the lobe's cone, to its cutoff, around each ray meets the box B: the
    lobe reaches a target its mirror ray passes by. lobe_reaches for each of B's cells
    (box_cells), tried only for the rays whose cone meets B's own sphere (which holds all
    cells); still conservative, as each cell lies in its sphere."""
    out = lobe_reaches(points, rays, bv.center, bv.radius, half_angle)
    near = np.flatnonzero(out)
    if not len(near):
        return out
    centres, rho = box_cells(bv.lo, bv.hi)
    cells = np.zeros(len(near), bool)
    for c in centres:
        cells |= lobe_reaches(points[near], rays[near], c, max(rho, bv.radius * 1e-9), half_angle)
    out[near] = cells
    return out


class SampleCache:
    """The reflectors' MirrorSamples of one plan (one camera), per reflector and size, split
    past at most `max_triangles` (Settings.sample_triangles)."""

    def __init__(self, max_triangles: int = MAX_SAMPLE_TRIANGLES):
        self.max_triangles = int(max_triangles)
        self.entries: dict = {}
        self.seen: dict = {}         # per reflector: seen_triangles, which every size splits

    def samples(self, reflectors, cam: CameraArrays, size: float) -> List[MirrorSamples]:
        out = []
        for refl in reflectors:
            key = (refl.name, size)
            if key not in self.entries:
                self.entries[key] = self._alike(refl.name, size) or self._make(refl, cam, size)
            if self.entries[key] is not None:
                out.append(self.entries[key])
        return out

    def _alike(self, name: str, size: float) -> Optional[MirrorSamples]:
        """An entry of this reflector that another size cut exactly as `size` would (a floor
        of two triangles capped at max_triangles is the same for every small size)."""
        for (other, _), smp in self.entries.items():
            if other == name and smp is not None and any(lo <= size < hi for lo, hi in smp.sizes):
                return smp.at_size(size)
        return None

    def _make(self, refl: MeshArrays, cam: CameraArrays, size: float) -> Optional[MirrorSamples]:
        if refl.name not in self.seen:
            self.seen[refl.name] = seen_triangles(refl, cam)
        return mirror_samples(refl, cam, size, self.max_triangles, self.seen[refl.name])

    def nearest(self, cam: CameraArrays, sizes) -> float:
        """The distance from a perspective camera's eye to the nearest sample corner of the
        entries of these `sizes` (inf for none): where a plan's mirror rays start nearest the
        eye, counted alike whether the entries were made for this plan or an earlier one."""
        sizes = set(sizes)
        near = [float(np.linalg.norm(smp.points.reshape(-1, 3) - cam.eye, axis=1).min())
                for (_, size), smp in self.entries.items()
                if size in sizes and smp is not None and smp.points.size]
        return min(near, default=math.inf)


#: Boxes tested against all sample rays in one array operation (memory: this × corners × 3).
BOXES_AT_ONCE = 16


def boxes_met(reflectors: List[MeshArrays], cam: CameraArrays, boxes: List[BoundingVolume],
              cache: Optional[SampleCache] = None, lobe_half_angle: float = 0.0) -> np.ndarray:
    """(G,) whether any of the reflectors' sample corners sends its mirror ray into each box,
    or its lobe to the box (lobe_reaches_box): visible_reflector_triangles' n > 0, for many boxes in one
    pass over the samples (the candidate groups of a scene with many objects)."""
    cache = SampleCache() if cache is None else cache
    met = np.zeros(len(boxes), bool)
    by_size: dict = {}
    for g, bv in enumerate(boxes):
        if bv is not None:
            by_size.setdefault(sample_size(bv.radius), []).append(g)
    for size, index in by_size.items():
        samples = cache.samples(reflectors, cam, size)
        if not samples:
            continue
        p = np.concatenate([smp.distinct_corners().points for smp in samples])
        r = np.concatenate([smp.distinct_corners().rays for smp in samples])
        for chunk in range(0, len(index), BOXES_AT_ONCE):
            g = np.array(index[chunk:chunk + BOXES_AT_ONCE])
            pad = np.array([1e-6 * boxes[k].radius for k in g])[:, None, None]
            lo = np.array([boxes[k].lo for k in g])[:, None, :] - pad
            hi = np.array([boxes[k].hi for k in g])[:, None, :] + pad
            met[g] = ray_box_hits(p, r, lo, hi).any(axis=1)
        if lobe_half_angle > 0:
            for g in (k for k in index if not met[k]):
                met[g] = lobe_reaches_box(p, r, boxes[g], lobe_half_angle).any()
    return met


def visible_reflector_triangles(reflectors: List[MeshArrays], cam: CameraArrays,
                                bv: BoundingVolume, cache: Optional[SampleCache] = None,
                                lobe_half_angle: float = 0.0) -> Visibility:
    """§4.1 step 2, decided by the rays themselves: a reflector sample corner (front-facing,
    in the frustum) counts when its mirror ray meets the target's bounding box B. The paper's
    test, all three rays through a 2λ square facing the reflector, skips what is not a compact
    object beside the reflector: a wall standing on a floor's edge (its square lies where the
    floor's rays do not arrive), a ceiling, a target that encloses the reflector or the camera.
    Where no mirror ray meets B, the corners whose lobe (to its cutoff, `lobe_half_angle`)
    reaches B (lobe_reaches_box) count instead. n = sample triangles with a counted corner;
    Ō and R̄ are the mean of the counted corners and of their mirror rays. `cache` keeps the
    reflectors' MirrorSamples per size across the targets of one plan."""
    samples = (SampleCache() if cache is None else cache).samples(reflectors, cam, sample_size(bv.radius))
    if not samples:
        return Visibility(0, None, None)
    corners = [smp.distinct_corners() for smp in samples]
    pad = 1e-6 * bv.radius                  # a flat box (a wall) still has an inside
    hits = [ray_box_hits(c.points, c.rays, bv.lo - pad, bv.hi + pad) for c in corners]
    if not any(h.any() for h in hits) and lobe_half_angle > 0:
        hits = [lobe_reaches_box(c.points, c.rays, bv, lobe_half_angle) for c in corners]
    count = sum(int(h[c.row].reshape(-1, 3).any(axis=1).sum()) for c, h in zip(corners, hits))
    if count == 0:
        return Visibility(0, None, None)
    # Ō and R̄ weighted by the solid angle each sample corner's patch subtends at the eye
    # (cos / distance²; cos alone for an orthographic camera, whose toward_eye is a unit
    # vector): the pixels a reflection covers, not the reflector's area, which on a convex
    # mirror is mostly its limb, where a wide patch shows the target in few pixels. A distinct
    # corner counts as often as the sample corners it stands for.
    pts, all_dirs, nrm, many = (np.concatenate([getattr(c, f)[h] for c, h in zip(corners, hits)])
                                for f in ("points", "rays", "normals", "count"))
    to_eye = toward_eye(cam, pts)
    d2 = np.maximum(np.sum(to_eye * to_eye, axis=1), EPS)
    w = many * np.maximum(np.einsum("ij,ij->i", nrm, to_eye), 0.0) / d2 ** 1.5
    w = w / w.sum() if w.sum() > 0 else many / many.sum()
    o_bar = w @ pts
    r_sum = w @ all_dirs
    rn = np.linalg.norm(r_sum)
    if rn < EPS:
        # Reflections from opposite sides cancel: no single plane direction serves them.
        return Visibility(-count, None, None)
    r_bar = r_sum / rn
    return Visibility(count, o_bar, r_bar, ray_spread(all_dirs, w, r_bar), all_dirs, w, pts)


def ray_spread(rays: np.ndarray, weights: np.ndarray, direction: np.ndarray) -> float:
    """Radians: the weighted 90th percentile of the rays' angles from `direction`."""
    cos = np.clip(rays @ direction / np.maximum(np.linalg.norm(rays, axis=1), EPS), -1.0, 1.0)
    angle = np.arccos(cos)
    order = np.argsort(angle)
    at = min(int(np.searchsorted(np.cumsum(weights[order]), 0.9)), len(order) - 1)
    return float(angle[order][at])
