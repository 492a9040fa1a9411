"""Meshes and cameras of the planning tests, worked out by hand. Plain numpy, no Blender."""
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core.scene_arrays import CameraArrays, MeshArrays  # noqa: E402


def box_mesh(name, lo, hi, role="TARGET"):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tris = []
    for a, b, cc, d in faces:
        tris += [(a, b, cc), (a, cc, d)]
    pos = c[np.array(tris).ravel()]
    return MeshArrays(name, role, pos, np.zeros_like(pos, np.float32), np.ones_like(pos, np.float32))


def sphere_mesh(center, radius, rings=24, segments=48, shine=300.0):
    """A UV sphere reflector with smooth normals."""
    c = np.asarray(center, float)
    th = np.linspace(0, math.pi, rings + 1)
    ph = np.linspace(0, 2 * math.pi, segments + 1)
    n = np.stack([np.sin(th)[:, None] * np.cos(ph)[None], np.sin(th)[:, None] * np.sin(ph)[None],
                  np.repeat(np.cos(th)[:, None], segments + 1, 1)], -1)
    tris = []
    for i in range(rings):
        for j in range(segments):
            a, b, cc, d = n[i, j], n[i + 1, j], n[i + 1, j + 1], n[i, j + 1]
            tris += [(a, b, cc), (a, cc, d)]
    nrm = np.array(tris).reshape(-1, 3)
    return MeshArrays("Ball", "REFLECTOR", c + radius * nrm, nrm.astype(np.float32),
                      np.ones_like(nrm, np.float32), shine=shine)


def floor_mesh(size=4.0, z=0.0):
    s = size / 2
    pos = np.array([[-s, -s, z], [s, -s, z], [s, s, z], [-s, -s, z], [s, s, z], [-s, s, z]], float)
    nrm = np.tile([0, 0, 1], (6, 1)).astype(np.float32)
    return MeshArrays("Floor", "REFLECTOR", pos, nrm, np.ones_like(nrm), shine=100.0)


def look_at(eye, target, width=100, height=100, fov_y=math.radians(50)):
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    f = target - eye
    f /= np.linalg.norm(f)
    up = np.array([0.0, 0.0, 1.0])
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    rot = np.stack([r, u, -f], axis=1)
    return CameraArrays(eye, rot, fov_y, width, height, 0.01, 100.0)
