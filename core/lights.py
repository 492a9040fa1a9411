"""Direct light of the lit radiance model, as plain arrays (no bpy).

In a lit scene a target's appearance is its albedo (Base Color), and the radiance it shows is

    L = albedo * (ambient + sum_i color_i * falloff_i(x, n) * visibility_i(x))

with, for a white Lambertian surface in Blender's radiometric convention (checked against
Cycles in tests/test_cycles_oracle.py):
- SUN:   color = rgb * strength / pi,     falloff = max(n . d, 0)        (d towards the sun)
- POINT: color = rgb * power / (4 pi^2),  falloff = max(n . l, 0) / r^2  (l towards the light)
- SPOT:  a point light times Blender's cone: smoothstep((cos a - cos_half) * spot_smooth),
         a the angle between the spot's axis and the direction to the point.
- AREA:  a one-sided Lambertian emitter (rectangle or ellipse) of power P: the integral over
         its surface y of rgb * P / (pi^2 A) * max(n . l, 0) max(-d . l, 0) / r^2 dA(y)
         (d the way it shines), so color = rgb * P / pi^2 and the falloff is that integral's
         mean. The ground truth integrates it (a random point per sample); the GPU sums it
         at AREA_SAMPLES_PER_SIDE² strata (light_samples), each a light with a shadow map.
A reflector the camera sees shows each light in its lobe, a highlight: pi * color * (f cos)
towards the light, times the same visibility and, for point, spot and area lights, 1 / r^2 and
the cone or the emitter's cosine (f cos is the reflector's lobe: (shine + 1) / (2 pi) * max(p . l, 0)^shine weighted by
its Fresnel, groundtruth/phong_plugin.py). A light whose Glossy ray visibility is off has none.
`visibility` is 1 where nothing lies between x and the light (a shadow map in the fast
renderer, a shadow ray in the ground truth), and `ambient` is the world's radiance seen by a
Lambertian surface of normal n, unoccluded: a constant world's colour, or for an environment
map A(n) = (1/pi) ∫ L(w) max(n . w, 0) dw, which the GPU interpolates from a table of it
(envmap_ambient_map, summed over the map's texels) and the ground truth estimates by a
cosine-weighted direction per sample. An Emission material emits its
colour unlit. The GPU passes (gpu_passes/shadows.py) and the Mitsuba integrator
(groundtruth/phong_plugin.py) both take a Lighting, so they compute the same numbers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import List, Optional, Tuple

import numpy as np

from .envmap import envmap_direction

KIND_SUN, KIND_POINT, KIND_SPOT, KIND_AREA = 0, 1, 2, 3
KINDS = {"SUN": KIND_SUN, "POINT": KIND_POINT, "SPOT": KIND_SPOT, "AREA": KIND_AREA}
# Lights one render shades with (the shaders' uniform block holds this many); an area light
# takes AREA_SAMPLES_PER_SIDE² of them.
MAX_LIGHTS = 8
AREA_SAMPLES_PER_SIDE = 2


@dataclass(frozen=True)
class Light:
    name: str
    kind: int                        # KIND_SUN, KIND_POINT, KIND_SPOT or KIND_AREA
    color: np.ndarray                # (3,) the factor of the falloff (module docstring)
    position: np.ndarray             # (3,) float64 world position (point, spot, area centre)
    direction: np.ndarray            # (3,) unit: towards the sun; the way a spot or area shines
    spot_cos: float = -1.0           # cos of a spot's half angle
    spot_smooth: float = math.inf    # 1 / ((1 - spot_cos) * blend); inf for a hard edge
    shadow: bool = True              # the light casts shadows (Blender's light "Shadow")
    highlight: bool = True           # reflectors show it in their lobe (its Glossy visibility)
    # AREA: half its sides as vectors from its centre (`position`); an ellipse or a disk
    # inscribed in that rectangle where `disk`. Zero for a point (an area light's sample).
    half_u: np.ndarray = field(default_factory=lambda: np.zeros(3))
    half_v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    disk: bool = False
    # The light's size, for soft shadows: a point or spot light's radius (Blender's Radius),
    # a sun's angular radius as its tangent (Blender's Angle / 2); 0: hard shadows.
    size: float = 0.0
    # A sample of a light with a size or an area (light_samples): the radius of its stratum
    # in the same units (an area's in metres), by which the GPU blurs its shadow's edge; and
    # a spot's sample its offset from the spot's centre, (t, b) in _frame(direction): its
    # cone is the spot's, from the centre.
    stratum: float = 0.0
    offset: Tuple[float, float] = (0.0, 0.0)
    # a light with a size that fitting took hard, the slots being taken (named in the stats)
    hardened: bool = False
    # AREA: Blender's Spread (the emission cone's full angle, radians); the model, as the
    # ground truth's area emitter, shines over the whole half space (π), and the stats name
    # every light whose Spread is narrower
    spread: float = math.pi

    @property
    def soft(self) -> bool:
        return self.kind != KIND_AREA and self.size > 0.0

    @property
    def slots(self) -> int:
        """Lights of the shaders' block it takes (light_samples)."""
        if self.soft or (self.kind == KIND_AREA and np.any(self.half_u)):
            return AREA_SAMPLES_PER_SIDE ** 2
        return 1

    def as_dict(self) -> dict:
        """JSON-ready, for the Mitsuba integrator."""
        return {"name": self.name, "kind": self.kind, "color": [float(c) for c in self.color],
                "position": [float(c) for c in self.position],
                "direction": [float(c) for c in self.direction],
                "spot_cos": float(self.spot_cos),
                "spot_smooth": float(min(self.spot_smooth, 1e30)), "shadow": bool(self.shadow),
                "highlight": bool(self.highlight), "half_u": [float(c) for c in self.half_u],
                "half_v": [float(c) for c in self.half_v], "disk": bool(self.disk),
                "size": float(self.size)}


