"""Mitsuba ground truth: Phong plugin, scene export, conventions, standalone script.

Mitsuba 3.9.1 is a pinned requirement, so nothing here is skipped when it is missing: a
missing Mitsuba is a failure.
"""
import math
import os
import stat
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from core.envmap import envmap_direction  # noqa: E402
from core.lights import Lighting  # noqa: E402
from core.scene_arrays import (ROLE_OTHER, ROLE_REFLECTOR, ROLE_TARGET,  # noqa: E402
                               CameraArrays, MeshArrays, SceneArrays, WorldArrays,
                               envmap_lookup_direction)
from groundtruth import mitsuba_scene as ms  # noqa: E402
from groundtruth import reference  # noqa: E402



# --------------------------------------------------------------------------- helpers
@pytest.fixture(scope="module")
def mi():
    """Mitsuba in llvm_ad_rgb with the plugin registered (the variant reference.py uses)."""
    reference.configure()
    import mitsuba
    from groundtruth import phong_plugin
    status = reference.mitsuba_status()
    assert status.ok, status.message
    mitsuba.set_variant("llvm_ad_rgb")
    phong_plugin.register()
    phong_plugin.register()  # idempotent
    return mitsuba


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """Camera-to-world rotation, camera looking along -Z, +Y up (CameraArrays)."""
    f = np.subtract(target, eye).astype(float)
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    return np.stack([r, u, -f], axis=1)


