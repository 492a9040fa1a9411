"""The fast renderer against the Mitsuba ground truth, through the real export and the
standalone render_groundtruth.py (a subprocess without Blender)."""
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from blender_helpers import render


def _ground_truth(directory, spp=256):
    """The current scene exported to `directory` and rendered by Mitsuba (spp, seed 3)."""
    import bpy
    from glossy_planes.operators import compare_run
    reference = compare_run.preflight()[0]
    compare_run.export(bpy.context.scene, bpy.context.evaluated_depsgraph_get(), str(directory))
    return reference.render_reference(str(directory), spp, seed=3)


def _flip_against(ref):
    """(FLIP of a render of the current scene against `ref`, its stats)."""
    from glossy_planes.core import metrics
    img, stats = render()
    return metrics.flip(img[..., :3], ref)[0], stats


def _exr(path):
    from glossy_planes.operators.pipeline import read_image
    return read_image(str(path))


def _quad(bpy, name, corners, rgb, role):
    """A one-sided quad whose front (by winding and normal) faces where the corners say."""
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(c) for c in corners], [], [(0, 1, 2, 3)])
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED").inputs["Base Color"].default_value = (*rgb, 1)
    me.materials.append(mat)
    ob.glossy_planes.role = role
    return ob


def card_pattern(w=4, h=3):
    """An asymmetric image, row 0 = top, of few large texels with strong contrast (bilinear
    magnification turns them into steep ramps): a checker in red, green ramps left to
    right, blue top to bottom. A flip, a mirror or a one-pixel shift changes it everywhere."""
    yy, xx = np.mgrid[0:h, 0:w]
    px = np.ones((h, w, 4), np.float32)
    px[..., 0] = np.where((xx + yy) % 2 == 0, 0.95, 0.05)
    px[..., 1] = 0.05 + 0.9 * xx / (w - 1)
    px[..., 2] = 0.95 - 0.9 * yy / (h - 1)
    return px


