"""GLSL for every pass, and the table of shader specs it is compiled from (once per
process, through GPUShaderCreateInfo).

Each `ShaderSpec` names a shader's vertex inputs, interface, uniforms, samplers and
sources; `get(name)` compiles it and wraps it in a `Shader` whose `set(**uniforms)` raises
on a name the spec does not declare (a uniform the GLSL compiler optimised away is skipped:
it is declared, only unused). The data-texture texel indices come from layout.py as defines.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, Dict, Tuple

import gpu

from ..core import lights
from ..core.envmap import GLSL_ENVMAP_UV
from . import layout

# Slab stacks one reflector pass takes (docs/tuning.md); at most 30: a pixel's targets in
# reach are the bits of an int (lobe_targets, trace_all).
MAX_TARGETS = 16
# A ray whose uv crosses at most this many cells of a target's slab grid walks only their
# slabs (layout.SLAB_GRID); one across more walks the target's whole run.
SLAB_GRID_MAX_CELLS = 4
# A lobe narrower than this half-angle tests each target's box as well as its sphere
# (lobe_targets). The box is grown by at least (|d| + λ) tan(half), at least |d| from 45°
# on: the grown box then holds the pixel itself, and the test can leave nothing out.
LOBE_BOX_MAX_HALF = math.radians(45.0)
MIP_LEVELS = 6
# The resolve averages neighbours whose distance from the eye differs by less than
# RESOLVE_DEPTH of the pixel's own, weighted by a Gaussian in the angle between their mirror
# directions with a width of RESOLVE_SIGMA lobe widths.
RESOLVE_DEPTH = 0.02
RESOLVE_SIGMA = 0.25
# ...and whose colour lies within about RESOLVE_RANGE_K / sqrt(rays) of the pixel's own,
# relative to its brightness plus RESOLVE_FLOOR: the rotated pattern's noise falls as
# 1/sqrt(rays), a real edge does not. The floor keeps a glossy tail's dark pixels, which
# few of their rays light, from rejecting their lit neighbours as edges: that left every
# tail darker than the ground truth (measurements: docs/tuning.md).
RESOLVE_RANGE_K = 1.4
RESOLVE_FLOOR = 0.1


def resolve_range(rays: int) -> float:
    """The colour term's relative range for `rays` rays a pixel (RESOLVE_RANGE_K / √rays)."""
    return RESOLVE_RANGE_K / math.sqrt(max(int(rays), 1))


# Neighbours each side of the pixel: 2 is a 5×5 kernel.
RESOLVE_RADIUS = 2
# In the fused mode the kernel also knows the lobe's own blur on the image, from the distance
# to the nearest thing the pixel's rays hit (the fused pass writes it): a Gaussian in image
# distance RESOLVE_FOOTPRINT times that blur wide, so the average stays sharp at a contact
# and spreads in a soft tail; there the colour term above is relaxed by
# RESOLVE_FOOTPRINT_RANGE (measurements: docs/tuning.md).
RESOLVE_FOOTPRINT = 0.7
RESOLVE_FOOTPRINT_RANGE = 2.0
# ...and a neighbour whose own footprint is under a RESOLVE_NEIGHBOUR_RATIO-th of the
# pixel's counts only within its own (measurements: docs/tuning.md).
RESOLVE_NEIGHBOUR_RATIO = 4.0
# Fraction of a ray's cone (spacing δ times distance) that picks its mip level (RINGS
# sampling; measurements: docs/tuning.md).
MIP_FOOTPRINT = 0.25
# The composite's alpha on reflector samples (1 elsewhere, 0 where nothing is drawn): the
# lattice downsample counts them for the mask, and returns alpha as the drawn fraction.
REFLECTOR_ALPHA = 2.0
# Shadow maps: a tile's side in texels, and the offsets of a shadow lookup in texels of the
# map at the shading point (along the normal, and towards the light, plus SHADOW_SLOPE_BIAS
# texels per unit of the tangent of the light's angle, across which a slanted surface's depth
# changes): docs/tuning.md.
SHADOW_MAP_SIZE = 1024
SHADOW_NORMAL_OFFSET = 0.5
SHADOW_BIAS = 1.0
SHADOW_SLOPE_BIAS = 2.0

# The view ray to a point p (relative to the origin) and p's distance along it. `eye` is
# the camera's centre, homogeneous (core/camera.eye_homogeneous): (eye, 1), or for an
# orthographic camera the point at infinity (-forward, 0); the origin is then on its
# image plane, and the distance is the depth along forward.
VIEW = """
vec3 view_ray(vec3 p)
{
  return normalize(p * eye.w - eye.xyz);
}

float view_distance(vec3 p)
{
  return eye.w > 0.5 ? length(p - eye.xyz) : dot(p, -eye.xyz);
}
"""

FRAME = VIEW + """
const float PI = 3.14159265358979;

void lobe_frame(vec3 n, out vec3 t, out vec3 b)
{
  /* Duff et al. 2017: orthonormal frame without a reference axis (it turns over where
   * n.z changes sign; the lobe is round, so only the ring pattern's phase changes). */
  float s = n.z >= 0.0 ? 1.0 : -1.0;
  float a = -1.0 / (s + n.z);
  float c = n.x * n.y * a;
  t = vec3(1.0 + s * n.x * n.x * a, s * c, -s * n.x);
  b = vec3(c, s + n.y * n.y * a, -n.y);
}
"""

WORLD = GLSL_ENVMAP_UV + """
vec3 world_radiance(vec3 d)
{
  if (use_envmap == 0) {
    return world_color.rgb;
  }
  /* The map is uploaded with one wrapped column on each side (renderer.envmap_texture),
   * so the sampler's bilinear filter wraps across the seam u = 0 ≡ 1 as Blender's does. */
  vec2 uv = envmap_uv(d);
  float w = float(textureSize(envmap, 0).x);
  float x = (fract(uv.x) * (w - 2.0) + 1.0) / w;
  return textureLod(envmap, vec2(x, uv.y), 0.0).rgb * world_color.a;
}
"""

# Where along a ray P + t q (t in [t0, t1] inside the slab; sp: P's offset along R̄, inv_qd:
# 1 / the ray's rate along R̄) a slab's sample texture is read: where the ray crosses the depth
# of the slab's content (LAYER_RANGE.w: its middle, or a flat face in it). In a slab that the
# surface point itself lies in, part of what the texture shows lies behind the point, where
# the ray never goes: there it is read at the middle of the ray's own part of the slab (read
# at the content's depth, clamped to the point, the crowd of boxes on a floor, whose every
# floor point lies in a slab, was 4 % worse; at the content's depth where that lies ahead of
# the point, 2.5 % worse: docs/measurements.md).
SLAB_READ = """
float slab_read_t(vec4 slab, float sp, float inv_qd, float t0, float t1)
{
  return slab.x < sp ? 0.5 * (t0 + t1) : clamp((slab.w - sp) * inv_qd, t0, t1);
}
"""