def quad(center, normal, size, name="quad", role=ROLE_TARGET, color=(1.0, 1.0, 1.0),
         colors=None, uvs=False, texture=None, **kw):
    """Two corner-split triangles, counter-clockwise seen from the side `normal` points to.
    For normal +Z the quad's u axis is +X and its v axis +Y."""
    n = np.asarray(normal, float)
    n /= np.linalg.norm(n)
    a = np.array([0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    t = np.cross(a, n)
    t /= np.linalg.norm(t)
    b = np.cross(n, t)
    h = size / 2.0
    c = np.asarray(center, float)
    corners = {k: c + h * (sx * t + sy * b) for k, (sx, sy) in
               {"00": (-1, -1), "10": (1, -1), "11": (1, 1), "01": (-1, 1)}.items()}
    order = ["00", "10", "11", "00", "11", "01"]
    pos = np.array([corners[k] for k in order])
    uv = np.array([[float(k[0]), float(k[1])] for k in order], np.float32)
    if colors is None:
        colors = np.tile(np.asarray(color, np.float32), (6, 1))
    return MeshArrays(name=name, role=role, positions=pos,
                      normals=np.tile(n.astype(np.float32), (6, 1)),
                      colors=np.asarray(colors, np.float32),
                      uvs=uv if uvs else None, texture=texture, **kw)


def pinhole(cam, points):
    """World points -> (x right, y down from the top row) continuous pixel coordinates."""
    c = (np.atleast_2d(points) - cam.eye) @ cam.rotation   # = R^T (p - eye)
    t = math.tan(cam.fov_y / 2.0)
    xn = c[:, 0] / -c[:, 2] / (t * cam.aspect)
    yn = c[:, 1] / -c[:, 2] / t
    return np.stack([(xn + 1) / 2 * cam.width, (1 - yn) / 2 * cam.height], axis=1)


def centroid(weights):
    h, w = weights.shape
    ys, xs = np.mgrid[0:h, 0:w]
    s = weights.sum()
    return np.array([(xs * weights).sum() / s + 0.5, (ys * weights).sum() / s + 0.5])


def render(scene, directory, spp, seed=0):
    ms.export_scene(scene, directory, spp=spp)
    return reference.render_reference(directory, spp, seed=seed)


# --------------------------------------------------------------------------- plugin
def _bsdf(mi, shine, tint=(1.0, 1.0, 1.0)):
    return mi.load_dict({"type": "glossy_planes_phong", "shine": float(shine),
                         "tint": {"type": "rgb", "value": list(tint)}})


def _si(mi, wi, n):
    import drjit as dr
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    wi = np.asarray(wi, float) / np.linalg.norm(wi)
    si.wi = mi.Vector3f(float(wi[0]), float(wi[1]), float(wi[2]))
    return si, wi


def _sample(mi, shine, wi, n, seed=0):
    bsdf = _bsdf(mi, shine)
    si, wi = _si(mi, wi, n)
    rng = np.random.default_rng(seed)
    ctx = mi.BSDFContext()
    bs, w = bsdf.sample(ctx, si, mi.Float(rng.random(n)),
                        mi.Point2f(rng.random(n), rng.random(n)))
    wo = np.array(bs.wo, dtype=np.float64).T.reshape(n, 3)
    return bsdf, si, wi, wo, np.array(bs.pdf, np.float64).ravel(), \
        np.array(w, np.float64).T.reshape(n, 3)


def _chi2_upper(k, z=3.719):
    """Wilson-Hilferty approximation of the chi-square quantile (z = 3.719: p = 1e-4)."""
    return k * (1 - 2 / (9 * k) + z * math.sqrt(2 / (9 * k))) ** 3


@pytest.mark.parametrize("shine", [0.0, 1.0, 10.0, 1000.0, 1e6])
def test_sampling_matches_lobe_pdf(mi, shine):
    """Histogram of sampled (cos alpha, phi) in equal-probability bins of the lobe
    (shine+1)/(2 pi) cos^shine alpha around the mirror direction: chi-square."""
    n, kb, mb = 256_000, 16, 16
    wi = (0.3, -0.2, 0.8)
    _, _, wi_u, wo, pdf, _ = _sample(mi, shine, wi, n, seed=int(shine) % 97)
    p = np.array([-wi_u[0], -wi_u[1], wi_u[2]])
    h = 0.5 * np.sum((wo - p) ** 2, axis=1)                   # 1 - cos(alpha), precise
    u = np.exp((shine + 1.0) * np.log1p(-np.minimum(h, 1 - 1e-12)))  # CDF: uniform
    t1 = np.cross([0.0, 0.0, 1.0], p)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(p, t1)
    phi = np.arctan2(wo @ t2, wo @ t1) % (2 * np.pi)
    hist, _, _ = np.histogram2d(u, phi, bins=[kb, mb], range=[[0, 1], [0, 2 * np.pi]])
    expected = n / (kb * mb)
    chi2 = float(((hist - expected) ** 2 / expected).sum())
    assert chi2 < _chi2_upper(kb * mb - 1), (shine, chi2)
    assert np.all(np.isfinite(wo)) and np.allclose(np.linalg.norm(wo, axis=1), 1, atol=1e-5)
    # the returned pdf is the lobe density at the sampled direction
    cos_n = np.exp(shine * np.log1p(-np.minimum(h, 1 - 1e-12)))
    lobe = (shine + 1) / (2 * np.pi) * cos_n
    rel = np.abs(pdf - lobe) / lobe
    assert np.median(rel) < 1e-3 and (shine >= 1e5 or np.percentile(rel, 99) < 1e-2)


@pytest.mark.parametrize("shine", [1.0, 10.0, 100.0])
def test_pdf_eval_consistent_and_normalised(mi, shine):
    """pdf() agrees with the sampled pdf, eval() = tint * pdf above the horizon, and the
    integral of pdf over the sphere equals the fraction of samples above the horizon."""
    tint = (0.9, 0.5, 0.25)
    n = 200_000
    bsdf, si, wi, wo, pdf_s, weight = _sample(mi, shine, (0.5, 0.1, 0.5), n, seed=3)
    ctx = mi.BSDFContext()
    above = wo[:, 2] > 0
    pdf_q = np.array(bsdf.pdf(ctx, si, mi.Vector3f(*wo.T.astype(np.float32))), float).ravel()
    np.testing.assert_allclose(pdf_q[above], pdf_s[above], rtol=2e-3)
    assert np.all(pdf_q[~above] == 0)
    assert np.all(weight[~above] == 0) and np.allclose(weight[above], 1.0)
    # normalisation: uniform sphere estimator of the integral of pdf (above the horizon)
    tb = _bsdf(mi, shine, tint)
    rng = np.random.default_rng(5)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    val, pdf_u = tb.eval_pdf(ctx, si, mi.Vector3f(*d.T.astype(np.float32)))
    val = np.array(val, float).T.reshape(n, 3)
    pdf_u = np.array(pdf_u, float).ravel()
    integral = pdf_u.mean() * 4 * np.pi
    err = pdf_u.std() * 4 * np.pi / math.sqrt(n)
    assert abs(integral - above.mean()) < 5 * err + 2e-3, (integral, above.mean())
    np.testing.assert_allclose(val, pdf_u[:, None] * np.array(tint), rtol=1e-5, atol=1e-6)
    ev = np.array(tb.eval(ctx, si, mi.Vector3f(*d.T.astype(np.float32))), float).T
    np.testing.assert_allclose(ev, val, rtol=1e-6, atol=1e-7)


def test_principled_reflector_fresnel_and_diffuse_part(mi):
    """metallic 0, f0 0.04: the lobe's sample weight is Schlick's F at the view angle (f0
    head-on, towards 1 at grazing), the diffuse component (1) evaluates (1 - F) tint / pi
    cos, and metallic 1 is the lobe alone, tinted, with no diffuse component."""
    tint = (0.5, 0.6, 0.7)
    b = mi.load_dict({"type": "glossy_planes_phong", "shine": 100.0, "metallic": 0.0, "f0": 0.04,
                      "tint": {"type": "rgb", "value": list(tint)}})
    ctx = mi.BSDFContext()
    diffuse = mi.BSDFContext()
    diffuse.component = 1
    for wi, F in (((0.0, 0.0, 1.0), 0.04), ((0.8, 0.0, 0.6), 0.04 + 0.96 * 0.4 ** 5)):
        si, _ = _si(mi, wi, 1)
        _, w = b.sample(ctx, si, mi.Float(0.5), mi.Point2f(0.0, 0.0))
        assert np.allclose(np.array(w).ravel(), F, rtol=1e-4), (wi, np.array(w).ravel(), F)
        f = np.array(b.eval(diffuse, si, mi.Vector3f(0.0, 0.6, 0.8))).ravel()
        assert np.allclose(f, (1 - F) * np.array(tint) / math.pi * 0.8, rtol=1e-4), f
    assert mi.has_flag(b.flags(), mi.BSDFFlags.DiffuseReflection)
    metal = _bsdf(mi, 100.0, tint)
    assert not mi.has_flag(metal.flags(), mi.BSDFFlags.DiffuseReflection)
    si, _ = _si(mi, (0.8, 0.0, 0.6), 1)
    _, w = metal.sample(ctx, si, mi.Float(0.5), mi.Point2f(0.0, 0.0))
    assert np.allclose(np.array(w).ravel(), tint, rtol=1e-5)
    assert np.allclose(np.array(metal.eval(diffuse, si, mi.Vector3f(0.0, 0.6, 0.8))), 0.0)


def test_zero_below_horizon_and_back_side(mi):
    bsdf = _bsdf(mi, 10.0)
    ctx = mi.BSDFContext()
    si, _ = _si(mi, (0.2, 0.1, 0.9), 4)
    below = mi.Vector3f([0.0, 0.3, -0.2, 0.9], [0.0, 0.1, 0.5, 0.0], [-1.0, -0.5, -0.1, -1e-4])
    assert np.all(np.array(bsdf.eval(ctx, si, below)) == 0)
    assert np.all(np.array(bsdf.pdf(ctx, si, below)) == 0)
    v, p = bsdf.eval_pdf(ctx, si, below)
    assert np.all(np.array(v) == 0) and np.all(np.array(p) == 0)
    # wi below the surface (back side): nothing at all
    si_b, _ = _si(mi, (0.2, 0.1, -0.9), 4)
    up = mi.Vector3f([-0.2, 0.0, 0.1, 0.0], [-0.1, 0.0, 0.2, 0.0], [0.9, 1.0, 0.9, 1.0])
    assert np.all(np.array(bsdf.eval(ctx, si_b, up)) == 0)
    assert np.all(np.array(bsdf.pdf(ctx, si_b, up)) == 0)
    _, _, _, _, pdf, w = _sample(mi, 10.0, (0.2, 0.1, -0.9), 64)
    assert np.all(w == 0)
    # flags
    f = bsdf.flags()
    assert f & int(mi.BSDFFlags.GlossyReflection) and f & int(mi.BSDFFlags.FrontSide)
    assert not f & int(mi.BSDFFlags.Transmission) and not f & int(mi.BSDFFlags.Diffuse)
    assert "shine" in str(bsdf) and "tint" in str(bsdf)
    params = mi.traverse(bsdf)
    assert "shine" in params and "tint" in params


@pytest.mark.parametrize("shine", [0.0, 1e7, float("inf")])
def test_extreme_shine_finite(mi, shine):
    ctx = mi.BSDFContext()
    for wi in [(0.0, 0.0, 1.0), (0.7, 0.1, 1e-4), (0.3, -0.3, 0.5)]:
        bsdf, si, wi_u, wo, pdf, w = _sample(mi, shine, wi, 4096, seed=1)
        assert np.all(np.isfinite(wo)) and np.all(np.isfinite(pdf)) and np.all(np.isfinite(w))
        assert np.all(pdf > 0)
        v, p = bsdf.eval_pdf(ctx, si, mi.Vector3f(*wo.T.astype(np.float32)))
        assert np.all(np.isfinite(np.array(v))) and np.all(np.isfinite(np.array(p)))
        mirror = np.array([-wi_u[0], -wi_u[1], wi_u[2]])
        exact = _si(mi, wi, 1)[0]
        pm = float(np.array(bsdf.pdf(ctx, exact, mi.Vector3f(*map(float, mirror))))[0])
        assert np.isfinite(pm) and pm > 0
        if shine > 1e6:   # the whole lobe lies within ~1e-3 rad of the mirror direction
            assert np.max(np.arccos(np.clip(wo @ mirror, -1, 1))) < 5e-3
            assert pm == pytest.approx((1e7 + 1) / (2 * np.pi), rel=0.3)


# --------------------------------------------------------------------------- furnace
@pytest.mark.parametrize("shine,tilt", [(1.0, 0.0), (10.0, 0.0), (10.0, 30.0), (100.0, 0.0),
                                        (100.0, 45.0), (1e4, 30.0), (1e7, 0.0)])
def test_white_furnace(mi, tmp_path, shine, tilt):
    """White lobe under a constant white world: every pixel ~ 1 (the whole lobe above the
    horizon for these incidences). Through export_scene -> scene.xml -> path tracer."""
    t = math.radians(tilt)
    eye = np.array([0.0, -6.0 * math.sin(t), 6.0 * math.cos(t)])
    up = (0.0, 1.0, 0.0) if tilt == 0 else (0.0, 0.0, 1.0)
    cam = CameraArrays(eye=eye, rotation=look_at(eye, (0, 0, 0), up), fov_y=math.radians(6),
                       width=16, height=16)
    tint = np.array([0.8, 0.5, 0.2], np.float32)
    floor = quad((0, 0, 0), (0, 0, 1), 40.0, "floor", ROLE_REFLECTOR, shine=shine, tint=tint)
    white = quad((0, 0, 0), (0, 0, 1), 40.0, "floor", ROLE_REFLECTOR, shine=shine)
    spp = 64
    world = WorldArrays(color=np.ones(3, np.float32))
    img = render(SceneArrays(cam, world, [white]), tmp_path / "w", spp)
    assert img.shape == (16, 16, 3) and img.dtype == np.float32
    mean = img.mean()
    sigma = img.std() / math.sqrt(img[..., 0].size) + 1e-4
    print("furnace shine=%g tilt=%g: mean %.5f (pixel std %.4f)" % (shine, tilt, mean,
                                                                     img.std()))
    assert abs(mean - 1.0) < max(5 * sigma, 4e-3), (mean, sigma)
    img = render(SceneArrays(cam, world, [floor]), tmp_path / "t", spp)
    np.testing.assert_allclose(img.reshape(-1, 3).mean(0), tint, rtol=1e-2)


# --------------------------------------------------------------------------- conventions
@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.3, -0.2)])
def test_camera_convention(mi, tmp_path, offset):
    """Tiny emitting quads (red, green, blue) at known world points land on the pixels a
    pinhole projection with CameraArrays gives (row 0 = top), for a tilted, rolled camera,
    and with a lens shift (the off-centre frustum) too."""
    eye = np.array([3.0, -4.0, 2.0])
    rot = look_at(eye, (0.5, 0.2, 0.3), up=(0.2, 0.1, 1.0))
    cam = CameraArrays(eye=eye, rotation=rot, fov_y=math.radians(40), width=64, height=48,
                       frustum_offset=offset)
    pts = [eye - 5 * rot[:, 2] + 1.2 * rot[:, 0] + 0.9 * rot[:, 1],     # upper right
           eye - 6 * rot[:, 2] - 1.9 * rot[:, 0] + 0.3 * rot[:, 1],     # left
           eye - 4 * rot[:, 2] + 0.2 * rot[:, 0] - 1.1 * rot[:, 1]]     # lower
    meshes = []
    for i, p in enumerate(pts):
        color = np.zeros(3)
        color[i] = 1.0
        size = 0.3 * np.linalg.norm(p - eye) / 5
        meshes.append(quad(p, eye - p, size, "dot%d" % i, ROLE_TARGET, color=color))
    img = render(SceneArrays(cam, WorldArrays(), meshes), tmp_path / "cam", 16)
    from core import camera as core_camera
    expected = core_camera.project_to_pixel(np.array(pts), cam)
    # the image centre looks along (offset_x tan(fov_x/2), offset_y tan(fov_y/2), -1): the
    # points move by the offset times half the frame, in pixels (y down)
    shift = np.array([-offset[0] * 32, offset[1] * 24])
    np.testing.assert_allclose(expected, pinhole(cam, np.array(pts)) + shift, atol=1e-9)
    for i in range(3):
        got = centroid(img[..., i])
        assert np.linalg.norm(got - expected[i]) < 0.5, (i, got, expected[i])
    # sanity of the fixture: upper right really is in the upper right (row 0 = top)
    assert expected[0][0] > 24 and expected[0][1] < 24
    to_world = ms.camera_to_world(cam)
    assert np.isclose(np.linalg.det(to_world[:3, :3]), 1.0)


