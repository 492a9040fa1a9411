"""The plan of a scene (core/planning/plan.py). Plain numpy, no Blender."""
import os
import sys


sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core import planning  # noqa: E402
from core.scene_arrays import SceneArrays, WorldArrays  # noqa: E402
from planning_cases import box_mesh, floor_mesh, look_at  # noqa: E402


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


# ------------------------------------------------------------------------------ the memo
def _plans_equal(a, b):
    """Two plans field by field (arrays by value)."""
    import dataclasses
    import numpy as np
    assert len(a.targets) == len(b.targets)
    for ta, tb in zip(a.targets, b.targets):
        for f in dataclasses.fields(ta):
            x, y = getattr(ta, f.name), getattr(tb, f.name)
            if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
                assert x is not None and y is not None and np.array_equal(x, y), (ta.name, f.name)
            else:
                assert x == y, (ta.name, f.name, x, y)
    for ra, rb in zip(a.reflectors, b.reflectors):
        assert np.array_equal(ra.rays.directions, rb.rays.directions) and ra.ray_count == rb.ray_count
    assert a.notes == b.notes and a.mirror_distance == b.mirror_distance


def _memo_scene(x=0.0, budget=512.0):
    cam = look_at([0, -4, 2], [0, 1, 0], 64, 64)
    meshes = [floor_mesh(), box_mesh("a", [-1.5 + x, 0.5, 0], [-0.5 + x, 1.5, 1]),
              box_mesh("b", [0.5, 0.5, 0], [1.5, 1.5, 1.5]), box_mesh("c", [-0.3, -0.5, 0], [0.3, 0.1, 0.6])]
    return SceneArrays(cam, WorldArrays(), meshes), planning.Settings(texture_budget_mb=budget)


def test_a_memo_plans_only_what_changed_and_changes_nothing():
    """The viewport's PlanMemo: the second plan of the same view takes every target's plan
    from the memo, a moved target's alone is made again, and each plan equals the one made
    without a memo, also where the texture budget edits the plans after they are made."""
    for budget in (512.0, 0.05):
        memo = planning.PlanMemo()
        scene, settings = _memo_scene(budget=budget)
        first = planning.plan_scene(scene, settings, memo)
        assert memo.hits == 0 and memo.misses == 3          # a, b and c
        _plans_equal(first, planning.plan_scene(scene, settings))
        again = planning.plan_scene(scene, settings, memo)
        assert memo.hits == 3 and memo.misses == 0
        _plans_equal(again, planning.plan_scene(scene, settings))
        if budget < 1:       # the budget bound, and the memo's copies were not edited by it
            assert any(t.given_up for t in again.targets)
        moved, _ = _memo_scene(x=0.2, budget=budget)
        after = planning.plan_scene(moved, settings, memo)
        assert memo.hits == 2 and memo.misses == 1
        _plans_equal(after, planning.plan_scene(moved, settings))
        by_first, by_after = ({t.name: t for t in p.targets} for p in (first, after))
        assert not (by_first["a"].center == by_after["a"].center).all()
        assert len(memo.targets) == 3          # a's old place forgotten
        # a target shrunk to another sample size and back: the plan counts only its own
        # samples (Plan.mirror_distance as F12's)
        grown = [m if m.name != "a" else replace_positions(m, 0.2) for m in moved.meshes]
        planning.plan_scene(SceneArrays(moved.camera, WorldArrays(), grown), settings, memo)
        _plans_equal(planning.plan_scene(moved, settings, memo), planning.plan_scene(moved, settings))
        # another view: the memo starts again
        turned = SceneArrays(look_at([0.3, -4, 2], [0, 1, 0], 64, 64), WorldArrays(), moved.meshes)
        planning.plan_scene(turned, settings, memo)
        assert memo.hits == 0
        # a changed reflector: the samples and plans are made anew
        shiny = [m if m.role != "REFLECTOR" else planning_floor(shine=400.0) for m in moved.meshes]
        planning.plan_scene(SceneArrays(turned.camera, WorldArrays(), shiny), settings, memo)
        assert memo.hits == 0


def replace_positions(mesh, scale):
    """The mesh scaled by `scale` about its centre."""
    from dataclasses import replace
    c = mesh.positions.mean(axis=0)
    return replace(mesh, positions=c + scale * (mesh.positions - c))


def planning_floor(shine):
    from dataclasses import replace
    return replace(floor_mesh(), shine=shine)


def test_nearest_mirror_point_of_a_plan():
    """Plan.mirror_distance: the eye 2 above an infinite-looking floor sees it no nearer than
    2, and nearer than its distance to the point it looks at; an orthographic view has none."""
    import math
    from dataclasses import replace
    scene, settings = _memo_scene()
    plan = planning.plan_scene(scene, settings)
    assert 2.0 <= plan.mirror_distance < math.dist([0, -4, 2], [0, 1, 0])
    flat = replace(scene, camera=replace(scene.camera, ortho_height=4.0))
    assert planning.plan_scene(flat, settings).mirror_distance == math.inf
