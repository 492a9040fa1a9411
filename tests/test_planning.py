"""The paper's planning steps against cases worked out by hand. Plain numpy, no Blender."""
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core import camera, planning  # noqa: E402
from core.scene_arrays import CameraArrays, MeshArrays, SceneArrays, WorldArrays  # noqa: E402


def box_mesh(name, lo, hi, role="TARGET"):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tris = []
    for a, b, cc, d in faces:
        tris += [(a, b, cc), (a, cc, d)]
    pos = c[np.array(tris).ravel()]
    return MeshArrays(name, role, pos, np.zeros_like(pos, np.float32), np.ones_like(pos, np.float32))


def sphere_mesh(center, radius, rings=24, segments=48, shine=300.0):
    """A UV sphere reflector with smooth normals."""
    c = np.asarray(center, float)
    th = np.linspace(0, math.pi, rings + 1)
    ph = np.linspace(0, 2 * math.pi, segments + 1)
    n = np.stack([np.sin(th)[:, None] * np.cos(ph)[None], np.sin(th)[:, None] * np.sin(ph)[None],
                  np.repeat(np.cos(th)[:, None], segments + 1, 1)], -1)
    tris = []
    for i in range(rings):
        for j in range(segments):
            a, b, cc, d = n[i, j], n[i + 1, j], n[i + 1, j + 1], n[i, j + 1]
            tris += [(a, b, cc), (a, cc, d)]
    nrm = np.array(tris).reshape(-1, 3)
    return MeshArrays("Ball", "REFLECTOR", c + radius * nrm, nrm.astype(np.float32),
                      np.ones_like(nrm, np.float32), shine=shine)


def floor_mesh(size=4.0, z=0.0):
    s = size / 2
    pos = np.array([[-s, -s, z], [s, -s, z], [s, s, z], [-s, -s, z], [s, s, z], [-s, s, z]], float)
    nrm = np.tile([0, 0, 1], (6, 1)).astype(np.float32)
    return MeshArrays("Floor", "REFLECTOR", pos, nrm, np.ones_like(nrm), shine=100.0)


def look_at(eye, target, width=100, height=100, fov_y=math.radians(50)):
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    f = target - eye
    f /= np.linalg.norm(f)
    up = np.array([0.0, 0.0, 1.0])
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    rot = np.stack([r, u, -f], axis=1)
    return CameraArrays(eye, rot, fov_y, width, height, 0.01, 100.0)


# ------------------------------------------------------------------------------ camera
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


# ------------------------------------------------------------------------- §4.1 planes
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


# ------------------------------------------------------------------------ §4.2 textures
def test_texture_resolution_closed_form():
    cam = look_at([0, -4, 2], [0, 1, 0])
    bv = planning.BoundingVolume(np.zeros(3), np.ones(3), np.full(3, 0.5), 1.0)
    o = np.array([0.5, 0.5, -1.0])                   # Ō one unit below c along R̄ = +z
    l_eo = np.linalg.norm(cam.eye - o)
    psi = 1e-3
    res, clamped = planning.texture_resolutions(cam, o, bv, np.array([0, 0, 1.0]),
                                                np.array([0.0, 0.5]), psi, 1 << 20)
    w = 2 * (l_eo + 1.0) * math.tan(psi / 2)
    assert res == [planning.next_pow2(2.0 / w)] and not clamped
    res, clamped = planning.texture_resolutions(cam, o, bv, np.array([0, 0, 1.0]),
                                                np.array([0.0, 0.5]), psi, 256)
    assert res == [256] and clamped


def test_next_pow2():
    assert [planning.next_pow2(x) for x in (0.3, 1, 2, 3, 1024, 1025)] == [1, 1, 2, 4, 1024, 2048]


