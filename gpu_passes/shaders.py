"""GLSL for every pass, compiled once per process through GPUShaderCreateInfo.

Data the shaders read per render lives in small RGBA32F "data textures" rather than uniform
arrays (no size limits, one upload):
- `targets` width 6, one row per target: texel 0 = (first layer, layer count, 1 / 2λ, 0),
    1 = (c - origin, 0), 2 = (R̄, first plane offset), 3 = (u axis, last plane offset),
    4 = (v axis, 0), 5 = uv rectangle of everything the slabs hold; offsets along R̄ from c
- `layers`  width 2, one row per sample texture (slab), front to back within each target:
    texel 0 = (near offset, far offset, resolution in texels, 0), 1 = uv rectangle of the
    slab's content (umin, vmin, umax, vmax), so empty space costs no texture read
- `rays`    width 1, one row per sample ray: (offset direction in the lobe frame, k_i)
All positions are relative to the render's origin (the camera eye).
"""
from __future__ import annotations

import gpu

MAX_TARGETS = 8
# Fraction of a ray's cone (spacing δ times distance) that picks its mip level. Measured on the
# demo scene against the Mitsuba reference (512², 16 and 64 rays): 1.0 and 0.5 blur more
# than the lobe does; 0.25 lowers both FLIP and relMSE below the unfiltered lookups.
MIP_FOOTPRINT = 0.25

FRAME = """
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

WORLD = """
vec3 world_radiance(vec3 d)
{
  if (use_envmap == 0) {
    return world_color.rgb;
  }
  float u = atan(d.y, -d.x) / (2.0 * PI) + 0.5;
  float v = atan(d.z, length(d.xy)) / PI + 0.5;
  return textureLod(envmap, vec2(fract(u), v), 0.0).rgb * world_color.a;
}
"""

TRACE = """
/* Mip level m of a slab, from the atlas layer: level 0 fills [0, S) × [0, S), level m ≥ 1
 * sits at x = S (2 - 2^(1-m)); a slab of resolution res uses res / 2^m texels of each. */
vec4 sample_level(int m, vec2 uv, float layer, float res)
{
  float r = max(floor(res / exp2(float(m))), 1.0);
  float x0 = m == 0 ? 0.0 : layer_size * (2.0 - exp2(1.0 - float(m)));
  vec2 t = clamp(uv, vec2(0.5 / r), vec2(1.0 - 0.5 / r)) * r;
  return textureLod(slabs, vec3((x0 + t.x) / (2.0 * layer_size), t.y / layer_size, layer), 0.0);
}

/* Trilinear: between the two box-filtered levels around the ray's footprint. Branch-free:
 * llvmpipe runs both sides of a divergent branch anyway. */
vec4 sample_slab(vec2 uv, float layer, float res, float lod)
{
  int m = int(lod);
  int m1 = min(m + 1, mip_levels - 1);
  return mix(sample_level(m, uv, layer, res), sample_level(m1, uv, layer, res), lod - float(m));
}

/* Front-to-back "over" of target j's slabs along the ray P + t q. Each slab's sample
 * texture is read where the ray crosses the slab's middle. Returns premultiplied RGBA and,
 * in t_hit, the distance to the first slab with coverage. */
