"""Cycles as an independent oracle: the same .blend rendered by Cycles (CPU, a few samples,
64×48) and by Glossy Planes must agree, on scenes where Cycles computes the README's
radiance model exactly (tests/oracle_helpers.py: Emission targets, a white roughness-0
metallic mirror, no lights). Both of our renderers read the scene through one reader, so
this is the only place where a shared misreading of Blender (camera, transforms, images,
visibility, material slots, the environment's orientation) can show.

Bounds. Interiors of flat emitters agree to float precision (measured < 1e-3). What differs
is the sampling of edges: Cycles averages 64 jittered samples per pixel (box filter), we
average 4×4 regular ones for the direct view and take one per pixel for reflections, so a
silhouette pixel may differ by a good part of the contrast across it. Every comparison
therefore bounds (a) the mean absolute difference and (b) the share of pixels whose largest
channel difference is above 0.2, with the value measured here and the bound in each test.
Each test also runs the same comparison on broken variants of our side (negative controls):
the bounds must be tight enough to catch them.
"""
import math

import numpy as np
import pytest

import oracle_helpers as oh
from oracle_helpers import Agreement


@pytest.fixture
def empty(bpy_empty):
    return bpy_empty


def assert_agree(ours, ref, mean, frac, mask=None, what=""):
    a = Agreement(ours, ref, mask)
    print(f"agree  {what}: {a}")           # the measured values, with pytest -s
    assert a.within(mean, frac), f"{what}: {a}, bounds mean {mean}, share {frac}"
    return a


def assert_agree_everywhere(ours, ref, mean, frac, mask):
    """The same bounds on all pixels and on the mirror's pixels alone."""
    assert_agree(ours, ref, mean, frac, what="all pixels")
    assert_agree(ours, ref, mean, frac, mask, what="mirror pixels")


def assert_caught(ours, ref, mean, frac, mask=None, what=""):
    a = Agreement(ours, ref, mask)
    print(f"caught {what}: {a}")
    assert not a.within(mean, frac), f"negative control '{what}' passed the check: {a}"
    return a


# --------------------------------------------------------------------- camera, targets
def cubes_scene(size=(64, 48), fit="AUTO"):
    """Two emissive boxes floating over a mirror floor, the red one in front of the blue
    one in the reflection (their depth order matters there)."""
    oh.floor_mirror()
    red = oh.box("Red", (0.0, 0.3, 0.8), (0.8, 0.8, 1.0), (0.9, 0.1, 0.05))
    blue = oh.box("Blue", (0.3, 1.6, 1.2), (1.3, 0.8, 1.8), (0.1, 0.2, 0.9))
    oh.constant_world()
    cam = oh.camera((0.8, -5.0, 2.4), (0.3, 0.8, -0.1), size=size, sensor_fit=fit)
    return cam, red, blue


# Measured (64×48 and 48×64; AUTO, VERTICAL, HORIZONTAL; with lens shift): mean 0.004-0.009
# and share 0.001-0.007 on all pixels, mean 0.006-0.012 and share 0.002-0.010 on the
# mirror's (its reflections are one lookup per pixel, not antialiased). Bounds 0.015 and 0.015: 1.5 and
# 1.9 times the worst. The negative controls measure: one-pixel shift mean 0.022-0.034,
# share 0.039-0.065; reflection missing 0.052 / 0.063.
CUBES_MEAN, CUBES_FRAC = 0.015, 0.015


@pytest.mark.parametrize("size,fit", [((64, 48), "AUTO"), ((48, 64), "AUTO"),
                                      ((64, 48), "VERTICAL"), ((48, 64), "HORIZONTAL")])
def test_camera_aspect_and_sensor_fit(empty, size, fit):
    cam, _, _ = cubes_scene(size, fit)
    cam.data.sensor_height = 20.0           # differs from the width: a wrong axis shows
    empty.context.view_layer.update()
    ref = oh.cycles()
    ours, mask = oh.ours()
    assert ours.shape == ref.shape == (size[1], size[0], 3)
    assert mask.mean() > 0.3                 # the mirror fills a good part of the frame
    assert_agree_everywhere(ours, ref, CUBES_MEAN, CUBES_FRAC, mask)
    # negative control: the same render one pixel to the side
    assert_caught(np.roll(ours, 1, axis=1), ref, CUBES_MEAN, CUBES_FRAC, what="shifted one pixel")


@pytest.mark.parametrize("size,fit", [((64, 48), "AUTO"), ((48, 64), "VERTICAL")])
def test_camera_lens_shift(empty, size, fit):
    """Lens shift (in units of the fitted side): the frame moves off the camera's axis, the
    reflections with it. Negative control: the same camera with its shift ignored."""
    cam, _, _ = cubes_scene(size, fit)
    cam.data.shift_x, cam.data.shift_y = 0.12, -0.08
    empty.context.view_layer.update()
    ref = oh.cycles()
    ours, mask = oh.ours()
    assert mask.mean() > 0.2
    assert_agree_everywhere(ours, ref, CUBES_MEAN, CUBES_FRAC, mask)
    cam.data.shift_x, cam.data.shift_y = 0.0, 0.0
    empty.context.view_layer.update()
    unshifted, _ = oh.ours()
    assert_caught(unshifted, ref, CUBES_MEAN, CUBES_FRAC, what="lens shift ignored")


