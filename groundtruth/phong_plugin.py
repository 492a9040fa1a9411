"""Glossy Planes: the normalised Phong lobe around the mirror direction as a Mitsuba 3 BSDF,
and the lit radiance model's integrator (glossy_planes_direct, below).

    f * cos(theta_o) = tint * (shine + 1) / (2 pi) * max(p . wo, 0) ^ shine   (cos(theta_o) > 0)
                     = 0                                                     (otherwise)

with p the mirror image of wi about the shading normal. Sampling draws wo exactly from the
lobe pdf (shine + 1) / (2 pi) * cos(alpha) ^ shine on the sphere around p (alpha = angle
between wo and p), so the sample weight is exactly `tint` above the horizon; samples that
fall below the horizon get weight 0 and keep their lobe pdf. eval/pdf are 0 below it.
Front side only (wi below the surface gives 0), glossy reflection.

The lit model's Principled reflector (`metallic` < 1, `f0` its dielectric Fresnel at normal
incidence): the lobe is weighted by metallic * tint + (1 - metallic) * F(cos theta_i) with
Schlick's F = f0 + (1 - f0)(1 - cos theta_i)^5, and a second component, Lambertian with
albedo (1 - metallic)(1 - F) * tint, is evaluated (component 1) but never sampled: the
glossy_planes_direct integrator reaches it by light sampling. Metallic 1 is the lobe alone.

Numerics: cos(alpha) ^ shine is exp(shine * log(cos alpha)) with log(cos alpha) =
log1p(-h), h = 1 - cos(alpha) = |p - wo|^2 / 2 computed from the difference vector, so the
lobe stays finite and smooth from shine = 0 to shine = 1e7 in single precision.

Self-contained on purpose (imports only mitsuba and drjit): the Glossy Planes exporter copies
this file verbatim next to every exported scene. Usage:

    import mitsuba as mi
    mi.set_variant("llvm_ad_rgb")
    import phong_plugin; phong_plugin.register()
    # <bsdf type="glossy_planes_phong"><float name="shine" value="100"/>
    #                                  <rgb name="tint" value="1, 1, 1"/></bsdf>
"""
from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi

PLUGIN_NAME = "glossy_planes_phong"
MAX_SHINE = 1.0e7

# Variants registered in this process. Kept on the mitsuba module so that two copies of this
# file (the package's and an exported one) do not register the plugin twice.
_REG_ATTR = "_glossy_planes_phong_registered"


def _log1m(h):
    """log(1 - h) for h in [0, 1), accurate for tiny h."""
    series = -h * (1.0 + h * (0.5 + h * (1.0 / 3.0 + h * 0.25)))
    return dr.select(h < 1e-2, series, dr.log(dr.maximum(1.0 - h, 1e-30)))


def _neg_expm1(t):
    """1 - exp(t) for t <= 0, accurate for tiny |t|."""
    series = -t * (1.0 + t * (0.5 + t * (1.0 / 6.0 + t * (1.0 / 24.0))))
    return dr.select(t > -1e-2, series, 1.0 - dr.exp(t))


def _color(value, default):
    """A property value (number, sequence, Color3f, or a constant texture) as a triple."""
    if value is None:
        return list(default)
    if isinstance(value, (int, float)):
        return [float(value)] * 3
    if isinstance(value, mi.Texture):   # e.g. <texture type="rgb"/>: its mean value
        value = value.mean()
        if isinstance(value, (int, float)) or getattr(value, "__len__", None) is None:
            return [float(value)] * 3
    try:
        vals = [float(v) for v in value]
    except TypeError:
        vals = [float(value)]
    if len(vals) == 1:
        vals = vals * 3
    return vals[:3]


