"""The scene as plain arrays: what the Blender glue hands to the planner, the GPU passes
and the Mitsuba export alike, so both renderers see the same numbers.

No bpy here. Positions are world space, float64. Every mesh is "corner split": vertex k of
triangle t is row 3*t + k, so per-corner normals, UVs and colours need no index buffer and
flat and smooth shading both survive.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from typing import List, Optional, Tuple

import numpy as np

from .envmap import envmap_uv
from .lights import Lighting

ROLE_REFLECTOR = "REFLECTOR"
ROLE_TARGET = "TARGET"
ROLE_OTHER = "NONE"


@dataclass
class MeshArrays:
    name: str
    role: str                       # ROLE_REFLECTOR, ROLE_TARGET or ROLE_OTHER
    positions: np.ndarray           # (3T, 3) float64, world space, corner split
    normals: np.ndarray             # (3T, 3) float32, world space, unit (zero if unknown)
    colors: np.ndarray              # (3T, 3) float32, linear RGB appearance per corner
    uvs: Optional[np.ndarray] = None         # (3T, 2) float32, when an image gives the appearance
    texture: Optional[np.ndarray] = None     # (H, W, 4) float32 linear RGBA, row 0 = bottom
    texture_name: str = ""                   # file-safe name of the image, for exports
    tint: np.ndarray = field(default_factory=lambda: np.ones(3, np.float32))  # reflector tint
    shine: float = 100.0                     # reflector Phong exponent
    emits: bool = False                      # an Emission material: unlit in a lit scene
    # A reflector's Principled BSDF, used by the lit model (the unlit one is metallic 1):
    # Metallic, and the dielectric part's Fresnel reflectance at normal incidence.
    metallic: float = 1.0
    f0: float = 0.04

    @property
    def triangle_count(self) -> int:
        return len(self.positions) // 3

    def triangles(self) -> np.ndarray:
        """(T, 3, 3) corner positions."""
        return self.positions.reshape(-1, 3, 3)

    def bounds(self):
        """World AABB as (lo, hi); None for an empty mesh. Computed once per positions array
        (planning asks for it many times; the arrays are never edited in place)."""
        if len(self.positions) == 0:
            return None
        key = id(self.positions)
        if getattr(self, "_bounds_of", None) != key:
            self.know_bounds(self.positions.min(axis=0), self.positions.max(axis=0))
        return self._bounds

    def know_bounds(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Set the AABB bounds() returns, computed elsewhere (for many meshes at once)."""
        self._bounds, self._bounds_of = (lo, hi), id(self.positions)

    def digest(self, *fields: str) -> str:
        """The fingerprints of these fields' arrays (None counts as absent), joined; each
        computed once per array the field holds: the arrays are never edited in place, and the
        viewport hands the same MeshArrays to frame after frame (the planner's memo, the
        slab keys and the lit model's key ask for them every frame)."""
        memo = self.__dict__.setdefault("_digests", {})
        parts = []
        for field in fields:
            a = getattr(self, field)
            kept = memo.get(field)
            if kept is None or kept[0] is not a:
                kept = memo[field] = (a, fingerprint(a))
            parts.append(kept[1])
        return "".join(parts)


def fingerprint(*arrays) -> str:
    """A digest of arrays' contents (None counts as absent): equal arrays, equal digests."""
    h = hashlib.blake2b(digest_size=16)
    for a in arrays:
        if a is None:
            h.update(b"-")
            continue
        a = np.ascontiguousarray(a)
        # dtype.str ('<f4'), not str(dtype): numpy's repr of a dtype costs tens of µs
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def face_cross(tris: np.ndarray) -> np.ndarray:
    """(T, 3) for (T, 3, 3) triangles: each one's edge cross product (b - a) × (c - a), along
    its face normal by the corners' winding and twice its area long."""
    return np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])


def box_distance(point: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The distance from `point` to the boxes [lo, hi] ((3,) or (n, 3) each; 0 inside)."""
    gap = np.maximum(np.maximum(np.asarray(lo) - point, np.asarray(point) - hi), 0.0)
    return np.sqrt((gap ** 2).sum(axis=-1))


def finite_bounds(meshes) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(indices (n,) of the meshes with a finite AABB, their lows (n, 3), their highs (n, 3)),
    checked in one numpy call for all of them."""
    boxes = [m.bounds() for m in meshes]
    have = [i for i, b in enumerate(boxes) if b is not None]
    if not have:
        return np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3))
    lo = np.array([boxes[i][0] for i in have], np.float64)
    hi = np.array([boxes[i][1] for i in have], np.float64)
    ok = np.isfinite(lo).all(axis=1) & np.isfinite(hi).all(axis=1)
    return np.asarray(have)[ok], lo[ok], hi[ok]


