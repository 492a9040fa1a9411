"""Where each slab's sample texture is drawn from (§4.3, extended).

The paper draws a slab orthographically along R̄, and a ray reads it where it crosses the
slab's read depth (its middle, or a flat face in it): a ray at angle Θ from R̄ is then
d·tan Θ off sideways, and a face edge-on to R̄ (a box's side) shows in no slab at all. A
plane reflector's mirror rays all leave its mirror image of the eye, E'. Drawn in
perspective from E' onto the read plane instead, the texel where a mirror ray crosses that
plane shows the first surface along that very ray inside the slab, whatever the slab's
thickness, and a box's sides are as wide as the mirror shows them. Only a lobe ray's angle
from its pixel's mirror ray is left to parallax. The reads are unchanged: a point of the read
plane projects onto itself.

A curved reflector's mirror rays that reach one target leave nearly one point too, the
eye's virtual image in that part of the mirror (inside a convex one): their least-squares
apex (ray_apex). Its slabs are drawn from there where the rays pass it closer, as seen from
the target, than they stray from R̄.

Every point of a target must lie in front of the eye along R̄ (the projection's w > 0).
Where not (or for an orthographic camera's plane reflector, whose rays are parallel) the
slab is drawn along R̄ as the paper does.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from ..lights import plane_of
from ..scene_arrays import CameraArrays, MeshArrays

#: A reflector is a plane when its corners lie within this share of its extent of one plane
#: and its shading normals within this of that plane's normal (1 - cos).
PLANAR_TOLERANCE = 1e-6
#: Slabs are drawn from E' only for a lobe narrower than this half-angle (to the cutoff):
#: wider, its rays stray too far from the mirror rays E' serves (docs/tuning.md).
EYE_MAX_LOBE = math.radians(20.0)
#: ray_apex's lines are parallel (an orthographic camera over a plane) past this condition
#: number of their normal-plane projectors' sum.
APEX_MAX_CONDITION = 1e8
#: E' must lie this share of the target's radius behind its first plane: a projection centre
#: on the slabs would magnify the nearest ones without bound.
EYE_MARGIN = 0.05


def reflector_plane(refl: MeshArrays):
    """(point, unit normal) of a reflector whose faces (lights.plane_of, to PLANAR_TOLERANCE)
    and shading normals all lie in one plane; None otherwise (or for no faces)."""
    plane = plane_of(refl.positions, PLANAR_TOLERANCE)
    if plane is None:
        return None
    point, n = plane
    nrm = np.asarray(refl.normals, np.float64)
    lengths = np.linalg.norm(nrm, axis=1)
    known = lengths > 0.5                              # zero where the normal is unknown
    if known.any() and (np.abs(nrm[known] @ n) / lengths[known]).min() < 1.0 - PLANAR_TOLERANCE:
        return None
    return point, n


def mirrored_eye(reflectors, cam: CameraArrays) -> Optional[np.ndarray]:
    """E': the eye mirrored in the one plane reflector of `reflectors`; None for several
    reflectors, a curved one, or an orthographic camera (its rays meet at no point)."""
    if len(reflectors) != 1 or cam.orthographic:
        return None
    plane = reflector_plane(reflectors[0])
    if plane is None:
        return None
    p, n = plane
    eye = np.asarray(cam.eye, np.float64)
    return eye - 2.0 * float((eye - p) @ n) * n


def ray_apex(points: np.ndarray, rays: np.ndarray, weights: np.ndarray, center):
    """(x, residual) for the lines points + t rays ((N, 3) each) weighted by `weights` (sum
    1): x the point nearest them all in the least-squares sense, residual the weighted RMS of
    each line's distance from x over |center - x| (radians: how far the line from x to a point
    at `center` strays from the ray). (None, inf) where the lines are (nearly) parallel."""
    d = rays / np.maximum(np.linalg.norm(rays, axis=1, keepdims=True), 1e-12)
    proj = np.eye(3)[None] - d[:, :, None] * d[:, None, :]   # onto each line's normal plane
    a = np.einsum("i,ijk->jk", weights, proj)
    if np.linalg.cond(a) > APEX_MAX_CONDITION:
        return None, math.inf
    x = np.linalg.solve(a, np.einsum("i,ijk,ik->j", weights, proj, points))
    off = np.linalg.norm(np.einsum("ijk,ik->ij", proj, x - points), axis=1)
    return x, float(np.sqrt(weights @ off ** 2)) / max(float(np.linalg.norm(center - x)), 1e-12)


def slab_eye(eye: Optional[np.ndarray], center, direction, first_offset: float,
             radius: float) -> Optional[np.ndarray]:
    """`eye` (E' or an apex) where the target's slabs can be drawn from it: behind the first
    plane along R̄ by EYE_MARGIN of the radius; None otherwise (drawn along R̄)."""
    if eye is None:
        return None
    depth = float((np.asarray(eye) - center) @ direction)
    return np.asarray(eye, np.float64) if depth < first_offset - EYE_MARGIN * radius else None


def projected_uv(rel: np.ndarray, eye_rel: Optional[np.ndarray], axis_u, axis_v, direction,
                 depth, radius: float) -> np.ndarray:
    """(..., 2) the planes' uv ([0, 1]² over the 2λ square) of points `rel` (..., 3, relative
    to the target's centre c) projected from `eye_rel` (the eye - c; None: along R̄) onto the plane
    at offset `depth` (broadcast against rel's leading axes) along R̄."""
    u, v = rel @ axis_u, rel @ axis_v
    if eye_rel is not None:
        e_u, e_v, e_r = float(eye_rel @ axis_u), float(eye_rel @ axis_v), float(eye_rel @ direction)
        scale = (np.asarray(depth) - e_r) / np.maximum(rel @ direction - e_r, 1e-12)
        u, v = e_u + (u - e_u) * scale, e_v + (v - e_v) * scale
    return np.stack([u, v], axis=-1) / (2.0 * radius) + 0.5


def slab_matrix(center, u, v, r, near: float, far: float, depth: float, radius: float,
                eye=None) -> np.ndarray:
    """The 4×4 clip matrix of one slab's texture, for points relative to the render's
    origin (center and eye relative to it too). Clip x, y: the planes' square ([-1, 1]² over
    2λ) on the plane at offset `depth` along R̄; clip depth maps offsets [near, far] from c
    onto [-1, 1], nearest to the reflector first. Along R̄ (eye None, orthographic) or in
    perspective from `eye` (E' or an apex)."""
    c = np.asarray(center, np.float64)
    m = np.zeros((4, 4))
    if eye is None:
        span = max(far - near, 1e-12)
        m[0, :3], m[0, 3] = u / radius, -(u @ c) / radius
        m[1, :3], m[1, 3] = v / radius, -(v @ c) / radius
        m[2, :3] = 2.0 * r / span
        m[2, 3] = -2.0 * (r @ c) / span - 2.0 * near / span - 1.0
        m[3, 3] = 1.0
        return m
    e = np.asarray(eye, np.float64) - c
    e_u, e_v, e_r = float(e @ u), float(e @ v), float(e @ r)
    h_m, h_n, h_f = depth - e_r, near - e_r, far - e_r      # depths from the eye along R̄
    # x (relative to c) projects to e + (x - e) h_m / h(x) with h(x) = x·r - e_r: clip x =
    # (h_m x·u + e_u x·r - e_u depth) / λ over w = h(x)
    m[0, :3], m[0, 3] = (h_m * u + e_u * r) / radius, -(h_m * (u @ c) + e_u * (r @ c) + e_u * depth) / radius
    m[1, :3], m[1, 3] = (h_m * v + e_v * r) / radius, -(h_m * (v @ c) + e_v * (r @ c) + e_v * depth) / radius
    # depth: -1 at h_n, +1 at h_f, as a + b / h (linear in clip space: a h + b)
    span = max(h_f - h_n, 1e-12)
    a, b = (h_n + h_f) / span, -2.0 * h_n * h_f / span
    m[2, :3], m[2, 3] = a * r, a * (-(r @ c) - e_r) + b
    m[3, :3], m[3, 3] = r, -(r @ c) - e_r
    return m
