"""The renderer's structure: shaders from one spec table that refuse unknown uniform names,
one data-texture layout shared with the GLSL, the tint applied in one place."""
import dataclasses
import re

import numpy as np
import pytest

from blender_helpers import render


def test_glsl_reads_data_textures_by_layout_names(addon):
    from glossy_planes.gpu_passes import layout, shaders
    defines = layout.defines()
    for name, spec in shaders.SPECS.items():
        src = spec.vertex + spec.fragment
        # every data-texture read names its texel through the layout's defines
        for table, texel in re.findall(r"texelFetch\((targets|layers|rays), ivec2\((\w+),", src):
            prefix = {"targets": "TARGET", "layers": "LAYER", "rays": "RAY"}[table]
            assert texel in defines and texel.startswith(prefix + "_"), (name, table, texel)
    assert layout.TARGETS.width == len(layout.TARGETS.doc)
    assert [defines[f"TARGET_{n}"] for n in layout.TARGETS.texels] == [str(i) for i in range(layout.TARGETS.width)]


def test_unknown_uniform_is_an_error(demo):
    from glossy_planes.gpu_passes import shaders
    render()                                   # a GPU context exists from here on
    sh = shaders.get("flat").bind()
    sh.set(color=(1.0, 1.0, 1.0, 1.0))         # declared: accepted
    with pytest.raises(KeyError, match="no_such_uniform"):
        sh.set(no_such_uniform=1.0)
    with pytest.raises(KeyError):
        shaders.get("no such shader")


def test_tint_applied_once_in_both_modes(demo):
    """The floor's reflection scales with its tint, channel by channel, in both modes: the
    tint is applied exactly once (in the composite)."""
    import bpy
    from glossy_planes.operators.scene_builders import principled_material
    floor = bpy.data.objects["Floor"]
    settings = demo.glossy_planes
    tints = {"white": (0.9, 0.9, 0.9), "orange": (0.9, 0.3, 0.1)}
    images = {}
    for mode in ("FUSED", "MULTIPASS"):
        settings.mode = mode
        for label, rgb in tints.items():
            floor.data.materials.clear()
            floor.data.materials.append(principled_material(label, rgb, 0.2, 1.0))
            images[mode, label], _ = render()
    rows = slice(-20, None)                    # the bottom rows see only the floor
    for mode in ("FUSED", "MULTIPASS"):
        white, orange = images[mode, "white"][rows], images[mode, "orange"][rows]
        ratio = orange[..., :3].sum(axis=(0, 1)) / white[..., :3].sum(axis=(0, 1))
        assert np.allclose(ratio, np.array(tints["orange"]) / 0.9, rtol=0.02), (mode, ratio)
    diff = np.abs(images["FUSED", "orange"][..., :3] - images["MULTIPASS", "orange"][..., :3])
    assert diff.mean() < 2e-3


def test_slab_reads_counted(demo):
    """The fused pass counts each pixel's slab reads: a mip-mapped lookup is two bilinear
    reads where a plain lookup is one (over the same slab walk, which a blurred slab's lower
    coverage stops a little later); fewer rays read less; the per-vertex mode reads every
    layer once per ray."""
    from glossy_planes.core.stats import summary_lines
    settings = demo.glossy_planes
    settings.use_mipmaps = True
    _, mip = render()
    r = mip["reads_per_pixel"]
    assert r["pixels"] > 0 and 0 < r["mean"] <= r["p99"] <= r["max"]
    assert any(line.startswith("slab reads per reflector pixel") for line in summary_lines(mip))
    # the antialiasing lattice the composite used (core/antialias.py): at least k² samples
    k = settings.supersample
    assert mip["antialias_samples"] >= k * k
    assert f"antialiasing: {mip['antialias_samples']} samples per pixel" in summary_lines(mip)
    settings.use_mipmaps = False
    _, plain = render()
    assert 0.9 * r["mean"] / 2 <= plain["reads_per_pixel"]["mean"] <= r["mean"] / 2 * (1 + 1e-9)
    settings.max_rays = 1
    _, one = render()
    assert one["reads_per_pixel"]["mean"] < plain["reads_per_pixel"]["mean"]
    settings.use_mipmaps = True
    settings.max_rays = 8
    settings.mode, settings.per_vertex = "MULTIPASS", True
    _, pv = render()
    rays = pv["reflectors"][0]["rays"]
    assert pv["reads_per_pixel"]["mean"] == rays * pv["sample_texture_layers"]
    settings.per_vertex = False
    _, mp = render()
    assert mp["reads_per_pixel"] is None          # not counted in multi-pass per-fragment mode


