"""Issue 4's matrix: stiff and extreme cases finish with a finite image or cancel with a clear
ERROR; bad input changes nothing; repeated renders keep memory flat."""
import gc
import hashlib
import json
import math
import os
import resource
import stat

import numpy as np
import pytest

from blender_helpers import image_rgba, mirror_pixel, render, render_masked


def render_or_error(**kw):
    """(image, stats, None) on success, (None, None, message) on a clean cancel."""
    import bpy
    try:
        res = bpy.ops.glossy_planes.render(**kw)
    except RuntimeError as exc:           # ERROR reports surface as RuntimeError in background
        return None, None, str(exc)
    assert res == {"FINISHED"}
    img = image_rgba()
    assert np.all(np.isfinite(img)), "non-finite pixels"
    stats = json.loads(bpy.context.scene.glossy_planes.last_stats_json)
    assert "nonfinite_pixels_zeroed" not in stats["passes"], "the GPU produced NaN or Inf"
    return img, stats, None


def small_demo(bpy, size=64, **kw):
    bpy.ops.wm.read_homefile(use_empty=True)
    from glossy_planes.operators.demo_scene import build_demo_scene
    return build_demo_scene((size, size), **kw)


# ------------------------------------------------------------------------------- lobes
@pytest.mark.parametrize("shine", [0.0, 1.0, 5.0, 1e3, 1e5, 1e7])
def test_lobe_extremes(bpy_empty, shine):
    small_demo(bpy_empty, shine=shine)
    img, stats, err = render_or_error()
    assert err is None, err
    rays = stats["reflectors"][0]["rays"]
    if shine >= 1e5:
        assert rays == 1                 # narrower than one ray spacing: the mirror ray alone
    # The targets are really reflected: on the reflector's pixels the render has more red
    # than one where nothing is reflected (measured 0.024 at shine 1 to 0.051 at shine
    # ≥ 1e3), and from shine 5 on the red box's mirror image is red (measured red 0.40 at
    # shine 5, 0.76 from 1e3 on; the world is 0.05).
    rgb, mask = render_masked()
    no_reflection, _ = render_masked(no_reflection=True)
    assert np.abs(rgb - img[..., :3]).max() < 1e-5     # the same render as the operator's
    excess = (rgb - no_reflection)[mask].mean(axis=0)
    assert excess[0] > 0.01, excess
    if shine >= 5.0:
        x, y = mirror_pixel(bpy_empty.context.scene, bpy_empty.data.objects["RedBox"].location)
        px = rgb[int(y), int(x)]
        assert px[0] > 0.3 and px[0] > 2.5 * px[1:].max(), px


@pytest.mark.parametrize("phi", [0.0, math.radians(179.0)])
def test_phi_limits(bpy_empty, phi):
    scene = small_demo(bpy_empty, shine=5.0)
    scene.glossy_planes.phi = phi
    img, stats, err = render_or_error()
    assert err is None, err
    assert stats["reflectors"][0]["half_angle"] <= math.pi / 2 + 1e-9


# ---------------------------------------------------------------------- ray geometry
def test_grazing_view(bpy_empty):
    scene = small_demo(bpy_empty)
    cam = scene.camera
    cam.location = (0.3, -6.0, 0.02)
    cam.rotation_euler = (math.radians(89.9), 0, 0)
    img, stats, err = render_or_error()
    assert err is None, err


def test_camera_inside_target_box(bpy_empty):
    scene = small_demo(bpy_empty)
    scene.camera.location = bpy_empty.data.objects["BlueBox"].location
    img, stats, err = render_or_error()
    assert err is None, err


def test_eye_on_reflector(bpy_empty):
    scene = small_demo(bpy_empty)
    scene.camera.location.z = 0.0
    img, stats, err = render_or_error()
    assert err is None, err


def test_target_cutting_through_reflector(bpy_empty):
    scene = small_demo(bpy_empty)
    red = bpy_empty.data.objects["RedBox"]
    red.location.z = 0.0                 # half below the floor, touching it along a band
    img, stats, err = render_or_error()
    assert err is None, err
    by = {t["name"]: t for t in stats["targets"]}
    assert not by["RedBox"]["skipped"]


