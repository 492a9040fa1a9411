"""Object-space meshes, as Blender stores them, → world-space MeshArrays, for all objects at once.

No bpy here: the scene reader copies each evaluated mesh's arrays out of Blender (one
`foreach_get` per array) into an ObjectMesh, and `world_meshes` transforms, triangulates and
corner-splits them together, with one numpy call per step over every object. A thousand
small objects then cost a thousand copies, not a thousand rounds of small numpy calls.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .scene_arrays import ROLE_REFLECTOR, MeshArrays

# (rgb, image name or "") of one material slot: rgb is the constant colour, or with an image
# the factor it is multiplied by (scene_reader.material_appearance)
Look = Tuple[np.ndarray, str]


@dataclass
class ObjectMesh:
    """One evaluated object's mesh as Blender stores it, in object space."""
    name: str
    role: str
    matrix: np.ndarray                # (4, 4) float64 object-to-world
    co: np.ndarray                    # (V, 3) float32 vertex positions
    tri_verts: np.ndarray             # (3T,) int32 vertex of each triangle corner
    tri_loops: np.ndarray             # (3T,) int32 loop (face corner) of each triangle corner
    mat_index: np.ndarray             # (T,) int32 material slot of each triangle
    corner_normals: np.ndarray        # (L, 3) float32 per loop, object space
    uvs: Optional[np.ndarray]         # (L, 2) float32 per loop, the active UV map; None without one
    looks: List[Look]                 # per material slot (at least one)
    shine: float = 100.0
    emits: bool = False               # every slot's material is an Emission shader
    metallic: float = 1.0             # a reflector's Principled Metallic (first slot)
    f0: float = 0.04                  # ... and its dielectric Fresnel at normal incidence

    @property
    def triangle_count(self) -> int:
        return len(self.mat_index)


#: ObjectMesh's arrays copied out of Blender
ARRAY_FIELDS = ("co", "tri_verts", "tri_loops", "mat_index", "corner_normals", "uvs")


def shows_as(last: ObjectMesh, kept: ObjectMesh, matrix: np.ndarray, role: str,
             looks: List[Look], surface: dict) -> bool:
    """Whether `last` is `kept`'s mesh (its very arrays) with this matrix, role, looks and
    surface values (shine, emits, ...): then it gives the same world-space meshes."""
    return (all(getattr(last, f) is getattr(kept, f) for f in ARRAY_FIELDS)
            and last.matrix.tobytes() == matrix.tobytes() and last.role == role
            and all(getattr(last, k) == v for k, v in surface.items())
            and looks_key(last.looks) == looks_key(looks))


def looks_key(looks: List[Look]) -> tuple:
    """A comparable value of an object's slots' looks."""
    return tuple((np.asarray(rgb, np.float32).tobytes(), image) for rgb, image in looks)


def _offsets(counts) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)


def _cofactors(lin: np.ndarray):
    """(cofactor matrices (N, 3, 3), determinants (N,)) of (N, 3, 3) matrices in closed form:
    cof(M)'s columns are the cross products of M's, and cof(M) = det(M) M⁻ᵀ (numpy's batched
    inv and det factor each 3 x 3 apart, most of reading a thousand objects' matrices)."""
    a, b, c = lin[:, :, 0], lin[:, :, 1], lin[:, :, 2]
    cof = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], axis=2)
    return cof, np.einsum("ij,ij->i", a, cof[:, :, 0])


def _normal_matrices(cof: np.ndarray, det: np.ndarray) -> np.ndarray:
    """(N, 3, 3) inverse transposes (from _cofactors), each divided by its largest entry
    (normals are unit after the map, and so float32 holds them at any object scale); zero
    for a singular matrix (its normals are unknown)."""
    ok = np.isfinite(det) & (det != 0.0) & np.isfinite(cof).all(axis=(1, 2))
    inv = np.where(ok[:, None, None], cof * np.sign(np.where(ok, det, 1.0))[:, None, None], 0.0)
    peak = np.abs(inv).max(axis=(1, 2), keepdims=True)
    return inv / np.where(peak > 0.0, peak, 1.0)          # a singular matrix's zeros stay zero


def _mapped(parts: Sequence[np.ndarray], lin: np.ndarray, dtype, shift=None) -> np.ndarray:
    """The rows of every parts[j] mapped by lin[j] (plus shift[j]), concatenated: parts of
    one length (a thousand copies of one mesh) in one batched matmul, any other in a small
    matmul of its own (cheaper than gathering a 3 x 3 matrix for every row)."""
    out = np.empty((sum(len(p) for p in parts), 3), dtype)
    mats = np.ascontiguousarray(np.transpose(lin, (0, 2, 1)), dtype)
    start = _offsets([len(p) for p in parts])
    by_length: dict = {}
    for j, p in enumerate(parts):
        by_length.setdefault(len(p), []).append(j)
    for n, js in by_length.items():
        js = np.asarray(js)
        if len(js) == 1:
            rows = slice(start[js[0]], start[js[0]] + n)
            mapped = parts[js[0]].astype(dtype, copy=False) @ mats[js[0]]
        else:
            rows = (start[js][:, None] + np.arange(n)).ravel()
            mapped = np.matmul(np.stack([parts[j] for j in js]).astype(dtype, copy=False), mats[js])
        if shift is not None:
            mapped += shift[js][:, None, :] if len(js) > 1 else shift[js[0]]
        out[rows] = mapped.reshape(-1, 3)
    return out


