"""In-process Mitsuba reference renders for the comparison tool.

    status = mitsuba_status()              # .ok, .message, .variant, .cost
    img = render_reference(directory, spp=256, seed=0)     # (H, W, 3) float32, row 0 = top
    key = scene_hash(directory)                            # cache key for high-spp references

`directory` is what mitsuba_scene.export_scene wrote. The loaded scene is cached per
(directory, variant) and reloaded only when its files change, so a sweep over spp times warm
renders (the first call pays for loading and JIT compilation; call warm_up() to pay it
before timing). Mitsuba is imported lazily: this module imports without it.
"""
from __future__ import annotations

import hashlib
import os
import threading
import warnings
from dataclasses import dataclass
from typing import Callable, Dict, Optional, Tuple

import numpy as np

from . import render_groundtruth_template as _rt

MITSUBA_VERSION = "3.9.1"
#: What to do when Mitsuba is missing: it ships inside the extension's zip as wheels.
INSTALL_HINT = ("install the Glossy Planes zip for this platform (it carries Mitsuba %s as a "
                "wheel); outside Blender: pip install mitsuba==%s" % (MITSUBA_VERSION, MITSUBA_VERSION))

_lock = threading.RLock()
_cache: Dict[Tuple[str, str], Tuple[tuple, object]] = {}
_variant_used: Dict[str, str] = {}
_auto: Dict[str, str] = {}            # the fastest working variant, found once per process
_last: Dict[str, "MitsubaStatus"] = {}   # the last mitsuba_status(), for the panel


@dataclass(frozen=True)
class MitsubaStatus:
    """Whether reference renders can run here, with which variant, and what it costs."""
    ok: bool
    message: str
    variant: Optional[str] = None
    version: Optional[str] = None
    llvm: str = ""

    @property
    def cost(self) -> str:
        return _rt.VARIANT_COST.get(self.variant or "", "")


def configure(llvm_path: str = "") -> str:
    """Use `llvm_path` (an add-on preference; '' = auto-detect) for Dr.Jit's LLVM. Only
    effective before Mitsuba's first import in this process. Returns the path in force."""
    return _rt.setup_llvm_path(llvm_path or None)


def _import_mitsuba():
    _rt.setup_llvm_path()
    import mitsuba  # noqa: F401
    return mitsuba


def auto_variant() -> str:
    """The fastest variant that works here (cuda_ad_rgb, llvm_ad_rgb, scalar_rgb), cached."""
    with _lock:
        if "variant" not in _auto:
            _, _auto["variant"] = _rt.choose_variant(None)
        return _auto["variant"]


def last_status() -> Optional[MitsubaStatus]:
    """The last mitsuba_status() of this process (None before any); imports nothing."""
    return _last.get("status")


def mitsuba_status() -> MitsubaStatus:
    """Import Mitsuba and find its fastest working variant; never raises."""
    _last["status"] = status = _mitsuba_status()
    return status


def _mitsuba_status() -> MitsubaStatus:
    try:
        mi = _import_mitsuba()
    except Exception as e:  # noqa: BLE001 - a missing or broken wheel alike
        return MitsubaStatus(False, "Mitsuba is not importable (%s: %s): %s"
                             % (type(e).__name__, e, INSTALL_HINT))
    version = getattr(mi, "__version__", "?")
    note = "" if version == MITSUBA_VERSION else " (Glossy Planes is tested with %s)" % MITSUBA_VERSION
    try:
        variant = auto_variant()
    except Exception as e:  # noqa: BLE001
        return MitsubaStatus(False, "mitsuba %s: no usable variant (%s)" % (version, e), None, version)
    llvm = os.environ.get("DRJIT_LIBLLVM_PATH", "")
    where = " (LLVM %s)" % (llvm or "found by Dr.Jit") if variant.startswith("llvm") else ""
    return MitsubaStatus(True, "mitsuba %s, variant %s%s: %s%s" % (
        version, variant, where, _rt.VARIANT_COST.get(variant, ""), note), variant, version, llvm)


def _scene_files(directory: str):
    files = [os.path.join(directory, "scene.xml")]
    for sub in ("meshes", "textures"):
        d = os.path.join(directory, sub)
        if os.path.isdir(d):
            files += [os.path.join(d, f) for f in sorted(os.listdir(d))
                      if not f.startswith(".") and os.path.isfile(os.path.join(d, f))]
    return files


def scene_hash(directory) -> str:
    """sha256 over scene.xml, meshes/* and textures/* (names and bytes)."""
    directory = os.path.abspath(os.fspath(directory))
    h = hashlib.sha256()
    for path in _scene_files(directory):
        rel = os.path.relpath(path, directory).replace(os.sep, "/")
        h.update(rel.encode("utf-8") + b"\0")
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        h.update(b"\0")
    return h.hexdigest()


def _signature(directory: str) -> tuple:
    sig = []
    for path in _scene_files(directory) + [os.path.join(directory, "phong_plugin.py")]:
        try:
            st = os.stat(path)
            sig.append((path, st.st_mtime_ns, st.st_size))
        except OSError:
            sig.append((path, None, None))
    return tuple(sig)


def load_scene(directory, variant: Optional[str] = None):
    """(mitsuba module, loaded scene, variant used), cached while the files are unchanged.
    variant None: the fastest that works here (auto_variant)."""
    directory = os.path.abspath(os.fspath(directory))
    if not os.path.isfile(os.path.join(directory, "scene.xml")):
        raise FileNotFoundError("no scene.xml in %r (export the scene first)" % directory)
    with _lock:
        mi, used = _rt.choose_variant(variant or auto_variant(),
                                      log=lambda m: warnings.warn(m, RuntimeWarning))
        key = (directory, used)
        sig = _signature(directory)
        hit = _cache.get(key)
        if hit is not None and hit[0] == sig:
            return mi, hit[1], used
        _rt.register_plugin(directory)
        scene = mi.load_file(os.path.join(directory, "scene.xml"))
        _cache[key] = (sig, scene)
        _variant_used[directory] = used
        return mi, scene, used


def render_reference(directory, spp: int, seed: int = 0, variant: Optional[str] = None,
                     progress: Optional[Callable[[int, int, float], None]] = None,
                     chunk: int = 256) -> np.ndarray:
    """Render the exported scene at `spp` samples per pixel: (H, W, 3) float32 linear,
    row 0 = top. progress(done_spp, total_spp, seconds) after every chunk."""
    with _lock:
        mi, scene, _ = load_scene(directory, variant)
        return _rt.render_chunks(mi, scene, spp, seed, chunk, progress)


def warm_up(directory, variant: Optional[str] = None, spp: int = 1) -> None:
    """Load the scene and compile the render kernels, so later timings are warm."""
    render_reference(directory, spp, seed=0, variant=variant)


def variant_used(directory) -> Optional[str]:
    """The variant the last load of `directory` ended up with (None before any)."""
    return _variant_used.get(os.path.abspath(os.fspath(directory)))


def clear_cache() -> None:
    with _lock:
        _cache.clear()
