"""Scenes for tools/bench.py, built by code, and their conversion for Cycles and EEVEE.

    build("demo" | "sphere" | "floor_low" | "room" | "room_mesh" | "lit" | "lit_floor" | "lit_area"
          | "colonnade", resolution) → bpy scene
    build_triangle_scaling(subdivisions, resolution)     → demo scene, red box → ico-sphere
    use_cycles(scene, samples) / use_eevee(scene, raytracing)

The Cycles/EEVEE conversion edits only the materials of these code-built scenes: targets
become Emission shaders (their base colour, strength 1), each reflector a metallic
Principled BSDF with roughness mapped from its shine (see ROUGHNESS_MAPPING).
"""
from __future__ import annotations

import math

import bpy

SCENES = ("demo", "sphere", "floor_low", "room", "room_mesh", "lit", "lit_floor")
# Scenes with lights (the lit model): Cycles and EEVEE, whose targets the bench turns into
# Emission, are not compared on them.
LIT_SCENES = ("lit", "lit_floor")

ROUGHNESS_MAPPING = ("Blender roughness r = sqrt(alpha), alpha = beckmann_alpha_from_shine(shine) "
                     "= sqrt(2 / (4*shine + 2)) (the README's Beckmann match; Blender's alpha = r^2); "
                     "Principled BSDF, metallic 1, base colour = tint, distribution GGX")


# ------------------------------------------------------------------ helpers

def _material(name, rgb, roughness=0.5, metallic=0.0):
    # the add-on is loaded before any scene is built
    from glossy_planes.operators.scene_builders import principled_material
    return principled_material(name, rgb, roughness, metallic)


def _target(ob, name, rgb):
    ob.name = name
    ob.data.materials.append(_material(name, rgb))
    ob.glossy_planes.role = "TARGET"
    return ob


def _box(name, location, size, rgb, rotation_z=0.0):
    from glossy_planes.operators.scene_builders import target_box
    return target_box(name, location, size, rgb, rotation_z)


def _cylinder(name, location, radius, depth, rgb):
    bpy.ops.mesh.primitive_cylinder_add(vertices=32, radius=radius, depth=depth, location=location)
    return _target(bpy.context.active_object, name, rgb)


def camera(scene, location, look_at, lens=35.0):
    """A perspective camera at `location` looking at `look_at`, made the scene's camera."""
    from glossy_planes.operators.scene_builders import camera as make_camera
    return make_camera(scene, location, look_at, lens)


def _world(scene, rgb=(0.05, 0.06, 0.08)):
    from glossy_planes.operators.scene_builders import constant_world
    constant_world(scene, rgb)


def _finish(scene, resolution):
    """The render size, and a scene without lamps set to the paper's unlit model (targets
    show their Base Color; Automatic lighting would light them by the dim world alone)."""
    from glossy_planes.operators.scene_builders import finish
    if not any(ob.type == "LIGHT" for ob in scene.objects):
        scene.glossy_planes.lighting = "UNLIT"
    return finish(scene, resolution)


def _grid_floor(subdivisions, size, location, shine, rgb=(0.9, 0.9, 0.9), metallic=1.0):
    """A square grid, the reflector "Floor", with a Principled material."""
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=subdivisions, y_subdivisions=subdivisions,
                                    size=size, location=location)
    floor = bpy.context.active_object
    floor.name = "Floor"
    floor.data.materials.append(_material("Floor", rgb, roughness=0.2, metallic=metallic))
    floor.glossy_planes.role = "REFLECTOR"
    floor.glossy_planes.shine = shine
    return floor


def _fresh():
    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy.context.scene


# ------------------------------------------------------------------ scenes

def build_demo(resolution):
    _fresh()
    from glossy_planes.operators.demo_scene import build_demo_scene
    return build_demo_scene(tuple(resolution))


