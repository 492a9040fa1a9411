"""Settings stored in the .blend: per object (role, shine) and per scene (quality)."""
import math

import bpy
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty,
                       StringProperty)

from .core.planning import Settings
from .core.presets import DEFAULT

# Explicit numbers: files saved before AUTO existed store NONE as 0, which stays NONE (an
# explicit opt-out), while objects never given a role take the default, AUTO.
ROLE_ITEMS = [
    ("NONE", "None", "Drawn as seen, not reflected by the fast method (an explicit opt-out)", 0),
    ("REFLECTOR", "Reflector", "A glossy Phong reflector that shows the targets", 1),
    ("TARGET", "Target", "An object reflected in the reflectors", 2),
    ("AUTO", "Automatic", "A target while the scene's Automatic targets is on, else None", 3),
]

MODE_ITEMS = [
    ("FUSED", "Fused", "One fragment pass over the reflector loops over all sample rays and slabs"),
    ("MULTIPASS", "Multi-pass", "The paper's structure: one reflect texture per sample ray, then a blend"),
]


SAMPLING_ITEMS = [
    ("LOBE", "Lobe", "Rays drawn from the Phong lobe's pdf with equal weights, rotated per pixel "
                     "and resolved edge-aware (filtered importance sampling)"),
    ("RINGS", "Rings", "The paper's pattern: concentric rings spaced by the ray footprint, "
                       "weighted by the lobe (the per-vertex mode always uses it)"),
]


SHINE_SOURCE_ITEMS = [
    ("MATERIAL", "Roughness", "The lobe follows the Roughness of the material's Principled BSDF, "
                              "live (as Cycles and EEVEE do); Shine where it has none"),
    ("MANUAL", "Manual", "The lobe's Phong exponent is Shine, whatever the material says"),
]


def _shine_set_by_hand(self, context):
    """Editing Shine (in the panel or from a script) makes it the override."""
    if self.shine_source != "MANUAL":
        self.shine_source = "MANUAL"


class GlossyPlanesObjectSettings(bpy.types.PropertyGroup):
    role: EnumProperty(name="Role", items=ROLE_ITEMS, default="AUTO")
    shine_source: EnumProperty(name="Shine from", items=SHINE_SOURCE_ITEMS, default="MATERIAL",
                               description="Where a reflector's Phong exponent comes from")
    shine: FloatProperty(name="Shine", description="Phong exponent of the reflector's lobe; "
                                                   "setting it makes it override the material's Roughness",
                         default=100.0, min=0.0, max=1e7, soft_max=1e4, update=_shine_set_by_hand)


class GlossyPlanesSceneSettings(bpy.types.PropertyGroup):
    d_pix: FloatProperty(name="Plane spacing (px)", default=DEFAULT.d_pix, min=1e-3, soft_min=0.5, soft_max=64.0,
                         description="Distance between sample planes, in image pixels at the plane (eq. 1-3). "
                                     "Smaller: thinner slabs, less parallax error in the reflection "
                                     "(staircases along a reflected surface), more slabs to read and draw")
    psi: FloatProperty(name="Ray footprint", default=0.0, min=0.0, max=math.pi / 4, subtype="ANGLE",
                       description="Angular footprint of one ray, sets the sample textures' resolution; 0 = the "
                                   "angle of one image pixel. Larger: smaller textures and faster "
                                   "drawing, a blurrier reflection")
    phi: FloatProperty(name="Lobe spread", default=0.0, min=0.0, max=math.pi, subtype="ANGLE",
                       description="Full angle of the sampled lobe; 0 = from shine and the lobe cutoff. Narrower "
                                   "than the lobe: fewer targets in reach, but the lobe's tails go missing")
    lobe_cutoff: FloatProperty(name="Lobe cutoff", default=0.01, min=1e-6, max=0.9,
                               description="Lobe value, relative to its peak, where sampling stops. Lower: the tails of "
                                           "a glossy reflection are sampled too (less bias), rays spread "
                                           "over a wider cone (more noise at the same ray count)")
    max_planes: IntProperty(name="Max planes", default=DEFAULT.max_planes, min=1, max=1024,
                            description="Sample planes per target at most: a deep target beyond it "
                                        "gets thicker slabs (more parallax error) instead of more time")
    max_rays: IntProperty(name="Max rays", default=DEFAULT.max_rays, min=1, max=4096,
                          description="Sample rays per reflector pixel. More: less noise in a glossy "
                                      "reflection, time in proportion")
    mode: EnumProperty(name="Mode", items=MODE_ITEMS, default="FUSED",
                       description="Fused: one pass, fastest; Multi-pass: the paper's structure, "
                                   "one pass per ray")
    per_vertex: BoolProperty(name="Per-vertex coordinates", default=False,
                             description="The paper's per-vertex texture coordinates (multi-pass only): the "
                                         "paper's method as written, slower and less exact than per fragment")
    supersample: IntProperty(name="Antialiasing", default=DEFAULT.supersample, min=1, max=4,
                             description="At least this many squared samples per pixel for the "
                                         "direct view: 1, 5, 10 or 17, on a rotated lattice. More: "
                                         "smoother silhouettes (less edge error), time for the direct "
                                         "view; reflections are computed once per pixel")
    sampling: EnumProperty(name="Ray sampling", items=SAMPLING_ITEMS, default=Settings.sampling,
                           description="Lobe: rays from the lobe's pdf, rotated per pixel (noise, "
                                       "resolved); Rings: the paper's fixed pattern (no noise, rings)")
    use_mipmaps: BoolProperty(name="Mip-mapped lookups", default=Settings.use_mipmaps,
                              description="Read sample textures at the level of each ray's footprint "
                                          "(the ring pattern needs it; lobe sampling does better without)")
    auto_targets: BoolProperty(name="Automatic targets", default=True,
                               description="Every visible mesh that is not a reflector and whose role "
                                           "is Automatic is a target (role None opts out)")
    lighting: EnumProperty(
        name="Lighting",
        items=[("AUTO", "Automatic", "Lit by the scene's lights and world where it has a light or "
                                         "a world that is not black, unlit otherwise"),
               ("LIT", "Lights", "Surfaces show their Base Color lit by the scene's lights and world"),
               ("UNLIT", "Unlit", "The paper's set-up: every target shows its Base Color as it is")],
        default="AUTO",
        description="How targets and other meshes are shaded (the README's radiance model)")
    use_shadows: BoolProperty(name="Shadows", default=True,
                              description="Lights cast shadows (shadow maps; the ground truth traces "
                                          "shadow rays)")
    last_stats_json: StringProperty(name="Last render statistics", default="")

    def to_settings(self, max_texture_size=16384, max_target_groups=8) -> Settings:
        return Settings(d_pix=self.d_pix, psi=self.psi, phi=self.phi, lobe_cutoff=self.lobe_cutoff,
                        max_planes=self.max_planes, max_rays=self.max_rays,
                        max_texture_size=max_texture_size,
                        per_vertex=self.per_vertex and self.mode == "MULTIPASS",
                        use_mipmaps=self.use_mipmaps, sampling=self.sampling,
                        max_target_groups=max_target_groups)


classes = (GlossyPlanesObjectSettings, GlossyPlanesSceneSettings)
_register, _unregister = bpy.utils.register_classes_factory(classes)


def register():
    _register()
    bpy.types.Object.glossy_planes = PointerProperty(type=GlossyPlanesObjectSettings)
    bpy.types.Scene.glossy_planes = PointerProperty(type=GlossyPlanesSceneSettings)


def unregister():
    del bpy.types.Scene.glossy_planes
    del bpy.types.Object.glossy_planes
    _unregister()
