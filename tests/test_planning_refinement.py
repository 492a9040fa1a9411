"""The per-vertex mode's refined reflector (core/planning/refinement.py). Plain numpy, no Blender."""
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core import planning  # noqa: E402
from core.scene_arrays import SceneArrays, WorldArrays  # noqa: E402
from planning_cases import box_mesh, floor_mesh, look_at  # noqa: E402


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
    assert not planning.refinement._edges_to_split(a, b, cam, angle).any()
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
