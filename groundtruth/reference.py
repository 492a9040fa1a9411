"""In-process Mitsuba reference renders for the comparison tool.

    ok, message = mitsuba_status()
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
from typing import Callable, Dict, Optional, Tuple

import numpy as np

from . import render_groundtruth_template as _rt

MITSUBA_VERSION = "3.9.1"
INSTALL_HINT = ("pip install mitsuba==%s (and for the fast llvm_ad_rgb variant: "
                "apt-get install libllvm19, DRJIT_LIBLLVM_PATH=%s)"
                % (MITSUBA_VERSION, _rt.DEFAULT_LLVM))

_lock = threading.RLock()
_cache: Dict[Tuple[str, str], Tuple[tuple, object]] = {}
_variant_used: Dict[str, str] = {}


def _import_mitsuba():
    _rt.setup_llvm_path()
    import mitsuba  # noqa: F401
    return mitsuba


def mitsuba_status() -> Tuple[bool, str]:
    """(ok, message): whether reference renders can run here, and what to install if not.
    ok is True with scalar_rgb only (slow); the message then says how to get llvm_ad_rgb."""
    try:
        mi = _import_mitsuba()
    except Exception as e:  # noqa: BLE001
        return False, "Mitsuba is not importable (%s: %s): %s" % (type(e).__name__, e,
                                                                  INSTALL_HINT)
    version = getattr(mi, "__version__", "?")
    note = "" if version == MITSUBA_VERSION else \
        " (tested with %s: pip install mitsuba==%s)" % (MITSUBA_VERSION, MITSUBA_VERSION)
    if "llvm_ad_rgb" not in mi.variants():
        return True, "mitsuba %s without llvm_ad_rgb; scalar_rgb is slow%s" % (version, note)
    previous = mi.variant()
    try:
        with _lock:
            _, v = _rt.choose_variant("llvm_ad_rgb")
    except Exception as e:  # noqa: BLE001
        return False, "mitsuba %s: no usable variant (%s): %s" % (version, e, INSTALL_HINT)
    finally:
        if previous is not None and previous != mi.variant():
            try:
                mi.set_variant(previous)
            except Exception:  # noqa: BLE001
                pass
    if v != "llvm_ad_rgb":
        return True, ("mitsuba %s: llvm_ad_rgb cannot start, using scalar_rgb (slow): "
                      "apt-get install libllvm19 and set DRJIT_LIBLLVM_PATH=%s%s"
                      % (version, _rt.DEFAULT_LLVM, note))
    return True, "mitsuba %s, variant llvm_ad_rgb (LLVM %s)%s" % (
        version, os.environ.get("DRJIT_LIBLLVM_PATH", "from the system"), note)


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


def load_scene(directory, variant: str = "llvm_ad_rgb"):
    """(mitsuba module, loaded scene, variant used), cached while the files are unchanged."""
    directory = os.path.abspath(os.fspath(directory))
    if not os.path.isfile(os.path.join(directory, "scene.xml")):
        raise FileNotFoundError("no scene.xml in %r (export the scene first)" % directory)
    with _lock:
        mi, used = _rt.choose_variant(variant, log=lambda m: warnings.warn(m, RuntimeWarning))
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


def render_reference(directory, spp: int, seed: int = 0, variant: str = "llvm_ad_rgb",
                     progress: Optional[Callable[[int, int, float], None]] = None,
                     chunk: int = 256) -> np.ndarray:
    """Render the exported scene at `spp` samples per pixel: (H, W, 3) float32 linear,
    row 0 = top. progress(done_spp, total_spp, seconds) after every chunk."""
    with _lock:
        mi, scene, _ = load_scene(directory, variant)
        return _rt.render_chunks(mi, scene, spp, seed, chunk, progress)


def warm_up(directory, variant: str = "llvm_ad_rgb", spp: int = 1) -> None:
    """Load the scene and compile the render kernels, so later timings are warm."""
    render_reference(directory, spp, seed=0, variant=variant)


def variant_used(directory) -> Optional[str]:
    """The variant the last load of `directory` ended up with (None before any)."""
    return _variant_used.get(os.path.abspath(os.fspath(directory)))


def clear_cache() -> None:
    with _lock:
        _cache.clear()