@pytest.mark.parametrize("size,fit,shift", [((64, 48), "AUTO", (0.0, 0.0)),
                                            ((48, 64), "VERTICAL", (0.1, -0.06))])
def test_orthographic_camera(empty, size, fit, shift):
    """An orthographic camera (Orthographic Scale on the fitted side, lens shift a shift of
    the frame): parallel view rays, the reflections planned with them. Negative controls:
    the scale read 5 % off, and the same framing by a perspective camera."""
    cam, _, _ = cubes_scene(size, fit)
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 4.2
    cam.data.shift_x, cam.data.shift_y = shift
    empty.context.view_layer.update()
    ref = oh.cycles()
    ours, mask = oh.ours()
    assert mask.mean() > 0.2
    assert_agree_everywhere(ours, ref, CUBES_MEAN, CUBES_FRAC, mask)
    cam.data.ortho_scale = 4.2 * 1.05
    empty.context.view_layer.update()
    scaled, _ = oh.ours()
    assert_caught(scaled, ref, CUBES_MEAN, CUBES_FRAC, what="scale 5 % off")
    cam.data.ortho_scale = 4.2
    cam.data.type = "PERSP"
    empty.context.view_layer.update()
    persp, _ = oh.ours()
    assert_caught(persp, ref, CUBES_MEAN, CUBES_FRAC, what="perspective")


# Measured at 48×48 (PERSP AUTO, ORTHO VERTICAL): mean 0.0069 / 0.0069, share 0.003 / 0.003
# (mirror 0.0097 / 0.0092); read with square pixels 0.063 / 0.082.
@pytest.mark.parametrize("kind,fit", [("PERSP", "AUTO"), ("ORTHO", "VERTICAL")])
def test_non_square_pixels(empty, kind, fit):
    """Pixel Aspect 1.5 : 1 (a pixel half again as wide as high, as anamorphic footage has):
    the frame is 1.5 times as wide as its pixel count says. Negative control: the same
    camera read with square pixels."""
    cam, _, _ = cubes_scene((48, 48), fit)
    cam.data.type = kind
    cam.data.ortho_scale = 4.2
    r = empty.context.scene.render
    r.pixel_aspect_x, r.pixel_aspect_y = 3.0, 2.0
    empty.context.view_layer.update()
    ref = oh.cycles()
    ours, mask = oh.ours()
    assert mask.mean() > 0.2
    assert_agree_everywhere(ours, ref, CUBES_MEAN, CUBES_FRAC, mask)
    r.pixel_aspect_x, r.pixel_aspect_y = 1.0, 1.0
    empty.context.view_layer.update()
    square, _ = oh.ours()
    assert_caught(square, ref, CUBES_MEAN, CUBES_FRAC, what="square pixels")


@pytest.mark.parametrize("mode", ["FUSED", "MULTIPASS"])
def test_reflection_and_depth_order(empty, mode):
    """Overlapping targets in a near mirror, in both modes. Negative controls on the mirror
    pixels: a target missing from the reflection, and the far target over the near one."""
    cubes_scene()
    empty.context.scene.glossy_planes.mode = mode
    empty.context.view_layer.update()
    ref = oh.cycles()
    ours, mask = oh.ours()
    assert_agree(ours, ref, CUBES_MEAN, CUBES_FRAC, mask, what="mirror pixels")
    red = empty.data.objects["Red"]
    red.glossy_planes.role = "NONE"          # drawn, but no longer reflected
    empty.context.view_layer.update()
    missing, _ = oh.ours()
    assert_caught(missing, ref, CUBES_MEAN, CUBES_FRAC, mask, what="reflection missing")
    # Depth order: where the red box's reflection covers the blue one's, Cycles shows red.
    # With red out of the reflection, blue shows there instead: that area, big enough to
    # fail the bounds by itself, is what a reversed depth order would paint blue.
    over_blue = mask & (ours[..., 0] > 0.5) & (missing[..., 2] > 0.5)
    assert over_blue.sum() > 2 * CUBES_FRAC * mask.sum(), over_blue.sum() / mask.sum()
    # measured: 3.6 % of the mirror's pixels, against a share bound of 1.5 %
    print("red over blue in the mirror", over_blue.sum() / mask.sum())


# ---------------------------------------------------------------- parents, negative scale
def test_parenting_and_negative_scale(empty):
    """A textured card under a rotated, mirrored (scale x = -1) parent, and a mirror floor
    under a parent with scale y = -1: Blender's matrix_world and winding in both."""
    import bpy
    floor = oh.floor_mirror()
    floor_parent = bpy.data.objects.new("FloorParent", None)
    bpy.context.scene.collection.objects.link(floor_parent)
    floor_parent.scale = (1.0, -1.0, 1.0)
    floor.parent = floor_parent
    img = oh.image_from_array("Arrow", _asymmetric_pattern(8, 6), float_buffer=True)
    card = oh.card("Card", (0.0, 0.0, 0.0), 1.4, 1.0, oh.emission_material("Card", image=img))
    parent = bpy.data.objects.new("Parent", None)
    bpy.context.scene.collection.objects.link(parent)
    parent.location = (0.2, 0.8, 1.1)
    parent.rotation_euler = (0.0, 0.0, math.radians(25))
    parent.scale = (-1.0, 1.0, 1.2)
    card.parent = parent
    oh.box("Blue", (-1.3, 1.5, 0.9), (0.5, 0.5, 1.0), (0.1, 0.2, 0.9))
    oh.constant_world()
    oh.camera((0.0, -4.5, 2.2), (0.0, 0.6, 0.1))
    bpy.context.view_layer.update()
    ref = oh.cycles()
    ours, mask = oh.ours()
    # Measured: mean 0.006, share 0.000 (mirror 0.008, 0.001). Bounds: TEX_MEAN, TEX_FRAC.
    assert_agree_everywhere(ours, ref, TEX_MEAN, TEX_FRAC, mask)
    # negative control: the parent's mirroring ignored (scale +1) on our side
    parent.scale = (1.0, 1.0, 1.2)
    bpy.context.view_layer.update()
    unmirrored, _ = oh.ours()
    assert_caught(unmirrored, ref, TEX_MEAN, TEX_FRAC, what="negative scale ignored")


