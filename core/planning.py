"""The paper's planning steps (§4.1 plane placement, §4.2 texture resolution, the sample-ray
set and its weights) as plain functions over numpy arrays. No bpy, no gpu.

One function per step, in the paper's order; `plan_scene` strings them
together into a `Plan` the GPU passes execute.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import List, Optional

import numpy as np

from .camera import orthonormal_basis, to_clip, triangles_in_frustum
from .scene_arrays import ROLE_REFLECTOR, ROLE_TARGET, CameraArrays, MeshArrays, SceneArrays

EPS = 1e-12


@dataclass
class Settings:
    d_pix: float = 4.0            # plane spacing, in image pixels (eq. 1-3)
    psi: float = 0.0              # angular footprint of one ray, radians; 0 = one pixel
    phi: float = 0.0              # full lobe spread, radians; 0 = from shine and lobe_cutoff
    lobe_cutoff: float = 0.01     # lobe value, relative to its peak, where the lobe ends
    max_planes: int = 32
    max_rays: int = 64
    max_texture_size: int = 16384  # the GPU's limit; the glue passes the real one
    texture_budget_mb: float = 512.0  # all sample textures of one render together
    per_vertex: bool = False      # the paper's per-vertex texture coordinates (multi-pass)
    # Look sample textures up at the level of each ray's footprint. Off by default: with
    # LOBE sampling, rotated per pixel and resolved, it costs 2-3× the reads for a higher
    # FLIP on the bench scenes (README, Speed); the RINGS pattern needs it.
    use_mipmaps: bool = False
    sampling: str = "LOBE"        # "LOBE": rays drawn from the Phong pdf, equal weights, each read
                                  # at the mip level of its solid angle; "RINGS": the ring pattern
    rotate_pattern: bool = True   # LOBE: rotate and shift the pattern per pixel (noise, not rings)
    # LOBE with mip-mapped lookups: footprint = this × √Ω_s × distance, Ω_s = 1/(N·pdf). The
    # lowest FLIP on the demo and the low floor at 16 rays (0.125, of 0.0625-2; 1 is
    # Křivánek and Colbert's level without their +1 bias): the resolve's 9 neighbours
    # already spread each pixel's rays.
    lobe_footprint: float = 0.125
    resolve: bool = True          # LOBE, rotated: edge-aware 5×5 average of the reflection
    max_target_groups: int = 8    # slab stacks one reflector pass takes; the glue passes the shader's


# ---------------------------------------------------------------- §4.1 bounding volume
@dataclass
class BoundingVolume:
    lo: np.ndarray
    hi: np.ndarray
    center: np.ndarray
    radius: float                 # λ: centre to farthest corner

    def corners(self) -> np.ndarray:
        return np.array([[x, y, z] for x in (self.lo[0], self.hi[0])
                         for y in (self.lo[1], self.hi[1])
                         for z in (self.lo[2], self.hi[2])])


def bounding_volume(mesh: MeshArrays) -> Optional[BoundingVolume]:
    b = mesh.bounds()
    if b is None:
        return None
    lo, hi = b
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return None
    c = (lo + hi) / 2.0
    lam = float(np.linalg.norm(hi - c))
    # A point-like target still needs a square of non-zero size.
    lam = max(lam, 1e-9 * max(1.0, float(np.abs(c).max())))
    return BoundingVolume(lo, hi, c, lam)


# ---------------------------------------------------------- §4.1 visible reflector triangles
def reflector_corner_rays(reflector: MeshArrays):
    """Per-corner geometry of a reflector: (tris (T,3,3), normals (T,3,3), face normals (T,3)).
    Zero-length or NaN corner normals fall back to the face normal."""
    tris = reflector.triangles().astype(np.float64)
    fn = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    fl = np.linalg.norm(fn, axis=1, keepdims=True)
    fn = np.where(fl > 0, fn / np.maximum(fl, EPS), 0.0)
    cn = reflector.normals.reshape(-1, 3, 3).astype(np.float64)
    cl = np.linalg.norm(cn, axis=2, keepdims=True)
    bad = ~np.isfinite(cl) | (cl < 1e-8)
    cn = np.where(bad, fn[:, None, :], cn / np.where(bad, 1.0, cl))
    return tris, cn, fn


# Where refining stops although triangles are still larger than the size asked for: a floor
# of two triangles under a small target. 50000 made planning most of a low-floor frame (0.19 s
# of numpy at 117,000 sample triangles); at 4096 the bench scenes' images are the same within
# FLIP 2e-5 (measured with 3000, 12000 and 50000) and planning takes 0.02 s. A target no
# coarse triangle sees whole is counted by the corners (visible_reflector_triangles).
MAX_SAMPLE_TRIANGLES = 4096


def longest_edges(tris: np.ndarray) -> np.ndarray:
    """(T,) each triangle's longest edge, of (T, 3, 3) corners."""
    return np.max(np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2), axis=1)