def mirror_wall_scene(bpy, size=64, textured=False):
    """Camera on the y axis looking at a mirror wall at y = 4; a flat card behind the camera
    at y = -1 faces the wall, parallel to it, so every sample plane is parallel to the card
    and the reflection is an exact mirror image. With `textured` the card is 4.8 × 3.6 m and
    shows card_pattern through its UVs (float image)."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    s = 3.0
    wall = _quad(bpy, "Mirror", [(-s, 4, -s), (s, 4, -s), (s, 4, s), (-s, 4, s)], (1, 1, 1), "REFLECTOR")
    wall.glossy_planes.shine = 1e6
    w, h = (2.4, 1.8) if textured else (0.6, 0.45)
    lo = -0.4 if not textured else -h
    card = _quad(bpy, "Card", [(-w, -1, lo), (-w, -1, lo + 2 * h), (w, -1, lo + 2 * h), (w, -1, lo)],
                 (0.9, 0.4, 0.1), "TARGET")
    if textured:
        me = card.data
        # seen from the wall (looking along -y), +x is the card's left: u runs along -x
        uv = me.uv_layers.new(name="UVMap")
        uv.data.foreach_set("uv", np.array([(1, 0), (1, 1), (0, 1), (0, 0)], np.float32).ravel())
        pat = card_pattern()
        img = bpy.data.images.new("CardImage", pat.shape[1], pat.shape[0], float_buffer=True)
        img.pixels.foreach_set(np.ascontiguousarray(pat[::-1]).ravel())
        mat = me.materials[0]
        tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
        tex.image = img
        bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
        mat.node_tree.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    cam_data = bpy.data.cameras.new("Cam")
    cam_data.lens = 35
    cam = bpy.data.objects.new("Cam", cam_data)
    scene.collection.objects.link(cam)
    cam.location = (0.0, 0.0, 0.0)
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)      # looks along +y
    scene.camera = cam
    scene.world = bpy.data.worlds.new("W")
    scene.world.use_nodes = True
    bg = next(n for n in scene.world.node_tree.nodes if n.type == "BACKGROUND")
    bg.inputs["Color"].default_value = (0.1, 0.2, 0.3, 1)
    scene.glossy_planes.lighting = "UNLIT"             # the card shows its colour as it is
    scene.render.resolution_x = scene.render.resolution_y = size
    bpy.context.view_layer.update()
    return scene, wall, card


def test_mirror_card_matches_mitsuba_subprocess(addon, tmp_path):
    import bpy
    from blender_helpers import masked_error, render_masked
    from glossy_planes.operators import compare_run
    scene, _, _ = mirror_wall_scene(bpy, textured=True)
    fast, stats = render()
    assert not stats["targets"][0]["skipped"] and stats["targets"][0]["planes"] == 1
    _, mask = render_masked()
    no_reflection, _ = render_masked(no_reflection=True)
    assert mask.all()                                   # the wall fills the frame
    compare_run.export(scene, bpy.context.evaluated_depsgraph_get(), str(tmp_path / "gt"))
    out = tmp_path / "gt.exr"
    env = dict(os.environ)                     # the script finds LLVM itself
    proc = subprocess.run([sys.executable, str(tmp_path / "gt" / "render_groundtruth.py"), "--spp", "64",
                           "--out", str(out)], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "spp 64/64" in proc.stderr                # the progress line
    gt = _exr(out)
    assert gt.shape == fast[..., :3].shape
    fast = fast[..., :3]
    # The yardstick: the same frame without the card's reflection (measured 0.067; the card
    # covers about a fifth of the frame).
    yardstick = masked_error(no_reflection, gt, mask)
    assert yardstick > 0.05, yardstick
    # The mirror image of a flat card parallel to its single sample plane is exact up to
    # rasterisation and texture filtering (both bilinear; ours filters the image once more
    # into the sample texture); Mitsuba's box filter antialiases the card's edges.
    # Measured: mean 0.0036, 4.0 % of pixels above 0.05. Bounds: mean 0.01, under a quarter
    # of the yardstick; share 8 %. Negative controls: the render shifted by one pixel
    # (measured mean 0.012-0.013, share 16-22 %), and the card's image upside down.
    bound = min(0.01, 0.25 * yardstick)

    def passes(img):
        d = np.abs(img - gt)[mask]
        return d.mean() < bound and np.mean(d.max(axis=-1) > 0.05) < 0.08

    assert passes(fast), (masked_error(fast, gt, mask), np.mean(np.abs(fast - gt).max(axis=-1) > 0.05))
    for axis in (0, 1):
        assert not passes(np.roll(fast, 1, axis=axis)), ("a one-pixel shift passes", axis)
    img = bpy.data.images["CardImage"]
    pat = card_pattern()
    img.pixels.foreach_set(np.ascontiguousarray(pat).ravel())          # upside down
    img.update()
    flipped, _ = render_masked()
    assert not passes(flipped), "the card upside down passes"
    # the card's colours at the image centre in both: the image's centre, between four
    # texels of the checker and halfway along both ramps
    c = gt.shape[0] // 2
    want = [0.5, 0.5, 0.5]
    assert gt[c - 1:c + 1, c - 1:c + 1].mean(axis=(0, 1)) == pytest.approx(want, abs=0.05)
    assert fast[c - 1:c + 1, c - 1:c + 1].mean(axis=(0, 1)) == pytest.approx(want, abs=0.05)


def test_demo_flip_bound(demo, tmp_path):
    """Default preset on the demo scene against a 256-spp in-process reference."""
    import bpy
    from glossy_planes.operators import compare_run
    reference = compare_run.preflight()[0]
    compare_run.export(demo, bpy.context.evaluated_depsgraph_get(), str(tmp_path / "demo"))
    ref = reference.render_reference(str(tmp_path / "demo"), 256, seed=3)
    flip, _ = _flip_against(ref)
    # Measured 0.0127 at 160×160 (llvmpipe, default preset, 256-spp reference): most of it is
    # the aliased silhouettes of the boxes seen directly, which Mitsuba's box filter smooths.
    # 0.02 leaves room for reference noise and rasteriser differences, and fails if a
    # reflection moves, vanishes or changes colour (that takes FLIP above 0.03).
    assert flip < 0.02, flip


# Measured at 128², default preset, 256-spp reference: 0.0139 (the demo's perspective view
# 0.0127 at 160²: the boxes' aliased silhouettes); every view ray through the camera's
# position (tools/mutate.py's "orthographic view ray as perspective") 0.175, the scale 10 %
# off 0.131.
ORTHO_FLIP = 0.02


def test_orthographic_camera_matches_mitsuba(bpy_empty, tmp_path):
    """The demo scene (glossy floor, shine 200) through an orthographic camera, against the
    export rendered by Mitsuba's `orthographic` sensor. Negative control: our render with
    the camera's Orthographic Scale 10 % off."""
    import bpy
    from glossy_planes.operators.demo_scene import build_demo_scene
    build_demo_scene((128, 128))
    cam = bpy.context.scene.camera
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 2.6
    bpy.context.view_layer.update()
    ref = _ground_truth(tmp_path / "ortho")
    flip, _ = _flip_against(ref)
    cam.data.ortho_scale = 2.6 * 1.1
    bpy.context.view_layer.update()
    scaled_flip, _ = _flip_against(ref)
    print(f"orthographic FLIP {flip:.4f}, scale 10 % off {scaled_flip:.4f}")
    assert flip < ORTHO_FLIP, flip
    assert scaled_flip > ORTHO_FLIP, scaled_flip


