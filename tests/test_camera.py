"""The camera helpers planning builds on (core/camera.py). Plain numpy, no Blender."""
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core import camera  # noqa: E402
from planning_cases import look_at  # noqa: E402


def test_projection_centre_and_up():
    cam = look_at([0, -5, 0], [0, 0, 0], 200, 100)
    px = camera.project_to_pixel(np.array([[0, 0, 0], [0, 0, 1]]), cam)
    assert px[0] == pytest.approx([100, 50], abs=1e-9)
    assert px[1, 1] < 50            # up in the world is up in the picture (row 0 = top)
    # a point at the top edge of the vertical field of view lands on row 0
    top = np.array([[0, 0, 5 * math.tan(cam.fov_y / 2)]])
    assert camera.project_to_pixel(top, cam)[0, 1] == pytest.approx(0, abs=1e-6)


@pytest.mark.parametrize("n", [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0.3, -0.5, 0.81]])
def test_orthonormal_basis(n):
    n = np.asarray(n, float) / np.linalg.norm(n)
    t, b = camera.orthonormal_basis(n)
    m = np.stack([t, b, n])
    assert np.allclose(m @ m.T, np.eye(3), atol=1e-12)
    assert np.allclose(np.cross(t, b), n, atol=1e-12)


def test_frustum_keeps_huge_triangle_covering_view():
    cam = look_at([0, -5, 1], [0, 0, 0])
    tri = np.array([[[-1e3, -1e3, 0], [1e3, -1e3, 0], [0, 1e3, 0]]])   # no corner in view
    behind = np.array([[[0, -10, 0], [1, -10, 0], [0, -11, 0]]])
    assert camera.triangles_in_frustum(tri, cam)[0]
    assert not camera.triangles_in_frustum(behind, cam)[0]
