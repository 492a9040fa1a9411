"""Issue 11: real scenes. Automatic targets, any number of objects (grouped into shared slab
stacks), two reflectors with different shine and tint, and scenes edited between renders."""
import json

import numpy as np
import pytest

import bench_scenes
import oracle_helpers as oh
from blender_helpers import masked_error, mirror_pixel, render, render_masked


def _pixel(img, xy):
    x, y = (int(round(v)) for v in xy)
    return img[y, x, :3]


def _centre(ob):
    """World centre of an object's bounding box (oh.box puts its vertices in world space)."""
    m = np.array(ob.matrix_world)
    corners = np.array([list(c) + [1.0] for c in ob.bound_box]) @ m.T
    return corners[:, :3].mean(axis=0)


def _three_boxes(bpy):
    """A mirror floor; three emissive boxes: one at the default role, one Target, one None."""
    oh.floor_mirror()
    auto = oh.box("Auto", (-1.2, 0.5, 0.6), (0.6, 0.6, 0.6), (0.9, 0.1, 0.05), role="AUTO")
    target = oh.box("Marked", (0.0, 0.5, 0.6), (0.6, 0.6, 0.6), (0.1, 0.9, 0.1), role="TARGET")
    none = oh.box("OptOut", (1.2, 0.5, 0.6), (0.6, 0.6, 0.6), (0.1, 0.2, 0.9), role="NONE")
    oh.constant_world((0.05, 0.05, 0.05))
    oh.camera((0.0, -5.0, 2.0), (0.0, 0.5, 0.0), size=(96, 64))
    bpy.context.view_layer.update()
    return auto, target, none


def test_automatic_targets_and_explicit_opt_out(bpy_empty, tmp_path):
    import bpy
    from glossy_planes.operators import compare_run
    scene = bpy.context.scene
    objects = _three_boxes(bpy)
    assert objects[0].glossy_planes.role == "AUTO"      # the default of a new object
    img, stats = render()
    names = {t["name"] for t in stats["targets"]}
    assert names == {"Auto", "Marked"}
    # each box's mirror image shows its colour, except the opted-out one's
    for ob, reflected in zip(objects, (True, True, False)):
        rgb = _pixel(img, mirror_pixel(scene, _centre(ob)))
        own = np.array(ob.data.materials[0].node_tree.nodes["Emission"].inputs["Color"].default_value[:3])
        assert (np.abs(rgb - own).max() < 0.1) == reflected, (ob.name, rgb, own)
    # with the scene setting off, an Automatic object is drawn but not reflected
    scene.glossy_planes.auto_targets = False
    img_off, stats_off = render()
    assert {t["name"] for t in stats_off["targets"]} == {"Marked"}
    assert np.abs(_pixel(img_off, mirror_pixel(scene, _centre(objects[0]))) - [0.9, 0.1, 0.05]).max() > 0.3
    # Mitsuba reflects every mesh, role None included: all three are emitters in its scene
    compare_run.export(scene, bpy.context.evaluated_depsgraph_get(), str(tmp_path / "gt"))
    xml = (tmp_path / "gt" / "scene.xml").read_text()
    assert all(f'id="{n}"' in xml or n in xml for n in ("Auto", "Marked", "OptOut"))


def test_room_of_twenty_objects_agrees_with_mitsuba(addon, tmp_path):
    """About twenty objects (collection instances, a box with two image slots and a colour
    slot) before a warm glossy floor (shine 300) and a cool glossy wall (shine 60), against
    a Mitsuba reference."""
    import bpy
    from glossy_planes.core import metrics
    from glossy_planes.operators import compare_run
    scene = bench_scenes.build_room((96, 96))
    fast, stats = render()
    assert {r["name"] for r in stats["reflectors"]} == {"Floor", "Wall"}
    members = [m for t in stats["targets"] if not t["skipped"] and t["name"] not in ("Floor", "Wall")
               for m in t.get("members", [t["name"]])]
    assert len(stats["targets"]) > 8                         # more than one pass takes: grouped
    assert sum(1 for m in members if m.startswith("Prop")) == 12      # 2 objects × 3 instances × 2 reflectors
    assert {"Slots", "Slots/Ramp", "Slots/untextured"} <= set(members)   # a part per image slot
    reference = compare_run.preflight()[0]
    compare_run.export(scene, bpy.context.evaluated_depsgraph_get(), str(tmp_path / "gt"))
    ref = reference.render_reference(str(tmp_path / "gt"), 256, seed=2)
    fast = fast[..., :3]
    flip, _ = metrics.flip(fast, ref)
    _, mask = render_masked()
    no_reflection, _ = render_masked(no_reflection=True)
    ours_err = masked_error(fast, ref, mask)
    yardstick = masked_error(no_reflection, ref, mask)
    print("room: FLIP", flip, "reflector error", ours_err, "without reflections", yardstick)
    # Measured (96², default preset, 256 spp): FLIP 0.040, reflector-pixel error 0.0065
    # against 0.033 without reflections (with the planes along R̄ and the paper's visibility
    # test: FLIP 0.07, 0.016 against 0.05). What remains is mostly the wall (shine 60): a band
    # above its seam with the floor, and Mitsuba's noise. Bounds: FLIP 0.055, error under a
    # third of the yardstick.
    assert flip < 0.055, flip
    assert ours_err < yardstick / 3, (ours_err, yardstick)
    # negative control: the two reflectors' tints swapped
    floor, wall = bpy.data.objects["Floor"], bpy.data.objects["Wall"]
    f_bsdf, w_bsdf = (next(n for n in o.data.materials[0].node_tree.nodes if n.type == "BSDF_PRINCIPLED")
                      for o in (floor, wall))
    f_col, w_col = tuple(f_bsdf.inputs["Base Color"].default_value), tuple(w_bsdf.inputs["Base Color"].default_value)
    f_bsdf.inputs["Base Color"].default_value, w_bsdf.inputs["Base Color"].default_value = w_col, f_col
    swapped, _ = render_masked()
    assert masked_error(swapped, ref, mask) > 1.5 * ours_err