TRACE = SLAB_READ + """
/* Sample-texture reads of this fragment (the cost the stats report): bilinear reads, two per
 * slab with mip-mapped lookups. */
float slab_reads = 0.0;
float slab_steps = 0.0; /* slab-loop iterations: each fetches its layer's row */

/* Mip level m of a slab, from the atlas layer: level 0 fills [0, S) × [0, S), level m ≥ 1
 * sits at x = S (2 - 2^(1-m)); a slab of resolution res uses res / 2^m texels of each. */
vec4 sample_level(int m, vec2 uv, float layer, float res)
{
  float r = max(floor(res / exp2(float(m))), 1.0);
  float x0 = m == 0 ? 0.0 : layer_size * (2.0 - exp2(1.0 - float(m)));
  vec2 t = clamp(uv, vec2(0.5 / r), vec2(1.0 - 0.5 / r)) * r;
  return textureLod(slabs, vec3((x0 + t.x) / atlas_width, t.y / layer_size, layer), 0.0);
}

/* Trilinear: between the two box-filtered levels around the ray's footprint. Branch-free:
 * llvmpipe runs both sides of a divergent branch anyway. */
vec4 sample_slab(vec2 uv, float layer, float res, float lod)
{
  int m = int(lod);
  int m1 = min(m + 1, mip_levels - 1);
  return mix(sample_level(m, uv, layer, res), sample_level(m1, uv, layer, res), lod - float(m));
}

/* What the slab walk of target j needs from a surface point P and not from the ray: its
 * rows read and P's place in its frame once per pixel, not once per ray (the rows are
 * dynamically indexed uniform reads, which llvmpipe gathers lane by lane). */
struct TargetView {
  vec4 head;      /* TARGET_HEAD: first layer, layers, 1 / 2λ */
  vec3 d;         /* P - c */
  float dd;       /* |d|² */
  vec4 r4;        /* TARGET_AXIS_R: R̄, first plane's offset */
  vec4 u4;        /* TARGET_AXIS_U: u, last plane's offset */
  vec3 v;
  vec4 box;       /* TARGET_UNION_RECT */
  float sp;       /* P's offset along R̄ from c */
  vec2 puv;       /* P in the planes' uv square */
  int index;      /* j: its row of the target table */
};

TargetView target_view(int j, vec3 P)
{
  TargetView tv;
  tv.head = TARGET(j, TARGET_HEAD);
  tv.d = P - TARGET(j, TARGET_CENTER).xyz;
  tv.dd = dot(tv.d, tv.d);
  tv.r4 = TARGET(j, TARGET_AXIS_R);
  tv.u4 = TARGET(j, TARGET_AXIS_U);
  tv.v = TARGET(j, TARGET_AXIS_V).xyz;
  tv.box = TARGET(j, TARGET_UNION_RECT);
  tv.sp = dot(tv.d, tv.r4.xyz);
  tv.puv = vec2(dot(tv.d, tv.u4.xyz), dot(tv.d, tv.v)) * tv.head.z + 0.5;
  tv.index = j;
  return tv;
}

/* Front-to-back "over" of a target's slabs (seen from P: target_view) along the ray
 * P + t q. Each slab's sample texture is read where slab_read_t says, at the mip level where the ray's
 * cone (angular diameter `cone`, radians) covers one texel. Returns premultiplied RGBA
 * and, in t_hit, the distance to the first slab with coverage. */
vec4 trace_view(TargetView tv, vec3 q, float cone, out float t_hit)
{
  t_hit = 1e30;
  vec4 head = tv.head;
  float lam = 0.5 / head.z;
  float b = -dot(tv.d, q); /* the ray's closest approach to c, along the ray */
  if (b < -lam || tv.dd - b * b > lam * lam) {
    return vec4(0.0); /* the ray misses the target's bounding sphere */
  }
  float qd = dot(q, tv.r4.xyz);
  if (qd <= 1e-6) {
    return vec4(0.0); /* parallel to or away from the planes: they are never reached */
  }
  float sp = tv.sp;
  float inv_qd = 1.0 / qd;
  float ta = max((tv.r4.w - sp) * inv_qd, 0.0);
  float tb = (tv.u4.w - sp) * inv_qd;
  if (tb <= 0.0) {
    return vec4(0.0); /* the whole target lies behind the surface point */
  }
  vec2 puv = tv.puv;
  vec2 quv = vec2(dot(q, tv.u4.xyz), dot(q, tv.v)) * head.z;
  vec2 ua = puv + ta * quv;
  vec2 ub = puv + tb * quv;
  vec4 box = tv.box;
  if (any(lessThan(max(ua, ub), box.xy)) || any(greaterThan(min(ua, ub), box.zw))) {
    return vec4(0.0); /* the ray passes beside everything the target's slabs hold */
  }
  /* Where along the ray its uv stays inside that rectangle (uv is linear in t): slabs the
   * ray crosses only before entering or after leaving it cannot be hit. */
  vec2 inv_q = 1.0 / max(abs(quv), vec2(1e-12)) * sign(quv + vec2(1e-30));
  vec2 tl = (box.xy - puv) * inv_q;
  vec2 th = (box.zw - puv) * inv_q;
  vec2 tmin = min(tl, th);
  vec2 tmax = max(tl, th);
  float t_in = max(max(tmin.x, tmin.y), ta);
  float t_out = min(min(tmax.x, tmax.y), tb);
  vec4 acc = vec4(0.0);
  int last = int(head.x) + int(head.y);
  int grid_first = 0;
  {
    /* the cells of the union rectangle the ray's uv crosses between t_in and t_out: only
     * the slabs whose rectangles reach them can be read (layout.SLAB_GRID); a ray across
     * more than SLAB_GRID_MAX_CELLS of them walks them all */
    vec2 u0 = puv + t_in * quv;
    vec2 u1 = puv + t_out * quv;
    vec2 bs = max(box.zw - box.xy, vec2(1e-30)) / float(SLAB_GRID);
    ivec2 c0 = clamp(ivec2(floor((min(u0, u1) - box.xy) / bs)), ivec2(0), ivec2(SLAB_GRID - 1));
    ivec2 c1 = clamp(ivec2(floor((max(u0, u1) - box.xy) / bs)), ivec2(0), ivec2(SLAB_GRID - 1));
    if ((c1.x - c0.x + 1) * (c1.y - c0.y + 1) <= SLAB_GRID_MAX_CELLS) {
      int lo = 1 << 20;
      int hi = 0;
      for (int y = c0.y; y <= c1.y; y++) {
        for (int x = c0.x; x <= c1.x; x++) {
          int k = y * SLAB_GRID + x;
          int v = int(TARGET(tv.index, TARGET_GRID0 + k / 4)[k % 4]);
          if (v > 0) {
            lo = min(lo, v % SLAB_GRID_BASE);
            hi = max(hi, v / SLAB_GRID_BASE);
          }
        }
      }
      if (hi == 0) {
        return vec4(0.0);
      }
      grid_first = lo;
      last = min(last, hi);
    }
  }
  /* the first slab whose far plane lies past where the ray meets the content rectangle:
   * a binary search over the slabs' far offsets (increasing along R̄), not a walk past
   * every slab in front of it (a crowd's stacks hold 30) */
  float s_in = sp + t_in * qd;
  /* less a margin for the rounding of s_in: the loop's own test below decides at the edge */
  float s_skip = s_in - 1e-4 * (abs(sp) + t_in * qd + lam);
  int first = max(int(head.x), grid_first);
  for (int hi = last; first < hi;) {
    int mid = (first + hi) / 2;
    if (LAYER(mid, LAYER_RANGE).y < s_skip) {
      first = mid + 1;
    }
    else {
      hi = mid;
    }
  }
  for (int l = first; l < last; l++) {
    slab_steps += 1.0;
    vec4 slab = LAYER(l, LAYER_RANGE); /* near, far, resolution, its content's depth */
    float t1 = (slab.y - sp) * inv_qd;
    if (t1 <= 0.0 || t1 < t_in) {
      continue; /* slab behind the surface point, or before the ray reaches the content */
    }
    float t0 = max((slab.x - sp) * inv_qd, 0.0);
    if (t0 > t_out) {
      break; /* the ray has left the content's rectangle for good */
    }
    float tc = slab_read_t(slab, sp, inv_qd, t0, t1);
    vec2 uv = puv + tc * quv;
    vec4 rect = LAYER(l, LAYER_RECT);
    if (any(lessThan(uv, rect.xy)) || any(greaterThan(uv, rect.zw))) {
      continue;
    }
#ifdef USE_MIP
    float texels = cone * tc * head.z * slab.z;
    float lod = clamp(log2(max(texels, 1.0)), 0.0, float(mip_levels - 1));
    vec4 s = sample_slab(uv, LAYER(l, LAYER_TILE).x, slab.z, lod);  /* one slab a layer */
    slab_reads += 2.0;
#else
    vec2 tt = clamp(uv, vec2(0.5 / slab.z), vec2(1.0 - 0.5 / slab.z)) * slab.z;
    vec4 tile = LAYER(l, LAYER_TILE); /* its array layer and square (planning.pack_slabs) */
    vec4 s = textureLod(slabs, vec3((tile.y + tt.x) / atlas_width, (tile.z + tt.y) / layer_size, tile.x), 0.0);
    slab_reads += 1.0;
#endif
    if (s.a > 0.0 && t_hit > 1e29) {
      t_hit = t0;
    }
    acc += (1.0 - acc.a) * s;
    if (acc.a > 0.999) {
      break;
    }
  }
  return acc;
}

vec4 trace_target(int j, vec3 P, vec3 q, float cone, out float t_hit)
{
  return trace_view(target_view(j, P), q, cone, t_hit);
}

/* Whether the ray p + t r, t >= 0, meets the box [lo, hi] (slab method). */
bool ray_meets_box(vec3 p, vec3 r, vec3 lo, vec3 hi)
{
  vec3 inv = 1.0 / max(abs(r), vec3(1e-12)) * sign(r + vec3(1e-30));
  vec3 t0 = (lo - p) * inv;
  vec3 t1 = (hi - p) * inv;
  vec3 tn = min(t0, t1);
  vec3 tf = max(t0, t1);
  return min(min(tf.x, tf.y), tf.z) >= max(max(max(tn.x, tn.y), tn.z), 0.0);
}

/* The targets the lobe's cone (half-angle lobe_half around R) can reach from P, as a bit
 * mask: the rays of a pixel skip every other target. A target is reached where the cone
 * meets its bounding sphere and, for a cone narrower than LOBE_BOX_MAX_HALF, its box (a
 * ground cut into parts has parts whose spheres overlap the whole lobe and boxes it misses). */
int lobe_targets(vec3 P, vec3 R)
{
  int mask = 0;
  int n = min(target_count, MAX_TARGETS);
  /* angle(R, d) <= lobe_half + asin(λ/|d|), as cos(angle) >= cos of that sum, times |d|:
   * no inverse trigonometry per target */
  float ch = cos(lobe_half);
  float sh = sin(lobe_half);
  float th = lobe_half < LOBE_BOX_MAX_HALF ? sh / ch : -1.0;
  for (int j = 0; j < n; j++) {
    float lam = 0.5 / TARGET(j, TARGET_HEAD).z;
    vec3 d = TARGET(j, TARGET_CENTER).xyz - P;
    float d2 = dot(d, d);
    bool reach = d2 <= lam * lam || dot(R, d) >= ch * sqrt(d2 - lam * lam) - sh * lam;
    if (reach && th >= 0.0) {
      /* A lookup lands within `read` of the box (planning.read_reach), and a point of the
       * cone at depth s along R lies within s tan(lobe_half) of the axis: the axis meets
       * the box grown by both at the farthest depth (|d| + λ + read); a margin for the
       * rounding of coordinates relative to the eye. */
      vec4 lo = TARGET(j, TARGET_BOX_LO);
      float dist = sqrt(d2);
      float grow = (dist + lam + lo.w) * th + lo.w + 1e-4 * lam + 1e-6 * (length(P) + dist);
      reach = ray_meets_box(P, R, lo.xyz - grow, TARGET(j, TARGET_BOX_HI).xyz + grow);
    }
    if (reach) {
      mask |= 1 << j;
    }
  }
  return mask;
}

/* All targets of `live` along one ray, nearest first, so a nearer target hides a farther
 * one; in t_near the distance to the nearest covered slab (1e30 where none is). Only the
 * targets a ray hits need ordering, and a ray hits one or two: the three nearest hits are
 * kept in order in registers (a dynamically indexed array of every target was most of the
 * pass on llvmpipe), and a fourth composites the farthest two into one. */
vec4 over(vec4 front, vec4 back)
{
  return front + (1.0 - front.a) * back;
}

vec4 trace_all(vec3 P, vec3 q, float cone, int live, out float t_near)
{
  t_near = 1e30;
  if (bitCount(live) == 1) {
    /* one target in reach (most pixels): no ordering to do */
    return trace_target(findLSB(live), P, q, cone, t_near);
  }
  vec4 c0 = vec4(0.0), c1 = vec4(0.0), c2 = vec4(0.0);
  float d0 = 1e30, d1 = 1e30, d2 = 1e30;
  for (int rest = live & ((1 << min(target_count, MAX_TARGETS)) - 1); rest != 0; rest &= rest - 1) {
    float d;
    vec4 c = trace_target(findLSB(rest), P, q, cone, d);
    if (c.a <= 0.0) {
      continue;
    }
    if (d < d1) {
      c2 = over(c1, c2);
      d2 = d1;
      if (d < d0) {
        c1 = c0;
        d1 = d0;
        c0 = c;
        d0 = d;
      }
      else {
        c1 = c;
        d1 = d;
      }
    }
    else if (d < d2) {
      c2 = over(c, c2);
      d2 = d;
    }
    else {
      c2 = over(c2, c);
    }
  }
  t_near = d0;
  return over(c0, over(c1, c2));
}

/* Lobe frame and the fragment's validity test shared by the fused and multi-pass shaders.
 * The Phong lobe is zero below the shading horizon and for a view from behind, as in the
 * Mitsuba plugin. */
bool surface_frame(out vec3 P, out vec3 N, out vec3 R, out vec3 T, out vec3 B)
{
  P = wpos;
  N = normalize(wnrm);
  vec3 V = view_ray(wpos);
  if (!gl_FrontFacing || dot(N, -V) <= 0.0 || any(isnan(N))) {
    return false;
  }
  R = reflect(V, N);
  lobe_frame(R, T, B);
  return true;
}

#ifdef USE_LOBE
/* Per-pixel rotation and radial shift of the ray pattern (interleaved gradient noise,
 * Jimenez 2014): neighbouring pixels use different rays, so the pattern's rings become
 * fine noise. Without it every pixel uses the same lattice. */
vec2 pattern_shift()
{
  if (rotate_pattern == 0) {
    return vec2(0.0, 0.5);
  }
  const vec3 ign = vec3(0.06711056, 0.00583715, 52.9829189);
  return vec2(fract(ign.z * fract(dot(gl_FragCoord.xy, ign.xy))),
              fract(ign.z * fract(dot(gl_FragCoord.xy + vec2(5.0, 11.0), ign.xy))));
}

/* Ray i of `ray_count` drawn from the Phong pdf p = (n+1)/(2π) cos^n α inside the lobe's
 * cone (u < lobe_u_max = 1 - cos^(n+1) of its half-angle, the ring pattern's cone): a
 * Fibonacci lattice in (u = 1 - cos^(n+1) α, β), equal weights, and in `cone` the angular
 * size of its solid angle Ω_s = u_max / (N p) (Křivánek and Colbert 2008) for the mip
 * level. Logs keep shine up to 1e7 in float32: 1 - cos² α = -expm1(2 ln(1-u) / (n+1)). */
vec3 ray_direction(int i, vec3 T, vec3 B, vec3 R, out float k, out float cone)
{
  float n1 = shine + 1.0;
  k = 1.0 / float(ray_count);
  if (ray_count == 1) {
    cone = lobe_footprint * sqrt(2.0 * PI * lobe_u_max / n1);
    return R;
  }
  vec2 shift = pattern_shift();
  float u = lobe_u_max * (float(i) + shift.y) / float(ray_count);
  float e = log(max(1.0 - u, 1e-30)) / n1;          /* ln cos α */
  float sin2 = abs(2.0 * e) < 1e-3 ? -2.0 * e * (1.0 + e) : 1.0 - exp(2.0 * e);
  float sa = sqrt(clamp(sin2, 0.0, 1.0));
  float ca = exp(e);
  float beta = 2.0 * PI * fract(float(i) * 0.6180339887 + shift.x);
  cone = lobe_footprint * sqrt(2.0 * PI * lobe_u_max / (float(ray_count) * n1 * exp(shine * e)));
  return normalize(T * (sa * cos(beta)) + B * (sa * sin(beta)) + R * ca);
}
#else
/* Ray i of the ring pattern, its weight k_i, and the cone that picks its mip level: a
 * fraction of the ring spacing δ. */
vec3 ray_direction(int i, vec3 T, vec3 B, vec3 R, out float k, out float cone)
{
  vec4 r = texelFetch(rays, ivec2(RAY_DIR, i), 0);
  k = r.w;
  cone = MIP_FOOTPRINT * ray_spacing;
  return normalize(T * r.x + B * r.y + R * r.z);
}
#endif
"""

