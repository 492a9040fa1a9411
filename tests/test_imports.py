"""Every module the add-on imports is stock Blender's, the standard library's, or shipped in
the zip as a wheel; wheel-only modules are imported lazily, so a missing one disables only
its feature (core/dependencies.py names them before the work starts)."""
import ast
import os
import sys
import zipfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tools"))
import package  # noqa: E402

#: What a stock Blender's Python has besides the standard library (measured with the bpy
#: wheels 4.5.17 to 5.3.1: bpy's own modules, numpy, requests, zstandard).
STOCK_BLENDER = {"bpy", "bpy_extras", "bpy_types", "gpu", "gpu_extras", "mathutils", "bmesh",
                 "bl_math", "blf", "addon_utils", "aud", "idprop", "imbuf", "freestyle",
                 "bl_operators", "numpy", "requests", "zstandard"}
#: Run only by Mitsuba's side (loaded by the ground-truth script or reference.py after
#: Mitsuba imported), so they may import it at module level.
MITSUBA_SIDE = {"groundtruth/phong_plugin.py"}
# What blender_manifest.toml leaves out of the zip, and generated output.
NOT_SHIPPED = ("tests/", "tools/", "docs/", ".venv/", ".cache/", "wheels/", "build/", "dist/", ".git/",
               "demo_out/", "bench_out/", "out/", ".pytest_cache/")


def addon_sources():
    for dirpath, dirs, files in os.walk(ROOT):
        rel = os.path.relpath(dirpath, ROOT).replace(os.sep, "/")
        rel = "" if rel == "." else rel + "/"
        if rel.startswith(NOT_SHIPPED):
            dirs[:] = []
            continue
        for f in files:
            if f.endswith(".py"):
                yield rel + f


def imports(path):
    """(top-level module name, imported at module level?) for each absolute import."""
    tree = ast.parse(open(os.path.join(ROOT, path), encoding="utf-8").read(), path)
    top_level = {id(n) for n in tree.body}
    for stmt in tree.body:                       # `if`/`try` at module level run at import too
        if isinstance(stmt, (ast.If, ast.Try)):
            top_level |= {id(n) for n in ast.walk(stmt)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name.split(".")[0], id(node) in top_level
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split(".")[0], id(node) in top_level


@pytest.fixture(scope="module")
def bundled():
    """Top-level modules of the linux-x64 wheels in the lock (downloaded if missing)."""
    wheels = package.wheels_for(["linux-x64"])
    package.fetch(wheels, progress=lambda m: None)
    names = set()
    for w in wheels:
        for n in zipfile.ZipFile(w.path).namelist():
            head = n.split("/")[0]
            if head.endswith((".dist-info", ".data")) or head.endswith(".libs"):
                continue
            names.add(head[:-3] if head.endswith(".py") else head.split(".")[0])
    return names


def test_sources_found():
    files = set(addon_sources())
    assert {"__init__.py", "gpu_passes/renderer.py", "groundtruth/reference.py"} <= files
    assert not [f for f in files if f.startswith(NOT_SHIPPED)]


def test_every_import_is_stock_or_bundled(bundled):
    assert {"mitsuba", "drjit", "flip_evaluator", "matplotlib", "PIL"} <= bundled
    stdlib = set(sys.stdlib_module_names)
    # the add-on's own packages, imported absolutely where a module also runs from the
    # repository root (tests, tools)
    own = {f.split("/")[0] for f in addon_sources() if "/" in f}
    bad = [(f, m) for f in addon_sources() for m, _ in imports(f)
           if m not in stdlib | STOCK_BLENDER | bundled | own | {"__future__"}]
    assert not bad, f"imports neither stock nor bundled: {bad}"


def test_bundled_modules_are_imported_lazily(bundled):
    eager = [(f, m) for f in addon_sources() if f not in MITSUBA_SIDE
             for m, at_top in imports(f) if at_top and m in bundled and m not in STOCK_BLENDER]
    assert not eager, f"wheel-only modules imported when the add-on loads: {eager}"


def test_audit_sees_a_bad_import(tmp_path, monkeypatch):
    """Negative control: the audit flags an import that is neither stock nor bundled."""
    src = tmp_path / "bad.py"
    src.write_text("import scipy\n\ndef f():\n    import PIL\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", str(tmp_path))
    found = list(imports("bad.py"))
    assert ("scipy", True) in found and ("PIL", False) in found