def build_sphere(resolution, shine=300.0):
    """A smooth UV sphere (the reflector) with a box close to it, between the sphere and the
    camera, off to the side: its reflection covers a good part of the sphere."""
    scene = _fresh()
    bpy.ops.mesh.primitive_uv_sphere_add(segments=96, ring_count=48, radius=1.0, location=(0, 0, 0))
    sph = bpy.context.active_object
    sph.name = "Sphere"
    bpy.ops.object.shade_smooth()
    sph.data.materials.append(_material("Sphere", (0.9, 0.9, 0.9), roughness=0.2, metallic=1.0))
    sph.glossy_planes.role = "REFLECTOR"
    sph.glossy_planes.shine = shine
    _box("OrangeBox", (1.55, -0.35, 0.0), (0.4, 1.3, 1.3), (0.95, 0.45, 0.05), rotation_z=-0.35)
    camera(scene, (-0.3, -4.8, 0.7), (0.55, 0.0, 0.0), lens=42.0)
    _world(scene)
    return _finish(scene, resolution)


def build_floor_low(resolution, shine=400.0):
    """A glossy floor seen at a low angle (camera 0.45 m high, looking 4° down) with four
    targets at 2.5 to 9 m."""
    scene = _fresh()
    _grid_floor(48, 24.0, (0, 7.0, 0), shine)
    _box("RedBox", (-0.9, 2.5, 0.35), (0.6, 0.6, 0.7), (0.85, 0.1, 0.08), rotation_z=0.3)
    _cylinder("GreenPillar", (0.7, 4.2, 0.8), 0.35, 1.6, (0.1, 0.75, 0.2))
    _box("BlueBox", (-0.3, 6.5, 1.0), (1.2, 0.8, 2.0), (0.1, 0.25, 0.9), rotation_z=-0.4)
    _box("YellowBox", (1.8, 9.0, 0.6), (1.0, 1.0, 1.2), (0.9, 0.8, 0.1), rotation_z=0.2)
    camera(scene, (0.0, -1.5, 0.45), (0.0, 6.0, -0.08), lens=35.0)
    _world(scene)
    return _finish(scene, resolution)


def _light(scene, name, kind, energy, location=(0.0, 0.0, 0.0), rotation=(0.0, 0.0, 0.0)):
    lamp = bpy.data.objects.new(name, bpy.data.lights.new(name, kind))
    scene.collection.objects.link(lamp)
    lamp.data.energy = energy
    lamp.location, lamp.rotation_euler = location, rotation
    if kind == "SUN":
        lamp.data.angle = 0.0
    else:
        lamp.data.shadow_soft_size = 0.0       # the lit model's lights are points
    return lamp


def build_lit(resolution, shine=300.0, metallic=1.0, area=False):
    """Lit like a user's scene: a metal floor with a box, a pillar and a sphere, a low sun
    whose shadows fall from each target onto the next, a spot light on the pillar, and a bulb
    behind them whose highlight the floor shows (cut by the pillar's shadow); the world a dim
    sky (the ambient). With `metallic` 0 the floor is a grey dielectric: its
    diffuse part shows the light and the targets' shadows, its Fresnel-weighted lobe the
    reflections. With `area` an area light stands where the spot was."""
    scene = _fresh()
    _grid_floor(16, 10.0, (0, 1.5, 0), shine, (0.9, 0.9, 0.9) if metallic >= 1.0 else (0.45, 0.45, 0.5),
                metallic)
    _box("RedBox", (-0.9, 0.6, 0.4), (0.8, 0.8, 0.8), (0.8, 0.15, 0.1), rotation_z=0.4)
    _cylinder("GreenPillar", (0.1, 1.4, 0.7), 0.3, 1.4, (0.2, 0.7, 0.25))
    bpy.ops.mesh.primitive_uv_sphere_add(segments=48, ring_count=24, radius=0.45, location=(1.1, 2.1, 0.45))
    bpy.ops.object.shade_smooth()
    _target(bpy.context.active_object, "WhiteBall", (0.8, 0.8, 0.8))
    _light(scene, "Sun", "SUN", 3.0, rotation=(1.15, 0.0, -1.0))
    if area:           # the spot's place: a 1.2 × 0.6 m panel, its soft shadows on the floor
        _light(scene, "Panel", "AREA", 400.0, (2.2, -1.2, 2.6), (0.9, 0.0, 0.95))
        panel = bpy.data.lights["Panel"]
        panel.shape, panel.size, panel.size_y = "RECTANGLE", 1.2, 0.6
    else:
        _light(scene, "Spot", "SPOT", 400.0, (2.2, -1.2, 2.6), (0.9, 0.0, 0.95))
        bpy.data.lights["Spot"].spot_size = 0.8
        bpy.data.lights["Spot"].spot_blend = 0.3
    _light(scene, "Bulb", "POINT", 100.0, (0.6, 3.5, 1.6))
    camera(scene, (0.6, -3.6, 1.5), (0.1, 1.2, 0.35), lens=35.0)
    _world(scene, (0.08, 0.1, 0.14))
    return _finish(scene, resolution)