REFLECTOR_VERT = """
void main()
{
  wpos = pos;
  wnrm = nrm;
  gl_Position = view_proj * vec4(pos, 1.0);
}
"""

FUSED_FRAG = """
void main()
{
  vec3 P, N, R, T, B;
  if (!surface_frame(P, N, R, T, B)) {
    fragColor = vec4(0.0, 0.0, 0.0, 1.0);
    readCount = vec4(0.0, 1.0, 0.0, 0.0);
    return;
  }
  vec3 sum = vec3(0.0);
  float t_min = 1e30;
  int live = lobe_targets(P, R);
  /* one target in reach (most pixels): its rows and P's place in its frame once, for
   * every ray */
  bool single = bitCount(live) == 1;
  TargetView view;
  if (single) {
    view = target_view(findLSB(live), P);
  }
#ifdef USE_LOBE
  if (live == 0 && use_envmap == 0 && dot(R, N) > sin(lobe_half)) {
    /* No target in reach and the whole cone above the horizon: every ray sees the constant
     * world, and the rays' equal weights sum to one. Most of a large reflector's pixels. */
    fragColor = vec4(world_color.rgb, 1.0);
    readCount = vec4(0.0, 1.0, 0.0, t_min);
    return;
  }
#endif
  for (int i = 0; i < ray_count; i++) {
    float k, cone, t_near;
    vec3 q = ray_direction(i, T, B, R, k, cone);
    if (dot(q, N) <= 0.0) {
      continue;
    }
    vec4 hit;
    if (single) {
      hit = trace_view(view, q, cone, t_near);
    }
    else {
      hit = trace_all(P, q, cone, live, t_near);
    }
    sum += k * (hit.rgb + (1.0 - hit.a) * world_radiance(q));
    if (hit.a > 0.0) {
      t_min = min(t_min, t_near);
    }
  }
  fragColor = vec4(sum, 1.0);
  /* (reads, 1 + targets in reach: shaded, steps, distance to the nearest thing a ray hit:
   * the resolve's footprint) */
  readCount = vec4(slab_reads, 1.0 + float(bitCount(live)), slab_steps, t_min);
}
"""

# Multi-pass (the paper's structure): one reflect texture per sample ray, then its weighted
# blend with the environment into an accumulator.
REFLECT_FRAG = """
void main()
{
  vec3 P, N, R, T, B;
  if (!surface_frame(P, N, R, T, B)) {
    fragColor = vec4(0.0, 0.0, 0.0, 1.0);
    return;
  }
  float k, cone;
  vec3 q = ray_direction(ray_index, T, B, R, k, cone);
  float t_near;
  fragColor = dot(q, N) <= 0.0 ? vec4(0.0, 0.0, 0.0, 1.0) : trace_all(P, q, cone, lobe_targets(P, R), t_near);
}
"""

BLEND_FRAG = """
void main()
{
  vec3 P, N, R, T, B;
  if (!surface_frame(P, N, R, T, B)) {
    fragColor = vec4(0.0);
    return;
  }
  float k, cone;
  vec3 q = ray_direction(ray_index, T, B, R, k, cone);
  if (dot(q, N) <= 0.0) {
    fragColor = vec4(0.0);
    return;
  }
  vec4 refl = texelFetch(reflect_tex, ivec2(gl_FragCoord.xy), 0);
  fragColor = vec4(k * (refl.rgb + (1.0 - refl.a) * world_radiance(q)), 0.0);
}
"""

# The paper's per-vertex mode: the texture coordinate of one slab for one ray is computed at
# the vertices and interpolated; a vertex whose ray misses the slab clamps to the border.
PER_VERTEX_VERT = """
void main()
{
  vec3 N = normalize(nrm);
  vec3 V = view_ray(pos);
  vec3 R = reflect(V, N);
  vec3 T, B;
  lobe_frame(R, T, B);
  vec4 r = texelFetch(rays, ivec2(RAY_DIR, ray_index), 0);
  vec3 q = normalize(T * r.x + B * r.y + R * r.z);
  vec4 head = TARGET(target_index, TARGET_HEAD);
  vec3 c = TARGET(target_index, TARGET_CENTER).xyz;
  vec3 rbar = TARGET(target_index, TARGET_AXIS_R).xyz;
  vec3 u = TARGET(target_index, TARGET_AXIS_U).xyz;
  vec3 v = TARGET(target_index, TARGET_AXIS_V).xyz;
  vec4 slab = LAYER(layer_index, LAYER_RANGE);
  float qd = dot(q, rbar);
  float tm = 0.5 * (slab.x + slab.y) - dot(pos - c, rbar);
  vec3 d = pos - c;
  vec2 puv = vec2(dot(d, u), dot(d, v)) * head.z + 0.5;
  vec2 quv = vec2(dot(q, u), dot(q, v));
  vec2 uv;
  if (qd > 1e-6) {
    /* Also where the slab's middle lies behind the vertex (tm < 0): the line's crossing
     * continues the coordinate smoothly, and the fragment drops what lies behind (slab_t). */
    uv = puv + (tm / qd) * quv * head.z;
  }
  else {
    /* The ray never meets this plane: clamp to the border it heads for (the paper's
     * "miss" case), so the interpolation does not sweep across the texture. */
    uv = clamp(puv + quv * (1e4 / max(length(quv), 1e-12)), vec2(-1.0), vec2(2.0));
  }
  slab_uv = uv;
  slab_t = tm;
  wpos = pos;
  wnrm = nrm;
  gl_Position = view_proj * vec4(pos, 1.0);
}
"""

