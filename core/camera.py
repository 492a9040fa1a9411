"""Camera maths shared by the planner, the GPU passes and the tests: pinhole (perspective)
and orthographic cameras.

Everything the GPU sees is expressed relative to an *origin* (the camera eye), computed in
float64 here, so a scene translated by 1e5 loses no float32 precision in the shaders.

An orthographic camera's rays are parallel: where the perspective formulas take the eye
point, the functions below take the point at infinity along -forward (eye_homogeneous), a
pixel's footprint is its constant width instead of an angle times a distance, and the
distance that says how large a thing looks is the view's height (apparent_distance).
"""
from __future__ import annotations

import math

import numpy as np

from .scene_arrays import ORTHO_EQUIVALENT_FOV, CameraArrays


def view_matrix(cam: CameraArrays, origin: np.ndarray) -> np.ndarray:
    """World (relative to origin) → camera space, 4x4."""
    rot_t = cam.rotation.T
    m = np.eye(4)
    m[:3, :3] = rot_t
    m[:3, 3] = -rot_t @ (cam.eye - origin)
    return m


def projection_matrix(cam: CameraArrays) -> np.ndarray:
    """OpenGL projection: perspective for the vertical field of view, or orthographic for
    the image height ortho_height; both off centre by frustum_offset (NDC units)."""
    n, fa = float(cam.clip_start), float(cam.clip_end)
    m = np.zeros((4, 4))
    if cam.orthographic:
        m[0, 0] = 2.0 / (cam.ortho_height * cam.aspect)
        m[1, 1] = 2.0 / cam.ortho_height
        m[0, 3], m[1, 3] = -cam.frustum_offset[0], -cam.frustum_offset[1]
        m[2, 2] = -2.0 / (fa - n)
        m[2, 3] = -(fa + n) / (fa - n)
        m[3, 3] = 1.0
        return m
    f = 1.0 / np.tan(cam.fov_y / 2.0)
    m[0, 0] = f / cam.aspect
    m[1, 1] = f
    m[0, 2], m[1, 2] = cam.frustum_offset
    m[2, 2] = (fa + n) / (n - fa)
    m[2, 3] = 2 * fa * n / (n - fa)
    m[3, 2] = -1.0
    return m


class UnsupportedView(ValueError):
    """A view the method cannot render; the message is for the user."""


def camera_from_view(view: np.ndarray, projection: np.ndarray, width: int, height: int) -> CameraArrays:
    """The camera of a viewport: `view` world → camera (RegionView3D.view_matrix),
    `projection` camera → clip (window_matrix), an image of width × height. The inverse of
    view_matrix() and projection_matrix() above, perspective or orthographic; any other
    projection raises UnsupportedView."""
    view = np.asarray(view, np.float64)
    p = np.asarray(projection, np.float64)
    ortho = abs(p[3, 3] - 1.0) < 1e-9 and np.abs(p[3, :3]).max() < 1e-9
    if not ortho and (abs(p[3, 3]) > 1e-9 or abs(p[3, 2] + 1.0) > 1e-6):
        raise UnsupportedView("this view's projection is neither perspective nor orthographic: "
                              "Glossy Planes cannot render it")
    lin = view[:3, :3]
    # The view matrix may carry scale (a scaled camera object): keep its rotation alone.
    rotation = np.linalg.inv(lin)
    rotation /= np.linalg.norm(rotation, axis=0, keepdims=True)
    eye = -np.linalg.solve(lin, view[:3, 3])
    a, b = p[2, 2], p[2, 3]
    if ortho:
        # p[2, 2] = -2 / (f - n), p[2, 3] = -(f + n) / (f - n)
        return CameraArrays(eye=eye, rotation=rotation, fov_y=0.0, width=int(width),
                            height=int(height), clip_start=float((b + 1.0) / a),
                            clip_end=float((b - 1.0) / a), ortho_height=float(2.0 / p[1, 1]),
                            frustum_offset=(float(-p[0, 3]), float(-p[1, 3])))
    # p[2, 2] = (f + n) / (n - f), p[2, 3] = 2 f n / (n - f)
    near, far = b / (a - 1.0), b / (a + 1.0)
    # The aspect is the image's; p[0, 0] follows from it (Blender sizes a view's frustum to its region).
    return CameraArrays(eye=eye, rotation=rotation, fov_y=float(2.0 * np.arctan(1.0 / p[1, 1])),
                        width=int(width), height=int(height), clip_start=float(near),
                        clip_end=float(far), frustum_offset=(float(p[0, 2]), float(p[1, 2])))


