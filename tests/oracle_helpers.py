"""Scenes that Cycles and Glossy Planes render alike, and the comparison between them.

Cycles is the oracle: neither side of this project wrote it, and it reads the .blend itself,
so a misreading shared by our renderer and the Mitsuba export (transforms, materials, sRGB,
visibility, the environment's orientation) shows up here and nowhere else.

The scenes are built so that Cycles renders the radiance model (docs/design.md, Radiance model) exactly:
- targets and other meshes are pure Emission shaders (no BSDF: they reflect nothing), which
  our reader takes as their appearance;
- the reflector is a white metallic Principled BSDF at roughness 0, a perfect mirror in
  Cycles (white F0 makes the Fresnel term 1 at every angle); ours gets shine = 1e6, where
  the lobe is one ray;
- no lights, so Cycles' only light paths are camera → emitter and camera → mirror → emitter.
"""
import math
import os
import tempfile

import numpy as np

MIRROR_SHINE = 1e6
CYCLES_SAMPLES = 64     # box filter: only silhouettes and texel edges are noisy
OUR_SUPERSAMPLE = 4     # at least 4×4 samples per pixel for our direct view (17 on the lattice)
# The oracle's mirror shows the slabs' parallax unblurred; its bounds measure how the scene
# is read, and were set with planes every 4 px (the default preset's 8 is tuned on glossy
# lobes, which blur it: README, Speed).
OUR_D_PIX = 4.0


# ------------------------------------------------------------------------- scene pieces
def emission_material(name, rgb=(1.0, 1.0, 1.0), image=None, strength=1.0):
    """Emission only (the default Principled BSDF is removed, so our reader and Cycles both
    see the Emission colour), optionally an Image Texture through the active UVs."""
    import bpy
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    for n in list(nodes):
        if n.type != "OUTPUT_MATERIAL":
            nodes.remove(n)
    out = next(n for n in nodes if n.type == "OUTPUT_MATERIAL")
    em = nodes.new("ShaderNodeEmission")
    em.inputs["Color"].default_value = (*rgb, 1.0)
    em.inputs["Strength"].default_value = strength
    if image is not None:
        tex = nodes.new("ShaderNodeTexImage")
        tex.image = image
        tex.interpolation = "Linear"
        links.new(tex.outputs["Color"], em.inputs["Color"])
    links.new(em.outputs["Emission"], out.inputs["Surface"])
    return mat


def mirror_material(name="Mirror"):
    import bpy
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    bsdf.inputs["Metallic"].default_value = 1.0
    bsdf.inputs["Roughness"].default_value = 0.0
    return mat


def add_mesh(name, verts, faces, material=None, role="TARGET", uvs=None, collection=None):
    """A mesh object from vertices and faces; `uvs` per face corner in face order."""
    import bpy
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(v) for v in verts], [], [tuple(f) for f in faces])
    if uvs is not None:
        layer = me.uv_layers.new(name="UVMap")
        layer.data.foreach_set("uv", np.asarray(uvs, np.float32).ravel())
    me.update()
    ob = bpy.data.objects.new(name, me)
    (collection or bpy.context.scene.collection).objects.link(ob)
    if material is not None:
        me.materials.append(material)
    ob.glossy_planes.role = role
    return ob


def box(name, center, size, rgb, role="TARGET", collection=None):
    cx, cy, cz = center
    sx, sy, sz = (s / 2 for s in size)
    verts = [(cx + x * sx, cy + y * sy, cz + z * sz) for z in (-1, 1) for y in (-1, 1) for x in (-1, 1)]
    faces = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    return add_mesh(name, verts, faces, emission_material(name, rgb), role, collection=collection)


def card(name, center, width, height, material, role="TARGET", facing=(0.0, -1.0, 0.0), collection=None):
    """An upright rectangle facing `facing` (horizontal), UVs (0,0) bottom left to (1,1) top
    right as seen from the front."""
    f = np.asarray(facing, float)
    f /= np.linalg.norm(f)
    right = np.cross((0.0, 0.0, 1.0), f)
    right /= np.linalg.norm(right)
    c = np.asarray(center, float)
    up = np.array([0.0, 0.0, 1.0])
    w, h = width / 2, height / 2
    verts = [c - w * right - h * up, c + w * right - h * up, c + w * right + h * up, c - w * right + h * up]
    uvs = [(0, 0), (1, 0), (1, 1), (0, 1)]
    return add_mesh(name, verts, [(0, 1, 2, 3)], material, role, uvs=uvs, collection=collection)


def floor_mirror(size=8.0, z=0.0, name="Floor"):
    s = size / 2
    ob = add_mesh(name, [(-s, -s, z), (s, -s, z), (s, s, z), (-s, s, z)], [(0, 1, 2, 3)],
                  mirror_material(name), role="REFLECTOR")
    ob.glossy_planes.shine = MIRROR_SHINE
    return ob


def camera(location, look_at, lens=35.0, size=(64, 48), sensor_fit="AUTO"):
    import bpy
    from glossy_planes.operators.scene_builders import camera as make_camera
    scene = bpy.context.scene
    ob = make_camera(scene, location, look_at, lens, name="Cam", sensor_fit=sensor_fit)
    scene.render.resolution_x, scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    return ob


def aim(cam, look_at):
    import mathutils
    direction = mathutils.Vector(look_at) - cam.location
    cam.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()


def constant_world(rgb=(0.05, 0.1, 0.2)):
    import bpy
    from glossy_planes.operators.scene_builders import constant_world as make_world
    return make_world(bpy.context.scene, rgb)


