"""Rooms and imported models: a closed box room built by code (a glossy floor, four walls on
its edges, a ceiling, two boxes), as separate objects and as one joined mesh, against Mitsuba;
every wall's reflection is on the floor, and leaving any one out must fail the same bound."""
import math

import numpy as np
import pytest

import bench_scenes
from blender_helpers import masked_error, render, render_masked

SIZE = (96, 96)
SPP = 256


@pytest.fixture(scope="module")
def room_reference(addon, tmp_path_factory):
    """The separate-objects room's Mitsuba reference (the joined room is the same scene)."""
    import bpy
    from glossy_planes.operators import compare_run
    bench_scenes.build_box_room(SIZE)
    directory = str(tmp_path_factory.mktemp("room_gt"))
    compare_run.export(bpy.context.scene, bpy.context.evaluated_depsgraph_get(), directory)
    return compare_run.preflight()[0].render_reference(directory, SPP, seed=2)


def _floor_error(ref):
    img, mask = render_masked()
    return masked_error(img, ref, mask), mask


@pytest.mark.parametrize("one_mesh", [False, True], ids=["objects", "one_mesh"])
def test_box_room_reflects_every_wall(room_reference, one_mesh):
    import bpy
    from glossy_planes.core import metrics
    bench_scenes.build_box_room(SIZE, one_mesh=one_mesh)
    img, stats = render()
    # Only the front wall, 0.2 m behind the camera, is left out: no mirror ray of the floor in
    # view, and no lobe to its cutoff, goes back to it (the negative controls below show
    # Mitsuba agrees); both halves of it when the room is one mesh.
    skipped = [t for t in stats["targets"] if t["skipped"]]
    assert len(skipped) == 2 and all("n = 0" in t["reason"] for t in skipped), stats["targets"]
    if not one_mesh:
        assert all(t["name"].startswith("WallFront/part ") for t in skipped), skipped
    if one_mesh:       # the joined room is planned in parts, each its own stack
        names = [m for t in stats["targets"] for m in t.get("members", [t["name"]])]
        assert len(names) >= 7 and all(n.startswith("Room/part ") for n in names), names
    flip, _ = metrics.flip(img[..., :3], room_reference)
    err, mask = _floor_error(room_reference)
    print("box room", "one mesh" if one_mesh else "objects", "FLIP", flip, "floor error", err)
    # Measured at 96², 256 spp: FLIP 0.012, floor error 0.0044 (both; 0.016 and 0.0057 with
    # slabs along R̄); the reference's own noise (a second seed) is FLIP 0.007. Bounds:
    # FLIP 0.035, floor error 0.015.
    assert flip < 0.035, flip
    assert err < 0.015, err
    if one_mesh:
        return
    # negative controls: each wall or the ceiling left out of the reflection (role None: still
    # drawn in the direct view). Where the floor shows it (the pixels that change by more
    # than 0.05), the render without it must be at least twice as far from the reference.
    # The front wall stands behind the camera, where no floor ray of this view reaches (in
    # Mitsuba too: without it no pixel changes by 0.05); the planning tests cover a target
    # behind the camera seen in a wall.
    full, _ = render_masked()
    for name, *_ in (wall for wall in bench_scenes.BOX_ROOM_SHELL if wall[0] != "WallFront"):
        ob = bpy.data.objects[name]
        ob.glossy_planes.role = "NONE"
        bpy.context.view_layer.update()
        without, _ = render_masked()
        ob.glossy_planes.role = "TARGET"
        region = mask & (np.abs(without - full).max(axis=2) > 0.05)
        assert region.sum() >= 100, (name, "its reflection is not on the floor", int(region.sum()))
        ours, left_out = masked_error(full, room_reference, region), masked_error(without, room_reference, region)
        print(f"  {name}: {int(region.sum())} pixels, error {ours:.4f}, without it {left_out:.4f}")
        assert left_out > 2.0 * ours, (name, ours, left_out)


def test_array_modifier_columns_are_planned_apart(addon, tmp_path):
    """Six columns from one Array modifier, 11 m wide: six parts with stacks of their own
    (a shared stack's slabs hold every column's image, so rays passing between columns read
    their neighbours'), against Mitsuba."""
    import bpy
    from glossy_planes.core import metrics
    from glossy_planes.operators import compare_run
    scene = bench_scenes.build_colonnade(SIZE)
    img, stats = render()
    parts = sorted(m for t in stats["targets"] if not t["skipped"] for m in t.get("members", [t["name"]])
                   if m.startswith("Colonnade"))
    assert parts == [f"Colonnade/part {k}" for k in range(1, 7)], parts
    compare_run.export(scene, bpy.context.evaluated_depsgraph_get(), str(tmp_path / "gt"))
    ref = compare_run.preflight()[0].render_reference(str(tmp_path / "gt"), SPP, seed=2)
    flip, _ = metrics.flip(img[..., :3], ref)
    print("colonnade FLIP", flip)
    # Measured at 96², 256 spp: FLIP 0.018 (0.022 with slabs along R̄); one stack for the
    # whole object: 0.034.
    assert flip < 0.03, flip