def test_empty_slab_detected_from_extent():
    a = box_mesh("a", [0, 0, 0], [1, 1, 0.15])
    b = box_mesh("b", [0, 0, 0.85], [1, 1, 1])
    both = MeshArrays("ab", "TARGET", np.concatenate([a.positions, b.positions]),
                      np.concatenate([a.normals, b.normals]), np.concatenate([a.colors, b.colors]))
    bv = planning.bounding_volume(both)
    occ = planning.occupied_slabs(both, bv, np.array([0, 0, 1.0]), np.linspace(-0.5, 0.5, 6))
    assert occ.tolist() == [True, False, False, False, True]


def test_texture_budget_halves_largest():
    t = planning.TargetPlan("t", skipped=False, resolutions=[2048, 1024, 0])
    assert planning.fit_texture_budget([t], budget_mb=16.0)
    assert max(t.resolutions) ** 2 * 2 * 8 / 2 ** 20 <= 16.0 and t.resolutions[2] == 0


# --------------------------------------------------------------------------- rays, weights
def test_lobe_half_angle_closed_form():
    assert planning.lobe_half_angle(1.0, 0.5) == pytest.approx(math.pi / 3)
    assert planning.lobe_half_angle(0.0, 0.01) == pytest.approx(math.pi / 2)
    # small-angle limit: cos^n(a) = c  ->  a ≈ sqrt(2 ln(1/c) / n)
    assert planning.lobe_half_angle(1e7, 0.01) == pytest.approx(math.sqrt(2 * math.log(100) / 1e7), rel=1e-6)


def test_ring_pattern_counts():
    a, b, w = planning.ring_pattern(0.02, 0.01, 1000)
    # centre + ring 1 (round(2π sin δ / δ) = 6) + ring 2 (round(2π sin 2δ / δ) = 13)
    assert len(a) == 1 + 6 + 13
    # the solid angles tile the cone up to the last ring's outer edge
    assert w.sum() == pytest.approx(2 * math.pi * (1 - math.cos(0.02)), rel=1e-9)


def test_sample_rays_weights_and_cap():
    s = planning.Settings(max_rays=64, lobe_cutoff=0.01)
    rays = planning.sample_rays(100.0, s, spacing=1e-4)
    assert rays.capped and len(rays.weights) <= 64
    assert rays.weights.sum() == pytest.approx(1.0)
    assert np.allclose(np.linalg.norm(rays.directions, axis=1), 1.0)
    assert rays.directions[0] == pytest.approx([0, 0, 1])
    # weight falls with the angle from the mirror direction
    ang = np.arccos(np.clip(rays.directions[:, 2], -1, 1))
    per_omega = rays.weights / np.maximum(np.sin(ang), 1e-9)
    inner, outer = per_omega[ang > 0][np.argsort(ang[ang > 0])][[0, -1]]
    assert inner > outer


@pytest.mark.parametrize("shine", [0.0, 1.0, 5.0, 1e3, 1e5, 1e7])
def test_sample_rays_stable(shine):
    rays = planning.sample_rays(shine, planning.Settings(max_rays=64), spacing=2e-3)
    assert np.all(np.isfinite(rays.weights)) and np.all(np.isfinite(rays.directions))
    assert rays.weights.sum() == pytest.approx(1.0)
    if shine >= 1e7:
        assert len(rays.weights) == 1          # narrower than one ray spacing: the mirror ray


def test_max_rays_one_is_mirror():
    rays = planning.sample_rays(10.0, planning.Settings(max_rays=1), spacing=1e-3)
    assert len(rays.weights) == 1 and rays.directions[0] == pytest.approx([0, 0, 1])


def test_weight_cutoff_drops_rays():
    s = planning.Settings(max_rays=400, lobe_cutoff=0.2, phi=math.radians(40))
    rays = planning.sample_rays(50.0, s, spacing=math.radians(2))
    assert rays.dropped > 0
    assert rays.weights.min() >= 0.2 * rays.weights.max() * (1 - 1e-9) * rays.weights.sum()