def coded_envmap(width=128, height=64, name="Coded"):
    """Float equirectangular image whose red channel is u and green v at each texel centre,
    blue 0.3 (so no channel is black). Linear ramps survive bilinear filtering exactly."""
    import bpy
    yy, xx = np.mgrid[0:height, 0:width]
    px = np.ones((height, width, 4), np.float32)
    px[..., 0] = (xx + 0.5) / width
    px[..., 1] = (yy + 0.5) / height
    px[..., 2] = 0.3
    img = bpy.data.images.new(name, width, height, float_buffer=True)
    img.pixels.foreach_set(px.ravel())
    return img


def envmap_world(image):
    import bpy
    scene = bpy.context.scene
    world = constant_world()
    nt = world.node_tree
    node = nt.nodes.new("ShaderNodeTexEnvironment")
    node.image = image
    node.interpolation = "Linear"
    bg = next(n for n in nt.nodes if n.type == "BACKGROUND")
    nt.links.new(node.outputs["Color"], bg.inputs["Color"])
    scene.world = world
    return world


def image_from_array(name, rgba_top_first, float_buffer, srgb=True):
    """A packed-in-memory image from (H, W, 4) values, row 0 = top. Byte images store the
    values as they are (in their colour space, sRGB by default)."""
    import bpy
    a = np.asarray(rgba_top_first, np.float32)
    h, w = a.shape[:2]
    img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=float_buffer)
    if not float_buffer:
        img.colorspace_settings.name = "sRGB" if srgb else "Non-Color"
    img.pixels.foreach_set(np.ascontiguousarray(a[::-1]).ravel())
    img.pack()
    return img


def set_image_pixels(img, rgba_top_first):
    a = np.asarray(rgba_top_first, np.float32)
    img.pixels.foreach_set(np.ascontiguousarray(a[::-1]).ravel())
    img.update()


def image_pixels(img):
    """(H, W, 4) of a Blender image, row 0 = top."""
    w, h = img.size
    px = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(px)
    return px.reshape(h, w, 4)[::-1].copy()


# ------------------------------------------------------------------------------ renders
def _configure_cycles(scene, samples):
    import bench_scenes                  # tools/ is on sys.path (tests/conftest.py)
    bench_scenes.configure_cycles(scene, samples, bounces=2, seed=1)
    scene.cycles.use_animated_seed = False


def _prepare_output(scene):
    import bench_scenes                  # tools/ is on sys.path (tests/conftest.py)
    bench_scenes.output_settings(scene)


def render_engine(engine, samples=CYCLES_SAMPLES):
    """F12 with `engine` ('CYCLES' or 'GLOSSY_PLANES') on the render depsgraph → (H, W, 3)
    linear float, row 0 = top."""
    import bpy
    from glossy_planes.operators.pipeline import read_image
    scene = bpy.context.scene
    previous = scene.render.engine
    _prepare_output(scene)
    if engine == "CYCLES":
        _configure_cycles(scene, samples)
    else:
        scene.render.engine = engine
        scene.glossy_planes.supersample = OUR_SUPERSAMPLE
        scene.glossy_planes.d_pix = OUR_D_PIX
    try:
        bpy.ops.render.render(write_still=False)
        fd, path = tempfile.mkstemp(suffix=".exr")
        os.close(fd)
        try:
            bpy.data.images["Render Result"].save_render(path)
            return read_image(path)
        finally:
            os.remove(path)
    finally:
        scene.render.engine = previous


def cycles():
    return render_engine("CYCLES")


def ours(with_mask=True):
    """Our render of the current scene through the pipeline (viewport depsgraph, as the
    operator) → (rgb (H, W, 3), reflector mask (H, W) bool)."""
    import bpy
    import glossy_planes.operators.pipeline as pipeline
    from glossy_planes.operators import scene_reader
    scene = bpy.context.scene
    scene.glossy_planes.supersample = OUR_SUPERSAMPLE
    scene.glossy_planes.d_pix = OUR_D_PIX
    pipeline.ensure_gpu_context(scene)
    arrays = scene_reader.read_scene(scene, bpy.context.evaluated_depsgraph_get())
    rgba, _, mask = pipeline.render_arrays(arrays, pipeline.settings_for(scene), scene.glossy_planes.mode,
                                           supersample=OUR_SUPERSAMPLE, want_mask=True)
    return rgba[..., :3].copy(), mask


def camera_arrays():
    import bpy
    from glossy_planes.operators.scene_reader import read_camera
    return read_camera(bpy.context.scene)


def pixel_directions(cam):
    """(H, W, 3) unit world directions through the pixel centres of `cam` (CameraArrays)."""
    h, w = cam.height, cam.width
    t = math.tan(cam.fov_y / 2)
    ys, xs = np.mgrid[0:h, 0:w]
    x = ((xs + 0.5) / w * 2 - 1) * t * cam.aspect
    y = (1 - (ys + 0.5) / h * 2) * t
    d = np.stack([x, y, -np.ones_like(x)], axis=-1) @ np.asarray(cam.rotation).T
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


# ---------------------------------------------------------------------------- comparing
class Agreement:
    """Per-pixel difference between two renders on a set of pixels, with two bounds:
    `mean` on the mean absolute difference (all channels) and `frac` on the share of
    pixels whose largest channel difference exceeds `level`."""

    def __init__(self, a, b, mask=None, level=0.2):
        d = np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64)).max(axis=-1)
        if mask is None:
            mask = np.ones(d.shape, bool)
        self.pixels = int(mask.sum())
        self.level = level
        self.mean = float(d[mask].mean()) if self.pixels else 0.0
        self.frac = float((d[mask] > level).mean()) if self.pixels else 0.0

    def within(self, mean, frac):
        return self.pixels > 0 and self.mean < mean and self.frac < frac

    def __repr__(self):
        return f"Agreement(pixels={self.pixels}, mean={self.mean:.4f}, frac>{self.level}={self.frac:.4f})"
