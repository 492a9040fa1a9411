"""The built-in demo scene, built by code (no .blend shipped): a glossy floor with two boxes
of different colours at different distances, the nearer one partly hiding the farther one in
the reflection, as in the paper's figure 9."""
import math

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


def _box(scene, name, location, size, rgb):
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=location)
    ob = bpy.context.active_object
    ob.name = name
    ob.scale = size
    ob.data.materials.append(principled_material(name, rgb))
    ob.glossy_planes.role = "TARGET"
    return ob


def build_demo_scene(resolution=(512, 512), shine=200.0, scale=1.0, offset=(0.0, 0.0, 0.0)):
    """Build into the current (ideally empty) scene; returns the scene. `scale` and `offset`
    move the whole scene, for the precision tests."""
    scene = bpy.context.scene
    off = mathutils.Vector(offset)
    # A grid, not a 2-triangle plane: the paper's per-vertex mode needs vertices to interpolate.
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=48, y_subdivisions=48, size=14.0 * scale, location=off)
    floor = bpy.context.active_object
    floor.name = "Floor"
    floor.data.materials.append(principled_material("Floor", (0.9, 0.9, 0.9), roughness=0.2, metallic=1.0))
    floor.glossy_planes.role = "REFLECTOR"
    floor.glossy_planes.shine = shine
    _box(scene, "RedBox", off + mathutils.Vector((0.0, 0.2, 0.5)) * scale,
         (0.8 * scale, 0.8 * scale, 1.0 * scale), (0.85, 0.1, 0.08))
    _box(scene, "BlueBox", off + mathutils.Vector((0.55, 1.9, 0.9)) * scale,
         (0.9 * scale, 0.9 * scale, 1.8 * scale), (0.1, 0.25, 0.9))
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.lens = 35.0
    cam_data.clip_start = 0.05 * scale
    cam_data.clip_end = 100.0 * scale
    cam = bpy.data.objects.new("Camera", cam_data)
    scene.collection.objects.link(cam)
    cam.location = off + mathutils.Vector((0.9, -4.4, 1.5)) * scale
    direction = (off + mathutils.Vector((0.45, 0.9, 0.35)) * scale) - cam.location
    cam.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    if scene.world is None:
        scene.world = bpy.data.worlds.new("World")
    scene.world.use_nodes = True
    bg = next(n for n in scene.world.node_tree.nodes if n.type == "BACKGROUND")
    bg.inputs["Color"].default_value = (0.05, 0.06, 0.08, 1.0)
    bg.inputs["Strength"].default_value = 1.0
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    bpy.context.view_layer.update()     # matrix_world of the new objects
    return scene