def _make_class():
    class GlossyPlanesPhong(mi.BSDF):
        """Normalised mirror-centred Phong lobe (see module docstring)."""

        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            shine = float(props.get("shine", 100.0))
            if not math.isfinite(shine):
                shine = MAX_SHINE
            shine = min(max(shine, 0.0), MAX_SHINE)
            tint = _color(props.get("tint", None), (1.0, 1.0, 1.0))
            self.shine = mi.Float(shine)
            self.tint = mi.Color3f(tint[0], tint[1], tint[2])
            # The lit model's Principled reflector (module docstring); metallic 1: the lobe alone.
            metallic = float(props.get("metallic", 1.0))
            self.metallic = min(max(metallic, 0.0), 1.0) if math.isfinite(metallic) else 1.0
            self.f0 = min(max(float(props.get("f0", 0.04)), 0.0), 1.0)
            flags = mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide
            self.m_components = [flags]
            self.m_flags = flags
            if self.metallic < 1.0:
                diffuse = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide
                self.m_components.append(diffuse)
                self.m_flags = flags | diffuse

        def _fresnel(self, si):
            """(lobe weight, diffuse albedo) at the view direction si.wi: metallic x tint +
            (1 - metallic) x Schlick's F, and (1 - metallic) x (1 - F) x tint."""
            c = dr.clip(si.wi.z, 0.0, 1.0)
            F = self.f0 + (1.0 - self.f0) * dr.power(1.0 - c, 5.0)
            m = self.metallic
            return self.tint * m + (1.0 - m) * F, self.tint * ((1.0 - m) * (1.0 - F))

        # -- lobe -----------------------------------------------------------------------
        def _lobe(self, si, wo):
            """(lobe pdf over the sphere around p, valid mask) for local directions."""
            wi = si.wi
            p = mi.Vector3f(-wi.x, -wi.y, wi.z)
            p = dr.normalize(p)
            w = dr.normalize(wo)
            d = p - w
            h = dr.clip(0.5 * dr.squared_norm(d), 0.0, 2.0)   # 1 - cos(alpha)
            n = dr.clip(self.shine, 0.0, MAX_SHINE)
            inside = h < 1.0
            hh = dr.select(inside, h, 0.0)
            cos_n = dr.exp(n * _log1m(hh))
            pdf = (n + 1.0) * dr.inv_two_pi * cos_n
            valid = inside & (wi.z > 0) & (wo.z > 0)
            return pdf, valid

        def _enabled(self, ctx):
            return ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 0)

        def eval(self, ctx, si, wo, active=True):
            value = dr.zeros(mi.Color3f)
            weight, albedo = self._fresnel(si)
            if self._enabled(ctx):
                pdf, valid = self._lobe(si, wo)
                value = dr.select(active & valid, weight * pdf, 0.0)
            if self.metallic < 1.0 and ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 1):
                front = active & (si.wi.z > 0) & (wo.z > 0)
                value = value + dr.select(front, albedo * dr.inv_pi * wo.z, 0.0)
            return value

        def pdf(self, ctx, si, wo, active=True):
            if not self._enabled(ctx):
                return dr.zeros(mi.Float)
            pdf, valid = self._lobe(si, wo)
            return dr.select(active & valid, pdf, 0.0)

        def eval_pdf(self, ctx, si, wo, active=True):
            if not self._enabled(ctx):
                return dr.zeros(mi.Color3f), dr.zeros(mi.Float)
            pdf, valid = self._lobe(si, wo)
            ok = active & valid
            weight, _ = self._fresnel(si)
            return dr.select(ok, weight * pdf, 0.0), dr.select(ok, pdf, 0.0)

        def sample(self, ctx, si, sample1, sample2, active=True):
            bs = dr.zeros(mi.BSDFSample3f)
            if not self._enabled(ctx):
                return bs, dr.zeros(mi.Color3f)
            wi = si.wi
            p = dr.normalize(mi.Vector3f(-wi.x, -wi.y, wi.z))
            n = dr.clip(self.shine, 0.0, MAX_SHINE)
            # cos(alpha) = u^(1/(n+1)), u in (0, 1]; t = log(cos alpha) <= 0
            u = dr.maximum(1.0 - sample2.x, 1e-30)
            t = dr.log(u) / (n + 1.0)
            h = dr.clip(_neg_expm1(t), 0.0, 1.0)              # 1 - cos(alpha)
            cos_a = 1.0 - h
            sin_a = dr.sqrt(dr.maximum(h * (2.0 - h), 0.0))
            s, c = dr.sincos(dr.two_pi * sample2.y)
            local = mi.Vector3f(sin_a * c, sin_a * s, cos_a)
            wo = dr.normalize(mi.Frame3f(p).to_world(local))
            pdf = (n + 1.0) * dr.inv_two_pi * dr.exp(n * t)
            ok = active & (wi.z > 0)
            above = ok & (wo.z > 0)
            bs.wo = wo
            bs.pdf = dr.select(ok, pdf, 0.0)
            bs.eta = 1.0
            bs.sampled_type = mi.UInt32(+mi.BSDFFlags.GlossyReflection)
            bs.sampled_component = mi.UInt32(0)
            weight = dr.select(above, self._fresnel(si)[0], 0.0)
            return bs, weight

        def traverse(self, callback):
            callback.put("shine", self.shine, mi.ParamFlags.NonDifferentiable)
            callback.put("tint", self.tint, mi.ParamFlags.Differentiable)

        def parameters_changed(self, keys=[]):
            self.shine = dr.clip(self.shine, 0.0, MAX_SHINE)

        def to_string(self):
            return ("GlossyPlanesPhong[\n  shine = %s,\n  tint = %s\n]"
                    % (self.shine, self.tint))

    return GlossyPlanesPhong


