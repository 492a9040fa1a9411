"""Run in a fresh Python with bpy (see test_extension_install.py): install the built zip into
the user folder named by BLENDER_USER_RESOURCES, enable it, run its operators, print JSON."""
import json
import os
import sys

import bpy

zip_path, out_dir = sys.argv[1], sys.argv[2]
result = {}
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
import addon_utils  # noqa: E402
result["enabled"] = [m.__name__ for m in addon_utils.modules() if addon_utils.check(m.__name__)[1]
                     and "glossy_planes" in m.__name__]
result["install_dir"] = os.path.dirname(sys.modules["bl_ext.user_default.glossy_planes"].__file__)
bpy.ops.wm.read_homefile(use_empty=True)
from bl_ext.user_default.glossy_planes.operators.demo_scene import build_demo_scene  # noqa: E402
scene = build_demo_scene((96, 96))
result["render"] = list(bpy.ops.glossy_planes.render(filepath=os.path.join(out_dir, "op.png")))
result["stats"] = json.loads(scene.glossy_planes.last_stats_json)
scene.render.engine = "GLOSSY_PLANES"
scene.render.image_settings.file_format = "PNG"
scene.render.filepath = os.path.join(out_dir, "engine.png")
bpy.ops.render.render(write_still=True)
result["engine_png"] = os.path.exists(os.path.join(out_dir, "engine.png"))
result["export"] = list(bpy.ops.glossy_planes.export_mitsuba(directory=os.path.join(out_dir, "mitsuba")))

# Issue 2's checks, on the installed add-on: reflections where geometry puts them, sharper
# with a higher shine, no pass for an unseen target, a finite image.
import numpy as np  # noqa: E402
from bl_ext.user_default.glossy_planes.core.camera import project_to_pixel  # noqa: E402
from bl_ext.user_default.glossy_planes.operators.scene_reader import read_camera  # noqa: E402

bpy.data.objects["BlueBox"].location.x = 2.2
bpy.ops.mesh.primitive_cube_add(size=0.5, location=(0.0, 1.0, -3.0))
bpy.context.active_object.name = "Buried"
bpy.context.active_object.glossy_planes.role = "TARGET"


def pixels():
    img = bpy.data.images["Glossy Planes"]
    w, h = img.size
    px = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(px)
    return px.reshape(h, w, 4)[::-1]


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
result["checks"] = checks
result["edge_widths"] = widths
print("RESULT " + json.dumps(result))