@pytest.mark.parametrize("offset,pixel_aspect", [((0.0, 0.0), 1.0), ((0.3, -0.2), 1.0),
                                                 ((0.3, -0.2), 1.25)])
def test_orthographic_camera_convention(mi, tmp_path, offset, pixel_aspect):
    """An orthographic camera: quads at known points land where core.camera puts them, an
    image ortho_height high whose centre moves by the offset times half the frame, at any
    depth, in Mitsuba's `orthographic` sensor too (ms.ortho_to_world), with square pixels
    or not (a pixel 1.25 times as wide as high: the frame is 1.25 times as wide)."""
    eye = np.array([3.0, -4.0, 2.0])
    rot = look_at(eye, (0.5, 0.2, 0.3), up=(0.2, 0.1, 1.0))
    cam = CameraArrays(eye=eye, rotation=rot, fov_y=0.0, width=64, height=48,
                       frustum_offset=offset, ortho_height=3.0, pixel_aspect=pixel_aspect)
    local = np.array([(1.2, 0.9, -5.0), (-1.0, 0.3, -9.0), (0.2, -1.1, -4.0)])
    pts = [eye + rot @ c for c in local]
    meshes = []
    for i, p in enumerate(pts):
        color = np.zeros(3)
        color[i] = 1.0
        meshes.append(quad(p, rot[:, 2], 0.25, "dot%d" % i, ROLE_TARGET, color=color))
    img = render(SceneArrays(cam, WorldArrays(), meshes), tmp_path / "cam", 16)
    from core import camera as core_camera
    expected = core_camera.project_to_pixel(np.array(pts), cam)
    width = 3.0 * 64 * pixel_aspect / 48
    closed = np.stack([(local[:, 0] / width + 0.5 - offset[0] / 2) * 64,
                       (0.5 - local[:, 1] / 3.0 + offset[1] / 2) * 48], axis=1)
    np.testing.assert_allclose(expected, closed, atol=1e-9)
    for i in range(3):
        got = centroid(img[..., i])
        assert np.linalg.norm(got - expected[i]) < 0.5, (i, got, expected[i])