INTEGRATOR_NAME = "glossy_planes_direct"


def _smoothstep(x):
    x = dr.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _make_integrator():
    class GlossyPlanesDirect(mi.SamplingIntegrator):
        """The lit radiance model's light transport and no more (Glossy Planes' docs/design.md,
        Radiance model): camera -> surface; at a glossy reflector one bounce, sampled from its
        lobe, to the surface it reaches; at every diffuse surface reached, its albedo times
        the ambient radiance plus each light's colour x falloff x visibility (a shadow ray).
        Emitters (Emission materials, the world) are seen where a ray meets them. No light
        is reflected twice; where the camera sees a reflector, its diffuse part (metallic
        < 1) takes direct light and its lobe each light's highlight.

        <integrator type="glossy_planes_direct">
            <string name="lighting" value="{JSON of core.lights.Lighting.as_dict()}"/>
        </integrator>"""

        def __init__(self, props):
            mi.SamplingIntegrator.__init__(self, props)
            import json
            data = json.loads(props.get("lighting", "") or "{}")
            self.lights = list(data.get("lights", []))
            self.ambient = [float(c) for c in data.get("ambient", (0.0, 0.0, 0.0))]
            self.ambient_world = bool(data.get("ambient_world", False))
            self.shadows = bool(data.get("shadows", True))

        def _ambient(self, scene, si, sampler, active):
            """The world's light on a Lambertian surface, unoccluded (core/lights.py's A(n)):
            the constant, or with `ambient_world` the scene's environment emitter in one
            cosine-weighted direction about the normal (an estimate of A(n) whose mean over
            the samples is exact; the GPU's table of it is not used here)."""
            env = scene.environment()
            if not self.ambient_world or env is None:
                return mi.Color3f(*self.ambient)
            d = si.sh_frame.to_world(mi.warp.square_to_cosine_hemisphere(sampler.next_2d(active)))
            es = dr.zeros(mi.SurfaceInteraction3f)
            es.wi = -d
            return dr.select(active, env.eval(es, active), 0.0)

        def _direct(self, scene, si, albedo, diffuse, bsdf, lobe, sampler):
            """The direct light at `si` (core/lights.py): albedo * (ambient + sum of colour x
            falloff x visibility) where `diffuse`, plus where `lobe` (a reflector the camera
            sees) each light's highlight in its lobe, pi x colour x (f cos) x visibility, over
            r^2 for point, spot and area lights; an area light at one uniformly sampled point
            of its surface (the estimate of its integral)."""
            n = si.sh_frame.n
            active = diffuse | lobe
            total = self._ambient(scene, si, sampler, diffuse)
            shine = mi.Color3f(0.0)
            glossy_ctx = mi.BSDFContext()
            glossy_ctx.component = 0
            for light in self.lights:
                kind = int(light["kind"])
                size = float(light.get("size", 0.0)) if kind != 3 else 0.0
                if size > 0.0:
                    # a light with a size (core/lights.Light.size): a random point of its
                    # disk as seen from here (a sun: a direction within its tangents), which
                    # the whole estimate takes (falloff, cone, shadow ray, highlight)
                    xy = mi.warp.square_to_uniform_disk_concentric(sampler.next_2d(active))
                    centre = mi.Vector3f(*light["direction"]) if kind == 0 else \
                        dr.normalize(mi.Point3f(*light["position"]) - si.p)
                    frame = mi.Frame3f(centre)
                    offset = size * (xy.x * frame.s + xy.y * frame.t)
                if kind == 0:
                    l = mi.Vector3f(*light["direction"])
                    if size > 0.0:
                        l = dr.normalize(l + offset)
                    scale = mi.Float(1.0)
                    shadow_ray = si.spawn_ray(l)
                else:
                    lp = mi.Point3f(*light["position"])
                    if size > 0.0:
                        lp = lp + offset
                    if kind == 3:
                        xi = sampler.next_2d(active)
                        if light.get("disk", False):
                            xy = mi.warp.square_to_uniform_disk_concentric(xi)
                        else:
                            xy = 2.0 * xi - 1.0
                        lp = lp + xy.x * mi.Vector3f(*light["half_u"]) + xy.y * mi.Vector3f(*light["half_v"])
                    v = lp - si.p
                    r2 = dr.maximum(dr.squared_norm(v), 1e-12)
                    l = v / dr.sqrt(r2)
                    scale = 1.0 / r2
                    cos_a = -dr.dot(l, mi.Vector3f(*light["direction"]))
                    if kind == 2:
                        if size > 0.0:       # the spot's cone from its centre (core/lights.Light.offset)
                            cos_a = -dr.dot(dr.normalize(lp - offset - si.p), mi.Vector3f(*light["direction"]))
                        x = (cos_a - light["spot_cos"]) * light["spot_smooth"]
                        scale = scale * dr.select(cos_a > light["spot_cos"], _smoothstep(x), 0.0)
                    elif kind == 3:
                        scale = scale * dr.maximum(cos_a, 0.0)
                    shadow_ray = si.spawn_ray_to(lp)
                g = dr.maximum(dr.dot(n, l), 0.0) * scale
                if self.shadows and light.get("shadow", True):
                    blocked = scene.ray_test(shadow_ray, active & (g > 0.0))
                    g = dr.select(blocked, 0.0, g)
                    scale = dr.select(blocked, 0.0, scale)
                color = mi.Color3f(*light["color"])
                total = total + color * g
                if light.get("highlight", True):
                    f = bsdf.eval(glossy_ctx, si, si.to_local(l), lobe & (scale > 0.0))
                    shine = shine + dr.pi * color * f * scale
            return dr.select(diffuse, albedo * total, 0.0) + dr.select(lobe, shine, 0.0)

        def _shade(self, scene, ray, si, active, first, sampler):
            """What a ray that met `si` sees there, but for a glossy bounce: the emitter it
            met (the world where it met nothing), and at a diffuse surface its direct light;
            a reflector's diffuse part and the lights' highlights only where the camera sees
            it (`first`: one bounce, a reflector seen in another is black). Returns
            (radiance, the surface is glossy)."""
            valid = active & si.is_valid()
            L = si.emitter(scene, active).eval(si, active)
            bsdf = si.bsdf(ray)
            flags = bsdf.flags()
            glossy = valid & mi.has_flag(flags, mi.BSDFFlags.Glossy)
            diffuse = valid & mi.has_flag(flags, mi.BSDFFlags.Diffuse) & (~glossy if not first else True)
            lobe = glossy & first
            ctx = mi.BSDFContext()
            ctx.component = 1               # a reflector's diffuse part: pi x f at the normal
            albedo = dr.select(glossy, dr.pi * bsdf.eval(ctx, si, mi.Vector3f(0.0, 0.0, 1.0), diffuse & glossy),
                               bsdf.eval_diffuse_reflectance(si, diffuse & ~glossy))
            return dr.select(active, L, 0.0) + self._direct(scene, si, albedo, diffuse, bsdf, lobe, sampler), glossy

        def sample(self, scene, sampler, ray, medium=None, active=True):
            ray = mi.Ray3f(ray)
            si = scene.ray_intersect(ray, active)
            L, glossy = self._shade(scene, ray, si, active, True, sampler)
            bsdf = si.bsdf(ray)
            bs, weight = bsdf.sample(mi.BSDFContext(), si, sampler.next_1d(glossy),
                                     sampler.next_2d(glossy), glossy)
            bounce = glossy & (dr.max(weight) > 0.0)
            ray2 = si.spawn_ray(si.to_world(bs.wo))
            si2 = scene.ray_intersect(ray2, bounce)
            L2, _ = self._shade(scene, ray2, si2, bounce, False, sampler)
            L = L + dr.select(bounce, weight * L2, 0.0)
            return L, dr.full(mi.Bool, True, dr.width(L)) & active, []

        def aov_names(self):
            return []

        def to_string(self):
            return "GlossyPlanesDirect[%d lights]" % len(self.lights)

    return GlossyPlanesDirect


def register():
    """Register the plugin as "glossy_planes_phong" for the current Mitsuba variant.

    Idempotent (per variant, per process). Call mi.set_variant(...) first."""
    variant = mi.variant()
    if variant is None:
        raise RuntimeError("glossy_planes_phong: call mitsuba.set_variant(...) before register()")
    done = getattr(mi, _REG_ATTR, None)
    if done is None:
        done = {}
        try:
            setattr(mi, _REG_ATTR, done)
        except Exception:  # pragma: no cover - exotic module objects
            pass
    if variant in done:
        return done[variant]
    cls = _make_class()
    mi.register_bsdf(PLUGIN_NAME, lambda props: cls(props))
    integrator = _make_integrator()
    mi.register_integrator(INTEGRATOR_NAME, lambda props: integrator(props))
    done[variant] = cls
    return cls


if __name__ == "__main__":  # quick smoke test
    mi.set_variant("scalar_rgb")
    register()
    b = mi.load_dict({"type": PLUGIN_NAME, "shine": 10.0, "tint": [0.5, 0.6, 0.7]})
    print(b)
