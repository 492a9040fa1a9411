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
    m[0, 2], m[1, 2] = cam.frustum_offset
    m[2, 2] = (fa + n) / (n - fa)
    m[2, 3] = 2 * fa * n / (n - fa)
    m[3, 2] = -1.0
    return m


class UnsupportedView(ValueError):
    """A view the method cannot render (orthographic); the message is for the user."""


def camera_from_view(view: np.ndarray, projection: np.ndarray, width: int, height: int) -> CameraArrays:
    """The pinhole camera of a viewport: `view` world → camera (RegionView3D.view_matrix),
    `projection` camera → clip (window_matrix), an image of width × height. The inverse of
    view_matrix() and projection_matrix() above. Orthographic projections raise
    UnsupportedView: the planes' spacing and footprints (eq. 1-3) assume an eye point."""
    view = np.asarray(view, np.float64)
    p = np.asarray(projection, np.float64)
    if abs(p[3, 3]) > 1e-9 or abs(p[3, 2] + 1.0) > 1e-6:
        raise UnsupportedView("orthographic views are not supported by Glossy Planes: switch the "
                              "viewport to perspective (View > Perspective/Orthographic, numpad 5)")
    lin = view[:3, :3]
    # The view matrix may carry scale (a scaled camera object): keep its rotation alone.
    rotation = np.linalg.inv(lin)
    rotation /= np.linalg.norm(rotation, axis=0, keepdims=True)
    eye = -np.linalg.solve(lin, view[:3, 3])
    # p[2, 2] = (f + n) / (n - f), p[2, 3] = 2 f n / (n - f)
    a, b = p[2, 2], p[2, 3]
    near, far = b / (a - 1.0), b / (a + 1.0)
    # The aspect is the image's; p[0, 0] follows from it (Blender sizes a view's frustum to its region).
    return CameraArrays(eye=eye, rotation=rotation, fov_y=float(2.0 * np.arctan(1.0 / p[1, 1])),
                        width=int(width), height=int(height), clip_start=float(near),
                        clip_end=float(far), frustum_offset=(float(p[0, 2]), float(p[1, 2])))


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