def test_perspective_non_square_pixels_are_refused_before_writing(tmp_path):
    """Mitsuba's perspective sensor has square pixels (and refuses a scaled to_world): such a
    camera is named before any file is written, not exported stretched."""
    cam = CameraArrays(eye=np.zeros(3), rotation=np.eye(3), fov_y=0.8, width=64, height=48,
                       pixel_aspect=2.0)
    out = tmp_path / "out"
    with pytest.raises(ms.UnsupportedCamera, match="Pixel Aspect is 2:1"):
        ms.export_scene(SceneArrays(cam, WorldArrays(), [quad(np.array([0, 0, -3.0]),
                        np.array([0, 0, 1.0]), 0.5, "q", ROLE_TARGET)]), out)
    assert not out.exists() or not any(out.iterdir())


def _blender_env_bilinear(env, d):
    """Blender/GL lookup: texel centres at ((j+.5)/W, (i+.5)/H), row 0 = bottom, u wraps,
    v clamps."""
    h, w = env.shape[:2]
    u, v = envmap_lookup_direction(d)
    x = u * w - 0.5
    y = np.clip(v * h - 0.5, 0, h - 1)
    x0 = np.floor(x).astype(int)
    y0 = np.minimum(np.floor(y).astype(int), h - 1)
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    y1 = np.minimum(y0 + 1, h - 1)
    xa, xb = x0 % w, (x0 + 1) % w
    return ((env[y0, xa] * (1 - fx) + env[y0, xb] * fx) * (1 - fy)
            + (env[y1, xa] * (1 - fx) + env[y1, xb] * fx) * fy)