def _residual_structure(img, ref, k=7):
    """RMS of the residual after a k×k box blur: noise averages out, rings and streaks stay."""
    r = (img[..., :3] - ref[..., :3]).mean(axis=2)
    c = np.cumsum(np.cumsum(np.pad(r, ((1, 0), (1, 0))), axis=0), axis=1)
    box = (c[k:, k:] - c[:-k, k:] - c[k:, :-k] + c[:-k, :-k]) / (k * k)
    return float(np.sqrt(np.mean(box ** 2)))


def _lobe_renders(demo, variants):
    """The demo through the pipeline at 256 lobe rays (the reference) and at each variant's
    Settings overrides."""
    import dataclasses
    import bpy
    from glossy_planes.operators import pipeline
    pipeline.ensure_gpu_context(demo)
    arrays = pipeline.scene_reader.read_scene(demo, bpy.context.evaluated_depsgraph_get())
    base = dataclasses.replace(pipeline.settings_for(demo), sampling="LOBE")
    ref, _ = pipeline.render_arrays(arrays, dataclasses.replace(base, max_rays=256), "FUSED")
    out = {}
    for name, over in variants.items():
        img, stats = pipeline.render_arrays(arrays, dataclasses.replace(base, **over), "FUSED")
        assert stats["reflectors"][0]["rays"] == over["max_rays"]
        out[name] = img
    return ref, out


def test_rotated_lobe_pattern_leaves_no_structured_error(demo):
    """Issue 9 §3: with the ray pattern rotated per pixel, what remains of 8 rays' error
    against a 256-ray render is noise, which a blur removes; the same rays in every pixel
    leave rings that survive it. The edge-aware resolve lowers the noise on the floor."""
    ref, img = _lobe_renders(demo, {
        "rotated": dict(max_rays=8, rotate_pattern=True),
        "fixed": dict(max_rays=8, rotate_pattern=False),
        "unresolved": dict(max_rays=8, rotate_pattern=True, resolve=False)})
    assert _residual_structure(img["rotated"], ref) < 0.5 * _residual_structure(img["fixed"], ref)
    rms = {k: float(np.sqrt(np.mean((v[..., :3] - ref[..., :3]) ** 2))) for k, v in img.items()}
    assert rms["rotated"] < 0.8 * rms["unresolved"], rms


def test_packed_slabs_render_as_one_slab_a_layer(demo, monkeypatch):
    """Smaller slabs share array layers (planning.pack_slabs): the fused and per-vertex
    passes read each slab in its own square, so the image is the one a slab a layer gives,
    from fewer layers."""
    from glossy_planes.core import planning
    from glossy_planes.gpu_passes import renderer
    from glossy_planes.operators.scene_builders import target_box
    # a long low wall across the floor: textures of its own, larger than the boxes'
    target_box("Wall", (0.0, 3.5, 0.3), (6.0, 0.2, 0.6), (0.2, 0.8, 0.3))
    settings = demo.glossy_planes
    images = {}
    pack, packing = planning.pack_slabs, planning.slab_packing
    for tiled in (True, False):
        monkeypatch.setattr(planning, "slab_packing",
                            lambda res, use_mipmaps, t=tiled: pack(res, tiled=t and not use_mipmaps))
        for mode, per_vertex in (("FUSED", False), ("MULTIPASS", True)):
            settings.mode, settings.per_vertex = mode, per_vertex
            renderer.free_caches()
            images[tiled, mode], stats = render()
            res = [r for t in stats["targets"] if not t["skipped"] for r in t["resolutions"] if r]
            layers = pack(res, tiled).layers
            assert (layers < len(res)) == tiled, (tiled, layers, sorted(set(res)))
    for mode in ("FUSED", "MULTIPASS"):
        # a texture coordinate offset to its square rounds differently: bilinear weights
        # move by about 1e-4 of a texel
        diff = np.abs(images[True, mode] - images[False, mode])
        assert diff.max() < 1e-4 and diff.mean() < 1e-6, (mode, diff.max(), diff.mean())
    # a moved target is drawn again, the others copied from the cached set, square to square
    # (the wall's planes change, and so where the others' squares fall)
    import bpy
    monkeypatch.setattr(planning, "slab_packing", packing)
    settings.mode, settings.per_vertex = "FUSED", False
    # the cached set was laid out by the patched packing, which the real one does not match
    renderer.free_caches()
    render()
    wall = bpy.data.objects["Wall"]
    wall.scale.z, wall.location.z = 1.0, 0.5
    wall.scale.y = 2.5          # no longer flat: planes along R̄, more of them
    copied, stats = render()
    assert stats["sample_textures_drawn"] == ["Wall"], stats["sample_textures_drawn"]
    before, after = list(renderer._slab_cache.entries.values())[-2:]
    moved = [k for k in after.layers if k in before.layers and after.layers[k] != before.layers[k]]
    assert moved, "no copied target's squares moved: the test would not see a copy's offset"
    renderer.free_caches()
    fresh, _ = render()
    # drawn at another square, a slab drawn from E' rasterises its perspective a little
    # differently (1.7e-5 at most measured); a copy from the wrong square is off by far more
    diff = np.abs(copied - fresh)
    assert diff.max() < 1e-4 and diff.mean() < 1e-6, (diff.max(), diff.mean())


