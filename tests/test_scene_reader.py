"""The scene reader's geometry against closed forms: corner normals of a curved reflector
under a non-uniform scale are the ellipsoid's own normals (the inverse transpose of the
object's matrix, not the matrix itself)."""
import numpy as np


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
