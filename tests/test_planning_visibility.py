"""§4.1 visibility by the reflector's own mirror rays against the target's box: what a room
has (walls on the floor's edges, a ceiling, a target enclosing the reflector or behind the
camera) is seen, and what no ray or lobe reaches is still skipped. Plain numpy."""
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core import planning  # noqa: E402
from core.planning import visibility  # noqa: E402
from core.scene_arrays import MeshArrays  # noqa: E402
from planning_cases import box_mesh, floor_mesh, look_at  # noqa: E402

CAM = look_at([0.3, -1.8, 1.5], [-0.1, 1.2, 0.5], 128, 128, math.radians(84))


def test_ray_box_hits():
    lo, hi = np.zeros(3), np.ones(3)
    p = np.array([[-1, 0.5, 0.5], [-1, 0.5, 0.5], [0.5, 0.5, 0.5], [2, 0.5, 0.5], [-1, 2, 0.5], [0.5, 0.5, -1]])
    r = np.array([[1, 0, 0], [-1, 0, 0], [0, 0, 1], [1, 0, 0], [1, 0, 0], [0, 0, 1]], float)
    assert list(visibility.ray_box_hits(p, r, lo, hi)) == [True, False, True, False, False, True]
    # a flat box (a wall): a ray along its plane through it, and one crossing it
    flat_hi = np.array([1.0, 0.0, 1.0])
    q = np.array([[0.5, -1, 0.5], [-1, 0, 0.5]])
    s = np.array([[0, 1, 0], [1, 0, 0]], float)
    assert visibility.ray_box_hits(q, s, lo, flat_hi).all()


def test_lobe_reaches():
    p = np.zeros((2, 3))
    r = np.array([[1.0, 0, 0], [0, 0, 1.0]])
    # sphere of radius 1 at distance 10 along x, or 45° off the second ray
    c = np.array([10.0, 0, 0])
    assert list(visibility.lobe_reaches(p, r, c, 1.0, 0.0)) == [True, False]
    assert list(visibility.lobe_reaches(p, r, c, 1.0, math.radians(85))) == [True, True]


@pytest.mark.parametrize("lo, hi", [
    ([-2.01, -2, 0], [-1.99, 2, 2.6]),        # a wall standing on the floor's left edge
    ([-2, 1.99, 0], [2, 2.01, 2.6]),          # the back wall
    ([-2, -2, 2.59], [2, 2, 2.61]),           # the ceiling
    ([-2, -2, 0], [2, 2, 2.6]),               # a room around the floor and the camera
], ids=["wall", "back wall", "ceiling", "enclosing"])
def test_room_shell_is_seen_by_the_floor(lo, hi):
    """The paper's square through c facing the floor misses these (n = 0); the floor's mirror
    rays meet each box, and R̄ rises from the floor."""
    target = box_mesh("t", lo, hi)
    tp = planning.plan_target(target, [floor_mesh(4.0)], CAM, planning.Settings(), 0.01)
    assert not tp.skipped, tp.reason
    vis = planning.visible_reflector_triangles([floor_mesh(4.0)], CAM, planning.bounding_volume(target))
    assert vis.mean_direction[2] > 0 and tp.visible_triangles == vis.count > 0


def test_target_behind_the_camera_is_seen_in_a_wall():
    """A glossy wall in front of the camera reflects a box behind it."""
    cam = look_at([0, -2, 1], [0, 0, 1], 64, 64)
    wall = MeshArrays("Wall", "REFLECTOR", np.array([[-2, 0, 0], [2, 0, 0], [2, 0, 2],
                                                     [-2, 0, 0], [2, 0, 2], [-2, 0, 2]], float),
                      np.tile(np.float32([0, -1, 0]), (6, 1)), np.ones((6, 3), np.float32))
    behind = box_mesh("behind", [-0.3, -3.5, 0.7], [0.3, -3.0, 1.3])
    tp = planning.plan_target(behind, [wall], cam, planning.Settings(), 0.01)
    assert not tp.skipped, tp.reason
    assert tp.direction[1] < -0.9           # R̄ runs back from the wall, past the camera


def test_out_of_reach_is_still_skipped_with_its_reason():
    below = box_mesh("below", [-0.5, 0.5, -2], [0.5, 1.5, -1])
    tp = planning.plan_target(below, [floor_mesh()], CAM, planning.Settings(), 0.01)
    assert tp.skipped and "n = 0" in tp.reason
    # far off to the side: no mirror ray, and beyond the lobe's cutoff of a sharp floor
    aside = box_mesh("aside", [40, 40, 0], [41, 41, 1])
    sharp = floor_mesh(4.0)
    sharp.shine = 1e5
    tp = planning.plan_target(aside, [sharp], CAM, planning.Settings(), 0.01)
    assert tp.skipped and "n = 0" in tp.reason


def test_lobe_reaches_what_the_mirror_rays_pass_by():
    """A box just beyond where the floor's mirror rays arrive: a rough floor's lobe reaches it
    (counted, planned), a near-mirror floor's does not (skipped)."""
    cam = look_at([0, -4, 1.0], [0, 0, 0], 64, 64, math.radians(30))
    box = box_mesh("aside", [3.5, 3, 0.2], [4, 3.5, 0.7])
    rough, sharp = floor_mesh(2.0), floor_mesh(2.0)
    rough.shine, sharp.shine = 10.0, 1e6
    mirror_only = planning.visible_reflector_triangles([sharp], cam, planning.bounding_volume(box))
    assert mirror_only.count == 0
    assert not planning.plan_target(box, [rough], cam, planning.Settings(), 0.01).skipped
    assert planning.plan_target(box, [sharp], cam, planning.Settings(), 0.01).skipped


def test_bounding_volume():
    bv = planning.bounding_volume(box_mesh("t", [0, 0, 0], [2, 2, 2]))
    assert np.allclose(bv.center, [1, 1, 1])
    assert bv.radius == pytest.approx(math.sqrt(3))


def test_visibility_mirror_floor():
    cam = look_at([0, -4, 2], [0, 1, 0])
    target = box_mesh("t", [-0.5, 0.5, 0], [0.5, 1.5, 1])
    bv = planning.bounding_volume(target)
    vis = planning.visible_reflector_triangles([floor_mesh()], cam, bv)
    assert vis.count > 0
    # the mirror rays of a floor rise: R̄ points up and away from the camera
    assert vis.mean_direction[2] > 0 and vis.mean_direction[1] > 0
    assert vis.mean_point[2] == pytest.approx(0.0, abs=1e-12)


def test_target_below_floor_is_skipped():
    cam = look_at([0, -4, 2], [0, 1, 0])
    below = box_mesh("below", [-0.5, 0.5, -2], [0.5, 1.5, -1])
    tp = planning.plan_target(below, [floor_mesh()], cam, planning.Settings(), 0.01)
    assert tp.skipped and "n = 0" in tp.reason


def test_small_target_far_from_the_floors_centre_is_seen():
    """The initial plane faces the nearest reflector point: a small box near the corner of a
    large floor is reflected (facing the floor's centre, its plane is nearly parallel to the
    floor's mirror rays and n = 0)."""
    cam = look_at([0, -4.5, 1.6], [0, 0, 0], 256, 256)
    box = box_mesh("corner", [-1.0, -0.4, 0], [-0.8, -0.2, 0.25])
    bv = planning.bounding_volume(box)
    vis = planning.visible_reflector_triangles([floor_mesh(6.0)], cam, bv)
    assert vis.count > 0 and vis.mean_direction[2] > 0.2      # up from the floor