def test_parts_of_one_floor_leave_no_crack(addon):
    """A mirror ball above an 8 m ground plane, which is cut into parts: the ball's lower half
    shows the ground, smoothly. A ray along the seam between two parts used to read each
    part's border texel half empty and let the world through: one column of the ball a line
    brighter than its neighbours (0.009 above their mean, averaged down the column, at
    128²; a smooth reflection stays under 0.0015)."""
    import bpy
    from glossy_planes.operators.scene_builders import camera, constant_world, finish, principled_material
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_uv_sphere_add(segments=64, ring_count=32, radius=0.8, location=(0, 0, 0.8))
    bpy.ops.object.shade_smooth()
    ball = bpy.context.active_object
    ball.data.materials.append(principled_material("Ball", (0.9, 0.9, 0.9), 0.12, 1.0))
    ball.glossy_planes.role = "REFLECTOR"
    bpy.ops.mesh.primitive_plane_add(size=8, location=(0, 0, 0))
    bpy.context.active_object.name = "Ground"
    bpy.context.active_object.data.materials.append(principled_material("Ground", (0.3, 0.3, 0.3)))
    camera(scene, (0.4, -4.5, 1.6), (0.0, 0.0, 0.7), lens=40.0)
    constant_world(scene, (0.35, 0.4, 0.5))
    scene.glossy_planes.lighting = "UNLIT"
    finish(scene, (128, 128))
    _, stats = render()
    parts = [t["name"] for t in stats["targets"] if not t["skipped"]]
    assert len(parts) >= 4 and all(p.startswith("Ground/part ") for p in parts), parts
    img, mask = render_masked()
    rows = np.flatnonzero(mask.any(axis=1))
    lower = slice(rows[0] + len(rows) // 2 + 2, rows[-1] - 2)      # below the ball's horizon
    grey = img[lower].mean(axis=2)
    inside = mask[lower]
    bump = grey[:, 1:-1] - 0.5 * (grey[:, :-2] + grey[:, 2:])      # a line one column wide
    whole = inside[:, 1:-1] & inside[:, :-2] & inside[:, 2:]
    counted = whole.sum(axis=0) >= 8
    line = np.abs(np.where(whole, bump, 0.0).sum(axis=0)[counted] / whole.sum(axis=0)[counted])
    print("seam line", float(line.max()))
    assert line.max() < 0.004, (float(line.max()), int(np.argmax(line)))


def test_thick_walls_are_read_at_their_faces(bpy_empty, tmp_path):
    """A room of 10 cm walls, as users model them, seen from near the left wall: each wall is
    flat, so its planes run along it, and the slab holding its inner face is 2–4 cm thick.
    The floor's rays meet the walls at a slant: read at the slab's middle they were tan θ ×
    that sideways, and the red wall's reflection ended short of the reference's. Read at
    the content's depth (planning.SlabContents), they meet the face. Measured at 192²,
    256 spp: FLIP 0.0072, floor error 0.0029; read at the slabs' middles 0.0147, 0.0047."""
    import bpy
    from glossy_planes.core import metrics
    from glossy_planes.operators import compare_run
    from glossy_planes.operators.scene_builders import (camera, constant_world, finish,
                                                        principled_material, target_box)
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_plane_add(size=1, location=(0, 0, 0))
    floor = bpy.context.active_object
    floor.scale = (5, 3.6, 1)
    floor.data.materials.append(principled_material("Floor", (0.9, 0.9, 0.9), 0.2, 1.0))
    floor.glossy_planes.role = "REFLECTOR"
    for name, loc, size, rgb in (("WallL", (-2.55, 0, 1.35), (0.1, 3.6, 2.7), (0.8, 0.2, 0.15)),
                                 ("WallR", (2.55, 0, 1.35), (0.1, 3.6, 2.7), (0.2, 0.7, 0.25)),
                                 ("WallB", (0, 1.85, 1.35), (5.2, 0.1, 2.7), (0.8, 0.8, 0.75)),
                                 ("Ceil", (0, 0, 2.75), (5.2, 3.8, 0.1), (0.9, 0.9, 0.9))):
        target_box(name, loc, size, rgb)
    camera(scene, (0.8, -1.5, 1.6), (-0.3, 1.2, 0.6), 18.0)
    constant_world(scene, (0.0, 0.0, 0.0))
    finish(scene, (192, 192))
    compare_run.export(scene, bpy.context.evaluated_depsgraph_get(), str(tmp_path))
    ref = compare_run.preflight()[0].render_reference(str(tmp_path), SPP, seed=2)
    img, mask = render_masked()
    flip, err = metrics.flip(img, ref)[0], masked_error(img, ref, mask)
    print("thick walls: FLIP", flip, "floor error", err)
    assert flip < 0.0105, flip
    assert err < 0.0037, err


def test_slabs_drawn_from_the_mirrored_eye(room_reference, monkeypatch):
    """The floor's mirror rays all leave E', the eye mirrored in it: slabs drawn in
    perspective from E' (planning.projection) show each wall and box where those rays meet
    it, whatever the slab's thickness. Drawn along R̄ instead (the paper's), the same room is
    further from Mitsuba."""
    from glossy_planes.core import metrics, planning
    bench_scenes.build_box_room(SIZE)
    img, stats = render()
    flip = metrics.flip(img[..., :3], room_reference)[0]
    views = {t["slab_view"] for t in stats["targets"] if not t["skipped"]}
    assert views == {"mirrored eye"}, views
    monkeypatch.setattr(planning.plan, "mirrored_eye", lambda reflectors, cam: None)
    monkeypatch.setattr(planning.plan, "ray_apex", lambda *a: (None, math.inf))
    along, stats = render()
    assert {t["slab_view"] for t in stats["targets"] if not t["skipped"]} == {"along R̄"}
    flip_along = metrics.flip(along[..., :3], room_reference)[0]
    print("box room FLIP from E'", flip, "along R̄", flip_along)
    assert flip < 0.9 * flip_along, (flip, flip_along)