def test_flat_and_huge_and_coincident_targets(bpy_empty):
    scene = small_demo(bpy_empty)
    bpy = bpy_empty
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(-1.5, 1.0, 0.7))
    flat = bpy.context.active_object
    flat.name = "FlatCard"
    flat.rotation_euler = (math.radians(90), 0, 0)
    flat.glossy_planes.role = "TARGET"
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=bpy.data.objects["RedBox"].location)
    twin = bpy.context.active_object
    twin.scale = bpy.data.objects["RedBox"].scale
    twin.glossy_planes.role = "TARGET"
    img, stats, err = render_or_error()
    assert err is None, err
    # a target far larger than the view
    bpy.ops.mesh.primitive_cube_add(size=200.0, location=(0, 150, 50))
    bpy.context.active_object.glossy_planes.role = "TARGET"
    img, stats, err = render_or_error()
    assert err is None, err


# ------------------------------------------------------------------------------ scale
@pytest.mark.parametrize("scale,offset", [(1e-4, 0.0), (1e4, 0.0), (1.0, 1e5)])
def test_scaled_and_translated_scene_matches(bpy_empty, scale, offset):
    small_demo(bpy_empty, size=96)
    base, _, err = render_or_error()
    assert err is None
    small_demo(bpy_empty, size=96, scale=scale, offset=(offset, -offset, offset * 0.5))
    moved, stats, err = render_or_error()
    assert err is None, err
    diff = np.abs(moved[..., :3] - base[..., :3])
    # Tolerance: float32 on the GPU relative to the camera; a rasterisation tie at a
    # silhouette flips one of a pixel's antialiasing samples (1/10 of the edge's contrast at
    # the default 10, core/antialias.py), so 0.5% of pixels may differ by up to 0.12; the rest
    # agrees to 1e-3 on average.
    assert np.mean(diff.max(axis=2) > 0.12) < 0.005, np.mean(diff.max(axis=2) > 0.12)
    assert diff.mean() < 1e-3, diff.mean()


# ------------------------------------------------------------------------------ meshes
def _mesh_object(bpy, name, verts, faces, location=(0, 1.0, 0.6), role="TARGET"):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    ob = bpy.data.objects.new(name, me)
    ob.location = location
    bpy.context.scene.collection.objects.link(ob)
    ob.glossy_planes.role = role
    return ob


def test_degenerate_meshes(bpy_empty):
    small_demo(bpy_empty)
    bpy = bpy_empty
    v = [(0, 0, 0), (0.5, 0, 0), (0.5, 0, 0.5), (0, 0, 0.5), (0.25, 0, 0.9)]
    _mesh_object(bpy, "Degenerate", v + [(1, 0, 0), (1, 0, 0)],
                 [(0, 1, 2), (0, 1, 2), (1, 5, 6), (0, 0, 1)], location=(-1.5, 1, 0.2))   # duplicate, zero-area
    _mesh_object(bpy, "NGon", v, [(0, 1, 2, 4, 3)], location=(1.8, 1, 0.2))                # n-gon, open
    _mesh_object(bpy, "OneTri", v[:3], [(0, 1, 2)], location=(-0.8, 2.5, 0.1))
    _mesh_object(bpy, "Empty", [], [], location=(0, 0, 0))
    _mesh_object(bpy, "NonManifold", v + [(0.25, 0.3, 0.25)], [(0, 1, 2), (0, 1, 5), (0, 1, 3)],
                 location=(1.2, 2.5, 0.3))
    img, stats, err = render_or_error()
    assert err is None, err
    by = {t["name"]: t for t in stats["targets"]}
    assert by["Empty"]["skipped"] and by["Empty"]["reason"] == "empty mesh"


def test_nan_and_zero_normals_in_arrays(addon):
    """Corrupt normals can only come from arrays (Blender never hands them out): the planner
    falls back to face normals and the GPU pass stays finite."""
    import bpy
    from glossy_planes.operators import pipeline, scene_reader
    small_demo(bpy)
    arrays = scene_reader.read_scene(bpy.context.scene, bpy.context.evaluated_depsgraph_get())
    floor = arrays.reflectors[0]
    floor.normals[::7] = np.nan
    floor.normals[1::7] = 0.0
    pipeline.ensure_gpu_context(bpy.context.scene)
    rgba, stats = pipeline.render_arrays(arrays, pipeline.settings_for(bpy.context.scene), "FUSED")
    assert np.all(np.isfinite(rgba))


