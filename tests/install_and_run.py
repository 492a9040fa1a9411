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
print("RESULT " + json.dumps(result))