def subdivide_large(tris: np.ndarray, nrms: np.ndarray, size: float, max_level: int = 5):
    """Split triangles longer than `size` into four, up to max_level times, so the per-vertex
    visibility test of §4.1 also works on a reflector made of a few huge triangles."""
    out_t, out_n = [], []
    for _ in range(max_level):
        big = longest_edges(tris) > size
        out_t.append(tris[~big])
        out_n.append(nrms[~big])
        if not big.any():
            tris = tris[:0]
            nrms = nrms[:0]
            break
        tris, nrms = tris[big], nrms[big]
        if len(tris) > MAX_SAMPLE_TRIANGLES:        # enough samples for Ō and R̄; stop refining
            break
        mt = (tris + np.roll(tris, -1, axis=1)) / 2        # m01, m12, m20
        mn = nrms + np.roll(nrms, -1, axis=1)
        mn /= np.maximum(np.linalg.norm(mn, axis=2, keepdims=True), EPS)

        def pick(src, mid):
            a, b, c = src[:, 0], src[:, 1], src[:, 2]
            m01, m12, m20 = mid[:, 0], mid[:, 1], mid[:, 2]
            return np.concatenate([np.stack(s, axis=1) for s in
                                   ((a, m01, m20), (m01, b, m12), (m20, m12, c), (m01, m12, m20))])
        tris, nrms = pick(tris, mt), pick(nrms, mn)
    out_t.append(tris)
    out_n.append(nrms)
    return np.concatenate(out_t), np.concatenate(out_n)


@dataclass
class Visibility:
    count: int                       # n: reflector triangles whose three rays hit the square
    mean_point: Optional[np.ndarray]  # Ō
    mean_direction: Optional[np.ndarray]  # R̄
    spread: float = 0.0              # radians: 90th percentile of those rays' angles from R̄


def mirror(v: np.ndarray, n: np.ndarray) -> np.ndarray:
    return v - 2.0 * np.sum(v * n, axis=-1, keepdims=True) * n


@dataclass
class MirrorSamples:
    """A reflector cut finer than one size, as seen from the camera: the corners of its
    front-facing triangles in the frustum (T, 3, 3), their normals and mirror rays (T, 3, 3)."""
    points: np.ndarray
    normals: np.ndarray
    rays: np.ndarray
    coarse: bool = False     # MAX_SAMPLE_TRIANGLES stopped the splitting above `size`


def mirror_samples(reflector: MeshArrays, cam: CameraArrays, size: float) -> Optional[MirrorSamples]:
    """§4.1 step 2's per-vertex mirror rays R = reflect(v, n) of the reflector's triangles that
    face the camera and lie in the frustum, split until no edge is longer than `size`."""
    if reflector.triangle_count == 0:
        return None
    tris, cn, fn = reflector_corner_rays(reflector)
    finite = np.all(np.isfinite(tris), axis=(1, 2))
    front = np.einsum("ij,ij->i", fn, cam.eye - tris[:, 0]) > 0
    keep = finite & front & (np.linalg.norm(fn, axis=1) > 0)
    keep &= triangles_in_frustum(np.where(finite[:, None, None], tris, 0.0), cam)
    if not keep.any():
        return None
    st, sn = subdivide_large(tris[keep], cn[keep], size, max_level=8)
    v = st - cam.eye
    v /= np.maximum(np.linalg.norm(v, axis=2, keepdims=True), EPS)
    coarse = bool(len(st)) and bool(longest_edges(st).max() > size * (1.0 + 1e-9))
    return MirrorSamples(st, sn, mirror(v, sn), coarse=coarse)


def sample_size(radius: float) -> float:
    """The subdivision size for a target of radius λ: a quarter of λ (the mirror image of a
    patch may be magnified a few times on the plane, and all three of a triangle's rays must
    land on the 2λ square), rounded down to a power of two so that targets of similar size
    share one subdivided reflector (MirrorSamples are cached per size in plan_scene)."""
    return 2.0 ** math.floor(math.log2(max(radius / 4.0, 1e-300)))