def test_million_triangles(bpy_empty):
    import time
    small_demo(bpy_empty, size=64)
    bpy = bpy_empty
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=708, y_subdivisions=708, size=1.0, location=(-1.6, 1.2, 0.8))
    grid = bpy.context.active_object
    grid.rotation_euler = (math.radians(80), 0, 0)
    grid.glossy_planes.role = "TARGET"
    t0 = time.perf_counter()
    img, stats, err = render_or_error()
    seconds = time.perf_counter() - t0
    assert err is None, err
    assert len(grid.data.polygons) * 2 >= 1_000_000
    print(f"1M-triangle target: {seconds:.1f} s, peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    assert seconds < 120


# ------------------------------------------------------------------------- parameters
def test_parameter_limits(bpy_empty):
    scene = small_demo(bpy_empty)
    s = scene.glossy_planes
    s.d_pix = 1e-3
    s.max_planes = 12
    img, stats, err = render_or_error()
    assert err is None and all(t["planes_capped"] for t in stats["targets"] if not t["skipped"])
    s.d_pix = 4.0
    s.psi = 1e-7
    img, stats, err = render_or_error()
    assert err is None and all(t["texture_clamped"] for t in stats["targets"] if not t["skipped"])
    s.psi = 0.0
    s.max_rays = 1
    img, stats, err = render_or_error()
    assert err is None and stats["reflectors"][0]["rays"] == 1


def test_resolution_limits(bpy_empty):
    scene = small_demo(bpy_empty)
    # Blender's smallest resolution is 4; 100 px at 1 % gives the 1×1 frame
    scene.render.resolution_x = scene.render.resolution_y = 100
    scene.render.resolution_percentage = 1
    img, stats, err = render_or_error()
    assert err is None and img.shape[:2] == (1, 1)
    scene.render.resolution_percentage = 100
    scene.render.resolution_x = scene.render.resolution_y = 8192
    scene.glossy_planes.max_rays = 1
    scene.glossy_planes.max_planes = 4
    img, stats, err = render_or_error()
    # llvmpipe allocates it: a finished, finite 8192² image, or a clear error naming the
    # buffer it could not have (the antialiasing lattice's, over the GPU's texture size)
    assert (err is None and img.shape[:2] == (8192, 8192)) or "cannot allocate" in err \
        or "lower Antialiasing" in err
    del img
    gc.collect()


# -------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("case,needle", [
    ("no_camera", "no camera"), ("panoramic", "only perspective and orthographic"), ("no_reflector", "no visible reflector"),
    ("no_target", "no visible target"), ("non_mesh_role", "only geometry"),
])
def test_bad_input_cancels_clearly(bpy_empty, case, needle):
    scene = small_demo(bpy_empty)
    bpy = bpy_empty
    if case == "no_camera":
        scene.camera = None
    elif case == "panoramic":
        scene.camera.data.type = "PANO"
    elif case == "no_reflector":
        bpy.data.objects["Floor"].glossy_planes.role = "NONE"
    elif case == "no_target":
        for n in ("RedBox", "BlueBox"):
            bpy.data.objects[n].glossy_planes.role = "NONE"
    elif case == "non_mesh_role":
        scene.camera.glossy_planes.role = "TARGET"
    img, stats, err = render_or_error()
    assert err is not None and needle in err, err


def test_disabled_collection_and_hidden_objects_are_ignored(bpy_empty):
    scene = small_demo(bpy_empty)
    bpy = bpy_empty
    coll = bpy.data.collections.new("Off")
    scene.collection.children.link(coll)
    red = bpy.data.objects["RedBox"]
    for c in red.users_collection:
        c.objects.unlink(red)
    coll.objects.link(red)
    bpy.context.view_layer.layer_collection.children["Off"].exclude = True
    bpy.data.objects["BlueBox"].hide_render = True
    img, stats, err = render_or_error()
    assert err is not None and "no visible target" in err


# --------------------------------------------------------------------------- nothing lost
def snapshot(bpy):
    """Everything a render, export or compare must leave as it was."""
    h = hashlib.sha256()
    for ob in sorted(bpy.data.objects, key=lambda o: o.name):
        h.update(ob.name.encode())
        h.update(np.array(ob.matrix_world, np.float64).tobytes())
        h.update(repr([(m.name, m.type) for m in ob.modifiers]).encode())
        h.update(repr((ob.select_get(), ob.hide_render, ob.glossy_planes.role, ob.glossy_planes.shine)).encode())
        if ob.type == "MESH":
            co = np.empty(len(ob.data.vertices) * 3, np.float32)
            ob.data.vertices.foreach_get("co", co)
            h.update(co.tobytes())
            h.update(str(len(ob.data.polygons)).encode())
    for mat in sorted(bpy.data.materials, key=lambda m: m.name):
        for node in mat.node_tree.nodes if mat.node_tree else []:
            for sock in node.inputs:
                if hasattr(sock, "default_value"):
                    try:
                        h.update(repr(tuple(sock.default_value)).encode())
                    except TypeError:
                        h.update(repr(sock.default_value).encode())
    h.update(repr(sorted(i.name for i in bpy.data.images if i.name != "Glossy Planes")).encode())
    r = bpy.context.scene.render
    h.update(repr((r.engine, r.resolution_x, r.resolution_y, r.resolution_percentage, r.filepath,
                   r.image_settings.file_format)).encode())
    return h.hexdigest()


