"""The fast renderer inside bpy on llvmpipe: reflections where geometry puts them, sharper
with higher shine, unseen targets cost nothing, fused and multi-pass agree."""
import math
import os

import numpy as np
import pytest

from blender_helpers import edge_width, image_rgba, masked_error, mirror_pixel, render, render_masked


def _separate_targets(bpy):
    blue = bpy.data.objects["BlueBox"]
    blue.location.x = 2.2
    return bpy.data.objects["RedBox"], blue


def test_reflection_where_geometry_says(demo):
    import bpy
    red, blue = _separate_targets(bpy)
    bpy.data.objects["Floor"].glossy_planes.shine = 5000.0
    rgba, stats = render()
    assert np.all(np.isfinite(rgba))
    for ob, channel in ((red, 0), (blue, 2)):
        x, y = mirror_pixel(demo, ob.location)
        assert 0 <= x < rgba.shape[1] and 0 <= y < rgba.shape[0]
        px = rgba[int(y), int(x), :3]
        others = [c for c in range(3) if c != channel]
        # the floor tint is 0.9: the reflection shows the target's colour, not the world's
        assert px[channel] > 0.5, (ob.name, px)
        assert px[channel] > 2.5 * px[others].max(), (ob.name, px)
    assert all(not t["skipped"] for t in stats["targets"])


def test_higher_shine_is_sharper(demo):
    import bpy
    red, _ = _separate_targets(bpy)
    x, y = mirror_pixel(demo, red.location)
    widths = {}
    for shine in (30.0, 3000.0):
        bpy.data.objects["Floor"].glossy_planes.shine = shine
        rgba, _ = render()
        row = rgba[int(y), : int(x), 0]          # left edge of the red reflection
        widths[shine] = edge_width(row)
    assert widths[3000.0] < widths[30.0], widths
    assert widths[3000.0] <= 3


def test_unseen_target_costs_no_pass(demo):
    import bpy
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(0.0, 1.0, -3.0))   # under the floor
    hidden = bpy.context.active_object
    hidden.name = "Buried"
    hidden.glossy_planes.role = "TARGET"
    rgba, stats = render()
    by = {t["name"]: t for t in stats["targets"]}
    assert by["Buried"]["skipped"] and "n = 0" in by["Buried"]["reason"]
    assert "planes" not in by["Buried"] and "textures" not in by["Buried"]
    seen = sum(t["textures"] for t in stats["targets"] if not t["skipped"])
    assert stats["sample_texture_layers"] == seen
    assert np.all(np.isfinite(rgba))


def test_fused_and_multipass_agree(demo):
    import bpy
    settings = demo.glossy_planes
    settings.mode = "FUSED"
    fused, _ = render()
    settings.mode = "MULTIPASS"
    multi, stats = render()
    assert stats["mode"] == "MULTIPASS"
    diff = np.abs(fused[..., :3] - multi[..., :3])
    assert diff.mean() < 2e-3 and np.percentile(diff, 99.5) < 0.02


def test_per_vertex_mode_close_to_per_fragment(demo):
    settings = demo.glossy_planes
    settings.mode = "MULTIPASS"
    frag, mask = render_masked()
    no_reflection, _ = render_masked(no_reflection=True)
    settings.per_vertex = True
    vert, _ = render_masked()
    assert np.all(np.isfinite(vert))
    # On the reflector's pixels (53 % of the frame), against the per-fragment render.
    # Measured: per-vertex 0.0013, a render without reflections 0.035. Bound: 0.006 and a
    # quarter of the no-reflection error, so losing the reflections fails by a factor 4.
    yardstick = masked_error(no_reflection, frag, mask)
    err = masked_error(vert, frag, mask)
    assert yardstick > 0.02, yardstick
    assert err < min(0.006, 0.25 * yardstick), (err, yardstick)