def test_more_slabs_than_the_layer_table_is_a_clear_error(demo):
    """Two boxes of 1024 planes each: 2048 slabs, over the renderer's table of 1024 rows
    (shaders.MAX_LAYERS), though their packed array would fit: the render says so and what
    to change, and draws nothing."""
    import bpy
    settings = demo.glossy_planes
    settings.max_planes, settings.d_pix = 1024, 1e-3
    with pytest.raises(RuntimeError, match="exceed the renderer's table of 1024; lower max_planes"):
        bpy.ops.glossy_planes.render()


def _draw_quad(sh, n: int, **uniforms) -> np.ndarray:
    """Shader `sh` (shaders.get) over an n × n RGBA32F target with these uniforms: (n, n, 4)."""
    import gpu
    from gpu_extras.batch import batch_for_shader
    from glossy_planes.gpu_passes import renderer, shaders
    out = gpu.types.GPUTexture((n, n), format="RGBA32F")
    fb = gpu.types.GPUFrameBuffer(color_slots=(out,))
    with fb.bind():
        gpu.state.viewport_set(0, 0, n, n)
        sh.bind().set(**uniforms)
        sh.draw(batch_for_shader(sh.gpu, "TRI_STRIP", {"pos": shaders.QUAD_STRIP}))
        return renderer.read_rgba(fb, n, n)


def _resolve(demo, src: np.ndarray, t_hit: np.ndarray, resolve_range: float, floor: float) -> np.ndarray:
    """The resolve shader on an (n, n, 4) reflection `src` on one flat surface (equal
    guides), the rays' nearest hit at t_hit (n, n): the resolved (n, n, 4)."""
    from glossy_planes.gpu_passes import renderer, shaders
    render()                                   # a GPU context exists from here on
    n = len(src)
    guide = np.zeros((n, n, 4), np.float32)
    guide[..., 2], guide[..., 3] = 1.0, 1.0    # one mirror direction, at distance 1
    hits = np.zeros((n, n, 4), np.float32)
    hits[..., 3] = t_hit
    tex = [renderer._data_texture(np.asarray(a, np.float32)) for a in (src, guide, hits)]
    return _draw_quad(shaders.get("resolve"), n, resolve_depth=shaders.RESOLVE_DEPTH,
                      resolve_sigma=shaders.RESOLVE_SIGMA, resolve_range=resolve_range,
                      resolve_floor=floor, src=tex[0], guide_tex=tex[1], use_footprint=1,
                      hit_tex=tex[2], pixel_angle=0.01, pixel_size=0.0)


