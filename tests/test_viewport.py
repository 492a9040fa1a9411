"""The viewport without a window: frames from view and projection matrices agree with F12,
a moved target redraws only its own sample textures, a camera move keeps them while R̄ and
the rays from the slabs' eye turn less than the tolerance, the draft is refined once the view
rests, failures are a message tried once, and many redraws leak no GPU object."""
import math

import numpy as np
import pytest

from blender_helpers import masked_error, render, render_masked

W, H = 160, 120


def test_camera_from_view_inverts_the_camera_matrices():
    from core import camera as cm
    from core.scene_arrays import CameraArrays
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    cam = CameraArrays(eye=np.array([3.0, -2.0, 1.5]), rotation=q, fov_y=0.8, width=200, height=120,
                       clip_start=0.1, clip_end=50.0, frustum_offset=(0.2, -0.1))
    view = cm.view_matrix(cam, np.zeros(3))
    view[:3, :3] *= 2.0          # a scaled camera object: its rotation alone is kept
    view[:3, 3] *= 2.0
    got = cm.camera_from_view(view, cm.projection_matrix(cam), 200, 120)
    assert np.allclose(got.eye, cam.eye) and np.allclose(got.rotation, cam.rotation)
    assert math.isclose(got.fov_y, cam.fov_y) and got.frustum_offset == pytest.approx((0.2, -0.1))
    assert got.clip_start == pytest.approx(0.1) and got.clip_end == pytest.approx(50.0)
    # the offset moves the image: the eye's forward axis projects off the centre
    px = cm.project_to_pixel(cam.eye + 10 * cam.forward, cam)[0]
    assert px == pytest.approx((100 - 0.2 * 100, 60 - 0.1 * 60))   # ndc = -offset
    # an orthographic view, shifted the same way: the image height, the offset and the clip
    # range come back; the forward axis projects off the centre at any depth
    flat = CameraArrays(eye=cam.eye, rotation=q, fov_y=0.0, width=200, height=120, clip_start=0.1,
                        clip_end=50.0, frustum_offset=(0.2, -0.1), ortho_height=3.5)
    got = cm.camera_from_view(view, cm.projection_matrix(flat), 200, 120)
    assert got.orthographic and got.ortho_height == pytest.approx(3.5)
    assert np.allclose(got.eye, cam.eye) and np.allclose(got.rotation, cam.rotation)
    assert got.frustum_offset == pytest.approx((0.2, -0.1))
    assert got.clip_start == pytest.approx(0.1) and got.clip_end == pytest.approx(50.0)
    for depth in (1.0, 30.0):
        px = cm.project_to_pixel(cam.eye + depth * cam.forward, flat)[0]
        assert px == pytest.approx((100 - 0.2 * 100, 60 - 0.1 * 60))
    oblique = cm.projection_matrix(cam)
    oblique[3, 3] = 0.5          # neither projection
    with pytest.raises(cm.UnsupportedView, match="neither perspective nor orthographic"):
        cm.camera_from_view(view, oblique, 200, 120)


def test_a_part_whose_neighbours_changed_is_planned_again():
    """core.viewport.keep_target_plans keeps a target's plan only where its meshes are the
    same, a part's neighbours (drawn at its border) included: a new sibling part beside it
    (the mesh edited) must reach its slabs, and so must a changed one."""
    from core.planning import Plan, Settings, TargetPlan
    from core.viewport import keep_target_plans

    def plan(neighbours):
        t = TargetPlan("Wall/part 1", skipped=False, members=["Wall/part 1"], neighbours=neighbours,
                       direction=np.array([0.0, 1.0, 0.0]))
        return Plan([t], [], Settings(), 0.01)

    old = plan(["Wall/part 2"])
    reuse = keep_target_plans(plan(["Wall/part 2"]), old, lambda name: True)
    assert reuse.kept == ["Wall/part 1"]
    new = plan(["Wall/part 2", "Wall/part 3"])
    reuse = keep_target_plans(new, old, lambda name: True)
    assert reuse.replanned == ["Wall/part 1"] and new.targets[0].neighbours == ["Wall/part 2", "Wall/part 3"]
    reuse = keep_target_plans(plan(["Wall/part 2"]), old, lambda name: name != "Wall/part 2")
    assert reuse.replanned == ["Wall/part 1"]


