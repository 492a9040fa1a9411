"""One worker process per method: its dispatch and its result file."""
from __future__ import annotations

import json

from . import common
from .common import peak_rss_mb
from .cycles import worker_cycles
from .eevee import worker_eevee
from .mitsuba import worker_mitsuba
from .ours import worker_ours, worker_scaling
from .viewport import worker_viewport

WORKERS = {"ours": worker_ours, "mitsuba": worker_mitsuba, "cycles": worker_cycles,
           "eevee": worker_eevee, "scaling": worker_scaling, "viewport": worker_viewport}


def worker_main(spec_path):
    with open(spec_path) as f:
        spec = json.load(f)
    common.SLOW = float(spec.get("slow", common.SLOW))
    import addon_loader
    addon_loader.load()
    import bpy
    result = {"kind": spec["kind"], "runs": [], "blender": bpy.app.version_string}
    try:
        WORKERS[spec["kind"]](spec, result)
        result["ok"] = True
    finally:
        # GPU objects left in module caches at interpreter exit crash the process (SIGSEGV)
        try:
            from glossy_planes.gpu_passes import renderer, shaders
            renderer.free_caches()
            shaders.free_all()
        except Exception as exc:  # noqa: BLE001
            result["free_caches_error"] = repr(exc)
        result["final_peak_rss_mb"] = round(peak_rss_mb(), 1)
        with open(spec["result"], "w") as f:
            json.dump(result, f, indent=1)
    return 0


# =========================================================================== parent side