def test_nothing_changes(bpy_empty, tmp_path, monkeypatch):
    import bpy
    scene = small_demo(bpy_empty, size=48)
    bpy.ops.object.modifier_add(type="BEVEL")            # the active object: BlueBox
    bpy.data.objects["RedBox"].select_set(True)
    before = snapshot(bpy)
    render_or_error()
    assert snapshot(bpy) == before
    bpy.ops.glossy_planes.export_mitsuba(directory=str(tmp_path / "export"))
    assert snapshot(bpy) == before
    bpy.ops.glossy_planes.compare(directory=str(tmp_path / "cmp"), reference_spp=16, max_spp=4, repeats=1)
    assert snapshot(bpy) == before
    report = json.loads((tmp_path / "cmp" / "report.json").read_text())
    methods = {r["method"] for r in report["runs"]}
    assert {"glossy_planes", "mitsuba"} <= methods
    for r in report["runs"]:
        assert set(("method", "setting", "seconds", "rmse", "relmse", "psnr", "flip")) <= set(r)
        assert r["seconds"] > 0 and math.isfinite(r["flip"])
    for name in ("report.md", "error_vs_time.csv", "error_vs_time.png", "side_by_side.png"):
        assert (tmp_path / "cmp" / name).stat().st_size > 0
    # a second compare reuses the cached reference
    bpy.ops.glossy_planes.compare(directory=str(tmp_path / "cmp"), reference_spp=16, max_spp=1, repeats=1)
    again = json.loads((tmp_path / "cmp" / "report.json").read_text())
    assert again["meta"]["reference_cached"] is True


def test_render_operators_push_no_undo_step(addon):
    import bpy
    for op in (addon.operators.render_op.GLOSSY_PLANES_OT_render,
               addon.operators.export_op.GLOSSY_PLANES_OT_export_mitsuba,
               addon.operators.compare_op.GLOSSY_PLANES_OT_compare):
        assert "UNDO" not in op.bl_options


def test_repeated_renders_keep_memory_flat(bpy_empty):
    import gpu
    from glossy_planes.gpu_passes import pool, renderer
    small_demo(bpy_empty, size=48)
    for _ in range(10):
        render_or_error()
    # as each render below starts: the caches freed (the last two renders' vertex batches too)
    renderer.free_caches(keep_allocations=True)
    render_or_error()
    gc.collect()

    def rss_mb():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20

    def gpu_objects():
        return sum(1 for o in gc.get_objects()
                   if isinstance(o, (gpu.types.GPUOffScreen, gpu.types.GPUTexture, gpu.types.GPUBatch,
                                     gpu.types.GPUFrameBuffer)))
    start, objs, pooled = rss_mb(), gpu_objects(), None
    for i in range(100):
        # every render draws its own sample textures, into the pool's allocations
        renderer.free_caches(keep_allocations=True)
        render_or_error()
        assert renderer.live_offscreens() == 0
        if i == pool.KEEP_RENDERS + 1:                 # what earlier tests left has expired
            pooled = renderer.pooled_objects()
        if pooled is not None:
            assert renderer.pooled_objects() == pooled     # the pool holds one working set
    gc.collect()
    grown = rss_mb() - start
    # Bound: 30 MB over 100 renders of 48×48 (each allocates ~1 MB of GPU buffers and frees them).
    assert grown < 30, f"resident memory grew {grown:.1f} MB over 100 renders"
    assert gpu_objects() == objs      # no batch (a GC-tracked GPU object) outlives its caches
    renderer.free_caches()
    assert renderer.pooled_objects() == 0