def test_environment_map_agrees_with_mitsuba(addon, tmp_path):
    """An equirectangular world seen directly and in a near-mirror: both renderers must look
    up the same texel for the same direction."""
    import bpy
    from glossy_planes.operators import compare_run
    scene, wall, card = mirror_wall_scene(bpy, size=48)
    h, w = 16, 32
    yy, xx = np.mgrid[0:h, 0:w]
    env = np.ones((h, w, 4), np.float32)
    env[..., 0] = xx / (w - 1)
    env[..., 1] = yy / (h - 1)
    env[..., 2] = 0.2
    img = bpy.data.images.new("Env", w, h, float_buffer=True)
    img.pixels.foreach_set(env.ravel())
    nt = scene.world.node_tree
    node = nt.nodes.new("ShaderNodeTexEnvironment")
    node.image = img
    bg = next(n for n in nt.nodes if n.type == "BACKGROUND")
    nt.links.new(node.outputs["Color"], bg.inputs["Color"])
    scene.camera.rotation_euler = (math.radians(75), 0.0, math.radians(20))   # sky and mirror
    bpy.context.view_layer.update()
    fast, _ = render()
    reference = compare_run.preflight()[0]
    compare_run.export(scene, bpy.context.evaluated_depsgraph_get(), str(tmp_path / "env"))
    ref = reference.render_reference(str(tmp_path / "env"), 64, seed=1)
    diff = np.abs(fast[..., :3] - ref)
    assert ref[..., 0].std() > 0.1          # the gradient is really in view
    # Measured here: mean 0.0012, 95th percentile 0.0006 (the rest is the mirror's and card's
    # edges, antialiased in Mitsuba). A half-texel shift of the map would cost ~0.02.
    assert diff.mean() < 0.005, diff.mean()
    assert np.percentile(diff, 95) < 0.005, np.percentile(diff, 95)


# Measured at 128², default preset, 256-spp reference: metal floor 0.0106 (shadows off
# 0.050), dielectric floor 0.0041 (shadows off 0.067, its diffuse part left out 0.35).
LIT_FLIP = {"lit": 0.015, "lit_floor": 0.008}