def test_envmap_lookup_matches_blender(mi, tmp_path):
    """Mitsuba's envmap (as exported) returns Blender's bilinear value for any direction."""
    import drjit as dr
    rng = np.random.default_rng(7)
    env = rng.random((12, 24, 3)).astype(np.float32)
    cam = CameraArrays(eye=np.zeros(3), rotation=np.eye(3), fov_y=1.0, width=8, height=8)
    ms.export_scene(SceneArrays(cam, WorldArrays(envmap=env, strength=1.5), []), tmp_path)
    scene = mi.load_file(str(tmp_path / "scene.xml"))
    emitter = scene.emitters()[0]
    d = rng.normal(size=(5000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = mi.Vector3f(*(-d).T.astype(np.float32))
    got = np.array(emitter.eval(si), float).T
    want = 1.5 * _blender_env_bilinear(env.astype(float), d)
    assert np.abs(got - want).max() < 1e-4


def test_envmap_render_direction(mi, tmp_path):
    """One bright texel block in the envmap shows up where its direction projects."""
    h, w = 32, 64
    env = np.full((h, w, 3), 0.01, np.float32)
    rows, cols = slice(19, 21), slice(40, 42)       # row 0 = bottom (Blender)
    env[rows, cols] = 50.0
    u, v = 41.0 / w, 20.0 / h                       # centre of the block (texel corners)
    d = envmap_direction(u, v)
    assert np.allclose(envmap_lookup_direction(d[None]), ([u], [v]))
    look = d + np.array([0.08, -0.05, 0.06])        # not dead centre
    cam = CameraArrays(eye=np.zeros(3), rotation=look_at(np.zeros(3), look),
                       fov_y=math.radians(50), width=64, height=64)
    img = render(SceneArrays(cam, WorldArrays(envmap=env), []), tmp_path, 16)
    bright = img[..., 0] > 10.0
    assert bright.sum() > 4
    got = centroid(bright.astype(float))
    want = pinhole(cam, (cam.eye + d)[None])[0]
    assert np.linalg.norm(got - want) < 1.5, (got, want)


def test_textured_target_orientation(mi, tmp_path):
    """Texture row 0 = bottom and Blender UVs (v = 0 at the bottom) appear upright; the
    bitmap is raw (linear values, no sRGB decoding)."""
    tex = np.zeros((8, 8, 4), np.float32)
    tex[:4, :, 0] = 0.25        # bottom half red
    tex[4:, :, 1] = 0.5         # top half green
    tex[:, :2, 2] = 1.0         # left columns blue
    cam = CameraArrays(eye=np.array([0, 0, 5.0]), rotation=np.eye(3),
                       fov_y=math.radians(20), width=32, height=32)
    m = quad((0, 0, 0), (0, 0, 1), 1.6, "tex", ROLE_OTHER, uvs=True, texture=tex)
    img = render(SceneArrays(cam, WorldArrays(), [m]), tmp_path, 16)
    top, bottom = img[4:10, 8:24], img[22:28, 8:24]
    assert top[..., 1].mean() == pytest.approx(0.5, abs=0.02) and top[..., 0].max() < 0.02
    assert bottom[..., 0].mean() == pytest.approx(0.25, abs=0.01)
    assert bottom[..., 1].max() < 0.02
    assert img[10:22, 6:9, 2].mean() > 0.5 and img[10:22, 15:17, 2].max() < 0.05


def test_ply_roundtrip_vertex_color(mi, tmp_path):
    rng = np.random.default_rng(2)
    t = 6
    pos = rng.normal(size=(3 * t, 3))
    nrm = rng.normal(size=(3 * t, 3)).astype(np.float32)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm[4] = 0.0                                   # unknown: replaced by the face normal
    col = rng.random((3 * t, 3)).astype(np.float32) * 3
    uv = rng.random((3 * t, 2)).astype(np.float32)
    path = tmp_path / "m.ply"
    ms.write_ply(path, pos, nrm, col, uv)
    with open(path, "rb") as f:
        head = f.read(400)
    assert head.startswith(b"ply\nformat binary_little_endian 1.0\n")
    mesh = mi.load_dict({"type": "ply", "filename": str(path)})
    params = mi.traverse(mesh)
    assert mesh.vertex_count() == 3 * t and mesh.face_count() == t
    np.testing.assert_allclose(np.array(params["vertex_positions"]).reshape(-1, 3), pos,
                               rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(np.array(params["faces"]).reshape(-1, 3),
                                  np.arange(3 * t).reshape(-1, 3))
    got_n = np.array(params["vertex_normals"]).reshape(-1, 3)
    keep = np.ones(3 * t, bool)
    keep[4] = False
    np.testing.assert_allclose(got_n[keep], nrm[keep], atol=1e-5)
    tri = pos[3:6]
    fn = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    np.testing.assert_allclose(got_n[4], fn / np.linalg.norm(fn), atol=1e-5)
    np.testing.assert_allclose(np.array(params["vertex_texcoords"]).reshape(-1, 2)[:, 0],
                               uv[:, 0], atol=1e-6)
    np.testing.assert_allclose(np.array(params["vertex_texcoords"]).reshape(-1, 2)[:, 1],
                               1 - uv[:, 1], atol=1e-6)
    np.testing.assert_allclose(np.array(params["vertex_color"]).reshape(-1, 3), col,
                               rtol=1e-6)
    # a mesh_attribute texture reads the colours (barycentric interpolation)
    scene = mi.load_dict({"type": "scene", "m": {
        "type": "ply", "filename": str(path),
        "bsdf": {"type": "diffuse",
                 "reflectance": {"type": "mesh_attribute", "name": "vertex_color"}}}})
    tris = pos.reshape(-1, 3, 3)
    bary = np.array([0.2, 0.5, 0.3])
    target = np.einsum("k,tkd->td", bary, tris)
    fnormals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    fnormals /= np.linalg.norm(fnormals, axis=1, keepdims=True)
    origin = target + 1e-3 * fnormals
    ray = mi.Ray3f(mi.Point3f(*origin.T.astype(np.float32)),
                   mi.Vector3f(*(-fnormals).T.astype(np.float32)))
    si = scene.ray_intersect(ray)
    prim = np.array(si.prim_index).ravel()
    hit = np.array(si.is_valid()).ravel() & (prim == np.arange(t))
    assert hit.sum() >= t - 1        # random triangles may occlude one another
    tex = mi.load_dict({"type": "mesh_attribute", "name": "vertex_color"})
    val = np.array(tex.eval(si), float).T
    want = np.einsum("k,tkd->td", bary, col.reshape(-1, 3, 3))
    np.testing.assert_allclose(val[hit], want[hit], rtol=1e-3, atol=1e-4)


def test_vertex_color_emitter_unbiased(mi, tmp_path):
    """Per-vertex appearance (mesh_attribute, BSDF sampling only) reflected in a glossy floor
    gives the same picture as the same colour as a constant emitter (emitter sampling + MIS),
    and a visible vertex-coloured target shows its interpolated colours."""
    eye = np.array([0.0, -4.0, 3.0])
    cam = CameraArrays(eye=eye, rotation=look_at(eye, (0, 0, 0)), fov_y=math.radians(35),
                       width=32, height=32)
    floor = quad((0, 0, 0), (0, 0, 1), 6.0, "floor", ROLE_REFLECTOR, shine=5.0)
    c = np.array([0.5, 0.7, 0.9], np.float32)
    lamp_c = quad((0, 0, 1.0), (0, 0, -1), 2.0, "lamp", ROLE_TARGET, color=c)
    cols = np.tile(c, (6, 1))
    cols[0] += 1e-5                                  # not constant: mesh_attribute path
    lamp_v = quad((0, 0, 1.0), (0, 0, -1), 2.0, "lamp", ROLE_TARGET, colors=cols)
    a = render(SceneArrays(cam, WorldArrays(), [floor, lamp_c]), tmp_path / "c", 256)
    b = render(SceneArrays(cam, WorldArrays(), [floor, lamp_v]), tmp_path / "v", 256)
    xml = (tmp_path / "v" / "scene.xml").read_text()
    assert 'type="mesh_attribute"' in xml and 'name="sampling_weight" value="0"' in xml
    ma, mb = a.reshape(-1, 3).mean(0), b.reshape(-1, 3).mean(0)
    print("constant emitter %s, vertex-colour emitter %s" % (ma, mb))
    np.testing.assert_allclose(mb, ma, rtol=0.03)
    # seen directly: red / blue corners of a vertex-coloured square
    cam2 = CameraArrays(eye=np.array([0, 0, 5.0]), rotation=np.eye(3),
                        fov_y=math.radians(20), width=32, height=32)
    cols = np.zeros((6, 3), np.float32)
    cols[[0, 3], 0] = 1.0          # corner (-,-): red  -> bottom left of the image
    cols[[2, 4], 2] = 1.0          # corner (+,+): blue -> top right
    sq = quad((0, 0, 0), (0, 0, 1), 1.6, "sq", ROLE_TARGET, colors=cols)
    img = render(SceneArrays(cam2, WorldArrays(), [sq]), tmp_path / "d", 16)
    # expected: barycentric interpolation at the pixel centres (colour is linear inside a
    # triangle, so the box-filtered pixel equals it where the pixel lies in one triangle)
    half = 5.0 * math.tan(cam2.fov_y / 2)
    ys, xs = np.mgrid[0:32, 0:32] + 0.5
    wx, wy = (xs / 16 - 1) * half, (1 - ys / 16) * half
    a, b = (wx + 0.8) / 1.6, (wy + 0.8) / 1.6            # quad coordinates in [0, 1]
    lower = b < a                                        # triangle (00, 10, 11)
    red = np.where(lower, 1 - a, 1 - b)
    blue = np.where(lower, b, a)
    px = 2 * half / 32                                   # pixel size in world units
    safe = (np.abs(a - b) * 1.6 > 1.5 * px) & (a * 1.6 > px) & (a * 1.6 < 1.6 - px) \
        & (b * 1.6 > px) & (b * 1.6 < 1.6 - px)
    assert safe.sum() > 300
    np.testing.assert_allclose(img[..., 0][safe], red[safe], atol=0.02)
    np.testing.assert_allclose(img[..., 2][safe], blue[safe], atol=0.02)
    assert img[28, 3, 0] > 0.8 and img[3, 28, 2] > 0.8   # red bottom left, blue top right


# --------------------------------------------------------------------------- export
NAMES = ["a/b", "..", 'x"<&>', "Würfel", "Würfel", "", "a\x01b", "CON", "../../etc/passwd"]


def test_safe_names():
    out = ms.safe_names(NAMES)
    assert len(out) == len(NAMES) and len(set(s.lower() for s in out)) == len(out)
    for s in out:
        assert s and s.isascii() and "/" not in s and "\\" not in s and ".." not in s
        assert not s.startswith(".") and all(32 < ord(ch) < 127 for ch in s)
        assert s.split(".")[0].lower() not in ("con", "nul", "prn", "aux")
    assert out[3] == "Wurfel" and out[4] != out[3]
    assert ms.safe_names(["same", "same", "Same"]) == ["same", "same_1", "Same_2"]


def test_xml_escaping_and_names(mi, tmp_path):
    cam = CameraArrays(eye=np.array([0, 0, 5.0]), rotation=np.eye(3), fov_y=0.5,
                       width=8, height=8)
    meshes = [quad((i * 0.1, 0, 0), (0, 0, 1), 0.1, name, ROLE_TARGET)
              for i, name in enumerate(NAMES)]
    meshes[0].role = ROLE_REFLECTOR
    meshes[1].texture = np.ones((2, 2, 4), np.float32)
    meshes[1].uvs = np.zeros((6, 2), np.float32)
    meshes[1].texture_name = 'tex/"<&>'
    info = ms.export_scene(SceneArrays(cam, WorldArrays(color=np.full(3, 0.5, np.float32)),
                                       meshes), tmp_path)
    root = ET.parse(tmp_path / "scene.xml").getroot()
    assert root.tag == "scene" and root.get("version") == "3.0.0"
    shapes = root.findall("shape")
    ids = [s.get("id") for s in shapes]
    assert len(set(ids)) == len(NAMES)
    assert ids[2] == 'x"<&>' and ids[3] == "Würfel" and ids[4].startswith("Würfel")
    for s in shapes:
        fn = s.find("string[@name='filename']").get("value")
        assert fn.startswith("meshes/") and ".." not in fn
        assert (tmp_path / fn).resolve().parent == (tmp_path / "meshes").resolve()
    for path in info["files"]:
        assert os.path.realpath(path).startswith(os.path.realpath(str(tmp_path)) + os.sep)
    assert len(info["meshes"]) == len(NAMES) and len(info["textures"]) == 1
    scene = mi.load_file(str(tmp_path / "scene.xml"))
    assert sorted(s.id() for s in scene.shapes()) == sorted(ids)
    assert ms.xml_escape('a"<&>\'\x01') == "a&quot;&lt;&amp;&gt;&apos;"


def test_export_only_replaces_own_files(tmp_path):
    cam = CameraArrays(eye=np.array([0, 0, 5.0]), rotation=np.eye(3), fov_y=0.5,
                       width=8, height=8)
    sc = SceneArrays(cam, WorldArrays(), [quad((0, 0, 0), (0, 0, 1), 1.0, "q")])
    d = tmp_path / "new" / "deeper"
    (d / "meshes").mkdir(parents=True)
    (d / "notes.txt").write_text("keep me")
    (d / "meshes" / "other.ply").write_text("keep me too")
    info = ms.export_scene(sc, d)
    info2 = ms.export_scene(sc, d)
    assert sorted(info["files"]) == sorted(info2["files"])
    assert (d / "notes.txt").read_text() == "keep me"
    assert (d / "meshes" / "other.ply").read_text() == "keep me too"
    names = {os.path.relpath(p, d) for p in info["files"]}
    assert names == {"scene.xml", "meshes/q.ply", "phong_plugin.py", "render_groundtruth.py"}
    assert (d / ms.MANIFEST).exists()
    # a scene.xml it did not write is not replaced
    other = tmp_path / "theirs"
    other.mkdir()
    (other / "scene.xml").write_text("<scene/>")
    with pytest.raises(FileExistsError, match="not written by Glossy Planes"):
        ms.export_scene(sc, other)
    assert (other / "scene.xml").read_text() == "<scene/>"
    assert not [f for f in os.listdir(d) if f.startswith(".gp_")]


def test_export_not_writable_raises(tmp_path):
    cam = CameraArrays(eye=np.array([0, 0, 5.0]), rotation=np.eye(3), fov_y=0.5,
                       width=8, height=8)
    sc = SceneArrays(cam, WorldArrays(), [quad((0, 0, 0), (0, 0, 1), 1.0, "q")])
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    with pytest.raises(OSError, match="Mitsuba export"):
        ms.export_scene(sc, blocker / "sub")
    with pytest.raises(OSError, match="Mitsuba export"):
        ms.export_scene(sc, blocker)
    ro = tmp_path / "readonly"
    ro.mkdir()
    ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        if os.access(ro, os.W_OK):   # root ignores permission bits: use a read-only mount
            target = "/proc/glossy_planes_export_test"
        else:
            target = str(ro)
        with pytest.raises(OSError, match="Mitsuba export"):
            ms.export_scene(sc, target)
    finally:
        ro.chmod(stat.S_IRWXU)


def test_pfm_orientation(mi, tmp_path):
    a = np.zeros((4, 3, 3), np.float32)
    a[0, :, 0] = 1.0                     # row 0 = bottom
    ms.write_pfm(tmp_path / "b.pfm", a)
    b = np.array(mi.Bitmap(str(tmp_path / "b.pfm")))
    assert b[-1, :, 0].min() == 1.0 and b[:-1, :, 0].max() == 0.0   # Mitsuba: row 0 = top
    from core import image_io             # the one PFM codec (row 0 = top in memory)
    np.testing.assert_array_equal(image_io.read_pfm(tmp_path / "b.pfm"), a[::-1])
    ms.write_pfm(tmp_path / "t.pfm", a, origin="top")
    np.testing.assert_array_equal(image_io.read_pfm(tmp_path / "t.pfm"), a)


# --------------------------------------------------------------------------- scripts, API
def _small_scene():
    eye = np.array([0.0, -4.0, 3.0])
    cam = CameraArrays(eye=eye, rotation=look_at(eye, (0, 0, 0)), fov_y=math.radians(40),
                       width=24, height=16)
    env = np.random.default_rng(0).random((8, 16, 3)).astype(np.float32)
    return SceneArrays(cam, WorldArrays(envmap=env, strength=0.5), [
        quad((0, 0, 0), (0, 0, 1), 6.0, "floor", ROLE_REFLECTOR, shine=30.0),
        quad((0, 0.5, 1.0), (0, -1, 0.3), 1.5, "target", ROLE_TARGET, color=(1.0, 0.4, 0.1))])


def test_standalone_script_writes_exr(mi, tmp_path):
    info = ms.export_scene(_small_scene(), tmp_path / "exp", spp=8)
    out = tmp_path / "gt.exr"
    env = dict(os.environ)
    env.pop("DRJIT_LIBLLVM_PATH", None)           # the script finds LLVM itself
    r = subprocess.run([sys.executable, info["script"], "--spp", "16", "--chunk", "8",
                        "--seed", "3", "--out", str(out)],
                       cwd=str(tmp_path), env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "spp 8/16" in r.stderr and "spp 16/16" in r.stderr and "llvm_ad_rgb" in r.stderr
    assert out.exists()
    with open(out, "rb") as f:
        assert f.read(4) == b"\x76\x2f\x31\x01"   # OpenEXR magic
    img = np.array(mi.Bitmap(str(out)))
    assert img.shape == (16, 24, 3) and np.all(np.isfinite(img))
    ref = reference.render_reference(tmp_path / "exp", 16, seed=3)
    np.testing.assert_allclose(img.mean((0, 1)), ref.mean((0, 1)), rtol=0.1)


def test_standalone_script_falls_back_to_scalar(tmp_path):
    info = ms.export_scene(_small_scene(), tmp_path, spp=2)
    env = dict(os.environ, DRJIT_LIBLLVM_PATH=str(tmp_path / "no_such_libLLVM.so"))
    r = subprocess.run([sys.executable, info["script"], "--spp", "2", "--out",
                        str(tmp_path / "gt.exr")], env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "scalar_rgb" in r.stderr and (tmp_path / "gt.exr").exists()


def test_reference_api(mi, tmp_path):
    status = reference.mitsuba_status()
    assert status.ok and status.variant == "llvm_ad_rgb" and "llvm_ad_rgb" in status.message
    assert status.cost and "CPU JIT" in status.cost
    d = tmp_path / "ref"
    ms.export_scene(_small_scene(), d, spp=4)
    h1 = reference.scene_hash(d)
    assert h1 == reference.scene_hash(d) and len(h1) == 64
    calls = []
    a = reference.render_reference(d, 8, seed=1, progress=lambda *x: calls.append(x),
                                   chunk=4)
    assert [c[:2] for c in calls] == [(4, 8), (8, 8)]
    assert a.shape == (16, 24, 3) and a.dtype == np.float32 and np.all(np.isfinite(a))
    _, s1, _ = reference.load_scene(d)
    _, s2, _ = reference.load_scene(d)
    assert s1 is s2                                 # cached: warm renders
    b = reference.render_reference(d, 8, seed=1, chunk=4)
    np.testing.assert_array_equal(a, b)             # deterministic for a seed
    c = reference.render_reference(d, 8, seed=2, chunk=4)
    assert not np.array_equal(a, c)
    # the floor reflects the target: the target's colour is in the reflection
    assert a[..., 0].max() > 0.5
    # the hash follows the scene files; the cache reloads changed files
    sc = _small_scene()
    sc.meshes[1].colors[:] = (0.1, 0.9, 0.1)
    ms.export_scene(sc, d, spp=4)
    assert reference.scene_hash(d) != h1
    _, s3, _ = reference.load_scene(d)
    assert s3 is not s1
    with pytest.raises(FileNotFoundError):
        reference.render_reference(tmp_path / "nothing", 4)


def test_export_keeps_edits_and_removes_stale_files(tmp_path):
    """A re-export never overwrites a file edited since the last export, and removes the
    files of objects that are gone (an unedited mesh of a deleted object)."""
    cam = CameraArrays(eye=np.array([0, 0, 5.0]), rotation=np.eye(3), fov_y=0.5,
                       width=8, height=8)
    two = SceneArrays(cam, WorldArrays(), [quad((0, 0, 0), (0, 0, 1), 1.0, "q"),
                                           quad((0, 0, 1), (0, 0, 1), 0.5, "gone")])
    one = SceneArrays(cam, WorldArrays(), [quad((0, 0, 0), (0, 0, 1), 1.0, "q")])
    d = tmp_path / "exp"
    ms.export_scene(two, d)
    info = ms.export_scene(one, d)
    assert not (d / "meshes" / "gone.ply").exists()
    assert info["removed"] == [str(d / "meshes" / "gone.ply")]
    (d / "scene.xml").write_text("my edits")
    with pytest.raises(FileExistsError, match="changed since Glossy Planes wrote it"):
        ms.export_scene(one, d)
    assert (d / "scene.xml").read_text() == "my edits"
    # an edited file of a deleted object is kept, not removed
    (d / "scene.xml").unlink()
    ms.export_scene(two, d)
    (d / "meshes" / "gone.ply").write_text("edited")
    ms.export_scene(one, d)
    assert (d / "meshes" / "gone.ply").read_text() == "edited"


@pytest.mark.parametrize("shine", [1.0, 37.5, 300.0, 1e6])
def test_exported_phong_exponent_and_tint_read_back(mi, tmp_path, shine):
    """The reflector's shine and tint as the scene file says them, and as Mitsuba loads them
    (the plugin's own parameters): what the reference renders is the product's lobe."""
    cam = CameraArrays(eye=np.array([0, 0, 5.0]), rotation=np.eye(3), fov_y=0.5, width=8, height=8)
    refl = quad((0, 0, 0), (0, 0, 1), 1.0, "Mirror", ROLE_REFLECTOR)
    refl.shine, refl.tint = shine, np.array([0.9, 0.5, 0.25], np.float32)
    ms.export_scene(SceneArrays(cam, WorldArrays(), [refl, quad((0, 0, 1), (0, 0, -1), 0.2)]), tmp_path)
    root = ET.parse(tmp_path / "scene.xml").getroot()
    bsdf = next(b for b in root.iter("bsdf") if b.get("type") == "glossy_planes_phong")
    assert float(bsdf.find("float[@name='shine']").get("value")) == pytest.approx(shine, rel=1e-9)
    tint = bsdf.find("rgb[@name='tint']").get("value")
    assert [float(v) for v in tint.replace(",", " ").split()] == pytest.approx([0.9, 0.5, 0.25], abs=1e-6)
    params = mi.traverse(mi.load_file(str(tmp_path / "scene.xml")))
    key = next(k for k in params.keys() if k.endswith("shine"))
    assert float(np.array(params[key]).ravel()[0]) == pytest.approx(shine, rel=1e-6)


# --------------------------------------------------------------------------- lit model
def _lit_quads(shadows=True):
    """A diffuse ground with a blocker above it, lit by a point light and a sun that both
    cast the blocker's shadow on the ground; the world black (Mitsuba's `direct` would
    shadow an ambient world, the lit model does not)."""
    from core import lights
    lamp = lights.point_light("Lamp", (1.0, 0.9, 0.8), 400.0, (1.0, -1.0, 3.0))
    sun = lights.sun_light("Sun", (0.6, 0.7, 1.0), 2.0, (-0.3, 0.2, 1.0))
    return _quads_lit_by((lamp, sun), shadows), lamp, sun


def _quads_lit_by(light_list, shadows=True):
    """The diffuse ground and its blocker, seen from above, lit by `light_list` only."""
    ground = quad((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 4.0, "Ground", color=(0.8, 0.7, 0.6))
    blocker = quad((0.3, 0.2, 1.0), (0.0, 0.0, 1.0), 1.0, "Blocker", color=(0.3, 0.5, 0.9))
    cam = CameraArrays(eye=np.array([0.0, -5.0, 4.0]), rotation=look_at((0.0, -5.0, 4.0), (0.0, 0.0, 0.0)),
                       fov_y=0.8, width=64, height=48)
    return SceneArrays(cam, WorldArrays(), [ground, blocker], Lighting(tuple(light_list), np.zeros(3), shadows))


def _blocks(img):
    """8 × 8 means of a 48 × 64 image: Mitsuba's `direct` picks one light per sample (noise)."""
    return img.reshape(6, 8, 8, 8, 3).mean(axis=(1, 3))


def _with_direct_emitters(directory, emitters: str) -> str:
    """scene_direct.xml: the export's scene.xml with Mitsuba's own `direct` integrator and
    `emitters` (Mitsuba XML) in place of glossy_planes_direct and its lights."""
    xml = open(os.path.join(directory, "scene.xml")).read()
    start = xml.index("<integrator")
    end = xml.index("</integrator>") + len("</integrator>")
    path = os.path.join(directory, "scene_direct.xml")
    with open(path, "w") as f:
        f.write(xml[:start] + '<integrator type="direct"/>' + emitters + xml[end:])
    return path


def _with_direct_integrator(directory, lamp, sun):
    """scene.xml with Mitsuba's own `direct` integrator and the same lights as emitters:
    a point light of intensity pi * colour, a directional one of irradiance pi * colour
    (core/lights.py's colours are radiances of a white surface)."""
    return _with_direct_emitters(directory, (
        '<emitter type="point"><point name="position" value="%s"/><rgb name="intensity" value="%s"/></emitter>'
        % (", ".join(map(str, lamp.position)), ", ".join(str(math.pi * c) for c in lamp.color))
        + '<emitter type="directional"><vector name="direction" value="%s"/><rgb name="irradiance" value="%s"/></emitter>'
        % (", ".join(str(-c) for c in sun.direction), ", ".join(str(math.pi * c) for c in sun.color))))


def test_lit_integrator_matches_mitsuba_direct(mi, tmp_path):
    """glossy_planes_direct against Mitsuba's `direct` where they coincide (no reflector, a
    black world): a point light and a sun with shadows, Lambertian ground and blocker. With
    shadows off ours must differ (the negative control)."""
    scene, lamp, sun = _lit_quads()
    ours = render(scene, str(tmp_path / "lit"), 64, seed=1)
    theirs = np.array(mi.render(mi.load_file(_with_direct_integrator(str(tmp_path / "lit"), lamp, sun)),
                                spp=64, seed=1))[..., :3]
    assert ours.max() > 0.1 and np.all(np.isfinite(ours))
    rel = np.abs(_blocks(ours) - _blocks(theirs)).mean() / theirs.mean()
    # Measured 0.0063 (shadows off 0.074); per pixel 0.039, the noise of `direct`'s light
    # selection.
    assert rel < 0.015, rel
    flat = render(_lit_quads(shadows=False)[0], str(tmp_path / "flat"), 64, seed=1)
    caught = np.abs(_blocks(flat) - _blocks(theirs)).mean() / theirs.mean()
    print(f"lit integrator against direct: {rel:.4f}, shadows off {caught:.4f}")
    assert caught > 0.03, caught


def _mirror_and_lit_card(max_lights=True):
    """A metal floor (the plugin's lobe) and a diffuse card above and in front of the
    camera, out of its view, lit by a point light behind the camera: the floor shows the
    card and the light's highlight; the world black. Where Mitsuba's `path` at depth 3 (the
    floor, the card, the light) computes exactly the lit model's transport."""
    from core import lights
    floor = quad((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 6.0, "Floor", ROLE_REFLECTOR)
    floor.shine, floor.tint = 80.0, np.array([0.9, 0.8, 0.7], np.float32)
    card = quad((0.0, 3.0, 3.0), (0.0, -1.0, 0.0), 2.0, "Card", color=(0.8, 0.3, 0.2))
    lamp = lights.point_light("Lamp", (1.0, 0.95, 0.9), 900.0, (0.5, -2.0, 4.5))
    cam = CameraArrays(eye=np.array([0.0, -5.0, 4.0]), rotation=look_at((0.0, -5.0, 4.0), (0.0, 0.0, 0.0)),
                       fov_y=0.8, width=64, height=48)
    return SceneArrays(cam, WorldArrays(), [floor, card], Lighting((lamp,), np.zeros(3), True)), lamp


def test_lit_integrator_matches_mitsuba_path_at_depth_three(mi, tmp_path):
    """glossy_planes_direct against Mitsuba's own `path` integrator, max_depth 3, on a glossy
    metal floor reflecting a lit card that the camera does not see directly: one glossy
    bounce and the light at the surface it reaches, which is all either computes there.
    Negative control: `path` at depth 2 (the card unlit in the floor) must differ."""
    scene, lamp = _mirror_and_lit_card()
    ours = render(scene, str(tmp_path / "mirror"), 256, seed=1)
    emitter = ('<emitter type="point"><point name="position" value="%s"/><rgb name="intensity" value="%s"/>'
               '</emitter>' % (", ".join(map(str, lamp.position)), ", ".join(str(math.pi * c) for c in lamp.color)))
    path = _with_direct_emitters(str(tmp_path / "mirror"), emitter)
    xml = open(path).read()

    def path_at(depth):
        with open(path, "w") as f:
            f.write(xml.replace('<integrator type="direct"/>',
                                f'<integrator type="path"><integer name="max_depth" value="{depth}"/></integrator>'))
        return np.array(mi.render(mi.load_file(path), spp=256, seed=1))[..., :3]

    theirs, shallow = path_at(3), path_at(2)
    assert ours.max() > 0.05 and np.all(np.isfinite(ours))
    rel = np.abs(_blocks(ours) - _blocks(theirs)).mean() / theirs.mean()
    caught = np.abs(_blocks(shallow) - _blocks(theirs)).mean() / theirs.mean()
    print(f"lit integrator against path at depth 3: {rel:.4f}; depth 2 {caught:.4f}")
    # Measured 0.014 at 256 spp (0.0045 at 1024: `path`'s glossy sampling noise), depth 2 0.80.
    assert rel < 0.03, rel
    assert caught > 4 * rel, caught


def test_lit_integrator_integrates_an_area_light(mi, tmp_path):
    """glossy_planes_direct's area light (a random point of it per sample) against Mitsuba's
    `direct` with a real rectangle emitter of radiance rgb · W / (π A), one-sided, over a
    diffuse ground that a blocker shadows softly. Negative control: the light taken as a
    point at its centre (the integrator's own point light with the emitter's cosine lost)."""
    from core import lights
    hu, hv, centre = np.array([0.8, 0.0, 0.0]), np.array([0.0, -0.5, 0.0]), np.array([0.6, -0.4, 2.2])
    panel = lights.area_light("Panel", (1.0, 0.9, 0.8), 300.0, centre, (0.0, 0.0, -1.0), hu, hv)
    ours = render(_quads_lit_by((panel,)), str(tmp_path / "area"), 256, seed=1)
    area = 4.0 * np.linalg.norm(hu) * np.linalg.norm(hv)
    radiance = np.array([1.0, 0.9, 0.8]) * 300.0 / (math.pi * area)
    to_world = np.eye(4)
    to_world[:3, 0], to_world[:3, 1], to_world[:3, 2], to_world[:3, 3] = hu, hv, (0.0, 0.0, -1.0), centre
    path = _with_direct_emitters(str(tmp_path / "area"), (
        '<shape type="rectangle"><transform name="to_world"><matrix value="%s"/></transform>'
        '<emitter type="area"><rgb name="radiance" value="%s"/></emitter></shape>'
        % (" ".join(map(str, to_world.ravel())), ", ".join(map(str, radiance)))))
    theirs = np.array(mi.render(mi.load_file(path), spp=256, seed=1))[..., :3]
    assert ours.max() > 0.1 and np.all(np.isfinite(ours))
    rel = np.abs(_blocks(ours) - _blocks(theirs)).mean() / theirs.mean()
    point = lights.point_light("Panel", (1.0, 0.9, 0.8), 300.0 * 4.0, centre)   # the same on axis
    as_point = render(_quads_lit_by((point,)), str(tmp_path / "point"), 256, seed=1)
    caught = np.abs(_blocks(as_point) - _blocks(theirs)).mean() / theirs.mean()
    print(f"area light against direct: {rel:.4f}, as a point {caught:.4f}")
    # Measured 0.0044 (as a point 0.24) at 256 spp.
    assert rel < 0.02, rel
    assert caught > 2 * rel, caught