PRIMITIVES = ("cube", "sphere", "cylinder", "cone")


def _primitive(kind, location, r):
    """A small cube, sphere, cylinder or cone of half-size r, standing at `location`."""
    x, y, z = location
    if kind == "cube":
        bpy.ops.mesh.primitive_cube_add(size=2 * r, location=(x, y, z + r))
    elif kind == "sphere":
        bpy.ops.mesh.primitive_uv_sphere_add(radius=r, location=(x, y, z + r), segments=16, ring_count=8)
    elif kind == "cylinder":
        bpy.ops.mesh.primitive_cylinder_add(radius=r, depth=2 * r, location=(x, y, z + r), vertices=16)
    else:
        bpy.ops.mesh.primitive_cone_add(radius1=r, depth=2 * r, location=(x, y, z + r), vertices=16)
    return bpy.context.active_object


def _colour(i):
    """A fixed, well-spread colour per index (golden-ratio hues)."""
    import colorsys
    return colorsys.hsv_to_rgb((i * 0.618034) % 1.0, 0.75, 0.9)


def _glossy_plane(name, size, location, rgb, shine, rotation=(0.0, 0.0, 0.0)):
    """A metallic plane as a reflector with the given shine and tint."""
    bpy.ops.mesh.primitive_plane_add(size=size, location=location, rotation=rotation)
    ob = bpy.context.active_object
    ob.name = name
    ob.data.materials.append(_material(name, rgb, roughness=0.2, metallic=1.0))
    ob.glossy_planes.role = "REFLECTOR"
    ob.glossy_planes.shine = shine
    return ob