@pytest.mark.parametrize("name", ["lit", "lit_floor"])
def test_lit_scene_matches_its_ground_truth(addon, tmp_path, name):
    """A lit scene (tools/bench_scenes.py `lit`: a low sun whose shadows fall between the
    targets, a spot light, a dim world), on a metal floor and on a grey dielectric one
    (diffuse, lit and shadowed, and a Fresnel-weighted lobe), against the export rendered
    with the lit integrator, glossy_planes_direct. Negative controls: shadows off in our
    render, the bulb's highlight left out; on the dielectric floor also its diffuse part left
    out (the floor made metal)."""
    import bpy
    import bench_scenes                       # tools/ is on sys.path (tests/conftest.py)
    from glossy_planes.core import metrics
    bench_scenes.build(name, (128, 128))
    ref = _ground_truth(tmp_path / "lit")
    flip, stats = _flip_against(ref)
    assert sorted(stats["lighting"]["lights"]) == ["Bulb", "Spot", "Sun"]
    bpy.context.scene.glossy_planes.use_shadows = False
    flat_flip, _ = _flip_against(ref)
    print(f"{name} FLIP {flip:.4f}, shadows off {flat_flip:.4f}")
    assert flip < LIT_FLIP[name], flip
    assert flat_flip > LIT_FLIP[name], flat_flip
    bpy.context.scene.glossy_planes.use_shadows = True
    bpy.data.objects["Bulb"].visible_glossy = False     # negative control: no highlight
    bpy.context.view_layer.update()
    dull_flip, _ = _flip_against(ref)
    print(f"no highlight: {dull_flip:.4f}")
    assert dull_flip > LIT_FLIP[name], dull_flip
    bpy.data.objects["Bulb"].visible_glossy = True
    bpy.context.view_layer.update()
    if name == "lit_floor":
        bpy.context.scene.glossy_planes.use_shadows = True
        bsdf = bpy.data.materials["Floor"].node_tree.nodes["Principled BSDF"]
        bsdf.inputs["Metallic"].default_value = 1.0
        metal, _ = render()
        metal_flip, _ = metrics.flip(metal[..., :3], ref)
        print(f"diffuse part left out: {metal_flip:.4f}")
        assert metal_flip > LIT_FLIP[name], metal_flip


# Measured at 128², default preset, 256-spp reference: 0.0064 (shadows off 0.052, the panel
# turned 0.156).
AREA_FLIP = 0.010


def test_area_light_matches_its_ground_truth(addon, tmp_path):
    """The dielectric lit scene with an area light where the spot was (tools/bench_scenes.py
    `lit_area`): our AREA_SAMPLES_PER_SIDE² shadowed samples against the ground truth's
    integral over the panel (a random point of it per sample). Negative controls: shadows
    off, and the panel turned to face away from the targets' side."""
    import bpy
    import bench_scenes
    bench_scenes.build("lit_area", (128, 128))
    ref = _ground_truth(tmp_path / "area")
    flip, stats = _flip_against(ref)
    assert "Panel" in stats["lighting"]["lights"] and not stats["lighting"]["left_out"]
    bpy.context.scene.glossy_planes.use_shadows = False
    flat_flip, _ = _flip_against(ref)
    bpy.context.scene.glossy_planes.use_shadows = True
    bpy.data.objects["Panel"].rotation_euler.x += 0.6
    bpy.context.view_layer.update()
    turned_flip, _ = _flip_against(ref)
    print(f"area light FLIP {flip:.4f}, shadows off {flat_flip:.4f}, turned {turned_flip:.4f}")
    assert flip < AREA_FLIP, flip
    assert flat_flip > AREA_FLIP and turned_flip > AREA_FLIP, (flat_flip, turned_flip)


def _world_lit_demo(directory, make_world):
    """The demo at 128², Lighting Automatic, no lamp, a dielectric floor, the world that
    make_world(scene) sets; and its 256-spp ground truth."""
    import bpy
    from glossy_planes.operators.demo_scene import build_demo_scene
    scene = build_demo_scene((128, 128))
    scene.glossy_planes.lighting = "AUTO"
    make_world(scene)
    bsdf = bpy.data.materials["Floor"].node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Metallic"].default_value = 0.0
    bpy.context.view_layer.update()
    return scene, _ground_truth(directory)


