"""Load the repository root as the add-on package `glossy_planes` inside a bpy process, for
tools and tests that run from a checkout (the zip install path is tested separately)."""
import importlib.util
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = "glossy_planes"


def load(register=True):
    import bpy  # noqa: F401  (bpy first: the add-on imports it)
    if PACKAGE in sys.modules:
        mod = sys.modules[PACKAGE]
    else:
        spec = importlib.util.spec_from_file_location(
            PACKAGE, os.path.join(ROOT, "__init__.py"), submodule_search_locations=[ROOT])
        mod = importlib.util.module_from_spec(spec)
        sys.modules[PACKAGE] = mod
        spec.loader.exec_module(mod)
    if register and not hasattr(bpy.types.Scene, "glossy_planes"):
        mod.register()
    return mod
