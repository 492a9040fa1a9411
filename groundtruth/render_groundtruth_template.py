#!/usr/bin/env python3
"""Glossy Planes ground truth: render the Mitsuba 3 scene exported beside this file.

    python render_groundtruth.py --spp 256 --seed 0 --out groundtruth.exr [--variant llvm_ad_rgb]

Needs a Python with mitsuba 3.9.1 (Blender with the Glossy Planes extension enabled has it,
or `pip install mitsuba==3.9.1`). By default it picks the fastest variant that works here:
cuda_ad_rgb on an NVIDIA GPU, llvm_ad_rgb where an LLVM >= 16 loads (found in the usual
places, or named by DRJIT_LIBLLVM_PATH), scalar_rgb otherwise.

Registers the glossy_planes_phong BSDF from phong_plugin.py (next to this script), loads
scene.xml, renders in chunks of --chunk samples per pixel (a progress line per chunk on
stderr, "spp 64/256 ...") and writes a linear EXR (any extension Mitsuba's Bitmap writes:
.exr, .pfm, .hdr). The image is written top row first, as every image viewer expects.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))

#: Where LLVM shared libraries live on the usual systems (the one place for these paths).
#: Dr.Jit's llvm variants need LLVM 16 or newer; the newest found wins.
LLVM_GLOBS = (
    "/usr/lib/x86_64-linux-gnu/libLLVM*.so*", "/usr/lib/aarch64-linux-gnu/libLLVM*.so*",
    "/usr/lib/llvm-*/lib/libLLVM*.so*", "/usr/lib64/libLLVM*.so*", "/usr/lib/libLLVM*.so*",
    "/opt/homebrew/opt/llvm/lib/libLLVM.dylib", "/usr/local/opt/llvm/lib/libLLVM.dylib",
    "C:/Program Files/LLVM/bin/LLVM-C.dll",
)
LLVM_MIN_MAJOR = 16
#: Fastest first: a CUDA GPU, then the CPU JIT (needs LLVM), then plain C++ (no JIT).
VARIANTS_BY_SPEED = ("cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb")
#: What each variant costs, for the report and the panel. The scalar factor was measured on
#: this project's demo at 96x96 and 16 spp (2 CPU cores): see the README.
VARIANT_COST = {
    "cuda_ad_rgb": "GPU (CUDA JIT): the fastest",
    "llvm_ad_rgb": "CPU JIT (LLVM): the baseline of the README's timings",
    "scalar_rgb": "CPU without JIT: about 160x slower than llvm_ad_rgb (the demo, 2 CPU cores)",
}


def _llvm_major(path: str) -> int:
    import re
    m = re.search(r"LLVM[-.]?(\d+)", os.path.basename(path)) or re.search(r"llvm-(\d+)", path)
    return int(m.group(1)) if m else LLVM_MIN_MAJOR      # an unversioned name: let Dr.Jit judge


def find_libllvm():
    """The newest LLVM shared library (>= LLVM_MIN_MAJOR) found in LLVM_GLOBS, or None."""
    import glob
    found = [p for g in LLVM_GLOBS for p in glob.glob(g) if os.path.isfile(p)]
    found = [p for p in found if _llvm_major(p) >= LLVM_MIN_MAJOR]
    return max(found, key=_llvm_major) if found else None


def setup_llvm_path(path=None) -> str:
    """Point Dr.Jit at an LLVM before Mitsuba is imported: `path` when given (an add-on
    preference), else DRJIT_LIBLLVM_PATH when set, else the newest library found. Returns
    the path in force ('' when Dr.Jit is left to search by itself)."""
    if path:
        os.environ["DRJIT_LIBLLVM_PATH"] = path
    elif not os.environ.get("DRJIT_LIBLLVM_PATH"):
        found = find_libllvm()
        if found:
            os.environ["DRJIT_LIBLLVM_PATH"] = found
    return os.environ.get("DRJIT_LIBLLVM_PATH", "")


def _backend_present(variant: str) -> None:
    import drjit as dr
    backend = dr.JitBackend.CUDA if variant.startswith("cuda") else dr.JitBackend.LLVM
    if not dr.has_backend(backend):
        raise RuntimeError("the %s backend is not available" % backend.name)


def _jit_works(mi) -> None:
    """Raise unless the variant's JIT really runs (set_variant alone succeeds without it)."""
    import drjit as dr
    x = mi.Float([1.0, 2.0]) * 2.0
    dr.eval(x)
    if abs(float(x[1]) - 4.0) > 1e-6:
        raise RuntimeError("JIT self-test failed")