@dataclass(frozen=True)
class Lighting:
    lights: Tuple[Light, ...] = ()
    ambient: np.ndarray = field(default_factory=lambda: np.zeros(3))   # (3,) world radiance (mean)
    shadows: bool = True
    left_out: Tuple[str, ...] = ()   # the scene's lights the model does not take (no slot left)
    # AMBIENT_MAP_SHAPE + (3,): A(n) tabulated (envmap_ambient_map) for an environment map;
    # None for a constant world, whose A(n) is `ambient` everywhere
    ambient_map: Optional[np.ndarray] = None

    def as_dict(self) -> dict:
        """JSON-ready, for the Mitsuba integrator: the lights the GPU takes (fitting); with an
        environment map, `ambient_world`: the integrator estimates A(n) from the scene's own
        environment emitter instead of the constant."""
        return {"lights": [light.as_dict() for light in fitting(self.lights)],
                "ambient": [float(c) for c in self.ambient], "shadows": bool(self.shadows),
                "ambient_world": self.ambient_map is not None}

    def stats(self) -> dict:
        """What the render's statistics say about its light."""
        return {"lights": [light.name for light in self.lights], "shadows": bool(self.shadows),
                "ambient": [round(float(c), 6) for c in self.ambient],
                "left_out": list(self.left_out),
                "hard_shadows": [light.name for light in self.lights if light.hardened],
                "spread_ignored": sorted({light.name for light in self.lights
                                          if light.spread < math.pi - SPREAD_TOLERANCE})}


# Radians below 180° a Spread must be to be named as ignored (Blender's default is 180°).
SPREAD_TOLERANCE = 1e-4


def sun_light(name: str, rgb, strength: float, direction) -> Light:
    d = np.asarray(direction, np.float64)
    return Light(name, KIND_SUN, np.asarray(rgb, np.float64) * strength / math.pi, np.zeros(3),
                 d / np.linalg.norm(d))