# Measured at 128², default preset, 256-spp reference: 0.0028; the unlit model (Base Color
# as it is, twice what the half-grey world gives) 0.150.
WORLD_LIT_FLIP = 0.01


def test_world_alone_lights_the_scene(bpy_empty, tmp_path):
    """No lamp, a grey world, Lighting Automatic: the targets and the dielectric floor's
    diffuse part are lit by the world (an unoccluded ambient), in both renderers. Negative
    control: the unlit model against the same reference."""
    from glossy_planes.operators.scene_builders import constant_world
    scene, ref = _world_lit_demo(tmp_path / "world", lambda s: constant_world(s, (0.5, 0.5, 0.5)))
    flip, stats = _flip_against(ref)
    assert stats["lighting"] is not None and stats["lighting"]["lights"] == []
    scene.glossy_planes.lighting = "UNLIT"
    unlit_flip, _ = _flip_against(ref)
    print(f"world-lit FLIP {flip:.4f}, unlit {unlit_flip:.4f}")
    assert flip < WORLD_LIT_FLIP, flip
    assert unlit_flip > WORLD_LIT_FLIP, unlit_flip


def sky_map(height=32, width=64, upside_down=False):
    """(H, W, 4) a sky, row 0 = top: warm white above the horizon, bluer towards +X (u = 0.5)
    and warmer towards -X, a dark ground below; its A(n) differs strongly between up, down
    and the sides."""
    v = 1.0 - (np.arange(height) + 0.5) / height                # Blender's v, 1 at the top row
    u = (np.arange(width) + 0.5) / width
    px = np.zeros((height, width, 4), np.float32)
    px[..., 3] = 1.0
    px[v > 0.5, :, :3] = (1.0, 0.9, 0.7)
    px[v <= 0.5, :, :3] = (0.05, 0.04, 0.03)
    towards_x = np.cos((u - 0.5) * 2.0 * np.pi)                 # 1 at +X, -1 at -X
    px[v > 0.5, :, 2] += 0.5 * towards_x[None, :]
    px[v > 0.5, :, 0] -= 0.3 * towards_x[None, :]
    return px[::-1].copy() if upside_down else px


# Measured at 128², default preset, 256-spp reference: 0.0132 (before the texels' exact solid
# angles 0.0145, 0.0109 against 1024 spp, whose own noise, a second seed, is 0.0087); the
# sky's A(n) by its mean alone (tools/mutate.py's "ambient by its mean") 0.296, the sky
# upside down in our render 0.877.
SKY_FLIP = 0.025


def test_an_environment_map_lights_by_the_normal(bpy_empty, tmp_path):
    """No lamp, a sky map (Lighting Automatic): box tops lit by the bright sky, their sides by
    the horizon and the blue glow, the floor's diffuse part by the sky, as the ground truth's
    cosine-weighted samples of the same map give them. Negative control: the map upside
    down in our render (the ground lighting the tops)."""
    import bpy
    import oracle_helpers as oh
    image = oh.image_from_array("Sky", sky_map(), float_buffer=True)
    scene, ref = _world_lit_demo(tmp_path / "sky", lambda s: oh.envmap_world(image))
    flip, stats = _flip_against(ref)
    assert stats["lighting"]["lights"] == []
    oh.set_image_pixels(image, sky_map(upside_down=True))
    bpy.context.view_layer.update()
    flipped_flip, _ = _flip_against(ref)
    print(f"sky FLIP {flip:.4f}, upside down {flipped_flip:.4f}")
    assert flip < SKY_FLIP, flip
    assert flipped_flip > SKY_FLIP, flipped_flip


# Measured at 128², default preset, 256-spp reference: 0.0100 (the lit_floor scene, its bulb
# hidden, with a 20° sun and a 0.3 m spot; against 1024 spp with the bulb, the sun alone
# 0.0091, the spot alone 0.0046, neither 0.0042: the sun's four directions show as steps on
# the pillar's and the ball's terminators); the sizes ignored in our render 0.0193; each spot
# sample with its own cone (tools/mutate.py) rings at the cone's edge.
SOFT_FLIP = 0.013


