"""Export a SceneArrays as a Mitsuba 3 scene: the ground truth of the radiance model (docs/design.md, Radiance model).

DIR/scene.xml             Mitsuba 3 scene (version 3.0.0), `path` integrator, max_depth = 2
DIR/meshes/*.ply          one binary PLY per mesh, corner split, normals, uv, vertex_color
DIR/textures/*.pfm        image textures and the environment map (linear float)
DIR/phong_plugin.py       the glossy_planes_phong BSDF (copied verbatim)
DIR/render_groundtruth.py standalone renderer: python render_groundtruth.py --spp 256

No mitsuba import here: the exporter runs anywhere numpy does.

Conventions
- Reflectors: `glossy_planes_phong` BSDF (shine, tint).
- Targets and ROLE_OTHER meshes: area emitters whose radiance is their appearance (constant
  `rgb`, a `mesh_attribute` "vertex_color" texture, or the image through the mesh's UVs as a
  raw (linear) `bitmap`), with a black diffuse BSDF so they reflect nothing.
  NOTE: Mitsuba's area emitters are one-sided: they emit only to the side their normals
  point to (the PLY's per-corner normals, i.e. MeshArrays.normals; where those are zero the
  face normal of the counter-clockwise winding). The back of a target is black in the
  ground truth. Likewise a reflector reflects on the side of its normals only.
  NOTE: Mitsuba 3.9's area emitter samples a spatially varying radiance through the
  texture's UV parameterisation; for `mesh_attribute` that is wrong (measured: 2-5x too dark
  with emitter sampling on), and for bitmaps it needs an injective UV layout inside [0, 1]^2.
  Such emitters therefore get sampling_weight = 0: they are reached by BSDF sampling only
  (unbiased; MIS gives those hits weight 1). Constant-colour emitters and the world keep
  emitter sampling. If no emitter is left with a positive weight, a zero-intensity point
  emitter is added (Mitsuba refuses an all-zero emitter distribution).
- World: `constant` emitter (color * strength), or `envmap` with a to_world that makes a
  world direction d fetch the same texel as core/envmap.py's Blender convention (derived
  from it, see envmap_to_world); nothing when the world is black.
- Images in numpy are (H, W, 3) float32 linear, row 0 = top. MeshArrays.texture and
  WorldArrays.envmap are row 0 = bottom (Blender); PFM is stored bottom row first too, so
  they are written as they are.
"""
from __future__ import annotations

import json
import math
import os
import re
import tempfile
import unicodedata
from typing import Dict, Iterable, List, Optional
from xml.sax.saxutils import escape as _xml_escape

import numpy as np

try:  # inside the installed extension package
    from ..core import image_io
    from ..core.envmap import envmap_uv
    from ..core.files import atomic_write, sha256_of
    from ..core.scene_arrays import (ROLE_REFLECTOR, CameraArrays, MeshArrays, SceneArrays,
                                     WorldArrays)
except (ImportError, ValueError):  # repository root on sys.path (tests, tools)
    from core import image_io
    from core.envmap import envmap_uv
    from core.files import atomic_write, sha256_of
    from core.scene_arrays import (ROLE_REFLECTOR, CameraArrays, MeshArrays, SceneArrays,
                                   WorldArrays)

HERE = os.path.dirname(os.path.abspath(__file__))
PLUGIN_SOURCE = os.path.join(HERE, "phong_plugin.py")
SCRIPT_SOURCE = os.path.join(HERE, "render_groundtruth_template.py")
PLUGIN_NAME = "glossy_planes_phong"
INTEGRATOR_NAME = "glossy_planes_direct"
MAX_DEPTH = 2

def _mitsuba_envmap_local(u, v_blender):
    """Mitsuba 3's envmap frame: it looks up local direction l at u = atan2(l.x, -l.z) / 2pi
    (mod 1), v = acos(l.y) / pi with v = 0 its top row, i.e. Blender's v = 1 (the PFM is
    written bottom row first, as Blender stores pixels). The inverse of that lookup."""
    theta = np.pi * (1.0 - np.asarray(v_blender, dtype=np.float64))
    phi = 2.0 * np.pi * np.asarray(u, dtype=np.float64)
    return np.stack([np.sin(phi) * np.sin(theta), np.cos(theta), -np.cos(phi) * np.sin(theta)], axis=-1)