def point_light(name: str, rgb, power: float, position, direction=(0.0, 0.0, -1.0),
          spot_size: float = None, spot_blend: float = 0.0) -> Light:
    """A point light, or with `spot_size` (the full cone angle, radians) a spot."""
    d = np.asarray(direction, np.float64)
    color = np.asarray(rgb, np.float64) * power / (4.0 * math.pi * math.pi)
    pos = np.asarray(position, np.float64)
    if spot_size is None:
        return Light(name, KIND_POINT, color, pos, d / np.linalg.norm(d))
    cos_half = math.cos(min(max(spot_size, 0.0), math.pi) / 2.0)
    spread = (1.0 - cos_half) * max(spot_blend, 0.0)
    return Light(name, KIND_SPOT, color, pos, d / np.linalg.norm(d), cos_half,
                 1.0 / spread if spread > 0 else math.inf)


def area_light(name: str, rgb, power: float, position, direction, half_u, half_v,
               disk: bool = False) -> Light:
    """A one-sided area light of `power` W centred at `position`, shining along `direction`
    (its -Z), its sides 2 half_u and 2 half_v (module docstring)."""
    d = np.asarray(direction, np.float64)
    return Light(name, KIND_AREA, np.asarray(rgb, np.float64) * power / (math.pi * math.pi),
                 np.asarray(position, np.float64), d / np.linalg.norm(d),
                 half_u=np.asarray(half_u, np.float64), half_v=np.asarray(half_v, np.float64),
                 disk=bool(disk))


