"""§5: the sample rays of a reflector's lobe, their weights, and the spacing δ a target asks."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from .planes import distance_to_plane
from .settings import Settings
from ..camera import ray_footprint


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
    the whole cone and over-weighted the centre of each band (docs/tuning.md)."""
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
    plane's distance alone; max_rays still caps it. (An orthographic camera's footprint is
    one width at every distance, camera.ray_footprint: δ = w / l_far.)"""
    l_eo = float(np.linalg.norm(cam.eye - o_bar))
    l_far = distance_to_plane(o_bar, bv, direction, offsets[-1])
    if l_far <= 1e-9 * bv.radius:
        return math.inf
    return ray_footprint(cam, l_eo + l_far, psi) / l_far