# -------------------------------------------------------------------------- image textures
def _ramps(w, h):
    """Smooth in every channel: Cycles filters 8-bit sRGB images before decoding them and we
    after, which differs only where neighbouring texels differ a lot."""
    yy, xx = np.mgrid[0:h, 0:w]
    px = np.ones((h, w, 4), np.float32)
    px[..., 0] = (xx + 0.5) / w
    px[..., 1] = 1 - (yy + 0.5) / h
    px[..., 2] = 0.2 + 0.6 * (xx * yy) / ((w - 1) * (h - 1))
    return px


def _asymmetric_pattern(w, h):
    """Ramps in red (left to right) and green (top to bottom), a checker in blue."""
    px = _ramps(w, h)
    yy, xx = np.mgrid[0:h, 0:w]
    px[..., 2] = np.where((xx + yy) % 2 == 0, 0.9, 0.1)
    return px


# Measured: mean 0.011, share 0.003 on all pixels (0.012 and 0.005 on the mirror's; the
# per-slot and parenting scenes up to 0.015 and 0.003). The cards' borders differ most:
# Cycles interpolates the 8-bit image in sRGB, and the wrapped border texels (REPEAT) are
# where neighbours differ most; in the mirror our sample textures filter the images once
# more. Bounds 0.025 and 0.015. The negative controls measure: one-pixel shift mean
# 0.044-0.046 and share 0.059-0.066, a flipped image 0.049-0.072 / 0.086-0.092, sRGB decoding
# skipped 0.034 / 0.099, the parent's negative scale ignored 0.053 / 0.094, one slot's
# material everywhere 0.047-0.061 / 0.077-0.084.
TEX_MEAN, TEX_FRAC = 0.025, 0.015


def textured_cards_scene():
    oh.floor_mirror()
    byte = oh.image_from_array("Byte", _ramps(8, 6), float_buffer=False)
    flt = oh.image_from_array("Float", _asymmetric_pattern(6, 8) * [1.5, 1, 1, 1], float_buffer=True)
    oh.card("ByteCard", (-0.9, 0.5, 1.0), 1.4, 1.0, oh.emission_material("ByteCard", image=byte))
    oh.card("FloatCard", (0.9, 0.8, 1.1), 1.0, 1.4, oh.emission_material("FloatCard", image=flt))
    oh.constant_world()
    oh.camera((0.0, -4.5, 2.2), (0.0, 0.6, 0.1))
    return byte, flt


def test_image_textures_8bit_srgb_and_float(empty):
    byte, flt = textured_cards_scene()
    empty.context.view_layer.update()
    ref = oh.cycles()
    ours, mask = oh.ours()
    assert_agree_everywhere(ours, ref, TEX_MEAN, TEX_FRAC, mask)
    assert_caught(np.roll(ours, 1, axis=1), ref, TEX_MEAN, TEX_FRAC, what="shifted one pixel in x")
    assert_caught(np.roll(ours, 1, axis=0), ref, TEX_MEAN, TEX_FRAC, what="shifted one pixel in y")
    for img in (byte, flt):                   # each image upside down, on our side only
        pixels = oh.image_pixels(img)
        oh.set_image_pixels(img, pixels[::-1])
        flipped, _ = oh.ours()
        assert_caught(flipped, ref, TEX_MEAN, TEX_FRAC, what=f"{img.name} flipped")
        oh.set_image_pixels(img, pixels[:, ::-1])
        mirrored, _ = oh.ours()
        assert_caught(mirrored, ref, TEX_MEAN, TEX_FRAC, what=f"{img.name} flipped left-right")
        oh.set_image_pixels(img, pixels)
    byte.colorspace_settings.name = "Non-Color"   # read as linear: sRGB decoding skipped
    raw, _ = oh.ours()
    assert_caught(raw, ref, TEX_MEAN, TEX_FRAC, what="sRGB decoding skipped")