def test_a_target_drawn_from_a_moved_eye_is_planned_again():
    """core.viewport.keep_target_plans: slabs drawn in perspective from E' show what the old
    E's rays meet, so a plan is kept only while E', seen from the target, turned less than
    the tolerance, as R̄ must; a plan along R̄ never serves one drawn from an eye."""
    from core.planning import Plan, Settings, TargetPlan
    from core.viewport import R_BAR_TOLERANCE, keep_target_plans, plan_turn

    def plan(degrees, along=False, distance=10.0):
        a = math.radians(degrees)
        eye = None if along else distance * np.array([math.sin(a), 0.0, -math.cos(a)])
        t = TargetPlan("Box", skipped=False, members=["Box"], direction=np.array([0.0, 0.0, 1.0]),
                       center=np.zeros(3), radius=1.0, eye=eye)
        return Plan([t], [], Settings(), 0.01)

    old = plan(0.0)
    turn = math.degrees(R_BAR_TOLERANCE)
    assert plan_turn(plan(0.5 * turn).targets[0], old.targets[0]) == pytest.approx(math.radians(0.5 * turn))
    assert keep_target_plans(plan(0.5 * turn), old, lambda name: True).kept == ["Box"]
    assert keep_target_plans(plan(1.5 * turn), old, lambda name: True).replanned == ["Box"]
    assert keep_target_plans(plan(0.0, along=True), old, lambda name: True).replanned == ["Box"]
    assert keep_target_plans(plan(0.0, along=True), plan(0.0, along=True), lambda name: True).kept == ["Box"]
    # E' straight towards the target: a ray to its edge turns by radius × |1/8 - 1/10|
    # (1.4°, kept), from 10 to 6 by 3.8° (drawn anew), though seen from the middle E' is still
    assert plan_turn(plan(0.0, distance=8.0).targets[0], old.targets[0]) == pytest.approx(0.025)
    assert keep_target_plans(plan(0.0, distance=8.0), old, lambda name: True).kept == ["Box"]
    assert keep_target_plans(plan(0.0, distance=6.0), old, lambda name: True).replanned == ["Box"]


def test_view_keeps_plan_closed_form():
    """core.viewport.view_keeps_plan: a draft's plan holds while the view turns less than the
    tolerance and the eye moves less than sin(tolerance) of what lies between it and the
    nearest traced mirror point; any other lens or image size plans again."""
    from dataclasses import replace
    from core.scene_arrays import CameraArrays
    from core.viewport import R_BAR_TOLERANCE as tol, view_keeps_plan
    cam = CameraArrays(eye=np.array([0.0, -4.0, 2.0]), rotation=np.eye(3), fov_y=0.8, width=200,
                       height=120)
    nearest = 3.0
    assert view_keeps_plan(cam, cam, nearest)
    for f, keeps in ((0.9, True), (1.1, False)):
        # the eye moved by δ with δ = f sin(tol) (nearest - δ)
        d = f * math.sin(tol) * nearest / (1 + f * math.sin(tol))
        assert view_keeps_plan(cam, replace(cam, eye=cam.eye + [d, 0, 0]), nearest) is keeps
        c, s_ = math.cos(f * tol), math.sin(f * tol)
        turned = cam.rotation @ np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1.0]])
        assert view_keeps_plan(cam, replace(cam, rotation=turned), nearest) is keeps
        flat = replace(cam, ortho_height=5.0)
        slid = replace(flat, eye=flat.eye + [0, 0, f * tol * 5.0])
        assert view_keeps_plan(flat, slid, 1e-9) is keeps      # parallel rays: no distance bound
    for other in (dict(width=201), dict(fov_y=0.81), dict(frustum_offset=(0.01, 0.0)),
                  dict(ortho_height=5.0), dict(pixel_aspect=1.1)):
        assert not view_keeps_plan(cam, replace(cam, **other), nearest), other


def _matrices(scene, bpy, w=W, h=H):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    cam = scene.camera
    return depsgraph, cam.matrix_world.inverted(), cam.calc_matrix_camera(depsgraph, x=w, y=h)