# ---------------------------------------------------------------------- export corner cases
def test_export_names_paths_and_existing_files(bpy_empty, tmp_path):
    import bpy
    small_demo(bpy_empty, size=32)
    bpy.data.objects["RedBox"].name = 'a/b\\..<"q">&Würfel'
    odd = tmp_path / "dir with spaces & ünïcode"
    foreign = odd / "notes.txt"
    odd.mkdir()
    foreign.write_text("mine")
    assert bpy.ops.glossy_planes.export_mitsuba(directory=str(odd)) == {"FINISHED"}
    assert foreign.read_text() == "mine"
    files = sorted(p.name for p in (odd / "meshes").iterdir())
    assert all("/" not in f and "\\" not in f and ".." not in f for f in files)
    import xml.etree.ElementTree as ET
    ET.parse(odd / "scene.xml")                           # escaped: it parses
    assert bpy.ops.glossy_planes.export_mitsuba(directory=str(odd)) == {"FINISHED"}   # over its own files
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "scene.xml").write_text("<scene version='3.0.0'/>")
    with pytest.raises(RuntimeError, match="not written by Glossy Planes"):
        bpy.ops.glossy_planes.export_mitsuba(directory=str(theirs))
    assert (theirs / "scene.xml").read_text() == "<scene version='3.0.0'/>"
    blocked = tmp_path / "blocked"
    blocked.write_text("a file, not a directory")
    with pytest.raises(RuntimeError, match="cannot export"):
        bpy.ops.glossy_planes.export_mitsuba(directory=str(blocked / "sub"))
    # a camera Mitsuba cannot take is an ERROR before anything is written; F12 still renders
    render = bpy.context.scene.render
    render.pixel_aspect_x = 2.0
    with pytest.raises(RuntimeError, match="Pixel Aspect is 2:1"):
        bpy.ops.glossy_planes.export_mitsuba(directory=str(tmp_path / "anamorphic"))
    assert not (tmp_path / "anamorphic").exists()
    assert bpy.ops.render.render() == {"FINISHED"}


def test_mitsuba_missing_fast_renderer_still_works(bpy_empty, tmp_path, monkeypatch, capfd):
    import bpy
    from glossy_planes.groundtruth import reference
    monkeypatch.setattr(reference, "mitsuba_status",
                        lambda: reference.MitsubaStatus(False, "Mitsuba is not importable: broken wheel"))
    small_demo(bpy_empty, size=32)
    img, stats, err = render_or_error()
    assert err is None
    with pytest.raises(RuntimeError, match="comparison cannot run: Mitsuba is not importable: broken wheel"):
        bpy.ops.glossy_planes.compare(directory=str(tmp_path / "c"))
    assert not (tmp_path / "c").exists()
    capfd.readouterr()
    with pytest.raises(RuntimeError, match=r"reference \(2 spp\) needs more samples than the largest"):
        bpy.ops.glossy_planes.compare(directory=str(tmp_path / "c"), reference_spp=2, max_spp=8)
    assert not (tmp_path / "c").exists()
    assert bpy.ops.glossy_planes.export_mitsuba(directory=str(tmp_path / "e")) == {"FINISHED"}
    out = capfd.readouterr()
    assert "exported; to render it: Mitsuba is not importable: broken wheel" in out.out + out.err


def test_relative_output_path_and_skip_reasons(bpy_empty, tmp_path, monkeypatch, capfd):
    """A plain relative filepath is written to the working directory (Blender's writer alone
    resolves it against the .blend and fails without one). The render summary names a target
    skipped by every reflector with its own reason, and not one only an empty extra
    reflector skips."""
    import bpy
    from glossy_planes.core import stats as stats_mod
    small_demo(bpy_empty, size=32)
    monkeypatch.chdir(tmp_path)
    img, stats, err = render_or_error(filepath="rel.png")
    assert err is None, err
    assert (tmp_path / "rel.png").stat().st_size > 0
    empty = bpy.data.objects.new("EmptyMesh", bpy.data.meshes.new("EmptyMesh"))
    bpy.context.scene.collection.objects.link(empty)
    empty.glossy_planes.role = "TARGET"
    mirror = bpy.data.objects.new("EmptyMirror", bpy.data.meshes.new("EmptyMirror"))
    bpy.context.scene.collection.objects.link(mirror)
    mirror.glossy_planes.role = "REFLECTOR"
    capfd.readouterr()
    img, stats, err = render_or_error()
    assert err is None, err
    assert stats_mod.skipped_targets(stats) == [("EmptyMesh", "empty mesh")]
    out = capfd.readouterr()
    assert "skipped EmptyMesh (empty mesh)" in out.out + out.err
    assert "RedBox" not in (out.out + out.err).split("skipped", 1)[-1]