# ------------------------------------------------------------------------------ visibility
def test_hidden_excluded_and_disabled_collections(empty, tmp_path):
    """F12 in both engines on the render depsgraph. Left out of a render: a collection
    disabled for renders (camera icon), a child of one, a collection excluded from the view
    layer, an object disabled for renders. Rendered all the same: a collection hidden in
    the viewport (eye icon) and one disabled in viewports (monitor icon). Then the operator,
    which reads the viewport's depsgraph."""
    import bpy
    scene = bpy.context.scene
    oh.floor_mirror()
    oh.box("Visible", (-1.8, 0.5, 0.8), (0.5, 0.5, 0.8), (0.9, 0.9, 0.9))
    layer = bpy.context.view_layer
    placements = {
        "disabled": ((-1.0, 0.5, 0.8), (0.9, 0.1, 0.05)),
        "disabled_child": ((-0.3, 0.5, 0.8), (0.9, 0.6, 0.05)),
        "excluded": ((0.4, 0.5, 0.8), (0.1, 0.9, 0.1)),
        "eye_hidden": ((1.1, 0.5, 0.8), (0.1, 0.2, 0.9)),
        "viewport_disabled": ((1.8, 0.5, 0.8), (0.8, 0.1, 0.9)),
    }
    colls = {}
    for name in placements:
        colls[name] = bpy.data.collections.new(name)
    scene.collection.children.link(colls["disabled"])
    colls["disabled"].children.link(colls["disabled_child"])
    for name in ("excluded", "eye_hidden", "viewport_disabled"):
        scene.collection.children.link(colls[name])
    for name, (loc, rgb) in placements.items():
        oh.box(name.title(), loc, (0.5, 0.5, 0.8), rgb, collection=colls[name])
    off = oh.box("ObjectOff", (0.0, 1.5, 1.6), (0.5, 0.5, 0.5), (0.9, 0.5, 0.5))
    off.hide_render = True
    colls["disabled"].hide_render = True
    colls["viewport_disabled"].hide_viewport = True
    layer.layer_collection.children["excluded"].exclude = True
    layer.layer_collection.children["eye_hidden"].hide_viewport = True
    oh.constant_world()
    oh.camera((0.0, -5.0, 2.4), (0.0, 0.8, 0.0))
    layer.update()
    ref = oh.cycles()
    ours = oh.render_engine("GLOSSY_PLANES")
    # Same kind of scene as the cubes: measured mean 0.005, share 0.001.
    assert_agree(ours, ref, CUBES_MEAN, CUBES_FRAC, what="F12 in both engines")
    # what is in each image: the render-visible boxes are, the others are not
    from glossy_planes.core.camera import project_to_pixel
    cam = oh.camera_arrays()
    for name, ((x, y, z), rgb) in placements.items():
        px, py = project_to_pixel(np.array([[x, y, z]]), cam)[0].astype(int)
        shown = np.abs(ref[py, px] - rgb).max() < 0.05
        assert shown == (name in ("eye_hidden", "viewport_disabled")), (name, ref[py, px])
    # The operator (and oh.ours) reads the viewport's depsgraph, as a viewport render does.
    # Blender leaves a collection disabled in viewports (monitor icon) out of it, so the
    # operator matches Cycles with that collection disabled for renders too. Collections
    # disabled for renders are in the viewport depsgraph: our reader must drop them itself.
    viewport, _ = oh.ours()
    colls["viewport_disabled"].hide_render = True
    layer.update()
    ref_viewport = oh.cycles()
    assert_agree(viewport, ref_viewport, CUBES_MEAN, CUBES_FRAC, what="operator (viewport depsgraph)")
    assert_caught(viewport, ref, CUBES_MEAN, CUBES_FRAC, what="operator against F12")
    colls["viewport_disabled"].hide_render = False
    # negative control: a reader that ignored the collection switches
    colls["disabled"].hide_render = False
    layer.layer_collection.children["excluded"].exclude = False
    layer.update()
    leaky = oh.render_engine("GLOSSY_PLANES")
    assert_caught(leaky, ref, CUBES_MEAN, CUBES_FRAC, what="disabled and excluded rendered")


# ---------------------------------------------------------------------- material per slot
def _two_slot_card(name, center, mats):
    """A card of two quads side by side, the left in slot 0 and the right in slot 1, with
    UVs (0,0)-(1,1) on each quad."""
    c = np.asarray(center, float)
    w, h = 0.6, 0.5
    verts = [c + (-2 * w, 0, -h), c + (0, 0, -h), c + (0, 0, h), c + (-2 * w, 0, h),
             c + (0, 0, -h), c + (2 * w, 0, -h), c + (2 * w, 0, h), c + (0, 0, h)]
    uvs = [(0, 0), (1, 0), (1, 1), (0, 1)] * 2
    ob = oh.add_mesh(name, verts, [(0, 1, 2, 3), (4, 5, 6, 7)], None, uvs=uvs)
    for m in mats:
        ob.data.materials.append(m)
    ob.data.polygons[1].material_index = 1
    return ob