def view_projection(cam: CameraArrays, origin: np.ndarray) -> np.ndarray:
    return projection_matrix(cam) @ view_matrix(cam, origin)


def eye_homogeneous(cam: CameraArrays, origin: np.ndarray) -> np.ndarray:
    """(4,) the camera's centre relative to origin, homogeneous: (eye, 1), or for an
    orthographic camera the point at infinity (-forward, 0). The shaders' view ray to p is
    normalize(p · w - xyz) for both."""
    if cam.orthographic:
        return np.append(-cam.forward, 0.0)
    return np.append(np.asarray(cam.eye, np.float64) - origin, 1.0)


def toward_eye(cam: CameraArrays, points: np.ndarray) -> np.ndarray:
    """(N,3) points → (N,3) vectors from each point toward the eye (eye - p); for an
    orthographic camera, -forward (unit) at every point."""
    points = np.asarray(points, np.float64)
    if cam.orthographic:
        return np.broadcast_to(-cam.forward, points.shape).copy()
    return np.asarray(cam.eye, np.float64) - points


def pixel_footprint(cam: CameraArrays, path_length: float) -> float:
    """The width one pixel covers across a ray from the eye at `path_length` (the image
    plane's pixel pitch at that distance); an orthographic pixel's constant width."""
    if cam.orthographic:
        return cam.ortho_height / cam.height
    return 2.0 * math.tan(cam.fov_y / 2.0) / cam.height * path_length


def ray_footprint(cam: CameraArrays, path_length: float, psi: float) -> float:
    """§4.2's w = 2 l tan(ψ/2) of a ray bundle ψ wide after `path_length` from a perspective
    eye. An orthographic camera's parallel rays keep their width: ψ's share of its
    equivalent view (ORTHO_EQUIVALENT_FOV) times its view height; one pixel's width for
    ψ = pixel_angle."""
    if cam.orthographic:
        return float(psi) / ORTHO_EQUIVALENT_FOV * cam.ortho_height
    return 2.0 * path_length * math.tan(psi / 2.0)


def depth_offset(cam: CameraArrays) -> float:
    """What the shaders add to view_distance so that a depth is one from an eye: 0 for a
    perspective camera; for an orthographic one, whose depths run from its position (even
    negative: a viewport's near plane lies behind it), its near plane put at the equivalent
    eye's distance, its view height. Depth ratios (the resolve's edge test) then behave as
    in the equivalent perspective view wherever the camera object stands."""
    return cam.ortho_height - float(cam.clip_start) if cam.orthographic else 0.0


def apparent_distance(cam: CameraArrays, points: np.ndarray) -> np.ndarray:
    """(N,3) → (N,) the distance that says how large a thing at each point looks: from the
    eye; for an orthographic camera, that of its equivalent perspective eye (its view
    height, ORTHO_EQUIVALENT_FOV), everywhere."""
    points = np.atleast_2d(np.asarray(points, np.float64))
    if cam.orthographic:
        return np.full(len(points), cam.ortho_height / (2.0 * math.tan(ORTHO_EQUIVALENT_FOV / 2.0)))
    return np.linalg.norm(points - np.asarray(cam.eye, np.float64), axis=1)


def to_clip(points: np.ndarray, cam: CameraArrays) -> np.ndarray:
    """(N,3) world points → (N,4) clip coordinates (float64, origin = eye)."""
    vp = view_projection(cam, cam.eye)
    p = np.concatenate([points - cam.eye, np.ones((len(points), 1))], axis=1)
    return p @ vp.T


def project_to_pixel(points: np.ndarray, cam: CameraArrays) -> np.ndarray:
    """(N,3) world points → (N,2) pixel coordinates (x right, y down from the top row),
    pixel centres at half-integers. Points behind a perspective eye give NaN."""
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
