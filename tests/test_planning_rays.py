"""§5: the lobe's sample rays, weights and spacing (core/planning/rays.py). Plain numpy, no Blender."""
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core import planning  # noqa: E402
from core.scene_arrays import SceneArrays, WorldArrays  # noqa: E402
from planning_cases import box_mesh, floor_mesh, look_at  # noqa: E402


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
