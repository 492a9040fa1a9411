"""§4.1 eq. 1-3: the sample planes (core/planning/planes.py). Plain numpy, no Blender."""
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core import planning  # noqa: E402
from planning_cases import box_mesh, floor_mesh, look_at, sphere_mesh  # noqa: E402


def test_plane_spacing_eq_1_3():
    cam = look_at([0, -4, 2], [0, 1, 0], 100, 100, math.radians(60))
    target = box_mesh("t", [-0.5, 0.5, 0], [0.5, 1.5, 1])
    bv = planning.bounding_volume(target)
    r = np.array([0.0, 0.0, 1.0])           # planes horizontal
    o = np.array([0.0, 0.0, 0.0])
    s = planning.Settings(d_pix=2.0, max_planes=100)
    ps = planning.plane_spacing(cam, o, bv, r, s)
    # first plane through the lowest corner (offset -0.5 from c), last through the highest
    assert ps.offsets[0] == pytest.approx(-0.5) and ps.offsets[-1] == pytest.approx(0.5)
    l_eo = np.linalg.norm(cam.eye - o)
    l0 = l_eo + 0.0                          # plane 0 touches Ō's height: l_os0 = 0
    d0 = 2.0 * 2 * l0 * math.tan(math.radians(30)) / 100
    assert ps.offsets[1] - ps.offsets[0] == pytest.approx(d0)
    d1 = 2.0 * 2 * (l_eo + d0) * math.tan(math.radians(30)) / 100
    assert ps.offsets[2] - ps.offsets[1] == pytest.approx(d1)
    # smallest n with Σ d_i > s_d: one step fewer would not reach the last plane
    steps = np.diff(ps.offsets)
    assert steps[:-1].sum() < 1.0 <= steps[:-1].sum() + 2.0 * 2 * (l_eo + steps[:-1].sum()) * math.tan(math.radians(30)) / 100
    assert not ps.capped


