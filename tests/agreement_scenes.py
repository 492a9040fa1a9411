"""Small scenes, built by code, where the sample-plane method is weakest: a box standing on
or sunk into a flat reflector, a floor seen from low down, and a floor of two triangles for
the paper's per-vertex mode. Used by tests/test_convergence.py; SCENES[name](bpy, size)
builds one into a fresh empty scene (the add-on must be registered)."""
import math


def _material(bpy, name, rgb, metallic=0.0, roughness=0.5):
    from glossy_planes.operators.scene_builders import principled_material
    return principled_material(name, rgb, roughness=roughness, metallic=metallic)


def _floor(bpy, size, shine, subdivisions=None, location=(0.0, 0.0, 0.0)):
    """A flat reflector: a grid of subdivisions² cells, or with None a plane of two triangles."""
    if subdivisions:
        bpy.ops.mesh.primitive_grid_add(x_subdivisions=subdivisions, y_subdivisions=subdivisions,
                                        size=size, location=location)
    else:
        bpy.ops.mesh.primitive_plane_add(size=size, location=location)
    floor = bpy.context.active_object
    floor.name = "Floor"
    floor.data.materials.append(_material(bpy, "Floor", (0.9, 0.9, 0.9), metallic=1.0, roughness=0.2))
    floor.glossy_planes.role = "REFLECTOR"
    floor.glossy_planes.shine = shine
    return floor


def _box(bpy, name, location, size, rgb, rotation_z=0.0):
    from glossy_planes.operators.scene_builders import target_box
    return target_box(name, location, size, rgb, rotation_z)


def _camera(bpy, scene, location, look_at, lens=35.0):
    from glossy_planes.operators.scene_builders import camera
    return camera(scene, location, look_at, lens)


def _world(bpy, scene, rgb=(0.05, 0.06, 0.08)):
    from glossy_planes.operators.scene_builders import constant_world
    return constant_world(scene, rgb)


def _finish(bpy, scene, size):
    from glossy_planes.operators.scene_builders import finish
    scene.glossy_planes.lighting = "UNLIT"     # the paper's set-up (no lamp, a dim world)
    return finish(scene, (int(size), int(size)))


def contact_scene(bpy, sunk=0.0, shine=80.0, size=96, elevation_deg=30.0, floor_subdivisions=16):
    """A 1 m cube standing on a 10 m reflector (sunk = 0) or sunk into it by `sunk` metres,
    with a second, taller box behind it, seen from `elevation_deg` above the floor at 5 m."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    _floor(bpy, 10.0, shine, floor_subdivisions)
    _box(bpy, "Cube", (0.0, 0.0, 0.5 - sunk), (1.0, 1.0, 1.0), (0.9, 0.35, 0.08), rotation_z=0.4)
    e = math.radians(elevation_deg)
    look = (0.0, -0.6, 0.25)
    dist = 5.0
    eye = (look[0], look[1] - dist * math.cos(e), look[2] + dist * math.sin(e))
    _camera(bpy, scene, eye, look, lens=40.0)
    _world(bpy, scene)
    return _finish(bpy, scene, size)


def low_floor_scene(bpy, shine=400.0, size=96, floor_subdivisions=16):
    """A floor seen from 0.45 m up, looking 4° down, with a pillar and a box on it."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    _floor(bpy, 16.0, shine, floor_subdivisions, location=(0.0, 5.0, 0.0))
    bpy.ops.mesh.primitive_cylinder_add(vertices=24, radius=0.35, depth=1.6, location=(0.5, 3.5, 0.8))
    pillar = bpy.context.active_object
    pillar.name = "Pillar"
    pillar.data.materials.append(_material(bpy, "Pillar", (0.1, 0.75, 0.2)))
    pillar.glossy_planes.role = "TARGET"
    _box(bpy, "Box", (-0.7, 5.5, 0.6), (0.9, 0.9, 1.2), (0.1, 0.25, 0.9), rotation_z=-0.4)
    _camera(bpy, scene, (0.0, -1.5, 0.45), (0.0, 6.0, -0.08), lens=35.0)
    _world(bpy, scene)
    return _finish(bpy, scene, size)


def two_triangle_floor_scene(bpy, shine=200.0, size=96):
    """The demo's layout on a floor of two triangles: what the paper's per-vertex mode meets
    in a user's scene (a default plane)."""
    bpy.ops.wm.read_homefile(use_empty=True)
    from glossy_planes.operators.demo_scene import build_demo_scene
    scene = build_demo_scene((size, size), shine=shine)
    floor = bpy.data.objects["Floor"]
    mat = floor.data.materials[0]
    shine = floor.glossy_planes.shine
    bpy.data.objects.remove(floor, do_unlink=True)
    bpy.ops.mesh.primitive_plane_add(size=14.0)
    plane = bpy.context.active_object
    plane.name = "Floor"
    plane.data.materials.append(mat)
    plane.glossy_planes.role = "REFLECTOR"
    plane.glossy_planes.shine = shine
    bpy.context.view_layer.update()
    return scene


def mirror_ball_scene(bpy, size=160, post=True):
    """A mirror ball (shine from Roughness 0.1) on a 6 m ground, which the planner cuts into
    parts, a blue box beside it and, with `post`, a yellow post."""
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_uv_sphere_add(segments=64, ring_count=32, radius=0.7, location=(0, 0, 0.7))
    ball = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    ball.data.materials.append(_material(bpy, "Ball", (0.9, 0.9, 0.9), metallic=1.0, roughness=0.1))
    ball.glossy_planes.role = "REFLECTOR"
    _box(bpy, "Box", (1.2, -0.8, 0.3), (0.6, 0.6, 0.6), (0.15, 0.35, 0.85))
    if post:
        _box(bpy, "Post", (-1.1, -0.5, 0.5), (0.3, 0.3, 1.0), (0.9, 0.7, 0.1))
    _box(bpy, "Ground", (0.0, 0.0, -0.01), (6.0, 6.0, 0.02), (0.3, 0.3, 0.3))
    _camera(bpy, scene, (0.3, -4.0, 1.5), (0.0, 0.0, 0.6), 45.0)
    _world(bpy, scene, (0.35, 0.4, 0.5))
    _finish(bpy, scene, size)     # unlit (lit: slabs along R̄, projection.py)
    return scene


SCENES = {
    "standing_20": lambda bpy, size=96: contact_scene(bpy, 0.0, 20.0, size),
    "standing_80": lambda bpy, size=96: contact_scene(bpy, 0.0, 80.0, size),
    "standing_400": lambda bpy, size=96: contact_scene(bpy, 0.0, 400.0, size),
    "sunk_20": lambda bpy, size=96: contact_scene(bpy, 0.3, 20.0, size),
    "sunk_80": lambda bpy, size=96: contact_scene(bpy, 0.3, 80.0, size),
    "sunk_400": lambda bpy, size=96: contact_scene(bpy, 0.3, 400.0, size),
    "low_400": lambda bpy, size=96: low_floor_scene(bpy, 400.0, size),
    "two_triangles": lambda bpy, size=96: two_triangle_floor_scene(bpy, 200.0, size),
}