PER_VERTEX_FRAG = """
void main()
{
  vec3 N = normalize(wnrm);
  vec3 V = view_ray(wpos);
  if (!gl_FrontFacing || dot(N, -V) <= 0.0) {
    fragColor = vec4(0.0);
    return;
  }
  /* tm is linear in the position, so its interpolation is exact: a fragment whose slab lies
   * behind it, or whose coordinate leaves the plane's square, sees nothing of this slab. */
  if (slab_t <= 0.0 || any(lessThan(slab_uv, vec2(0.0))) || any(greaterThan(slab_uv, vec2(1.0)))) {
    fragColor = vec4(0.0);
    return;
  }
  float res = LAYER(layer_index, LAYER_RANGE).z;
  vec2 t = clamp(slab_uv, vec2(0.5 / res), vec2(1.0 - 0.5 / res)) * res;
  vec4 tile = LAYER(layer_index, LAYER_TILE);
  fragColor = textureLod(slabs, vec3((tile.y + t.x) / atlas_width, (tile.z + t.y) / layer_size, tile.x), 0.0);
}
"""

# The composite's reflectors: drawn through the antialiasing lattice's camera (view_proj),
# they read their reflection where the camera itself (screen_proj) sees the fragment.
ACCUM_VERT = """
void main()
{
  wpos = pos;
  wnrm = nrm;
  screen = screen_proj * vec4(pos, 1.0);
  gl_Position = view_proj * vec4(pos, 1.0);
}
"""

# A reflector's surface at a composite sample or a pixel: its normal N and view direction V
# (false where its back faces the eye), and its Principled lobe (principled = (metallic, f0,
# lit, shine)): weighted by metallic x Base Color + (1 - metallic) x Schlick's Fresnel F;
# metallic 1 is the unlit model's tint.
REFLECTOR_SURFACE = VIEW + """
bool reflector_facing(out vec3 N, out vec3 V)
{
  N = normalize(wnrm);
  V = view_ray(wpos);
  if (any(isnan(N))) {
    N = -V;            /* an unknown normal: facing the eye (its reflection is computed so) */
  }
  return gl_FrontFacing && dot(N, -V) > 0.0;
}

vec3 reflector_lobe(vec3 N, vec3 V, out float F)
{
  float m = principled.x;
  F = principled.y + (1.0 - principled.y) * pow(1.0 - clamp(dot(N, -V), 0.0, 1.0), 5.0);
  return m * tint.rgb + (1.0 - m) * vec3(F);
}
"""
ACCUM_FRAG = """
void main()
{
  vec3 N, V;
  if (!reflector_facing(N, V)) {
    fragColor = vec4(0.0, 0.0, 0.0, REFLECTOR_ALPHA);
    return;
  }
  /* The reflection (and a lit reflector's own light) was computed once per output pixel, the
   * composite samples several points of a pixel. With own_pixel (a lobe sampled by rays
   * that differ from pixel to pixel, one reflection texel per pixel) each sample takes its
   * own pixel's reflection, as Mitsuba's box filter averages the pixel's own area (read
   * bilinearly, a contact's glossy reflection was a pixel wider: docs/measurements.md).
   * Otherwise (a mirror's single ray, whose sharp edges the interpolation antialiases; a
   * draft's coarser reflection), and where the pixel's centre is off the reflector, it is
   * read bilinearly at the sample's position and renormalised by its coverage (alpha 1 on
   * reflector pixels, 0 elsewhere) so no dark fringe bleeds in. */
  vec2 at = screen.xy / screen.w * 0.5 + 0.5;
  vec4 c = vec4(0.0);
  if (own_pixel != 0.0) {
    ivec2 size = textureSize(accum_tex, 0);
    c = texelFetch(accum_tex, min(ivec2(clamp(at, 0.0, 1.0) * vec2(size)), size - 1), 0);
  }
  if (c.a < 0.5) {
    c = textureLod(accum_tex, at, 0.0);
  }
  float F;
  vec3 col = reflector_lobe(N, V, F) * c.rgb / max(c.a, 1e-4);
#ifdef USE_LIGHTS
  vec4 l = textureLod(light_tex, at, 0.0);
  col += l.rgb / max(l.a, 1e-4);
#endif
  fragColor = vec4(col, REFLECTOR_ALPHA);
}
"""
# A lit reflector's own light, once per pixel (renderer.pass_reflector_light): the lights'
# highlights in its lobe and its dielectric diffuse part (1 - metallic)(1 - F) Base Color
# lit by the scene's lights; alpha 1 marks its pixels for the composite's lookup.
REFLECTOR_LIGHT_FRAG = """
void main()
{
  vec3 N, V;
  if (!reflector_facing(N, V) || principled.z == 0.0) {
    fragColor = vec4(0.0, 0.0, 0.0, 1.0);
    return;
  }
  float F;
  vec3 lobe = reflector_lobe(N, V, F);
  float m = principled.x;
  vec3 diffuse, spec;
  surface_light(wpos, N, vec3(0.0), reflect(V, N), principled.w, m < 1.0, true, diffuse, spec);
  fragColor = vec4(lobe * spec + (1.0 - m) * (1.0 - F) * tint.rgb * diffuse, 1.0);
}
"""

# The resolve's guide, per visible reflector pixel: its mirror direction R in units of the
# lobe's width σ = 1/√shine (so two pixels' difference is their directions' angle over σ)
# and its distance from the eye (camera.depth_offset: from an orthographic view's equivalent
# eye); R = 0 where the rays were not rotated per pixel.
GUIDE_FRAG = VIEW + """
void main()
{
  vec3 V = view_ray(wpos);
  vec3 R = reflect(V, normalize(wnrm));
  guide = vec4(jittered != 0 ? R * sqrt(max(shine, 1.0)) : vec3(0.0),
               view_distance(wpos) + depth_offset);
}
"""

# Edge-aware resolve of a per-pixel rotated ray pattern: each pixel averages the 5 × 5
# pixels around it whose mirror direction is within a fraction of the lobe's width of its
# own and whose distance is close, so neighbouring pixels' different rays add up to up to
# 25× as many directions where that blurs the reflection by less than the lobe does (a flat
# floor), and to nothing where the reflection changes fast across pixels (a small convex
# mirror) or at a depth edge. With `use_footprint` (the fused mode's hit distances) the
# kernel is also a Gaussian of a fraction of the lobe's blur on the image (a much sharper
# neighbour's own); without, the neighbours must be near the pixel's colour.
RESOLVE_FRAG = """
/* 1/s² of the footprint kernel at a pixel whose guide is g and whose rays' nearest hit lies
 * at t: s is RESOLVE_FOOTPRINT of the lobe's own blur on the image, in pixels (one σ =
 * 1/√shine of angle, at distance t, seen from the eye across d + t, or by parallel rays for
 * an orthographic camera, whose pixel_size is its pixel's width). */
float footprint_inv2(float t, vec4 g)
{
  float footprint = t / ((pixel_size + (g.w + t) * pixel_angle) * max(length(g.xyz), 1e-6));
  float s = max(RESOLVE_FOOTPRINT * footprint, 1e-3);
  return 1.0 / (s * s);
}

void main()
{
  ivec2 p = ivec2(gl_FragCoord.xy);
  vec4 c = texelFetch(src, p, 0);
  vec4 g = texelFetch(guide_tex, p, 0);
  if (dot(g.xyz, g.xyz) < 0.25) {
    fragColor = c;
    return;
  }
  ivec2 size = textureSize(src, 0);
  vec3 c0 = c.rgb / max(c.a, 1e-4);
  float scale = resolve_range * (max(max(c0.r, c0.g), c0.b) + resolve_floor);
  float inv_s2 = 0.0;
  float range_scale = scale;
  if (use_footprint != 0) {
    range_scale *= RESOLVE_FOOTPRINT_RANGE;
    /* the kernel stays a fraction of the lobe's blur, so it adds little blur where the
     * reflection is sharp (contact) and averages widely in a soft tail */
    inv_s2 = footprint_inv2(texelFetch(hit_tex, p, 0).w, g);
  }
  vec3 sum = vec3(0.0);
  float wsum = 0.0;
  for (int y = -RESOLVE_RADIUS; y <= RESOLVE_RADIUS; y++) {
    for (int x = -RESOLVE_RADIUS; x <= RESOLVE_RADIUS; x++) {
      ivec2 q = clamp(p + ivec2(x, y), ivec2(0), size - 1);
      vec4 gq = texelFetch(guide_tex, q, 0);
      vec3 dr = (gq.xyz - g.xyz) / resolve_sigma;
      float dd = abs(gq.w - g.w) / max(g.w, 1e-6);
      float w = dd < resolve_depth && dot(gq.xyz, gq.xyz) > 0.25 ? exp(-0.5 * dot(dr, dr)) : 0.0;
      vec4 cq = texelFetch(src, q, 0);
      /* colour renormalised by coverage, as the composite reads it */
      vec3 cn = cq.rgb / max(cq.a, 1e-4);
      /* within the footprint (inv_s2 is 0 without one), and near the pixel's own colour:
       * the rotated pattern's noise is averaged away, a real edge of the reflection (sharp
       * where a target touches the reflector) is kept */
      vec3 dc = (cn - c0) / range_scale;
      /* ...and within the neighbour's own footprint where that is under a
       * RESOLVE_NEIGHBOUR_RATIO-th of the pixel's: among many objects a neighbour whose rays
       * meet a much nearer one has a sharp reflection, which the pixel's wide kernel would
       * smear into the gap */
      float inv_q2 = inv_s2;
      if (use_footprint != 0) {
        float inv_n2 = footprint_inv2(texelFetch(hit_tex, q, 0).w, gq);
        inv_q2 = inv_n2 > RESOLVE_NEIGHBOUR_RATIO * RESOLVE_NEIGHBOUR_RATIO * inv_s2 ? inv_n2 : inv_s2;
      }
      w *= exp(-0.5 * float(x * x + y * y) * inv_q2 - 0.5 * dot(dc, dc));
      sum += w * cn;
      wsum += w;
    }
  }
  fragColor = vec4(c.a * sum / max(wsum, 1e-6), c.a);
}
"""

