"""Many targets into a few slab stacks (core/planning/grouping.py). Plain numpy, no Blender."""
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core import planning  # noqa: E402
from core.scene_arrays import SceneArrays, WorldArrays  # noqa: E402
from planning_cases import box_mesh, floor_mesh, look_at  # noqa: E402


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
    assert planning.sample_texture_megabytes(plan.targets, settings.use_mipmaps) <= settings.texture_budget_mb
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


def test_a_shared_stack_is_planned_finer():
    """A slab stack that several boxes share has planes GROUP_FINENESS as far apart and
    texels as small as the same boxes planned as one target would: objects crowding a floor
    are seen in it mostly where they touch it. Control: the one target's own plan."""
    cam = look_at([0, -6, 3], [0, 0, 0], 256, 256)
    boxes = _boxes_on_floor(64, spacing=0.3, size=0.1, height=0.15)
    floor = floor_mesh(12.0)
    settings = planning.Settings(max_target_groups=2, max_planes=256)
    plan = planning.plan_scene(SceneArrays(cam, WorldArrays(), [floor] + boxes), settings)
    shared = [t for t in plan.active_targets if len(t.members) > 1]
    assert shared
    by_name = {b.name: b for b in boxes}
    psi = planning.default_psi(cam)
    for t in shared:
        proxy = planning.group_proxy(t.name, [by_name[m] for m in t.members])
        alone = planning.plan_target(proxy, [floor], cam, settings, psi)
        assert not (t.planes_capped or alone.planes_capped or t.texture_clamped)
        ratio = t.slab_count / alone.slab_count
        assert abs(ratio - 1 / planning.GROUP_FINENESS) < 0.25 * ratio, (t.slab_count, alone.slab_count)
        assert max(t.resolutions) == max(alone.resolutions) / planning.GROUP_FINENESS, \
            (t.resolutions, alone.resolutions)
        # the rays it asks of the reflector stay those of one target's ψ
        assert abs(t.spacing - alone.spacing) < 0.25 * alone.spacing, (t.spacing, alone.spacing)