def test_soft_shadows_match_their_ground_truth(addon, tmp_path):
    """The dielectric lit scene with a sun 20° wide and a spot of 0.3 m radius: our 2 × 2
    samples of each (core/lights.light_samples) against the ground truth's random point of
    each light per sample. Negative control: the sizes ignored in our render (hard
    shadows) against the same reference."""
    import math
    import bpy
    import bench_scenes
    bench_scenes.build("lit_floor", (128, 128))
    bpy.data.lights["Sun"].angle = math.radians(20.0)
    bpy.data.lights["Spot"].shadow_soft_size = 0.3
    bpy.data.objects["Bulb"].hide_render = True     # both soft lights' samples fit the slots
    bpy.context.view_layer.update()
    ref = _ground_truth(tmp_path / "soft")
    flip, stats = _flip_against(ref)
    assert sorted(stats["lighting"]["lights"]) == ["Spot", "Sun"]
    bpy.data.lights["Sun"].angle = 0.0
    bpy.data.lights["Spot"].shadow_soft_size = 0.0
    bpy.context.view_layer.update()
    hard_flip, _ = _flip_against(ref)
    print(f"soft FLIP {flip:.4f}, hard {hard_flip:.4f}")
    assert flip < SOFT_FLIP, flip
    assert hard_flip > SOFT_FLIP, hard_flip


# Measured at 160², default preset, 256-spp reference: 0.0035; shadows off 0.020.
LIT_DEMO_FLIP = 0.01


def test_lit_demo_matches_its_ground_truth(bpy_empty, tmp_path):
    """The demo lit (`tools/cli.py demo --lit`): a low soft sun, a sky, a part-diffuse floor,
    against its ground truth. Negative control: shadows off."""
    import bpy
    from glossy_planes.operators.demo_scene import build_demo_scene
    build_demo_scene((160, 160), lit=True)
    ref = _ground_truth(tmp_path / "lit_demo")
    flip, stats = _flip_against(ref)
    assert stats["lighting"]["lights"] == ["Sun"]
    bpy.context.scene.glossy_planes.use_shadows = False
    flat_flip, _ = _flip_against(ref)
    print(f"lit demo FLIP {flip:.4f}, shadows off {flat_flip:.4f}")
    assert flip < LIT_DEMO_FLIP, flip
    assert flat_flip > LIT_DEMO_FLIP, flat_flip


def test_a_smooth_spheres_terminator_follows_its_facets(bpy_empty, tmp_path):
    """A smooth-shaded 12 × 6 sphere lit from its side by a sun, no world: near the
    terminator its shading normals face the sun where its facets do not, and the ground
    truth's shadow ray from such a facet runs into the sphere (dark, in steps). The shadow map
    cannot see that (its lookup is offset along the normal), so the light is dropped where the
    face's own normal turns from it. Measured at 96², 64 spp: mean error on the sphere 0.0048;
    0.0072 lit by the shading normal alone."""
    import bpy
    from blender_helpers import render_masked
    from glossy_planes.operators.scene_builders import camera, constant_world, finish, principled_material
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_uv_sphere_add(segments=12, ring_count=6, radius=1.0, location=(0, 0, 0))
    bpy.ops.object.shade_smooth()
    ball = bpy.context.active_object
    ball.data.materials.append(principled_material("Ball", (0.8, 0.8, 0.8)))
    ball.glossy_planes.role = "TARGET"
    bpy.ops.mesh.primitive_plane_add(size=0.5, location=(0, 0, -3))      # a reflector out of view
    card = bpy.context.active_object
    card.data.materials.append(principled_material("Card", (0.9, 0.9, 0.9), 0.2, 1.0))
    card.glossy_planes.role = "REFLECTOR"
    sun = bpy.data.lights.new("Sun", "SUN")
    sun.energy, sun.angle = 3.0, 0.0
    lamp = bpy.data.objects.new("Sun", sun)
    scene.collection.objects.link(lamp)
    lamp.rotation_euler = (0.0, math.radians(80), 0.3)
    camera(scene, (0, -5, 0), (0, 0, 0), 50.0)
    constant_world(scene, (0.0, 0.0, 0.0))
    finish(scene, (96, 96))
    img, _ = render_masked()
    ref = _ground_truth(tmp_path / "gt", spp=64)
    sphere = (ref.max(axis=2) > 0) | (img.max(axis=2) > 0)
    err = float(np.abs(img - ref).mean(axis=2)[sphere].mean())
    print("terminator: mean error on the sphere", err)
    assert err < 0.006, err