APPEARANCE_VERT = """
void main()
{
  v_color = col;
  v_uv = uv;
  v_pos = pos;
  v_nrm = nrm;
  gl_Position = view_proj * vec4(pos, 1.0);
}
"""

# Direct light of the lit radiance model (core/lights.py), with shadows from the shadow atlas
# (gpu_passes/shadows.py): each light's map holds the light-space distance of the nearest
# surface, compared at the shading point moved SHADOW_NORMAL_OFFSET texels along its normal
# and SHADOW_BIAS (+ the slope term) texels towards the light; one bilinear comparison of the
# 2 x 2 texels around it filters the edge (docs/tuning.md).
# (No LIGHTING shader includes FRAME, which defines PI for the slab walk.)
LIGHTING = "const float PI = 3.14159265358979;\n" + GLSL_ENVMAP_UV + """
/* The world's light on a Lambertian surface of normal n (core/lights.py: A(n), interpolated
 * from its table, core/lights.envmap_ambient_map, for an environment map; the constant
 * otherwise). Its columns wrap in u; its first and last rows are the poles. */
vec3 ambient_at(vec3 n)
{
  if (!use_ambient_map || dot(n, n) == 0.0) {     /* an unknown normal: the mean */
    return ambient;
  }
  vec2 uv = envmap_uv(n);
  float x = fract(uv.x) * float(AMBIENT_COLS) - 0.5;
  float y = clamp(uv.y, 0.0, 1.0) * float(AMBIENT_ROWS - 1);     /* rows from pole to pole */
  int x0 = int(floor(x));
  int y0 = min(int(y), AMBIENT_ROWS - 2);
  float fx = x - float(x0);
  float fy = y - float(y0);
  int xa = (x0 + AMBIENT_COLS) % AMBIENT_COLS;
  int xb = (x0 + 1) % AMBIENT_COLS;
  vec3 low = mix(AMBIENT_MAP(y0 * AMBIENT_COLS + xa), AMBIENT_MAP(y0 * AMBIENT_COLS + xb), fx);
  vec3 high = mix(AMBIENT_MAP((y0 + 1) * AMBIENT_COLS + xa),
                  AMBIENT_MAP((y0 + 1) * AMBIENT_COLS + xb), fx);
  return mix(low, high, fy);
}

float light_distance(int i, int kind, vec3 q)
{
  /* a sun's from its anchor (shadows.block_rows), so the map holds for any origin */
  vec3 d = q - LIGHT(i, LIGHT_POSITION).xyz;
  return kind == 0 ? -dot(d, LIGHT(i, LIGHT_DIRECTION).xyz) : length(d);
}

/* One bilinear comparison in the shadow atlas: the 2 x 2 texels of `tile` around t (texel
 * units), weighted by its position. */
float shadow_tap(ivec2 tile, int size, vec2 t, float ref)
{
  vec2 f = fract(t);
  ivec2 b = ivec2(floor(t));
  vec4 lit;
  for (int k = 0; k < 4; k++) {
    ivec2 ij = clamp(b + ivec2(k & 1, k >> 1), ivec2(0), ivec2(size - 1));
    lit[k] = ref <= texelFetch(shadow_atlas, tile + ij, 0).r ? 1.0 : 0.0;
  }
  return mix(mix(lit.x, lit.y, f.x), mix(lit.z, lit.w, f.x), f.y);
}

float visibility(int i, int kind, vec3 p, vec3 n, float dist, float cos_l)
{
  if (LIGHT(i, LIGHT_HEAD).y == 0.0) {
    return 1.0;
  }
  float texel = LIGHT(i, LIGHT_COLOR).w * (kind == 0 ? 1.0 : dist);
  vec3 q = p + n * (SHADOW_NORMAL_OFFSET * texel);
  int face = 0;
  if (LIGHT(i, LIGHT_DIRECTION).w > 1.5) {      /* a cube: the face the point lies in */
    vec3 v = q - LIGHT(i, LIGHT_POSITION).xyz;
    vec3 a = abs(v);
    if (a.x >= a.y && a.x >= a.z) {
      face = v.x > 0.0 ? 0 : 1;
    }
    else if (a.y >= a.z) {
      face = v.y > 0.0 ? 2 : 3;
    }
    else {
      face = v.z > 0.0 ? 4 : 5;
    }
  }
  int base = LIGHT_FACE0_0 + 4 * face;
  mat4 m = mat4(LIGHT(i, base), LIGHT(i, base + 1), LIGHT(i, base + 2), LIGHT(i, base + 3));
  vec4 c = m * vec4(q, 1.0);
  vec2 uv = c.xy / c.w * 0.5 + 0.5;
  if (any(lessThan(uv, vec2(0.0))) || any(greaterThan(uv, vec2(1.0)))) {
    return 1.0;
  }
  int size = int(shadow_tile);
  /* the surface's depth changes by tan(angle to the light) per texel across the filter */
  float tan_l = sqrt(max(1.0 - cos_l * cos_l, 0.0)) / max(cos_l, 1e-3);
  float ref = light_distance(i, kind, q) - (SHADOW_BIAS + SHADOW_SLOPE_BIAS * min(tan_l, 8.0)) * texel;
  vec2 t = uv * float(size) - 0.5;
  int tile_index = int(LIGHT(i, LIGHT_POSITION).w) + face;      /* the atlas's tiles, row by row */
  ivec2 tile = ivec2(tile_index % shadow_columns, tile_index / shadow_columns) * size;
#ifndef SOFT_SHADOWS
  return shadow_tap(tile, size, t, ref);
#else
  float stratum = LIGHT(i, LIGHT_HIGHLIGHT).y;
  if (stratum <= 0.0) {
    return shadow_tap(tile, size, t, ref);
  }
  /* A sample of a light with a size: its edge blurred by the penumbra its stratum casts,
   * stratum x (receiver - blocker) (over the blocker's distance for a point), the blocker
   * the nearest depth found across the widest blur. */
  /* the receiver's own depth changes by tan_l texels per texel: a tap r texels away
   * compares against ref less that (receiver-plane bias), so a sloped floor does not
   * shadow itself */
  float slope = min(tan_l, 8.0) * texel;
  float reach = 0.5 * SOFT_MAX_TEXELS * 1.41421356;
  float blocker = 3e38;
  for (int k = 0; k < 5; k++) {       /* the point itself, then four taps at the reach */
    vec2 o = k == 0 ? vec2(0.0) : vec2((k - 1) & 1, (k - 1) >> 1) * 2.0 - 1.0;
    ivec2 ij = clamp(ivec2(floor(t + o * (0.5 * SOFT_MAX_TEXELS) + 0.5)), ivec2(0), ivec2(size - 1));
    float d = texelFetch(shadow_atlas, tile + ij, 0).r;
    blocker = d < ref - slope * (k == 0 ? 1.0 : reach) ? min(blocker, d) : blocker;
  }
  if (blocker > 1e38) {
    return shadow_tap(tile, size, t, ref);
  }
  float delta = max(ref - blocker, 0.0);
  float spread = kind == 0 ? stratum * delta : stratum * delta / max(dist - delta, 1e-4 * dist);
  float w = min(spread / texel, SOFT_MAX_TEXELS);
  if (w < 0.5) {
    return shadow_tap(tile, size, t, ref);
  }
  /* a 2 x 2 box of bilinear taps across the penumbra's width */
  float sum = 0.0;
  for (int k = 0; k < 4; k++) {
    vec2 o = (vec2(k & 1, k >> 1) * 2.0 - 1.0) * (0.5 * w);
    sum += shadow_tap(tile, size, t + o, ref - slope * length(o));
  }
  return 0.25 * sum;
#endif
}

/* (falloff without n.l, direction to the light, distance) of light i at p: 1 for a sun,
 * 1 / r^2 for the others, times a spot's cone or an area sample's emitter cosine. */
float light_scale(int i, int kind, vec3 p, out vec3 l, out float dist)
{
  if (kind == 0) {
    l = LIGHT(i, LIGHT_DIRECTION).xyz;
    dist = 1.0;
    return 1.0;
  }
  vec3 d = LIGHT(i, LIGHT_POSITION).xyz - p;
  dist = length(d);
  l = d / max(dist, 1e-20);
  float s = 1.0 / max(dist * dist, 1e-12);
  float cos_a = -dot(l, LIGHT(i, LIGHT_DIRECTION).xyz);
  if (kind == 2) {
    vec4 head = LIGHT(i, LIGHT_HEAD);
    vec2 off = LIGHT(i, LIGHT_HIGHLIGHT).zw;
    if (off != vec2(0.0)) {
      /* a sample of a spot with a radius: its cone from the spot's centre, off its own
       * position by off in core/lights._frame of the axis (one smooth edge, not four) */
      vec3 n = LIGHT(i, LIGHT_DIRECTION).xyz;
      vec3 t = normalize(cross(n, abs(n.x) < 0.9 ? vec3(1.0, 0.0, 0.0) : vec3(0.0, 1.0, 0.0)));
      vec3 centre = LIGHT(i, LIGHT_POSITION).xyz - off.x * t - off.y * cross(n, t);
      cos_a = -dot(normalize(centre - p), n);
    }
    s *= cos_a > head.z ? smoothstep(0.0, 1.0, (cos_a - head.z) * head.w) : 0.0;
  }
  else if (kind == 3) {
    s *= max(cos_a, 0.0);      /* an area light's sample: the emitter's cosine */
  }
  return s;
}

/* A surface's direct light, each light's visibility looked up once for both parts:
 * `diffuse` = ambient + sum of colour x n.l x falloff x visibility (core/lights.py), and
 * `spec` (a reflector's, with want_spec) = each light in its lobe, pi x colour x
 * (shine + 1) / (2 pi) max(r . l, 0)^shine x falloff x visibility, r the mirror direction
 * (lights whose highlight is off give none). */
void surface_light(vec3 p, vec3 n, vec3 ng, vec3 r, float shine, bool want_diffuse, bool want_spec,
                   out vec3 diffuse, out vec3 spec)
{
  diffuse = ambient_at(n);
  spec = vec3(0.0);
  for (int i = 0; i < light_count; i++) {
    int kind = int(LIGHT(i, LIGHT_HEAD).x);
    vec3 l;
    float dist;
    float s = light_scale(i, kind, p, l, dist);
    float cos_l = dot(n, l);
    if (cos_l <= 0.0 || s <= 0.0) {
      continue;
    }
    float gd = want_diffuse ? cos_l * s : 0.0;
    float gs = 0.0;
    float h = 0.5 * dot(r - l, r - l);       /* 1 - cos of the angle to the mirror direction */
    if (want_spec && LIGHT(i, LIGHT_HIGHLIGHT).x != 0.0 && h < 1.0) {
      /* cos^shine as exp(shine log(1 - h)), log1p's series where h is tiny (shine to 1e7) */
      float log_c = h < 1e-3 ? -h - 0.5 * h * h : log(1.0 - h);
      gs = 0.5 * (shine + 1.0) * exp(shine * log_c) * s;
    }
    if (gd <= 0.0 && gs <= 0.0) {
      continue;
    }
    /* A light below the facet itself (ng, the face's own normal; zero where unknown) is
     * hidden by the mesh, as the ground truth's shadow ray from the facet finds: a smooth
     * sphere's terminator follows its facets. */
    float v = LIGHT(i, LIGHT_HEAD).y != 0.0 && dot(ng, l) < 0.0 ? 0.0 : visibility(i, kind, p, n, dist, cos_l);
    diffuse += LIGHT(i, LIGHT_COLOR).rgb * (gd * v);
    spec += LIGHT(i, LIGHT_COLOR).rgb * (gs * v);
  }
}

/* A target's: ambient + sum of colour x n.l x falloff x visibility. */
vec3 direct_light(vec3 p, vec3 n, vec3 ng)
{
  vec3 diffuse, spec;
  surface_light(p, n, ng, n, 0.0, true, false, diffuse, spec);
  return diffuse;
}

/* The face's own normal at p (a fragment's position), on the side of the shading normal n;
 * zero where the derivatives give none. */
vec3 face_normal(vec3 p, vec3 n)
{
  vec3 g = cross(dFdx(p), dFdy(p));
  float len = length(g);
  if (!(len > 0.0) || dot(n, n) == 0.0) {
    return vec3(0.0);
  }
  g /= len;
  return dot(g, n) < 0.0 ? -g : g;
}
"""

