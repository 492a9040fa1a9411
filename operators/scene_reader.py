"""The only place that walks bpy data: the evaluated scene → SceneArrays.

Meshes come from the evaluated depsgraph (modifiers applied in memory, never on the user's
objects), through foreach_get into numpy, triangulated and corner split. Nothing is written.
"""
from __future__ import annotations

import math
from typing import List, Optional

import bpy
import numpy as np

from ..core.image_io import srgb_to_linear
from ..core.scene_arrays import (ROLE_OTHER, ROLE_REFLECTOR, ROLE_TARGET, CameraArrays, MeshArrays,
                                 SceneArrays, WorldArrays)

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


def material_appearance(mat):
    """(rgb, image or None) of the radiance model (README, Radiance model) for one material: rgb is the
    constant colour, or with an image the factor it is multiplied by (an Emission's strength;
    a linked socket's own default colour is unused, as in Blender)."""
    if mat is None:
        return np.ones(3, np.float32), None
    if mat.node_tree is not None and getattr(mat, "use_nodes", True):
        nodes = mat.node_tree.nodes
        for node in nodes:
            if node.type == "BSDF_PRINCIPLED":
                sock = node.inputs["Base Color"]
                image = _linked_image(sock)
                rgb = np.ones(3) if image is not None else np.array(sock.default_value[:3])
                return rgb.astype(np.float32), image
        for node in nodes:
            if node.type == "EMISSION":
                sock = node.inputs["Color"]
                strength = node.inputs["Strength"].default_value
                image = _linked_image(sock)
                rgb = np.ones(3) if image is not None else np.array(sock.default_value[:3])
                return (rgb * strength).astype(np.float32), image
    return np.array(mat.diffuse_color[:3], np.float32), None


def _lights(depsgraph):
    """(kind, position, direction towards the light for suns, rgb power) of each light."""
    out = []
    for inst in depsgraph.object_instances:
        ob = inst.object
        if ob.type != "LIGHT":
            continue
        m = _matrix(inst.matrix_world)
        data = ob.data
        rgb = np.array(data.color[:3]) * data.energy
        if data.type == "SUN":
            # strength is irradiance (W/m²); a white Lambertian surface shows E / π
            out.append(("SUN", None, m[:3, 2] / np.linalg.norm(m[:3, 2]), rgb / math.pi))
        else:
            out.append(("POINT", m[:3, 3], None, rgb / (4 * math.pi * math.pi)))
    return out


def lambert_term(positions, normals, lights) -> np.ndarray:
    """Per corner Σ light · max(n·l, 0), no shadows: the radiance a white Lambertian surface
    shows, in Blender's radiometric convention (checked against Cycles in
    tests/test_cycles_oracle.py). Point lights: W / (4π²r²); suns: strength / π."""
    total = np.zeros((len(positions), 3), np.float32)
    for kind, pos, direction, rgb in lights:
        if kind == "SUN":
            cos = np.clip(normals @ direction, 0.0, None)
            total += cos[:, None] * rgb[None, :]
        else:
            d = pos - positions
            r2 = np.maximum(np.sum(d * d, axis=1), 1e-12)
            cos = np.clip(np.sum(normals * d, axis=1) / np.sqrt(r2), 0.0, None)
            total += (cos / r2)[:, None] * rgb[None, :]
    return total