def test_render_engine_matches_operator(demo, tmp_path):
    import bpy
    op, _ = render()
    demo.render.engine = "GLOSSY_PLANES"
    demo.render.image_settings.file_format = "OPEN_EXR"
    demo.render.filepath = str(tmp_path / "engine_")
    bpy.ops.render.render(write_still=True)
    out = [f for f in os.listdir(tmp_path) if f.endswith(".exr")]
    assert out, os.listdir(tmp_path)
    from glossy_planes.operators.pipeline import read_image
    eng = read_image(str(tmp_path / out[0]))
    assert eng.shape == op[..., :3].shape
    assert np.abs(eng - op[..., :3]).max() < 1e-3


def test_writes_png_and_exr(demo, tmp_path):
    import bpy
    for name in ("out.png", "out.exr"):
        rgba, _ = render(filepath=str(tmp_path / name))
        assert (tmp_path / name).stat().st_size > 100
    # the EXR holds the linear values (read raw, without Blender's colour management)
    from glossy_planes.groundtruth.reference import _import_mitsuba
    mi = _import_mitsuba()
    previous = mi.variant()
    try:
        mi.set_variant("scalar_rgb")
        exr = np.array(mi.Bitmap(str(tmp_path / "out.exr")), np.float32)    # row 0 = top
    finally:
        if previous:
            mi.set_variant(previous)
    assert exr.shape[:2] == rgba.shape[:2]
    assert np.abs(exr[..., :3] - rgba[..., :3]).max() < 2e-3       # half-float rounding
    from glossy_planes.core.image_io import read_png_linear
    png = read_png_linear(str(tmp_path / "out.png"))[..., :3]
    assert np.abs(png - np.clip(rgba[..., :3], 0, 1)).max() < 0.02  # 8-bit sRGB rounding
    # an ERROR report surfaces as RuntimeError in background bpy.ops calls
    with pytest.raises(RuntimeError, match="unsupported output type"):
        bpy.ops.glossy_planes.render(filepath=str(tmp_path / "out.tiff"))
    assert not (tmp_path / "out.tiff").exists()


def test_sample_textures_reused_while_unchanged(demo):
    first, s1 = render()
    again, s2 = render()
    assert s2["sample_texture_layers"] == s1["sample_texture_layers"]
    assert s2["sample_textures_reused"] is True
    assert np.abs(first - again).max() < 1e-6


def _change_target(bpy):
    bpy.data.objects["RedBox"].location.x += 0.3


def _change_reflector(bpy):
    floor = bpy.data.objects["Floor"]
    floor.location.z += 0.05
    floor.rotation_euler.x += 0.03


def _change_camera(bpy):
    bpy.context.scene.camera.location.x += 0.2


def _change_material(bpy):
    mat = bpy.data.objects["RedBox"].material_slots[0].material
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = (0.1, 0.85, 0.1, 1.0)


def _change_image(bpy):
    img = bpy.data.images["Checker"]
    px = np.empty(len(img.pixels), np.float32)
    img.pixels.foreach_get(px)
    px = px.reshape(8, 8, 4)
    px[:, :, :3] = px[:, ::-1, :3] * [0.5, 1.0, 2.0]      # swapped halves, other colours
    img.pixels.foreach_set(px.ravel())
    img.update()


@pytest.mark.parametrize("change", [_change_target, _change_reflector, _change_camera,
                                    _change_material, _change_image],
                         ids=["target", "reflector", "camera", "material", "image pixels"])
