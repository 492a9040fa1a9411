"""Run in a fresh Python that has only a Blender release's bpy wheel (see
test_extension_install.py): install the built zip into the user folder named by
BLENDER_USER_RESOURCES, enable it, run its operators as a user would, print one JSON line.

    python install_and_run.py ZIP OUT_DIR [--broken-mitsuba]

--broken-mitsuba replaces the installed Mitsuba wheel's __init__ with one that raises, as a
damaged install would, then checks that rendering still works and compare says why not.
"""
import json
import os
import sys

import bpy

zip_path, out_dir = sys.argv[1], sys.argv[2]
broken_mitsuba = "--broken-mitsuba" in sys.argv
result = {"bpy": bpy.app.version_string, "python": "%d.%d" % sys.version_info[:2]}


def op(fn, **kw):
    """An operator's result set, or its error text (background mode raises on ERROR)."""
    try:
        return sorted(fn(**kw))
    except RuntimeError as exc:
        return "error: " + str(exc)


bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
import addon_utils  # noqa: E402

result["enabled"] = [m.__name__ for m in addon_utils.modules() if addon_utils.check(m.__name__)[1]
                     and "glossy_planes" in m.__name__]
result["install_dir"] = os.path.dirname(sys.modules["bl_ext.user_default.glossy_planes"].__file__)
import importlib.util  # noqa: E402

spec = importlib.util.find_spec("mitsuba")          # finds, does not import
result["mitsuba_from"] = os.path.dirname(spec.origin) if spec else None
if broken_mitsuba and spec:
    with open(spec.origin, "w") as f:
        f.write("raise ImportError('simulated broken wheel')\n")

bpy.ops.wm.read_homefile(use_empty=True)
from bl_ext.user_default.glossy_planes.operators.demo_scene import build_demo_scene  # noqa: E402

scene = build_demo_scene((96, 96))
result["render_png"] = op(bpy.ops.glossy_planes.render, filepath=os.path.join(out_dir, "op.png"))
result["render_exr"] = op(bpy.ops.glossy_planes.render, filepath=os.path.join(out_dir, "op.exr"))
result["stats"] = json.loads(scene.glossy_planes.last_stats_json)

import numpy as np  # noqa: E402


def pixels():
    img = bpy.data.images["Glossy Planes"]
    w, h = img.size
    px = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(px)
    return px.reshape(h, w, 4)[::-1]


np.save(os.path.join(out_dir, "op.npy"), pixels())
result["export"] = op(bpy.ops.glossy_planes.export_mitsuba, directory=os.path.join(out_dir, "mitsuba"))

if broken_mitsuba:
    result["compare"] = op(bpy.ops.glossy_planes.compare, directory=os.path.join(out_dir, "compare"),
                           reference_spp=4, max_spp=1, repeats=1)
    print("RESULT " + json.dumps(result))
    sys.exit(0)

scene.render.engine = "GLOSSY_PLANES"
scene.render.image_settings.file_format = "PNG"
scene.render.filepath = os.path.join(out_dir, "engine.png")
bpy.ops.render.render(write_still=True)
result["engine_png"] = os.path.exists(os.path.join(out_dir, "engine.png"))

# Issue 2's checks, on the installed add-on: reflections where geometry puts them, sharper
# with a higher shine, no pass for an unseen target, a finite image.
from bl_ext.user_default.glossy_planes.core.camera import project_to_pixel  # noqa: E402
from bl_ext.user_default.glossy_planes.operators.scene_reader import read_camera  # noqa: E402

bpy.data.objects["BlueBox"].location.x = 2.2
bpy.ops.mesh.primitive_cube_add(size=0.5, location=(0.0, 1.0, -3.0))
bpy.context.active_object.name = "Buried"
bpy.context.active_object.glossy_planes.role = "TARGET"


def mirror_px(ob):
    p = np.array(ob.location, float)
    p[2] = -p[2]
    return project_to_pixel(p[None], read_camera(scene))[0]


