"""The scene reader's geometry against closed forms: corner normals of a curved reflector
under a non-uniform scale are the ellipsoid's own normals (the inverse transpose of the
object's matrix, not the matrix itself); a reflector's shine follows its material's Roughness
until set by hand."""
import numpy as np
import pytest


def test_ellipsoid_normals_under_non_uniform_scale(bpy_empty):
    import bpy
    from glossy_planes.core.scene_arrays import ROLE_REFLECTOR
    from glossy_planes.operators import scene_reader
    bpy.ops.mesh.primitive_uv_sphere_add(segments=32, ring_count=16, radius=1.0, location=(0.5, -0.2, 1.0))
    ob = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    ob.scale = (2.0, 1.0, 0.5)
    ob.rotation_euler = (0.3, 0.0, 0.7)
    bpy.context.view_layer.update()
    dg = bpy.context.evaluated_depsgraph_get()
    mesh = scene_reader.mesh_arrays(ob.evaluated_get(dg), ob.matrix_world.copy(), ROLE_REFLECTOR)[0]
    # world point p = R S q + t with |q| = 1: the surface normal is R S⁻¹ q (q = S⁻¹ Rᵀ (p - t))
    m = np.array(ob.matrix_world)
    rot = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0)
    s = np.array([2.0, 1.0, 0.5])
    q = ((mesh.positions - m[:3, 3]) @ rot) / s
    want = (q / s) @ rot.T
    want /= np.linalg.norm(want, axis=1, keepdims=True)
    cos = np.sum(want * mesh.normals, axis=1)
    # measured 0.20° at most: Blender's smooth normals of a 32 × 16 UV sphere are its faces'
    # weighted mean, not exactly the sphere's; the bound is 0.5°
    assert np.degrees(np.arccos(np.clip(cos.min(), -1, 1))) < 0.5, cos.min()
    # the matrix itself (not its inverse transpose) would tilt them by up to about 30°
    wrong = (q * s) @ rot.T
    wrong /= np.linalg.norm(wrong, axis=1, keepdims=True)
    assert np.degrees(np.arccos(np.clip(np.sum(wrong * want, axis=1).min(), -1, 1))) > 20.0


