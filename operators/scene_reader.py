"""The only place that walks bpy data: the evaluated scene → SceneArrays.

Meshes come from the evaluated depsgraph (modifiers applied in memory, never on the user's
objects), through foreach_get into numpy, triangulated and corner split. Nothing is written.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import List, Optional, Tuple

import bpy
import numpy as np

from ..core.image_io import srgb_to_linear
from ..core import lights
from ..core.lights import Light, Lighting
from ..core.mesh_batch import ObjectMesh, shows_as, world_meshes
from ..core.scene_arrays import (ROLE_OTHER, ROLE_REFLECTOR, ROLE_TARGET, CameraArrays, MeshArrays,
                                 SceneArrays, WorldArrays, finite_bounds, phong_exponent_from_roughness)

GEOMETRY_TYPES = {"MESH", "CURVE", "SURFACE", "META", "FONT"}


class SceneError(ValueError):
    """Bad input, with a message for the user."""


def _matrix(m) -> np.ndarray:
    return np.array([list(row) for row in m], dtype=np.float64)


def _image_pixels(image) -> Optional[np.ndarray]:
    """(H, W, 4) linear float, row 0 = bottom; None if the image has no pixels."""
    if image is None or image.size[0] == 0 or image.size[1] == 0:
        return None
    w, h = image.size
    px = np.empty(w * h * image.channels, np.float32)
    image.pixels.foreach_get(px)
    px = px.reshape(h, w, image.channels)
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., : min(4, image.channels)] = px[..., :4]
    if not image.is_float and image.colorspace_settings.name == "sRGB":
        rgba[..., :3] = srgb_to_linear(rgba[..., :3])
    return rgba


def _linked_image(socket):
    if socket is None or not socket.is_linked:
        return None
    node = socket.links[0].from_node
    if node.type in {"TEX_IMAGE", "TEX_ENVIRONMENT"}:
        return node.image
    return None


def _shader_nodes(mat):
    """(the first Principled BSDF, the first Emission) node of the material's tree, either
    None: one walk over its nodes, which is what reading a material costs."""
    emission = None
    if mat is not None and mat.node_tree is not None and getattr(mat, "use_nodes", True):
        for node in mat.node_tree.nodes:
            kind = node.type
            if kind == "BSDF_PRINCIPLED":
                return node, emission
            if kind == "EMISSION" and emission is None:
                emission = node
    return None, emission


def material_appearance(mat, nodes=None):
    """(rgb, image or None) of the radiance model (docs/design.md, Radiance model) for one material: rgb is the
    constant colour, or with an image the factor it is multiplied by (an Emission's strength;
    a linked socket's own default colour is unused, as in Blender). `nodes`: its
    _shader_nodes, when already found."""
    if mat is None:
        return np.ones(3, np.float32), None
    principled, emission = nodes if nodes is not None else _shader_nodes(mat)
    if principled is not None:
        sock = principled.inputs["Base Color"]
        image = _linked_image(sock)
        rgb = np.ones(3) if image is not None else np.array(sock.default_value[:3])
        return rgb.astype(np.float32), image
    if emission is not None:
        sock = emission.inputs["Color"]
        strength = emission.inputs["Strength"].default_value
        image = _linked_image(sock)
        rgb = np.ones(3) if image is not None else np.array(sock.default_value[:3])
        return (rgb * strength).astype(np.float32), image
    return np.array(mat.diffuse_color[:3], np.float32), None


def material_emits(mat, nodes=None) -> bool:
    """The material is an Emission shader (no Principled BSDF): in a lit scene it emits its
    colour unlit."""
    principled, emission = nodes if nodes is not None else _shader_nodes(mat)
    return principled is None and emission is not None


def _emits(ob_eval, cache: dict) -> bool:
    """Every material slot of the object emits (a mixed object is lit: one model per mesh)."""
    mats = [slot.material for slot in ob_eval.material_slots]
    for mat in mats:
        key = ("emits", mat.name if mat is not None else None)
        if key not in cache:
            cache[key] = material_emits(mat)
    return bool(mats) and all(cache[("emits", m.name if m is not None else None)] for m in mats)


def material_roughness(mat) -> Optional[float]:
    """The Roughness of the material's Principled BSDF (its value where a texture drives it),
    None without one."""
    if mat is None or not getattr(mat, "use_nodes", True) or mat.node_tree is None:
        return None
    for node in mat.node_tree.nodes:
        if node.type == "BSDF_PRINCIPLED":
            return float(node.inputs["Roughness"].default_value)
    return None


def shine_from_material(obj) -> Optional[float]:
    """The Phong exponent matching the Roughness of the Principled BSDF of the object's first
    material slot (the one whose colour tints the reflection), None without one."""
    mat = obj.material_slots[0].material if len(obj.material_slots) else None
    rough = material_roughness(mat)
    return None if rough is None else phong_exponent_from_roughness(rough)


def fresnel_f0(ior: float, specular_level: float = 0.5) -> float:
    """The dielectric Fresnel reflectance at normal incidence of a Principled BSDF:
    ((ior - 1) / (ior + 1))² scaled by 2 × Specular IOR Level (1 at its default 0.5)."""
    ior = max(float(ior), 1.0) if math.isfinite(ior) else 1.5
    return float(min(max(((ior - 1.0) / (ior + 1.0)) ** 2 * 2.0 * float(specular_level), 0.0), 1.0))


def reflector_principled(obj) -> Tuple[float, float]:
    """(Metallic, dielectric F0) of the first slot's Principled BSDF; (1, 0.04) without one:
    a pure glossy reflector, the unlit model's."""
    mat = obj.material_slots[0].material if len(obj.material_slots) else None
    if mat is None or not getattr(mat, "use_nodes", True) or mat.node_tree is None:
        return 1.0, 0.04
    for node in mat.node_tree.nodes:
        if node.type == "BSDF_PRINCIPLED":
            level = node.inputs.get("Specular IOR Level")
            metallic = float(node.inputs["Metallic"].default_value)
            return (min(max(metallic, 0.0), 1.0) if math.isfinite(metallic) else 1.0,
                    fresnel_f0(node.inputs["IOR"].default_value,
                               level.default_value if level is not None else 0.5))
    return 1.0, 0.04


def reflector_shine(obj) -> float:
    """The shine a render uses: from the material's Roughness unless Shine overrides it."""
    settings = obj.original.glossy_planes
    if settings.shine_source == "MATERIAL":
        shine = shine_from_material(obj)
        if shine is not None:
            return shine
    return float(settings.shine)


def _shine(ob, role: str) -> float:
    """A reflector's shine (reflector_shine); a target's is unused, its property as it is."""
    return reflector_shine(ob) if role == ROLE_REFLECTOR else float(ob.original.glossy_planes.shine)


def _surface(ob, role: str, cache: dict) -> dict:
    """ObjectMesh's material fields: shine, emits, and a reflector's Principled values."""
    metallic, f0 = reflector_principled(ob) if role == ROLE_REFLECTOR else (1.0, 0.04)
    return dict(shine=_shine(ob, role), emits=_emits(ob, cache), metallic=metallic, f0=f0)


def read_lights(depsgraph, hidden=lambda ob: False, centre=None,
                shadows: bool = True) -> Tuple[List[Light], List[str]]:
    """(the scene's lights as core.lights.Light, the names of lights the lit model leaves
    out: non-finite ones, and any beyond core.lights.MAX_LIGHTS' slots). `hidden(owner)`
    says an object is not rendered (its camera icon or its collections), as for meshes;
    sizes too small to soften a shadow seen from `centre` (the scene's), or of lights that
    cast none (all without `shadows`), are dropped (core/lights.visible_sizes)."""
    out, skipped = [], []
    for inst in depsgraph.object_instances:
        ob = inst.object
        if ob.type != "LIGHT":
            continue
        owner = inst.parent.original if inst.is_instance and inst.parent is not None else ob.original
        if hidden(owner):
            continue
        m = _matrix(inst.matrix_world)
        data = ob.data
        name = ob.original.name
        rgb = np.array(data.color[:3], np.float64)
        shadow = bool(getattr(data, "use_shadow", True))
        if data.type == "SUN":
            light = lights.sun_light(name, rgb, _power(data), m[:3, 2])      # towards the sun: +Z
            light = replace(light, size=math.tan(min(float(data.angle), math.radians(179.0)) / 2.0))
        elif data.type in {"POINT", "SPOT"}:
            spot = data.type == "SPOT"
            light = lights.point_light(name, rgb, _power(data), m[:3, 3], -m[:3, 2],
                                 float(data.spot_size) if spot else None,
                                 float(data.spot_blend) if spot else 0.0)
            light = replace(light, size=max(float(data.shadow_soft_size), 0.0))
        elif data.type == "AREA":
            light = _area_light(name, rgb, data, m)
        else:
            skipped.append(name)
            continue
        if not all(np.all(np.isfinite(v)) for v in (light.color, light.position, light.direction, [light.size],
                                                     light.half_u, light.half_v)):
            skipped.append(name)
            continue
        out.append(replace(light, shadow=shadow, highlight=bool(getattr(ob, "visible_glossy", True))))
    fit = lights.fitted_indices(lights.visible_sizes(out, np.zeros(3) if centre is None else centre,
                                                     shadows))
    kept = {i for i, _ in fit}
    skipped += [light.name for i, light in enumerate(out) if i not in kept]
    return [light for _, light in fit], skipped


def _area_light(name, rgb, data, m) -> Light:
    """An area light: a square or disk of side `size`, a rectangle or ellipse of size ×
    size_y, scaled with its object; it shines along its -Z over the half space (a narrower
    Spread is recorded, and named in the stats as ignored).
    With Normalize off (Blender 4+) its power is per unit area, as Cycles takes it."""
    size_x = float(data.size)
    size_y = float(data.size_y) if data.shape in {"RECTANGLE", "ELLIPSE"} else size_x
    disk = data.shape in {"DISK", "ELLIPSE"}
    half_u, half_v = m[:3, 0] * (size_x / 2.0), m[:3, 1] * (size_y / 2.0)
    power = _power(data)
    if not getattr(data, "normalize", True):
        area = 4.0 * np.linalg.norm(half_u) * np.linalg.norm(half_v) * (math.pi / 4.0 if disk else 1.0)
        power *= area
    light = lights.area_light(name, rgb, power, m[:3, 3], -m[:3, 2], half_u, half_v, disk=disk)
    return replace(light, spread=float(getattr(data, "spread", math.pi)))


def _centre(meshes) -> np.ndarray:
    """The centre of the meshes' finite bounds (the origin where there are none)."""
    _, lo, hi = finite_bounds(meshes)
    return 0.5 * (lo.min(axis=0) + hi.max(axis=0)) if len(lo) else np.zeros(3)


def _power(data) -> float:
    """A light's power (a sun's strength) times 2^Exposure (Blender 4+), as Cycles takes it."""
    return float(data.energy) * 2.0 ** float(getattr(data, "exposure", 0.0))


def read_lighting(scene, depsgraph, world: WorldArrays, hidden=lambda ob: False,
                  centre=None) -> Tuple[Optional[Lighting], Tuple[str, ...]]:
    """(the lit model's lights and ambient, or None for the unlit model: Lighting 'LIT', or
    'AUTO' in a scene with at least one light the model takes (read_lights, `hidden`) or a
    world that is not black; the lights an unlit 'AUTO' render leaves out although the
    scene has them)."""
    settings = scene.glossy_planes
    if settings.lighting == "UNLIT":
        return None, ()
    found, left_out = read_lights(depsgraph, hidden, centre, bool(settings.use_shadows))
    if settings.lighting == "AUTO" and not found and world.is_black:
        return None, tuple(left_out)
    ambient_map = None
    if world.envmap is not None:
        ambient = lights.envmap_mean(world.envmap) * world.strength
        ambient_map = np.nan_to_num(lights.envmap_ambient_map(world.envmap) * world.strength)
    else:
        ambient = np.asarray(world.color, np.float64) * world.strength
    return Lighting(tuple(found), np.nan_to_num(ambient), bool(settings.use_shadows),
                    tuple(left_out), ambient_map), ()


def _looks(ob_eval, cache: dict) -> List[Tuple[np.ndarray, str]]:
    """(rgb, image name) per material slot, each material read once per scene (`cache`:
    material name → its look, and "images" → {image name: image})."""
    out = []
    for mat in [slot.material for slot in ob_eval.material_slots] or [None]:
        key = mat.name if mat is not None else None
        if key not in cache:
            nodes = _shader_nodes(mat)
            rgb, image = material_appearance(mat, nodes)
            if image is not None:
                cache.setdefault("images", {})[image.name] = image
            cache[key] = (rgb, image.name if image is not None else "")
            cache[("emits", key)] = material_emits(mat, nodes)
        out.append(cache[key])
    return out


def _corner_verts(me) -> np.ndarray:
    """(L,) int32 vertex of each face corner: the ".corner_vert" attribute is a plain array,
    three times faster to copy than the loops' vertex_index (docs/measurements.md)."""
    out = np.empty(len(me.loops), np.int32)
    attr = me.attributes.get(".corner_vert")
    if attr is not None and attr.domain == "CORNER" and attr.data_type == "INT":
        attr.data.foreach_get("value", out)
    else:
        me.loops.foreach_get("vertex_index", out)
    return out


def _triangle_slots(me, nt: int, slots: int) -> np.ndarray:
    """(T,) int32 material slot of each triangle, through its face's "material_index" (a
    loop triangle's own field copies five times slower); all 0 with one slot or none."""
    out = np.zeros(nt, np.int32)
    if slots <= 1 or not nt:
        return out
    attr = me.attributes.get("material_index")
    if attr is None or attr.domain != "FACE":
        return out
    faces = np.empty(len(me.polygons), np.int32)
    attr.data.foreach_get("value", faces)
    tri_face = np.empty(nt, np.int32)
    me.loop_triangle_polygons.foreach_get("value", tri_face)
    return faces[tri_face]


def _shows_images(looks) -> bool:
    """Some slot shows an image: the object's UVs are needed."""
    return any(image for _, image in looks)


def _copy_arrays(me, uvs_wanted: bool, slots: int) -> dict:
    """ObjectMesh's array fields of a mesh, by name (tri_verts, tri_loops, mat_index, co,
    corner_normals, uvs: None unless wanted and the mesh has a UV map)."""
    me.calc_loop_triangles()
    nt = len(me.loop_triangles)
    tri_loops = np.empty(nt * 3, np.int32)
    me.loop_triangles.foreach_get("loops", tri_loops)
    tri_verts = _corner_verts(me)[tri_loops] if nt else np.empty(0, np.int32)
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    cn = np.empty(len(me.loops) * 3, np.float32)
    if nt:
        me.corner_normals.foreach_get("vector", cn)
    uvs = None
    if uvs_wanted and nt and me.uv_layers.active is not None:
        uvs = np.empty(len(me.loops) * 2, np.float32)
        me.uv_layers.active.data.foreach_get("uv", uvs)
        uvs = uvs.reshape(-1, 2)
    return dict(tri_verts=tri_verts, tri_loops=tri_loops, mat_index=_triangle_slots(me, nt, slots),
                co=co.reshape(-1, 3), corner_normals=cn.reshape(-1, 3), uvs=uvs)


def object_mesh(ob_eval, matrix_world, role: str, cache: dict) -> ObjectMesh:
    """The evaluated object's mesh copied out of Blender, object space, one foreach_get per
    array it needs (core/mesh_batch.py turns many of them into world-space MeshArrays at
    once): UVs only where a slot shows an image, slots only where there are several. A mesh
    object outside Edit Mode is read from its evaluated data as it stands; anything else
    (curves, text, an edited mesh) through a temporary to_mesh(). `cache`: one read's memo of
    materials and of the meshes several objects show."""
    looks = _looks(ob_eval, cache)
    uvs_wanted, slots = _shows_images(looks), len(looks)
    if ob_eval.type == "MESH" and ob_eval.original.mode != "EDIT":
        # linked duplicates without modifiers, and instances, share one evaluated mesh: it
        # is copied once per read (the arrays are only read from then on)
        key = ("mesh", ob_eval.data.as_pointer(), uvs_wanted, slots)
        if key not in cache:
            cache[key] = _copy_arrays(ob_eval.data, uvs_wanted, slots)
        arrays = cache[key]
    else:
        me = ob_eval.to_mesh()
        try:
            arrays = _copy_arrays(me, uvs_wanted, slots)
        finally:
            ob_eval.to_mesh_clear()
    return ObjectMesh(ob_eval.name, role, np.array(matrix_world, np.float64), looks=looks,
                      **arrays, **_surface(ob_eval, role, cache))


def _textures(objects: List[ObjectMesh], cache: dict) -> dict:
    """Pixels of every image a used slot of a UV-mapped object shows, each read once."""
    images = cache.get("images", {})
    wanted = {o.looks[i][1] for o in objects if o.uvs is not None and any(img for _, img in o.looks)
              for i in np.unique(np.clip(o.mat_index, 0, len(o.looks) - 1))} - {""}
    pixels = {name: _image_pixels(images[name]) for name in wanted}
    return {name: px for name, px in pixels.items() if px is not None}


def world_arrays(objects: List[ObjectMesh], cache: dict, geometry=None) -> List[List[MeshArrays]]:
    """Per object its world-space MeshArrays (mesh_batch.world_meshes); an object whose
    ObjectMesh is the one `geometry` (a viewport's GeometryCache) made them from last time
    keeps those."""
    kept = {} if geometry is None else {
        k: geometry.world[o.name][1] for k, o in enumerate(objects)
        if o.name in geometry.world and geometry.world[o.name][0] is o}
    todo = [o for k, o in enumerate(objects) if k not in kept]
    made = iter(world_meshes(todo, _textures(todo, cache)))
    out = []
    for k, o in enumerate(objects):
        out.append(kept[k] if k in kept else next(made))
        if geometry is not None and k not in kept and geometry.shown.get(o.name) is o:
            geometry.world[o.name] = (o, out[-1])
    return out


def mesh_arrays(ob_eval, matrix_world, role: str) -> List[MeshArrays]:
    """The object's triangles in world space, as one MeshArrays per image its material
    slots use (plus one for the slots without an image); a reflector is always one."""
    cache: dict = {}
    return world_arrays([object_mesh(ob_eval, matrix_world, role, cache)], cache)[0]


def _render_hidden_collections(scene):
    """Collections switched off for render, themselves or through a parent."""
    hidden = set()

    def walk(coll, off):
        off = off or coll.hide_render
        if off:
            hidden.add(coll.name)
        for child in coll.children:
            walk(child, off)
    walk(scene.collection, False)
    return hidden


def _collections_of_objects():
    """{object name: names of the collections that hold it}, every scene's master collection
    included: what ob.users_collection says, read once for all objects (that property walks
    every collection each time it is read)."""
    users = {}
    for coll in list(bpy.data.collections) + [s.collection for s in bpy.data.scenes]:
        for ob in coll.objects:
            users.setdefault(ob.name, []).append(coll.name)
    return users


def _hidden_for_render(ob, hidden_collections, users) -> bool:
    if ob.hide_render:
        return True
    mine = users.get(ob.name, ())
    return bool(mine) and all(name in hidden_collections for name in mine)


def read_camera(scene) -> CameraArrays:
    cam = scene.camera
    if cam is None:
        raise SceneError("the scene has no camera: add one and make it the active camera")
    if cam.type != "CAMERA":
        raise SceneError(f"the scene camera '{cam.name}' is not a camera object")
    data = cam.data
    if data.type not in ("PERSP", "ORTHO"):
        raise SceneError(f"camera '{cam.name}' is {data.type.lower()}: only perspective and "
                         "orthographic cameras are supported")
    r = scene.render
    w = max(int(round(r.resolution_x * r.resolution_percentage / 100)), 1)
    h = max(int(round(r.resolution_y * r.resolution_percentage / 100)), 1)
    pixel_aspect = r.pixel_aspect_x / r.pixel_aspect_y
    aspect = w * pixel_aspect / h
    fit = data.sensor_fit
    if fit == "AUTO":
        fit = "HORIZONTAL" if aspect >= 1 else "VERTICAL"
        sensor = data.sensor_width
    else:
        sensor = data.sensor_width if fit == "HORIZONTAL" else data.sensor_height
    ortho_height = 0.0
    if data.type == "ORTHO":
        # Orthographic Scale is the fitted side's width in scene units
        ortho_height = data.ortho_scale / aspect if fit == "HORIZONTAL" else data.ortho_scale
        fov_y = 0.0
    else:
        half = math.atan(sensor / (2.0 * data.lens))
        fov_y = 2 * math.atan(math.tan(half) / aspect) if fit == "HORIZONTAL" else 2 * half
    m = _matrix(cam.matrix_world)
    rot = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0, keepdims=True)
    # Lens shift is in units of the fitted side of the frame: the frame's offset in NDC units,
    # as Camera.calc_matrix_camera gives it (perspective: entries (0, 2) and (1, 2) of the
    # projection; orthographic: minus entries (0, 3) and (1, 3))
    sx, sy = 2.0 * data.shift_x, 2.0 * data.shift_y
    offset = (sx, sy * aspect) if fit == "HORIZONTAL" else (sx / aspect, sy)
    return CameraArrays(eye=m[:3, 3].copy(), rotation=rot, fov_y=fov_y, width=w, height=h,
                        clip_start=data.clip_start, clip_end=data.clip_end,
                        frustum_offset=(float(offset[0]), float(offset[1])),
                        ortho_height=float(ortho_height), pixel_aspect=float(pixel_aspect))