checks = {}
widths = {}
for shine in (30.0, 3000.0):
    bpy.data.objects["Floor"].glossy_planes.shine = shine
    bpy.ops.glossy_planes.render()
    rgba = pixels()
    stats = json.loads(scene.glossy_planes.last_stats_json)
    checks[f"finite_{int(shine)}"] = bool(np.all(np.isfinite(rgba))) and "nonfinite_pixels_zeroed" not in stats["passes"]
    for name, ch in (("RedBox", 0), ("BlueBox", 2)):
        x, y = mirror_px(bpy.data.objects[name])
        px = rgba[int(y), int(x), :3]
        checks[f"{name}_colour_{int(shine)}"] = bool(px[ch] > 0.5 and px[ch] > 2.5 * np.delete(px, ch).max())
    x, y = mirror_px(bpy.data.objects["RedBox"])
    row = rgba[int(y), : int(x), 0]
    n = (row - row.min()) / max(row.max() - row.min(), 1e-6)
    widths[shine] = int(np.count_nonzero((n > 0.1) & (n < 0.9)))
    buried = next(t for t in stats["targets"] if t["name"] == "Buried")
    checks[f"buried_skipped_{int(shine)}"] = bool(buried["skipped"] and "planes" not in buried)
checks["sharper"] = widths[3000.0] < widths[30.0]
# Slabs of several sizes packed several to a layer (on 4.5 through the scratch texture read
# back per layer, compat.LayeredTarget) render as with one slab a layer.
from bl_ext.user_default.glossy_planes.core import planning  # noqa: E402
from bl_ext.user_default.glossy_planes.gpu_passes import renderer  # noqa: E402
from bl_ext.user_default.glossy_planes.operators.scene_builders import target_box  # noqa: E402

target_box("Wall", (0.0, 3.5, 0.3), (6.0, 0.2, 0.6), (0.2, 0.8, 0.3))
renderer.free_caches()
bpy.ops.glossy_planes.render()
packed, packed_stats = pixels(), json.loads(scene.glossy_planes.last_stats_json)
packing = planning.slab_packing
planning.slab_packing = lambda res, use_mipmaps: planning.pack_slabs(res, tiled=False)
renderer.free_caches()      # a cached set is packed as its key says: draw this one afresh
bpy.ops.glossy_planes.render()
planning.slab_packing = packing
result["packed"] = (packed_stats["sample_texture_array_layers"], packed_stats["sample_texture_layers"],
                    float(np.abs(packed - pixels()).max()))
checks["packed_slabs_match"] = result["packed"][0] < result["packed"][1] and result["packed"][2] < 1e-4
bpy.data.objects.remove(bpy.data.objects["Wall"])
# A sun: the lit model's shaders, shadow maps and Principled floor on this release (the
# demo is set to the paper's Unlit; Automatic takes the sun).
scene.glossy_planes.lighting = "AUTO"
sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
scene.collection.objects.link(sun)
sun.data.energy = 2.0
sun.rotation_euler = (0.9, 0.3, 0.4)
bpy.ops.glossy_planes.render()
lit = pixels()
lit_stats = json.loads(scene.glossy_planes.last_stats_json)
checks["lit_finite"] = bool(np.all(np.isfinite(lit))) and "nonfinite_pixels_zeroed" not in lit_stats["passes"]
checks["lit_by_the_sun"] = bool((lit_stats.get("lighting") or {}).get("lights") == ["Sun"]
                                and float(np.abs(lit - rgba).max()) > 0.05)
result["checks"] = checks
result["edge_widths"] = widths

# The comparison at a small size, with the Mitsuba and FLIP that the zip brought.
bpy.ops.wm.read_homefile(use_empty=True)
build_demo_scene((40, 40))
result["compare"] = op(bpy.ops.glossy_planes.compare, directory=os.path.join(out_dir, "compare"),
                       reference_spp=8, max_spp=2, repeats=1)
from bl_ext.user_default.glossy_planes.groundtruth import reference  # noqa: E402

status = reference.last_status()
result["mitsuba_variant"] = status.variant if status else None
print("RESULT " + json.dumps(result))
