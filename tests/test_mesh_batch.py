"""core/mesh_batch.py, the scene reader's batch of objects → world-space MeshArrays, against
each object transformed on its own by its matrix (positions), its inverse transpose (normals),
with its winding swapped under a negative determinant; and the grouping's box proxy."""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core.mesh_batch import ObjectMesh, world_meshes  # noqa: E402
from core.planning.grouping import box_triangles, group_proxy  # noqa: E402
from core.scene_arrays import ROLE_REFLECTOR, ROLE_TARGET, MeshArrays  # noqa: E402


def _tetra(name, role, matrix, looks=None, mat_index=None, uvs=False):
    co = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    faces = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    tri_verts = faces.ravel().astype(np.int32)
    tri_loops = np.arange(12, dtype=np.int32)
    normals = np.cross(co[faces[:, 1]] - co[faces[:, 0]], co[faces[:, 2]] - co[faces[:, 0]])
    normals = np.repeat(normals / np.linalg.norm(normals, axis=1, keepdims=True), 3, axis=0)
    return ObjectMesh(name, role, np.asarray(matrix, float), co, tri_verts, tri_loops,
                      np.zeros(4, np.int32) if mat_index is None else np.asarray(mat_index, np.int32),
                      normals.astype(np.float32),
                      np.random.default_rng(0).random((12, 2)).astype(np.float32) if uvs else None,
                      looks or [(np.array([0.2, 0.4, 0.6], np.float32), "")], shine=42.0)


def _matrix(rot_z, scale, t):
    c, s = np.cos(rot_z), np.sin(rot_z)
    m = np.eye(4)
    m[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag(scale)
    m[:3, 3] = t
    return m


def test_batch_matches_each_object_alone():
    mats = [_matrix(0.3, (2.0, 1.0, 0.5), (1, 2, 3)), _matrix(-1.1, (1.0, -1.0, 1.0), (0, 0, 0)),
            _matrix(0.0, (1.0, 1.0, 0.0), (5, 0, 0))]
    objs = [_tetra(f"T{k}", ROLE_TARGET, m) for k, m in enumerate(mats)]
    empty = ObjectMesh("E", ROLE_TARGET, np.eye(4), np.zeros((0, 3), np.float32), np.zeros(0, np.int32),
                       np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros((0, 3), np.float32), None,
                       [(np.ones(3, np.float32), "")])
    out = world_meshes(objs[:1] + [empty] + objs[1:], {})
    assert [len(o) for o in out] == [1, 1, 1, 1] and out[1][0].triangle_count == 0
    for o, (mesh,) in zip(objs, [out[0], out[2], out[3]]):
        m = o.matrix
        tris = o.co[o.tri_verts.reshape(-1, 3)].astype(float) @ m[:3, :3].T + m[:3, 3]
        det = np.linalg.det(m[:3, :3])
        if det < 0:
            tris = tris[:, [0, 2, 1]]
        assert np.allclose(mesh.triangles(), tris)
        # front faces stay front: the world normals point as the world winding does
        face = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        n = mesh.normals.reshape(-1, 3, 3)[:, 0]
        if det != 0:
            assert np.all(np.sum(face * n, axis=1) > 0)
            want = o.corner_normals[o.tri_loops] @ np.linalg.inv(m[:3, :3])
            want = (want / np.linalg.norm(want, axis=1, keepdims=True)).reshape(-1, 3, 3)
            if det < 0:
                want = want[:, [0, 2, 1]]
            assert np.allclose(mesh.normals.reshape(-1, 3, 3), want, atol=1e-6)
        else:
            assert np.all(mesh.normals == 0)       # a flattened object's normals are unknown
        assert np.allclose(mesh.colors, [0.2, 0.4, 0.6]) and mesh.shine == 42.0
        lo, hi = mesh.bounds()
        assert np.allclose(lo, tris.reshape(-1, 3).min(0)) and np.allclose(hi, tris.reshape(-1, 3).max(0))


def test_slots_images_reflector_and_emission():
    red, img = (np.array([1.0, 0, 0], np.float32), ""), (np.array([2.0, 2.0, 2.0], np.float32), "Img")
    tex = np.full((2, 2, 4), 0.5, np.float32)
    target = _tetra("T", ROLE_TARGET, np.eye(4), looks=[red, img], mat_index=[0, 1, 1, 5], uvs=True)
    target.emits = True
    refl = _tetra("R", ROLE_REFLECTOR, np.eye(4), looks=[red, img], mat_index=[1, 1, 1, 1], uvs=True)
    refl.emits = True
    (t_parts, r_parts) = world_meshes([target, refl], {"Img": tex})
    # slot 5 does not exist: clamped to the last slot, as Blender draws it
    plain, textured = t_parts
    assert plain.texture is None and plain.triangle_count == 1 and np.allclose(plain.colors, [1.0, 0, 0])
    assert plain.emits and textured.emits and not r_parts[0].emits   # a reflector never emits
    assert textured.triangle_count == 3 and textured.texture_name == "Img"
    assert np.allclose(textured.texture[..., :3], 1.0) and np.allclose(textured.colors, 1.0)
    assert np.allclose(textured.uvs, target.uvs[target.tri_loops[3:]])
    (r,) = r_parts                                    # a reflector is one mesh, tinted
    assert r.triangle_count == 4 and np.allclose(r.tint, red[0]) and np.allclose(r.colors, 2.0)
    # an image missing from the textures (no pixels) leaves the slot its constant colour
    (t_only,), = [world_meshes([_tetra("T", ROLE_TARGET, np.eye(4), looks=[img], uvs=True)], {})[0]]
    assert t_only.texture is None and np.allclose(t_only.colors, 2.0)


def test_group_proxy_holds_its_members():
    a = MeshArrays("a", ROLE_TARGET, np.random.default_rng(1).random((30, 3)), np.zeros((30, 3), np.float32),
                   np.zeros((30, 3), np.float32))
    b = MeshArrays("b", ROLE_TARGET, np.random.default_rng(2).random((9, 3)) + 4.0, np.zeros((9, 3), np.float32),
                   np.zeros((9, 3), np.float32))
    proxy = group_proxy("g", [a, b])
    assert proxy.triangle_count == 24
    assert np.allclose(proxy.bounds()[0], np.minimum(a.bounds()[0], b.bounds()[0]))
    assert np.allclose(proxy.bounds()[1], np.maximum(a.bounds()[1], b.bounds()[1]))
    # every face of the unit box: 12 triangles of non-zero area, two per face, outward
    tris = box_triangles(np.zeros((1, 3)), np.ones((1, 3)))
    normal = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    centre = tris.mean(axis=1) - 0.5
    assert np.all(np.sum(normal * centre, axis=1) > 0)
    assert sorted(map(tuple, np.round(normal / np.linalg.norm(normal, axis=1, keepdims=True)).astype(int))) == \
        sorted([v for v in [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)] for _ in range(2)])
