"""§4.1 eq. 1-3: where the sample planes go along R̄."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from ..camera import pixel_footprint
from ..scene_arrays import CameraArrays, face_cross
from .settings import Settings
from .visibility import BoundingVolume

#: plane_normal's search: this many directions within this angle of the rays' mean R̄.
NORMAL_CANDIDATES = 256
NORMAL_SEARCH_ANGLE = math.radians(40.0)
#: plane_normal scores the candidates with at most this many of the rays.
NORMAL_RAYS = 2048
#: A ray further than this from a candidate normal counts as this far (tan stays finite).
MAX_PARALLAX_ANGLE = math.radians(80.0)


def cap_directions(axis: np.ndarray, half_angle: float, count: int) -> np.ndarray:
    """(count, 3) unit directions spread evenly over the cap of `half_angle` around `axis`
    (a Fibonacci spiral), `axis` itself first."""
    from ..camera import orthonormal_basis
    t, b = orthonormal_basis(axis)
    i = np.arange(count - 1) + 0.5
    cos = 1.0 - (1.0 - math.cos(half_angle)) * i / (count - 1)
    sin = np.sqrt(np.maximum(1.0 - cos * cos, 0.0))
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    d = cos[:, None] * axis + sin[:, None] * (np.cos(phi)[:, None] * t + np.sin(phi)[:, None] * b)
    return np.concatenate([axis[None], d])


#: plane_normal reads at most this many of a target's corners for its extents.
EXTENT_POINTS = 512


def mesh_span(mesh, bv: BoundingVolume, direction: np.ndarray):
    """(first, last) offsets from c along `direction` of the mesh's own corners: the planes
    need reach no further (B's corners, on a box turned to the planes, lie well beyond)."""
    p = mesh.positions
    s = (p[np.all(np.isfinite(p), axis=1)] - bv.center) @ direction
    return float(s.min()), float(s.max())


def extent_points(mesh) -> np.ndarray:
    """Corners of the mesh that give its extent along any direction: all, or an even
    subsample of EXTENT_POINTS of them with the box's extreme corners."""
    p = mesh.positions
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) <= EXTENT_POINTS:
        return p
    step = int(math.ceil(len(p) / EXTENT_POINTS))
    return np.concatenate([p[::step], p[np.argmin(p, axis=0)], p[np.argmax(p, axis=0)]])


#: A target is flat (a wall, a panel) when its extent along its thinnest axis is at most this
#: share of its extent along the widest (docs/tuning.md).
FLAT_RATIO = 0.05


#: ... and when at least this share of its area faces along that axis (within
#: FLAT_FACING_ANGLE): a wall's two faces do, a row of boxes on a floor, as low as a wall is
#: thin, does not (its sides would be edge-on to planes along the axis, and vanish).
FLAT_FACING = 0.5
FLAT_FACING_ANGLE = math.radians(30.0)
#: Triangles sampled for that share.
FLAT_FACING_TRIANGLES = 4096


def facing_share(tris: np.ndarray, axis: np.ndarray) -> float:
    """The share of the (T, 3, 3) triangles' area whose normal lies within FLAT_FACING_ANGLE
    of ±axis (a fixed subsample of FLAT_FACING_TRIANGLES of them); 1 for no area."""
    if len(tris) > FLAT_FACING_TRIANGLES:
        # a fixed random subsample: an even step can alias with a repeating mesh (the 12
        # triangles of each box of a group's proxy)
        pick = np.random.default_rng(0).choice(len(tris), FLAT_FACING_TRIANGLES, replace=False)
        tris = tris[np.sort(pick)]
    cross = face_cross(tris)
    area = np.linalg.norm(cross, axis=1)
    total = float(area.sum())
    if not total > 0:
        return 1.0
    facing = np.abs(cross @ axis) >= math.cos(FLAT_FACING_ANGLE) * area
    return float(area[facing].sum()) / total


def flat_normal(points: np.ndarray, towards: np.ndarray, tris: Optional[np.ndarray] = None):
    """A flat target's own normal, on the side of `towards`: the points' thinnest axis (their
    covariance's smallest eigenvector) where their extent along it is at most FLAT_RATIO of
    their extent along the widest, and where given, at least FLAT_FACING of the triangles'
    area faces along it; None for a target that is not flat."""
    if len(points) < 3:
        return None
    centred = points - points.mean(axis=0)
    _, vecs = np.linalg.eigh(centred.T @ centred)
    extent = np.ptp(centred @ vecs, axis=0)
    if not extent[2] > 0 or extent[0] > FLAT_RATIO * extent[2]:
        return None
    axis = vecs[:, 0]
    if tris is not None and facing_share(tris, axis) < FLAT_FACING:
        return None
    return axis if float(axis @ towards) >= 0 else -axis


