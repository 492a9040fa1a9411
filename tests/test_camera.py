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


# ------------------------------------------------------------------------- orthographic
def _ortho(eye, target, width=100, height=80, ortho_height=4.0):
    from dataclasses import replace
    return replace(look_at(eye, target, width, height), fov_y=0.0, ortho_height=ortho_height)


def test_orthographic_footprints_are_one_pixel_wide_at_any_distance():
    cam = _ortho([0, -6, 3], [0, 0, 0.5])
    width = 4.0 / 80
    assert camera.pixel_footprint(cam, 1.0) == camera.pixel_footprint(cam, 50.0) == pytest.approx(width)
    assert camera.ray_footprint(cam, 7.0, cam.pixel_angle) == pytest.approx(width)
    assert camera.ray_footprint(cam, 7.0, 3 * cam.pixel_angle) == pytest.approx(3 * width)
    # as large as in the equivalent perspective view: λ over its view height
    assert camera.apparent_distance(cam, np.zeros((2, 3))) == pytest.approx([4.0, 4.0])
    assert np.allclose(camera.toward_eye(cam, np.ones((3, 3))), -cam.forward)
    h = camera.eye_homogeneous(cam, cam.eye)
    assert h[3] == 0.0 and np.allclose(h[:3], -cam.forward)


def test_orthographic_depths_are_from_an_eye_even_behind_the_camera():
    """An orthographic viewport's near plane lies behind its camera (Blender: -clip_end / 2):
    with depth_offset every visible depth is at least the view height, as from the
    equivalent eye, so the resolve's relative depth test has a positive scale."""
    from dataclasses import replace
    cam = replace(_ortho([0, -6, 3], [0, 0, 0.5]), clip_start=-50.0, clip_end=100.0)
    depths = np.linspace(cam.clip_start, cam.clip_end, 7)      # dot(p - eye, forward)
    assert np.all(depths + camera.depth_offset(cam) >= cam.ortho_height - 1e-9)
    assert camera.depth_offset(look_at([0, -6, 3], [0, 0, 0.5])) == 0.0


def test_orthographic_plan_spaces_planes_and_texels_by_the_pixel_width():
    """A box over a floor seen by parallel rays: the floor's mirror rays are all one
    direction, the planes are d_pix pixel widths apart whatever their distance, each slab's
    texels one ray footprint (the pixel width, psi = pixel_angle), and per-vertex mode leaves
    the floor unrefined (parallel rays map it onto a plane affinely)."""
    from core import planning
    from core.scene_arrays import SceneArrays, WorldArrays
    from planning_cases import box_mesh, floor_mesh
    cam = _ortho([0, -6, 3], [0, 0, 0.5], 96, 96, 4.0)
    floor = floor_mesh(6.0)
    box = box_mesh("Box", [-0.4, -0.4, 0.1], [0.4, 0.4, 0.9])
    scene = SceneArrays(cam, WorldArrays(), [floor, box])
    settings = planning.Settings(d_pix=4.0, max_planes=64)
    samples = planning.mirror_samples(floor, cam, 1.0)
    want = cam.forward * np.array([1, 1, -1])
    assert np.allclose(samples.rays.reshape(-1, 3), want, atol=1e-9)
    plan = planning.plan_scene(scene, settings)
    tp = next(t for t in plan.targets if t.name == "Box" and not t.skipped)
    pixel = 4.0 / 96
    steps = np.diff(tp.offsets)
    assert not tp.planes_capped
    assert np.allclose(steps[:-1], 4.0 * pixel)      # the last slab ends at the box's far side
    texels = [planning.next_pow2(2 * tp.radius / pixel) for _ in tp.resolutions]
    assert [r for r in tp.resolutions if r] == [t for t, r in zip(texels, tp.resolutions) if r]
    a, b = floor.triangles().reshape(-1, 3), np.roll(floor.triangles(), -1, axis=1).reshape(-1, 3)
    assert not planning.refinement._edges_to_split(a, b, cam, 1e-6).any()
