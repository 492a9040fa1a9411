"""The paper's per-vertex mode needs a reflector tessellated finely enough to interpolate over."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from ..camera import to_clip
from ..scene_arrays import CameraArrays, MeshArrays


# ------------------------------------------------------ per-vertex mode: a fine enough reflector
# The paper computes texture coordinates at the reflector's vertices and interpolates them,
# which assumes a reflector tessellated finely enough for the interpolation: the map from a
# surface point to where its ray crosses a plane is projective, not affine, so over a coarse
# triangle the interpolated coordinate drifts far from the true one (on a floor of two
# triangles the whole floor took a target's colour). Coarse reflector triangles are split in
# memory, never in the user's mesh, until no edge spans more than per_vertex_edge_angle(ψ)
# from the eye, where the interpolation is off by at most half a texel footprint.

# Splitting stops a whole level early rather than pass this many triangles per reflector.
PER_VERTEX_MAX_TRIANGLES = 400_000
PER_VERTEX_MAX_LEVELS = 20

# Each case of "which of the three edges are split" (bit k = edge k, from corner k to corner
# k+1) as triangles over the corners 0-2 and the edge midpoints 3-5, winding kept.
_SPLIT_CASES = {
    0: [(0, 1, 2)],
    1: [(0, 3, 2), (3, 1, 2)],
    2: [(0, 1, 4), (0, 4, 2)],
    4: [(0, 1, 5), (5, 1, 2)],
    3: [(3, 1, 4), (0, 3, 4), (0, 4, 2)],
    6: [(5, 4, 2), (0, 1, 4), (0, 4, 5)],
    5: [(0, 3, 5), (3, 1, 2), (3, 2, 5)],
    7: [(0, 3, 5), (3, 1, 4), (5, 4, 2), (3, 4, 5)],
}


def per_vertex_edge_angle(psi: float, tolerance: float = 0.5) -> float:
    """Largest angle, seen from the eye, that a reflector edge may span in per-vertex mode.

    Seen from the mirrored eye, a flat reflector maps onto a sample plane by a central
    projection. Interpolating it linearly along an edge that spans the angle α from the eye
    is off, at the edge's middle, by up to α / 4 of the edge's image on the plane, i.e. by
    α² / (4ψ) footprints w_i = 2 l_i tan(ψ/2) (the texel size of §4.2), whatever the
    plane's distance. Keeping that under `tolerance` footprints gives α = 2 sqrt(tolerance ψ)."""
    return 2.0 * math.sqrt(max(float(tolerance), 0.0) * max(float(psi), 1e-12))


def _edges_to_split(a: np.ndarray, b: np.ndarray, cam: CameraArrays, max_angle: float) -> np.ndarray:
    """(N,3) endpoints → bool (N,): the edge spans more than max_angle from the eye (at its
    nearest point, no nearer than the clip start) and is not wholly outside one frustum
    plane. A function of the unordered pair, evaluated both ways round and or-ed, so the two
    triangles sharing an edge always agree and the refined mesh has no T-junctions."""
    def one_way(p, q):
        d = q - p
        length2 = np.sum(d * d, axis=1)
        t = np.clip(np.sum((cam.eye - p) * d, axis=1) / np.maximum(length2, 1e-300), 0.0, 1.0)
        near = np.linalg.norm(p + t[:, None] * d - cam.eye, axis=1)
        near = np.maximum(near, max(float(cam.clip_start), 1e-9))
        return np.sqrt(length2) > max_angle * near
    if cam.orthographic:
        # parallel rays map a flat reflector onto a plane affinely: interpolation is exact
        split = np.zeros(len(a), bool)
    else:
        split = one_way(a, b) | one_way(b, a)
    ca, cb = to_clip(a, cam), to_clip(b, cam)
    outside = np.zeros(len(a), bool)
    for k, sign in ((0, 1), (0, -1), (1, 1), (1, -1), (2, 1), (2, -1)):
        outside |= (sign * ca[:, k] > ca[:, 3]) & (sign * cb[:, k] > cb[:, 3])
    return split & ~outside & np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)


def refine_for_per_vertex(mesh: MeshArrays, cam: CameraArrays, max_angle: float,
                          max_triangles: int = PER_VERTEX_MAX_TRIANGLES):
    """(mesh, levels used, capped): the mesh with its edges split, level by level, until none
    spans more than max_angle from the eye. Per-corner normals are interpolated and
    renormalised, colours and UVs interpolated; the input mesh is not modified."""
    pos = mesh.positions.reshape(-1, 3, 3).astype(np.float64)
    attrs = {"normals": mesh.normals.reshape(-1, 3, 3).astype(np.float64),
             "colors": mesh.colors.reshape(-1, 3, 3).astype(np.float64)}
    if mesh.uvs is not None:
        attrs["uvs"] = mesh.uvs.reshape(-1, 3, 2).astype(np.float64)
    levels, capped = 0, False
    for _ in range(PER_VERTEX_MAX_LEVELS):
        a, b = pos, np.roll(pos, -1, axis=1)          # edge k: corner k → corner k+1
        split = _edges_to_split(a.reshape(-1, 3), b.reshape(-1, 3), cam, max_angle).reshape(-1, 3)
        case = split[:, 0] * 1 + split[:, 1] * 2 + split[:, 2] * 4
        if not case.any():
            break
        counts = np.array([len(_SPLIT_CASES[c]) for c in range(8)])
        if int(counts[case].sum()) > max_triangles:
            capped = True
            break

        def six(x):
            mid = 0.5 * (x + np.roll(x, -1, axis=1))
            return np.concatenate([x, mid], axis=1)     # corners 0-2, midpoints of edges 0-2
        p6 = six(pos)
        a6 = {k: six(v) for k, v in attrs.items()}
        if "normals" in a6:
            n = a6["normals"][:, 3:]
            ln = np.linalg.norm(n, axis=2, keepdims=True)
            a6["normals"][:, 3:] = np.where(ln > 1e-12, n / np.maximum(ln, 1e-300), 0.0)
        out_p, out_a = [], {k: [] for k in attrs}
        for c, tris in _SPLIT_CASES.items():
            sel = np.nonzero(case == c)[0]
            if len(sel) == 0:
                continue
            idx = np.array(tris)
            out_p.append(p6[sel][:, idx].reshape(-1, 3, 3))
            for k in attrs:
                out_a[k].append(a6[k][sel][:, idx].reshape(-1, 3, a6[k].shape[2]))
        pos = np.concatenate(out_p)
        attrs = {k: np.concatenate(v) for k, v in out_a.items()}
        levels += 1
    if levels == 0:
        return mesh, 0, capped
    refined = replace(mesh, positions=pos.reshape(-1, 3),
                      normals=attrs["normals"].reshape(-1, 3).astype(np.float32),
                      colors=attrs["colors"].reshape(-1, 3).astype(np.float32),
                      uvs=attrs["uvs"].reshape(-1, 2).astype(np.float32) if "uvs" in attrs else None)
    return refined, levels, capped