#: An orthographic camera is planned like a perspective one this high (radians) whose eye is
#: its view's height away, so that a thing looks as large in both and angles such as
#: Settings.psi keep their meaning: 2·atan(1/2), about 53°.
ORTHO_EQUIVALENT_FOV = 2.0 * math.atan(0.5)


@dataclass
class CameraArrays:
    eye: np.ndarray                 # (3,) float64 world position
    rotation: np.ndarray            # (3, 3) camera-to-world rotation; camera looks along -Z, up +Y
    fov_y: float                    # full vertical field of view, radians
    width: int                      # image size in pixels
    height: int
    clip_start: float = 0.01
    clip_end: float = 1000.0
    # Entries (0, 2) and (1, 2) of the projection: an off-centre frustum, as a camera's lens
    # shift or a viewport's panned camera view gives. The image centre looks along
    # (offset_x · tan(fov_x / 2), offset_y · tan(fov_y / 2), -1) in camera space.
    frustum_offset: Tuple[float, float] = (0.0, 0.0)
    # An orthographic camera's image height in world units (0: a perspective camera, whose
    # fov_y sets the view). Its rays run parallel along `forward` from the image plane
    # through `eye`; fov_y is then unused. The offset above moves the image in NDC units.
    ortho_height: float = 0.0
    # A pixel's width over its height (Blender's Pixel Aspect X / Y); the image's shape on
    # screen is width * pixel_aspect : height, as fov_y and ortho_height assume.
    pixel_aspect: float = 1.0

    @property
    def forward(self) -> np.ndarray:
        return -self.rotation[:, 2]

    @property
    def orthographic(self) -> bool:
        return self.ortho_height > 0.0

    @property
    def pixel_angle(self) -> float:
        """The angle one pixel subtends (Settings.psi's unit); an orthographic camera's is
        that of the perspective view ORTHO_EQUIVALENT_FOV high it is planned like."""
        return (ORTHO_EQUIVALENT_FOV if self.orthographic else self.fov_y) / self.height

    @property
    def aspect(self) -> float:
        """The image's width over its height as seen, not in pixels."""
        return self.width * self.pixel_aspect / self.height


@dataclass
class WorldArrays:
    """Constant colour, or an equirectangular map in Blender's convention (core/envmap.py:
    u = -atan2(d.y, d.x) / (2 pi) + 0.5, v = atan2(d.z, hypot(d.x, d.y)) / pi + 0.5),
    with v = 0 on row 0 (the bottom row, as Blender stores pixels)."""
    color: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    envmap: Optional[np.ndarray] = None      # (H, W, 3) float32 linear RGB, row 0 = bottom
    strength: float = 1.0
    envmap_name: str = ""

    @property
    def is_black(self) -> bool:
        return self.envmap is None and float(np.max(self.color) * self.strength) <= 0.0


@dataclass
class SceneArrays:
    camera: CameraArrays
    world: WorldArrays
    meshes: List[MeshArrays]
    # The lit model (core/lights.py): colours are albedos, shaded by these lights; None for
    # the unlit model, where every colour is the radiance a mesh shows.
    lighting: Optional[Lighting] = None
    # Lights an unlit render leaves out although the scene has them (Lighting Automatic with
    # only lights the lit model cannot take, such as non-finite ones, and a black world):
    # named in the stats.
    unlit_lights: Tuple[str, ...] = ()

    def by_role(self, role: str) -> List[MeshArrays]:
        return [m for m in self.meshes if m.role == role]

    @property
    def reflectors(self) -> List[MeshArrays]:
        return self.by_role(ROLE_REFLECTOR)

    @property
    def targets(self) -> List[MeshArrays]:
        return self.by_role(ROLE_TARGET)


def envmap_lookup_direction(d: np.ndarray):
    """(…,3) unit directions → (u, v) in [0,1] under WorldArrays' convention (core/envmap.py)."""
    return envmap_uv(d)


def phong_exponent_from_roughness(roughness: float) -> float:
    """Blender roughness r → Phong exponent of the mirror-centred lobe.

    Blender's microfacet alpha is r^2; Walter et al. (2007) match Beckmann alpha to a
    half-vector Blinn exponent n_h = 2 / alpha^2 - 2, and a mirror-centred lobe is about four
    times narrower in angle-squared than its half-vector lobe, so shine = n_h / 4 (the inverse
    of the Beckmann match alpha = sqrt(2 / (4 shine + 2))). Clamped to [0, 1e7]."""
    alpha = max(float(roughness), 1e-4) ** 2
    return float(min(max((2.0 / (alpha * alpha) - 2.0) / 4.0, 0.0), 1e7))


def beckmann_alpha_from_shine(shine: float) -> float:
    """The approximate Beckmann roughness for a Phong exponent (not the reference)."""
    return float(np.sqrt(2.0 / (4.0 * max(float(shine), 0.0) + 2.0)))
