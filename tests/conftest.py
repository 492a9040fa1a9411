"""Shared fixtures. Pure-maths tests import `core` and `groundtruth` from the checkout; the
Blender tests load the checkout as the add-on package inside this process's bpy (the zip
install path has its own test, in a fresh process)."""
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tools"))
from groundtruth.render_groundtruth_template import setup_llvm_path  # noqa: E402

setup_llvm_path()          # the newest LLVM found, as the add-on does for Mitsuba


@pytest.fixture(scope="session")
def addon():
    import addon_loader
    return addon_loader.load()


@pytest.fixture
def bpy_empty(addon):
    """An empty scene with the add-on registered."""
    import bpy
    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy


@pytest.fixture
def demo(bpy_empty):
    """The built-in demo scene at a test-friendly size."""
    from glossy_planes.operators.demo_scene import build_demo_scene
    return build_demo_scene((160, 160))
