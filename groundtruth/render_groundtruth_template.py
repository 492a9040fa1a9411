#!/usr/bin/env python3
"""Glossy Planes ground truth: render the Mitsuba 3 scene exported beside this file.

    python render_groundtruth.py --spp 256 --seed 0 --out groundtruth.exr [--variant llvm_ad_rgb]

Needs `pip install mitsuba==3.9.1` (the llvm variants also need LLVM >= 16, e.g.
`apt-get install libllvm19`; DRJIT_LIBLLVM_PATH is set to
/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 when unset and that file exists). Falls back to
the (slow) scalar_rgb variant when the requested variant cannot start.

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
DEFAULT_LLVM = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"


def setup_llvm_path() -> None:
    if not os.environ.get("DRJIT_LIBLLVM_PATH") and os.path.exists(DEFAULT_LLVM):
        os.environ["DRJIT_LIBLLVM_PATH"] = DEFAULT_LLVM


def choose_variant(variant: str = "llvm_ad_rgb", log=None):
    """Set `variant` (checking that its JIT backend really runs), else fall back to
    scalar_rgb. Returns (mitsuba module, variant name actually set)."""
    setup_llvm_path()
    import mitsuba as mi
    tried = []
    for v in ([variant, "scalar_rgb"] if variant != "scalar_rgb" else ["scalar_rgb"]):
        try:
            mi.set_variant(v)
            if not v.startswith("scalar"):
                import drjit as dr
                x = mi.Float([1.0, 2.0]) * 2.0
                dr.eval(x)
                if abs(float(x[1]) - 4.0) > 1e-6:
                    raise RuntimeError("JIT self-test failed")
            if tried and log:
                log("variant %s unavailable (%s); using %s (slow with Python plugins). "
                    "For speed: apt-get install libllvm19 and set DRJIT_LIBLLVM_PATH."
                    % (variant, tried[-1], v))
            return mi, v
        except Exception as e:  # noqa: BLE001 - any failure means: try the next one
            tried.append("%s: %s" % (type(e).__name__, e))
    raise RuntimeError("no usable Mitsuba variant: " + "; ".join(tried))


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
    ap.add_argument("--variant", default="llvm_ad_rgb")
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
