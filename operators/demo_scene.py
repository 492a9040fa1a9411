"""The built-in demo scene, built by code (no .blend shipped): a glossy floor with two boxes
of different colours at different distances, the nearer one partly hiding the farther one in
the reflection, as in the paper's figure 9."""
import bpy
import mathutils

from .scene_builders import camera, constant_world, finish, principled_material, target_box


def build_demo_scene(resolution=(512, 512), shine=200.0, scale=1.0, offset=(0.0, 0.0, 0.0),
                     lit=False):
    """Build into the current (ideally empty) scene; returns the scene. `scale` and `offset`
    move the whole scene, for the precision tests. With `lit`, the same scene as a user
    would light it: a low sun 4° wide whose soft shadows fall from the boxes across the
    floor, a sky world, the floor a part-diffuse dielectric, Lighting Automatic."""
    scene = bpy.context.scene
    off = mathutils.Vector(offset)
    # A grid, not a 2-triangle plane: the paper's per-vertex mode needs vertices to interpolate.
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=48, y_subdivisions=48, size=14.0 * scale, location=off)
    floor = bpy.context.active_object
    floor.name = "Floor"
    floor.data.materials.append(principled_material("Floor", (0.9, 0.9, 0.9), roughness=0.2, metallic=1.0))
    floor.glossy_planes.role = "REFLECTOR"
    floor.glossy_planes.shine = shine
    target_box("RedBox", off + mathutils.Vector((0.0, 0.2, 0.5)) * scale,
         (0.8 * scale, 0.8 * scale, 1.0 * scale), (0.85, 0.1, 0.08))
    target_box("BlueBox", off + mathutils.Vector((0.55, 1.9, 0.9)) * scale,
         (0.9 * scale, 0.9 * scale, 1.8 * scale), (0.1, 0.25, 0.9))
    camera(scene, off + mathutils.Vector((0.9, -4.4, 1.5)) * scale,
           off + mathutils.Vector((0.45, 0.9, 0.35)) * scale, lens=35.0, clip=(0.05 * scale, 100.0 * scale))
    if lit:
        light_demo(scene, floor)
    else:
        constant_world(scene, (0.05, 0.06, 0.08))
        # the paper's set-up: targets show their Base Color as it is (lit, the dim world
        # would darken them to a twentieth)
        scene.glossy_planes.lighting = "UNLIT"
    finish(scene, resolution)
    return scene


def light_demo(scene, floor):
    """The lit demo's sun, sky and part-diffuse floor (build_demo_scene)."""
    import math
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    scene.collection.objects.link(sun)
    sun.data.energy = 3.0
    sun.data.angle = math.radians(4.0)
    sun.rotation_euler = (math.radians(55.0), 0.0, math.radians(-40.0))
    constant_world(scene, (0.25, 0.3, 0.4))
    bsdf = next(n for n in floor.data.materials[0].node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Metallic"].default_value = 0.0
    bsdf.inputs["Base Color"].default_value = (0.5, 0.5, 0.55, 1.0)
    scene.glossy_planes.lighting = "AUTO"