def world_meshes(objects: Sequence[ObjectMesh], textures: Dict[str, np.ndarray]
                 ) -> List[List[MeshArrays]]:
    """Per object its MeshArrays, world space, corner split: one per image its used slots
    show (and one for the slots without an image); a reflector is always one. Positions
    map by the object's matrix, normals by its inverse transpose; a mirrored object (negative
    determinant) has its winding swapped so front faces stay front. `textures` holds the
    pixels of each image a slot names (scene_reader._image_pixels); a slot whose image is
    missing from it, or an object without UVs, shows its constant colour."""
    out: List[List[MeshArrays]] = [[] for _ in objects]
    full = [k for k, o in enumerate(objects) if o.triangle_count > 0]
    for k, o in enumerate(objects):
        if o.triangle_count == 0:
            z = np.zeros((0, 3))
            out[k] = [MeshArrays(o.name, o.role, z, z.astype(np.float32), z.astype(np.float32))]
    if not full:
        return out
    objs = [objects[k] for k in full]
    n_vert = [len(o.co) for o in objs]
    n_loop = [len(o.corner_normals) for o in objs]
    n_tri = [o.triangle_count for o in objs]
    vert0, loop0, tri0 = _offsets(n_vert), _offsets(n_loop), _offsets(n_tri)
    ids = np.arange(len(objs))
    tri_owner = np.repeat(ids, n_tri)
    corner_owner = np.repeat(tri_owner, 3)

    m = np.stack([np.asarray(o.matrix, np.float64) for o in objs])
    lin = m[:, :3, :3]
    world_co = _mapped([o.co for o in objs], lin, np.float64, m[:, :3, 3])
    cof, det = _cofactors(lin)
    world_cn = _mapped([o.corner_normals for o in objs], _normal_matrices(cof, det), np.float32)

    verts = np.concatenate([o.tri_verts for o in objs]) + vert0[corner_owner]
    loops = np.concatenate([o.tri_loops for o in objs]) + loop0[corner_owner]
    # Mirrored objects: keep front faces front by swapping the winding.
    flipped = (det < 0)[tri_owner]
    if flipped.any():
        order = np.arange(3 * int(tri0[-1])).reshape(-1, 3)
        order[flipped] = order[flipped][:, [0, 2, 1]]
        verts, loops = verts[order.ravel()], loops[order.ravel()]
    pos = world_co[verts]
    nrm = world_cn[loops]
    ln = np.sqrt(np.einsum("ij,ij->i", nrm, nrm))[:, None]
    nrm = np.where(ln > 1e-20, nrm / np.where(ln > 1e-20, ln, 1.0), 0.0).astype(np.float32)

    n_look = [len(o.looks) for o in objs]
    look0 = _offsets(n_look)
    table = np.array([rgb for o in objs for rgb, _ in o.looks], np.float32).reshape(-1, 3)
    mat_index = np.concatenate([o.mat_index for o in objs])
    slot = np.clip(mat_index, 0, np.repeat(np.asarray(n_look) - 1, n_tri))
    colors = np.repeat(table[slot + look0[tri_owner]], 3, axis=0)
    uv_all = None
    if any(o.uvs is not None for o in objs):
        uv_all = np.concatenate([o.uvs if o.uvs is not None else np.zeros((n, 2), np.float32)
                                 for o, n in zip(objs, n_loop)])[loops]
    starts = 3 * tri0[:-1]
    lows, highs = np.minimum.reduceat(pos, starts), np.maximum.reduceat(pos, starts)

    for j, (k, o) in enumerate(zip(full, objs)):
        c0, c1 = 3 * int(tri0[j]), 3 * int(tri0[j + 1])
        if o.role == ROLE_REFLECTOR:
            out[k] = [MeshArrays(o.name, o.role, pos[c0:c1], nrm[c0:c1], colors[c0:c1],
                                 tint=o.looks[0][0], shine=o.shine, metallic=o.metallic, f0=o.f0)]
            continue
        # One part per image (and one for the slots without): a material per slot, each
        # with its own image. The Mitsuba export takes one texture per shape, so splitting
        # here serves both renderers.
        keys = [(image, tuple(np.round(rgb, 6))) if image in textures and o.uvs is not None
                else None for rgb, image in o.looks] if textures else None
        if keys is None or all(key is None for key in keys):
            out[k] = [MeshArrays(o.name, o.role, pos[c0:c1], nrm[c0:c1], colors[c0:c1], shine=o.shine)]
            out[k][0].know_bounds(lows[j], highs[j])
            continue
        own_slot = slot[tri0[j]:tri0[j + 1]]
        out[k] = [_image_part(o, key, keys, own_slot, c0, pos, nrm, colors, uv_all, textures)
                  for key in dict.fromkeys(keys[i] for i in np.unique(own_slot))]
    for k in full:
        for mesh in out[k]:
            mesh.emits = objects[k].emits and mesh.role != ROLE_REFLECTOR
    return out


def _image_part(o: ObjectMesh, key, keys, own_slot, c0, pos, nrm, colors, uv_all, textures) -> MeshArrays:
    """The triangles of object `o` whose slots share `key` (an image and its factor, or None)."""
    tris = np.flatnonzero(np.array([keys[i] == key for i in own_slot]))
    corners = c0 + (tris[:, None] * 3 + np.arange(3)).ravel()
    if key is None:
        return MeshArrays(o.name, o.role, pos[corners], nrm[corners], colors[corners], shine=o.shine)
    image, _ = key
    rgb = o.looks[keys.index(key)][0]
    # the linked colour's multiplier (an Emission's strength) goes into the image, which both
    # renderers read alone
    texture = textures[image].copy()
    texture[..., :3] *= rgb
    return MeshArrays(o.name, o.role, pos[corners], nrm[corners],
                      np.ones((len(corners), 3), np.float32), uvs=uv_all[corners], texture=texture,
                      texture_name=image, shine=o.shine)