def build_floor_objects(count, resolution=(256, 256), shine=300.0):
    """A glossy 8 m floor with `count` small objects (cubes, spheres, cylinders, cones) on a
    grid over its middle 4 m, each with its own colour, all left at the default role
    (automatic targets): the issue-11 bench of cost against object count."""
    scene = _fresh()
    _glossy_plane("Floor", 8.0, (0, 0, 0), (0.9, 0.9, 0.9), shine)
    side = math.ceil(math.sqrt(count))
    step = 4.0 / side
    for i in range(count):
        x, y = (i % side - (side - 1) / 2) * step, (i // side - (side - 1) / 2) * step
        ob = _primitive(PRIMITIVES[i % 4], (x, y, 0.0), 0.3 * step)
        ob.name = f"Obj{i:03d}"
        ob.data.materials.append(_material(ob.name, _colour(i)))
    camera(scene, (0.0, -5.5, 2.2), (0.0, 0.3, 0.0), lens=35.0)
    _world(scene, (0.25, 0.3, 0.35))
    return _finish(scene, resolution)


def _image(name, rgba_top_first):
    import numpy as np
    a = np.asarray(rgba_top_first, np.float32)
    img = bpy.data.images.new(name, a.shape[1], a.shape[0], alpha=True, float_buffer=True)
    img.pixels.foreach_set(np.ascontiguousarray(a[::-1]).ravel())
    img.pack()
    return img


def _image_material(name, image):
    mat = _material(name, (1.0, 1.0, 1.0))
    nodes = mat.node_tree.nodes
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = image
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    mat.node_tree.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def build_room(resolution=(128, 128)):
    """About twenty objects in front of two reflectors with different shine and tint: a warm
    glossy floor (shine 300) and a cool, rougher glossy back wall (shine 60). On the floor:
    twelve primitives at the default role, a collection of two objects instanced three
    times, and a box with three material slots (two images and a plain colour)."""
    import numpy as np
    scene = _fresh()
    _glossy_plane("Floor", 8.0, (0, 0.5, 0), (0.95, 0.85, 0.7), 300.0)
    # the plane's normal is +z, turned to -y: it faces the camera
    wall = _glossy_plane("Wall", 1.0, (0, 2.6, 1.2), (0.6, 0.75, 0.95), 60.0, (math.radians(90), 0, 0))
    wall.scale = (6.0, 2.4, 1.0)
    for i in range(12):
        x, y = -1.8 + (i % 6) * 0.72, -0.6 + (i // 6) * 1.2
        ob = _primitive(PRIMITIVES[i % 4], (x, y, 0.0), 0.18)
        ob.name = f"Obj{i:02d}"
        ob.data.materials.append(_material(ob.name, _colour(i)))
    props = bpy.data.collections.new("Props")
    scene.collection.children.link(props)
    for k, (kind, dx) in enumerate((("cube", -0.12), ("sphere", 0.14))):
        ob = _primitive(kind, (dx, 0.0, 0.0), 0.1)
        ob.name = f"Prop{k}"
        for c in ob.users_collection:
            c.objects.unlink(ob)
        props.objects.link(ob)
        ob.data.materials.append(_material(ob.name, _colour(20 + k)))
    bpy.context.view_layer.layer_collection.children["Props"].exclude = True
    for k, x in enumerate((-1.2, 0.0, 1.2)):
        inst = bpy.data.objects.new(f"PropsInstance{k}", None)
        inst.instance_type = "COLLECTION"
        inst.instance_collection = props
        inst.location = (x, 1.4, 0.0)
        inst.rotation_euler = (0.0, 0.0, 0.5 * k)
        scene.collection.objects.link(inst)
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(0.0, -1.4, 0.25))
    slots = bpy.context.active_object
    slots.name = "Slots"
    yy, xx = np.mgrid[0:4, 0:4]
    checker = np.ones((4, 4, 4), np.float32)
    checker[..., :3] = np.where(((xx + yy) % 2 == 0)[..., None], [0.9, 0.2, 0.1], [0.1, 0.2, 0.9])
    ramp = np.ones((2, 8, 4), np.float32)
    ramp[..., 0], ramp[..., 1], ramp[..., 2] = xx[:2, :1] * 0 + np.linspace(0.1, 0.9, 8), 0.8, 0.2
    for mat in (_image_material("SlotChecker", _image("Checker", checker)),
                _image_material("SlotRamp", _image("Ramp", ramp)), _material("SlotPlain", (0.9, 0.9, 0.2))):
        slots.data.materials.append(mat)
    # faces: -x, +y, +x, -y, -z, +z of Blender's cube; the camera sees -y, +z and +x
    slots.data.polygons.foreach_set("material_index", [0, 1, 2, 0, 2, 1])
    camera(scene, (0.9, -4.6, 1.7), (0.0, 0.8, 0.35), lens=32.0)
    _world(scene, (0.2, 0.22, 0.25))
    return _finish(scene, resolution)


#: The box room: (name, centre, size, colour) of its walls and ceiling, a 4 m × 4 m floor,
#: 2.6 m high, the camera inside near the front wall.
BOX_ROOM_SHELL = (("WallLeft", (-2.0, 0.0, 1.3), (0.02, 4.0, 2.6), (0.8, 0.1, 0.08)),
                  ("WallRight", (2.0, 0.0, 1.3), (0.02, 4.0, 2.6), (0.1, 0.7, 0.15)),
                  ("WallBack", (0.0, 2.0, 1.3), (4.0, 0.02, 2.6), (0.75, 0.75, 0.7)),
                  ("WallFront", (0.0, -2.0, 1.3), (4.0, 0.02, 2.6), (0.2, 0.3, 0.8)),
                  ("Ceiling", (0.0, 0.0, 2.6), (4.0, 4.0, 0.02), (0.9, 0.85, 0.6)))
BOX_ROOM_PROPS = (("BoxTall", (-0.7, 0.6, 0.55), (0.5, 0.5, 1.1), (0.9, 0.5, 0.1)),
                  ("BoxLow", (0.8, -0.1, 0.25), (0.6, 0.6, 0.5), (0.2, 0.6, 0.9)))


def build_box_room(resolution=(128, 128), one_mesh=False, shine=200.0):
    """A closed room: a glossy floor whose four walls stand on its edges, a ceiling and two
    boxes on the floor, seen from inside. With `one_mesh` the walls, ceiling and boxes are
    joined into one object with one material per part, as an OBJ/FBX/glTF import arrives."""
    scene = _fresh()
    _glossy_plane("Floor", 4.0, (0, 0, 0), (0.9, 0.9, 0.9), shine)
    parts = []
    for name, loc, size, rgb in BOX_ROOM_SHELL + BOX_ROOM_PROPS:
        bpy.ops.mesh.primitive_cube_add(size=1.0, location=loc)
        ob = bpy.context.active_object
        ob.scale = size
        parts.append(_target(ob, name, rgb))
    if one_mesh:
        bpy.ops.object.select_all(action="DESELECT")
        for ob in parts:
            ob.select_set(True)
        bpy.context.view_layer.objects.active = parts[0]
        bpy.ops.object.join()
        bpy.context.active_object.name = "Room"
    camera(scene, (0.3, -1.8, 1.5), (-0.1, 1.2, 0.5), lens=20.0)
    _world(scene, (0.0, 0.0, 0.0))
    return _finish(scene, resolution)


def build_colonnade(resolution=(128, 128), shine=300.0):
    """Six columns 2.2 m apart from one Array modifier (one object 11 m wide) on a glossy
    floor, a low box behind them: one mesh in many places."""
    scene = _fresh()
    _glossy_plane("Floor", 16.0, (0, 2.0, 0), (0.9, 0.9, 0.9), shine)
    bpy.ops.mesh.primitive_cylinder_add(vertices=24, radius=0.25, depth=3.0, location=(-5.5, 2.0, 1.5))
    col = _target(bpy.context.active_object, "Colonnade", (0.85, 0.8, 0.7))
    arr = col.modifiers.new("Array", "ARRAY")
    arr.count, arr.relative_offset_displace = 6, (4.4, 0.0, 0.0)
    _box("Back", (0.0, 5.0, 0.5), (10.0, 0.4, 1.0), (0.2, 0.4, 0.85))
    camera(scene, (0.0, -7.0, 1.8), (0.0, 2.0, 0.8), lens=28.0)
    _world(scene, (0.25, 0.3, 0.35))
    return _finish(scene, resolution)


def build(name, resolution=(512, 512)):
    builders = {"demo": build_demo, "sphere": build_sphere, "floor_low": build_floor_low,
                "room": build_box_room, "room_mesh": lambda r: build_box_room(r, one_mesh=True),
                "colonnade": build_colonnade, "lit": build_lit,
                "lit_floor": lambda r: build_lit(r, metallic=0.0),
                "lit_area": lambda r: build_lit(r, metallic=0.0, area=True)}
    return builders[name](resolution)


def build_triangle_scaling(subdivisions, resolution=(512, 512)):
    """The demo scene with its red box replaced by an ico-sphere target of
    20 * 4**(subdivisions-1) triangles, at the same place and size."""
    scene = build_demo(resolution)
    red = bpy.data.objects["RedBox"]
    loc, size = red.location.copy(), red.scale.copy()
    bpy.data.objects.remove(red, do_unlink=True)
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=subdivisions, radius=0.5, location=loc)
    ob = bpy.context.active_object
    ob.scale = size
    _target(ob, "IcoTarget", (0.85, 0.1, 0.08))
    bpy.context.view_layer.update()
    return scene


