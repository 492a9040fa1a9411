"""`make mutate`: do the tests catch real bugs? Each mutation below is a deliberate bug, put
into a fresh temporary copy of the repository one at a time; the tests that should notice it
run against that copy, and the mutation is caught when they fail. Every mutation must be
caught: the exit status is 1 otherwise.

    .venv/bin/python tools/mutate.py [--only NAME ...] [--keep]

Each edit is anchored by name, not by file: "world_meshes" is the Python function (or class,
or module-level name) of that name wherever it lives in the tree, "TRACE/trace_all" the GLSL
function trace_all inside the shader source TRACE. The text to change must occur once in the
anchor's region, so code that moves to another file or place keeps its mutations; an anchor
that is gone or ambiguous, or text no longer in it, is an error (exit status 2).
"""
from __future__ import annotations

import argparse
import ast
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import List, Tuple

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass
class Mutation:
    name: str
    what: str
    edits: List[Tuple[str, str, str]]      # (anchor, text that must occur once in it, replacement)
    tests: List[str]                       # pytest arguments


ORACLE = "tests/test_cycles_oracle.py"

MUTATIONS = [
    Mutation("flip u", "image textures read at u → 1 - u",
             [("APPEARANCE_FRAG/main", "(fract(v_uv) * (size - 2.0) + 1.0) / size",
               "(fract(vec2(1.0 - v_uv.x, v_uv.y)) * (size - 2.0) + 1.0) / size")],
             [ORACLE, "tests/test_agreement.py", "-k", "image or slot or parenting or mirror_card"]),
    Mutation("drop a target", "the last target is left out of every reflection ray that reaches several",
             [("TRACE/trace_all", "live & ((1 << min(target_count, MAX_TARGETS)) - 1)",
               "live & ((1 << max(min(target_count, MAX_TARGETS) - 1, 0)) - 1)")],
             # the oracle's two boxes in a mirror are one target a pixel since the lobe tests
             # boxes; a floor's parts meet at seams that two reach
             [ORACLE, "tests/test_rooms.py", "-k", "depth_order or aspect or crack"]),
    Mutation("lobe cone ignores the target's size", "a target counts as in a pixel's lobe only where its centre is",
             [("TRACE/lobe_targets", "dot(R, d) >= ch * sqrt(d2 - lam * lam) - sh * lam", "dot(R, d) >= ch * sqrt(d2)")],
             [ORACLE, "-k", "depth_order or aspect or mirror"]),
    Mutation("reverse target order", "targets composited far to near along each ray",
             [("TRACE/trace_all", "return over(c0, over(c1, c2));", "return over(c2, over(c1, c0));")],
             [ORACLE, "-k", "depth_order"]),
    Mutation("no shadows", "every shadow-map lookup says lit",
             [("LIGHTING/shadow_tap", "lit[k] = ref <= texelFetch(shadow_atlas, tile + ij, 0).r ? 1.0 : 0.0;",
               "lit[k] = 1.0;")],
             [ORACLE, "-k", "lights_and_shadows"]),
    Mutation("rotate the environment", "core/envmap.py back to the map turned 180° about Z",
             [("envmap_uv", "u = -np.arctan2(d[..., 1], d[..., 0]) / TWO_PI + 0.5",
               "u = np.arctan2(d[..., 1], -d[..., 0]) / TWO_PI + 0.5"),
              ("envmap_direction", "azimuth = -(u - 0.5) * TWO_PI",
               "azimuth = np.pi - (u - 0.5) * TWO_PI"),
              ("GLSL_ENVMAP_UV/envmap_uv", "float u = -atan(d.y, d.x) / (2.0 * PI) + 0.5;",
               "float u = atan(d.y, -d.x) / (2.0 * PI) + 0.5;")],
             [ORACLE, "-k", "envmap"]),
    Mutation("rotate the environment (Mitsuba only)", "the exported envmap's to_world turned 90°",
             [("envmap_to_world", "return np.round(m.T, 12) + 0.0",
               "return np.round(m.T @ np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), 12) + 0.0")],
             ["tests/test_groundtruth.py", "tests/test_agreement.py", "-k", "envmap or environment"]),
    Mutation("environment seam clamped", "the map's bilinear filter clamps at u = 0 ≡ 1",
             [("WORLD/world_radiance", "float x = (fract(uv.x) * (w - 2.0) + 1.0) / w;",
               "float x = clamp(fract(uv.x), 0.5 / w, 1.0 - 0.5 / w);")],
             [ORACLE, "-k", "envmap_convention"]),
    Mutation("sRGB not decoded", "8-bit sRGB images read as linear",
             [("_image_pixels",
               'if not image.is_float and image.colorspace_settings.name == "sRGB":', "if False:")],
             [ORACLE, "-k", "image_textures"]),
    Mutation("sensor fit ignored", "every camera fits its sensor width horizontally",
             [("read_camera", "    fit = data.sensor_fit\n", '    fit = "HORIZONTAL"\n')],
             [ORACLE, "-k", "aspect"]),
    Mutation("winding kept under negative scale", "mirrored objects keep their winding",
             [("world_meshes", "order[flipped] = order[flipped][:, [0, 2, 1]]", "pass")],
             [ORACLE, "tests/test_render.py", "-k", "parenting or negative_scale"]),
    Mutation("collection switches ignored", "collections disabled for renders are rendered",
             [("_render_hidden_collections", "    walk(scene.collection, False)\n    return hidden",
               "    return hidden")],
             [ORACLE, "-k", "collections"]),
    Mutation("sun without 1/π", "a sun's strength taken as the radiance it gives",
             [("sun_light", "np.asarray(rgb, np.float64) * strength / math.pi", "np.asarray(rgb, np.float64) * strength")],
             [ORACLE, "-k", "lights_and_shadows"]),
    Mutation("no Fresnel", "a dielectric reflector's lobe at full strength, no diffuse part",
             [("REFLECTOR_SURFACE/reflector_lobe", "F = principled.y + (1.0 - principled.y) * pow(1.0 - clamp(dot(N, -V), 0.0, 1.0), 5.0);",
               "F = 1.0;")],
             ["tests/test_agreement.py", "-k", "lit_floor"]),
    Mutation("no Fresnel (Mitsuba)", "the plugin's lobe weighted by the tint alone",
             [("_make_class", "return self.tint * m + (1.0 - m) * F, self.tint * ((1.0 - m) * (1.0 - F))",
               "return self.tint, self.tint * ((1.0 - m) * (1.0 - F))")],
             ["tests/test_groundtruth.py", "-k", "principled"]),
    Mutation("cube faces swapped", "a point light's +y and -y shadow views exchanged",
             [("LIGHTING/visibility", "face = v.y > 0.0 ? 2 : 3;", "face = v.y > 0.0 ? 3 : 2;")],
             [ORACLE, "-k", "lights_and_shadows"]),
    Mutation("lit key ignores normals", "a target re-shaded smooth keeps its flat-lit slabs",
             [("target_key", '*(("normals",) if lit else ())', "")],
             ["tests/test_render.py", "-k", "light"]),
    Mutation("hidden lights light", "a light hidden for renders still shades the scene",
             [("read_lights", "        if hidden(owner):\n            continue\n", "")],
             ["tests/test_render.py", "-k", "left_out"]),
    Mutation("no highlights", "reflectors show no light in their lobe",
             [("REFLECTOR_LIGHT_FRAG/main", "fragColor = vec4(lobe * spec + ", "fragColor = vec4(")],
             ["tests/test_agreement.py", "-k", "lit_scene"]),
    Mutation("no highlights (Mitsuba)", "the ground truth's reflectors show no light in their lobe",
             [("_make_integrator", "shine = shine + dr.pi * color * f * scale", "shine = shine")],
             ["tests/test_agreement.py", "-k", "lit_scene"]),
    Mutation("reflector light a pixel off", "the reflectors' own light read one output pixel to the right",
             [("ACCUM_FRAG/main", "vec4 l = textureLod(light_tex, at, 0.0);",
               "vec4 l = textureLod(light_tex, at + vec2(1.0, 0.0) / vec2(textureSize(accum_tex, 0)), 0.0);")],
             ["tests/test_agreement.py", "-k", "lit_floor"]),
    Mutation("no shadow rays", "the ground truth's lights reach every point",
             [("_make_integrator", "g = dr.select(blocked, 0.0, g)", "g = g")],
             ["tests/test_groundtruth.py", "-k", "lit_integrator"]),
    Mutation("stale lit textures", "the reuse key ignores the lights",
             [("pass_sample_textures", "slab_cache.target_keys(frame.scene, frame.plan, frame.lit_key)",
               "slab_cache.target_keys(frame.scene, frame.plan, b'')")],
             ["tests/test_render.py", "-k", "light"]),
    Mutation("stale sample textures", "the reuse key ignores the targets' colours and images",
             [("target_key",
               'mesh.digest("positions", "colors", "uvs", "texture",',
               'mesh.digest("positions",')],
             ["tests/test_render.py", "-k", "reuse"]),
    Mutation("first image on every slot", "one image for the whole mesh, as before the split",
             [("world_meshes",
               "keys = [(image, tuple(np.round(rgb, 6))) if image in textures and o.uvs is not None\n"
               "                else None for rgb, image in o.looks] if textures else None",
               "first = next(((image, tuple(np.round(rgb, 6))) for rgb, image in o.looks if image in textures), None)\n"
               "        keys = [first if o.uvs is not None else None for _ in o.looks] if textures else None")],
             [ORACLE, "-k", "slot"]),
    Mutation("antialiasing samples misplaced", "the downsample reads texels of the lattice that are not the pixel's",
             [("DOWNSAMPLE_LATTICE_FRAG/main", "texelFetch(src, base + ivec2(i - lattice_g * q, -q), 0)",
               "texelFetch(src, base + ivec2(i, 0), 0)")],
             ["tests/test_render.py", ORACLE, "-k", "demo or aspect"]),
    Mutation("world early-out ignores targets", "pixels whose lobe clears the horizon skip their rays even with a target in reach",
             [("FUSED_FRAG/main", "if (live == 0 && use_envmap == 0 && dot(R, N) > sin(lobe_half)) {",
               "if (use_envmap == 0 && dot(R, N) > sin(lobe_half)) {")],
             [ORACLE, "tests/test_render.py", "-k", "depth_order or demo"]),
    Mutation("resolve blurs contacts", "the resolve's kernel ignores the lobe's footprint on the image",
             [("RESOLVE_FRAG/footprint_inv2", "float s = max(RESOLVE_FOOTPRINT * footprint, 1e-3);",
               "float s = 1e3;")],
             ["tests/test_convergence.py", "-k", "agrees"]),
    Mutation("slab skips a mesh that reaches it", "a slab draws only the meshes wholly inside its depth range",
             [("_StackReach", "keep = (self.hi >= near) & (self.lo <= far)",
               "keep = (self.lo >= near) & (self.hi <= far)")],
             ["tests/test_passes.py", "-k", "reach"]),
    Mutation("resolve smears a sharp neighbour", "the resolve's kernel ignores the neighbour's own footprint",
             [("RESOLVE_FRAG/main", "inv_q2 = inv_n2 > RESOLVE_NEIGHBOUR_RATIO * RESOLVE_NEIGHBOUR_RATIO * inv_s2 ? inv_n2 : inv_s2;",
               "inv_q2 = inv_s2;")],
             ["tests/test_passes.py", "-k", "sharp_neighbour"]),
    Mutation("resolve darkens tails", "the resolve's colour term scales by a dim pixel's own value, floored at 0.02",
             [("RESOLVE_FRAG/main", "+ resolve_floor);", "+ 0.02);")],
             ["tests/test_passes.py", "-k", "tails"]),
    Mutation("reflection read between pixels", "the composite's samples read the reflection bilinearly at their positions",
             [("pass_composite", "own_pixel=float(own and r.jittered(frame.plan.settings)),", "own_pixel=0.0,")],
             ["tests/test_passes.py", "-k", "own_reflection"]),
    Mutation("slab read behind the point", "a slab the surface point lies in is read at its content's depth, clamped to the point",
             [("SLAB_READ/slab_read_t", "return slab.x < sp ? 0.5 * (t0 + t1) : clamp((slab.w - sp) * inv_qd, t0, t1);",
               "return clamp((slab.w - sp) * inv_qd, t0, t1);")],
             ["tests/test_passes.py", "-k", "where_the_ray_is"]),
    Mutation("shared stack as coarse as one target", "a slab stack several targets share is planned at one target's fineness",
             [("_plan_group", "finer = replace(settings, d_pix=settings.d_pix * GROUP_FINENESS)", "finer = settings"),
              ("_plan_group", "texel_scale=GROUP_FINENESS", "texel_scale=1.0")],
             ["tests/test_planning_grouping.py", "-k", "finer"]),
    Mutation("mirror read at its own pixel", "a mirror's single ray is read at each sample's own pixel, not interpolated",
             [("pass_composite", "own_pixel=float(own and r.jittered(frame.plan.settings)),", "own_pixel=float(own),")],
             ["tests/test_passes.py", "-k", "own_reflection"]),
    Mutation("pooled target not cleared", "the composite draws over what the last render left in its pooled buffer",
             [("pass_composite",
               "        fb.clear(color=(*frame.world_color[:3], 1.0) if constant_world else (0.0, 0.0, 0.0, 0.0),\n"
               "                 depth=1.0)",
               "        fb.clear(depth=1.0)")],
             ["tests/test_render.py", "tests/test_stability.py", "-k", "reuse or black or world or envmap"]),
    Mutation("normals by the matrix", "corner normals mapped by the object's matrix, not its inverse transpose",
             [("world_meshes", "[o.corner_normals for o in objs], _normal_matrices(cof, det), np.float32)",
               "[o.corner_normals for o in objs], lin, np.float32)")],
             ["tests/test_scene_reader.py"]),
    Mutation("lobe box not grown", "the lobe's axis tested against the stacks' boxes as they are, not grown by the cone",
             [("TRACE/lobe_targets", "float grow = (dist + lam + lo.w) * th + lo.w + 1e-4 * lam + 1e-6 * (length(P) + dist);",
               "float grow = 0.0;")],
             ["tests/test_passes.py", "-k", "stacks_whose_box"]),
    Mutation("lobe box test off", "the lobe's reach decided by the bounding spheres alone",
             [("TRACE/lobe_targets", "float th = lobe_half < LOBE_BOX_MAX_HALF ? sh / ch : -1.0;", "float th = -1.0;")],
             ["tests/test_passes.py", "-k", "stacks_whose_box"]),
    Mutation("slab grid one cell", "a ray walks only the slabs of the cell where its uv enters the target",
             [("TRACE/trace_view", "ivec2 c1 = clamp(ivec2(floor((max(u0, u1) - box.xy) / bs)), ivec2(0), ivec2(SLAB_GRID - 1));",
               "ivec2 c1 = c0;")],
             ["tests/test_passes.py", "-k", "cells_hold"]),
    Mutation("slab grid off", "every ray walks its target's whole run of slabs",
             [("TRACE/trace_view", "if ((c1.x - c0.x + 1) * (c1.y - c0.y + 1) <= SLAB_GRID_MAX_CELLS) {", "if (false) {")],
             ["tests/test_passes.py", "-k", "cells_hold"]),
    Mutation("read reach without texels", "a lookup's reach outside a target's box leaves out the texels a bilinear read spans",
             [("read_reach", "return float((along + 4.0 * t.radius / np.maximum(res, 1.0)).max())", "return float(along.max())")],
             ["tests/test_planning_textures.py", "-k", "read_reach"]),
    Mutation("shared mesh by original", "objects share a copy by their original mesh, a modifier's own mesh ignored",
             [("object_mesh", 'key = ("mesh", ob_eval.data.as_pointer(), uvs_wanted, slots)',
               'key = ("mesh", ob_eval.original.data.as_pointer(), uvs_wanted, slots)')],
             ["tests/test_scene_reader.py", "-k", "linked"]),
    Mutation("masked relMSE unmasked", "relmse_reflector averaged over the whole image",
             [("all_metrics", '"relmse_reflector": _masked_mean(rel, m),',
               '"relmse_reflector": float(np.mean(rel)),')],
             ["tests/test_metrics.py", "-k", "definitions"]),
    Mutation("Phong exponent off by one", "the exported reflector's shine is shine + 1",
             [("_shape_xml", "'            <float name=\"shine\" value=\"%s\"/>' % _fmt(shine),",
               "'            <float name=\"shine\" value=\"%s\"/>' % _fmt(shine + 1.0),")],
             ["tests/test_groundtruth.py", "-k", "read_back"]),
    Mutation("mip level too coarse", "each lobe ray read at 8× its footprint's mip level",
             [("TRACE/ray_direction",
               "  cone = lobe_footprint * sqrt(2.0 * PI * lobe_u_max / (float(ray_count) * n1 * exp(shine * e)));",
               "  cone = 8.0 * lobe_footprint * sqrt(2.0 * PI * lobe_u_max / (float(ray_count) * n1 * exp(shine * e)));")],
             ["tests/test_convergence.py", "-k", "mip"]),
    Mutation("planes along R̄ only", "the planes' normal is R̄, not the least-parallax normal near it",
             [("plan_target", "tp.direction = plane_normal(vis.rays, vis.weights, points, vis.mean_direction, flat=flat)",
               "tp.direction = vis.mean_direction")],
             ["tests/test_planning_planes.py", "-k", "normal or wall"]),
    Mutation("lens shift ignored", "the scene camera's shift_x / shift_y read as no shift",
             [("read_camera", "frustum_offset=(float(offset[0]), float(offset[1])),",
               "frustum_offset=(0.0, 0.0),")],
             [ORACLE, "-k", "lens_shift"]),
    Mutation("lens shift upside down (Mitsuba only)", "the exported principal point's y not flipped",
             [("_projection_xml", "_fmt(-0.5 * float(offset[1]))", "_fmt(0.5 * float(offset[1]))")],
             ["tests/test_groundtruth.py", "-k", "camera_convention"]),
    Mutation("orthographic view ray as perspective", "every view ray runs from the camera's position",
             [("VIEW/view_ray", "normalize(p * eye.w - eye.xyz)", "normalize(p)")],
             ["tests/test_agreement.py", "-k", "orthographic"]),
    Mutation("orthographic scale on the wrong side", "Orthographic Scale read as the image height",
             [("read_camera", 'data.ortho_scale / aspect if fit == "HORIZONTAL" else data.ortho_scale',
               "data.ortho_scale")],
             [ORACLE, "-k", "orthographic"]),
    Mutation("square pixels", "the frame's shape taken from its pixel count, whatever the Pixel Aspect",
             [("CameraArrays", "return self.width * self.pixel_aspect / self.height",
               "return self.width / self.height")],
             [ORACLE, "-k", "non_square"]),
    Mutation("kept mesh without its UVs", "a viewport mesh read untextured is kept when its material gains an image",
             [("_object_mesh", "        kept = None ", "        pass ")],
             ["tests/test_viewport.py", "-k", "depsgraph_updates"]),
    Mutation("orthographic shift dropped (Mitsuba only)", "the exported orthographic sensor ignores the offset",
             [("ortho_to_world", "m[:3, 3] += shift", "pass")],
             ["tests/test_groundtruth.py", "-k", "orthographic_camera_convention"]),
    Mutation("a world alone lights nothing", "Automatic lighting needs a lamp, whatever the world",
             [("read_lighting", 'if settings.lighting == "AUTO" and not found and world.is_black:',
               'if settings.lighting == "AUTO" and not found:')],
             ["tests/test_agreement.py", "-k", "world_alone"]),
    Mutation("ambient by its mean", "an environment map lights every normal by its mean radiance",
             [("block_rows", "head[5] = 1.0", "head[5] = 0.0")],
             ["tests/test_agreement.py", "-k", "lights_by_the_normal"]),
    Mutation("ambient table's poles by azimuth", "the table's rows at texel centres, clamped at the poles",
             [("envmap_ambient_map", "np.arange(rows) / (rows - 1)", "(np.arange(rows) + 0.5) / rows")],
             ["tests/test_lights.py", "-k", "ambient"]),
    Mutation("soft lights hard", "a light's size is read but the GPU takes it as a point",
             [("light_samples", "    if light.slots == 1:\n        return (light,)",
               "    if light.slots == 1 or light.soft:\n        return (replace(light, size=0.0),)")],
             [ORACLE, "-k", "SOFT"]),
    Mutation("soft spot's cone from each sample", "a spot's samples each take their own cone",
             [("LIGHTING/light_scale", "if (off != vec2(0.0)) {", "if (false) {")],
             ["tests/test_agreement.py", "-k", "soft_shadows"]),
    Mutation("soft spot's views from its own cone", "a soft spot's sample's shadow view spans only its own cone",
             [("_light_views", "    if any(light.offset):", "    if False:")],
             ["tests/test_lights.py", "-k", "whole_cone"]),
    Mutation("shine ignores the material", "a reflector's shine is its property, whatever the Roughness",
             [("reflector_shine", 'if settings.shine_source == "MATERIAL":', "if False:")],
             ["tests/test_scene_reader.py", "-k", "roughness"]),
    Mutation("flat targets' own normal not offered", "plane_normal searches the cap around R̄ alone",
             [("plane_normal", "    if flat is not None:\n", "    if False:\n")],
             ["tests/test_planning_planes.py", "-k", "side_wall"]),
    Mutation("parts never cut", "a mesh that is not compact is planned whole",
             [("cut_targets", "        if e <= 1.0:\n", "        if True:\n")],
             ["tests/test_planning_parts.py", "tests/test_rooms.py"]),
    Mutation("a room shell cut in halves", "an island that is not compact is bisected, not cut into its flat pieces",
             [("cut_targets", "pieces += flat_pieces(island) if island.excess(distance) > 1.0 else [island]",
               "pieces += [island]")],
             ["tests/test_planning_parts.py", "-k", "shell"]),
    Mutation("parts without neighbours", "a part's slabs hold its own triangles alone: its border texels fade",
             [("plan_scene", "t.neighbours = sorted(", "t.neighbours = [] and sorted(")],
             ["tests/test_rooms.py", "-k", "crack"]),
    Mutation("terminator by the shading normal", "a light below a facet still lights it where the shading normal faces it",
             [("LIGHTING/surface_light", "LIGHT(i, LIGHT_HEAD).y != 0.0 && dot(ng, l) < 0.0", "false")],
             ["tests/test_agreement.py", "-k", "terminator"]),
    Mutation("slabs read at their middle", "a slab's rays read at its middle, not where its content lies",
             [("SLAB_READ/slab_read_t", ": clamp((slab.w - sp) * inv_qd, t0, t1);", ": 0.5 * (t0 + t1);")],
             ["tests/test_rooms.py", "-k", "thick"]),
    Mutation("tile offset ignored", "a slab sharing an array layer is read from the layer's corner",
             [("TRACE/trace_view",
               "vec4 s = textureLod(slabs, vec3((tile.y + tt.x) / atlas_width, (tile.z + tt.y) / layer_size, tile.x), 0.0);",
               "vec4 s = textureLod(slabs, vec3(tt.x / atlas_width, tt.y / layer_size, tile.x), 0.0);")],
             ["tests/test_passes.py", "-k", "packed"]),
    Mutation("copy to the corner", "a cached slab is copied from and to its layer's corner, not its square",
             [("LayerCopier", "region=(float(to.x - tile.x), float(to.y - tile.y), 1.0, 0.0), src=src)",
               "region=(0.0, 0.0, 1.0, 0.0), src=src)")],
             ["tests/test_passes.py", "-k", "packed"]),
    Mutation("slab search without margin", "the slab walk's binary search skips by s_in exactly, unrounded",
             [("TRACE/trace_view", "float s_skip = s_in - 1e-4 * (abs(sp) + t_in * qd + lam);",
               "float s_skip = s_in;")],
             ["tests/test_rooms.py", "-k", "crack"]),
    Mutation("planes by pixels at any size", "d_pix in pixels however tall the image",
             [("plane_spacing", "* spread_factor(spread) * image_size_factor(cam)", "* spread_factor(spread)")],
             ["tests/test_planning_planes.py", "-k", "tall"]),
    Mutation("flat planes as coarse", "a flat target's planes along its face spaced as a box's",
             [("plane_spacing", "scale *= FLAT_SPACING", "scale *= 1.0")],
             ["tests/test_planning_planes.py", "-k", "flat_targets_face"]),
    Mutation("slabs along R̄ always", "no slab is drawn from the mirrored eye E'",
             [("plan_scene", "apex = scene.lighting is None and widest_lobe([refl], settings) < EYE_MAX_LOBE",
               "apex = False")],
             ["tests/test_rooms.py", "-k", "mirrored_eye"]),
    Mutation("E' planes for the mirror spread", "planes drawn from E' still answer the mirror rays' spread",
             [("plan_target", "+ (0.0 if from_plane and tp.eye is not None else spread)", "+ spread")],
             ["tests/test_planning_projection.py", "-k", "box_seen"]),
    Mutation("no apex", "a curved mirror's targets are drawn along R̄, never from their rays' apex",
             [("plan_target", "eye = eye if miss < spread else None", "eye = None")],
             ["tests/test_planning_projection.py", "-k", "apex"]),
    Mutation("rects of whole triangles", "a slab's rectangle holds its triangles' whole images, not their parts in it",
             [("_clipped_corners", "points, valid = [tris], [(s >= near[:, None]) & (s <= far[:, None])]",
               "points, valid = [tris], [np.ones_like(s, bool)]")],
             ["tests/test_planning_projection.py", "-k", "box_seen"]),
    Mutation("rects without the crossings", "a slab's rectangle leaves out where its triangles' edges cross its planes",
             [("_clipped_corners", "for bound in (near, far):", "for bound in ():")],
             ["tests/test_planning_projection.py", "-k", "box_seen"]),
    Mutation("eye's offset dropped", "the perspective slab matrix leaves out E''s offset across the planes",
             [("slab_matrix", "m[0, :3], m[0, 3] = (h_m * u + e_u * r) / radius",
               "m[0, :3], m[0, 3] = (h_m * u) / radius")],
             ["tests/test_planning_projection.py", "-k", "slab_matrix"]),
    Mutation("merged rects from E' kept", "a merged pair's rectangles, projected onto other depths, kept",
             [("merge_slab_pairs", "merged[:] = (0.0, 0.0, 1.0, 1.0)", "pass")],
             ["tests/test_planning_projection.py", "-k", "box_seen"]),
    Mutation("lit scene from E'", "a lit scene's slabs are drawn from E' too",
             [("plan_scene", "apex = scene.lighting is None and widest_lobe", "apex = widest_lobe")],
             ["tests/test_planning_projection.py", "-k", "lit_scene"]),
    Mutation("tiles overlap", "pack_slabs puts every slab of a layer at its corner",
             [("pack_slabs", "tiles[i] = Tile(layer, (slot % per_row) * res, (slot // per_row) * res)",
               "tiles[i] = Tile(layer, 0, 0)")],
             ["tests/test_planning_textures.py", "-k", "pack"]),
    Mutation("content depth unweighted", "a slab's content depth ignores the triangles' area",
             [("_face_depths", "w = area[tri] * share", "w = share")],
             ["tests/test_planning_textures.py", "-k", "wall_slab"]),
    Mutation("inside lit as outside", "a face seen from behind in a slab is lit by its outward normal",
             [("APPEARANCE_FRAG/main", "n = gl_FrontFacing == (mirrored == 0) ? n : -n;", "")],
             ["tests/test_agreement.py", "-k", "cut_lit"]),
    Mutation("sliver joins both walls", "a zero-area triangle joins every neighbour across its edges",
             [("crease_labels", "    _, first = np.unique(sliver, return_index=True)\n",
               "    first = np.arange(len(sliver))\n")],
             ["tests/test_planning_parts.py", "-k", "sliver"]),
    Mutation("kept plan with old neighbours", "a viewport frame keeps a part's plan when only its neighbours changed",
             [("keep_target_plans", "or old.neighbours != t.neighbours ", "")],
             ["tests/test_viewport.py", "-k", "neighbours"]),
    Mutation("kept plan with an old eye", "a viewport frame keeps slabs drawn from E' however far E' moved",
             [("plan_turn", "max(r_bar_angle(a, b), eye_angle(a, b))", "r_bar_angle(a, b)")],
             ["tests/test_viewport.py", "-k", "moved_eye"]),
    Mutation("flat whatever it faces", "a thin target is flat even where most of its area is edge-on to the planes",
             [("flat_normal", "    if tris is not None and facing_share(tris, axis) < FLAT_FACING:\n",
               "    if False:\n")],
             ["tests/test_planning_planes.py", "-k", "spread"]),
    Mutation("area light without its cosine", "an area light's samples shine alike in every direction",
             [("LIGHTING/light_scale", "s *= max(cos_a, 0.0);", "s *= 1.0;")],
             [ORACLE, "-k", "AREA"]),
    Mutation("sun map over every mesh", "a plane with the scene on its lit side still widens the sun's map and is drawn",
             [("light_casters", "if float(depth.min()) < -PLANAR_TOLERANCE * size:", "if True:")],
             ["tests/test_lights.py"]),
    Mutation("a light's casters not drawn", "a shadowed light's tiles hold none of the meshes that can cast",
             [("_light_casters", "if meshes[i].name in casters]", "if meshes[i].name not in casters]")],
             ["tests/test_cycles_oracle.py", "-k", "lights_and_shadows"]),
    Mutation("spot view narrower than its cone", "the spot's one view spans 0.9 of its half angle",
             [("spot_matrix", "math.tan(half_angle)", "math.tan(0.9 * half_angle)")],
             ["tests/test_lights.py", ORACLE, "-k", "spot or SPOT"]),
    Mutation("a draft's plan outlives any walk", "a draft keeps its plan however far the eye moves",
             [("view_keeps_plan", "return moved < math.sin(tolerance) * (nearest - moved)", "return True")],
             ["tests/test_viewport.py", "-k", "closed_form"]),
    Mutation("the final frame keeps a draft's plan", "a final frame after a view change is not planned",
             [("ViewportSession", "keep_whole=quality == DRAFT", "keep_whole=True")],
             ["tests/test_viewport.py", "-k", "whole_plan"]),
    Mutation("a memo blind to moves", "the plan memo keys a target by its name, not its positions",
             [("PlanMemo", '(m.name, m.digest("positions"))', "(m.name, len(m.positions))")],
             ["tests/test_planning_plan.py", "-k", "memo"]),
    Mutation("a memo that lends its plans", "the plan memo hands out its own plans for the budget to edit",
             [("PlanMemo", "return copy.deepcopy(self.targets[key])", "return self.targets[key]")],
             ["tests/test_planning_plan.py", "-k", "memo"]),
    Mutation("shadow cache blind to the scene", "the kept shadow atlas is keyed by its tile size alone",
             [("shadow_set", "key = (slab_cache.lighting_key(scene) if lit_key is None else lit_key) + str(size).encode()",
               "key = str(size).encode()")],
             ["tests/test_viewport.py", "-k", "shadow_maps"]),
    Mutation("sun measured from the eye", "a sun's shadow distances are measured from the render's origin",
             [("block_rows", "pos = 0.5 * (lo + hi) if sun else", "pos = 0.0 * (lo + hi) if sun else")],
             ["tests/test_viewport.py", "-k", "shadow_maps"]),
    Mutation("soft lights cast hard shadows", "the penumbra search is compiled out for every scene",
             [("shadow_set", "soft = any(f.mats and f.light.stratum > 0.0 for f in faces)", "soft = False")],
             [ORACLE, "-k", "lights_and_shadows and SOFT"]),
    Mutation("shadow tiles overlap", "each light's tiles start at its own index, not after the last light's",
             [("block_rows", "L.set(rows, i, \"POSITION\", (*pos, tiles))", "L.set(rows, i, \"POSITION\", (*pos, i))")],
             ["tests/test_lights.py", "-k", "packed"]),
    Mutation("pieces behind the camera", "the reflector's pieces are not culled to the frustum after splitting",
             [("mirror_samples", "st, sn = st[inside], sn[inside]", "pass")],
             ["tests/test_planning_visibility.py", "-k", "behind_the_camera_is_skipped or frustum"]),
    Mutation("lobe reach by the whole sphere", "the lobe test uses the box's one bounding sphere, not its cells",
             [("lobe_reaches_box", "centres, rho = box_cells(bv.lo, bv.hi)", "centres, rho = bv.center[None], bv.radius")],
             ["tests/test_planning_visibility.py", "-k", "lobe_reaches_box or behind_the_camera_is_skipped"]),
    Mutation("painted image kept", "an image update leaves the viewport's world-space meshes (and their pixels) kept",
             [("GeometryCache", 'elif u.id_type == "IMAGE":\n                self.world.clear()',
               'elif u.id_type == "IMAGE":\n                pass')],
             ["tests/test_viewport.py", "-k", "world_meshes"]),
    Mutation("moved object kept", "an object's world-space meshes are kept whatever its matrix",
             [("shows_as", "and last.matrix.tobytes() == matrix.tobytes()", "")],
             ["tests/test_viewport.py", "-k", "world_meshes or keep_unchanged"]),
    Mutation("batches kept by name", "a mesh's vertex batch is kept for the next render whatever its arrays",
             [("BatchCache", "key = (mesh.name, mesh.role, origin.tobytes()) + tuple(map(id, arrays))",
               "key = (mesh.name, mesh.role)"), ("BatchCache", "if kept is None or any(a is not b for a, b in zip(kept[0], arrays)):", "if kept is None:")],
             ["tests/test_viewport.py", "tests/test_render.py"]),
    Mutation("batches never kept", "every render uploads every mesh again",
             [("BatchCache", "kept = self.last.get(key) or self.before.get(key)", "kept = None")],
             ["tests/test_viewport.py", "-k", "world_meshes"]),
]


