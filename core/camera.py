"""Pinhole camera maths shared by the planner, the GPU passes and the tests.

Everything the GPU sees is expressed relative to an *origin* (the camera eye), computed in
float64 here, so a scene translated by 1e5 loses no float32 precision in the shaders.
"""
from __future__ import annotations

import numpy as np

from .scene_arrays import CameraArrays


def view_matrix(cam: CameraArrays, origin: np.ndarray) -> np.ndarray:
    """World (relative to origin) → camera space, 4x4."""
    rot_t = cam.rotation.T
    m = np.eye(4)
    m[:3, :3] = rot_t
    m[:3, 3] = -rot_t @ (cam.eye - origin)
    return m


def projection_matrix(cam: CameraArrays) -> np.ndarray:
    """OpenGL perspective projection for the vertical field of view."""
    f = 1.0 / np.tan(cam.fov_y / 2.0)
    n, fa = float(cam.clip_start), float(cam.clip_end)
    m = np.zeros((4, 4))
    m[0, 0] = f / cam.aspect
    m[1, 1] = f
    m[2, 2] = (fa + n) / (n - fa)
    m[2, 3] = 2 * fa * n / (n - fa)
    m[3, 2] = -1.0
    return m


def view_projection(cam: CameraArrays, origin: np.ndarray) -> np.ndarray:
    return projection_matrix(cam) @ view_matrix(cam, origin)


def to_clip(points: np.ndarray, cam: CameraArrays) -> np.ndarray:
    """(N,3) world points → (N,4) clip coordinates (float64, origin = eye)."""
    vp = view_projection(cam, cam.eye)
    p = np.concatenate([points - cam.eye, np.ones((len(points), 1))], axis=1)
    return p @ vp.T


def project_to_pixel(points: np.ndarray, cam: CameraArrays) -> np.ndarray:
    """(N,3) world points → (N,2) pixel coordinates (x right, y down from the top row),
    pixel centres at half-integers. Points behind the eye give NaN."""
    clip = to_clip(np.atleast_2d(points), cam)
    w = clip[:, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        ndc = clip[:, :2] / w[:, None]
    ndc[w <= 0] = np.nan
    x = (ndc[:, 0] * 0.5 + 0.5) * cam.width
    y = (1.0 - (ndc[:, 1] * 0.5 + 0.5)) * cam.height
    return np.stack([x, y], axis=1)


def triangles_in_frustum(tris: np.ndarray, cam: CameraArrays) -> np.ndarray:
    """(T,3,3) → bool (T,): False only when all three corners lie outside one frustum
    plane (conservative, so a floor of two huge triangles still counts)."""
    if len(tris) == 0:
        return np.zeros(0, bool)
    clip = to_clip(tris.reshape(-1, 3), cam).reshape(-1, 3, 4)
    x, y, z, w = clip[..., 0], clip[..., 1], clip[..., 2], clip[..., 3]
    outside = np.zeros(len(tris), bool)
    for side in (x > w, x < -w, y > w, y < -w, z > w, z < -w):
        outside |= side.all(axis=1)
    return ~outside


def orthonormal_basis(n: np.ndarray):
    """Duff et al. 2017 branchless frame around unit n: returns (t, b) with t×b = n."""
    s = 1.0 if n[2] >= 0 else -1.0
    a = -1.0 / (s + n[2])
    b = n[0] * n[1] * a
    t = np.array([1.0 + s * n[0] * n[0] * a, s * b, -s * n[0]])
    bb = np.array([b, s + n[1] * n[1] * a, -n[1]])
    return t, bb