def visible_reflector_triangles(reflectors: List[MeshArrays], cam: CameraArrays,
                                bv: BoundingVolume, cache: Optional[dict] = None) -> Visibility:
    """§4.1 step 2: front-facing reflector triangles in the frustum whose three mirror rays
    all hit the initial 2λ×2λ plane through c, parallel to the reflector where it comes
    nearest to c (the paper: perpendicular to the line from c to the reflector's centre,
    which for a small target on a large floor is far off to one side, so that the floor's
    mirror rays run nearly parallel to the plane and miss it; on a ball the two agree).
    `cache` keeps the reflectors' MirrorSamples per size across the targets of one plan."""
    pts, dirs, count = [], [], 0
    size = sample_size(bv.radius)
    cache = {} if cache is None else cache
    samples = []
    for refl in reflectors:
        key = (refl.name, size)
        if key not in cache:
            cache[key] = mirror_samples(refl, cam, size)
        if cache[key] is not None:
            samples.append(cache[key])
    if not samples:
        return Visibility(0, None, None)
    # The reflector's normal at its sample corner nearest c (the direction from c to that
    # corner is ill-conditioned for a target standing on the reflector).
    best = (math.inf, None)
    for smp in samples:
        d2 = np.sum((smp.points.reshape(-1, 3) - bv.center) ** 2, axis=1)
        i = int(np.argmin(d2))
        if d2[i] < best[0]:
            best = (float(d2[i]), smp.normals.reshape(-1, 3)[i])
    plane_n = best[1] / max(float(np.linalg.norm(best[1])), EPS)
    if math.sqrt(best[0]) < 0.25 * bv.radius:
        # c on or in the reflector (a target cut by it): a plane parallel to the surface
        # through c would hold the reflection points themselves; take the paper's rule.
        lo = np.min([r.bounds()[0] for r in reflectors if r.bounds() is not None], axis=0)
        hi = np.max([r.bounds()[1] for r in reflectors if r.bounds() is not None], axis=0)
        to_refl = (lo + hi) / 2 - bv.center
        if not np.isfinite(np.linalg.norm(to_refl)) or np.linalg.norm(to_refl) < EPS:
            to_refl = cam.eye - bv.center       # the reflector centred on c: face the camera
        if np.linalg.norm(to_refl) < EPS:
            to_refl = np.array([0.0, 0.0, 1.0])
        plane_n = to_refl / np.linalg.norm(to_refl)
    pt, pb = orthonormal_basis(plane_n)
    axes = np.stack([plane_n, pt, pb], axis=1)           # (3, 3): columns n, t, b
    corner_hits = []               # (points, rays) of coarse samples' corners that hit
    for smp in samples:
        st, r = smp.points, smp.rays
        # The hit x = s + t r in the plane's frame, without forming x (the planning's
        # largest arrays: every sample corner of a big floor): (x - c)·a = (s - c)·a + t r·a.
        sa = (st - bv.center) @ axes                     # (T, 3, 3)
        ra = r @ axes
        denom = ra[..., 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -sa[..., 0] / denom
            inside = (np.abs(sa[..., 1] + t * ra[..., 1]) <= bv.radius) & \
                     (np.abs(sa[..., 2] + t * ra[..., 2]) <= bv.radius)
        ok = (np.abs(denom) > EPS) & (t > 0) & inside
        ok_tri = ok.all(axis=1)
        count += int(ok_tri.sum())
        if ok_tri.any():
            pts.append(st[ok_tri].reshape(-1, 3))
            dirs.append(r[ok_tri].reshape(-1, 3))
        if smp.coarse and ok.any():
            corner_hits.append((st[ok], r[ok]))
    if count == 0 and corner_hits:
        # Sample triangles coarser than the target asks (the splitting stopped at
        # MAX_SAMPLE_TRIANGLES) can all be larger than its square's image: count the corners
        # whose ray hits the square instead of losing a target the reflector does show.
        pts, dirs = [p for p, _ in corner_hits], [d for _, d in corner_hits]
        count = sum(len(p) for p in pts)
    if count == 0:
        return Visibility(0, None, None)
    o_bar = np.concatenate(pts).mean(axis=0)
    all_dirs = np.concatenate(dirs)
    r_sum = all_dirs.mean(axis=0)
    rn = np.linalg.norm(r_sum)
    if rn < EPS:
        # Reflections from opposite sides cancel: no single plane direction serves them.
        return Visibility(-count, None, None)
    r_bar = r_sum / rn
    cos = np.clip(all_dirs @ r_bar / np.maximum(np.linalg.norm(all_dirs, axis=1), EPS), -1.0, 1.0)
    return Visibility(count, o_bar, r_bar, float(np.percentile(np.arccos(cos), 90)))


# ------------------------------------------------------------------- §4.1 planes, eq. 1-3
@dataclass
class PlaneSet:
    offsets: np.ndarray        # (P+1,) positions along R̄ relative to c: plane i..i+1 bound slab i
    capped: bool               # the max_planes cap decided the spacing


def plane_extent(bv: BoundingVolume, direction: np.ndarray):
    """First and last plane offsets along R̄: through the extreme corners of B."""
    s = (bv.corners() - bv.center) @ direction
    return float(s.min()), float(s.max())


def distance_to_plane(o_bar, bv, direction, offset) -> float:
    """l_os: distance from Ō to the plane at `offset` along R̄ (clamped ≥ 0: a target cutting
    through the reflector has planes behind Ō, which we treat as touching it)."""
    return max(float((bv.center - o_bar) @ direction) + offset, 0.0)


# A ray at angle Θ from R̄ crosses a slab of thickness d sideways by d·tan Θ, which is the
# error of reading the slab at its middle. d_pix is the spacing for rays within this angle of
# R̄ (lobe and mirror directions together); a target whose rays spread wider, such as one
# seen in a convex mirror, gets planes finer by tan(reference) / tan Θ so its error stays the
# same. Measured at 512² (default preset, d_pix 8): the bench's flat floors' targets spread
# 12-21° and keep d_pix; the sphere's box spreads 43° and gets half of it, which took its
# FLIP from 0.0023 back to the 0.0020 of d_pix 4 everywhere, while the floors' slab reads
# fell by a third to a half at +1-2.5 % FLIP.
PARALLAX_REFERENCE_ANGLE = math.radians(25.0)


def spread_factor(spread: float) -> float:
    """The plane spacing's factor for rays spreading `spread` radians from R̄ (1 within the
    reference angle)."""
    t = math.tan(min(max(spread, 0.0), math.radians(89.0)))
    return min(1.0, math.tan(PARALLAX_REFERENCE_ANGLE) / max(t, 1e-12))


def plane_spacing(cam: CameraArrays, o_bar, bv, direction, settings: Settings,
                  spread: float = 0.0) -> PlaneSet:
    """Eq. 1-3: d_i = d_pix · y_i / y_pix with y_i = 2 l_i tan(θ/2), l_i = l_eo + l_osi;
    finer by spread_factor(spread) for rays spreading wider than the reference angle."""
    s_first, s_last = plane_extent(bv, direction)
    s_d = s_last - s_first
    if s_d <= 1e-9 * bv.radius:
        return PlaneSet(np.array([s_first, s_last]), False)
    l_eo = float(np.linalg.norm(cam.eye - o_bar))
    per_length = max(settings.d_pix, 1e-12) * 2.0 * math.tan(cam.fov_y / 2.0) / cam.height \
        * spread_factor(spread)
    offsets = [s_first]
    s = s_first
    while s < s_last and len(offsets) <= settings.max_planes:
        l_i = l_eo + distance_to_plane(o_bar, bv, direction, s)
        s += max(per_length * l_i, 1e-12 * s_d)
        offsets.append(min(s, s_last))
    capped = s < s_last or (len(offsets) - 1) > settings.max_planes
    if capped:
        n = max(int(settings.max_planes), 1)
        return PlaneSet(np.linspace(s_first, s_last, n + 1), True)
    offsets[-1] = s_last
    return PlaneSet(np.array(offsets), False)


# ---------------------------------------------------------------- §4.2 texture resolution
def default_psi(cam: CameraArrays) -> float:
    return cam.fov_y / cam.height


def texel_footprint(l_i: float, psi: float) -> float:
    """w_i = 2 l_i tan(ψ/2)."""
    return 2.0 * l_i * math.tan(psi / 2.0)


def next_pow2(x: float) -> int:
    if not np.isfinite(x) or x <= 1:
        return 1
    return 1 << int(math.ceil(math.log2(x) - 1e-9))


def texture_resolutions(cam, o_bar, bv, direction, offsets, psi, max_size):
    """Per slab: 2λ / w_i texels per side, next power of two, clamped to [8, max_size]."""
    l_eo = float(np.linalg.norm(cam.eye - o_bar))
    res, clamped = [], False
    for s in offsets[:-1]:
        w = texel_footprint(l_eo + distance_to_plane(o_bar, bv, direction, s), psi)
        want = next_pow2(2.0 * bv.radius / max(w, EPS * bv.radius))
        got = int(min(max(want, 8), max_size))
        clamped |= got < want
        res.append(got)
    return res, clamped


# --------------------------------------------------------------------- sample rays (§5)
def lobe_half_angle(shine: float, cutoff: float) -> float:
    """φ/2 where cos(φ/2)^shine = cutoff, computed as 2·asin(sqrt((1 - cos)/2)) with
    1 - cos = -expm1(ln(cutoff)/shine) so shine up to 1e7 keeps its digits."""
    cutoff = min(max(float(cutoff), 1e-300), 1.0 - 1e-12)
    if shine <= 0:
        return math.pi / 2
    one_minus_cos = -math.expm1(math.log(cutoff) / shine)
    return min(2.0 * math.asin(math.sqrt(min(one_minus_cos / 2.0, 1.0))), math.pi / 2)


def settings_half_angle(settings: "Settings", shine: float) -> float:
    """The lobe's half-angle: the user's φ/2 where set, else where it falls to lobe_cutoff."""
    return settings.phi / 2 if settings.phi > 0 else lobe_half_angle(shine, settings.lobe_cutoff)


@dataclass
class RaySet:
    directions: np.ndarray      # (v,3) unit offsets in the lobe frame, z = mirror direction
    weights: np.ndarray         # (v,) k_i, sum 1
    half_angle: float           # φ/2 used
    spacing: float              # δ used (radians)
    spacing_wanted: float       # δ = w_0 / l_os0 before the max_rays cap
    capped: bool
    dropped: int                # rays removed by the weight cutoff


def ring_pattern(half_angle: float, spacing: float, limit: int):
    """Concentric rings at angles j·δ (j ≥ 1) inside the cone, ring j with
    round(2π sin(jδ)/δ) rays, each ray with its solid angle. Returns (alpha, beta, omega)
    or None when more than `limit` rays would be needed."""
    alphas, betas, omegas = [0.0], [0.0], [2 * math.pi * (1 - math.cos(min(spacing / 2, half_angle)))]
    j = 1
    while j * spacing <= half_angle + 1e-12:
        a = j * spacing
        m = max(1, int(round(2 * math.pi * math.sin(a) / spacing)))
        if len(alphas) + m > limit:
            return None
        lo, hi = a - spacing / 2, min(a + spacing / 2, half_angle)
        ring_omega = 2 * math.pi * (math.cos(lo) - math.cos(hi))
        phase = 0.5 * (j % 2) * 2 * math.pi / m
        for k in range(m):
            alphas.append(a)
            betas.append(phase + 2 * math.pi * k / m)
            omegas.append(ring_omega / m)
        j += 1
    return np.array(alphas), np.array(betas), np.array(omegas)


def _log_cos_pow(angle, power):
    """log(cos(angle)^power), -inf at and beyond π/2."""
    c = np.cos(np.minimum(angle, math.pi / 2))
    with np.errstate(divide="ignore"):
        return power * np.log(np.where(c > 0, c, 0.0))


def band_log_weights(alpha, delta, shine):
    """log of each ray's share of the normalised Phong lobe: ring j (angle jδ, m_j rays) covers
    the band [jδ - δ/2, jδ + δ/2] of angles from the mirror direction, the central ray [0, δ/2],
    and the outermost ring also the lobe's tail out to π/2, so the weights are the lobe's
    integral over each ray's band, cos^(n+1)(lo) - cos^(n+1)(hi), and sum to one.

    Weighting each ray by its solid angle times the lobe at its centre instead, renormalised
    over the cone, gave the tail beyond the cutoff (1 % of the lobe at lobe_cutoff 0.01) to
    the whole cone and over-weighted the centre of each band; measured at the default preset,
    FLIP 0.0075 → 0.0069 on the demo, 0.0158 → 0.0143 on the low floor, 0.0067 → 0.0063 on a
    box standing on a shine-80 floor (512² and 384²)."""
    alpha = np.asarray(alpha, float)
    rings, index, counts = np.unique(np.round(alpha / delta).astype(int), return_inverse=True,
                                     return_counts=True)
    lo = np.maximum(rings * delta - delta / 2, 0.0)
    hi = np.where(rings == rings.max(), math.pi / 2, rings * delta + delta / 2)
    la, lb = _log_cos_pow(lo, shine + 1.0), _log_cos_pow(hi, shine + 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        band = la + np.log1p(-np.exp(np.minimum(lb - la, 0.0)))
    band = np.where(np.isfinite(band), band, -1e300)
    return band[index] - np.log(counts[index])


def sample_rays(shine: float, settings: Settings, spacing: float) -> RaySet:
    """The lobe's sample rays spaced by δ on concentric rings, capped at max_rays by widening
    δ, each weighted by the lobe's integral over its band of angles, the outermost ring taking
    the tail (band_log_weights; log space: stable to 1e7), rays under lobe_cutoff · max k
    dropped."""
    half = settings_half_angle(settings, shine)
    half = float(min(max(half, 0.0), math.pi / 2))
    limit = max(int(settings.max_rays), 1)
    wanted = spacing if np.isfinite(spacing) and spacing > 0 else half
    delta = max(wanted, 1e-12)
    capped = False
    pattern = ring_pattern(half, delta, limit) if delta <= half else None
    if pattern is None and delta <= half:
        capped = True
        lo, hi = delta, half * 1.0001
        for _ in range(60):               # smallest δ whose ring pattern fits the cap
            mid = math.sqrt(lo * hi)
            if ring_pattern(half, mid, limit) is None:
                lo = mid
            else:
                hi = mid
        delta = hi
        pattern = ring_pattern(half, delta, limit)
    if pattern is None or limit == 1:
        pattern = (np.zeros(1), np.zeros(1), np.ones(1))
        delta = max(delta, half)
    alpha, beta, _ = pattern
    log_w = band_log_weights(alpha, delta, shine) if len(alpha) > 1 else np.zeros(1)
    log_w -= log_w.max()
    k = np.exp(log_w)
    k /= k.sum()
    keep = k >= settings.lobe_cutoff * k.max()
    dropped = int((~keep).sum())
    alpha, beta, k = alpha[keep], beta[keep], k[keep] / k[keep].sum()
    sa = np.sin(alpha)
    dirs = np.stack([sa * np.cos(beta), sa * np.sin(beta), np.cos(alpha)], axis=1)
    return RaySet(dirs, k, half, delta, wanted, capped, dropped)


SAMPLINGS = ("LOBE", "RINGS")


@dataclass
class LobeSamples:
    """Filtered importance sampling of the Phong lobe (Křivánek and Colbert 2008): `count`
    rays drawn from the pdf p(ω) = (shine+1)/(2π) cos^shine α, restricted to the ring
    pattern's cone (the lobe past lobe_cutoff is left out, as the ring pattern leaves it),
    by a Fibonacci lattice in (1 - cos^(shine+1) α, β), each weighted 1/count and read at
    the mip level of its solid angle Ω_s = u_max / (count · p). The GPU generates the
    directions; one ray is the mirror ray with the cone's solid angle."""
    count: int
    shine: float
    wanted: int                   # rays the ring pattern's spacing asks for (before max_rays)
    half_angle: float             # the cone the rays stay in: the ring pattern's φ/2
    u_max: float                  # 1 - cos^(shine+1)(φ/2): the share of the lobe inside it


def lobe_sample_count(shine: float, settings: Settings, spacing: float) -> LobeSamples:
    """As many rays as the ring pattern of spacing δ would lay in the lobe's cone, at most
    max_rays: a lobe narrower than one ray footprint is a mirror (one ray), a wide one gets
    max_rays. Counted ring by ring and stopped at the cap, so a tiny δ costs no time."""
    half = settings_half_angle(settings, shine)
    half = float(min(max(half, 0.0), math.pi / 2))
    limit = max(int(settings.max_rays), 1)
    delta = spacing if np.isfinite(spacing) and spacing > 0 else half
    count, j = 1, 1
    while count < limit and delta > 0 and j * delta <= half + 1e-12:
        count += max(1, int(round(2 * math.pi * math.sin(j * delta) / delta)))
        j += 1
    n1 = max(float(shine), 0.0) + 1.0
    u_max = -math.expm1(n1 * math.log(max(math.cos(half), 1e-300))) if half < math.pi / 2 else 1.0
    return LobeSamples(min(count, limit), float(max(shine, 0.0)), count, half, float(u_max))


def ray_spacing(cam, o_bar, bv, direction, offsets, psi) -> float:
    """δ this target asks of the rays: w_i / l_osi at its farthest plane, the spacing at which
    neighbouring rays' footprints leave no gap on any of its planes.

    The paper's δ = w_0 / l_os0 (footprints must not overlap on the nearest plane) grows
    without bound as l_os0 → 0, i.e. for a target standing on or sunk into the reflector:
    the lobe then got its mirror ray alone and the reflection was a sharp mirror image cut
    into slab steps. w_i / l_osi = ψ' (l_eo / l_osi + 1) falls with distance, so the farthest
    plane gives the smaller of the two and the ray count no longer hangs on the nearest
    plane's distance alone; max_rays still caps it."""
    l_eo = float(np.linalg.norm(cam.eye - o_bar))
    l_far = distance_to_plane(o_bar, bv, direction, offsets[-1])
    if l_far <= 1e-9 * bv.radius:
        return math.inf
    return texel_footprint(l_eo + l_far, psi) / l_far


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


# ------------------------------------------------------------------------------ the plan
@dataclass
class TargetPlan:
    name: str
    skipped: bool
    reason: str = ""
    members: List[str] = field(default_factory=list)  # meshes drawn into its slabs (a group's)
    reflector: str = ""                      # the reflector whose mirror rays placed its planes
    visible_triangles: int = 0
    center: Optional[np.ndarray] = None
    radius: float = 0.0
    direction: Optional[np.ndarray] = None   # R̄
    axis_u: Optional[np.ndarray] = None
    axis_v: Optional[np.ndarray] = None
    o_bar: Optional[np.ndarray] = None
    offsets: Optional[np.ndarray] = None     # plane offsets along R̄ from c
    resolutions: List[int] = field(default_factory=list)  # per slab; 0 = empty slab, no texture
    content_rects: Optional[np.ndarray] = None  # (slabs, 4) uv bounds (umin, vmin, umax, vmax) of what a slab holds
    planes_capped: bool = False
    texture_clamped: bool = False
    empty_slabs: int = 0
    spacing: float = 0.0                     # δ this target asks of the rays
    ray_spread: float = 0.0                  # radians: how far its rays stray from R̄ (planes)

    @property
    def slab_count(self) -> int:
        return 0 if self.offsets is None else len(self.offsets) - 1

    def slabs(self):
        """(index, near, far, resolution) of every non-empty slab."""
        for i in range(self.slab_count):
            if self.resolutions[i] > 0:
                yield i, float(self.offsets[i]), float(self.offsets[i + 1]), self.resolutions[i]


@dataclass
class ReflectorPlan:
    name: str
    rays: RaySet                          # the ring pattern (RINGS sampling, per-vertex mode)
    lobe: Optional[LobeSamples] = None    # LOBE sampling, where it applies
    # per-vertex mode: the reflector split finely enough to interpolate over (None otherwise)
    refined: Optional[MeshArrays] = None
    refine_levels: int = 0
    refine_capped: bool = False

    @property
    def ray_count(self) -> int:
        return self.lobe.count if self.lobe is not None else len(self.rays.weights)


@dataclass
class Plan:
    targets: List[TargetPlan]
    reflectors: List[ReflectorPlan]
    settings: Settings
    psi: float
    notes: List[str] = field(default_factory=list)

    @property
    def active_targets(self) -> List[TargetPlan]:
        return [t for t in self.targets if not t.skipped]


def slab_content_rects(mesh: MeshArrays, bv: BoundingVolume, direction, axis_u, axis_v,
                       offsets) -> np.ndarray:
    """Per slab, the uv rectangle (in the planes' [0,1]² square) of the triangles that reach
    it: conservative, so a ray whose crossing lies outside it sees nothing in that slab."""
    tris = mesh.triangles()
    tris = tris[np.all(np.isfinite(tris), axis=(1, 2))]
    rel = tris - bv.center
    s = rel @ direction
    u = rel @ axis_u / (2 * bv.radius) + 0.5
    v = rel @ axis_v / (2 * bv.radius) + 0.5
    smin, smax = s.min(axis=1), s.max(axis=1)
    pad = 1e-6 * bv.radius
    rects = np.tile(np.array([1.0, 1.0, 0.0, 0.0]), (len(offsets) - 1, 1))   # empty: min > max
    umin, umax, vmin, vmax = u.min(axis=1), u.max(axis=1), v.min(axis=1), v.max(axis=1)
    for i in range(len(offsets) - 1):
        hit = (smax >= offsets[i] - pad) & (smin <= offsets[i + 1] + pad)
        if hit.any():
            rects[i] = (umin[hit].min(), vmin[hit].min(), umax[hit].max(), vmax[hit].max())
    return np.clip(rects, 0.0, 1.0)


def occupied_slabs(mesh: MeshArrays, bv: BoundingVolume, direction, offsets) -> np.ndarray:
    """Which slabs any triangle of the mesh reaches (from the mesh's extent along R̄)."""
    s = ((mesh.triangles() - bv.center) @ direction)
    s = s[np.all(np.isfinite(s), axis=1)]
    tmin, tmax = np.sort(s.min(axis=1)), np.sort(s.max(axis=1))
    pad = 1e-6 * bv.radius
    near, far = offsets[:-1] - pad, offsets[1:] + pad
    # A slab is occupied unless every triangle ends before it or starts after it.
    ends_before = np.searchsorted(tmax, near, side="left")
    starts_after = len(tmin) - np.searchsorted(tmin, far, side="right")
    return (ends_before + starts_after) < len(tmin)


def plan_target(target: MeshArrays, reflectors, cam, settings: Settings, psi: float,
                members: Optional[List[str]] = None, cache: Optional[dict] = None) -> TargetPlan:
    tp = TargetPlan(target.name, skipped=True, members=list(members or [target.name]))
    if target.triangle_count == 0:
        tp.reason = "empty mesh"
        return tp
    bv = bounding_volume(target)
    if bv is None:
        tp.reason = "mesh has no finite vertices"
        return tp
    tp.center, tp.radius = bv.center, bv.radius
    vis = visible_reflector_triangles(reflectors, cam, bv, cache)
    tp.visible_triangles = abs(vis.count)
    if vis.count == 0:
        tp.reason = "no reflector triangle's mirror rays reach it (n = 0)"
        return tp
    if vis.count < 0:
        tp.reason = "its mirror rays arrive from opposite sides and average to no direction"
        return tp
    tp.o_bar, tp.direction = vis.mean_point, vis.mean_direction
    tp.axis_u, tp.axis_v = orthonormal_basis(tp.direction)
    # the rays' spread around R̄: their mirror directions', and the widest lobe's around those
    shine = min([float(r.shine) for r in reflectors] or [0.0])
    tp.ray_spread = vis.spread + settings_half_angle(settings, shine)
    planes = plane_spacing(cam, tp.o_bar, bv, tp.direction, settings, tp.ray_spread)
    tp.offsets, tp.planes_capped = planes.offsets, planes.capped
    res, tp.texture_clamped = texture_resolutions(cam, tp.o_bar, bv, tp.direction, planes.offsets,
                                                  psi, settings.max_texture_size)
    occ = occupied_slabs(target, bv, tp.direction, planes.offsets)
    tp.resolutions = [r if o else 0 for r, o in zip(res, occ)]
    tp.content_rects = slab_content_rects(target, bv, tp.direction, tp.axis_u, tp.axis_v,
                                          planes.offsets)
    tp.empty_slabs = int((~occ).sum())
    if not any(tp.resolutions):
        tp.reason = "every slab is empty"
        return tp
    tp.spacing = ray_spacing(cam, tp.o_bar, bv, tp.direction, planes.offsets, psi)
    tp.skipped = False
    return tp


# RGBA16F is 8 bytes a texel, and the level-0 array plus the 2S × S mip atlas make it 24.
SAMPLE_TEXEL_BYTES = 24


def sample_texture_megabytes(targets: List[TargetPlan]) -> float:
    """GPU memory of all sample textures: every slab shares one texture array whose layers
    have the largest slab's size."""
    live = [t for t in targets if not t.skipped]
    if not live:
        return 0.0
    layers = sum(1 for t in live for r in t.resolutions if r)
    side = max(max(t.resolutions) for t in live)
    return layers * side * side * SAMPLE_TEXEL_BYTES / 2 ** 20


def fit_texture_budget(targets: List[TargetPlan], budget_mb: float) -> bool:
    """Halve the largest sample textures until all of them fit the budget. True if it bit."""
    bit = False
    while targets and sample_texture_megabytes(targets) > budget_mb:
        t = max((t for t in targets if not t.skipped), key=lambda t: max(t.resolutions))
        top = max(t.resolutions)
        if top <= 8:
            break
        t.resolutions = [r // 2 if r == top else r for r in t.resolutions]
        t.texture_clamped = bit = True
    return bit


# ------------------------------------------------------------------- grouping of targets
def _merged_radius(lo_a, hi_a, lo_b, hi_b) -> np.ndarray:
    """λ of the AABB holding both boxes (broadcasting over the leading axes)."""
    return 0.5 * np.linalg.norm(np.maximum(hi_a, hi_b) - np.minimum(lo_a, lo_b), axis=-1)


GROUPING_UNITS = 1024     # more targets than this are first binned on a grid (the pairwise step is O(n²))


def group_targets(bounds: List[tuple], max_groups: int) -> List[List[int]]:
    """Nearby targets share one bounding volume and one slab stack, so one reflector pass
    takes any number of them: agglomerative clustering of the targets' AABBs into at most
    `max_groups` groups, always merging the two groups whose union has the smallest λ (the
    sample textures of a group grow with λ², and their slab count with its depth). With no
    more targets than groups each keeps its own. Returns lists of indices into `bounds`,
    each sorted, groups in order of their first member."""
    n = len(bounds)
    max_groups = max(int(max_groups), 1)
    if n <= max_groups:
        return [[i] for i in range(n)]
    lo = np.array([b[0] for b in bounds], float)
    hi = np.array([b[1] for b in bounds], float)
    groups = [[i] for i in range(n)]
    if n > GROUPING_UNITS:
        # Bin the centres on a grid of about GROUPING_UNITS cells first; each occupied cell
        # starts as one group.
        c = (lo + hi) / 2
        span = np.maximum(c.max(axis=0) - c.min(axis=0), 1e-12)
        cell = np.maximum(span / np.ceil(GROUPING_UNITS ** (1 / 3)), span.max() * 1e-9)
        _, inverse = np.unique(np.floor((c - c.min(axis=0)) / cell), axis=0, return_inverse=True)
        inverse = inverse.ravel()
        groups = [list(np.flatnonzero(inverse == u)) for u in range(inverse.max() + 1)]
        lo = np.array([lo[g].min(axis=0) for g in groups])
        hi = np.array([hi[g].max(axis=0) for g in groups])
    m = len(groups)
    alive = np.ones(m, bool)
    cost = _merged_radius(lo[:, None], hi[:, None], lo[None], hi[None])
    np.fill_diagonal(cost, np.inf)
    for _ in range(m - max_groups):
        a, b = np.unravel_index(np.argmin(cost), cost.shape)
        a, b = min(a, b), max(a, b)
        groups[a] += groups[b]
        groups[b] = []
        lo[a], hi[a] = np.minimum(lo[a], lo[b]), np.maximum(hi[a], hi[b])
        alive[b] = False
        cost[b, :] = cost[:, b] = np.inf
        row = _merged_radius(lo[a], hi[a], lo, hi)
        row[~alive] = np.inf
        row[a] = np.inf
        cost[a, :] = cost[:, a] = row
    return sorted(sorted(int(i) for i in g) for g in groups if g)


def merged_mesh(name: str, meshes: List[MeshArrays]) -> MeshArrays:
    """One mesh of several targets' triangles, for planning a group's slab stack (only its
    geometry is read; the renderer draws each member with its own appearance)."""
    pos = np.concatenate([m.positions for m in meshes])
    zeros = np.zeros(pos.shape, np.float32)
    return MeshArrays(name, meshes[0].role, pos, zeros, zeros)


# Candidate groups per final group, for the visibility test of many targets: finer than the
# final groups so a group of objects the reflectors do not see is dropped as a whole.
CANDIDATES_PER_GROUP = 4


def _plan_group(meshes: List[MeshArrays], name: str, reflectors, cam, settings, psi, cache):
    if len(meshes) == 1:
        return plan_target(meshes[0], reflectors, cam, settings, psi, cache=cache)
    return plan_target(merged_mesh(name, meshes), reflectors, cam, settings, psi,
                       [m.name for m in meshes], cache)


def black_occluder(reflector: MeshArrays) -> MeshArrays:
    """A reflector as another reflector's target: its geometry, drawn black (the renderer
    draws a reflector member of a slab stack black)."""
    zeros = np.zeros(reflector.positions.shape, np.float32)
    return MeshArrays(reflector.name, ROLE_TARGET, reflector.positions, zeros, zeros)


def plan_targets(meshes: List[MeshArrays], reflectors, cam, settings: Settings, psi: float,
                 cache: dict, limit: int):
    """The targets' plans for the given reflectors, and a note when they were grouped: each
    target alone while `limit` slab stacks take them all, else grouped (group_targets)."""
    limit = max(int(limit), 1)
    if len(meshes) <= limit:
        return [plan_target(t, reflectors, cam, settings, psi, cache=cache) for t in meshes], None
    # Many targets: the visibility test (§4.1 step 2) runs on candidate groups, a fixed
    # number whatever the object count; the groups the reflectors see are then merged into
    # at most `limit` slab stacks.
    live = [i for i, m in enumerate(meshes) if m.bounds() is not None
            and np.all(np.isfinite(m.bounds()[0])) and np.all(np.isfinite(m.bounds()[1]))]
    targets = [plan_target(meshes[i], reflectors, cam, settings, psi, cache=cache)
               for i in range(len(meshes)) if i not in set(live)]
    bounds = [meshes[i].bounds() for i in live]
    candidates = group_targets(bounds, CANDIDATES_PER_GROUP * limit)
    seen = []
    for k, g in enumerate(candidates):
        tp = _plan_group([meshes[live[i]] for i in g], f"candidates {k + 1} ({len(g)} objects)",
                         reflectors, cam, settings, psi, cache)
        if tp.skipped:
            targets.append(tp)
        else:
            seen.append(g)
    lo_hi = [(np.min([bounds[i][0] for i in g], axis=0), np.max([bounds[i][1] for i in g], axis=0))
             for g in seen]
    stacks = group_targets(lo_hi, limit)
    for k, gg in enumerate(stacks):
        members = [meshes[live[i]] for c in gg for i in seen[c]]
        targets.append(_plan_group(members, f"group {k + 1} ({len(members)} objects)",
                                   reflectors, cam, settings, psi, cache))
    note = (f"{len(meshes)} targets: {sum(len(g) for g in seen)} in view of "
            f"{reflectors[0].name if len(reflectors) == 1 else 'a reflector'}, grouped into "
            f"{len(stacks)} slab stacks (one reflector pass takes {limit})")
    return targets, note


def plan_scene(scene: SceneArrays, settings: Settings) -> Plan:
    """Per reflector its own plans of the targets: its mirror rays decide which targets it
    sees and the direction R̄ of their planes (a floor's rays rise, a wall's run level;
    planes placed for their mean would serve neither), and its own ray set."""
    cam = scene.camera
    psi = settings.psi if settings.psi > 0 else default_psi(cam)
    cache: dict = {}                     # the reflectors' MirrorSamples, per size
    plan = Plan([], [], settings, psi, [])
    for refl in scene.reflectors:
        # The other reflectors are black occluders in this one's reflection: the radiance
        # model has one glossy bounce, so a reflector seen in a reflector shows nothing (as
        # Mitsuba's max_depth = 2 renders it), and it hides what lies behind it.
        others = [black_occluder(o) for o in scene.reflectors if o is not refl and o.triangle_count]
        limit = max(int(settings.max_target_groups) - len(others), 1)
        targets, note = plan_targets(scene.targets, [refl], cam, settings, psi, cache, limit)
        targets += [plan_target(o, [refl], cam, settings, psi, cache=cache) for o in others]
        for t in targets:
            t.reflector = refl.name
        plan.targets += targets
        if note:
            plan.notes.append(note)
    if fit_texture_budget(plan.targets, settings.texture_budget_mb):
        plan.notes.append(f"sample textures halved to fit {settings.texture_budget_mb:g} MB")
    if settings.sampling not in SAMPLINGS:
        raise ValueError(f"unknown sampling {settings.sampling!r}; use one of {SAMPLINGS}")
    # The per-vertex mode interpolates one direction per vertex: it keeps the ring pattern.
    lobe = settings.sampling == "LOBE" and not settings.per_vertex
    # One ray set per reflector: its lobe, spaced by the finest δ its visible targets need.
    for refl in scene.reflectors:
        spacings = [t.spacing for t in plan.targets if not t.skipped and t.reflector == refl.name]
        spacing = min(spacings) if spacings else math.inf
        rp = ReflectorPlan(refl.name, sample_rays(refl.shine, settings, spacing),
                           lobe_sample_count(refl.shine, settings, spacing) if lobe else None)
        if settings.per_vertex and refl.triangle_count:
            rp.refined, rp.refine_levels, rp.refine_capped = refine_for_per_vertex(
                refl, cam, per_vertex_edge_angle(psi))
            if rp.refine_capped:
                plan.notes.append(f"{refl.name}: per-vertex refinement stopped at "
                                  f"{rp.refined.triangle_count} triangles")
        plan.reflectors.append(rp)
    return plan


def drawn_scene(scene: SceneArrays, plan: Plan) -> SceneArrays:
    """The scene the passes draw: in per-vertex mode each reflector is replaced by its refined
    copy (in memory; the scene's own arrays are left as they are)."""
    refined = {rp.name: rp.refined for rp in plan.reflectors if rp.refined is not None}
    if not refined:
        return scene
    return replace(scene, meshes=[refined.get(m.name, m) if m.role == ROLE_REFLECTOR else m
                                  for m in scene.meshes])