def source_files_in(tree: str) -> List[str]:
    """Files of a mutant tree (relative paths), as copied from the checkout."""
    out = []
    for base, dirs, names in os.walk(tree):
        dirs[:] = [d for d in dirs if d not in {".git", ".venv", ".cache", "__pycache__"}]
        out += [os.path.relpath(os.path.join(base, n), tree) for n in names]
    return out


def source_files() -> List[str]:
    """The checkout's files as git sees them (tracked and untracked, not ignored)."""
    try:
        out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT,
                             capture_output=True, check=True).stdout
        return [f for f in out.decode().split("\0") if f and os.path.isfile(os.path.join(ROOT, f))]
    except (OSError, subprocess.CalledProcessError):
        skip = {".git", ".venv", "dist", "build", "__pycache__", ".pytest_cache", "demo_out", "bench_out"}
        files = []
        for base, dirs, names in os.walk(ROOT):
            dirs[:] = [d for d in dirs if d not in skip]
            files += [os.path.relpath(os.path.join(base, n), ROOT) for n in names]
        return files


def copy_tree(dest: str, files: List[str]):
    for f in files:
        target = os.path.join(dest, f)
        os.makedirs(os.path.dirname(target), exist_ok=True)
        shutil.copy2(os.path.join(ROOT, f), target)


