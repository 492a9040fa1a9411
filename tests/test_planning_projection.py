"""§4.3 extended: slabs drawn in perspective from the mirrored eye E'
(core/planning/projection.py). Plain numpy, no Blender."""
import math
import os
import sys
from dataclasses import replace

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core import planning  # noqa: E402
from core.camera import orthonormal_basis  # noqa: E402
from planning_cases import box_mesh, floor_mesh, look_at, sphere_mesh  # noqa: E402


def test_the_eye_mirrored_in_a_plane_reflector_only():
    cam = look_at([0.5, -4.0, 2.0], [0, 0, 0.5])
    assert np.allclose(planning.mirrored_eye([floor_mesh(4.0, z=0.25)], cam), [0.5, -4.0, -1.5])
    assert planning.mirrored_eye([sphere_mesh((0, 0, 1), 0.5)], cam) is None       # curved
    assert planning.mirrored_eye([floor_mesh(), floor_mesh(z=1.0)], cam) is None    # two of them
    assert planning.mirrored_eye([floor_mesh()], replace(cam, ortho_height=3.0)) is None
    bent = floor_mesh()
    bent.normals = bent.normals.copy()
    bent.normals[0] = (0.0, 0.6, 0.8)            # a shading normal off the plane's
    assert planning.reflector_plane(bent) is None
    assert planning.reflector_plane(box_mesh("b", [0, 0, 0], [1, 1, 1], role="REFLECTOR")) is None


def test_the_apex_of_a_plane_mirrors_rays_is_the_mirrored_eye():
    """ray_apex: the floor's mirror rays meet at E' exactly; parallel rays have no apex; a
    ball's rays towards a small box pass near one point inside the ball (the eye's virtual
    image), closer than they stray from their mean."""
    cam = look_at([0.5, -4.0, 2.0], [0, 0, 0.5])
    box = box_mesh("box", [-0.3, 1.0, 0.0], [0.3, 1.6, 0.8])
    bv = planning.bounding_volume(box)
    vis = planning.visible_reflector_triangles([floor_mesh(8.0)], cam, bv)
    apex, miss = planning.ray_apex(vis.points, vis.rays, vis.weights, bv.center)
    assert np.allclose(apex, [0.5, -4.0, -2.0], atol=1e-6) and miss < 1e-6
    flat = np.tile([0.0, 0.0, 1.0], (5, 1))
    assert planning.ray_apex(np.random.default_rng(0).normal(size=(5, 3)), flat, np.full(5, 0.2), bv.center)[0] is None
    ball = sphere_mesh((0.0, 0.0, 1.0), 0.5)
    side = box_mesh("side", [1.0, -0.2, 0.8], [1.3, 0.1, 1.1])
    bv = planning.bounding_volume(side)
    vis = planning.visible_reflector_triangles([ball], cam, bv)
    apex, miss = planning.ray_apex(vis.points, vis.rays, vis.weights, bv.center)
    assert np.linalg.norm(apex - [0.0, 0.0, 1.0]) < 0.5                # inside the ball
    assert miss < vis.spread
    tp = planning.plan_target(side, [ball], cam, planning.Settings(), 0.004, apex=True)
    assert tp.eye is not None and np.allclose(tp.eye, apex)
    assert planning.plan_target(side, [ball], cam, planning.Settings(), 0.004).eye is None


def _frame(seed=0):
    rng = np.random.default_rng(seed)
    r = rng.normal(size=3)
    r /= np.linalg.norm(r)
    u, v = orthonormal_basis(r)
    c = rng.normal(size=3)
    eye = c - 5.0 * r + 0.8 * u - 0.3 * v       # behind the planes, off their axis
    return c, r, u, v, eye


def _project(m, x):
    p = m @ np.append(x, 1.0)
    assert p[3] > 0.0
    return p[:3] / p[3]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_slab_matrix_projects_from_the_eye_onto_the_read_plane(seed):
    """A point of the read plane lands where the orthographic texture has it (the walk's
    lookup is unchanged); any point along the line from E' through it lands there too (the
    mirror ray's whole path in the slab reads one texel); near and far map to -1 and 1."""
    c, r, u, v, eye = _frame(seed)
    lam, near, far, depth = 0.7, -0.3, 0.2, -0.05
    persp = planning.slab_matrix(c, u, v, r, near, far, depth, lam, eye)
    ortho = planning.slab_matrix(c, u, v, r, near, far, depth, lam)
    on_plane = c + depth * r + 0.4 * u - 0.25 * v
    assert np.allclose(_project(persp, on_plane)[:2], _project(ortho, on_plane)[:2])
    assert np.allclose(_project(ortho, on_plane)[:2], [0.4 / lam, -0.25 / lam])
    for t in (0.9, 1.1):              # before and beyond the read plane, on E''s line
        x = eye + t * (on_plane - eye)
        assert np.allclose(_project(persp, x)[:2], _project(persp, on_plane)[:2])
    assert _project(persp, c + near * r)[2] == pytest.approx(-1.0)
    assert _project(persp, c + far * r + 0.3 * u)[2] == pytest.approx(1.0)
    mid = _project(persp, c + 0.5 * (near + far) * r)[2]
    assert -1.0 < mid < 1.0
    # the same projection as the planning's rectangles use
    x = c + 0.1 * r + 0.2 * u
    uv = planning.projected_uv(x - c, eye - c, u, v, r, depth, lam)
    assert np.allclose(2.0 * uv - 1.0, _project(persp, x)[:2])
    # facing: the same handedness as the orthographic view (the lit shading's mirrored flag)
    assert np.sign(np.linalg.det(persp)) == np.sign(np.linalg.det(ortho))