# ------------------------------------------------------------------------------ the plan
def test_plan_scene_skips_unseen_and_plans_seen():
    cam = look_at([0, -4, 2], [0, 1, 0], 64, 64)
    seen = box_mesh("seen", [-0.5, 0.5, 0], [0.5, 1.5, 1])
    hidden = box_mesh("hidden", [-0.5, 0.5, -3], [0.5, 1.5, -2])
    scene = SceneArrays(cam, WorldArrays(), [floor_mesh(), seen, hidden])
    plan = planning.plan_scene(scene, planning.Settings())
    by = {t.name: t for t in plan.targets}
    assert not by["seen"].skipped and by["seen"].slab_count >= 1
    assert by["hidden"].skipped
    assert len(plan.reflectors) == 1 and len(plan.reflectors[0].rays.weights) >= 1


# ----------------------------------------------------------------- many targets, grouped
def _boxes_on_floor(n, spacing=0.5, size=0.2, height=0.3):
    """n boxes on a square grid, centred on the origin, standing on the floor z = 0."""
    side = int(math.ceil(math.sqrt(n)))
    out = []
    for i in range(n):
        x, y = (i % side - (side - 1) / 2) * spacing, (i // side - (side - 1) / 2) * spacing
        out.append(box_mesh(f"b{i}", [x - size / 2, y - size / 2, 0], [x + size / 2, y + size / 2, height]))
    return out


def test_group_targets_finds_the_clusters():
    rng = np.random.default_rng(3)
    centres = [np.array([0.0, 0, 0]), np.array([10.0, 0, 0]), np.array([0.0, 10, 5])]
    bounds, truth = [], []
    for k, c in enumerate(centres):
        for _ in range(7):
            p = c + rng.uniform(-1, 1, 3)
            bounds.append((p - 0.1, p + 0.1))
            truth.append(k)
    order = rng.permutation(len(bounds))
    bounds = [bounds[i] for i in order]
    truth = [truth[i] for i in order]
    groups = planning.group_targets(bounds, 3)
    assert sorted(i for g in groups for i in g) == list(range(len(bounds)))     # a partition
    assert sorted(sorted({truth[i] for i in g}) for g in groups) == [[0], [1], [2]]
    # with room for every target, each keeps its own
    assert planning.group_targets(bounds, 64) == [[i] for i in range(len(bounds))]
    # negative control: two groups cannot separate three clusters
    assert any(len({truth[i] for i in g}) > 1 for g in planning.group_targets(bounds, 2))


def test_group_targets_bins_very_many():
    """Past GROUPING_UNITS targets the pairwise step runs on grid cells: still a partition
    into at most the groups asked for, and spatially coherent (two far-apart halves never
    share a group)."""
    rng = np.random.default_rng(4)
    n = planning.GROUPING_UNITS * 3
    p = rng.uniform(0, 10, (n, 3))
    p[: n // 2, 0] += 100.0
    groups = planning.group_targets([(q - 0.01, q + 0.01) for q in p], 8)
    assert len(groups) <= 8
    assert sorted(i for g in groups for i in g) == list(range(n))
    for g in groups:
        assert len({i < n // 2 for i in g}) == 1


def test_plan_scene_groups_many_targets():
    """256 boxes on a floor: at most max_target_groups slab stacks, every box drawn in
    exactly one of them or skipped with its candidate group, textures within the budget."""
    cam = look_at([0, -8, 2], [0, 0, 0], 256, 256)
    boxes = _boxes_on_floor(256)
    settings = planning.Settings(texture_budget_mb=256.0)
    plan = planning.plan_scene(SceneArrays(cam, WorldArrays(), [floor_mesh(12.0)] + boxes), settings)
    active = plan.active_targets
    assert 1 <= len(active) <= settings.max_target_groups
    drawn = [m for t in active for m in t.members]
    skipped = [m for t in plan.targets if t.skipped for m in t.members]
    assert sorted(drawn + skipped) == sorted(b.name for b in boxes)
    assert len(drawn) > 200                   # the floor sees nearly all of them
    assert planning.sample_texture_megabytes(plan.targets) <= settings.texture_budget_mb
    # a group's planes cover all its members: the slab content reaches every member's top
    for t in active:
        if len(t.members) > 1:
            assert t.radius > 0.2 and t.slab_count >= 2


def test_slab_count_grows_slower_than_the_object_count():
    """The reflector pass walks every slab of every stack per ray, so its cost follows the
    slab count: bounded by groups × max_planes, and far below linear in the object count."""
    cam = look_at([0, -8, 2], [0, 0, 0], 256, 256)
    settings = planning.Settings()
    slabs = {}
    for n in (16, 256):
        boxes = _boxes_on_floor(n, spacing=4.0 / math.sqrt(n))
        plan = planning.plan_scene(SceneArrays(cam, WorldArrays(), [floor_mesh(12.0)] + boxes), settings)
        slabs[n] = sum(1 for t in plan.active_targets for r in t.resolutions if r)
        assert slabs[n] <= settings.max_target_groups * settings.max_planes
    exponent = math.log(slabs[256] / slabs[16]) / math.log(16)
    assert exponent < 0.7, (slabs, exponent)


def test_small_target_far_from_the_floors_centre_is_seen():
    """The initial plane faces the nearest reflector point: a small box near the corner of a
    large floor is reflected (facing the floor's centre, its plane is nearly parallel to the
    floor's mirror rays and n = 0)."""
    cam = look_at([0, -4.5, 1.6], [0, 0, 0], 256, 256)
    box = box_mesh("corner", [-1.0, -0.4, 0], [-0.8, -0.2, 0.25])
    bv = planning.bounding_volume(box)
    vis = planning.visible_reflector_triangles([floor_mesh(6.0)], cam, bv)
    assert vis.count > 0 and vis.mean_direction[2] > 0.2      # up from the floor


# ------------------------------------------------------------------ lobe sampling (LOBE)
def test_lobe_sample_count_follows_the_ring_pattern_up_to_max_rays():
    s = planning.Settings(max_rays=16)
    wide = planning.lobe_sample_count(100.0, s, spacing=1e-4)
    assert wide.count == 16 and wide.wanted >= 16
    # a lobe narrower than one ray spacing is a mirror: one ray, as the ring pattern says
    narrow = planning.lobe_sample_count(1e7, s, spacing=2e-3)
    assert narrow.count == 1 == len(planning.sample_rays(1e7, s, spacing=2e-3).weights)
    # a few rings' worth: the same count as the uncapped ring pattern
    big = planning.Settings(max_rays=4096)
    few = planning.lobe_sample_count(100.0, big, spacing=0.05)
    rings = planning.sample_rays(100.0, big, spacing=0.05)
    assert 1 < few.count == few.wanted == len(rings.weights) + rings.dropped
    # an infinite spacing (target touching the reflector) still samples the lobe
    assert planning.lobe_sample_count(80.0, s, spacing=math.inf).count >= 1


def test_plan_sampling_modes():
    cam = look_at([0, -4, 2], [0, 1, 0], 64, 64)
    scene = SceneArrays(cam, WorldArrays(), [floor_mesh(), box_mesh("t", [-0.5, 0.5, 0], [0.5, 1.5, 1])])
    lobe = planning.plan_scene(scene, planning.Settings(max_rays=8)).reflectors[0]
    assert lobe.lobe is not None and lobe.ray_count == lobe.lobe.count <= 8
    rings = planning.plan_scene(scene, planning.Settings(max_rays=8, sampling="RINGS")).reflectors[0]
    assert rings.lobe is None and rings.ray_count == len(rings.rays.weights)
    # the per-vertex mode interpolates one direction per vertex: always the ring pattern
    pv = planning.plan_scene(scene, planning.Settings(max_rays=8, per_vertex=True)).reflectors[0]
    assert pv.lobe is None
    with pytest.raises(ValueError):
        planning.plan_scene(scene, planning.Settings(sampling="SPIRAL"))


# ---------------------------------------------------------------- issue 9: contact, per-vertex
@pytest.mark.parametrize("sunk", [0.0, 0.3])
def test_ray_spacing_of_a_target_on_or_in_the_reflector(sunk):
    """A box standing on (sunk = 0) or sunk into the floor has its nearest plane through Ō
    (l_os0 = 0): the paper's δ = w_0 / l_os0 is infinite there and the lobe got its mirror ray
    alone. δ now comes from the farthest plane and is finite, so shine 80 gets its rings."""
    floor = floor_mesh(10.0)
    floor.shine = 80.0
    box = box_mesh("Box", [-0.5, -0.5, -sunk], [0.5, 0.5, 1.0 - sunk])
    cam = look_at([0, -4.3, 2.75], [0, -0.6, 0.25], 96, 96, math.radians(48))
    scene = SceneArrays(cam, WorldArrays(), [floor, box])
    plan = planning.plan_scene(scene, planning.Settings(max_rays=64))
    t = plan.targets[0]
    assert not t.skipped
    bv = planning.bounding_volume(box)
    half = plan.reflectors[0].rays.half_angle
    l_eo = np.linalg.norm(cam.eye - t.o_bar)
    l_os0 = planning.distance_to_plane(t.o_bar, bv, t.direction, t.offsets[0])
    if sunk:
        assert l_os0 == 0.0                          # the degenerate case of the paper's δ = w₀/l_os0
    else:
        # standing on it: the paper's δ leaves the lobe a ring or two at most
        assert planning.texel_footprint(l_eo + l_os0, plan.psi) / l_os0 > half / 3
    assert math.isfinite(t.spacing) and t.spacing < half / 3
    # by hand: w at the farthest plane over its distance, ψ = one pixel
    l_far = planning.distance_to_plane(t.o_bar, bv, t.direction, t.offsets[-1])
    assert t.spacing == pytest.approx(2 * (l_eo + l_far) * math.tan(plan.psi / 2) / l_far)
    assert len(plan.reflectors[0].rays.weights) == 64        # the cap, not the mirror ray


def test_ray_spacing_is_the_finer_of_near_and_far():
    """w_i / l_osi falls with l_osi, so the farthest plane's spacing is never coarser than
    the paper's nearest-plane one."""
    cam = look_at([0, -5, 1], [0, 0, 0.5])
    box = box_mesh("Box", [-0.5, 2, 0], [0.5, 3, 1])
    bv = planning.bounding_volume(box)
    o_bar, r = np.array([0.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    offsets = np.array([-0.5, 0.0, 0.5])
    psi = cam.fov_y / cam.height
    l_eo = np.linalg.norm(cam.eye - o_bar)
    paper = planning.texel_footprint(l_eo + 2.0, psi) / 2.0     # nearest plane at y = 2
    far = planning.ray_spacing(cam, o_bar, bv, r, offsets, psi)
    assert far == pytest.approx(planning.texel_footprint(l_eo + 3.0, psi) / 3.0) and far < paper
    # a target wholly behind Ō asks for no rays at all
    assert planning.ray_spacing(cam, np.array([0.0, 5.0, 0.0]), bv, r, offsets, psi) == math.inf


def _edge_counts(tris):
    """{unordered edge (rounded corner tuples): how many triangles use it}."""
    from collections import Counter
    key = lambda p: tuple(np.round(p, 9))
    c = Counter()
    for t in tris:
        for k in range(3):
            c[frozenset((key(t[k]), key(t[(k + 1) % 3])))] += 1
    return c


def test_refine_for_per_vertex_is_conforming_and_fine_enough():
    """Per-vertex mode splits a floor of two triangles in memory until no edge in view spans
    more than the derived angle, leaves no T-junction (every inner edge shared by exactly
    two triangles), keeps the area, the winding and the normals, and leaves the input alone."""
    floor = floor_mesh(14.0)
    before = floor.positions.copy()
    cam = look_at([0.9, -4.4, 1.5], [0.45, 0.9, 0.35], 96, 96, math.radians(54.4))
    psi = cam.fov_y / cam.height
    angle = planning.per_vertex_edge_angle(psi)
    assert angle == pytest.approx(2 * math.sqrt(0.5 * psi))
    fine, levels, capped = planning.refine_for_per_vertex(floor, cam, angle)
    assert np.array_equal(floor.positions, before) and floor.triangle_count == 2
    assert not capped and levels > 3 and fine.triangle_count > 100
    tris = fine.triangles()
    area = lambda t: 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    assert area(tris).sum() == pytest.approx(14.0 ** 2)
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    assert np.all(n[:, 2] > 0)                                    # winding kept (faces up)
    assert np.allclose(fine.normals, [0, 0, 1])
    counts = _edge_counts(tris)
    boundary = [e for e, k in counts.items() if k == 1]
    assert all(k in (1, 2) for k in counts.values())
    # every once-used edge lies on the floor's outline: no T-junction inside
    for e in boundary:
        a, b = (np.array(p) for p in e)
        assert np.isclose(abs(a[0]), 7.0) and np.isclose(a[0], b[0]) or \
            np.isclose(abs(a[1]), 7.0) and np.isclose(a[1], b[1])
    a, b = tris.reshape(-1, 3), np.roll(tris, -1, axis=1).reshape(-1, 3)
    assert not planning._edges_to_split(a, b, cam, angle).any()
    # a finer footprint asks for more triangles; the triangle budget stops a whole level early
    finer, _, _ = planning.refine_for_per_vertex(floor, cam, planning.per_vertex_edge_angle(psi / 4))
    assert finer.triangle_count > fine.triangle_count
    small, _, capped = planning.refine_for_per_vertex(floor, cam, angle, max_triangles=40)
    assert capped and small.triangle_count <= 40


def test_plan_refines_reflectors_only_in_per_vertex_mode():
    floor, box = floor_mesh(14.0), box_mesh("Box", [-0.4, -0.2, 0], [0.4, 0.6, 1])
    cam = look_at([0.9, -4.4, 1.5], [0.45, 0.9, 0.35], 64, 64)
    scene = SceneArrays(cam, WorldArrays(), [floor, box])
    plain = planning.plan_scene(scene, planning.Settings())
    assert plain.reflectors[0].refined is None and planning.drawn_scene(scene, plain) is scene
    pv = planning.plan_scene(scene, planning.Settings(per_vertex=True))
    drawn = planning.drawn_scene(scene, pv)
    assert drawn.reflectors[0].triangle_count == pv.reflectors[0].refined.triangle_count > 2
    assert drawn.targets[0] is box and scene.reflectors[0].triangle_count == 2


def test_ray_weights_are_the_lobe_integral_over_each_band():
    """k of the central ray = 1 - cos^(n+1)(δ/2); ring j shares cos^(n+1)(jδ - δ/2) -
    cos^(n+1)(jδ + δ/2) among its rays; the outermost ring's band reaches π/2, so the lobe's
    tail beyond the cutoff lands next to it and the weights sum to one before any drop."""
    n, delta = 80.0, 0.06
    s = planning.Settings(max_rays=1000, lobe_cutoff=1e-9, phi=2 * 0.2)
    rays = planning.sample_rays(n, s, spacing=delta)
    assert rays.spacing == pytest.approx(delta) and rays.dropped == 0
    ang = np.arccos(np.clip(rays.directions[:, 2], -1, 1))
    ring = np.round(ang / delta).astype(int)
    cp = lambda a: math.cos(min(a, math.pi / 2)) ** (n + 1)
    last = ring.max()
    for j in range(last + 1):
        hi = math.pi / 2 if j == last else j * delta + delta / 2
        want = cp(max(j * delta - delta / 2, 0.0)) - cp(hi)
        assert rays.weights[ring == j].sum() == pytest.approx(want, rel=1e-9)
        assert np.allclose(rays.weights[ring == j], rays.weights[ring == j][0])
    assert rays.weights.sum() == pytest.approx(1.0, abs=1e-12)