def read_world(scene) -> WorldArrays:
    world = scene.world
    if world is None:
        return WorldArrays()
    if world.node_tree is not None and getattr(world, "use_nodes", True):
        for node in world.node_tree.nodes:
            if node.type == "BACKGROUND":
                color = np.array(node.inputs["Color"].default_value[:3], np.float32)
                strength = float(node.inputs["Strength"].default_value)
                img = _linked_image(node.inputs["Color"])
                env = _image_pixels(img) if img is not None else None
                return WorldArrays(color=color if env is None else np.ones(3, np.float32),
                                   envmap=None if env is None else env[..., :3].copy(),
                                   strength=strength, envmap_name=img.name if env is not None else "")
    return WorldArrays(color=np.array(world.color[:3], np.float32))


def can_have_role(ob) -> bool:
    """Geometry, or an empty that instances a collection (its instances take its role)."""
    return ob.type in GEOMETRY_TYPES or (ob.type == "EMPTY" and ob.instance_type == "COLLECTION")


def _role(inst, auto_targets: bool) -> str:
    """The core role of one depsgraph instance. An instance whose own role is Automatic takes
    the role of the empty that instances its collection; Automatic means Target while the
    scene's automatic targets are on, else None (drawn, not reflected)."""
    role = inst.object.original.glossy_planes.role
    parent = inst.parent.original if inst.is_instance and inst.parent is not None else None
    if role == "AUTO" and parent is not None and parent.type == "EMPTY":
        role = parent.glossy_planes.role
    if role == "AUTO":
        role = "TARGET" if auto_targets else "NONE"
    return {"REFLECTOR": ROLE_REFLECTOR, "TARGET": ROLE_TARGET}.get(role, ROLE_OTHER)