def triangle_count(scene, role="TARGET"):
    dg = bpy.context.evaluated_depsgraph_get()
    n = 0
    for ob in scene.objects:
        if ob.type == "MESH" and ob.glossy_planes.role == role:
            me = ob.evaluated_get(dg).to_mesh()
            me.calc_loop_triangles()
            n += len(me.loop_triangles)
            ob.evaluated_get(dg).to_mesh_clear()
    return n


# ------------------------------------------------------------------ other engines

def roughness_for_shine(shine):
    from glossy_planes.core.scene_arrays import beckmann_alpha_from_shine
    return math.sqrt(beckmann_alpha_from_shine(shine))


def _convert_materials(scene):
    """Targets (and other non-reflectors) → Emission(base colour, strength 1); reflectors →
    metallic Principled with mapped roughness. Returns {object: roughness} of reflectors."""
    out = {}
    done = set()
    for ob in scene.objects:
        if ob.type != "MESH":
            continue
        for slot in ob.material_slots:
            mat = slot.material
            if mat is None or mat.name in done:
                continue
            done.add(mat.name)
            nodes, links = mat.node_tree.nodes, mat.node_tree.links
            bsdf = next((n for n in nodes if n.type == "BSDF_PRINCIPLED"), None)
            outp = next(n for n in nodes if n.type == "OUTPUT_MATERIAL")
            if ob.glossy_planes.role == "REFLECTOR":
                r = roughness_for_shine(ob.glossy_planes.shine)
                bsdf.inputs["Metallic"].default_value = 1.0
                bsdf.inputs["Roughness"].default_value = r
                bsdf.distribution = "GGX"
                out[ob.name] = r
            elif bsdf is not None:
                rgb = tuple(bsdf.inputs["Base Color"].default_value)
                em = nodes.new("ShaderNodeEmission")
                em.inputs["Color"].default_value = rgb
                em.inputs["Strength"].default_value = 1.0
                links.new(em.outputs["Emission"], outp.inputs["Surface"])
    return out


