"""The add-on as Blender loads it: build the zip with Blender's extension CLI, install it into a
temporary user folder through bpy, enable it, run its operators (fresh process)."""
import json
import os
import subprocess
import sys
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_zip_builds_installs_and_renders(tmp_path):
    sys.path.insert(0, os.path.join(ROOT, "tools"))
    import package
    zip_path = package.build(str(tmp_path / "dist"))
    assert os.path.basename(zip_path) == f"glossy_planes-{package.version()}.zip"
    names = zipfile.ZipFile(zip_path).namelist()
    assert "blender_manifest.toml" in names and "gpu_passes/renderer.py" in names
    assert not [n for n in names if n.startswith(("tests/", "tools/", ".ci/", ".venv/")) or n == "Makefile"]
    user = tmp_path / "user"
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(user))
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "tests", "install_and_run.py"), zip_path,
                           str(tmp_path)], capture_output=True, text=True, env=env, timeout=600)
    line = next((l for l in proc.stdout.splitlines() if l.startswith("RESULT ")), None)
    assert proc.returncode == 0 and line, proc.stdout[-3000:] + proc.stderr[-3000:]
    res = json.loads(line[len("RESULT "):])
    assert res["enabled"] == ["bl_ext.user_default.glossy_planes"]
    assert res["install_dir"].startswith(str(user))          # the temporary user folder
    assert res["render"] == ["FINISHED"] and res["engine_png"] and res["export"] == ["FINISHED"]
    assert all(not t["skipped"] for t in res["stats"]["targets"])
    assert (tmp_path / "op.png").stat().st_size > 0
    assert (tmp_path / "mitsuba" / "scene.xml").exists()
    # issue 2's geometric checks, run by the installed add-on itself
    failed = [k for k, ok in res["checks"].items() if not ok]
    assert not failed, (failed, res["edge_widths"])
    assert len(res["checks"]) == 9