SHADOW_VERT = """
void main()
{
  v_pos = pos;
  gl_Position = view_proj * vec4(pos, 1.0);
}
"""

SHADOW_FRAG = """
void main()
{
  /* light_ref: (a sun's anchor, 0) or (light position, 1); light_dir: towards the sun */
  vec3 v = v_pos - light_ref.xyz;
  float d = light_ref.w == 0.0 ? -dot(v, light_dir) : length(v);
  fragColor = vec4(d, 0.0, 0.0, 1.0);
}
"""

APPEARANCE_FRAG = """
void main()
{
  vec3 c = v_color;
  if (use_image != 0) {
    /* Repeat, as Blender's Image Texture (REPEAT) and the Mitsuba export's bitmap do, the
     * bilinear filter included: the texture has a one-texel wrapped border
     * (renderer.wrapped_texture), and the lookup stays inside it. */
    vec2 size = vec2(textureSize(image, 0));
    c *= textureLod(image, (fract(v_uv) * (size - 2.0) + 1.0) / size, 0.0).rgb;
  }
#ifdef USE_LIGHTS
  float ln = length(v_nrm);
  vec3 n = ln > 0.0 ? v_nrm / ln : vec3(0.0);
  /* seen from behind (inside a closed target, where a slab cuts it): lit as the side facing
   * the view; a projection that mirrors swaps what is front */
  n = gl_FrontFacing == (mirrored == 0) ? n : -n;
  vec3 ng = face_normal(v_pos, n);       /* outside the branch: derivatives need all lanes */
  if (lit != 0) {
    c *= direct_light(v_pos, n, ng);
  }
#endif
  fragColor = vec4(c, 1.0);
}
"""

DOWNSAMPLE_FRAG = """
void main()
{
  /* Texel (i, j) of level m is the box average of the 2^m × 2^m level-0 texels under it;
   * each bilinear read between four texels averages a 2 × 2 group. */
  vec2 ij = floor(gl_FragCoord.xy - region.xy);
  float block = region.z;          /* level-0 texels per level-m texel along a side */
  vec4 acc = vec4(0.0);
  if (block <= 1.0) {
    acc = texelFetch(src, ivec3(ij, layer), 0);
  }
  else {
    int taps = int(block * 0.5);
    for (int y = 0; y < taps; y++) {
      for (int x = 0; x < taps; x++) {
        vec2 p = ij * block + vec2(2.0 * float(x) + 1.0, 2.0 * float(y) + 1.0);
        acc += textureLod(src, vec3(p / src_size, float(layer)), 0.0);
      }
    }
    acc /= float(taps * taps);
  }
  fragColor = acc;
}
"""

# The lattice image (core/antialias.py) to W × H: each pixel the mean of its N samples (a box
# filter, as Mitsuba's film), alpha the share of samples drawn, and in `coverage` the share of
# reflector samples (alpha REFLECTOR_ALPHA). Sample i of pixel P sits at texel
# M⁻¹ P + (i - g q, -q) - origin, q = floor(i g / N), M⁻¹ = ((1, g), (-g, 1)).
# `lattice` = (g, N, origin): one ivec4 (separate ints: see compat.py on bpy 5.3.1).
DOWNSAMPLE_LATTICE_FRAG = """
void main()
{
  int lattice_g = lattice.x;
  int samples = lattice.y;
  ivec2 p = ivec2(gl_FragCoord.xy);
  ivec2 base = ivec2(p.x + lattice_g * p.y, p.y - lattice_g * p.x) - lattice.zw;
  vec3 rgb = vec3(0.0);
  float drawn = 0.0;
  float reflector = 0.0;
  for (int i = 0; i < samples; i++) {
    int q = (i * lattice_g) / samples;
    vec4 c = texelFetch(src, base + ivec2(i - lattice_g * q, -q), 0);
    rgb += c.rgb;
    drawn += c.a > 0.5 ? 1.0 : 0.0;
    reflector += c.a > 0.5 * (1.0 + REFLECTOR_ALPHA) ? 1.0 : 0.0;
  }
  float n = float(samples);
  fragColor = vec4(rgb / n, drawn / n);
  coverage = vec4(reflector / n, 0.0, 0.0, 0.0);
}
"""

FLAT_VERT = """
void main()
{
  gl_Position = view_proj * vec4(pos, 1.0);
}
"""

FLAT_FRAG = """
void main()
{
  fragColor = color;
}
"""

BACKGROUND_VERT = """
void main()
{
  ndc = pos;
  gl_Position = vec4(pos, 1.0, 1.0);
}
"""

BACKGROUND_FRAG = """
void main()
{
  vec4 p = inv_view_proj * vec4(ndc, 1.0, 1.0);
  vec3 d = view_ray(p.xyz / p.w);
  fragColor = vec4(world_radiance(d), 1.0);
}
"""

# ------------------------------------------------------------------------ the spec table
SAMPLER_TYPES = ("FLOAT_2D", "FLOAT_2D_ARRAY")
INT_TYPES = ("INT", "IVEC2", "IVEC3", "IVEC4", "BOOL")