def _resolve_edge(demo, t_left: float, t_right: float) -> np.ndarray:
    """The resolve on a 16 × 16 reflection whose left half is 1.0 and right half 0.6, with
    the rays' nearest hit at t_left and t_right: one row of the result."""
    from glossy_planes.gpu_passes import shaders
    n = 16
    src = np.ones((n, n, 4), np.float32)
    src[:, n // 2:, :3] = 0.6
    t_hit = np.where(np.arange(n) < n // 2, t_left, t_right)[None, :].repeat(n, axis=0)
    return _resolve(demo, src, t_hit, 1.0, shaders.RESOLVE_FLOOR)[n // 2, :, 0]


def test_resolve_keeps_a_glossy_tails_light(demo):
    """In a glossy tail a few of a pixel's 20 rays reach the object: pixels hold 0, 1/20,
    2/20 ... of its light at random. The resolve averages that noise (its spread falls) but
    must keep its mean: a colour term scaled by a dark pixel's own value alone rejects its lit
    neighbours as edges and darkens every tail (shaders.RESOLVE_FLOOR). Control: the old floor
    0.02 darkens this one by more than a tenth. (The floor is absolute: an object ten times
    brighter loses more, docs/tuning.md.)"""
    from glossy_planes.gpu_passes import shaders
    n, rays = 32, 20
    light = 0.25               # the object's light: a mid-grey target's, in scene radiance
    src = np.ones((n, n, 4), np.float32)
    src[..., :3] = (light / rays) * np.random.default_rng(3).binomial(rays, 0.12, (n, n))[..., None]
    resolve_range = shaders.resolve_range(rays)
    inner = (slice(4, -4), slice(4, -4), 0)
    mean, spread = float(src[inner].mean()), float(src[inner].std())
    got = _resolve(demo, src, np.full((n, n), 10.0), resolve_range, shaders.RESOLVE_FLOOR)
    assert got[inner].mean() > 0.95 * mean, (got[inner].mean(), mean)       # measured 0.966
    assert got[inner].std() < 0.4 * spread, (got[inner].std(), spread)      # 0.23
    old = _resolve(demo, src, np.full((n, n), 10.0), resolve_range, 0.02)
    assert old[inner].mean() < 0.9 * mean, (old[inner].mean(), mean)        # 0.878


def test_resolve_keeps_a_sharp_neighbour_out_of_a_soft_pixel(demo):
    """Among many objects a pixel whose rays meet only far things (a wide kernel) lies next
    to one whose rays meet a near object (a sharp reflection, a narrow kernel): the wide one
    may borrow from the sharp one only as far as the sharp one's own footprint reaches, so
    the near object's reflection is not smeared into its neighbours (the crowd's tails)."""
    row = _resolve_edge(demo, t_left=0.001, t_right=10.0)     # left sharp, right soft
    assert abs(row[8] - 0.6) < 0.01 and abs(row[7] - 1.0) < 0.01, row
    # control: both halves soft, so the kernel does blend across the edge here
    soft = _resolve_edge(demo, t_left=10.0, t_right=10.0)
    assert soft[8] > 0.65 and soft[7] < 0.95, soft


def _slab_read_t(monkeypatch, slab, sp, inv_qd, t0, t1) -> float:
    """shaders.SLAB_READ's slab_read_t on the GPU, for one set of arguments."""
    from glossy_planes.gpu_passes import shaders
    spec = shaders.ShaderSpec(
        (("VEC2", "pos"),), (("VEC4", "slab"), ("FLOAT", "sp"), ("FLOAT", "inv_qd"), ("FLOAT", "t0"),
                             ("FLOAT", "t1")), (),
        "void main() { gl_Position = vec4(pos, 0.0, 1.0); }",
        shaders.SLAB_READ + "void main() { fragColor = vec4(slab_read_t(slab, sp, inv_qd, t0, t1)); }")
    monkeypatch.setitem(shaders.SPECS, "test_slab_read", spec)
    monkeypatch.delitem(shaders._cache, "test_slab_read", raising=False)
    value = float(_draw_quad(shaders.get("test_slab_read"), 1, slab=slab, sp=sp, inv_qd=inv_qd,
                             t0=t0, t1=t1)[0, 0, 0])
    shaders._cache.pop("test_slab_read", None)
    return value


def test_a_slab_is_read_where_the_ray_is(demo, monkeypatch):
    """A slab ahead of the surface point is read where the ray crosses its content's depth;
    one the point lies in, at the middle of the ray's own part of it: its texture also shows
    what lies behind the point, where the ray never goes (a floor among a crowd of boxes lies
    in their slabs everywhere)."""
    render()                                   # a GPU context exists from here on
    # slab [1, 2] along R̄, its content read at 1.5; the ray moves 0.5 along R̄ per unit of t
    ahead = _slab_read_t(monkeypatch, (1.0, 2.0, 64.0, 1.5), 0.0, 2.0, 2.0, 4.0)
    assert abs(ahead - 3.0) < 1e-6, ahead
    face = _slab_read_t(monkeypatch, (1.0, 2.0, 64.0, 1.9), 0.0, 2.0, 2.0, 4.0)   # a face at 1.9
    assert abs(face - 3.8) < 1e-6, face
    # the point at 1.2, inside the slab: the ray's part is t in [0, 1.6]; the middle 1.5 lies
    # ahead of it, at t = 0.6, but the ray's own part's middle is t = 0.8
    inside = _slab_read_t(monkeypatch, (1.0, 2.0, 64.0, 1.5), 1.2, 2.0, 0.0, 1.6)
    assert abs(inside - 0.8) < 1e-6, inside
    # the point at 1.8, past the slab's middle: not at the point itself (t = 0)
    late = _slab_read_t(monkeypatch, (1.0, 2.0, 64.0, 1.5), 1.8, 2.0, 0.0, 0.4)
    assert abs(late - 0.2) < 1e-6, late


def _composite_of_a_checker(demo, monkeypatch, trace_step: int, rays: int = 0) -> np.ndarray:
    """The demo composited at antialiasing 3 with its floor's reflection replaced by a
    one-texel checker of 1 and 0 (alpha 1) at the reflection's own size (the pixel (x, y)
    from the top is on where x + y is odd; `rays` the floor's ray count, 0: the preset's):
    the bottom rows, which see only the floor, of the red channel, columns 8 on."""
    import bpy
    from glossy_planes.core import presets
    from glossy_planes.gpu_passes import renderer
    from glossy_planes.operators import pipeline, scene_reader
    real = renderer.pass_resolve

    def checker(frame):
        real(frame)
        w, h = frame.trace_size
        pix = np.ones((h, w, 4), np.float32)
        on = (np.arange(h)[:, None] + np.arange(w)[None, :]) % 2       # rows from the top
        pix[..., :3] = on[::-1, :, None]                                 # the texture's from the bottom
        for name in frame.reflection:
            frame.reflection[name] = frame.scope.keep(renderer._data_texture(pix))
    monkeypatch.setattr(renderer, "pass_resolve", checker)
    pipeline.ensure_gpu_context(demo)
    arrays = scene_reader.read_scene(demo, bpy.context.evaluated_depsgraph_get())
    s, mode, _ = presets.preset("default", pipeline.settings_for(demo), arrays.camera.pixel_angle)
    if rays:
        s = dataclasses.replace(s, max_rays=rays)
    img, _ = pipeline.render_arrays(arrays, s, mode, supersample=3, trace_step=trace_step)
    return img[-12:, 8:-8, 0]


def test_each_pixel_shows_its_own_reflection(demo, monkeypatch):
    """The reflection of a lobe sampled per pixel is computed once per pixel; every
    antialiasing sample of a floor pixel must take that pixel's own value, as Mitsuba's box
    filter averages the pixel's area alone. Read bilinearly at the samples' positions, a
    one-pixel checker comes out as grey (a contact's glossy reflection was a pixel wider).
    Control: a draft's reflection, at one texel per 2 × 2 pixels, is still interpolated (as a
    mirror's single ray is: tests/test_cycles_oracle.py)."""
    height = demo.render.resolution_y

    def off_over_on(rows):
        """The pixels the checker has off over those it has on, in its own phase."""
        y, x = np.mgrid[height - rows.shape[0]:height, 8:8 + rows.shape[1]]
        on = (x + y) % 2 == 1
        return rows[~on].max() / rows[on].min()
    assert off_over_on(_composite_of_a_checker(demo, monkeypatch, 1)) < 1e-3
    # interpolated, each sample mixes its neighbours: 0.375 / 0.625 of a pixel-wide checker
    assert off_over_on(_composite_of_a_checker(demo, monkeypatch, 2)) > 0.3
    # a mirror's single ray is interpolated too: its sharp edges are point samples
    assert off_over_on(_composite_of_a_checker(demo, monkeypatch, 1, rays=1)) > 0.3


def test_a_slab_draws_only_the_meshes_that_reach_it(addon):
    """A stack's slab draws the meshes whose box meets its depth range along the stack's
    axis (the rest its projection clips); a mesh whose box is unknown or not finite is
    drawn into every slab."""
    from types import SimpleNamespace
    from glossy_planes.gpu_passes.renderer import _StackReach
    boxes = {"near": (np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0])),
             "far": (np.array([0.0, 0.0, 4.0]), np.array([1.0, 1.0, 5.0])),
             "long": (np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 5.0])),
             "broken": (np.array([0.0, np.nan, 0.0]), np.array([1.0, 1.0, 1.0]))}
    d = np.array([0.0, 0.6, 0.8])            # depth = 0.6 y + 0.8 z about the centre
    reach = _StackReach(SimpleNamespace(bounds=boxes), ["near", "far", "long", "unknown", "broken"],
                        np.array([0.5, 0.5, 2.5]), d)
    # on d about the centre: near spans [-2.3, -0.9], far [0.9, 2.3], long [-2.3, 2.3];
    # unknown and broken (a non-finite corner) reach every slab
    assert reach.reaching(-3.0, -2.4) == ["unknown", "broken"]
    assert reach.reaching(-1.0, -0.5) == ["near", "long", "unknown", "broken"]
    assert reach.reaching(-0.8, 0.8) == ["long", "unknown", "broken"]
    assert reach.reaching(2.0, 3.0) == ["far", "long", "unknown", "broken"]
    assert reach.reaching(2.4, 3.0) == ["unknown", "broken"]