def envmap_to_world() -> np.ndarray:
    """3x3 to_world of the exported envmap, derived from core/envmap.py's envmap_uv (the
    project's one convention): world axis e_i must fetch the texel envmap_uv(e_i), so column i
    of the world -> local rotation M is Mitsuba's local direction for that (u, v); to_world
    = M^T. For Blender's convention this is l = (d.y, d.z, d.x)."""
    m = np.stack([_mitsuba_envmap_local(*envmap_uv(e)) for e in np.eye(3)], axis=1)
    if not (np.allclose(m @ m.T, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(m), 1.0)):
        raise ValueError("core/envmap.py's convention is not a rotation of Mitsuba's envmap frame")
    return np.round(m.T, 12) + 0.0       # exact zeros and ones in the XML


# Above this height the envmap is written as it is (see envmap_for_mitsuba).
ENVMAP_EXACT_MAX_HEIGHT = 1024

_WINDOWS_RESERVED = {"con", "prn", "aux", "nul"} | {"com%d" % i for i in range(1, 10)} \
    | {"lpt%d" % i for i in range(1, 10)}
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f]")
_XML_INVALID = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")


# --------------------------------------------------------------------------- names, XML
def _unique(names: Iterable[str], fold=str.lower) -> List[str]:
    """Append _1, _2, ... to repeats (compared after `fold`)."""
    out, seen = [], set()
    for name in names:
        cand, k = name, 1
        while fold(cand) in seen:
            cand = "%s_%d" % (name, k)
            k += 1
        seen.add(fold(cand))
        out.append(cand)
    return out


def safe_names(names) -> List[str]:
    """File-safe, unique (case-insensitively), ASCII names: [A-Za-z0-9_.-], no leading dot,
    no path separators, no '..', no control characters, at most 64 characters."""
    base = []
    for name in names:
        s = unicodedata.normalize("NFKD", str(name))
        s = s.encode("ascii", "ignore").decode("ascii")
        s = re.sub(r"[^A-Za-z0-9_.\-]", "_", s)
        s = re.sub(r"\.{2,}", "_", s)
        s = re.sub(r"_{2,}", "_", s)
        s = s.strip(" ._")[:64].strip(" ._")
        if not s:
            s = "unnamed"
        if s.split(".")[0].lower() in _WINDOWS_RESERVED:
            s = "_" + s
        base.append(s)
    return _unique(base)


def xml_escape(value) -> str:
    """Text safe inside a double-quoted XML attribute (control characters dropped)."""
    s = _XML_INVALID.sub("", str(value))
    return _xml_escape(s, {'"': "&quot;", "'": "&apos;", "\n": "&#10;", "\r": "&#13;",
                           "\t": "&#9;"})


def _ids(names) -> List[str]:
    """Unique XML ids that keep the user's names (escaped when written)."""
    clean = [_CONTROL.sub("", str(n)) or "unnamed" for n in names]
    return _unique(clean, fold=lambda s: s)


def _fmt(x) -> str:
    return repr(float(x)) if math.isfinite(float(x)) else "0.0"


def _vec(v) -> str:
    return ", ".join(_fmt(x) for x in np.asarray(v, dtype=np.float64).ravel())


def _matrix(m4) -> str:
    return " ".join(_fmt(x) for x in np.asarray(m4, dtype=np.float64).ravel())


# --------------------------------------------------------------------------- files


