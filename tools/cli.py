"""Glossy Planes from the command line (plain Python with the bpy wheel, or
`blender -b --python tools/cli.py -- ARGS`).

  python tools/cli.py render  --demo | --blend FILE.blend  --out image.png|.exr [--preset NAME]
  python tools/cli.py export  --demo | --blend FILE.blend  --out DIR
  python tools/cli.py compare --demo | --blend FILE.blend  --out DIR [--reference-spp N] [--max-spp N]
  python tools/cli.py demo    --out DIR [--lit] (render + comparison of the built-in demo scene)
"""
import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


class CliError(Exception):
    """A message for the user; main() prints it and exits with status 1."""


def progress_line(text, fraction):
    sys.stderr.write(f"\r[{fraction * 100:5.1f}%] {text[:70]:<70}")
    sys.stderr.flush()
    if fraction >= 1.0:
        sys.stderr.write("\n")


def open_scene(args):
    import bpy
    if getattr(args, "blend", None):
        path = os.path.abspath(args.blend)
        if not os.path.isfile(path):
            raise CliError(f"no such .blend file: {path}")
        try:
            bpy.ops.wm.open_mainfile(filepath=path)
        except RuntimeError as exc:
            raise CliError(f"cannot open {path}: {exc}") from exc
    else:
        bpy.ops.wm.read_homefile(use_empty=True)
        from glossy_planes.operators.demo_scene import build_demo_scene
        build_demo_scene((args.resolution, args.resolution), shine=args.shine, lit=args.lit)
    return bpy.context.scene


def apply_preset(scene, name):
    """Write a preset into the scene's settings (ψ in pixels becomes radians for this camera)."""
    from glossy_planes.core import presets
    from glossy_planes.operators.scene_reader import read_camera
    d_pix, psi_px, rays, planes, mode, per_vertex, ss = presets.PRESETS[name]
    s = scene.glossy_planes
    s.d_pix, s.max_rays, s.max_planes, s.mode, s.per_vertex = d_pix, rays, planes, mode, per_vertex
    s.supersample = ss
    if psi_px == 1.0:
        s.psi = 0.0
        return
    from glossy_planes.operators.scene_reader import SceneError
    try:
        cam = read_camera(scene)
    except SceneError as exc:
        raise CliError(str(exc)) from exc
    s.psi = psi_px * cam.pixel_angle


def cmd_render(args):
    import bpy
    scene = open_scene(args)
    apply_preset(scene, args.preset)
    t0 = time.perf_counter()
    progress_line(f"rendering {args.out}", 0.0)
    try:
        result = bpy.ops.glossy_planes.render(filepath=os.path.abspath(args.out))
    except RuntimeError as exc:          # the operator's ERROR report
        print(f"\nerror: {exc}", file=sys.stderr)
        return 1
    progress_line(f"rendered {args.out}", 1.0)
    stats = json.loads(scene.glossy_planes.last_stats_json)
    from glossy_planes.core.stats import summary_lines
    for line in summary_lines(stats):
        print("  " + line)
    print(f"{result} {args.out} in {time.perf_counter() - t0:.2f} s")
    return 0 if result == {"FINISHED"} else 1


def cmd_export(args):
    import bpy
    open_scene(args)
    progress_line(f"exporting to {args.out}", 0.0)
    try:
        result = bpy.ops.glossy_planes.export_mitsuba(directory=os.path.abspath(args.out))
    except RuntimeError as exc:
        print(f"\nerror: {exc}", file=sys.stderr)
        return 1
    progress_line(f"exported to {args.out}", 1.0)
    return 0 if result == {"FINISHED"} else 1


def cmd_compare(args):
    import bpy
    scene = open_scene(args)
    from glossy_planes.operators import compare_run, pipeline
    sweep = [s for s in compare_run.DEFAULT_SPP_SWEEP if s <= args.max_spp]
    try:
        paths = compare_run.compare(scene, bpy.context.evaluated_depsgraph_get(), args.out,
                                    reference_spp=args.reference_spp, spp_sweep=sweep,
                                    repeats=args.repeats, progress=progress_line)
    except pipeline.RenderFailed as exc:
        print(f"\nerror: {exc}", file=sys.stderr)
        return 1
    progress_line("done", 1.0)
    with open(paths["json"], encoding="utf-8") as f:
        report = json.load(f)
    for r in report["runs"]:
        print(f"  {r['method']:<14} {r['setting']:<18} {r['seconds']:8.3f} s  FLIP {r['flip']:.4f}"
              f"  relMSE {r['relmse']:.5f}")
    print("report:", paths["md"])
    return 0


def cmd_demo(args):
    os.makedirs(args.out, exist_ok=True)
    args.blend = None
    ns = argparse.Namespace(**vars(args))
    ns.out = os.path.join(args.out, "demo_glossy_planes.png")
    ns.preset = "default"
    if cmd_render(ns):
        return 1
    ns.out = args.out
    return cmd_compare(ns)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if "--" in argv:
        argv = argv[argv.index("--") + 1:]
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)

    def scene_args(p, with_blend=True):
        if with_blend:
            g = p.add_mutually_exclusive_group(required=True)
            g.add_argument("--blend", help="a .blend file to open")
            g.add_argument("--demo", action="store_true", help="build the built-in demo scene")
        p.add_argument("--resolution", type=int, default=512, help="demo scene resolution")
        p.add_argument("--shine", type=float, default=200.0, help="demo floor's Phong exponent")
        p.add_argument("--lit", action="store_true",
                       help="the demo lit by a sun and a sky, its floor part diffuse")
        p.add_argument("--out", required=True)

    import addon_loader
    addon_loader.load()
    from glossy_planes.core import presets
    p = sub.add_parser("render")
    scene_args(p)
    p.add_argument("--preset", default="default", choices=presets.names())
    p.set_defaults(fn=cmd_render)
    p = sub.add_parser("export")
    scene_args(p)
    p.set_defaults(fn=cmd_export)
    for name, fn in (("compare", cmd_compare), ("demo", cmd_demo)):
        p = sub.add_parser(name)
        scene_args(p, with_blend=name == "compare")
        p.add_argument("--reference-spp", type=int, default=1024)
        p.add_argument("--max-spp", type=int, default=256)
        p.add_argument("--repeats", type=int, default=3)
        p.set_defaults(fn=fn)
    args = ap.parse_args(argv)
    try:
        return args.fn(args)
    except CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