def choose_variant(variant=None, log=None):
    """Set `variant` (None: the fastest of VARIANTS_BY_SPEED that works here), checking that
    its JIT backend really runs, else fall back to the next. Returns (mitsuba module, variant)."""
    setup_llvm_path()
    import mitsuba as mi
    order = list(VARIANTS_BY_SPEED) if variant is None else [variant, "scalar_rgb"]
    order = [v for i, v in enumerate(order) if v in mi.variants() and v not in order[:i]]
    tried = []
    for v in order:
        try:
            if not v.startswith("scalar"):
                _backend_present(v)           # before set_variant: no module load for nothing
            mi.set_variant(v)
            if not v.startswith("scalar"):
                _jit_works(mi)
            if tried and log and (variant is not None or v == "scalar_rgb"):
                log("variant %s unavailable (%s); using %s (%s). For the CPU JIT, install "
                    "LLVM >= %d (Debian: apt-get install libllvm19) or set its path."
                    % (order[0], tried[-1], v, VARIANT_COST.get(v, ""), LLVM_MIN_MAJOR))
            return mi, v
        except Exception as e:  # noqa: BLE001 - any failure means: try the next one
            tried.append("%s: %s" % (type(e).__name__, e))
    raise RuntimeError("no usable Mitsuba variant: " + "; ".join(tried or ["none built in"]))


def register_plugin(directory: str = HERE):
    """Import phong_plugin.py from `directory` and register glossy_planes_phong."""
    import importlib.util
    path = os.path.join(directory, "phong_plugin.py")
    spec = importlib.util.spec_from_file_location("glossy_planes_phong_plugin", path)
    if spec is None or spec.loader is None:
        raise FileNotFoundError("phong_plugin.py not found beside %s" % directory)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.register()
    return module


def render_chunks(mi, scene, spp: int, seed: int = 0, chunk: int = 64, progress=None,
                  max_samples_per_pass: int = 1 << 24):
    """Average of ceil(spp / chunk) renders with distinct seeds, weighted by their spp.
    A chunk is also capped so that width * height * chunk <= max_samples_per_pass (the JIT
    variants hold one pass in memory). Returns an (H, W, 3) float32 numpy array, row 0 = top.
    progress(done, total, seconds) after each chunk."""
    import numpy as np
    spp = max(int(spp), 1)
    w, h = scene.sensors()[0].film().crop_size()
    chunk = max(1, min(int(chunk), int(max_samples_per_pass) // max(int(w) * int(h), 1)))
    acc = None
    done = 0
    index = 0
    t0 = time.perf_counter()
    while done < spp:
        n = min(chunk, spp - done)
        s = (int(seed) * 65537 + index) & 0xFFFFFFFF
        img = np.array(mi.render(scene, spp=n, seed=s), dtype=np.float64)
        img = img[..., :3]
        acc = img * n if acc is None else acc + img * n
        done += n
        index += 1
        if progress is not None:
            progress(done, spp, time.perf_counter() - t0)
    return (acc / spp).astype(np.float32)


def write_image(mi, path: str, image) -> None:
    import numpy as np
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    bmp = mi.Bitmap(np.ascontiguousarray(image, dtype=np.float32),
                    pixel_format=mi.Bitmap.PixelFormat.RGB)
    bmp.write(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spp", type=int, default=256, help="samples per pixel (default 256)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="groundtruth.exr", help="output image (.exr)")
    ap.add_argument("--variant", default=None, help="default: the fastest that works here")
    ap.add_argument("--chunk", type=int, default=64, help="samples per pixel per pass")
    ap.add_argument("--scene", default=os.path.join(HERE, "scene.xml"))
    args = ap.parse_args(argv)

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    try:
        mi, variant = choose_variant(args.variant, log=log)
    except ImportError as exc:
        log("error: Mitsuba is not importable here (%s): pip install mitsuba==3.9.1, "
            "or run this script with the Python that has it (e.g. the project's .venv/bin/python)" % exc)
        return 2
    register_plugin(HERE)
    scene = mi.load_file(args.scene)
    t_load = time.perf_counter() - t0
    log("loaded %s with %s in %.2f s" % (args.scene, variant, t_load))

    def progress(done, total, seconds):
        log("spp %d/%d  %.2f s" % (done, total, seconds))

    image = render_chunks(mi, scene, args.spp, args.seed, args.chunk, progress)
    write_image(mi, args.out, image)
    log("wrote %s (%dx%d, %d spp, %s, %.2f s total)"
        % (args.out, image.shape[1], image.shape[0], args.spp, variant,
           time.perf_counter() - t0))
    return 0


if __name__ == "__main__":
    sys.exit(main())
