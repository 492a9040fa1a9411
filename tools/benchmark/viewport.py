"""The viewport worker: draft and final frames after an orbit and a moved target."""
from __future__ import annotations

import math

from .common import _record, image_size, say, timed

def worker_viewport(spec, result):
    """Viewport frames (operators/viewport.py) at each quality: a full frame from scratch, a
    frame after the camera orbits by VIEWPORT_ORBIT_DEG (within the R̄ tolerance: the
    sample textures are kept), and one after a target moves (its own textures redrawn)."""
    import bpy
    import mathutils
    import bench_scenes
    from glossy_planes.core.viewport import DRAFT, FINAL
    from glossy_planes.gpu_passes import renderer
    from glossy_planes.operators import pipeline, viewport
    w, h = image_size(spec["res"])
    scene = bench_scenes.build(spec["scene"], (w, h))
    pipeline.ensure_gpu_context(scene)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    cam = scene.camera
    proj = cam.calc_matrix_camera(depsgraph, x=w, y=h)
    targets = [ob for ob in scene.objects if ob.glossy_planes.role == "TARGET" and ob.visible_get()]
    pivot = sum((ob.matrix_world.translation for ob in targets), mathutils.Vector()) / len(targets)

    def view(deg):
        turn = (mathutils.Matrix.Translation(pivot) @ mathutils.Matrix.Rotation(math.radians(deg), 4, "Z")
                @ mathutils.Matrix.Translation(-pivot))
        return (turn @ cam.matrix_world).inverted()

    for quality in (DRAFT, FINAL):
        def full():
            renderer.free_caches(keep_allocations=True)
            return viewport.render_view(depsgraph, view(0.0), proj, w, h, quality)

        session = viewport.ViewportSession()
        session.render(depsgraph, view(0.0), proj, w, h, quality)
        turns = iter(range(10 ** 6))

        def camera_move():
            # back and forth around the primed view, always within the tolerance
            side = 1.0 if next(turns) % 2 == 0 else -1.0
            return session.render(depsgraph, view(side * VIEWPORT_ORBIT_DEG), proj, w, h, quality)

        def target_move():
            # always a new place, so no cached set holds it
            targets[0].location.x += VIEWPORT_TARGET_STEP
            bpy.context.view_layer.update()
            session.scene_changed()
            return session.render(depsgraph, view(0.0), proj, w, h, quality)

        for case, fn in (("full frame", full), ("camera move", camera_move),
                         ("target move", target_move)):
            frame, sec, times, tw = timed(fn)
            st = frame.stats
            _record(result, quality=quality, case=case, seconds=sec, times=times, warmup_seconds=tw,
                    textures_reused=bool(st["sample_textures_reused"]),
                    textures_drawn=st["sample_textures_drawn"], plans_kept=frame.reuse.kept,
                    passes=st["passes"])
            say(f"viewport {spec['scene']} {quality} {case}: {sec:.3f} s "
                f"(drawn {st['sample_textures_drawn']})")
        session.free()


# The viewport bench's camera orbit (about the targets' centre) and target step (metres).
VIEWPORT_ORBIT_DEG = 1.0
VIEWPORT_TARGET_STEP = 0.02