def test_rays_test_only_the_stacks_whose_box_the_lobe_reaches(bpy_empty, monkeypatch):
    """A mirror ball over a ground cut into parts: the parts' bounding spheres hold the
    narrow lobe of nearly every ball pixel that looks down, their boxes few of them. A
    pixel's rays test only the stacks whose box, grown by the cone's radius, its lobe's axis
    meets (shaders.lobe_targets), and the image is the one the spheres alone give: the box
    test leaves out nothing a ray could hit."""
    import bpy
    from glossy_planes.gpu_passes import layout, renderer
    from agreement_scenes import mirror_ball_scene
    mirror_ball_scene(bpy, 96, post=False)
    boxed, stats = render()
    assert any(n.startswith("cut into compact parts: Ground") for n in stats["notes"]), stats["notes"]

    def spheres_only(real):
        def head(rows, j, t, *rest):
            real(rows, j, t, *rest)
            layout.TARGETS.set(rows, j, "BOX_LO", np.full(3, -1e30))
            layout.TARGETS.set(rows, j, "BOX_HI", np.full(3, 1e30))
        return head
    # measured: 0 difference but for the order the nearest hits are composited in (1e-7)
    near, far = _same_image_less_work(monkeypatch, renderer, "_set_target_head", spheres_only,
                                      boxed, stats, "targets_mean", 1e-5)
    print("stacks in reach per ball pixel: boxes", near, "spheres", far)
    assert near < 0.6 * far, (near, far)