def _face_normals(pos: np.ndarray) -> np.ndarray:
    tri = pos.reshape(-1, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(ln > 0, n / np.where(ln > 0, ln, 1), np.array([0.0, 0.0, 1.0]))
    return np.repeat(n, 3, axis=0)


def write_ply(path, positions, normals, colors, uvs=None, flip_v: bool = True) -> None:
    """Binary little-endian PLY of a corner-split mesh (faces = consecutive triples).

    Vertex properties: x y z, nx ny nz, [u v], r g b (float). Mitsuba's PLY loader exposes
    float r/g/b as the mesh attribute "vertex_color" unchanged (no sRGB decoding, no /255).
    Zero or non-finite normals are replaced by the face normal.
    UVs are Blender's (v = 0 at the image's bottom row). Mitsuba's PLY loader keeps v as it
    is and its bitmap texture puts v = 0 on the top row, so v is written as 1 - v unless
    flip_v is False."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(pos) % 3:
        raise ValueError("write_ply: positions must hold whole triangles (3T rows)")
    count = len(pos)
    fn = _face_normals(pos) if count else np.zeros((0, 3))
    if normals is None:
        nrm = fn
    else:
        nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        if len(nrm) != count:
            raise ValueError("write_ply: normals and positions differ in length")
        ln = np.linalg.norm(nrm, axis=1, keepdims=True)
        good = np.isfinite(ln) & (ln > 1e-12)
        nrm = np.where(good, nrm / np.where(good, ln, 1.0), fn)
    if colors is None:
        col = np.ones((count, 3))
    else:
        col = np.asarray(colors, dtype=np.float64).reshape(count, -1)[:, :3]
        col = np.nan_to_num(col, nan=0.0, posinf=0.0, neginf=0.0)
    cols = [pos, nrm]
    props = ["x", "y", "z", "nx", "ny", "nz"]
    if uvs is not None:
        uv = np.nan_to_num(np.asarray(uvs, dtype=np.float64).reshape(count, 2))
        if flip_v:
            uv = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1)
        cols.append(uv)
        props += ["u", "v"]
    cols.append(col)
    props += ["r", "g", "b"]
    verts = np.ascontiguousarray(np.hstack(cols).astype("<f4"))
    header = ["ply", "format binary_little_endian 1.0",
              "comment Glossy Planes export (corner split: face t = vertices 3t, 3t+1, 3t+2)",
              "element vertex %d" % count]
    header += ["property float %s" % p for p in props]
    header += ["element face %d" % (count // 3),
               "property list uchar int vertex_indices", "end_header"]
    faces = np.empty(count // 3, dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"] = 3
    faces["i"] = np.arange(count, dtype=np.int32).reshape(-1, 3)
    data = ("\n".join(header) + "\n").encode("ascii") + verts.tobytes() + faces.tobytes()
    atomic_write(str(path), data)


def write_pfm(path, rgb, origin: str = "bottom") -> None:
    """Little-endian colour PFM through core/image_io (the one codec). `rgb` is (H, W, 3|4)
    or (H, W); `origin` says where its row 0 is ("bottom": MeshArrays/WorldArrays; "top":
    rendered images). Non-finite values are written as 0 or the half-float maximum."""
    a = np.asarray(rgb, dtype=np.float32)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError("write_pfm: expected an (H, W, C) image, got %r" % (a.shape,))
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    if origin not in ("bottom", "top"):
        raise ValueError("write_pfm: origin must be 'bottom' or 'top'")
    a = np.nan_to_num(a[:, :, :3], nan=0.0, posinf=65504.0, neginf=0.0)
    image_io.write_pfm(path, a[::-1] if origin == "bottom" else a)


def envmap_for_mitsuba(envmap: np.ndarray) -> np.ndarray:
    """Rows to write (bottom first) so that Mitsuba's envmap interpolates like Blender.

    Blender (and a GL texture with linear filtering) puts row r's centre at
    v = (r + 0.5) / H, interpolates linearly between centres and clamps within half a texel of
    the poles. Mitsuba's envmap puts its R rows at v = k / (R - 1), poles included. With
    R = 2H + 1 every Blender centre is a Mitsuba row, the rows between are exact midpoints
    and the pole rows the clamped values, so both piecewise-linear functions agree exactly.
    Horizontally both use texel centres and wrap, so columns are kept. Maps taller than
    ENVMAP_EXACT_MAX_HEIGHT are passed through (a <= half-texel shift towards the poles)."""
    a = np.asarray(envmap, dtype=np.float32)
    if a.ndim == 2:
        a = a[:, :, None]
    a = a[:, :, :3] if a.shape[2] >= 3 else np.repeat(a[:, :, :1], 3, axis=2)
    a = np.maximum(np.nan_to_num(a, nan=0.0, posinf=65504.0, neginf=0.0), 0.0)
    if a.shape[1] < 2:                  # Mitsuba needs two columns; u is constant anyway
        a = np.repeat(a, 2, axis=1)
    h = a.shape[0]
    if h > ENVMAP_EXACT_MAX_HEIGHT:
        return a
    y = np.clip(np.arange(2 * h + 1) / 2.0 - 0.5, 0.0, h - 1)
    y0 = np.floor(y).astype(int)
    y1 = np.minimum(y0 + 1, h - 1)
    w = (y - y0).astype(np.float32)[:, None, None]
    return (a[y0] * (1 - w) + a[y1] * w).astype(np.float32)


# --------------------------------------------------------------------------- camera
def camera_to_world(camera: CameraArrays) -> np.ndarray:
    """4x4 Mitsuba sensor to_world. Mitsuba's camera frame is (+X left, +Y up, +Z forward);
    CameraArrays' is (+X right, +Y up, -Z forward), so the X and Z columns flip."""
    r = np.asarray(camera.rotation, dtype=np.float64).reshape(3, 3)
    u, _, vt = np.linalg.svd(r)          # nearest rotation: drops any object scale
    r = u @ vt
    m = np.eye(4)
    m[:3, 0] = -r[:, 0]
    m[:3, 1] = r[:, 1]
    m[:3, 2] = -r[:, 2]
    m[:3, 3] = np.asarray(camera.eye, dtype=np.float64).reshape(3)
    return m


def ortho_to_world(camera: CameraArrays) -> np.ndarray:
    """4x4 to_world of Mitsuba's `orthographic` sensor, which sees x in [-1, 1] across the
    film (y in [-1/aspect, 1/aspect]): camera_to_world scaled by half the view's width in x
    and y, its origin moved by the frustum offset (for parallel rays, a shift of the image
    is a shift of the camera)."""
    half_w, half_h = 0.5 * camera.ortho_height * camera.aspect, 0.5 * camera.ortho_height
    m = camera_to_world(camera)
    r = m[:3, :3].copy()
    # m's x column is -right (Mitsuba's +X is left), its y column up
    shift = -r[:, 0] * camera.frustum_offset[0] * half_w \
        + r[:, 1] * camera.frustum_offset[1] * half_h
    m[:3, 3] += shift
    m[:3, 0] *= half_w
    # the film's y runs to height / width pixels: non-square pixels stretch it to half_h
    m[:3, 1] *= half_h * camera.width / camera.height
    return m


class UnsupportedCamera(ValueError):
    """A camera the Mitsuba export cannot reproduce; the message is for the user."""


def check_camera(camera: CameraArrays) -> None:
    """Raise UnsupportedCamera before anything is written for a camera Mitsuba cannot
    take: its perspective sensor has square pixels and refuses a scaled to_world."""
    if not camera.orthographic and abs(camera.pixel_aspect - 1.0) > 1e-6:
        raise UnsupportedCamera(
            "Mitsuba's perspective camera has square pixels; this camera's Pixel Aspect is "
            f"{camera.pixel_aspect:.3g}:1. Set Output > Format > Pixel Aspect to 1 : 1 to "
            "export or compare (Glossy Planes renders it either way)")
    if not camera.orthographic and not (0.0 < math.degrees(float(camera.fov_y)) < 180.0):
        raise UnsupportedCamera("the camera's field of view must be between 0 and 180 degrees")


def _projection_xml(camera: CameraArrays) -> List[str]:
    """The sensor's opening tag and its projection: perspective (with its principal point
    offset) or orthographic."""
    if camera.orthographic:
        return ['    <sensor type="orthographic" id="camera">',
                '        <transform name="to_world">',
                '            <matrix value="%s"/>' % _matrix(ortho_to_world(camera)),
                '        </transform>']
    check_camera(camera)
    fov = math.degrees(float(camera.fov_y))
    offset = camera.frustum_offset
    return [
        '    <sensor type="perspective" id="camera">',
        '        <string name="fov_axis" value="y"/>',
        '        <float name="fov" value="%s"/>' % _fmt(fov),
        # Mitsuba's principal point offset is a fraction of the film, its y down the image
        '        <float name="principal_point_offset_x" value="%s"/>' % _fmt(0.5 * float(offset[0])),
        '        <float name="principal_point_offset_y" value="%s"/>' % _fmt(-0.5 * float(offset[1])),
        '        <transform name="to_world">',
        '            <matrix value="%s"/>' % _matrix(camera_to_world(camera)),
        '        </transform>']


def _sensor_xml(camera: CameraArrays, spp_default: int) -> str:
    near = max(float(camera.clip_start), 1e-6)
    far = max(float(camera.clip_end), near * 1.0001)
    return "\n".join(_projection_xml(camera) + [
        '        <float name="near_clip" value="%s"/>' % _fmt(near),
        '        <float name="far_clip" value="%s"/>' % _fmt(far),
        '        <sampler type="independent">',
        '            <integer name="sample_count" value="$spp"/>',
        '        </sampler>',
        '        <film type="hdrfilm">',
        '            <integer name="width" value="%d"/>' % int(camera.width),
        '            <integer name="height" value="%d"/>' % int(camera.height),
        '            <string name="pixel_format" value="rgb"/>',
        '            <string name="component_format" value="float32"/>',
        '            <rfilter type="box"/>',
        '        </film>',
        '    </sensor>'])


# --------------------------------------------------------------------------- scene
def _is_constant(colors: np.ndarray) -> bool:
    return len(colors) == 0 or bool(np.all(np.abs(colors - colors[0]) <= 1e-7))


def _uses_texture(mesh: MeshArrays) -> bool:
    return (mesh.texture is not None and mesh.uvs is not None
            and np.asarray(mesh.texture).ndim in (2, 3) and np.asarray(mesh.texture).size > 0)


def _appearance_xml(name: str, mesh: MeshArrays, tex: Optional[str]) -> List[str]:
    """The appearance as texture `name`: the image (linear, no sRGB decoding, Blender's
    REPEAT; per-corner colours are not multiplied in, Mitsuba has no product texture), a
    constant rgb, or the per-corner `vertex_color`."""
    colors = np.asarray(mesh.colors, dtype=np.float64).reshape(-1, 3)
    if tex is not None:
        return ['            <texture name="%s" type="bitmap">' % name,
                '                <string name="filename" value="%s"/>' % xml_escape(tex),
                '                <boolean name="raw" value="true"/>',
                '                <string name="filter_type" value="bilinear"/>',
                '                <string name="wrap_mode" value="repeat"/>',
                '            </texture>']
    if _is_constant(colors):
        c = colors[0] if len(colors) else np.ones(3)
        return ['            <rgb name="%s" value="%s"/>' % (name, _vec(np.maximum(c, 0)))]
    return ['            <texture name="%s" type="mesh_attribute">' % name,
            '                <string name="name" value="vertex_color"/>',
            '            </texture>']


def _emits(mesh: MeshArrays, lit: bool) -> bool:
    """The mesh is an area emitter: every non-reflector in the unlit model, an Emission
    material in the lit one (where the rest are diffuse)."""
    return mesh.role != ROLE_REFLECTOR and (not lit or mesh.emits)


def _shape_xml(mesh: MeshArrays, sid: str, ply: str, tex: Optional[str], lit: bool = False) -> str:
    lines = ['    <shape type="ply" id="%s">' % xml_escape(sid),
             '        <string name="filename" value="%s"/>' % xml_escape(ply)]
    if mesh.role == ROLE_REFLECTOR:
        shine = float(mesh.shine)
        shine = 1e7 if not math.isfinite(shine) else min(max(shine, 0.0), 1e7)
        lines += ['        <bsdf type="%s">' % PLUGIN_NAME,
                  '            <float name="shine" value="%s"/>' % _fmt(shine),
                  '            <rgb name="tint" value="%s"/>' % _vec(np.asarray(mesh.tint)[:3])]
        if lit and mesh.metallic < 1.0:
            # the lit model's Principled reflector (phong_plugin.py)
            lines += ['            <float name="metallic" value="%s"/>' % _fmt(mesh.metallic),
                      '            <float name="f0" value="%s"/>' % _fmt(mesh.f0)]
        lines += ['        </bsdf>']
    elif not _emits(mesh, lit):
        # The lit model: the appearance is the albedo, shaded by the integrator's lights.
        lines += ['        <bsdf type="diffuse">'] + _appearance_xml("reflectance", mesh, tex) + [
                  '        </bsdf>']
    else:
        # Targets and other objects emit their appearance and reflect nothing.
        # Mitsuba's area emitters are one-sided: they emit to the side of their normals.
        lines += ['        <bsdf type="diffuse">',
                  '            <rgb name="reflectance" value="0, 0, 0"/>',
                  '        </bsdf>',
                  '        <emitter type="area">']
        colors = np.asarray(mesh.colors, dtype=np.float64).reshape(-1, 3)
        lines += _appearance_xml("radiance", mesh, tex)
        if tex is not None or not _is_constant(colors):
            # Mitsuba samples spatially varying area emitters through their UVs, which is
            # wrong for mesh_attribute: reach them by BSDF sampling only (unbiased).
            lines += ['            <float name="sampling_weight" value="0"/>']
        lines += ['        </emitter>']
    lines.append('    </shape>')
    return "\n".join(lines)


def _world_is_black(world: WorldArrays) -> bool:
    if world.envmap is not None:
        e = np.nan_to_num(np.asarray(world.envmap, dtype=np.float64))
        return e.size == 0 or float(e.max()) * float(world.strength) <= 0.0
    return world.is_black


def _world_xml(world: WorldArrays, envmap: Optional[str]) -> str:
    if _world_is_black(world):
        return "    <!-- world is black: no environment emitter -->"
    if envmap is not None and world.envmap is not None:
        m = np.eye(4)
        m[:3, :3] = envmap_to_world()
        return "\n".join([
            '    <emitter type="envmap" id="world">',
            '        <string name="filename" value="%s"/>' % xml_escape(envmap),
            '        <float name="scale" value="%s"/>' % _fmt(world.strength),
            '        <transform name="to_world">',
            '            <matrix value="%s"/>' % _matrix(m),
            '        </transform>',
            '    </emitter>'])
    c = np.asarray(world.color, dtype=np.float64)[:3] * float(world.strength)
    return "\n".join(['    <emitter type="constant" id="world">',
                      '        <rgb name="radiance" value="%s"/>' % _vec(np.maximum(c, 0)),
                      '    </emitter>'])


def _integrator_xml(scene: SceneArrays) -> str:
    """The unlit model: a path tracer with one bounce (its emitters are the meshes); the lit
    one: phong_plugin.py's glossy_planes_direct, which computes exactly its transport."""
    if scene.lighting is None:
        return "\n".join(['    <integrator type="path">',
                          '        <integer name="max_depth" value="%d"/>' % MAX_DEPTH,
                          '        <boolean name="hide_emitters" value="false"/>',
                          '    </integrator>'])
    return "\n".join(['    <integrator type="%s">' % INTEGRATOR_NAME,
                      '        <string name="lighting" value="%s"/>'
                      % xml_escape(json.dumps(scene.lighting.as_dict())),
                      '    </integrator>'])


def scene_xml(scene: SceneArrays, files: Dict, spp: int = 256) -> str:
    """The Mitsuba 3 XML for `scene`.

    files: {"meshes": [PLY path relative to scene.xml, or None to leave a mesh out],
            "textures": [PFM path or None] (per mesh, optional),
            "envmap": PFM path or None}. The sample count is the XML default `$spp`."""
    meshes = list(scene.meshes)
    plys = list(files.get("meshes") or [None] * len(meshes))
    texs = list(files.get("textures") or [None] * len(meshes))
    if len(plys) != len(meshes) or len(texs) != len(meshes):
        raise ValueError("scene_xml: files['meshes'/'textures'] must have one entry per mesh")
    ids = _ids([m.name for m in meshes])
    lit = scene.lighting is not None
    out = ['<?xml version="1.0" encoding="utf-8"?>',
           '<!-- Glossy Planes ground truth (docs/design.md of Glossy Planes, "Radiance model"). Render it with',
           '     render_groundtruth.py next to this file (it registers phong_plugin.py). -->',
           '<scene version="3.0.0">',
           '    <default name="spp" value="%d"/>' % max(int(spp), 1),
           _integrator_xml(scene),
           _sensor_xml(scene.camera, spp),
           _world_xml(scene.world, files.get("envmap"))]
    sampled = not _world_is_black(scene.world)
    unsampled = False
    for mesh, sid, ply, tex in zip(meshes, ids, plys, texs):
        if ply is None:
            continue
        out.append(_shape_xml(mesh, sid, ply, tex, lit))
        if _emits(mesh, lit):
            colors = np.asarray(mesh.colors, dtype=np.float64).reshape(-1, 3)
            if tex is None and _is_constant(colors):
                sampled = True
            else:
                unsampled = True
    if unsampled and not sampled:
        out += ['    <!-- every emitter has sampling_weight 0: a black point emitter keeps',
                '         Mitsuba\'s emitter distribution valid; it adds no light -->',
                '    <emitter type="point" id="glossy_planes_no_light">',
                '        <point name="position" value="%s"/>' % _vec(scene.camera.eye),
                '        <rgb name="intensity" value="0, 0, 0"/>',
                '        <float name="sampling_weight" value="1"/>',
                '    </emitter>']
    out.append('</scene>')
    return "\n".join(out) + "\n"


def _check_writable(directory: str) -> None:
    try:
        os.makedirs(directory, exist_ok=True)
    except OSError as e:
        raise type(e)(e.errno, "Mitsuba export: cannot create directory %r: %s"
                      % (directory, e.strerror)) from e
    if not os.path.isdir(directory):
        raise NotADirectoryError("Mitsuba export: %r is not a directory" % directory)
    try:
        fd, probe = tempfile.mkstemp(prefix=".gp_probe_", dir=directory)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise PermissionError(e.errno, "Mitsuba export: directory %r is not writable: %s"
                              % (directory, e.strerror)) from e


MANIFEST = "glossy_planes_export.json"


def _read_manifest(directory: str) -> Dict[str, Optional[str]]:
    """{relative path: sha256 as written} of the last export into DIR (None: a manifest of an
    older version, which listed names only)."""
    import json
    try:
        with open(os.path.join(directory, MANIFEST), encoding="utf-8") as f:
            files = json.load(f).get("files", {})
    except (OSError, ValueError):
        return {}
    return dict(files) if isinstance(files, dict) else {rel: None for rel in files}


def _edited(directory: str, rel: str, digest: Optional[str]) -> bool:
    path = os.path.join(directory, rel)
    return digest is not None and os.path.exists(path) and sha256_of(path) != digest


def _check_not_foreign(directory: str, planned: List[str]) -> None:
    """Refuse to replace a file this exporter did not write, or one edited since it wrote it
    (the manifest of the last export into DIR has every file's sha256)."""
    own = _read_manifest(directory)
    foreign = [rel for rel in planned
               if os.path.exists(os.path.join(directory, rel)) and rel not in own]
    if foreign:
        raise FileExistsError(17, "Mitsuba export: %s already exist(s) in %r and were not written "
                              "by Glossy Planes; choose another directory"
                              % (", ".join(foreign[:3]), directory))
    edited = [rel for rel in planned if rel in own and _edited(directory, rel, own[rel])]
    if edited:
        raise FileExistsError(17, "Mitsuba export: %s in %r changed since Glossy Planes wrote it; "
                              "move your edits away or choose another directory"
                              % (", ".join(edited[:3]), directory))


def _write_manifest(directory: str, written: List[str]) -> List[str]:
    """Record what this export wrote (with sha256), and remove the files an earlier export
    into DIR wrote that this one did not (a deleted object's mesh), unless edited since.
    Returns the removed paths."""
    import json
    previous = _read_manifest(directory)
    files = {os.path.relpath(p, directory).replace(os.sep, "/"): sha256_of(p) for p in written}
    removed = []
    for rel, digest in previous.items():
        path = os.path.join(directory, rel)
        if rel in files or not os.path.exists(path):
            continue
        if digest is None or _edited(directory, rel, digest):
            files[rel] = digest          # not provably ours as written: keep it, still listed
            continue
        os.remove(path)
        removed.append(path)
    atomic_write(os.path.join(directory, MANIFEST),
                  json.dumps({"files": dict(sorted(files.items()))}, indent=1).encode("utf-8"))
    return removed


def export_scene(scene: SceneArrays, directory, spp: int = 256) -> Dict:
    """Write DIR/scene.xml, DIR/meshes/*.ply, DIR/textures/*.pfm, DIR/phong_plugin.py and
    DIR/render_groundtruth.py. Only files an earlier export wrote, unedited, are replaced, and
    those of them this export does not write again are removed; nothing else is touched.

    Returns {"directory", "scene", "meshes", "textures", "envmap", "plugin", "script",
    "skipped": [(mesh name, reason)], "files": [every path written], "removed": [stale
    files of an earlier export, deleted]} (absolute paths).
    Raises PermissionError / OSError with a message when DIR cannot be written, and
    UnsupportedCamera before writing for a camera Mitsuba cannot take."""
    directory = os.path.abspath(os.fspath(directory))
    check_camera(scene.camera)
    _check_writable(directory)
    for sub in ("meshes", "textures"):
        _check_writable(os.path.join(directory, sub))
    meshes = list(scene.meshes)
    mesh_names = safe_names([m.name for m in meshes])
    tex_names = safe_names([(m.texture_name or m.name + "_tex") for m in meshes]
                           + [scene.world.envmap_name or "world"])
    planned = ["scene.xml", "phong_plugin.py", "render_groundtruth.py"]
    planned += ["meshes/%s.ply" % n for n in mesh_names]
    planned += ["textures/%s.pfm" % n for n in tex_names]
    _check_not_foreign(directory, planned)
    written: List[str] = []
    plys: List[Optional[str]] = []
    texs: List[Optional[str]] = []
    skipped = []
    mesh_paths, tex_paths = [], []
    for i, (mesh, name) in enumerate(zip(meshes, mesh_names)):
        pos = np.asarray(mesh.positions).reshape(-1, 3)
        if len(pos) < 3 or len(pos) % 3 or not np.all(np.isfinite(pos)):
            plys.append(None)
            texs.append(None)
            skipped.append((mesh.name, "empty or invalid geometry"))
            continue
        rel = "meshes/%s.ply" % name
        tex_rel = None
        uvs = mesh.uvs if mesh.uvs is not None and len(mesh.uvs) == len(pos) else None
        if mesh.role != ROLE_REFLECTOR and uvs is not None and _uses_texture(mesh):
            tex_rel = "textures/%s.pfm" % tex_names[i]
            write_pfm(os.path.join(directory, tex_rel), mesh.texture, origin="bottom")
            written.append(os.path.join(directory, tex_rel))
            tex_paths.append(os.path.join(directory, tex_rel))
        write_ply(os.path.join(directory, rel), pos, mesh.normals, mesh.colors, uvs)
        written.append(os.path.join(directory, rel))
        mesh_paths.append(os.path.join(directory, rel))
        plys.append(rel)
        texs.append(tex_rel)
    env_rel = None
    if scene.world.envmap is not None and not _world_is_black(scene.world):
        env_rel = "textures/%s.pfm" % tex_names[-1]
        write_pfm(os.path.join(directory, env_rel), envmap_for_mitsuba(scene.world.envmap),
                  origin="bottom")
        written.append(os.path.join(directory, env_rel))
    xml = scene_xml(scene, {"meshes": plys, "textures": texs, "envmap": env_rel}, spp=spp)
    scene_path = os.path.join(directory, "scene.xml")
    atomic_write(scene_path, xml.encode("utf-8"))
    written.append(scene_path)
    plugin = os.path.join(directory, "phong_plugin.py")
    script = os.path.join(directory, "render_groundtruth.py")
    with open(PLUGIN_SOURCE, "rb") as f:
        atomic_write(plugin, f.read())
    with open(SCRIPT_SOURCE, "rb") as f:
        atomic_write(script, f.read())
    try:
        os.chmod(script, 0o755)
    except OSError:
        pass
    written += [plugin, script]
    removed = _write_manifest(directory, written)
    return {"directory": directory, "scene": scene_path, "meshes": mesh_paths,
            "textures": tex_paths,
            "envmap": os.path.join(directory, env_rel) if env_rel else None,
            "plugin": plugin, "script": script, "skipped": skipped, "files": written,
            "removed": removed}