def _orbit(scene, degrees):
    """The scene camera's view matrix after orbiting it about the demo's centre."""
    import mathutils
    pivot = mathutils.Vector((0.45, 0.9, 0.35))
    turn = (mathutils.Matrix.Translation(pivot) @ mathutils.Matrix.Rotation(math.radians(degrees), 4, "Z")
            @ mathutils.Matrix.Translation(-pivot))
    return (turn @ scene.camera.matrix_world).inverted()


@pytest.mark.parametrize("kind", ["PERSP", "ORTHO"])
def test_viewport_frame_agrees_with_f12(demo, tmp_path, kind):
    """The camera view (the viewport through Blender's own calc_matrix_camera, perspective or
    orthographic with a lens shift) renders what F12 renders from the scene camera."""
    import bpy
    from glossy_planes.operators import pipeline, viewport
    if kind == "ORTHO":
        demo.camera.data.type = "ORTHO"
        demo.camera.data.ortho_scale = 3.0
        demo.camera.data.shift_x, demo.camera.data.shift_y = 0.05, -0.08
    demo.render.resolution_x, demo.render.resolution_y = W, H
    demo.render.engine = "GLOSSY_PLANES"
    demo.render.image_settings.file_format = "OPEN_EXR"
    demo.render.filepath = str(tmp_path / "f12_")
    bpy.ops.render.render(write_still=True)
    f12 = pipeline.read_image(str(next(tmp_path.glob("*.exr"))))
    frame = viewport.render_view(*_matrices(demo, bpy), W, H)
    assert frame.quality == "final" and frame.rgba.shape == (H, W, 4)
    d = np.abs(frame.rgba[..., :3] - f12)
    # the same camera through its matrices: only float rounding and the EXR's half floats
    # differ, and where rounding decides a rasterisation tie at a silhouette, one of a pixel's
    # ten antialiasing samples (at most 1/10 of the edge's contrast)
    off = d.max(axis=2) > 2e-3
    assert d.mean() < 1e-4 and off.mean() < 1e-3 and d.max() < 0.12, (d.mean(), off.mean(), d.max())
    draft = viewport.render_view(*_matrices(demo, bpy), W, H, quality="draft")
    assert draft.quality == "draft" and draft.stats["viewport"]["quality"] == "draft"
    # one pixel per DRAFT_PIXEL_SIZE² of the view, near the mean of what it covers
    from glossy_planes.core.viewport import DRAFT_PIXEL_SIZE as k
    assert draft.rgba.shape == (-(-H // k), -(-W // k), 4)
    coarse = f12[:H - H % k, :W - W % k].reshape(H // k, k, W // k, k, 3).mean(axis=(1, 3))
    near = np.abs(draft.rgba[:H // k, :W // k, :3] - coarse)
    assert near.mean() > 10 * d.mean()                              # the draft is another preset
    assert near.mean() < 0.05, near.mean()                          # of the same picture


def test_region_aspect_and_size(demo):
    """A region wider than the camera's frame: the projection Blender builds for it."""
    import bpy
    from glossy_planes.operators import viewport
    depsgraph, view, _ = _matrices(demo, bpy)
    proj = demo.camera.calc_matrix_camera(depsgraph, x=200, y=90)
    frame = viewport.render_view(depsgraph, view, proj, 200, 90, quality="final")
    assert frame.rgba.shape == (90, 200, 4) and np.all(np.isfinite(frame.rgba))
    draft = viewport.render_view(depsgraph, view, proj, 201, 90, quality="draft")
    assert draft.rgba.shape == (45, 101, 4) and np.all(np.isfinite(draft.rgba))
    assert all(not t["skipped"] for t in frame.stats["targets"])


def test_target_move_redraws_only_its_own_textures(demo):
    import bpy
    from glossy_planes.gpu_passes import renderer
    from glossy_planes.operators import viewport
    demo.objects["Floor"].glossy_planes.shine = 5000.0
    session = viewport.ViewportSession()
    try:
        first = session.render(*_matrices(demo, bpy), W, H)
        assert sorted(first.stats["sample_textures_drawn"]) == ["BlueBox", "RedBox"]
        demo.objects["RedBox"].location.x += 0.3
        bpy.context.view_layer.update()
        session.scene_changed()
        moved = session.render(*_matrices(demo, bpy), W, H)
        assert moved.stats["sample_textures_drawn"] == ["RedBox"]
        assert "RedBox" in moved.reuse.replanned and moved.reuse.kept == ["BlueBox"]
        renderer.free_caches()
        fresh = viewport.render_view(*_matrices(demo, bpy), W, H)
    finally:
        session.free()
    assert sorted(fresh.stats["sample_textures_drawn"]) == ["BlueBox", "RedBox"]
    # BlueBox's copied layers are its drawn ones, texel for texel
    assert np.abs(moved.rgba - fresh.rgba).max() < 1e-5
    assert np.abs(moved.rgba - first.rgba).max() > 0.1          # the move shows


def test_camera_move_reuses_within_tolerance(demo):
    import bpy
    from glossy_planes.core.viewport import R_BAR_TOLERANCE
    from glossy_planes.gpu_passes import renderer
    from glossy_planes.operators import viewport
    demo.render.resolution_x, demo.render.resolution_y = W, H
    _, mask = render_masked()
    no_reflection, _ = render_masked(no_reflection=True)
    depsgraph, view0, proj = _matrices(demo, bpy)
    session = viewport.ViewportSession()
    try:
        session.render(depsgraph, view0, proj, W, H)
        near = session.render(depsgraph, _orbit(demo, 2.5), proj, W, H)
        far = session.render(depsgraph, _orbit(demo, 12.0), proj, W, H)
    finally:
        session.free()
    assert sorted(near.reuse.kept) == ["BlueBox", "RedBox"]
    assert max(near.reuse.angles.values()) < R_BAR_TOLERANCE
    assert near.stats["sample_textures_reused"] and near.stats["sample_textures_drawn"] == []
    assert sorted(far.reuse.replanned) == ["BlueBox", "RedBox"]
    assert min(far.reuse.angles.values()) > R_BAR_TOLERANCE
    renderer.free_caches()
    fresh = viewport.render_view(depsgraph, _orbit(demo, 2.5), proj, W, H)
    err = masked_error(near.rgba[..., :3], fresh.rgba[..., :3], mask)
    yardstick = masked_error(fresh.rgba[..., :3], no_reflection, mask)
    # measured 4.4e-4 against 0.049, the rays turned 2.72° (core/viewport.py has the sweep)
    print(f"R̄ or the slabs' rays turned {math.degrees(max(near.reuse.angles.values())):.2f}°: reuse error {err:.2e}, "
          f"no reflection {yardstick:.3f}")
    assert err < yardstick / 40, (err, yardstick)


def _draft_yardstick(demo):
    """(reflector mask, no-reflection render) at the draft's frame size, as F12 renders it."""
    from glossy_planes.core.viewport import DRAFT, frame_size
    demo.render.resolution_x, demo.render.resolution_y = frame_size(W, H, DRAFT)
    _, mask = render_masked()
    no_reflection, _ = render_masked(no_reflection=True)
    return mask, no_reflection


def test_a_draft_keeps_its_whole_plan_while_the_view_moves_a_little(demo):
    """On a pure view change within core.viewport.view_keeps_plan a draft plans nothing and
    draws no sample texture; what it shows is a freshly planned draft's, up to a small error.
    Beyond the bound, after a scene change, and in the final frame, it plans again."""
    import bpy
    from glossy_planes.core.viewport import DRAFT, FINAL
    from glossy_planes.gpu_passes import renderer
    from glossy_planes.operators import viewport
    mask, no_reflection = _draft_yardstick(demo)
    depsgraph, view0, proj = _matrices(demo, bpy)
    session = viewport.ViewportSession()
    try:
        first = session.render(depsgraph, view0, proj, W, H, DRAFT)
        near = session.render(depsgraph, _orbit(demo, 0.5), proj, W, H, DRAFT)
        back = session.render(depsgraph, _orbit(demo, -0.5), proj, W, H, DRAFT)
        final = session.render(depsgraph, _orbit(demo, -0.5), proj, W, H, FINAL)
        final_moved = session.render(depsgraph, view0, proj, W, H, FINAL)
        far = session.render(depsgraph, _orbit(demo, 12.0), proj, W, H, DRAFT)
        session.scene_changed()
        edited = session.render(depsgraph, _orbit(demo, 12.0), proj, W, H, DRAFT)
        # the scene read again for a final frame: the draft's plan is of the old arrays
        session.scene_changed()
        session.render(depsgraph, _orbit(demo, 12.0), proj, W, H, FINAL)
        reread = session.render(depsgraph, _orbit(demo, 12.5), proj, W, H, DRAFT)
    finally:
        session.free()
    assert not first.reuse.whole and first.stats["viewport"]["plan_kept_whole"] is False
    for kept in (near, back):
        assert kept.reuse.whole and kept.stats["viewport"]["plan_kept_whole"] is True
        assert sorted(kept.reuse.kept) == ["BlueBox", "RedBox"] and kept.reuse.replanned == []
        assert kept.stats["sample_textures_reused"] and kept.stats["sample_textures_drawn"] == []
    assert not any(f.reuse.whole for f in (final, final_moved, far, edited, reread))
    renderer.free_caches()
    fresh = viewport.render_view(depsgraph, _orbit(demo, -0.5), proj, W, H, DRAFT)
    err = masked_error(back.rgba[..., :3], fresh.rgba[..., :3], mask)
    yardstick = masked_error(fresh.rgba[..., :3], no_reflection, mask)
    print(f"whole plan kept over 1°: error {err:.2e}, no reflection {yardstick:.3f}")
    assert 0 < err < yardstick / 20, (err, yardstick)


def test_a_draft_traces_its_reflection_at_a_coarser_step(demo):
    """A draft traces the reflection once per DRAFT_TRACE_STEP² of its pixels and the
    composite reads it bilinearly: close to tracing every pixel, and cheaper; the final
    frame traces every pixel."""
    import bpy
    from glossy_planes.core.viewport import DRAFT, DRAFT_TRACE_STEP, FINAL
    from glossy_planes.operators import pipeline, viewport
    assert DRAFT_TRACE_STEP > 1
    mask, no_reflection = _draft_yardstick(demo)
    depsgraph, view0, proj = _matrices(demo, bpy)
    session = viewport.ViewportSession()
    try:
        draft = session.render(depsgraph, view0, proj, W, H, DRAFT)
        q = viewport.quality_settings(demo, session.arrays.camera, DRAFT)
        plan, _ = session.plans.plan(session.arrays, q.settings, DRAFT, keep_whole=True)
        every, stats = pipeline.render_arrays(session.arrays, q.settings, q.mode, supersample=q.supersample,
                                              plan=plan, trace_step=1)
        final = session.render(depsgraph, view0, proj, W, H, FINAL)
    finally:
        session.free()
    assert draft.stats["trace_step"] == DRAFT_TRACE_STEP and final.stats["trace_step"] == 1
    assert stats["trace_step"] == 1
    err = masked_error(draft.rgba[..., :3], every[..., :3], mask)
    yardstick = masked_error(every[..., :3], no_reflection, mask)
    print(f"trace step {DRAFT_TRACE_STEP}: error {err:.2e} against every pixel, no reflection {yardstick:.3f}")
    assert 0 < err < yardstick / 10, (err, yardstick)


def test_shadow_maps_outlive_a_view_change_and_nothing_else(demo):
    """A lit scene's shadow atlas is kept while the lights and the meshes stand still: a
    view change reuses it and renders what a render from scratch renders; a moved caster
    or a turned sun draws it again."""
    import bpy
    from glossy_planes.core.viewport import DRAFT
    from glossy_planes.gpu_passes import renderer
    from glossy_planes.operators import viewport
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.rotation_euler = (0.6, 0.2, 0.8)
    bpy.context.collection.objects.link(sun)
    demo.glossy_planes.lighting = "LIT"       # the demo is the paper's unlit set-up
    bpy.context.view_layer.update()
    depsgraph, view0, proj = _matrices(demo, bpy)
    renderer.free_caches()
    session = viewport.ViewportSession()
    try:
        first = session.render(depsgraph, view0, proj, W, H)
        turned = session.render(depsgraph, _orbit(demo, 6.0), proj, W, H)
        renderer.free_caches()
        fresh = viewport.render_view(depsgraph, _orbit(demo, 6.0), proj, W, H)
        again = session.render(depsgraph, view0, proj, W, H)
        # a draft's maps are its own (DRAFT_SHADOW_TILE), kept beside the final frame's
        drafts = [session.render(depsgraph, _orbit(demo, a), proj, W, H, DRAFT) for a in (0.0, 1.0)]
        final_again = session.render(depsgraph, view0, proj, W, H)
        demo.objects["RedBox"].location.x += 0.3
        bpy.context.view_layer.update()
        session.scene_changed()
        moved = session.render(depsgraph, view0, proj, W, H)
        sun.rotation_euler.z += 0.3
        bpy.context.view_layer.update()
        session.scene_changed()
        sunset = session.render(depsgraph, view0, proj, W, H)
    finally:
        session.free()
    assert first.stats["lighting"] is not None
    assert [f.stats["shadow_maps_reused"] for f in (first, turned, fresh, again, *drafts, final_again,
                                                     moved, sunset)] == \
        [False, True, False, True, False, True, True, False, False]
    # the same view from a kept atlas and from a drawn one: float rounding only
    assert np.abs(turned.rgba - fresh.rgba).max() < 1e-4
    assert np.abs(moved.rgba - again.rgba).max() > 0.1 and np.abs(sunset.rgba - moved.rgba).max() > 0.1


def test_draft_then_final_once_the_view_rests(demo):
    import bpy
    from glossy_planes.core.viewport import DRAFT, FINAL, REST_SECONDS, Refinement, frame_size
    from glossy_planes.operators import viewport
    clock = [100.0]
    session = viewport.ViewportSession(Refinement(clock=lambda: clock[0]))
    depsgraph, view, proj = _matrices(demo, bpy)
    try:
        a = session.step(depsgraph, view, proj, W, H)
        assert a.frame.quality == DRAFT and a.wait == pytest.approx(REST_SECONDS)
        clock[0] += REST_SECONDS / 2
        b = session.step(depsgraph, view, proj, W, H)      # an overlay redraw: nothing to render
        assert b.frame is None and 0 < b.wait < REST_SECONDS
        clock[0] += REST_SECONDS / 2 + 1e-6
        c = session.step(depsgraph, view, proj, W, H)
        assert c.frame.quality == FINAL and c.wait is None
        assert session.step(depsgraph, view, proj, W, H).frame is None
        d = session.step(depsgraph, _orbit(demo, 1.0), proj, W, H)  # the user moves again
        assert d.frame.quality == DRAFT
        session.scene_changed()                                       # an edit, same view
        assert session.step(depsgraph, _orbit(demo, 1.0), proj, W, H).frame.quality == DRAFT
        assert session.display.size == frame_size(W, H, DRAFT) == (W // 2, H // 2)
        clock[0] += REST_SECONDS + 1e-6
        assert session.step(depsgraph, _orbit(demo, 1.0), proj, W, H).frame.quality == FINAL
        assert session.display.size == (W, H)
    finally:
        session.free()


def test_failures_are_a_message_tried_once(demo, capsys):
    import bpy
    from glossy_planes.gpu_passes import display
    from glossy_planes.operators import viewport
    depsgraph, view, proj = _matrices(demo, bpy)
    bad = np.array(proj, np.float64)
    bad[3, 3] = 0.5              # a projection the method cannot take
    session = viewport.ViewportSession()
    calls = []
    real = session.render
    session.render = lambda *a, **k: calls.append(1) or real(*a, **k)
    try:
        first = session.step(depsgraph, view, bad, W, H)
        assert first.frame is None and "cannot render" in first.message and first.wait is None
        again = session.step(depsgraph, view, bad, W, H)
        assert again.message == first.message and len(calls) == 1
        assert display.live_textures() == 0          # no stale image under the message
        ok = session.step(depsgraph, view, proj, W, H)
        assert ok.message is None and ok.frame is not None
        demo.objects["Floor"].glossy_planes.role = "NONE"
        bpy.context.view_layer.update()
        session.scene_changed()
        broken = session.step(depsgraph, view, proj, W, H)
        assert "no visible reflector" in broken.message
        assert "Traceback" not in capsys.readouterr().err   # user errors print nothing
    finally:
        session.free()


def test_many_redraws_leak_nothing(demo):
    import bpy
    from glossy_planes.core.viewport import Refinement
    from glossy_planes.gpu_passes import display, renderer
    from glossy_planes.operators import viewport
    clock = [0.0]
    session = viewport.ViewportSession(Refinement(clock=lambda: clock[0]))
    depsgraph, _, proj = _matrices(demo, bpy, 64, 48)
    rendered = 0
    try:
        for i in range(24):
            clock[0] += 1.0 if i % 3 == 2 else 0.01       # every third redraw after a rest
            step = session.step(depsgraph, _orbit(demo, 2.0 * (i // 3)), proj, 64, 48)
            rendered += step.frame is not None
            assert renderer.live_offscreens() == 0 and display.live_textures() == 1
    finally:
        session.free()
    assert rendered >= 16
    assert renderer.live_offscreens() == 0 and display.live_textures() == 0


def test_display_image_draws_the_frame_upright(demo):
    """The texture view_draw shows, drawn in pixel space into an offscreen: the frame's
    pixels, row 0 at the top, values unrounded (RGBA32F)."""
    import gpu
    import mathutils
    from glossy_planes.gpu_passes import display, renderer
    from glossy_planes.operators import pipeline
    pipeline.ensure_gpu_context(demo)
    rgba = np.zeros((H, W, 4), np.float32)
    rgba[..., 0] = np.linspace(0.0, 2.0, W)[None, :]          # linear, above 1
    rgba[..., 1] = np.linspace(1.0, 0.0, H)[:, None]          # 1 at the top row
    rgba[..., 3] = 1.0
    image = display.DisplayImage()
    off = gpu.types.GPUOffScreen(W, H, format="RGBA32F")
    try:
        image.upload(rgba)
        with off.bind():
            fb = gpu.state.active_framebuffer_get()
            fb.clear(color=(0.0, 0.0, 0.0, 0.0))
            with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
                gpu.matrix.load_identity()
                proj = mathutils.Matrix.Identity(4)
                proj[0][0], proj[1][1], proj[0][3], proj[1][3] = 2.0 / W, 2.0 / H, -1.0, -1.0
                gpu.matrix.load_projection_matrix(proj)
                image.draw(W, H)
            got = renderer.read_rgba(fb, W, H)
    finally:
        off.free()
        image.free()
    assert display.live_textures() == 0
    assert np.abs(got - rgba).max() < 1e-5, np.abs(got - rgba).max()


def test_a_room_in_parts_keeps_its_parts_plans(addon):
    """The room joined into one mesh is planned in parts: a second frame from the same view
    keeps every part's plan and equals the first (the reuse looks up each part by name)."""
    import bpy
    import bench_scenes
    from glossy_planes.operators import viewport
    scene = bench_scenes.build_box_room((W, H), one_mesh=True)
    depsgraph, view, proj = _matrices(scene, bpy)
    session = viewport.ViewportSession()
    try:
        first = session.render(depsgraph, view, proj, W, H)
        second = session.render(depsgraph, view, proj, W, H)
    finally:
        session.free()
    parts = [m for t in first.stats["targets"] if not t["skipped"] for m in t.get("members", [t["name"]])]
    assert parts and all(p.startswith("Room/part ") for p in parts)
    assert second.reuse.kept and not second.reuse.replanned
    assert np.abs(second.rgba - first.rgba).max() < 1e-5


def test_depsgraph_updates_keep_unchanged_meshes(demo):
    """After a depsgraph update the viewport re-reads the meshes whose geometry changed (as
    the depsgraph reports them) and keeps the others: a moved box costs its matrix, an edited
    mesh is read again, and each frame equals one read from scratch."""
    import bpy
    from glossy_planes.core.viewport import Update
    from glossy_planes.operators import viewport
    seen = []

    def collect(scene, depsgraph):
        seen.extend(Update(u.id.id_type, u.id.original.name, bool(u.is_updated_geometry))
                    for u in depsgraph.updates)
    bpy.app.handlers.depsgraph_update_post.append(collect)
    session = viewport.ViewportSession()
    try:
        first = session.render(*_matrices(demo, bpy), W, H)
        every = first.stats["viewport"]["objects_read"]
        assert every >= 3 and first.stats["viewport"]["objects_kept"] == 0

        def step():
            seen.clear()
            bpy.context.view_layer.update()
            assert seen, "the depsgraph reported no update"
            session.scene_changed(list(seen))
            frame = session.render(*_matrices(demo, bpy), W, H)
            fresh = viewport.render_view(*_matrices(demo, bpy), W, H)
            assert np.abs(frame.rgba - fresh.rgba).max() < 1e-5
            return frame.stats["viewport"]
        demo.objects["RedBox"].location.x += 0.3              # a transform: nothing re-read
        moved = step()
        assert moved["objects_read"] == 0 and moved["objects_kept"] == every
        red = demo.objects["RedBox"].data                     # an edit: that mesh is read again
        red.vertices[0].co.z += 0.2
        red.update()
        edited = step()
        assert edited["objects_read"] >= 1 and edited["objects_read"] + edited["objects_kept"] == every
        # an image linked into a kept mesh's material (a material update): the mesh was read
        # without UVs, so it is read again for them, and the frame still equals a fresh one
        img = bpy.data.images.new("Checks", 4, 4, float_buffer=True)
        img.pixels.foreach_set(np.tile([1, 1, 0, 1, 0, 0, 1, 1], 8).astype(np.float32))
        nodes = red.materials[0].node_tree.nodes
        tex = nodes.new("ShaderNodeTexImage")
        tex.image = img
        red.materials[0].node_tree.links.new(tex.outputs["Color"],
                                             nodes["Principled BSDF"].inputs["Base Color"])
        bpy.context.view_layer.update()
        # as a material's own update reports it (its node tree may add more, which drops all)
        session.scene_changed([Update("MATERIAL", red.materials[0].name, False)])
        frame = session.render(*_matrices(demo, bpy), W, H)
        fresh = viewport.render_view(*_matrices(demo, bpy), W, H)
        assert np.abs(frame.rgba - fresh.rgba).max() < 1e-5
        assert frame.stats["viewport"]["objects_read"] == 1
        session.scene_changed()                               # no updates given: all read again
        assert session.render(*_matrices(demo, bpy), W, H).stats["viewport"]["objects_read"] == every
    finally:
        bpy.app.handlers.depsgraph_update_post.remove(collect)
        session.free()


def test_unchanged_objects_keep_their_world_meshes(demo):
    """An object whose matrix, materials and mesh are as at the last read keeps the very
    world-space MeshArrays of that read (their bounds, digests and vertex batches are not made again); a
    moved object gets new ones; an image update makes every textured mesh take the image's
    new pixels. Each frame equals one read from scratch."""
    import bpy
    from glossy_planes.core.viewport import Update
    from glossy_planes.gpu_passes import renderer
    from glossy_planes.operators import viewport
    img = bpy.data.images.new("Paint", 4, 4, float_buffer=True)
    img.pixels.foreach_set(np.tile([1, 1, 0, 1, 0, 0, 1, 1], 8).astype(np.float32))
    green = demo.objects["BlueBox"]
    mat = green.active_material
    nodes = mat.node_tree.nodes
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = img
    mat.node_tree.links.new(tex.outputs["Color"], nodes["Principled BSDF"].inputs["Base Color"])
    bpy.context.view_layer.update()
    session = viewport.ViewportSession()

    batches = {}

    def frame(updates):
        bpy.context.view_layer.update()
        session.scene_changed(updates)
        out = session.render(*_matrices(demo, bpy), W, H)
        batches.clear()
        batches.update({key[0]: entry[1] for key, entry in renderer._batch_cache.last.items()})
        fresh = viewport.render_view(*_matrices(demo, bpy), W, H)
        assert np.abs(out.rgba - fresh.rgba).max() < 1e-5
        return out, {m.name: m for m in session.arrays.meshes}
    try:
        _, before = frame([])
        drawn = dict(batches)
        demo.objects["RedBox"].location.x += 0.3
        _, after = frame([Update("OBJECT", "RedBox", False)])
        assert after["RedBox"] is not before["RedBox"]
        kept = [n for n in before if not n.startswith("RedBox")]
        assert len(kept) >= 2 and all(after[n] is before[n] for n in kept), kept
        # ... and their vertex batches (renderer.BatchCache); the moved box's is new
        assert all(batches[n] is drawn[n] for n in kept) and batches["RedBox"] is not drawn["RedBox"]
        shown = frame([])[0].rgba
        img.pixels.foreach_set(np.tile([0, 1, 1, 1, 1, 0, 0, 1], 8).astype(np.float32))
        img.update()
        painted, _ = frame([Update("IMAGE", img.name, False)])
        assert np.abs(painted.rgba - shown).max() > 0.05      # the new pixels are on the box
    finally:
        session.free()
