"""§4.2: texture resolutions, slab contents, the budget (core/planning/textures.py). Plain numpy, no Blender."""
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core import planning  # noqa: E402
from core.scene_arrays import MeshArrays  # noqa: E402
from planning_cases import box_mesh, look_at  # noqa: E402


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