def test_eye_in_front_of_the_planes_draws_along_r_bar():
    c, r, u, v, eye = _frame()
    assert planning.slab_eye(eye, c, r, -1.0, 1.0) is not None
    assert planning.slab_eye(c - 1.0 * r, c, r, -1.0, 1.0) is None   # on the first plane
    assert planning.slab_eye(None, c, r, -1.0, 1.0) is None


def test_a_box_seen_in_a_floor_is_planned_from_the_mirrored_eye():
    """The plan's rectangles hold each slab's triangles as E' projects them onto the slab's
    read depth: every corner of the box's triangles in a slab lies inside its rectangle."""
    cam = look_at([0.0, -4.0, 1.5], [0, 0, 0.4], 256, 256)
    floor, box = floor_mesh(8.0), box_mesh("box", [-0.3, -0.3, 0.0], [0.3, 0.3, 0.8])
    eye = planning.mirrored_eye([floor], cam)
    tp = planning.plan_target(box, [floor], cam, planning.Settings(), 0.004, eye=eye)
    assert not tp.skipped and tp.eye is not None and np.allclose(tp.eye, [0.0, -4.0, -1.5])
    _assert_rects_hold_the_triangles(tp, box)
    ortho = planning.plan_target(box, [floor], cam, planning.Settings(), 0.004)
    assert ortho.eye is None and not np.allclose(ortho.content_rects, tp.content_rects)
    _assert_rects_hold_the_triangles(ortho, box)
    # from E' the planes answer the lobe's spread alone: the mirror rays' is what E' removes
    lobe = planning.settings_half_angle(planning.Settings(), floor.shine)
    assert tp.ray_spread == pytest.approx(lobe) and ortho.ray_spread > lobe + math.radians(1)
    # The texture budget's merged pairs (textures.merge_slab_pairs) still hold theirs: here a
    # wide plate on the floor under a post, whose pair is read deeper than the plate's slab,
    # where E' projects the plate wider than its own slab's rectangle.
    plate, post = box_mesh("p", [-0.6, -0.6, 0.0], [0.6, 0.6, 0.02]), box_mesh("q", [-0.05, -0.05, 0.02], [0.05, 0.05, 0.8])
    both = replace(plate, name="both", positions=np.concatenate([plate.positions, post.positions]),
                   normals=np.concatenate([plate.normals, post.normals]),
                   colors=np.concatenate([plate.colors, post.colors]))
    tp = planning.plan_target(both, [floor], cam, planning.Settings(), 0.004, eye=eye)
    assert tp.eye is not None and tp.slab_count >= 4
    _assert_rects_hold_the_triangles(tp, both)
    planning.textures.merge_slab_pairs(tp)
    _assert_rects_hold_the_triangles(tp, both)


def _assert_rects_hold_the_triangles(tp, mesh, n=24):
    """Every slab's rectangle holds its triangles' parts inside it (points spread over each
    triangle, those within the slab, projected as its texture is drawn) and, for a stack of
    several slabs, is tighter somewhere than the whole triangles' images."""
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1))
    keep = i + j <= n
    bary = np.stack([i[keep], j[keep], n - i[keep] - j[keep]], axis=1) / n      # (B, 3)
    tris = mesh.triangles() - tp.center
    pts = np.einsum("bk,tkd->tbd", bary, tris)                                 # (T, B, 3)
    s = pts @ tp.direction
    tighter = False
    for k in range(tp.slab_count):
        near, far = tp.offsets[k], tp.offsets[k + 1]
        inside = (s >= near) & (s <= far)
        if not inside.any():
            continue
        depth = 0.5 * (near + far) if tp.content_depths is None else tp.content_depths[k]
        eye = None if tp.eye is None else tp.eye - tp.center
        uv = planning.projected_uv(pts[inside], eye, tp.axis_u, tp.axis_v, tp.direction, depth, tp.radius)
        rect = tp.content_rects[k]
        assert np.all(uv >= rect[:2] - 1e-9) and np.all(uv <= rect[2:] + 1e-9), (k, rect)
        touched = inside.any(axis=1)
        whole = planning.projected_uv(tris[touched], eye, tp.axis_u, tp.axis_v, tp.direction,
                                      depth, tp.radius).reshape(-1, 2)
        whole = np.clip(np.concatenate([whole.min(axis=0), whole.max(axis=0)]), 0.0, 1.0)
        tighter |= bool(np.any(np.abs(whole - rect) > 1e-3))
    assert tighter or tp.slab_count < 3


def test_a_lit_scene_or_a_wide_lobe_draws_along_r_bar():
    """plan_scene gives E' to an unlit scene's narrow lobes only (projection.EYE_MAX_LOBE)."""
    from core.lights import Lighting
    from core.scene_arrays import SceneArrays, WorldArrays
    cam = look_at([0.0, -4.0, 1.5], [0, 0, 0.4], 128, 128)
    box = box_mesh("box", [-0.3, -0.3, 0.0], [0.3, 0.3, 0.8])

    def eyes(shine, lighting=None):
        floor = floor_mesh(8.0)
        floor.shine = shine
        scene = SceneArrays(cam, WorldArrays(), [floor, box], lighting)
        return [t.eye is not None for t in planning.plan_scene(scene, planning.Settings()).active_targets]

    assert planning.settings_half_angle(planning.Settings(), 300.0) < planning.EYE_MAX_LOBE \
        < planning.settings_half_angle(planning.Settings(), 20.0)
    assert eyes(300.0) == [True]
    assert eyes(20.0) == [False]
    assert eyes(300.0, Lighting((), np.full(3, 0.2))) == [False]