def test_shine_follows_roughness_until_set_by_hand(bpy_empty):
    """A reflector's shine follows its material's Principled Roughness, live, as Blender's
    engines follow it; setting Shine makes it the override, and the operator hands the lobe
    back to the material."""
    import bpy
    from glossy_planes.core.scene_arrays import ROLE_REFLECTOR, phong_exponent_from_roughness
    from glossy_planes.operators import scene_reader
    from glossy_planes.operators.scene_builders import principled_material
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    ob = bpy.context.active_object
    ob.data.materials.append(principled_material("Glossy", (0.8, 0.8, 0.8), roughness=0.25, metallic=1.0))
    ob.glossy_planes.role = "REFLECTOR"
    bsdf = next(n for n in ob.active_material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")

    def shine():
        dg = bpy.context.evaluated_depsgraph_get()
        return scene_reader.mesh_arrays(ob.evaluated_get(dg), ob.matrix_world.copy(), ROLE_REFLECTOR)[0].shine
    assert ob.glossy_planes.shine_source == "MATERIAL"
    assert shine() == pytest.approx(phong_exponent_from_roughness(0.25))
    bsdf.inputs["Roughness"].default_value = 0.6              # live: no button to press
    bpy.context.view_layer.update()
    assert shine() == pytest.approx(phong_exponent_from_roughness(0.6))
    ob.glossy_planes.shine = 321.0                            # by hand: the override
    assert ob.glossy_planes.shine_source == "MANUAL" and shine() == pytest.approx(321.0)
    bpy.context.view_layer.objects.active = ob
    assert bpy.ops.glossy_planes.shine_from_roughness() == {"FINISHED"}
    assert ob.glossy_planes.shine_source == "MATERIAL"
    assert shine() == pytest.approx(phong_exponent_from_roughness(0.6))
    ob.active_material = None                                 # no material: Shine itself
    ob.data.materials.clear()
    assert shine() == pytest.approx(ob.glossy_planes.shine)


def test_light_sizes_are_read(bpy_empty):
    """A point light's Radius is its size (metres), a sun's Angle its angular radius as a
    tangent; both seen from the scene's centre, where a tiny one is dropped."""
    import math
    import bpy
    import numpy as np
    from glossy_planes.operators.scene_reader import read_lights
    for kind, setup in (("POINT", lambda d: setattr(d, "shadow_soft_size", 0.25)),
                        ("SUN", lambda d: setattr(d, "angle", math.radians(10.0)))):
        data = bpy.data.lights.new(kind, kind)
        setup(data)
        lamp = bpy.data.objects.new(kind, data)
        lamp.location = (0.0, 0.0, 3.0)
        bpy.context.scene.collection.objects.link(lamp)
    bpy.context.view_layer.update()
    found, _ = read_lights(bpy.context.evaluated_depsgraph_get(), centre=np.zeros(3))
    sizes = {light.name: light.size for light in found}
    assert sizes == pytest.approx({"POINT": 0.25, "SUN": math.tan(math.radians(5.0))})
    bpy.data.lights["POINT"].shadow_soft_size = 0.01          # 0.01 / 3 m: under SOFT_MIN_TAN
    bpy.context.view_layer.update()
    found, _ = read_lights(bpy.context.evaluated_depsgraph_get(), centre=np.zeros(3))
    assert {light.name: light.size for light in found}["POINT"] == 0.0


def test_area_light_power_follows_normalize_and_exposure(bpy_empty):
    """An area light's colour is rgb · W / π² (core/lights.py); with Normalize off Blender's
    power is per unit area (times the light's area, 2 × 0.5 m scaled by 2 in x: 2 m²), and
    Exposure multiplies every light's power by 2^exposure, as Cycles takes them."""
    import math
    import bpy
    from glossy_planes.operators.scene_reader import read_lights
    data = bpy.data.lights.new("Panel", "AREA")
    data.shape, data.size, data.size_y, data.energy = "RECTANGLE", 2.0, 0.5, 10.0
    lamp = bpy.data.objects.new("Panel", data)
    lamp.scale = (2.0, 1.0, 1.0)
    bpy.context.scene.collection.objects.link(lamp)
    bpy.context.view_layer.update()

    def colour():
        found, _ = read_lights(bpy.context.evaluated_depsgraph_get())
        return found[0].color[0]

    assert colour() == pytest.approx(10.0 / math.pi ** 2)
    data.normalize = False
    assert colour() == pytest.approx(10.0 * 2.0 / math.pi ** 2)
    # Spread is not modelled: a narrower one is recorded, and named in the stats
    from glossy_planes.core import lights, stats
    found, _ = read_lights(bpy.context.evaluated_depsgraph_get())
    assert lights.Lighting(tuple(found)).stats()["spread_ignored"] == []
    data.spread = math.radians(40.0)
    found, _ = read_lights(bpy.context.evaluated_depsgraph_get())
    assert found[0].spread == pytest.approx(math.radians(40.0))
    lit = lights.Lighting(tuple(found))
    assert lit.stats()["spread_ignored"] == ["Panel"]
    assert any("Spread ignored" in line and "Panel" in line
               for line in stats.summary_lines({"lighting": lit.stats()}))
    data.normalize, data.exposure = True, 1.0
    assert colour() == pytest.approx(20.0 / math.pi ** 2)


def test_linked_duplicates_share_one_copy_and_keep_their_own_geometry(bpy_empty):
    """Objects sharing one mesh are copied out once per read, and each is still placed by
    its own matrix; one of them with a modifier (its own evaluated mesh) keeps its own
    triangles, and one whose object-linked material shows an image gets its UVs."""
    import bpy
    from glossy_planes.operators import scene_reader
    bpy.ops.mesh.primitive_plane_add(size=8.0)
    bpy.context.active_object.glossy_planes.role = "REFLECTOR"
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(0.0, 0.0, 0.5))
    first = bpy.context.active_object
    first.name = "A"
    first.data.materials.append(bpy.data.materials.new("Plain"))
    copies = []
    for k, (name, x) in enumerate((("B", 1.5), ("C", -1.5), ("D", 0.0))):
        ob = first.copy()                      # a linked duplicate: the same mesh data
        ob.name, ob.location = name, (x, 1.0 + k, 0.5)
        bpy.context.scene.collection.objects.link(ob)
        copies.append(ob)
    array = copies[1].modifiers.new("Array", "ARRAY")
    array.count = 2
    image = bpy.data.images.new("Checker", 4, 4)
    mat = bpy.data.materials.new("Textured")
    mat.use_nodes = True
    tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    mat.node_tree.links.new(tex.outputs["Color"], mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"])
    copies[2].material_slots[0].link = "OBJECT"
    copies[2].material_slots[0].material = mat
    bpy.ops.object.camera_add(location=(0.0, -8.0, 4.0), rotation=(1.1, 0.0, 0.0))
    bpy.context.scene.camera = bpy.context.active_object
    bpy.context.view_layer.update()
    arrays = scene_reader.read_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get())
    by_name = {m.name.split("/")[0]: m for m in arrays.targets}
    assert by_name["A"].triangle_count == by_name["B"].triangle_count == 12
    assert by_name["C"].triangle_count == 24                 # the Array's own mesh
    for ob in (first, copies[0], copies[1]):
        mesh = by_name[ob.name]
        lo, hi = mesh.bounds()
        want = np.array(ob.matrix_world.translation)
        if ob is copies[1]:
            want[0] += 0.25                   # two cubes side by side: their middle
        assert np.allclose((lo + hi) / 2, want, atol=1e-5), (ob.name, lo, hi)
    assert by_name["D"].uvs is not None and by_name["A"].uvs is None