def _object_mesh(ob, inst, role: str, cache: dict, geometry) -> ObjectMesh:
    """object_mesh, or for an object (not an instance) that `geometry` (a viewport's
    core.viewport.GeometryCache) holds, its kept mesh with the matrix, role and materials read
    now."""
    if geometry is None or inst.is_instance:
        return object_mesh(ob, inst.matrix_world, role, cache)
    kept = geometry.entries.get(ob.original.name)
    looks = _looks(ob, cache)
    if kept is not None and (len(looks) != len(kept.looks) or
                             (kept.uvs is None and _shows_images(looks))):
        kept = None                   # read without the UVs or slots its materials now need
    if kept is None:
        kept = geometry.entries[ob.original.name] = object_mesh(ob, inst.matrix_world, role, cache)
        geometry.shown[ob.original.name] = kept
        geometry.read += 1
        return kept
    geometry.reused += 1
    matrix, surface = np.array(inst.matrix_world, np.float64), _surface(ob, role, cache)
    last = geometry.shown.get(ob.original.name)
    if last is not None and shows_as(last, kept, matrix, role, looks, surface):
        return last                   # as last time: its world-space meshes are kept too
    now = geometry.shown[ob.original.name] = replace(kept, matrix=matrix, role=role, looks=looks, **surface)
    return now