def test_planes_of_a_tall_image_are_those_of_the_reference_height():
    """d_pix counts pixels of an image up to PLANE_REFERENCE_HEIGHT high: the same view at
    twice that height gets the same planes, and at the reference height and below, as many
    more as it has pixels."""
    h = planning.PLANE_REFERENCE_HEIGHT
    bv = planning.bounding_volume(box_mesh("t", [-0.5, 0.5, 0], [0.5, 1.5, 1]))
    r, o = np.array([0.0, 0.0, 1.0]), np.zeros(3)
    s = planning.Settings(d_pix=2.0, max_planes=1000)
    spacing = {n: planning.plane_spacing(look_at([0, -4, 2], [0, 1, 0], n, n, math.radians(60)), o, bv, r, s)
               for n in (h // 2, h, 2 * h)}
    assert np.allclose(spacing[2 * h].offsets, spacing[h].offsets)
    first = {n: p.offsets[1] - p.offsets[0] for n, p in spacing.items()}
    assert first[h // 2] == pytest.approx(2.0 * first[h])


def test_wide_ray_spread_gets_finer_planes():
    """Rays straying Θ from R̄ cross a slab sideways by d·tan Θ: past the reference angle the
    spacing shrinks by tan(reference) / tan Θ, so that error stays what d_pix allows."""
    cam = look_at([0, -4, 2], [0, 1, 0], 100, 100, math.radians(60))
    bv = planning.bounding_volume(box_mesh("t", [-0.5, 0.5, 0], [0.5, 1.5, 1]))
    r, o = np.array([0.0, 0.0, 1.0]), np.zeros(3)
    s = planning.Settings(d_pix=2.0, max_planes=1000)
    narrow = planning.plane_spacing(cam, o, bv, r, s, spread=math.radians(10))
    assert np.allclose(narrow.offsets, planning.plane_spacing(cam, o, bv, r, s).offsets)
    wide = math.radians(50)
    f = math.tan(planning.PARALLAX_REFERENCE_ANGLE) / math.tan(wide)
    ps = planning.plane_spacing(cam, o, bv, r, s, spread=wide)
    l_eo = np.linalg.norm(cam.eye - o)
    assert ps.offsets[1] - ps.offsets[0] == pytest.approx(f * 2.0 * 2 * l_eo * math.tan(math.radians(30)) / 100)
    assert len(ps.offsets) > 1.5 * len(narrow.offsets)
    assert planning.spread_factor(0.0) == 1.0 and 0 < planning.spread_factor(math.radians(89.9)) < 0.01


def test_planes_along_a_flat_targets_face_are_finer():
    """Along a flat target's face the spacing is FLAT_SPACING of d_pix's, so a 10 cm wall's
    two faces, read at the depth of what their slab holds, each get a slab of their own."""
    cam = look_at([0, -4, 2], [0, 1, 0], 384, 384, math.radians(60))
    wall = box_mesh("wall", [-2.0, 1.0, 0.0], [2.0, 1.1, 2.6])
    bv = planning.bounding_volume(wall)
    r, o = np.array([0.0, 1.0, 0.0]), np.zeros(3)
    s = planning.Settings(d_pix=8.0, max_planes=1000)
    span = planning.mesh_span(wall, bv, r)
    box = planning.plane_spacing(cam, o, bv, r, s, span=span)
    flat = planning.plane_spacing(cam, o, bv, r, s, span=span, along_face=True)
    finer = planning.plane_spacing(cam, o, bv, r, planning.Settings(d_pix=8.0 * planning.FLAT_SPACING,
                                                                    max_planes=1000), span=span)
    assert np.allclose(flat.offsets, finer.offsets)
    assert len(box.offsets) == 2 and len(flat.offsets) >= 3     # one slab, then one a face


def test_ray_spread_of_a_convex_mirror_is_wide():
    """A target seen in a ball: its mirror rays leave the ball in many directions (the plan
    records the spread and refines its planes); seen in a floor they run nearly parallel."""
    cam = look_at([0, -4, 1], [0, 0, 1], 64, 64, math.radians(40))
    box = box_mesh("t", [1.2, -0.3, 0.5], [1.6, 0.3, 1.5])
    s = planning.Settings()
    lobe = planning.settings_half_angle(s, 100.0)          # both reflectors at shine 100
    floor = planning.plan_target(box, [floor_mesh(8.0)], cam, s, 0.01)
    ball = planning.plan_target(box, [sphere_mesh((0.0, 0.0, 1.0), 0.8, shine=100.0)], cam, s, 0.01)
    assert not floor.skipped and not ball.skipped
    assert floor.ray_spread - lobe < math.radians(15)
    assert ball.ray_spread - lobe > 1.5 * (floor.ray_spread - lobe)


def test_plane_cap_bites():
    cam = look_at([0, -4, 2], [0, 1, 0])
    bv = planning.bounding_volume(box_mesh("t", [-0.5, 0.5, 0], [0.5, 1.5, 1]))
    ps = planning.plane_spacing(cam, np.zeros(3), bv, np.array([0, 0, 1.0]),
                                planning.Settings(d_pix=1e-6, max_planes=7))
    assert ps.capped and len(ps.offsets) == 8


def test_flat_target_one_plane():
    cam = look_at([0, -4, 2], [0, 1, 0])
    flat = box_mesh("t", [-0.5, 0.5, 1], [0.5, 1.5, 1])
    bv = planning.bounding_volume(flat)
    ps = planning.plane_spacing(cam, np.zeros(3), bv, np.array([0, 0, 1.0]), planning.Settings())
    assert len(ps.offsets) == 2


def test_cap_directions_cover_the_cap():
    axis = np.array([0.3, -0.2, 0.93]) / np.linalg.norm([0.3, -0.2, 0.93])
    d = planning.planes.cap_directions(axis, math.radians(40), 256)
    assert np.allclose(d[0], axis) and np.allclose(np.linalg.norm(d, axis=1), 1.0)
    angle = np.degrees(np.arccos(np.clip(d @ axis, -1, 1)))
    assert angle.max() <= 40.0 + 1e-9 and angle.max() > 38.0
    # even over the cap: the half-angle of half the cap's area holds about half the directions
    half = np.degrees(np.arccos(1 - (1 - math.cos(math.radians(40))) / 2))
    assert abs(np.mean(angle <= half) - 0.5) < 0.02


def test_plane_normal_with_parallel_rays_is_the_rays():
    r = np.tile([0.0, 0.6, 0.8], (50, 1))
    pts = box_mesh("t", [0, 0, 0], [1, 2, 0.5]).positions
    n = planning.plane_normal(r, np.full(50, 1 / 50), pts, np.array([0.0, 0.6, 0.8]))
    assert np.allclose(n, [0.0, 0.6, 0.8])


def test_plane_normal_turns_towards_a_thin_targets_normal():
    """A plate 2 m × 2 m × 2 cm (normal +x) met by rays 30° from its normal, spread ±10°:
    planes along R̄ cut the plate into a deep stack; the normal chosen lies nearer the
    plate's, where the plate spans a fraction of the depth at the same parallax."""
    rng = np.random.default_rng(0)
    r_bar = np.array([math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0])
    jitter = rng.normal(0, math.radians(5), (200, 2))
    rays = r_bar + jitter[:, :1] * np.array([-r_bar[1], r_bar[0], 0]) + jitter[:, 1:] * np.array([0, 0, 1.0])
    plate = box_mesh("plate", [0, -1, -1], [0.02, 1, 1]).positions
    n = planning.plane_normal(rays, np.full(200, 1 / 200), plate, r_bar, planning.flat_normal(plate, r_bar))
    angle_to_plate = math.degrees(math.acos(abs(n[0])))
    assert angle_to_plate < 20.0, (n, angle_to_plate)
    cost = lambda d: np.ptp(plate @ d) * np.mean(np.tan(np.arccos(np.clip(
        rays / np.linalg.norm(rays, axis=1, keepdims=True) @ d, -1, 1))))
    assert cost(n) < 0.5 * cost(r_bar)


def test_plan_target_puts_a_walls_planes_along_the_wall():
    """The back wall of a room (4 m × 2.6 m × 2 cm) seen in the floor from inside: the floor's
    rays rise at it, but planes along the wall hold it in a few slabs (a face or two each,
    planning.FLAT_SPACING), not a stack through its height."""
    cam = look_at([0.3, -1.8, 1.5], [-0.1, 1.2, 0.5], 128, 128, math.radians(84))
    wall = box_mesh("back", [-2, 1.99, 0], [2, 2.01, 2.6])
    tp = planning.plan_target(wall, [floor_mesh(4.0)], cam, planning.Settings(), 0.01)
    vis = planning.visible_reflector_triangles([floor_mesh(4.0)], cam, planning.bounding_volume(wall))
    assert vis.mean_direction[2] > 0.2                # R̄ rises from the floor
    assert abs(tp.direction[1]) > 0.95 and tp.slab_count <= 4, (tp.direction, tp.slab_count)


def test_a_side_walls_planes_along_the_wall_beyond_the_search_cap():
    """A side wall standing on the floor's edge, reached by the floor's rays at a slant: R̄
    lies more than NORMAL_SEARCH_ANGLE from the wall's normal, so no direction of the cap is
    the wall's, and planes near R̄ cut the flat wall into a deep stack. Its own normal is a
    candidate as the target is flat; a box a third as thick as it is wide is not flat."""
    cam = look_at([0.3, -1.8, 1.5], [-0.1, 1.2, 0.5], 128, 128, math.radians(84))
    floor = floor_mesh(4.0)
    wall = box_mesh("left", [-2.01, -2, 0], [-1.99, 2, 2.6])
    vis = planning.visible_reflector_triangles([floor], cam, planning.bounding_volume(wall))
    assert math.degrees(math.acos(abs(vis.mean_direction[0]))) > math.degrees(planning.NORMAL_SEARCH_ANGLE)
    tp = planning.plan_target(wall, [floor], cam, planning.Settings(), 0.01)
    assert abs(tp.direction[0]) > 0.999 and tp.slab_count <= 4, (tp.direction, tp.slab_count)
    pts = planning.extent_points(wall)
    assert planning.flat_normal(pts, vis.mean_direction) @ np.array([-1.0, 0, 0]) > 0.999
    block = box_mesh("block", [0, 0, 0], [0.3, 1, 1]).positions
    assert planning.flat_normal(block, np.array([1.0, 0, 0])) is None


def test_boxes_spread_on_a_floor_are_not_flat():
    """Twenty 0.4 m boxes spread over 9 m × 6 m of floor in front of the camera, as one slab
    stack plans them (their boxes, grouping.group_proxy): as thin for their width as a wall,
    but most of their area is their sides, which planes along the thin (vertical) axis see
    edge-on, and lose (a crowd's reflections were mostly missing). Planned, the stack's planes
    stay near R̄ (they were horizontal); a wall as thin is still flat."""
    from core.planning.grouping import group_proxy
    boxes = [box_mesh(f"b{i}{j}", [-5 + 2 * i, -6 + 1.8 * j, 0], [-4.6 + 2 * i, -5.6 + 1.8 * j, 0.4])
             for i in range(5) for j in range(4)]
    proxy = group_proxy("group", boxes)
    pts = planning.extent_points(proxy)
    up = np.array([0.0, 0.0, 1.0])
    assert planning.flat_normal(pts, up) is not None                 # thin: as a wall is
    assert planning.planes.facing_share(proxy.triangles(), up) < planning.planes.FLAT_FACING
    assert planning.flat_normal(pts, up, proxy.triangles()) is None
    wall = box_mesh("wall", [-5, 0, 0], [5, 0.4, 10])
    assert planning.flat_normal(planning.extent_points(wall), np.array([0.0, -1, 0]), wall.triangles()) is not None
    cam = look_at([0, -12, 4], [0, 0, 0], 128, 128)
    tp = planning.plan_target(proxy, [floor_mesh(40.0)], cam, planning.Settings(), 0.01)
    assert tp.direction[2] < 0.8, tp.direction                      # not the vertical