def test_texture_reuse_matches_a_fresh_render(demo, change):
    """After each kind of change, the render that may reuse the cached sample textures must
    equal a render made after the caches are freed, and the change must show."""
    import bpy
    from glossy_planes.gpu_passes import renderer
    red = bpy.data.objects["RedBox"]
    red.data.materials.clear()
    red.data.materials.append(_textured_material(bpy, "Checker", (0.0, 0.8, 0.0), (0.8, 0.8, 0.0)))
    if change is _change_material:
        red.data.materials.clear()
        red.data.materials.append(bpy.data.materials["RedBox"])
    bpy.data.objects["Floor"].glossy_planes.shine = 5000.0
    before, mask = render_masked()
    change(bpy)
    bpy.context.view_layer.update()
    cached, _ = render_masked()
    renderer.free_caches()
    fresh, _ = render_masked()
    assert np.abs(cached - fresh).max() < 1e-5, np.abs(cached - fresh).max()
    # the change reaches the reflection (the reflector's pixels before the change)
    assert np.abs(fresh - before)[mask].max() > 0.1


def test_negative_scale_keeps_front_faces(demo):
    import bpy
    base, _ = render()
    floor = bpy.data.objects["Floor"]
    floor.scale.y = -1.0                    # a mirrored, symmetric reflector: the same picture
    mirrored, stats = render()
    assert not stats["targets"][0]["skipped"]
    # a flipped winding would turn the floor black (seen from behind), flipped normals
    # would send the reflections below it
    assert np.abs(mirrored - base).mean() < 1e-3


def _textured_material(bpy, name, left, right):
    img = bpy.data.images.new(name, 8, 8, float_buffer=True)
    px = np.zeros((8, 8, 4), np.float32)
    px[..., 3] = 1
    px[:, :4, :3], px[:, 4:, :3] = left, right
    img.pixels.foreach_set(px.ravel())
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = img
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def test_image_texture_appearance(demo):
    import bpy
    from glossy_planes.core.camera import project_to_pixel
    from glossy_planes.operators.scene_reader import read_camera
    red = bpy.data.objects["RedBox"]
    red.data.materials.clear()
    red.data.materials.append(_textured_material(bpy, "Checker", (0.0, 0.8, 0.0), (0.8, 0.8, 0.0)))
    rgba, _ = render()
    # the face towards the camera shows the image's colours, not the Base Color's white
    x, y = project_to_pixel(np.array([red.location]) + [[0, -0.41, 0]], read_camera(demo))[0]
    px = rgba[int(y), int(x), :3]
    assert px[1] > 0.6 and px[2] < 0.1, px


def test_a_light_makes_the_scene_lit(demo):
    """Automatic lighting: a scene without lights and with a black world is unlit; adding a
    sun lights it (the boxes' faces differ from the unlit appearance), moving the sun changes
    the image through the kept sample textures, and Unlit gives back the unlit image exactly."""
    import bpy
    from glossy_planes.operators.scene_builders import constant_world
    demo.glossy_planes.lighting = "AUTO"          # the demo is set to the paper's Unlit
    constant_world(demo, (0.0, 0.0, 0.0))
    flat, stats = render()
    assert stats["lighting"] is None
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    bpy.context.scene.collection.objects.link(sun)
    sun.data.energy = 1.0
    sun.rotation_euler = (0.6, 0.4, 0.0)
    lit, stats = render()
    assert np.abs(lit - flat).max() > 0.1
    assert np.all(np.isfinite(lit))
    assert stats["lighting"]["lights"] == ["Sun"]
    sun.rotation_euler = (0.9, -0.4, 0.0)
    bpy.context.view_layer.update()
    turned, stats = render()
    assert np.abs(turned - lit).max() > 0.05
    assert not stats["sample_textures_reused"]     # the reflections are lit anew too
    _, stats = render()
    assert stats["sample_textures_reused"]         # nothing changed: kept
    red = bpy.data.objects["RedBox"]
    bpy.context.view_layer.objects.active = red
    red.select_set(True)
    bpy.ops.object.shade_smooth()                  # the same positions, other normals
    bpy.context.view_layer.update()
    _, stats = render()
    assert not stats["sample_textures_reused"]
    demo.glossy_planes.lighting = "UNLIT"
    again, stats = render()
    assert np.array_equal(again, flat)
    assert stats["lighting"] is None