def read_scene(scene, depsgraph, camera: Optional[CameraArrays] = None, geometry=None) -> SceneArrays:
    """Everything the renderers need; SceneError with a message on bad input. `camera`
    replaces the scene camera (a viewport's view, core.camera.camera_from_view); `geometry`
    (core.viewport.GeometryCache) keeps objects' meshes between a viewport's reads.

    Every geometry the depsgraph yields counts, instances included: collection instances,
    geometry-nodes and particle instances, linked duplicates; curves, text, surfaces and
    metaballs as the meshes they evaluate to. Blender 5 yields a curve-like object twice,
    itself and the mesh it evaluates to as an instance of itself: only the mesh is read."""
    camera = camera if camera is not None else read_camera(scene)
    settings = scene.glossy_planes
    meshes: List[MeshArrays] = []
    for ob in scene.objects:
        role = ob.glossy_planes.role
        if role not in {"NONE", "AUTO"} and not can_have_role(ob):
            raise SceneError(f"'{ob.name}' is an object of type {ob.type.lower()}: only geometry "
                             f"can be a {role.lower()}")
    as_mesh = {inst.parent.original.name for inst in depsgraph.object_instances
               if inst.is_instance and inst.parent is not None and inst.object.type == "MESH"
               and inst.parent.original == inst.object.original}
    names, used = {}, set(scene.objects.keys())
    hidden_collections = _render_hidden_collections(scene)
    users = _collections_of_objects()
    objects, named, cache = [], [], {}
    for inst in depsgraph.object_instances:
        ob = inst.object
        if ob.type not in GEOMETRY_TYPES:
            continue
        orig = ob.original
        if not inst.is_instance and ob.type != "MESH" and orig.name in as_mesh:
            continue                  # read through the mesh it evaluates to
        # an instance is shown or hidden with its instancer (its source collection is
        # often hidden on purpose)
        owner = inst.parent.original if inst.is_instance and inst.parent is not None else orig
        if _hidden_for_render(owner, hidden_collections, users):
            continue
        explicit = orig.glossy_planes.role != "AUTO"
        role = _role(inst, settings.auto_targets)
        if owner == orig and not (inst.is_instance and orig.type == "MESH"):
            name = orig.name          # the object itself (a curve-like one through its mesh)
        else:
            # collection, particle and geometry-nodes instances: numbered, unique
            count = names.get(orig.name, 0)
            while True:
                count += 1
                name = f"{orig.name}.{count}"
                if name not in used:
                    break
            names[orig.name] = count
        used.add(name)
        objects.append(_object_mesh(ob, inst, role, cache, geometry))
        named.append((name, explicit))
    for (name, explicit), parts in zip(named, world_arrays(objects, cache, geometry)):
        for k, mesh in enumerate(parts):
            if mesh.triangle_count == 0 and not explicit:
                continue              # an automatic target with nothing to draw (a metaball's member)
            mesh.name = name if k == 0 else f"{name}/{mesh.texture_name or 'untextured'}"
            meshes.append(mesh)
    reflectors = [m for m in meshes if m.role == ROLE_REFLECTOR]
    if not reflectors:
        raise SceneError("no visible reflector: set an object's Glossy Planes role to Reflector")
    if all(m.triangle_count == 0 for m in reflectors):
        raise SceneError(f"reflector {', '.join(repr(m.name) for m in reflectors)} has no faces "
                         "(only vertices or edges): a reflector needs faces to reflect anything")
    if not any(m.role == ROLE_TARGET for m in meshes):
        raise SceneError("no visible target: set an object's Glossy Planes role to Target, or to "
                         "Automatic with the scene's Automatic targets on")
    world = read_world(scene)
    lighting, unlit_lights = read_lighting(scene, depsgraph, world,
                                           lambda ob: _hidden_for_render(ob, hidden_collections, users),
                                           _centre(meshes))
    return SceneArrays(camera, world, meshes, lighting, unlit_lights)