vec4 trace_target(int j, vec3 P, vec3 q, out float t_hit)
{
  t_hit = 1e30;
  vec4 head = texelFetch(targets, ivec2(0, j), 0);
  vec4 r4 = texelFetch(targets, ivec2(2, j), 0);
  float qd = dot(q, r4.xyz);
  if (qd <= 1e-6) {
    return vec4(0.0); /* parallel to or away from the planes: they are never reached */
  }
  vec3 c = texelFetch(targets, ivec2(1, j), 0).xyz;
  vec4 u4 = texelFetch(targets, ivec2(3, j), 0);
  vec3 v = texelFetch(targets, ivec2(4, j), 0).xyz;
  vec3 d = P - c;
  float sp = dot(d, r4.xyz);
  float inv_qd = 1.0 / qd;
  float ta = max((r4.w - sp) * inv_qd, 0.0);
  float tb = (u4.w - sp) * inv_qd;
  if (tb <= 0.0) {
    return vec4(0.0); /* the whole target lies behind the surface point */
  }
  vec2 puv = vec2(dot(d, u4.xyz), dot(d, v)) * head.z + 0.5;
  vec2 quv = vec2(dot(q, u4.xyz), dot(q, v)) * head.z;
  vec2 ua = puv + ta * quv;
  vec2 ub = puv + tb * quv;
  vec4 box = texelFetch(targets, ivec2(5, j), 0);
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
  int first = int(head.x);
  int last = first + int(head.y);
  for (int l = first; l < last; l++) {
    vec4 slab = texelFetch(layers, ivec2(0, l), 0); /* near, far, resolution */
    float t1 = (slab.y - sp) * inv_qd;
    if (t1 <= 0.0 || t1 < t_in) {
      continue; /* slab behind the surface point, or before the ray reaches the content */
    }
    float t0 = max((slab.x - sp) * inv_qd, 0.0);
    if (t0 > t_out) {
      break; /* the ray has left the content's rectangle for good */
    }
    vec2 uv = puv + (0.5 * (t0 + t1)) * quv;
    vec4 rect = texelFetch(layers, ivec2(1, l), 0);
    if (any(lessThan(uv, rect.xy)) || any(greaterThan(uv, rect.zw))) {
      continue;
    }
#ifdef USE_MIP
    float texels = MIP_FOOTPRINT * ray_spacing * 0.5 * (t0 + t1) * head.z * slab.z;
    float lod = clamp(log2(max(texels, 1.0)), 0.0, float(mip_levels - 1));
    vec4 s = sample_slab(uv, float(l), slab.z, lod);
#else
    vec2 tt = clamp(uv, vec2(0.5 / slab.z), vec2(1.0 - 0.5 / slab.z)) * slab.z;
    vec4 s = textureLod(slabs, vec3(tt.x / (2.0 * layer_size), tt.y / layer_size, float(l)), 0.0);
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

/* All targets along one ray, nearest first, so a nearer target hides a farther one. */
vec4 trace_all(vec3 P, vec3 q)
{
  vec4 col[MAX_TARGETS];
  float dist[MAX_TARGETS];
  int n = min(target_count, MAX_TARGETS);
  for (int j = 0; j < n; j++) {
    col[j] = trace_target(j, P, q, dist[j]);
  }
  vec4 acc = vec4(0.0);
  for (int k = 0; k < n; k++) {
    int best = -1;
    float best_d = 2e30;
    for (int j = 0; j < n; j++) {
      if (dist[j] < best_d) {
        best_d = dist[j];
        best = j;
      }
    }
    if (best < 0) {
      break;
    }
    acc += (1.0 - acc.a) * col[best];
    dist[best] = 3e30;
  }
  return acc;
}

/* Lobe frame and the fragment's validity test shared by the fused and multi-pass shaders.
 * The Phong lobe is zero below the shading horizon and for a view from behind, as in the
 * Mitsuba plugin. */
bool surface_frame(out vec3 P, out vec3 N, out vec3 R, out vec3 T, out vec3 B)
{
  P = wpos;
  N = normalize(wnrm);
  vec3 V = normalize(wpos - eye);
  if (!gl_FrontFacing || dot(N, -V) <= 0.0 || any(isnan(N))) {
    return false;
  }
  R = reflect(V, N);
  lobe_frame(R, T, B);
  return true;
}

vec3 ray_direction(int i, vec3 T, vec3 B, vec3 R, out float k)
{
  vec4 r = texelFetch(rays, ivec2(0, i), 0);
  k = r.w;
  return normalize(T * r.x + B * r.y + R * r.z);
}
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
    return;
  }
  vec3 sum = vec3(0.0);
  for (int i = 0; i < ray_count; i++) {
    float k;
    vec3 q = ray_direction(i, T, B, R, k);
    if (dot(q, N) <= 0.0) {
      continue;
    }
    vec4 hit = trace_all(P, q);
    sum += k * (hit.rgb + (1.0 - hit.a) * world_radiance(q));
  }
  fragColor = vec4(tint.rgb * sum, 1.0);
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
  float k;
  vec3 q = ray_direction(ray_index, T, B, R, k);
  fragColor = dot(q, N) <= 0.0 ? vec4(0.0, 0.0, 0.0, 1.0) : trace_all(P, q);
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
  float k;
  vec3 q = ray_direction(ray_index, T, B, R, k);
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
  vec3 V = normalize(pos - eye);
  vec3 R = reflect(V, N);
  vec3 T, B;
  lobe_frame(R, T, B);
  vec4 r = texelFetch(rays, ivec2(0, ray_index), 0);
  vec3 q = normalize(T * r.x + B * r.y + R * r.z);
  vec4 head = texelFetch(targets, ivec2(0, target_index), 0);
  vec3 c = texelFetch(targets, ivec2(1, target_index), 0).xyz;
  vec3 rbar = texelFetch(targets, ivec2(2, target_index), 0).xyz;
  vec3 u = texelFetch(targets, ivec2(3, target_index), 0).xyz;
  vec3 v = texelFetch(targets, ivec2(4, target_index), 0).xyz;
  vec4 slab = texelFetch(layers, ivec2(0, layer_index), 0);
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
  vec3 V = normalize(wpos - eye);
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
  float res = texelFetch(layers, ivec2(0, layer_index), 0).z;
  vec2 t = clamp(slab_uv, vec2(0.5 / res), vec2(1.0 - 0.5 / res)) * res;
  fragColor = textureLod(slabs, vec3(t.x / (2.0 * layer_size), t.y / layer_size, float(layer_index)), 0.0);
}
"""

ACCUM_FRAG = """
void main()
{
  vec3 N = normalize(wnrm);
  vec3 V = normalize(wpos - eye);
  if (!gl_FrontFacing || dot(N, -V) <= 0.0) {
    fragColor = vec4(0.0, 0.0, 0.0, 1.0);
    return;
  }
  /* The reflection was computed once per output pixel; the composite may run at k× to
   * antialias silhouettes, so read it bilinearly and renormalise by its coverage (alpha 1
   * on reflector pixels, 0 elsewhere) so no dark fringe bleeds in from outside. */
  vec4 c = textureLod(accum_tex, gl_FragCoord.xy * inv_target_size, 0.0);
  fragColor = vec4(tint.rgb * c.rgb / max(c.a, 1e-4), 1.0);
}
"""

APPEARANCE_VERT = """
void main()
{
  v_color = col;
  v_uv = uv;
  gl_Position = view_proj * vec4(pos, 1.0);
}
"""

APPEARANCE_FRAG = """
void main()
{
  vec3 c = v_color;
  if (use_image != 0) {
    c *= texture(image, fract(v_uv)).rgb; /* repeat, as the Mitsuba export's bitmap does */
  }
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
  vec3 d = normalize(p.xyz / p.w - eye);
  fragColor = vec4(world_radiance(d), 1.0);
}
"""

_cache = {}


def _world_resources(info):
    info.push_constant("VEC4", "world_color")
    info.push_constant("INT", "use_envmap")
    info.sampler(4, "FLOAT_2D", "envmap")


MIP_LEVELS = 6


def _trace_resources(info):
    info.push_constant("INT", "target_count")
    info.push_constant("FLOAT", "layer_size")
    info.push_constant("INT", "mip_levels")
    info.push_constant("FLOAT", "ray_spacing")
    info.sampler(0, "FLOAT_2D_ARRAY", "slabs")
    info.sampler(1, "FLOAT_2D", "layers")
    info.sampler(2, "FLOAT_2D", "targets")
    info.sampler(3, "FLOAT_2D", "rays")


def _reflector_iface(name, extra=()):
    iface = gpu.types.GPUStageInterfaceInfo(name)
    iface.smooth("VEC3", "wpos")
    iface.smooth("VEC3", "wnrm")
    for kind, var in extra:
        iface.smooth(kind, var)
    return iface


def _build(name):
    info = gpu.types.GPUShaderCreateInfo()
    info.define("MAX_TARGETS", str(MAX_TARGETS))
    if name.endswith("_mip"):
        # Mip-mapped lookups cost a second read and the level maths: a variant of their own,
        # so the plain variant pays nothing for them.
        info.define("USE_MIP")
        name = name[: -len("_mip")]
    info.define("MIP_FOOTPRINT", repr(MIP_FOOTPRINT))
    info.fragment_out(0, "VEC4", "fragColor")
    keep = []
    if name == "appearance":
        iface = gpu.types.GPUStageInterfaceInfo("gp_appearance_iface")
        iface.smooth("VEC3", "v_color")
        iface.smooth("VEC2", "v_uv")
        keep.append(iface)
        info.vertex_in(0, "VEC3", "pos")
        info.vertex_in(1, "VEC3", "col")
        info.vertex_in(2, "VEC2", "uv")
        info.vertex_out(iface)
        info.push_constant("MAT4", "view_proj")
        info.push_constant("INT", "use_image")
        info.sampler(0, "FLOAT_2D", "image")
        info.vertex_source(APPEARANCE_VERT)
        info.fragment_source(APPEARANCE_FRAG)
    elif name == "downsample":
        info.vertex_in(0, "VEC2", "pos")
        info.push_constant("FLOAT", "src_size")
        info.push_constant("VEC4", "region")
        info.push_constant("INT", "layer")
        info.sampler(0, "FLOAT_2D_ARRAY", "src")
        info.vertex_source("void main()\n{\n  gl_Position = vec4(pos, 0.0, 1.0);\n}\n")
        info.fragment_source(DOWNSAMPLE_FRAG)
    elif name == "flat":
        info.vertex_in(0, "VEC3", "pos")
        info.push_constant("MAT4", "view_proj")
        info.push_constant("VEC4", "color")
        info.vertex_source(FLAT_VERT)
        info.fragment_source(FLAT_FRAG)
    elif name == "background":
        iface = gpu.types.GPUStageInterfaceInfo("gp_background_iface")
        iface.smooth("VEC2", "ndc")
        keep.append(iface)
        info.vertex_in(0, "VEC2", "pos")
        info.vertex_out(iface)
        info.push_constant("MAT4", "inv_view_proj")
        info.push_constant("VEC3", "eye")
        _world_resources(info)
        info.vertex_source(BACKGROUND_VERT)
        info.fragment_source(FRAME + WORLD + BACKGROUND_FRAG)
    else:
        per_vertex = name == "per_vertex"
        iface = _reflector_iface("gp_%s_iface" % name,
                                 [("VEC2", "slab_uv"), ("FLOAT", "slab_t")] if per_vertex else [])
        keep.append(iface)
        info.vertex_in(0, "VEC3", "pos")
        info.vertex_in(1, "VEC3", "nrm")
        info.vertex_out(iface)
        info.push_constant("MAT4", "view_proj")
        info.push_constant("VEC3", "eye")
        if name == "accumulate":
            info.push_constant("VEC4", "tint")
            info.push_constant("VEC2", "inv_target_size")
            info.sampler(0, "FLOAT_2D", "accum_tex")
            info.vertex_source(REFLECTOR_VERT)
            info.fragment_source(ACCUM_FRAG)
        elif per_vertex:
            info.push_constant("INT", "ray_index")
            info.push_constant("INT", "layer_index")
            info.push_constant("INT", "target_index")
            info.push_constant("FLOAT", "layer_size")
            info.sampler(0, "FLOAT_2D_ARRAY", "slabs")
            info.sampler(1, "FLOAT_2D", "layers")
            info.sampler(2, "FLOAT_2D", "targets")
            info.sampler(3, "FLOAT_2D", "rays")
            info.vertex_source(FRAME + PER_VERTEX_VERT)
            info.fragment_source(PER_VERTEX_FRAG)
        else:
            _trace_resources(info)
            _world_resources(info)
            info.push_constant("VEC4", "tint")
            info.push_constant("INT", "ray_count")
            info.push_constant("INT", "ray_index")
            if name == "blend":
                info.sampler(5, "FLOAT_2D", "reflect_tex")
            body = {"fused": FUSED_FRAG, "reflect": REFLECT_FRAG, "blend": BLEND_FRAG}[name]
            info.vertex_source(REFLECTOR_VERT)
            info.fragment_source(FRAME + WORLD + TRACE + body)
    shader = gpu.shader.create_from_info(info)
    return shader, keep


def get(name):
    """A compiled shader by name, cached for the life of the add-on."""
    if name not in _cache:
        _cache[name] = _build(name)
    return _cache[name][0]


def _has_uniform(shader, name) -> bool:
    try:
        return shader.uniform_from_name(name) != -1
    except ValueError:
        return False


def set_uniforms(shader, floats=None, ints=None, samplers=None):
    """Set what the compiled shader still uses; the GLSL compiler drops unused uniforms."""
    for name, value in (floats or {}).items():
        if _has_uniform(shader, name):
            shader.uniform_float(name, value)
    for name, value in (ints or {}).items():
        if _has_uniform(shader, name):
            shader.uniform_int(name, value)
    for name, tex in (samplers or {}).items():
        shader.uniform_sampler(name, tex)


def free_all():
    _cache.clear()