_GLSL_DEF = r"^[ \t]*(?:void|float|vec[234]|ivec[234]|int|bool|mat[34])\s+{}\s*\("


def _python_regions(tree: str, name: str):
    """(file, first line, last line) of every Python def, class or assignment named `name`."""
    hits = []
    for rel in source_files_in(tree):
        if not rel.endswith(".py"):
            continue
        path = os.path.join(tree, rel)
        try:
            root = ast.parse(open(path, encoding="utf-8").read())
        except (SyntaxError, UnicodeDecodeError):
            continue
        for node in ast.walk(root):
            named = getattr(node, "name", None) if isinstance(
                node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) else None
            if isinstance(node, ast.Assign):
                named = next((t.id for t in node.targets if isinstance(t, ast.Name)), None)
            if named == name:
                hits.append((rel, node.lineno, node.end_lineno))
    return hits


def locate(tree: str, anchor: str):
    """(file, start offset, end offset) of an anchor's region in the tree."""
    first, *inner = anchor.split("/")
    hits = _python_regions(tree, first)
    if len(hits) != 1:
        raise SystemExit(f"anchor {anchor!r}: {len(hits)} definitions of {first!r} in the tree; "
                         "update tools/mutate.py")
    rel, a, b = hits[0]
    text = open(os.path.join(tree, rel), encoding="utf-8").read()
    starts = [0] + [m.end() for m in re.finditer("\n", text)]
    lo, hi = starts[a - 1], starts[b] if b < len(starts) else len(text)
    for name in inner:                 # a GLSL function inside a shader source
        m = re.compile(_GLSL_DEF.format(re.escape(name)), re.M).search(text, lo, hi)
        if m is None:
            raise SystemExit(f"anchor {anchor!r}: no GLSL function {name!r}; update tools/mutate.py")
        end = re.compile(r"^}", re.M).search(text, m.end(), hi)
        lo, hi = m.start(), end.end() if end else hi
    return rel, lo, hi