def test_material_per_slot(empty):
    """A box whose faces alternate between two colour slots, and a card whose two halves
    use two image slots."""
    import bpy
    oh.floor_mirror()
    box = oh.box("Slots", (1.0, 0.8, 0.9), (0.8, 0.8, 1.0), (0.9, 0.1, 0.05))
    box.data.materials.append(oh.emission_material("Green", (0.1, 0.9, 0.2)))
    # bottom, top, front (-y), back, -x, +x: the camera sees red on top, green elsewhere
    box.data.polygons.foreach_set("material_index", [0, 0, 1, 0, 0, 1])
    a = oh.image_from_array("SlotA", _ramps(8, 6), float_buffer=True)
    pattern = _asymmetric_pattern(6, 8)
    b = oh.image_from_array("SlotB", pattern[..., [2, 0, 1, 3]], float_buffer=True)
    card = _two_slot_card("ImageSlots", (-0.8, 0.5, 1.0), [oh.emission_material("SlotA", image=a),
                                                     oh.emission_material("SlotB", image=b)])
    oh.constant_world()
    oh.camera((0.0, -4.5, 2.2), (0.0, 0.6, 0.1))
    bpy.context.view_layer.update()
    ref = oh.cycles()
    ours, mask = oh.ours()
    # Measured: mean 0.010, share 0.002 (mirror 0.015, 0.003): textured card edges, as in
    # the image test.
    assert_agree_everywhere(ours, ref, TEX_MEAN, TEX_FRAC, mask)
    # negative controls: the first slot's colour, and the first slot's image, everywhere
    # (the latter is what this reader did before it split meshes by image)
    for ob in (box, card):
        slots = np.zeros(len(ob.data.polygons), np.int32)
        ob.data.polygons.foreach_get("material_index", slots)
        ob.data.polygons.foreach_set("material_index", [0] * len(slots))
        ob.data.update()
        bpy.context.view_layer.update()
        single, _ = oh.ours()
        assert_caught(single, ref, TEX_MEAN, TEX_FRAC, what=f"{ob.name}: first slot everywhere")
        ob.data.polygons.foreach_set("material_index", slots)
        ob.data.update()


# ------------------------------------------------------------------------- environment map
ENV_W, ENV_H = 64, 32


def env_scene():
    """A coded equirectangular world (red = u, green = v) over a mirror floor large enough
    that every downward ray hits it; the target is out of sight above the camera."""
    oh.floor_mirror(size=400.0)
    oh.box("Out of sight", (0.0, 0.0, 30.0), (0.5, 0.5, 0.5), (0.9, 0.1, 0.05))
    img = oh.coded_envmap(ENV_W, ENV_H)
    oh.envmap_world(img)
    cam = oh.camera((0.0, 0.0, 1.0), (1.0, 0.0, 0.9), lens=20)
    return cam, img


# Directions: along +X, +Y, -X (the seam u = 0 ≡ 1), -Y, and one oblique, each with the
# sky above the horizon and its reflection below.
ENV_AZIMUTHS = (0, 90, 180, 270, 45)
# Measured: core's formula against Cycles mean < 0.0001, our render 0.0001-0.0005, no pixel
# above 0.05 in either (the ramps are linear, so bilinear filtering is exact in both; before
# the seam wrapped, 6 % of the pixels looking along -X were). Bounds 0.003 and share 0.005
# above 0.05. The map turned by 180° measures mean 0.50, by 90° 0.49, by one texel (5.6°)
# 0.0156: red is off by 1/64 everywhere.
ENV_MEAN, ENV_FRAC, ENV_LEVEL = 0.003, 0.005, 0.05


