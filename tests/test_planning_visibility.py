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


def test_box_cells_closed_form():
    """A wall 4 × 0.02 × 2.6 m: 4 cells along x, 3 up, one thick; each cell's sphere holds it."""
    lo, hi = np.array([-2.0, -2.01, 0.0]), np.array([2.0, -1.99, 2.6])
    centres, rho = visibility.box_cells(lo, hi)
    assert len(centres) == 4 * 1 * 3
    step = np.array([1.0, 0.02, 2.6 / 3])
    assert rho == pytest.approx(np.linalg.norm(step) / 2)
    assert np.allclose(np.sort(np.unique(centres[:, 0])), [-1.5, -0.5, 0.5, 1.5])
    assert np.allclose(centres[:, 1], -2.0)
    centre, zero = visibility.box_cells(np.ones(3), np.ones(3))
    assert len(centre) == 1 and zero == 0.0


def test_lobe_reaches_box_is_conservative_and_tighter_than_the_sphere():
    """Random points and rays: wherever a point of the box lies within the cone the test says
    it reaches (never a miss that is a hit); and a floor point in front of a wall, inside the
    wall's bounding sphere, whose lobe points away, is not counted (the sphere counted it)."""
    rng = np.random.default_rng(3)
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([3.0, 0.1, 1.0])
    bv = visibility.box_volume(lo, hi)
    p = rng.uniform(-3, 6, (400, 3))
    r = rng.normal(size=(400, 3))
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    half = math.radians(15)
    got = visibility.lobe_reaches_box(p, r, bv, half)
    box_pts = rng.uniform(lo, hi, (4000, 3))
    d = box_pts[None] - p[:, None]
    cos = np.einsum("nkj,nj->nk", d, r) / np.linalg.norm(d, axis=2)
    truth = (cos >= math.cos(half)).any(axis=1)
    assert not (truth & ~got).any()
    assert got.sum() < len(p)                       # it is a test at all
    front = np.array([[1.5, 1.0, 0.0]])             # 1 m in front of the wall, on the floor
    away = np.array([[0.0, 0.6, 0.8]])              # up and away from it
    assert visibility.lobe_reaches(front, away, bv.center, bv.radius, half)[0]
    assert not visibility.lobe_reaches_box(front, away, bv, half)[0]


def test_wall_behind_the_camera_is_skipped_in_a_room():
    """The box room's front wall, 0.2 m behind the camera: no mirror ray of the floor in view
    goes back to it (the floor's two triangles reach behind the camera, and their pieces there
    counted it before), and no lobe of a shine-200 floor reaches it; the side and back walls
    are still seen."""
    floor = floor_mesh(4.0)
    floor.shine = 200.0
    front = box_mesh("front", [-2, -2.01, 0], [2, -1.99, 2.6])
    settings = planning.Settings()
    lobe = planning.plan.widest_lobe([floor], settings)
    vis = planning.visible_reflector_triangles([floor], CAM, planning.bounding_volume(front), None, lobe)
    assert vis.count == 0
    for lo, hi in (([-2.01, -2, 0], [-1.99, 2, 2.6]), ([-2, 1.99, 0], [2, 2.01, 2.6])):
        wall = box_mesh("wall", lo, hi)
        assert planning.visible_reflector_triangles([floor], CAM, planning.bounding_volume(wall), None, lobe).count > 0


def test_mirror_samples_lie_in_the_frustum():
    """The floor's pieces are culled to the frustum again after splitting: every piece has a
    corner in front of the camera's near side, where before half the floor behind it stayed."""
    samples = visibility.mirror_samples(floor_mesh(4.0), CAM, 0.25)
    clip = visibility.triangles_in_frustum(samples.points, CAM)
    assert clip.all()
    whole = visibility.subdivide_large(*visibility.seen_triangles(floor_mesh(4.0), CAM), 0.25, max_level=8)[0]
    assert len(samples.points) < len(whole)


@pytest.mark.parametrize("cap", [64, 4096])
def test_sample_cache_shares_only_identical_cuts(cap):
    """SampleCache hands one size's samples to another only where the cut is the same to the
    bit: each size's samples equal mirror_samples made fresh for it, whatever sizes came first,
    and sizes that cut differently do not share."""
    floor = floor_mesh(4.0)
    sizes = [4.0, 2.0, 1.0, 0.5, 0.25, 0.125, 2.0 ** -5, 2.0 ** -8]
    for order in (sizes, sizes[::-1]):
        cache = visibility.SampleCache(cap)
        got = [cache.samples([floor], CAM, size)[0] for size in order]
        for size, smp in zip(order, got):
            fresh = visibility.mirror_samples(floor, CAM, size, cap)
            for field in ("points", "normals", "rays"):
                assert np.array_equal(getattr(smp, field), getattr(fresh, field))
            assert smp.coarse == fresh.coarse
        made = {id(smp.points) for smp in got}
        distinct = {len(visibility.mirror_samples(floor, CAM, size, cap).points) for size in sizes}
        assert len(made) < len(sizes)           # some sizes shared a cut
        assert len(made) >= len(distinct)       # and no two different cuts were merged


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


def test_a_triangle_beside_the_frustum_gives_no_samples():
    """A triangle outside the frustum's corner, one vertex beyond the left plane, one beyond
    the bottom, one beyond both: the conservative per-triangle test keeps it, and none of its
    pieces is in view, so the reflector has no samples (None, as for one out of view)."""
    cam = look_at([0, 0, 0], [0, 5, 0], 64, 64, math.radians(90))
    tri = np.array([[-15, 5, 2.5], [2.5, 5, -15], [-15, 5, -15]], float)
    wall = MeshArrays("Beside", "REFLECTOR", tri, np.tile(np.float32([0, -1, 0]), (3, 1)),
                      np.ones((3, 3), np.float32))
    assert visibility.triangles_in_frustum(tri[None], cam).all()
    assert visibility.mirror_samples(wall, cam, 0.25) is None