def output_settings(scene):
    """Standard view, no compositing or sequencer, 32-bit float RGB EXR output: the render
    result as linear radiance, as the comparisons read it."""
    vs = scene.view_settings
    vs.view_transform = "Standard"
    vs.look = "None"
    vs.exposure = 0.0
    vs.gamma = 1.0
    scene.render.film_transparent = False
    scene.render.use_compositing = False
    scene.render.use_sequencer = False
    im = scene.render.image_settings
    im.file_format = "OPEN_EXR"
    im.color_depth = "32"
    im.color_mode = "RGB"


def configure_cycles(scene, samples, bounces=1, seed=0):
    """Cycles CPU with `bounces` glossy bounces, box filter 1 px, no denoising, no adaptive
    sampling, no clamping: the settings under which it computes the project's radiance model."""
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.samples = samples
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.pixel_filter_type = "BOX"
    c.filter_width = 1.0
    c.max_bounces = bounces
    c.glossy_bounces = bounces
    c.diffuse_bounces = 0
    c.transmission_bounces = 0
    c.volume_bounces = 0
    c.transparent_max_bounces = 0
    c.caustics_reflective = True
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    c.seed = seed


def use_cycles(scene, samples=16):
    """Cycles CPU, one glossy bounce, box filter 1 px, no denoising, no adaptive sampling."""
    rough = _convert_materials(scene)
    configure_cycles(scene, samples)
    output_settings(scene)
    return rough


def use_eevee(scene, raytracing=True, samples=16):
    rough = _convert_materials(scene)
    scene.render.engine = "BLENDER_EEVEE"
    e = scene.eevee
    e.taa_render_samples = samples
    e.use_raytracing = bool(raytracing)
    e.ray_tracing_method = "SCREEN"
    e.ray_tracing_options.trace_max_roughness = 0.5
    scene.render.filter_size = 1.0
    output_settings(scene)
    return rough