def mesh_arrays(ob_eval, matrix_world, role: str, lights=None) -> List[MeshArrays]:
    """The object's triangles in world space, as one MeshArrays per image its material
    slots use (plus one for the slots without an image); a reflector is always one."""
    me = ob_eval.to_mesh()
    try:
        me.calc_loop_triangles()
        nt = len(me.loop_triangles)
        name = ob_eval.name
        if nt == 0:
            z = np.zeros((0, 3))
            return [MeshArrays(name, role, z, z.astype(np.float32), z.astype(np.float32))]
        tri_verts = np.empty(nt * 3, np.int32)
        me.loop_triangles.foreach_get("vertices", tri_verts)
        tri_loops = np.empty(nt * 3, np.int32)
        me.loop_triangles.foreach_get("loops", tri_loops)
        mat_index = np.empty(nt, np.int32)
        me.loop_triangles.foreach_get("material_index", mat_index)
        co = np.empty(len(me.vertices) * 3, np.float32)
        me.vertices.foreach_get("co", co)
        co = co.reshape(-1, 3).astype(np.float64)
        cn = np.empty(len(me.loops) * 3, np.float32)
        me.corner_normals.foreach_get("vector", cn)
        cn = cn.reshape(-1, 3)
        uvs = None
        if me.uv_layers.active is not None:
            uv_all = np.empty(len(me.loops) * 2, np.float32)
            me.uv_layers.active.data.foreach_get("uv", uv_all)
            uvs = uv_all.reshape(-1, 2)[tri_loops]
        m = _matrix(matrix_world)
        lin = m[:3, :3]
        pos = co[tri_verts] @ lin.T + m[:3, 3]
        try:
            nmat = np.linalg.inv(lin).T
        except np.linalg.LinAlgError:
            nmat = np.zeros((3, 3))
        nrm = cn[tri_loops].astype(np.float64) @ nmat.T
        ln = np.linalg.norm(nrm, axis=1, keepdims=True)
        nrm = np.where(ln > 1e-20, nrm / np.maximum(ln, 1e-300), 0.0)
        # Mirrored objects: keep front faces front by swapping the winding.
        flip = np.linalg.det(lin) < 0
        order = np.arange(nt * 3).reshape(-1, 3)
        if flip:
            order = order[:, [0, 2, 1]]
        order = order.ravel()
        pos, nrm = pos[order], nrm[order]
        if uvs is not None:
            uvs = uvs[order]
        shine = float(ob_eval.original.glossy_planes.shine)
        mats = [slot.material for slot in ob_eval.material_slots] or [None]
        looks = [material_appearance(mt) for mt in mats]
        slot = np.clip(mat_index, 0, len(looks) - 1)
        tri_color = np.array([rgb for rgb, _ in looks], np.float32)[slot]
        if role == ROLE_REFLECTOR:
            return [MeshArrays(name, role, pos, nrm.astype(np.float32),
                               np.repeat(tri_color, 3, axis=0), tint=looks[0][0], shine=shine)]
        # One part per image (and one for the slots without): a material per slot, each
        # with its own image. The Mitsuba export takes one texture per shape, so splitting
        # here serves both renderers.
        keys = [(img.name, tuple(np.round(rgb, 6))) if img is not None and uvs is not None else None
                for rgb, img in looks]
        parts = []
        pixels = {}
        for key in dict.fromkeys(keys[i] for i in np.unique(slot)):
            tris = np.flatnonzero(np.array([keys[i] == key for i in slot]))
            corners = (tris[:, None] * 3 + np.arange(3)).ravel()
            p, n = pos[corners], nrm[corners]
            if key is None:
                texture = None
                colors = np.repeat(tri_color[tris], 3, axis=0)
                if lights:
                    # Mitsuba's area emitter takes one texture: an image and a per-vertex
                    # Lambert factor cannot be multiplied there, so textured parts keep the
                    # image alone.
                    colors = colors * lambert_term(p, n, lights)
            else:
                rgb, image = looks[keys.index(key)]
                if image.name not in pixels:
                    pixels[image.name] = _image_pixels(image)
                texture = pixels[image.name]
                if texture is not None:
                    # the linked colour's multiplier (an Emission's strength) goes into the
                    # image, which both renderers read alone
                    texture = texture.copy()
                    texture[..., :3] *= rgb
                colors = np.ones((len(corners), 3), np.float32)
            parts.append(MeshArrays(name, role, p, n.astype(np.float32), colors.astype(np.float32),
                                    uvs=uvs[corners] if texture is not None else None, texture=texture,
                                    texture_name=image.name if texture is not None else "",
                                    shine=shine))
        return parts
    finally:
        ob_eval.to_mesh_clear()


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
    if data.type != "PERSP":
        raise SceneError(f"camera '{cam.name}' is {data.type.lower()}: only perspective cameras are supported")
    r = scene.render
    w = max(int(round(r.resolution_x * r.resolution_percentage / 100)), 1)
    h = max(int(round(r.resolution_y * r.resolution_percentage / 100)), 1)
    aspect = (w * r.pixel_aspect_x) / (h * r.pixel_aspect_y)
    fit = data.sensor_fit
    if fit == "AUTO":
        fit = "HORIZONTAL" if aspect >= 1 else "VERTICAL"
        sensor = data.sensor_width
    else:
        sensor = data.sensor_width if fit == "HORIZONTAL" else data.sensor_height
    half = math.atan(sensor / (2.0 * data.lens))
    fov_y = 2 * math.atan(math.tan(half) / aspect) if fit == "HORIZONTAL" else 2 * half
    m = _matrix(cam.matrix_world)
    rot = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0, keepdims=True)
    return CameraArrays(eye=m[:3, 3].copy(), rotation=rot, fov_y=fov_y, width=w, height=h,
                        clip_start=data.clip_start, clip_end=data.clip_end)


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


def read_scene(scene, depsgraph, camera: Optional[CameraArrays] = None) -> SceneArrays:
    """Everything the renderers need; SceneError with a message on bad input. `camera`
    replaces the scene camera (a viewport's view, core.camera.camera_from_view).

    Every geometry the depsgraph yields counts, instances included: collection instances,
    geometry-nodes and particle instances, linked duplicates; curves, text, surfaces and
    metaballs as the meshes they evaluate to. Blender 5 yields a curve-like object twice,
    itself and the mesh it evaluates to as an instance of itself: only the mesh is read."""
    camera = camera if camera is not None else read_camera(scene)
    settings = scene.glossy_planes
    lights = _lights(depsgraph) if settings.use_lights else None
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
        for k, mesh in enumerate(mesh_arrays(ob, inst.matrix_world.copy(), role, lights)):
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
    return SceneArrays(camera, read_world(scene), meshes)