REFLECTOR_IN = (("VEC3", "pos"), ("VEC3", "nrm"))
REFLECTOR_IFACE = (("VEC3", "wpos"), ("VEC3", "wnrm"))
QUAD_IN = (("VEC2", "pos"),)
#: The full-screen quad's corners in NDC, as a triangle strip (QUAD_IN's `pos`).
QUAD_STRIP = ((-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0))
WORLD_UNIFORMS = (("VEC4", "world_color"), ("INT", "use_envmap"))
# Data textures and slabs of the slab walk; `envmap` last so that every trace shader has
# the same sampler slots.
TRACE_SAMPLERS = (("FLOAT_2D_ARRAY", "slabs"), ("FLOAT_2D", "rays"), ("FLOAT_2D", "envmap"))
# The slab-walk shaders take the per-render constants and the target and layer tables
# (layout.TARGETS, layout.LAYERS) from one uniform block per reflector (std140, filled by
# Frame.frame_block in renderer.py): a uniform load costs llvmpipe less than a texelFetch of
# a data texture, and the walk makes two per slab step. The constants keep their usual names
# through defines; only the per-reflector and per-ray values stay push constants.
FRAME_BLOCK = ("FrameConstants", "frame_c")
# Sample textures one render can hold: the block's layer table. The block is then 54 KiB,
# over OpenGL's 16 KiB minimum for a uniform block but within the 64 KiB that NVIDIA, AMD,
# Intel and Mesa's llvmpipe drivers give; the renderer names this limit when a plan exceeds it.
MAX_LAYERS = 1024
assert MAX_LAYERS <= layout.SLAB_GRID_BASE       # a grid cell's run is first + BASE · last
FRAME_BLOCK_TYPEDEF = f"""
struct FrameConstants {{
  mat4 view_proj;
  vec4 eye;         /* the camera's centre, homogeneous (core/camera.eye_homogeneous) */
  vec4 world_color;
  vec4 sizes;       /* atlas width, target count, use_envmap, mip levels */
  vec4 layer_info;  /* layer size, 0, 0, 0 */
  vec4 target_data[{MAX_TARGETS * layout.TARGETS.width}];  /* layout.TARGETS rows */
  vec4 layer_data[{MAX_LAYERS * layout.LAYERS.width}];   /* layout.LAYERS rows */
}};
"""
# In the sources, not as create-info defines: those precede Blender's own headers, which
# use some of these names.
FRAME_BLOCK_ALIASES = "".join(f"#define {a} {b}\n" for a, b in (
    ("view_proj", "(frame_c.view_proj)"), ("eye", "(frame_c.eye)"),
    ("layer_size", "(frame_c.layer_info.x)"), ("world_color", "(frame_c.world_color)"),
    ("atlas_width", "(frame_c.sizes.x)"), ("target_count", "int(frame_c.sizes.y)"),
    ("use_envmap", "int(frame_c.sizes.z)"), ("mip_levels", "int(frame_c.sizes.w)"),
    ("TARGET(j, texel)", f"(frame_c.target_data[(j) * {layout.TARGETS.width} + (texel)])"),
    ("LAYER(l, texel)", f"(frame_c.layer_data[(l) * {layout.LAYERS.width} + (texel)])")))
# The composite's reflectors take the lattice camera, the camera itself and the eye from one
# block (two matrices are over the 128 bytes of push constants Blender guarantees).
COMPOSITE_BLOCK = ("CompositeConstants", "composite_c")
COMPOSITE_BLOCK_TYPEDEF = """
struct CompositeConstants {
  mat4 view_proj;    /* through the antialiasing lattice (core/antialias.py) */
  mat4 screen_proj;  /* the camera's own */
  vec4 eye;          /* the camera's centre, homogeneous (core/camera.eye_homogeneous) */
};
"""
COMPOSITE_BLOCK_ALIASES = "".join(f"#define {a} {b}\n" for a, b in (
    ("view_proj", "(composite_c.view_proj)"), ("screen_proj", "(composite_c.screen_proj)"),
    ("eye", "(composite_c.eye)")))
# The lit model's lights (layout.LIGHTS rows, core/lights.py) and the shadow atlas's tile size.
LIGHTS_BLOCK = ("LightConstants", "lights_c")
LIGHTS_BLOCK_TYPEDEF = f"""
struct LightConstants {{
  vec4 head;        /* light count, ambient rgb */
  vec4 atlas;       /* shadow tile size in texels, ambient from ambient_map (1) or head (0), the atlas's columns of tiles, 0 */
  vec4 ambient_map[{lights.AMBIENT_MAP_SHAPE[0] * lights.AMBIENT_MAP_SHAPE[1]}];  /* core/lights.envmap_ambient_map, rows of u */
  vec4 light_data[{lights.MAX_LIGHTS * layout.LIGHTS.width}];  /* layout.LIGHTS rows */
}};
"""
# The widest blur (texels of a shadow map) of a soft light sample's shadow edge, and the
# reach of the search for its blocker (docs/tuning.md).
SOFT_MAX_TEXELS = 64.0
# The name suffix of a lit shader's variant with the penumbra search (SOFT_SHADOWS).
SOFT_SUFFIX = "_soft"
# Floats of the block before its light rows (head, atlas, ambient_map): gpu_passes/shadows.py.
LIGHTS_BLOCK_HEAD_FLOATS = 4 + 4 + 4 * lights.AMBIENT_MAP_SHAPE[0] * lights.AMBIENT_MAP_SHAPE[1]
LIGHTS_BLOCK_ALIASES = "".join(f"#define {a} {b}\n" for a, b in (
    ("light_count", "int(lights_c.head.x)"), ("ambient", "(lights_c.head.yzw)"),
    ("shadow_tile", "(lights_c.atlas.x)"), ("use_ambient_map", "(lights_c.atlas.y != 0.0)"),
    ("shadow_columns", "int(lights_c.atlas.z)"),
    ("AMBIENT_MAP(k)", "(lights_c.ambient_map[k].rgb)"),
    ("LIGHT(i, texel)", f"(lights_c.light_data[(i) * {layout.LIGHTS.width} + (texel)])")))
TRACE_UNIFORMS = (("FLOAT", "ray_spacing"), ("FLOAT", "lobe_half"), ("FLOAT", "lobe_u_max"),
                  ("INT", "ray_count"), ("INT", "ray_index"), ("FLOAT", "shine"),
                  ("INT", "rotate_pattern"), ("FLOAT", "lobe_footprint"))


@dataclass(frozen=True)
class ShaderSpec:
    vertex_in: Tuple[Tuple[str, str], ...]
    uniforms: Tuple[Tuple[str, str], ...]             # (type, name) push constants
    samplers: Tuple[Tuple[str, str], ...]             # (type, name), slots in order
    vertex: str
    fragment: str
    iface: Tuple[Tuple[str, str], ...] = ()           # smooth vertex → fragment values
    outputs: Tuple[Tuple[str, str], ...] = (("VEC4", "fragColor"),)
    defines: Tuple[Tuple[str, str], ...] = ()
    blocks: Tuple[Tuple[str, str], ...] = ()          # (struct type, name) uniform blocks
    typedefs: str = ""                                # the blocks' struct declarations

    def kind(self, name: str) -> str:
        for t, n in self.uniforms:
            if n == name:
                return "int" if t in INT_TYPES else "float"
        for _, n in self.samplers:
            if n == name:
                return "sampler"
        for _, n in self.blocks:
            if n == name:
                return "block"
        raise KeyError(name)


def _trace_spec(body, extra_samplers=(), outputs=(("VEC4", "fragColor"),)):
    return ShaderSpec(REFLECTOR_IN, TRACE_UNIFORMS, TRACE_SAMPLERS + tuple(extra_samplers),
                      FRAME_BLOCK_ALIASES + REFLECTOR_VERT,
                      FRAME_BLOCK_ALIASES + FRAME + WORLD + TRACE + body, REFLECTOR_IFACE,
                      outputs=outputs, blocks=(FRAME_BLOCK,), typedefs=FRAME_BLOCK_TYPEDEF)


_QUAD_VERT = "void main()\n{\n  gl_Position = vec4(pos, 0.0, 1.0);\n}\n"

