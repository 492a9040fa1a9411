"""Glossy Planes benchmark (`make bench`): our presets against Mitsuba, Cycles and EEVEE on
the scenes of tools/bench_scenes.py, three of them again at 1080p against Mitsuba, the
viewport's frames, and the scaling of the default preset. The command line; the work is in tools/benchmark/ (one module per method, the runner
and the report).

    .venv/bin/python tools/bench.py --out bench_out [--quick] [--scenes demo,sphere,floor_low,room,room_mesh]
                                    [--skip-cycles] [--skip-eevee] [--skip-scaling] [--skip-large]
                                    [--skip-viewport] [--viewport-only]

Every method runs in its own worker process (this script with --worker), so that its peak
memory (getrusage maxrss of that worker, bpy and the scene included) is its own; the parent
scores all images against the Mitsuba reference and writes:

    OUT/<scene>/report.{json,md}, error_vs_time.{csv,png}, side_by_side.png, images/
    OUT/bench.json, OUT/bench.md, OUT/scaling.png
    OUT/cache/   Mitsuba references, keyed by the exported scene's hash (reused by reruns)

Timing: warm wall clock. One untimed run first, then 3 timed runs and their median, or a
single timed run where a run takes more than SLOW seconds; each run records how many.
"""
from __future__ import annotations

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from benchmark.common import CONFIGS  # noqa: E402
from benchmark.objects import object_count_bench  # noqa: E402
from benchmark.runner import Bench  # noqa: E402
from benchmark.workers import worker_main  # noqa: E402


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        return worker_main(argv[1])
    import bench_scenes  # noqa: F401  (fails early if bpy is missing)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="bench_out")
    ap.add_argument("--docs", default="", help="also write bench.md here (make bench: docs/benchmarks.md)")
    ap.add_argument("--quick", action="store_true", help="tiny resolution, fewest settings (~1 min)")
    ap.add_argument("--config", choices=sorted(CONFIGS), default=None,
                    help="full (make bench), quick (= --quick) or gpu (tools/gpu_bench.sh: 1080p)")
    ap.add_argument("--res", default="", help="override the config's image size: N or WxH")
    ap.add_argument("--scenes", default=",".join(bench_scenes.SCENES),
                    help="comma-separated subset of " + ",".join(bench_scenes.SCENES))
    ap.add_argument("--skip-cycles", action="store_true")
    ap.add_argument("--skip-eevee", action="store_true")
    ap.add_argument("--skip-scaling", action="store_true")
    ap.add_argument("--skip-large", action="store_true",
                    help="leave out the scenes' second run at the config's large size (1080p)")
    ap.add_argument("--objects", default="",
                    help="only the object-count bench: a floor with these object counts, e.g. 1,4,16,64,256")
    ap.add_argument("--objects-res", type=int, default=256)
    ap.add_argument("--objects-spp", type=int, default=256)
    ap.add_argument("--skip-viewport", action="store_true")
    ap.add_argument("--viewport-only", action="store_true",
                    help="only the viewport frames (no references, other renderers or scaling)")
    args = ap.parse_args(argv)
    args.config = args.config or ("quick" if args.quick else "full")
    if args.res:
        try:
            args.res = [int(v) for v in args.res.lower().split("x")] * (1 if "x" in args.res.lower() else 2)
            assert len(args.res) == 2 and min(args.res) > 0
        except (ValueError, AssertionError):
            ap.error(f"--res {args.res!r}: give N or WxH, e.g. 512 or 1920x1080")
    if args.objects:
        return object_count_bench([int(c) for c in args.objects.split(",")], args.objects_res,
                                  args.objects_spp, os.path.abspath(args.out))
    for s in args.scenes.split(","):
        if s.strip() and s.strip() not in bench_scenes.SCENES:
            ap.error(f"unknown scene {s!r}; choose from {', '.join(bench_scenes.SCENES)}")
    import addon_loader
    addon_loader.load(register=False)
    return Bench(args).run()


if __name__ == "__main__":
    sys.exit(main())