def plane_normal(rays: np.ndarray, weights: np.ndarray, points: np.ndarray, r_bar: np.ndarray,
                 flat: Optional[np.ndarray] = None) -> np.ndarray:
    """The planes' normal: of the directions near R̄, and a flat target's own normal, the one
    with the least parallax over the target, (its extent along the normal) × (the weighted
    mean tan of the rays' angles from it). A ray read at a slab's middle is off by d·tan Θ
    sideways, and the slab thickness d, at a given plane count, follows the extent; R̄ alone
    ignores the extent, so a thin target seen at an angle (a box turned towards a convex
    mirror) got deep stacks. A flat target's normal may lie beyond the search's cap: a wall
    that the floor's rays reach at a slant is one slab along its own normal (`flat`: a flat
    target's own normal, flat_normal)."""
    cands = cap_directions(r_bar, NORMAL_SEARCH_ANGLE, NORMAL_CANDIDATES)
    if flat is not None:
        cands = np.concatenate([cands, flat[None]])
    if len(rays) > NORMAL_RAYS:
        # an even subsample of the rays sorted by direction, so that it does not depend on the
        # order of the reflector's triangles; their weights renormalised
        pick = np.lexsort(rays.T)[np.linspace(0, len(rays) - 1, NORMAL_RAYS).astype(int)]
        rays, weights = rays[pick], weights[pick] / max(float(weights[pick].sum()), 1e-300)
    unit = rays / np.maximum(np.linalg.norm(rays, axis=1, keepdims=True), 1e-300)
    # single precision: the costs only rank candidates, and it halves the time of this,
    # planning's largest array (rays × candidates)
    cos = np.maximum(unit.astype(np.float32) @ cands.T.astype(np.float32),
                     np.float32(math.cos(MAX_PARALLAX_ANGLE)))     # tan of at most 80°
    mean_tan = weights @ (np.sqrt(np.maximum(1.0 - cos * cos, 0.0)) / cos)
    s = points @ cands.T
    cost = (s.max(axis=0) - s.min(axis=0)) * mean_tan
    return cands[int(np.argmin(cost))]


# ------------------------------------------------------------------- §4.1 planes, eq. 1-3
@dataclass
class PlaneSet:
    offsets: np.ndarray        # (P+1,) positions along R̄ relative to c: plane i..i+1 bound slab i
    capped: bool               # the max_planes cap decided the spacing


def plane_extent(bv: BoundingVolume, direction: np.ndarray):
    """First and last plane offsets along R̄: through the extreme corners of B."""
    s = (bv.corners() - bv.center) @ direction
    return float(s.min()), float(s.max())


def distance_to_plane(o_bar, bv, direction, offset) -> float:
    """l_os: distance from Ō to the plane at `offset` along R̄ (clamped ≥ 0: a target cutting
    through the reflector has planes behind Ō, which we treat as touching it)."""
    return max(float((bv.center - o_bar) @ direction) + offset, 0.0)


# A ray at angle Θ from R̄ crosses a slab of thickness d sideways by d·tan Θ, which is the
# error of reading the slab at its middle. d_pix is the spacing for rays within this angle of
# R̄ (lobe and mirror directions together); a target whose rays spread wider, such as one
# seen in a convex mirror, gets planes finer by tan(reference) / tan Θ so its error stays the
# same (measurements: docs/tuning.md).
PARALLAX_REFERENCE_ANGLE = math.radians(25.0)


#: d_pix is in pixels of an image up to this many pixels high, and in this share of the
#: height above: a 1080-pixel frame takes the planes a 512-pixel one would, not twice as many
#: for about 1 % less FLIP at up to 1.4 times the time (docs/tuning.md).
PLANE_REFERENCE_HEIGHT = 512


#: Planes along a flat target's face are this much finer than d_pix asks. Its slabs are read
#: at the depth of what they hold (textures.SlabContents), and one slab holding both faces of
#: a 10 cm wall is read between them; finer, each face has its own (docs/tuning.md). A flat
#: target is thin along its planes' normal, so they are few even so.
FLAT_SPACING = 0.25


def image_size_factor(cam: CameraArrays) -> float:
    """The plane spacing's factor for an image taller than PLANE_REFERENCE_HEIGHT (1 up to it)."""
    return max(1.0, float(cam.height) / PLANE_REFERENCE_HEIGHT)


def spread_factor(spread: float) -> float:
    """The plane spacing's factor for rays spreading `spread` radians from R̄ (1 within the
    reference angle)."""
    t = math.tan(min(max(spread, 0.0), math.radians(89.0)))
    return min(1.0, math.tan(PARALLAX_REFERENCE_ANGLE) / max(t, 1e-12))


def plane_spacing(cam: CameraArrays, o_bar, bv, direction, settings: Settings,
                  spread: float = 0.0, span=None, along_face: bool = False) -> PlaneSet:
    """Eq. 1-3: d_i = d_pix · y_i / y_pix with y_i = 2 l_i tan(θ/2), l_i = l_eo + l_osi
    (camera.pixel_footprint; an orthographic pixel's width at any l_i); finer by spread_factor(spread) for rays spreading wider than the reference angle,
    and coarser by image_size_factor for an image taller than PLANE_REFERENCE_HEIGHT; finer by
    FLAT_SPACING `along_face` of a flat target. The planes run over `span` (first, last offset
    from c), by default B's corners' extent."""
    s_first, s_last = plane_extent(bv, direction) if span is None else span
    s_d = s_last - s_first
    if s_d <= 1e-9 * bv.radius:
        return PlaneSet(np.array([s_first, s_last]), False)
    l_eo = float(np.linalg.norm(cam.eye - o_bar))
    scale = max(settings.d_pix, 1e-12) * spread_factor(spread) * image_size_factor(cam)
    if along_face:
        scale *= FLAT_SPACING
    offsets = [s_first]
    s = s_first
    while s < s_last and len(offsets) <= settings.max_planes:
        l_i = l_eo + distance_to_plane(o_bar, bv, direction, s)
        s += max(scale * pixel_footprint(cam, l_i), 1e-12 * s_d)
        offsets.append(min(s, s_last))
    capped = s < s_last or (len(offsets) - 1) > settings.max_planes
    if capped:
        n = max(int(settings.max_planes), 1)
        return PlaneSet(np.linspace(s_first, s_last, n + 1), True)
    offsets[-1] = s_last
    return PlaneSet(np.array(offsets), False)