SPECS: Dict[str, ShaderSpec] = {
    "appearance": ShaderSpec(
        (("VEC3", "pos"), ("VEC3", "col"), ("VEC2", "uv"), ("VEC3", "nrm")),
        (("MAT4", "view_proj"), ("INT", "mirrored"), ("INT", "use_image"), ("INT", "lit")),
        (("FLOAT_2D", "image"), ("FLOAT_2D", "shadow_atlas")),
        APPEARANCE_VERT, LIGHTS_BLOCK_ALIASES + LIGHTING + APPEARANCE_FRAG,
        (("VEC3", "v_color"), ("VEC2", "v_uv"), ("VEC3", "v_pos"), ("VEC3", "v_nrm")),
        blocks=(LIGHTS_BLOCK,), typedefs=LIGHTS_BLOCK_TYPEDEF),
    "shadow": ShaderSpec((("VEC3", "pos"),), (("MAT4", "view_proj"), ("VEC4", "light_ref"),
                                              ("VEC3", "light_dir")), (),
                         SHADOW_VERT, SHADOW_FRAG, (("VEC3", "v_pos"),)),
    "downsample": ShaderSpec(
        QUAD_IN, (("FLOAT", "src_size"), ("VEC4", "region"), ("INT", "layer")),
        (("FLOAT_2D_ARRAY", "src"),), _QUAD_VERT, DOWNSAMPLE_FRAG),
    "downsample_lattice": ShaderSpec(
        QUAD_IN, (("IVEC4", "lattice"),),
        (("FLOAT_2D", "src"),), _QUAD_VERT, DOWNSAMPLE_LATTICE_FRAG,
        outputs=(("VEC4", "fragColor"), ("VEC4", "coverage"))),
    "flat": ShaderSpec((("VEC3", "pos"),), (("MAT4", "view_proj"), ("VEC4", "color")), (),
                       FLAT_VERT, FLAT_FRAG),
    "background": ShaderSpec(
        QUAD_IN, (("MAT4", "inv_view_proj"), ("VEC4", "eye")) + WORLD_UNIFORMS,
        (("FLOAT_2D", "envmap"),), BACKGROUND_VERT, FRAME + WORLD + BACKGROUND_FRAG,
        (("VEC2", "ndc"),)),
    "accumulate": ShaderSpec(
        REFLECTOR_IN, (("VEC4", "tint"), ("VEC4", "principled"), ("FLOAT", "own_pixel")),
        (("FLOAT_2D", "accum_tex"), ("FLOAT_2D", "light_tex")),
        COMPOSITE_BLOCK_ALIASES + ACCUM_VERT,
        COMPOSITE_BLOCK_ALIASES + REFLECTOR_SURFACE + ACCUM_FRAG,
        REFLECTOR_IFACE + (("VEC4", "screen"),), blocks=(COMPOSITE_BLOCK,),
        typedefs=COMPOSITE_BLOCK_TYPEDEF),
    "reflector_light": ShaderSpec(
        REFLECTOR_IN, (("VEC4", "tint"), ("VEC4", "principled")), (("FLOAT_2D", "shadow_atlas"),),
        COMPOSITE_BLOCK_ALIASES + ACCUM_VERT,
        COMPOSITE_BLOCK_ALIASES + LIGHTS_BLOCK_ALIASES + LIGHTING + REFLECTOR_SURFACE + REFLECTOR_LIGHT_FRAG,
        REFLECTOR_IFACE + (("VEC4", "screen"),), blocks=(COMPOSITE_BLOCK, LIGHTS_BLOCK),
        typedefs=COMPOSITE_BLOCK_TYPEDEF + LIGHTS_BLOCK_TYPEDEF),
    "per_vertex": ShaderSpec(
        REFLECTOR_IN, (("INT", "ray_index"), ("INT", "layer_index"), ("INT", "target_index")),
        TRACE_SAMPLERS[:2], FRAME_BLOCK_ALIASES + FRAME + PER_VERTEX_VERT,
        FRAME_BLOCK_ALIASES + VIEW + PER_VERTEX_FRAG,
        REFLECTOR_IFACE + (("VEC2", "slab_uv"), ("FLOAT", "slab_t")),
        blocks=(FRAME_BLOCK,), typedefs=FRAME_BLOCK_TYPEDEF),
    # second output: the fragment's slab reads, for the stats
    "guide": ShaderSpec(REFLECTOR_IN, (("MAT4", "view_proj"), ("VEC4", "eye"), ("INT", "jittered"),
                                       ("FLOAT", "shine"), ("FLOAT", "depth_offset")),
                        (), REFLECTOR_VERT, GUIDE_FRAG, REFLECTOR_IFACE, outputs=(("VEC4", "guide"),)),
    "resolve": ShaderSpec(QUAD_IN, (("FLOAT", "resolve_depth"), ("FLOAT", "resolve_sigma"),
                                    ("FLOAT", "resolve_range"), ("FLOAT", "resolve_floor"),
                                    ("INT", "use_footprint"),
                                    ("FLOAT", "pixel_angle"), ("FLOAT", "pixel_size")),
                          (("FLOAT_2D", "src"), ("FLOAT_2D", "guide_tex"), ("FLOAT_2D", "hit_tex")),
                          _QUAD_VERT, RESOLVE_FRAG),
    "fused": _trace_spec(FUSED_FRAG, outputs=(("VEC4", "fragColor"), ("VEC4", "readCount"))),
    "reflect": _trace_spec(REFLECT_FRAG),
    "blend": _trace_spec(BLEND_FRAG, (("FLOAT_2D", "reflect_tex"),)),
}
# The lit model's variants (USE_LIGHTS): an unlit scene's shaders carry no light loop, which
# llvmpipe pays for even where it is never entered (the composite took twice as long).
for _name in ("appearance", "accumulate"):
    SPECS[_name + "_lit"] = replace(SPECS[_name], defines=SPECS[_name].defines + (("USE_LIGHTS", ""),))
# ... and the penumbra search of lights with a size (SOFT_SHADOWS) only where a scene has one:
# llvmpipe runs it for hard lights too, which took three quarters of a lit reflector's light
# pass and half the lit composite (docs/measurements.md).
for _name in ("appearance_lit", "reflector_light"):
    SPECS[_name + SOFT_SUFFIX] = replace(SPECS[_name], defines=SPECS[_name].defines + (("SOFT_SHADOWS", ""),))
# Variants of their own, so that a shader pays only for what it uses: mip-mapped lookups
# (a second read and the level maths) and lobe sampling (directions generated per pixel);
# `blend` reads no slab, so it has no mip variant.
for _name in ("fused", "reflect", "blend"):
    for _mip in ("", "_mip") if _name != "blend" else ("",):
        for _lobe in ("", "_lobe"):
            if _mip or _lobe:
                SPECS[_name + _mip + _lobe] = replace(SPECS[_name], defines=SPECS[_name].defines
                                                      + ((("USE_MIP", ""),) if _mip else ())
                                                      + ((("USE_LOBE", ""),) if _lobe else ()))

_COMMON_DEFINES = (("MAX_TARGETS", str(MAX_TARGETS)), ("LOBE_BOX_MAX_HALF", repr(LOBE_BOX_MAX_HALF)),
                   ("SLAB_GRID", str(layout.SLAB_GRID)), ("SLAB_GRID_BASE", str(layout.SLAB_GRID_BASE)),
                   ("SLAB_GRID_MAX_CELLS", str(SLAB_GRID_MAX_CELLS)),
                   ("SOFT_MAX_TEXELS", repr(SOFT_MAX_TEXELS)),
                   ("AMBIENT_ROWS", str(lights.AMBIENT_MAP_SHAPE[0])),
                   ("AMBIENT_COLS", str(lights.AMBIENT_MAP_SHAPE[1])), ("MIP_FOOTPRINT", repr(MIP_FOOTPRINT)),
                   ("SHADOW_NORMAL_OFFSET", repr(SHADOW_NORMAL_OFFSET)),
                   ("SHADOW_BIAS", repr(SHADOW_BIAS)),
                   ("SHADOW_SLOPE_BIAS", repr(SHADOW_SLOPE_BIAS)),
                   ("REFLECTOR_ALPHA", repr(REFLECTOR_ALPHA)),
                   ("RESOLVE_RADIUS", str(RESOLVE_RADIUS)),
                   ("RESOLVE_FOOTPRINT", repr(RESOLVE_FOOTPRINT)),
                   ("RESOLVE_FOOTPRINT_RANGE", repr(RESOLVE_FOOTPRINT_RANGE)),
                   ("RESOLVE_NEIGHBOUR_RATIO", repr(RESOLVE_NEIGHBOUR_RATIO))) + \
    tuple(layout.defines().items())


class Shader:
    """A compiled shader and its spec: `set` checks every name against the spec."""

    def __init__(self, name: str, spec: ShaderSpec, gpu_shader, keep):
        self.name, self.spec, self.gpu = name, spec, gpu_shader
        self._keep = keep                 # interface infos must outlive the shader
        self._setters: Dict[str, Callable] = {}

    def _setter(self, name: str) -> Callable:
        """How `name` is set (found once per name: a scene of many meshes sets thousands)."""
        try:
            kind = self.spec.kind(name)
        except KeyError:
            raise KeyError(f"shader {self.name!r} declares no uniform or sampler {name!r}") from None
        if kind == "sampler":
            return self.gpu.uniform_sampler
        if kind == "block":
            return self.gpu.uniform_block
        try:                            # declared, but the GLSL compiler may drop it
            used = self.gpu.uniform_from_name(name) != -1
        except ValueError:
            used = False
        if not used:
            return lambda _name, _value: None
        return self.gpu.uniform_int if kind == "int" else self.gpu.uniform_float

    def bind(self):
        self.gpu.bind()
        return self

    def set(self, **values):
        setters = self._setters
        for name, value in values.items():
            setter = setters.get(name)
            if setter is None:
                setter = setters[name] = self._setter(name)
            setter(name, value)
        return self

    def draw(self, batch):
        batch.draw(self.gpu)


def _build(name: str) -> Shader:
    spec = SPECS[name]
    info = gpu.types.GPUShaderCreateInfo()
    for key, value in _COMMON_DEFINES + spec.defines:
        info.define(key, value) if value else info.define(key)
    for slot, (kind, var) in enumerate(spec.outputs):
        info.fragment_out(slot, kind, var)
    for slot, (kind, var) in enumerate(spec.vertex_in):
        info.vertex_in(slot, kind, var)
    keep = []
    if spec.iface:
        iface = gpu.types.GPUStageInterfaceInfo("gp_%s_iface" % name)
        for kind, var in spec.iface:
            iface.smooth(kind, var)
        info.vertex_out(iface)
        keep.append(iface)
    if spec.typedefs:
        info.typedef_source(spec.typedefs)
    for slot, (kind, var) in enumerate(spec.blocks):
        info.uniform_buf(slot, kind, var)
    for kind, var in spec.uniforms:
        info.push_constant(kind, var)
    for slot, (kind, var) in enumerate(spec.samplers):
        info.sampler(slot, kind, var)
    info.vertex_source(spec.vertex)
    info.fragment_source(spec.fragment)
    return Shader(name, spec, gpu.shader.create_from_info(info), keep)


_cache: Dict[str, Shader] = {}


def get(name: str) -> Shader:
    """A compiled shader by name, cached for the life of the add-on."""
    if name not in _cache:
        _cache[name] = _build(name)
    return _cache[name]


def free_all():
    _cache.clear()