def test_envmap_convention_matches_cycles(empty):
    """core/envmap.py's formula, our GPU lookup and Cycles agree in every direction."""
    from glossy_planes.core.envmap import envmap_uv
    cam, img = env_scene()
    for az in ENV_AZIMUTHS:
        a = math.radians(az)
        oh.aim(cam, (math.cos(a), math.sin(a), 0.85))
        empty.context.view_layer.update()
        ref = oh.cycles()
        ours, mask = oh.ours()
        assert 0.3 < mask.mean() < 0.8, az       # sky and mirror both in view
        # 1. core's formula against Cycles, pixel by pixel: the expected (u, v) of each
        #    pixel's direction, mirrored at the floor below the horizon. Pixels within two
        #    texels of the seam are left out (the red code jumps from 1 to 0 there).
        d = oh.pixel_directions(oh.camera_arrays())
        d[..., 2] = np.abs(d[..., 2])
        u, v = envmap_uv(d)
        away = (u > 2.0 / ENV_W) & (u < 1 - 2.0 / ENV_W)
        expected = np.stack([u, v], axis=-1)
        a_core = Agreement(expected, ref[..., :2], away, level=ENV_LEVEL)
        print(f"agree  core formula, azimuth {az}: {a_core}")
        assert a_core.pixels > 0.5 * away.size and a_core.mean < ENV_MEAN and a_core.frac < ENV_FRAC, (az, a_core)
        # the centre pixel: Cycles shows Blender's u, and the old (rotated) one is far off
        cu = -math.atan2(math.sin(a), math.cos(a)) / (2 * math.pi) + 0.5
        if 0.05 < cu < 0.95:
            assert abs(ref[: mask.shape[0] // 3, :, 0].mean() - cu) < 0.1, (az, cu)
        # 2. our render against Cycles, seam included
        a_ours = Agreement(ours, ref, level=ENV_LEVEL)
        print(f"agree  our render, azimuth {az}: {a_ours}")
        assert a_ours.within(ENV_MEAN, ENV_FRAC), (az, a_ours)


@pytest.mark.parametrize("texels", [ENV_W // 2, ENV_W // 4, 1])
def test_envmap_rotation_is_caught(empty, texels):
    """Negative control: our side with the map turned about Z (180°, 90°, one texel)."""
    cam, img = env_scene()
    oh.aim(cam, (0.0, 1.0, 0.85))
    empty.context.view_layer.update()
    ref = oh.cycles()
    pixels = oh.image_pixels(img)
    oh.set_image_pixels(img, np.roll(pixels, texels, axis=1))
    ours, _ = oh.ours()
    a = Agreement(ours, ref, level=ENV_LEVEL)
    print(f"caught map turned by {texels} texels: {a}")
    assert not a.within(ENV_MEAN, ENV_FRAC), a


# ---------------------------------------------------------------------------- lights and shadows
def _diffuse_material(name, rgb):
    """A Diffuse BSDF for Cycles; our reader takes the material's viewport colour, set to
    the same value."""
    import bpy
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    for n in list(nodes):
        if n.type != "OUTPUT_MATERIAL":
            nodes.remove(n)
    d = nodes.new("ShaderNodeBsdfDiffuse")
    d.inputs["Color"].default_value = (*rgb, 1.0)
    out = next(n for n in nodes if n.type == "OUTPUT_MATERIAL")
    mat.node_tree.links.new(d.outputs[0], out.inputs["Surface"])
    mat.diffuse_color = (*rgb, 1.0)
    return mat


# The lit scenes' bounds (mean, share of pixels over LIT_LEVEL), on every pixel at the level of
# a shadow's contrast, per light. Measured (96 × 72, 64 Cycles samples): sun mean 0.0038,
# share 0.027; point 0.0023 / 0.013; spot 0.0014 / 0.006. Shadows off: 0.0157 / 0.051,
# 0.0112 / 0.054, 0.0083 / 0.042; the light moved 0.059 / 0.33, 0.015 / 0.086, 0.012 / 0.083;
# unlit 0.09-0.24 / 0.38.
LIT_LEVEL = 0.05
SOFT_SUN_ANGLE, SOFT_POINT_RADIUS = 30.0, 0.5      # degrees, metres
# AREA measured at mean 0.0024, frac 0.0095 (its 2 × 2 samples, each edge blurred by its
# stratum's penumbra; 0.0025 / 0.0098 unblurred, in steps; one sample
# at its centre instead: 0.0039, 0.018; shadows off 0.011; the light moved 0.015).
LIT_BOUNDS = {"SUN": (0.006, 0.035), "POINT": (0.004, 0.025), "SPOT": (0.003, 0.016), "AREA": (0.0033, 0.015),
              "SOFT_SUN": (0.0063, 0.034), "SOFT_POINT": (0.0038, 0.016)}
# SOFT_SUN (30°) measured at mean 0.0057, frac 0.030 (its 2 × 2 sample directions, each
# shadow's edge blurred by its stratum's penumbra), its size ignored 0.0066 / 0.045, the
# penumbra search left out (the samples' steps alone) 0.0060 / 0.035;
# SOFT_POINT (0.5 m) 0.0032 / 0.012, its size ignored 0.0043 / 0.019, no search 0.0033 / 0.012.


def _lit_scene(light):
    """Over a mirror floor, a diffuse box in front of a diffuse wall, lit by one light from
    the front so that the box's shadow falls on the wall and on itself, both seen directly
    and in the mirror. SOFT_SUN and SOFT_POINT: the sun SOFT_SUN_ANGLE wide, the point light
    a sphere of SOFT_POINT_RADIUS (soft shadows). Returns the light object."""
    import bpy
    soft = light.startswith("SOFT_")
    light = light[len("SOFT_"):] if soft else light
    oh.floor_mirror()
    box = oh.box("Box", (0.0, 0.9, 0.6), (0.8, 0.8, 1.2), (1.0, 1.0, 1.0))
    box.data.materials.clear()
    box.data.materials.append(_diffuse_material("Diffuse", (0.8, 0.6, 0.3)))
    wall = oh.box("Wall", (0.0, 1.6, 1.0), (3.0, 0.2, 2.0), (1.0, 1.0, 1.0))
    wall.data.materials.clear()
    wall.data.materials.append(_diffuse_material("WallDiffuse", (0.7, 0.7, 0.75)))
    oh.constant_world((0.0, 0.0, 0.0))
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", light))
    bpy.context.scene.collection.objects.link(lamp)
    lamp.visible_glossy = False              # no highlight of the lamp itself in the mirror
    if light == "SUN":
        lamp.data.energy = 4.0
        lamp.data.angle = 0.0
        lamp.rotation_euler = (1.1, 0.0, 0.9)     # low, from the right: shadows the wall
    elif light == "AREA":
        import mathutils
        lamp.data.energy = 75.0          # as bright on its axis as the 300 W point light
        lamp.data.shape = "RECTANGLE"
        lamp.data.size, lamp.data.size_y = 1.0, 0.6      # a soft shadow on the wall
        lamp.location = (-1.2, -2.0, 2.5)
        to_box = mathutils.Vector((0.0, 0.9, 0.6)) - lamp.location
        lamp.rotation_euler = to_box.to_track_quat("-Z", "Y").to_euler()
    else:
        lamp.data.energy = 300.0
        lamp.data.shadow_soft_size = 0.0
        lamp.location = (-1.2, -2.0, 2.5)
        if light == "SPOT":
            lamp.data.spot_size = 0.9
            lamp.data.spot_blend = 0.3
            lamp.rotation_euler = (0.75, 0.0, -0.45)     # the cone's edge crosses the wall
    if soft and light == "SUN":
        lamp.data.angle = math.radians(SOFT_SUN_ANGLE)
    elif soft:
        lamp.data.shadow_soft_size = SOFT_POINT_RADIUS
    oh.camera((1.5, -4.0, 2.6), (0.0, 0.5, 0.6), size=(96, 72))
    bpy.context.view_layer.update()
    return lamp


@pytest.mark.parametrize("light", ["SUN", "POINT", "SPOT", "AREA", "SOFT_SUN", "SOFT_POINT"])
def test_lights_and_shadows_match_cycles(empty, light):
    """The lit model (on by default in a scene with a light): a diffuse box and wall lit by a
    sun, a point, a spot or an area light (its samples, core/lights.light_samples), with the
    box's shadow on the wall, seen directly and in the mirror. Negative controls: shadows off, and the light turned or moved, must fail."""
    import bpy
    lamp = _lit_scene(light)
    scene = bpy.context.scene
    assert scene.glossy_planes.lighting == "AUTO"
    ref = oh.cycles()
    ours, mask = oh.ours()
    a = Agreement(ours, ref, level=LIT_LEVEL)
    print(f"agree lit: {a}")
    assert a.within(*LIT_BOUNDS[light]), a
    assert_agree(ours, ref, CUBES_MEAN, CUBES_FRAC, mask, what="mirror pixels")
    scene.glossy_planes.use_shadows = False   # negative control: no shadows
    controls = {"shadows off": oh.ours()[0]}
    scene.glossy_planes.use_shadows = True
    if light.startswith("SOFT_"):             # negative control: the light's size ignored
        attr = "angle" if light == "SOFT_SUN" else "shadow_soft_size"
        size = getattr(lamp.data, attr)
        setattr(lamp.data, attr, 0.0)
        bpy.context.view_layer.update()
        controls["hard shadows"] = oh.ours()[0]
        setattr(lamp.data, attr, size)
    if light.endswith("SUN"):
        lamp.rotation_euler.z += 0.25            # negative control: the sun turned
    else:
        lamp.location.x += 0.5                   # negative control: the light moved
    bpy.context.view_layer.update()
    controls["light moved"] = oh.ours()[0]
    scene.glossy_planes.lighting = "UNLIT"    # negative control: the paper's unlit model
    controls["unlit"] = oh.ours()[0]
    for what, img in controls.items():
        caught = Agreement(img, ref, level=LIT_LEVEL)
        print(f"caught {what}: {caught}")
        assert not caught.within(*LIT_BOUNDS[light]), (what, caught)


# ------------------------------------------------------- instances and evaluated geometry
def _instances_scene():
    """Over a mirror floor, one of each geometry a Blender user has, all Emission, all with
    the default role (automatic targets): a collection instance (its source collection
    excluded from the view layer, as users do), a linked duplicate, hair particles that
    instance an object, geometry-nodes Instance on Points, a bevelled curve, extruded text,
    a NURBS surface and two metaballs (one body). Returns {kind: the objects of that kind}."""
    import bpy
    scene = bpy.context.scene
    oh.floor_mirror(size=12.0)
    for ob in scene.objects:
        ob.glossy_planes.role = "REFLECTOR" if ob.name == "Floor" else "AUTO"
    source = bpy.data.collections.new("Props")
    scene.collection.children.link(source)
    cube = oh.box("Cube", (0.0, 0.0, 0.0), (0.4, 0.4, 0.4), (0.9, 0.3, 0.1), role="AUTO",
                  collection=source)
    bpy.context.view_layer.layer_collection.children["Props"].exclude = True
    kinds = {}
    inst = bpy.data.objects.new("CollectionInstance", None)
    inst.instance_type = "COLLECTION"
    inst.instance_collection = source
    inst.location = (-2.2, 1.0, 0.5)
    scene.collection.objects.link(inst)
    kinds["collection instance"] = [inst]
    dup = bpy.data.objects.new("LinkedDuplicate", cube.data)
    dup.location = (-1.2, 0.2, 0.6)
    scene.collection.objects.link(dup)
    kinds["linked duplicate"] = [dup]
    emitter = oh.add_mesh("Emitter", [(-3.6, -1.4, 0.0), (-2.6, -1.4, 0.0), (-2.6, -0.4, 0.0), (-3.6, -0.4, 0.0)],
                          [(0, 1, 2, 3)], oh.emission_material("EmitterMat", (0.2, 0.2, 0.2)), role="AUTO")
    emitter.location.z = 0.3
    ps = emitter.modifiers.new("Hair", "PARTICLE_SYSTEM").particle_system
    ps.settings.type = "HAIR"
    ps.settings.count = 4
    ps.settings.hair_length = 0.2
    ps.settings.render_type = "OBJECT"
    ps.settings.instance_object = cube
    ps.settings.particle_size = 1.5
    kinds["particle instances"] = [emitter]
    points = oh.add_mesh("Points", [(2.0, 0.0, 0.8), (2.4, 1.0, 0.4)], [], role="AUTO")
    mod = points.modifiers.new("GN", "NODES")
    tree = bpy.data.node_groups.new("InstanceCubes", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    gin, gout = tree.nodes.new("NodeGroupInput"), tree.nodes.new("NodeGroupOutput")
    iop, info = tree.nodes.new("GeometryNodeInstanceOnPoints"), tree.nodes.new("GeometryNodeObjectInfo")
    info.inputs["Object"].default_value = cube
    tree.links.new(gin.outputs[0], iop.inputs["Points"])
    tree.links.new(info.outputs["Geometry"], iop.inputs["Instance"])
    tree.links.new(iop.outputs[0], gout.inputs[0])
    mod.node_group = tree
    kinds["geometry-nodes instances"] = [points]
    curve_data = bpy.data.curves.new("Ring", "CURVE")
    curve_data.dimensions = "3D"
    spline = curve_data.splines.new("POLY")
    spline.points.add(3)
    for p, co in zip(spline.points, [(-0.4, -0.4, 0), (0.4, -0.4, 0), (0.4, 0.4, 0), (-0.4, 0.4, 0)]):
        p.co = (*co, 1.0)
    spline.use_cyclic_u = True
    curve_data.bevel_depth = 0.08
    text_data = bpy.data.curves.new("Label", "FONT")
    text_data.body = "Hi"
    text_data.extrude = 0.1
    text_data.size = 0.8
    for name, data, location in (("Curve", curve_data, (0.3, -0.6, 0.7)), ("Text", text_data, (-0.6, 2.6, 0.5)),
                                 ("Surface", None, (1.8, 2.8, 0.9)), ("Meta", None, (-2.0, 3.0, 0.6))):
        if data is None or name == "Meta":
            add = bpy.ops.object.metaball_add if name == "Meta" else bpy.ops.surface.primitive_nurbs_surface_sphere_add
            add(radius=0.4, location=location)
            ob = bpy.context.active_object
            ob.name = name
        else:
            ob = bpy.data.objects.new(name, data)
            ob.location = location
            scene.collection.objects.link(ob)
        ob.rotation_euler = (math.radians(90), 0.0, 0.0) if name in ("Curve", "Text") else (0, 0, 0)
        if ob.type != "META":
            ob.data.materials.append(oh.emission_material(name + "Mat", (0.1 + 0.2 * len(kinds) % 0.8, 0.8, 0.3)))
        kinds[name.lower()] = [ob]
    meta = kinds["meta"][0].data
    el = meta.elements.new()
    el.co = (0.45, 0.0, 0.0)
    el.radius = 0.4
    meta.materials.append(oh.emission_material("BlobMat", (0.2, 0.4, 0.95)))
    oh.constant_world()
    oh.camera((0.0, -6.5, 2.6), (0.0, 1.0, 0.2), size=(96, 64))
    bpy.context.view_layer.update()
    return kinds


# Where each kind of geometry sits (the particles: over their emitter), to tell the meshes
# of one kind from the arrays.
INSTANCE_KINDS = {"collection instance": ((-2.2, 1.0, 0.5), 1), "linked duplicate": ((-1.2, 0.2, 0.6), 1),
                  "particle instances": ((-3.1, -0.9, 0.4), 5), "geometry-nodes instances": ((2.2, 0.5, 0.6), 2),
                  "curve": ((0.3, -0.6, 0.7), 1), "text": ((-0.3, 2.6, 0.8), 1),
                  "surface": ((1.8, 2.8, 0.9), 1), "meta": ((-1.8, 3.0, 0.6), 1)}


def _kind_of(mesh):
    lo, hi = mesh.bounds()
    c = (lo + hi) / 2
    return min(INSTANCE_KINDS, key=lambda k: np.linalg.norm(c - np.array(INSTANCE_KINDS[k][0])))


def test_instances_and_evaluated_geometry(empty, monkeypatch):
    """Every kind of geometry a user has, read once each, reflected and seen as Cycles
    renders them (Cycles evaluates the instances itself)."""
    import bpy
    from glossy_planes.operators import scene_reader
    _instances_scene()
    arrays = scene_reader.read_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get())
    names = [m.name for m in arrays.meshes]
    assert len(names) == len(set(names)), names
    kinds = [_kind_of(m) for m in arrays.targets]
    # each kind as many times as it has objects (the particles: four and their emitter):
    # none lost, none read twice (Blender 5
    # yields a curve, a text, a surface and a metaball twice: itself and its mesh)
    assert {k: kinds.count(k) for k in INSTANCE_KINDS} == {k: n for k, (_, n) in INSTANCE_KINDS.items()}, names
    ref = oh.cycles()
    ours, mask = oh.ours()
    assert_agree_everywhere(ours, ref, CUBES_MEAN, CUBES_FRAC, mask)
    # Negative controls, one kind at a time left out of what we draw and reflect. Measured
    # on the pixels where leaving it out changes our render (its footprint, direct and in
    # the mirror): there ours must agree with Cycles and the broken render must not.
    # Measured: ours mean 0.03-0.09, share 0.03-0.14 (small objects at 96×64 are mostly
    # silhouette); left out 0.39-0.72, share 0.70-0.96. Bounds 0.15 and 0.3.
    real = scene_reader.read_scene
    for kind in INSTANCE_KINDS:
        def without(scene, depsgraph, kind=kind):
            a = real(scene, depsgraph)
            a.meshes = [m for m in a.meshes if m.role != "TARGET" or _kind_of(m) != kind]
            return a
        monkeypatch.setattr(scene_reader, "read_scene", without)
        broken, _ = oh.ours()
        monkeypatch.setattr(scene_reader, "read_scene", real)
        footprint = np.abs(broken - ours).max(axis=-1) > 0.2
        assert footprint.sum() >= 4, (kind, int(footprint.sum()))
        mirrored = footprint & mask
        assert mirrored.sum() >= 2, (kind, "not reflected", int(mirrored.sum()))
        assert_agree(ours, ref, 0.15, 0.3, footprint, what=f"{kind}: footprint")
        assert_caught(broken, ref, 0.15, 0.3, footprint, what=f"{kind} left out")
