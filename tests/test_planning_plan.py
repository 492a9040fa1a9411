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