def test_256_objects_render_within_the_memory_budget(addon):
    """256 objects on a floor: at most one pass's slab stacks, and sample textures (the GPU
    memory the method adds) within a stated budget: 32 MB at 96² (measured 2.7 MB; the
    default texture_budget_mb of 1024 MB caps any frame); every object's stack is reflected."""
    bench_scenes.build_floor_objects(256, (96, 96))
    img, stats = render()
    from glossy_planes.gpu_passes.shaders import MAX_TARGETS
    active = [t for t in stats["targets"] if not t["skipped"]]
    assert len(active) <= MAX_TARGETS
    drawn = sum(len(t.get("members", [t["name"]])) for t in active)
    # none lost: a group no coarse sample triangle sees whole is counted by its corners
    # (planning.visible_reflector_triangles); before that, 38 of the 256 were skipped
    assert drawn == 256, drawn
    assert 0 < stats["sample_texture_megabytes"] <= 32, stats["sample_texture_megabytes"]
    # the reflections are there: the floor below the objects is not the plain world colour
    _, mask = render_masked()
    no_reflection, _ = render_masked(no_reflection=True)
    assert masked_error(img[..., :3], no_reflection, mask) > 0.02


def _edit_scene(bpy):
    """Eighteen emissive boxes on a mirror floor: more than one pass's sixteen slab stacks."""
    oh.floor_mirror(size=10.0)
    boxes = [oh.box(f"B{i}", (-2.5 + 0.9 * (i % 6), 0.3 + 1.1 * (i // 6), 0.3), (0.35, 0.35, 0.6),
                    bench_scenes._colour(i), role="AUTO") for i in range(18)]
    oh.constant_world((0.05, 0.05, 0.05))
    oh.camera((0.0, -5.0, 2.2), (0.0, 1.0, 0.0), size=(96, 64))
    bpy.context.view_layer.update()
    return boxes


@pytest.mark.parametrize("edit", ["move", "delete", "add"])
def test_object_edited_between_renders(bpy_empty, edit):
    """An object moved, deleted or added after a render: the second render (sample textures
    reused where they can be) equals a render from scratch, and shows the edit."""
    import bpy
    from glossy_planes.gpu_passes import renderer
    scene = bpy.context.scene
    boxes = _edit_scene(bpy)
    first, _ = render()
    ob = boxes[2]
    old = _centre(ob)
    if edit == "move":
        ob.location.x += 0.45
        ob.location.y -= 0.5
        bpy.context.view_layer.update()
        watch = [(old, False), (_centre(ob), True)]
    elif edit == "delete":
        bpy.data.objects.remove(ob)
        watch = [(old, False)]
    else:
        new = oh.box("New", (0.7, -0.6, 0.3), (0.35, 0.35, 0.6), (0.95, 0.95, 0.95), role="AUTO")
        watch = [(_centre(new), True)]
        ob = new
    bpy.context.view_layer.update()
    second, stats = render()
    renderer.free_caches()
    fresh, _ = render()
    assert np.abs(second - fresh).max() < 1e-4
    assert np.abs(second - first).max() > 0.3            # the edit shows
    colour = np.array(ob.data.materials[0].node_tree.nodes["Emission"].inputs["Color"].default_value[:3]) \
        if edit != "delete" else None
    for where, present in watch:
        # the mirror image of the box's lower half (the upper may be hidden by the box)
        p = np.array(where)
        p[2] = 0.15
        rgb = _pixel(second, mirror_pixel(scene, p))
        if present:
            assert np.abs(rgb - colour).max() < 0.15, (edit, rgb, colour)
        else:
            before = _pixel(first, mirror_pixel(scene, p))
            assert np.abs(rgb - before).max() > 0.2, (edit, "still reflected", rgb)
    assert json.loads(scene.glossy_planes.last_stats_json)["targets"]
