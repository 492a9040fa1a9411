"""The add-on as users run it: the linux-x64 zip built with Blender's extension CLI, installed
through bpy into a temporary user folder, in a venv that holds only a Blender release's bpy
wheel (what a stock Blender's Python has), its operators run there (fresh process each).

`make test` runs this for bpy 5.0.1; `make test-matrix` sets GLOSSY_PLANES_BPY to every
release in tools/stock_blender.py (4.5 LTS, 5.0, 5.2 LTS, 5.3).
"""
import json
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tools"))
import package  # noqa: E402
import stock_blender  # noqa: E402

BPY_VERSIONS = os.environ.get("GLOSSY_PLANES_BPY", stock_blender.DEFAULT_BPY).split()
DEMO_SIZE = (96, 96)           # install_and_run.py renders the demo at this size


@pytest.fixture(scope="session")
def linux_zip(tmp_path_factory):
    return package.build(str(tmp_path_factory.mktemp("dist")), ["linux-x64"], progress=lambda m: None)[0]


@pytest.fixture(scope="session")
def checkout_render(addon):
    """The same demo render from the checkout, in this process's bpy 5.0.1."""
    import bpy
    from blender_helpers import render
    from glossy_planes.operators.demo_scene import build_demo_scene
    bpy.ops.wm.read_homefile(use_empty=True)
    build_demo_scene(DEMO_SIZE)
    return render()[0]


def run_installed(bpy_version, zip_path, out, *flags):
    """install_and_run.py in the stock venv of `bpy_version`; its RESULT dict."""
    python = stock_blender.venv_python(bpy_version)
    env = {k: v for k, v in os.environ.items() if k not in ("DRJIT_LIBLLVM_PATH", "PYTHONPATH")}
    env["BLENDER_USER_RESOURCES"] = str(out / "user")
    proc = subprocess.run([python, os.path.join(ROOT, "tests", "install_and_run.py"), zip_path, str(out),
                           *flags], capture_output=True, text=True, env=env, timeout=900, cwd=str(out))
    line = next((l for l in proc.stdout.splitlines() if l.startswith("RESULT ")), None)
    assert proc.returncode == 0 and line, proc.stdout[-3000:] + proc.stderr[-3000:]
    res = json.loads(line[len("RESULT "):])
    assert res["install_dir"].startswith(str(out / "user"))       # the temporary user folder
    assert res["mitsuba_from"] and res["mitsuba_from"].startswith(str(out / "user")), res["mitsuba_from"]
    return res


def test_zip_layout(linux_zip):
    assert os.path.basename(linux_zip) == f"glossy_planes-{package.version()}-linux_x64.zip"
    # the name scripts install from is this (linux) machine's zip
    generic = os.path.join(os.path.dirname(linux_zip), f"glossy_planes-{package.version()}.zip")
    assert os.path.samefile(generic, linux_zip) or open(generic, "rb").read() == open(linux_zip, "rb").read()
    names = zipfile.ZipFile(linux_zip).namelist()
    assert "blender_manifest.toml" in names and "gpu_passes/renderer.py" in names
    assert not [n for n in names if n.startswith(("tests/", "tools/", ".ci/", ".venv/", ".cache/"))
                or n in ("Makefile", "wheels.lock.json")]
    wheels = sorted(n[len("wheels/"):] for n in names if n.startswith("wheels/"))
    expected = sorted(w.file for w in package.wheels_for(["linux-x64"]))
    assert wheels == expected                      # every locked linux wheel, nothing else
    tags = {package.parse_wheel_name(w)[2] for w in wheels}
    assert {"cp311", "cp313"} <= tags              # Blender 4.5/5.0 and 5.1+
    assert not [w for w in wheels if "win_amd64" in w or "macosx" in w]
    manifest = zipfile.ZipFile(linux_zip).read("blender_manifest.toml").decode()
    assert 'platforms = ["linux-x64"]' in manifest


def test_lock_matches_manifest():
    locked = {w.file for w in package.read_lock()}
    assert set(package.manifest_wheel_files()) == locked
    platforms = {w.platform for w in package.read_lock()} - {"any"}
    assert platforms == set(package.PLATFORM_TAGS)
    for plat in package.PLATFORM_TAGS:           # each zip has both Pythons' binary wheels
        for dist in ("mitsuba", "drjit", "flip-evaluator", "matplotlib", "pillow"):
            pys = {w.python for w in package.read_lock() if w.name == dist and w.platform == plat}
            assert pys == set(package.PYTHONS), (plat, dist, pys)
    assert not [w for w in package.read_lock() if w.name in package.STOCK_DISTRIBUTIONS]


@pytest.mark.parametrize("bpy_version", BPY_VERSIONS)
def test_installed_zip_runs_every_operator(bpy_version, linux_zip, checkout_render, tmp_path):
    res = run_installed(bpy_version, linux_zip, tmp_path)
    assert res["bpy"].startswith(bpy_version.rsplit(".", 1)[0]), res["bpy"]
    assert res["enabled"] == ["bl_ext.user_default.glossy_planes"]
    assert res["render_png"] == ["FINISHED"] and res["render_exr"] == ["FINISHED"], res
    assert (tmp_path / "op.png").stat().st_size > 0 and (tmp_path / "op.exr").stat().st_size > 0
    assert res["engine_png"] and res["export"] == ["FINISHED"]
    assert all(not t["skipped"] for t in res["stats"]["targets"])
    assert (tmp_path / "mitsuba" / "scene.xml").exists()
    failed = [k for k, ok in res["checks"].items() if not ok]
    assert not failed, (failed, res["edge_widths"], res.get("packed"))
    assert len(res["checks"]) == 12        # with the lit render's two and the packed slabs
    # The comparison with the Mitsuba and FLIP wheels that the zip brought.
    assert res["compare"] == ["FINISHED"], res["compare"]
    report = json.loads((tmp_path / "compare" / "report.json").read_text())
    assert {r["method"] for r in report["runs"]} >= {"glossy_planes", "mitsuba"}
    assert report["meta"]["mitsuba_variant"] == res["mitsuba_variant"] == "llvm_ad_rgb"
    for name in ("report.md", "error_vs_time.csv", "error_vs_time.png", "side_by_side.png"):
        assert (tmp_path / "compare" / name).stat().st_size > 0, name
    # Same image as the checkout renders here: a gpu-module change in another Blender
    # release cannot alter our images unnoticed.
    img = np.load(tmp_path / "op.npy")
    assert img.shape == checkout_render.shape
    diff = float(np.abs(img[..., :3] - checkout_render[..., :3]).mean())
    assert diff < 1e-3, diff


def test_broken_mitsuba_leaves_the_renderer_working(linux_zip, tmp_path):
    res = run_installed(stock_blender.DEFAULT_BPY, linux_zip, tmp_path, "--broken-mitsuba")
    assert res["render_png"] == ["FINISHED"] and res["render_exr"] == ["FINISHED"]
    assert res["export"] == ["FINISHED"]
    msg = res["compare"]
    assert msg.startswith("error:") and msg.count("comparison cannot run") == 1, msg
    assert "Mitsuba is not importable" in msg and "simulated broken wheel" in msg, msg
    assert not (tmp_path / "compare" / "report.json").exists()     # refused before any work
