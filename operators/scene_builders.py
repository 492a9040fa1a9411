"""The pieces scenes are built from by code: the demo (operators/demo_scene.py), the bench
(tools/bench_scenes.py) and the tests (tests/agreement_scenes.py, tests/oracle_helpers.py)
share them, so a material, a camera or a world means the same everywhere."""
import bpy
import mathutils


def principled_material(name, rgb, roughness=0.5, metallic=0.0):
    """A new material whose Principled BSDF has this base colour, roughness and metallic."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = (*rgb, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    bsdf.inputs["Metallic"].default_value = metallic
    mat.diffuse_color = (*rgb, 1.0)
    return mat


def target_box(name, location, size, rgb, rotation_z=0.0):
    """A cube scaled to `size`, a Target with a Principled material of colour `rgb`."""
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=location, rotation=(0.0, 0.0, rotation_z))
    ob = bpy.context.active_object
    ob.name = name
    ob.scale = size
    ob.data.materials.append(principled_material(name, rgb))
    ob.glossy_planes.role = "TARGET"
    return ob


def camera(scene, location, look_at, lens=35.0, clip=(0.05, 100.0), name="Camera", sensor_fit=None):
    """A perspective camera at `location` looking at `look_at` (up +Z), the scene's camera."""
    data = bpy.data.cameras.new(name)
    data.lens = lens
    data.clip_start, data.clip_end = clip
    if sensor_fit is not None:
        data.sensor_fit = sensor_fit
    cam = bpy.data.objects.new(name, data)
    scene.collection.objects.link(cam)
    cam.location = location
    cam.rotation_euler = (mathutils.Vector(look_at) - cam.location).to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    return cam


def constant_world(scene, rgb, strength=1.0):
    """A new world of a constant Background colour, made the scene's (a world it had, maybe
    with an environment texture linked, is left as it was for other scenes)."""
    scene.world = bpy.data.worlds.new("World")
    scene.world.use_nodes = True
    bg = next(n for n in scene.world.node_tree.nodes if n.type == "BACKGROUND")
    bg.inputs["Color"].default_value = (*rgb, 1.0)
    bg.inputs["Strength"].default_value = strength
    return scene.world


def finish(scene, resolution):
    """The render size at 100 %, and the view layer updated (matrix_world of new objects)."""
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    bpy.context.view_layer.update()
    return scene