def _concentric(a: np.ndarray, b: np.ndarray):
    """Shirley and Chiu's map of the square [-1, 1]² onto the unit disk, equal-area: a square's
    strata stay strata of equal area."""
    r = np.where(np.abs(a) > np.abs(b), a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(np.abs(a) > np.abs(b), math.pi / 4 * b / a, math.pi / 2 - math.pi / 4 * a / b)
    phi = np.nan_to_num(phi)
    return r * np.cos(phi), r * np.sin(phi)


def _disk_strata() -> Tuple[np.ndarray, np.ndarray]:
    """The centres of AREA_SAMPLES_PER_SIDE² equal-area strata of the unit square [-1, 1]²."""
    k = AREA_SAMPLES_PER_SIDE
    c = (np.arange(k) + 0.5) / k * 2.0 - 1.0
    a, b = np.meshgrid(c, c, indexing="ij")
    return a.ravel(), b.ravel()


def light_samples(light: Light, focus=None) -> Tuple[Light, ...]:
    """The GPU's stand-in for a light with a size, one light at the centre of each of
    AREA_SAMPLES_PER_SIDE² equal-area strata, each with its share of the colour:
    - an area light: points of its surface (the falloff keeps the emitter's cosine);
    - a soft sun: directions across its disk (tangents up to `size` about its direction);
    - a soft point or spot light: points of a disk of its radius facing `focus` (the
      scene's centre; a spot's disk faces along its axis), as its sphere looks from there.
    Any other light is itself. The ground truth samples each light at random per sample,
    a point's or spot's disk facing the shading point (as a sphere looks from there)."""
    if light.slots == 1:
        return (light,)
    a, b = _disk_strata()
    n = len(a)
    if light.kind == KIND_AREA:
        if light.disk:
            a, b = _concentric(a, b)
        stratum = math.sqrt(np.linalg.norm(light.half_u) * np.linalg.norm(light.half_v)) / AREA_SAMPLES_PER_SIDE
        return tuple(Light(f"{light.name}#{i}", KIND_AREA, light.color / n,
                           light.position + a[i] * light.half_u + b[i] * light.half_v, light.direction,
                           shadow=light.shadow, highlight=light.highlight, stratum=stratum)
                     for i in range(n))
    a, b = _concentric(a, b)
    if light.kind == KIND_SUN:
        t, bb = _frame(light.direction)
        dirs = light.direction + light.size * (a[:, None] * t + b[:, None] * bb)
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        return tuple(replace(light, name=f"{light.name}#{i}", color=light.color / n, direction=dirs[i],
                             size=0.0, stratum=light.size / AREA_SAMPLES_PER_SIDE) for i in range(n))
    axis = light.direction if light.kind == KIND_SPOT or focus is None \
        else np.asarray(focus, np.float64) - light.position
    if not np.linalg.norm(axis) > 0:
        axis = light.direction
    spot = light.kind == KIND_SPOT
    # a spot's frame as the shaders rebuild it from its float32 axis (light_scale), so that
    # both take the same branch of _frame
    t, bb = _frame(np.float32(light.direction).astype(np.float64) if spot else axis / np.linalg.norm(axis))
    return tuple(replace(light, name=f"{light.name}#{i}", color=light.color / n, size=0.0,
                         position=light.position + light.size * (a[i] * t + b[i] * bb),
                         stratum=light.size / AREA_SAMPLES_PER_SIDE,
                         offset=(light.size * a[i], light.size * b[i]) if spot else (0.0, 0.0))
                 for i in range(n))


def _frame(n: np.ndarray):
    """Two unit vectors perpendicular to unit n and to each other."""
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t = np.cross(n, a)
    t /= np.linalg.norm(t)
    return t, np.cross(n, t)


#: A light's size below this, as an angle's tangent seen from the scene (a sun's angular
#: radius; a point light's radius over its distance to the scene's centre), gives hard
#: shadows: its penumbra would be under about two texels of its shadow map where a blocker
#: stands a quarter of the scene from what it shadows, not worth its four shadow maps
#: (a sun's default Angle, 0.526°, stays hard).
SOFT_MIN_TAN = 0.01


def visible_sizes(lights, centre, shadows: bool = True) -> Tuple[Light, ...]:
    """The lights with the sizes below SOFT_MIN_TAN, seen from `centre` (the scene's), and
    those that cast no shadow (or all, without `shadows`), set to size 0."""
    out = []
    for light in lights:
        if light.soft and not (shadows and light.shadow):
            light = replace(light, size=0.0)
        if light.soft:
            seen = light.size if light.kind == KIND_SUN else \
                light.size / max(float(np.linalg.norm(np.asarray(centre) - light.position)), 1e-12)
            if not seen >= SOFT_MIN_TAN:
                light = replace(light, size=0.0)
        out.append(light)
    return tuple(out)


def fitting(lights) -> Tuple[Light, ...]:
    """The lights, in order, that fit the shaders' MAX_LIGHTS slots (fitted_indices)."""
    return tuple(light for _, light in fitted_indices(lights))


def fitted_indices(lights) -> List[Tuple[int, Light]]:
    """(index in `lights`, the light as taken) of those that fit the shaders' MAX_LIGHTS
    slots: first every light with the fewest slots it can take (an area light its samples,
    any other one), the rest left out; then, while slots remain, soft lights in order get
    their samples; a soft light that gets none is taken with hard shadows (size 0)."""
    out, used = [], 0
    for i, light in enumerate(lights):
        least = 1 if light.soft else light.slots
        if used + least <= MAX_LIGHTS:
            out.append((i, light))
            used += least
    for k, (i, light) in enumerate(out):
        if light.soft:
            if used + light.slots - 1 <= MAX_LIGHTS:
                used += light.slots - 1
            else:
                out[k] = (i, replace(light, size=0.0, hardened=True))
    return out


def gpu_lights(lights, focus=None) -> Tuple[Light, ...]:
    """What the shaders' block holds: the fitting lights, lights with a size as their
    samples (light_samples; `focus` the scene's centre)."""
    return tuple(s for light in fitting(lights) for s in light_samples(light, focus))


#: The grid A(n) is tabulated on (rows along v from pole to pole, columns along u, core/envmap.py's
#: convention), and the bins the map is summed into first.
AMBIENT_MAP_SHAPE = (16, 32)
_AMBIENT_BINS = (64, 128)


def _binned_sky(envmap: np.ndarray):
    """(B, 3) directions, (B, 3) radiance × solid angle of the map's texels summed into at
    most _AMBIENT_BINS bins (a cosine-weighted sum needs no finer map)."""
    env = np.asarray(envmap)[..., :3]
    # a map coarser than the bins is repeated up to them first: each texel then spreads
    # over its latitude band and longitude as the image does, not onto its centre alone
    env = np.repeat(np.repeat(env, -(-_AMBIENT_BINS[0] // env.shape[0]), axis=0),
                    -(-_AMBIENT_BINS[1] // env.shape[1]), axis=1)
    h, w = env.shape[:2]
    edges = (np.arange(h + 1) / h - 0.5) * math.pi                   # latitudes of row edges
    solid = ((np.sin(edges[1:]) - np.sin(edges[:-1])) * (2.0 * math.pi / w)).astype(np.float32)
    bh, bw = _AMBIENT_BINS
    # bin k holds the rows (columns) i with floor(i · bins / size) = k
    row_starts = -(-np.arange(bh) * h // bh)
    col_starts = -(-np.arange(bw) * w // bw)
    by_rows = np.add.reduceat(env * solid[:, None, None], row_starts, axis=0)
    power = np.nan_to_num(np.add.reduceat(by_rows, col_starts, axis=1).reshape(-1, 3).astype(np.float64))
    # the bin's direction: the solid-angle weighted mean of its texels' (cos-weighted sums
    # are smooth across a bin), separable in rows (latitude) and columns (azimuth)
    lat = (np.arange(h) + 0.5) / h * math.pi - math.pi / 2
    azimuth = -((np.arange(w) + 0.5) / w - 0.5) * 2.0 * math.pi     # core/envmap.py
    ring = np.add.reduceat(solid * np.cos(lat), row_starts)
    height = np.add.reduceat(solid * np.sin(lat), row_starts)
    cx = np.add.reduceat(np.cos(azimuth), col_starts)
    cy = np.add.reduceat(np.sin(azimuth), col_starts)
    count = np.diff(np.append(col_starts, w))
    d = np.stack([ring[:, None] * cx[None, :], ring[:, None] * cy[None, :],
                  height[:, None] * count[None, :]], axis=-1).reshape(-1, 3)
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300), power


def ambient_of_directions(envmap: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(N, 3) A(n) of the map for unit normals, by the sum over its (binned) texels."""
    dirs, power = _binned_sky(envmap)
    cos = np.maximum(np.atleast_2d(np.asarray(normals, np.float64)) @ dirs.T, 0.0)
    return cos @ power / math.pi


def envmap_ambient_map(envmap: np.ndarray) -> np.ndarray:
    """AMBIENT_MAP_SHAPE + (3,): A(n) on the grid u = (j + 0.5) / cols, v = i / (rows - 1)
    (n = envmap_direction of each), which the shaders interpolate bilinearly (LIGHTING's
    ambient_at). Its first and last rows are the poles, one direction each, so a normal at
    or near a pole, whose azimuth is undefined or unstable, gets the same value at any u."""
    rows, cols = AMBIENT_MAP_SHAPE
    u, v = np.meshgrid((np.arange(cols) + 0.5) / cols, np.arange(rows) / (rows - 1))
    n = envmap_direction(u, v).reshape(-1, 3)
    return ambient_of_directions(envmap, n).reshape(rows, cols, 3)


def envmap_mean(envmap: np.ndarray) -> np.ndarray:
    """(3,) the mean radiance of an equirectangular map over the sphere (rows weighted by
    the cosine of their latitude)."""
    env = np.nan_to_num(np.asarray(envmap, np.float64))[..., :3]
    h = env.shape[0]
    lat = (np.arange(h) + 0.5) / h * math.pi - math.pi / 2
    w = np.cos(lat)
    return np.einsum("hwc,h->c", env, w) / (w.sum() * env.shape[1])


# A mesh is a plane, for shadow casting, where its corners lie within this fraction of its
# size from the plane through them.
PLANAR_TOLERANCE = 1e-5


# Which of (lo, hi) each of a box's 8 corners takes per axis: x slowest, z fastest.
_CORNER_PICK = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)], bool)


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(8, 3) the corners of the box [lo, hi], or (N, 8, 3) of N boxes' (lo, hi (N, 3))."""
    lo, hi = np.asarray(lo), np.asarray(hi)
    return np.where(_CORNER_PICK, hi[..., None, :], lo[..., None, :])


def corners_of(boxes) -> np.ndarray:
    """(N, 8, 3) the corners of each (lo, hi) box of `boxes` (box_corners' order)."""
    return box_corners(np.array([b[0] for b in boxes]), np.array([b[1] for b in boxes]))


def caster_corners(boxes, planes) -> Optional[np.ndarray]:
    """(N, 8, 3) the corners light_casters tests the planes against, or None where no mesh
    is a plane (it then keeps every mesh)."""
    return corners_of(boxes) if planes and any(p is not None for p in planes) else None


def plane_of(positions: np.ndarray, tolerance: float = PLANAR_TOLERANCE):
    """(point, unit normal) of the plane holding every position, or None where they do not
    lie in one (within `tolerance` of their extent; PLANAR_TOLERANCE for shadow casting)."""
    p = np.asarray(positions, np.float64)
    if len(p) < 3:
        return None
    c = p.mean(axis=0)
    w, v = np.linalg.eigh((p - c).T @ (p - c))
    n = v[:, 0]
    size = float(np.ptp(p, axis=0).max())
    if not size > 0 or np.abs((p - c) @ n).max() > tolerance * size:
        return None
    return c, n


def sun_casters(to_sun: np.ndarray, boxes, planes) -> list:
    """Indices of the meshes that can shade another part of the scene from a sun lying
    along `to_sun` (light_casters). An orthographic shadow falls only within its caster's
    own footprint, so the sun's shadow map needs to cover only these: a floor with the whole
    scene above it is left out, which would otherwise spread the map's texels over all its
    area."""
    return light_casters(to_sun, boxes, planes, directional=True)


def light_casters(light_at: np.ndarray, boxes, planes, directional: bool,
                  corners: Optional[np.ndarray] = None) -> list:
    """Indices of the meshes that can shade another part of the scene (or themselves) from
    a light: a sun lying along `light_at` (`directional`), or a light at the point
    `light_at`. A plane (planes[i] = (point, normal), or None for other meshes) casts only
    onto what lies on its far side from the light, and never onto itself; a light in a
    plane's own plane lights both its sides, so that plane is kept. boxes[i] = (lo, hi);
    `corners` their corners_of where the caller asks for several lights."""
    at = np.asarray(light_at, np.float64)
    keep = []
    corners = caster_corners(boxes, planes) if corners is None else corners
    for i, plane in enumerate(planes):
        if plane is None:
            keep.append(i)
            continue
        point, n = plane
        size = max(float(np.max(boxes[i][1] - boxes[i][0])), 1e-9)
        side = float(n @ at) if directional else float(n @ (at - point))
        if not directional and abs(side) <= PLANAR_TOLERANCE * size:
            keep.append(i)
            continue
        n = n if side >= 0.0 else -n                    # the plane's lit side
        depth = (corners - point) @ n                   # (N, 8): every box's corners
        depth[i] = 0.0                                  # not itself
        if float(depth.min()) < -PLANAR_TOLERANCE * size:
            keep.append(i)
    return keep