def apply(tree: str, mutation: Mutation):
    for anchor, old, new in mutation.edits:
        rel, lo, hi = locate(tree, anchor)
        path = os.path.join(tree, rel)
        with open(path, encoding="utf-8") as f:
            text = f.read()
        count = text.count(old, lo, hi)
        if count != 1:
            raise SystemExit(f"mutation '{mutation.name}': expected the text once in {anchor} "
                             f"({rel}), found it {count} times; update tools/mutate.py\n  {old!r}")
        at = text.index(old, lo, hi)
        with open(path, "w", encoding="utf-8") as f:
            f.write(text[:at] + new + text[at + len(old):])


def run_tests(tree: str, args: List[str]):
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *args]
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, env=env, timeout=900)
    lines = [l for l in proc.stdout.splitlines() if l.startswith("FAILED") or l.startswith("ERROR")]
    summary = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else ""
    return proc.returncode, time.perf_counter() - t0, lines, summary


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="*", help="run only the mutations with these names")
    ap.add_argument("--keep", action="store_true", help="keep the temporary copies")
    args = ap.parse_args(argv)
    chosen = [m for m in MUTATIONS if not args.only or m.name in args.only]
    if not chosen:
        raise SystemExit(f"no mutation named {args.only}; known: {[m.name for m in MUTATIONS]}")
    files = source_files()
    results = []
    for m in chosen:
        tree = tempfile.mkdtemp(prefix="glossy_planes_mutant_")
        try:
            copy_tree(tree, files)
            apply(tree, m)
            rc, seconds, failed, summary = run_tests(tree, m.tests)
        finally:
            if not args.keep:
                shutil.rmtree(tree, ignore_errors=True)
        # pytest: 0 all passed (the mutant survived), 1 tests failed (caught); anything
        # else (collection error, no tests) is a broken run and counts as not caught
        caught = rc == 1
        by = failed[0].split(" - ")[0].replace("FAILED ", "") if failed else summary
        results.append((m, caught, rc, seconds, by))
        print(f"{'caught  ' if caught else 'SURVIVED'} {m.name:38s} {seconds:5.1f} s  "
              f"{by if caught else f'(pytest exit {rc}: {summary})'}", flush=True)
    survived = [m.name for m, caught, *_ in results if not caught]
    print(f"\n{len(results) - len(survived)} of {len(results)} mutations caught"
          + (f"; survived: {', '.join(survived)}" if survived else ""))
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
