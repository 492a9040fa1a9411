"""The fast renderer against the Mitsuba ground truth, through the real export and the
standalone render_groundtruth.py (a subprocess without Blender)."""
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from blender_helpers import render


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


def mirror_wall_scene(bpy, size=64):
    """Camera on the y axis looking at a mirror wall at y = 4; a flat coloured card behind the
    camera at y = -1 faces the wall, parallel to it, so every sample plane is parallel to
    the card and the reflection is an exact mirror image."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    s = 3.0
    wall = _quad(bpy, "Mirror", [(-s, 4, -s), (s, 4, -s), (s, 4, s), (-s, 4, s)], (1, 1, 1), "REFLECTOR")
    wall.glossy_planes.shine = 1e6
    card = _quad(bpy, "Card", [(-0.6, -1, -0.4), (-0.6, -1, 0.5), (0.6, -1, 0.5), (0.6, -1, -0.4)],
                 (0.9, 0.4, 0.1), "TARGET")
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
    scene.render.resolution_x = scene.render.resolution_y = size
    bpy.context.view_layer.update()
    return scene, wall, card


def test_mirror_card_matches_mitsuba_subprocess(addon, tmp_path):
    import bpy
    from glossy_planes.operators import compare_run
    scene, _, _ = mirror_wall_scene(bpy)
    fast, stats = render()
    assert not stats["targets"][0]["skipped"] and stats["targets"][0]["planes"] == 1
    compare_run.export(scene, bpy.context.evaluated_depsgraph_get(), str(tmp_path / "gt"))
    out = tmp_path / "gt.exr"
    env = dict(os.environ)                     # the script finds LLVM itself
    proc = subprocess.run([sys.executable, str(tmp_path / "gt" / "render_groundtruth.py"), "--spp", "64",
                           "--out", str(out)], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "spp 64/64" in proc.stderr                # the progress line
    gt = _exr(out)
    assert gt.shape == fast[..., :3].shape
    diff = np.abs(gt - fast[..., :3])
    # Threshold: the mirror image of a flat card parallel to its single sample plane is exact
    # up to rasterisation; Mitsuba's box filter antialiases the card's edges, so differences
    # are left to edge pixels. Measured here: mean 0.0005, 0.7% of pixels above 0.02 (the
    # card's outline is ~2.5% of the 64×64 pixels); bounds: mean 0.003, 3% of pixels.
    assert diff.mean() < 0.003, diff.mean()
    assert np.mean(diff.max(axis=2) > 0.02) < 0.03
    # the card's colour (× the white tint) at the image centre in both
    c = gt.shape[0] // 2
    assert gt[c, c] == pytest.approx([0.9, 0.4, 0.1], abs=0.03)
    assert fast[c, c, :3] == pytest.approx([0.9, 0.4, 0.1], abs=0.01)


def test_demo_flip_bound(demo, tmp_path):
    """Default preset on the demo scene against a 256-spp in-process reference."""
    import bpy
    from glossy_planes.core import metrics
    from glossy_planes.operators import compare_run
    reference = compare_run.preflight()[0]
    compare_run.export(demo, bpy.context.evaluated_depsgraph_get(), str(tmp_path / "demo"))
    ref = reference.render_reference(str(tmp_path / "demo"), 256, seed=3)
    fast, _ = render()
    flip, _ = metrics.flip(fast[..., :3], ref)
    # Measured 0.0127 at 160×160 (llvmpipe, default preset, 256-spp reference): most of it is
    # the aliased silhouettes of the boxes seen directly, which Mitsuba's box filter smooths.
    # 0.02 leaves room for reference noise and rasteriser differences, and fails if a
    # reflection moves, vanishes or changes colour (that takes FLIP above 0.03).
    assert flip < 0.02, flip


def test_environment_map_agrees_with_mitsuba(addon, tmp_path):
    """An equirectangular world seen directly and in a near-mirror: both renderers must look
    up the same texel for the same direction."""
    import bpy
    from glossy_planes.core import metrics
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