def test_lights_beyond_the_slots_are_named_as_left_out(demo):
    """An area light lights the scene (its samples take AREA_SAMPLES_PER_SIDE² of the
    MAX_LIGHTS slots); lights that do not fit are left out, by name, in the stats and their
    summary; a light hidden for renders does not light the scene, and a scene (world black)
    whose only light the lit model cannot take renders unlit and names it."""
    import bpy
    from glossy_planes.core import lights
    from glossy_planes.core.stats import summary_lines
    from glossy_planes.operators.scene_builders import constant_world
    demo.glossy_planes.lighting = "AUTO"
    constant_world(demo, (0.0, 0.0, 0.0))
    panels = []
    for i in range(lights.MAX_LIGHTS // lights.AREA_SAMPLES_PER_SIDE ** 2 + 1):
        panel = bpy.data.objects.new(f"Panel{i}", bpy.data.lights.new(f"Panel{i}", "AREA"))
        panel.location = (0.0, -2.0 + i, 3.0)
        bpy.context.scene.collection.objects.link(panel)
        panels.append(panel)
    _, stats = render()
    names = {p.name for p in panels}
    taken, left = stats["lighting"]["lights"], stats["lighting"]["left_out"]
    assert len(taken) == len(panels) - 1 and len(left) == 1 and set(taken) | set(left) == names
    assert any("left out" in line and left[0] in line for line in summary_lines(stats))
    for p in panels:
        p.hide_render = True
    _, stats = render()
    assert stats["lighting"] is None and stats["unlit_lights"] == []
    panels[0].hide_render = False
    panels[0].data.energy = float("nan")          # a light the model cannot take
    bpy.context.view_layer.update()
    _, stats = render()
    assert stats["lighting"] is None and stats["unlit_lights"] == [panels[0].name]
    assert any(line.startswith("unlit") and panels[0].name in line for line in summary_lines(stats))

def test_orthographic_image_does_not_depend_on_where_the_camera_stands(demo):
    """An orthographic camera moved back along its axis sees the same picture (parallel rays),
    so the render must not change either: planes, texels and the resolve's depth test
    (camera.depth_offset) take nothing from the camera's distance."""
    import bpy
    cam = demo.camera
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 3.0
    cam.data.clip_end = 400.0
    bpy.context.view_layer.update()
    near, _ = render()
    import mathutils
    cam.location -= 30.0 * (cam.matrix_world.to_3x3() @ mathutils.Vector((0.0, 0.0, -1.0)))
    bpy.context.view_layer.update()
    far, _ = render()
    d = np.abs(near[..., :3] - far[..., :3])
    assert near[..., :3].max() > 0.3
    assert d.mean() < 2e-3 and np.mean(d.max(axis=2) > 0.05) < 2e-3, (d.mean(), d.max())


def test_soft_lights_beyond_the_slots_are_named_hard(demo):
    """Three point lights with a Radius: the first gets its samples, the other two a slot
    each with hard shadows, named in the stats and their summary."""
    import bpy
    from glossy_planes.core.stats import summary_lines
    demo.glossy_planes.lighting = "AUTO"
    for i in range(3):
        lamp = bpy.data.objects.new(f"Bulb{i}", bpy.data.lights.new(f"Bulb{i}", "POINT"))
        lamp.data.shadow_soft_size = 0.3
        lamp.location = (-1.0 + i, -1.0, 3.0)
        bpy.context.scene.collection.objects.link(lamp)
    bpy.context.view_layer.update()
    _, stats = render()
    assert sorted(stats["lighting"]["lights"]) == ["Bulb0", "Bulb1", "Bulb2"]
    hard = stats["lighting"]["hard_shadows"]
    assert len(hard) == 2 and set(hard) < {"Bulb0", "Bulb1", "Bulb2"}
    assert any(line.startswith("hard shadows") and hard[0] in line for line in summary_lines(stats))