def _same_image_less_work(monkeypatch, module, name, without, image, stats, count, tolerance):
    """Render again with module.name replaced by without(module.name) (the saving turned
    off); the image must stay within `tolerance`, and the slab reads with it. Returns the
    reads_per_pixel `count` with the saving and without."""
    monkeypatch.setattr(module, name, without(getattr(module, name)))
    other, plain = render()
    assert np.abs(image - other).max() < tolerance
    assert stats["reads_per_pixel"]["mean"] <= plain["reads_per_pixel"]["mean"]
    return stats["reads_per_pixel"][count], plain["reads_per_pixel"][count]


def test_rays_walk_only_the_slabs_their_cells_hold(bpy_empty, monkeypatch):
    """Thirty-six boxes on a floor share slab stacks (more targets than a pass takes): a
    stack's slabs each hold a band of its boxes, so a ray's uv, which moves little across
    the stack, lies in few slabs' rectangles. It walks only the slabs whose rectangles reach
    the grid cells its uv crosses (layout.SLAB_GRID), and the image is the one the whole
    run gives: the grid leaves out no slab a ray reads."""
    import bpy
    from glossy_planes.gpu_passes import layout, renderer
    from agreement_scenes import _camera, _finish, _floor, _world
    from glossy_planes.operators.scene_builders import target_box
    scene = bpy.context.scene
    _floor(bpy, 12.0, 200.0)
    rng = np.random.default_rng(3)
    for k in range(36):
        x, y = (k % 6 - 2.5) * 1.1 + rng.uniform(-0.2, 0.2), (k // 6 - 2.0) * 1.1 + rng.uniform(-0.2, 0.2)
        target_box(f"B{k}", (x, y, 0.15), (0.3, 0.3, 0.3), tuple(rng.uniform(0.2, 0.9, 3)))
    _camera(bpy, scene, (0.0, -7.0, 2.5), (0.0, 0.5, 0.0), 35.0)
    _world(bpy, scene, (0.3, 0.35, 0.4))
    _finish(bpy, scene, 96)
    gridded, stats = render()
    assert any("grouped into" in n for n in stats["notes"]), stats["notes"]

    def whole_run(real):           # every slab in every cell
        return lambda rows, j, union, rects_of: real(rows, j, union, [(r, (0.0, 0.0, 1.0, 1.0)) for r, _ in rects_of])
    near, far = _same_image_less_work(monkeypatch, renderer, "_slab_grid", whole_run, gridded, stats,
                                      "steps_mean", 1e-6)
    print("slab steps per floor pixel: grid", near, "whole run", far)
    assert near < 0.8 * far, (near, far)