def test_a_cut_lit_box_shows_no_light_from_inside(bpy_empty, tmp_path):
    """A box and a post on a metal floor, the sun behind them: the faces the floor mirrors are
    in their own shade, the faces behind lit. A slab cutting a target shows the inside of
    those lit faces where a ray's lookup at the slab's middle misses the front face; lit as
    their outside they drew bright streaks through the reflection, lit as the side the slab's
    view sees they shade as the front faces do. Measured at 192², 256 spp: FLIP 0.0047; 0.0060
    lit as the outside."""
    import bpy
    from blender_helpers import render_masked
    from glossy_planes.core import metrics
    from glossy_planes.operators.scene_builders import (camera, constant_world, finish,
                                                        principled_material, target_box)
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_plane_add(size=8, location=(0, 1, 0))
    floor = bpy.context.active_object
    floor.data.materials.append(principled_material("Floor", (0.85, 0.85, 0.85), 0.2, 1.0))
    floor.glossy_planes.role = "REFLECTOR"
    target_box("Crate", (-0.6, 0.8, 0.5), (1.0, 1.0, 1.0), (0.8, 0.5, 0.2), rotation_z=0.3)
    bpy.ops.mesh.primitive_cylinder_add(vertices=32, radius=0.25, depth=1.6, location=(0.4, 1.6, 0.8))
    post = bpy.context.active_object
    post.data.materials.append(principled_material("Post", (0.3, 0.5, 0.85)))
    post.glossy_planes.role = "TARGET"
    sun = bpy.data.lights.new("Sun", "SUN")
    sun.energy, sun.angle = 3.5, 0.0
    lamp = bpy.data.objects.new("Sun", sun)
    scene.collection.objects.link(lamp)
    lamp.rotation_euler = (0.9, 0.2, 2.3)
    camera(scene, (1.6, -3.4, 1.8), (0, 1, 0.4), 35.0)
    constant_world(scene, (0.1, 0.12, 0.16))
    finish(scene, (192, 192))
    img, _ = render_masked()
    flip = metrics.flip(img, _ground_truth(tmp_path / "gt", spp=256))[0]
    print("cut lit box: FLIP", flip)
    assert flip < 0.0053, flip


def test_a_convex_mirror_draws_from_its_rays_apex(bpy_empty, tmp_path, monkeypatch):
    """A mirror ball on a ground, a box and a post beside it: the ball's rays towards each
    pass near one point inside it (the eye's virtual image), and slabs drawn in perspective
    from there (planning.ray_apex) put their reflections' edges where Mitsuba has them. Drawn
    along R̄ (no apex) the same render is further from the reference."""
    import bpy
    from glossy_planes.core import planning
    from agreement_scenes import mirror_ball_scene
    mirror_ball_scene(bpy, 160)
    ref = _ground_truth(tmp_path)
    flip, stats = _flip_against(ref)
    views = {t["name"]: t["slab_view"] for t in stats["targets"] if not t["skipped"]}
    assert views["Box"] == views["Post"] == "mirrored eye", views
    monkeypatch.setattr(planning.plan, "ray_apex", lambda *a: (None, math.inf))
    along, stats = _flip_against(ref)
    assert {t["slab_view"] for t in stats["targets"] if not t["skipped"]} == {"along R̄"}
    print("mirror ball FLIP from the apex", flip, "along R̄", along)
    assert flip < 0.9 * along, (flip, along)
