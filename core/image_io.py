"""Image files for the comparison reports: PNG (display-encoded), PFM (linear float),
side-by-side strips and colour-mapped error maps.

No bpy, no mitsuba: numpy and Pillow only.

Conventions: in memory an image is a float32 numpy array (H, W, 3) or (H, W, 4) of *linear*
RGB(A), row 0 = TOP. PNGs hold sRGB-encoded 8-bit values (alpha, when present, is written
as is, not encoded). PFM stores rows bottom-up; read_pfm/write_pfm flip so that memory is
always row 0 = top.
"""
from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from .files import atomic_write

__all__ = [
    "linear_to_srgb",
    "srgb_to_linear",
    "to_display_uint8",
    "write_png",
    "read_png_linear",
    "write_pfm",
    "read_pfm",
    "colormap",
    "write_error_map_png",
    "side_by_side_png",
]


# --------------------------------------------------------------------------- transfer curves

def linear_to_srgb(x):
    """sRGB OETF (IEC 61966-2-1), elementwise. Negative inputs map to their linear segment
    (12.92 x), values above 1 are encoded too (not clamped); NaN stays NaN."""
    x = np.asarray(x, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        hi = 1.055 * np.power(np.maximum(x, 0.0031308), 1.0 / 2.4) - 0.055
        return np.where(x <= 0.0031308, 12.92 * x, hi).astype(np.float32)


def srgb_to_linear(x):
    """Inverse of linear_to_srgb (sRGB EOTF), elementwise; NaN stays NaN."""
    x = np.asarray(x, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        hi = np.power((np.maximum(x, 0.04045) + 0.055) / 1.055, 2.4)
        return np.where(x <= 0.04045, x / 12.92, hi).astype(np.float32)


def _as_image(a, name="image") -> np.ndarray:
    a = np.asarray(a)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4) or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name} must have shape (H, W), (H, W, 1), (H, W, 3) or (H, W, 4), "
                         f"got {a.shape}")
    return a


def to_display_uint8(linear_rgb, exposure: float = 1.0) -> np.ndarray:
    """Linear float image -> sRGB-encoded uint8, (H, W, 3|4) (grey (H, W) -> (H, W, 3)).
    Colour is multiplied by `exposure`, encoded, clamped to [0, 1] and rounded. NaN -> 0,
    +Inf -> 255, -Inf -> 0. Alpha is clamped and written linearly (not exposed/encoded)."""
    a = _as_image(linear_rgb).astype(np.float32)
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    rgb = a[:, :, :3] * np.float32(exposure)
    rgb = np.nan_to_num(rgb, nan=0.0, posinf=1.0, neginf=0.0)
    rgb = np.clip(linear_to_srgb(np.clip(rgb, 0.0, 1.0)), 0.0, 1.0)
    out = [rgb]
    if a.shape[2] == 4:
        out.append(np.clip(np.nan_to_num(a[:, :, 3:4], nan=0.0, posinf=1.0, neginf=0.0), 0, 1))
    return np.round(np.concatenate(out, axis=2) * 255.0).astype(np.uint8)


def _ensure_parent(path) -> None:
    d = os.path.dirname(os.fspath(path))
    if d:
        os.makedirs(d, exist_ok=True)


def write_png(path, linear_rgb, exposure: float = 1.0) -> str:
    """Write a linear float image as an 8-bit sRGB PNG (see to_display_uint8). Returns path."""
    from PIL import Image

    u8 = to_display_uint8(linear_rgb, exposure)
    _ensure_parent(path)
    Image.fromarray(u8, "RGBA" if u8.shape[2] == 4 else "RGB").save(os.fspath(path))
    return os.fspath(path)


def read_png_linear(path) -> np.ndarray:
    """Read an 8- or 16-bit PNG (any Pillow-readable image) as linear float32 (H, W, 3),
    or (H, W, 4) when it has alpha (alpha kept linear). Row 0 = top."""
    from PIL import Image

    with Image.open(os.fspath(path)) as im:
        has_alpha = im.mode in ("RGBA", "LA", "PA") or (im.mode == "P" and "transparency" in im.info)
        if im.mode in ("I;16", "I;16B", "I;16L", "I"):
            a = np.asarray(im).astype(np.float32) / 65535.0
            a = np.repeat(a[:, :, None], 3, axis=2)
        else:
            im = im.convert("RGBA" if has_alpha else "RGB")
            a = np.asarray(im).astype(np.float32) / 255.0
    # Pillow cannot hand over 16-bit RGB PNGs losslessly; 8-bit is what we write.
    a = np.array(a, dtype=np.float32)
    a[:, :, :3] = srgb_to_linear(a[:, :, :3])
    return a


# --------------------------------------------------------------------------- PFM

def write_pfm(path, rgb) -> str:
    """Write a float image as little-endian PFM. (H, W) or (H, W, 1) -> 'Pf' (grey);
    (H, W, 3) -> 'PF'; (H, W, 4) -> 'PF' with alpha dropped. Memory row 0 = top, the file
    stores the bottom row first as PFM requires. Values are stored as given (no clamping)."""
    a = _as_image(rgb, "rgb").astype("<f4")
    if a.shape[2] == 4:
        a = a[:, :, :3]
    h, w, c = a.shape
    header = ("PF" if c == 3 else "Pf") + f"\n{w} {h}\n-1.0\n"
    data = np.ascontiguousarray(a[::-1])           # bottom-up
    atomic_write(os.fspath(path), header.encode("ascii") + data.tobytes())
    return os.fspath(path)


def _pfm_token(f) -> bytes:
    tok = b""
    while True:
        ch = f.read(1)
        if not ch:
            break
        if ch.isspace():
            if tok:
                break
            continue
        tok += ch
    return tok


def read_pfm(path) -> np.ndarray:
    """Read a PFM as float32, row 0 = top: 'PF' -> (H, W, 3), 'Pf' -> (H, W).
    Either byte order (sign of the scale field); the scale's magnitude is ignored."""
    with open(os.fspath(path), "rb") as f:
        kind = _pfm_token(f)
        if kind not in (b"PF", b"Pf"):
            raise ValueError(f"{path}: not a PFM file (magic {kind!r})")
        try:
            w, h, scale = int(_pfm_token(f)), int(_pfm_token(f)), float(_pfm_token(f))
        except ValueError as e:
            raise ValueError(f"{path}: bad PFM header") from e
        c = 3 if kind == b"PF" else 1
        dtype = "<f4" if scale < 0 else ">f4"
        data = np.frombuffer(f.read(w * h * c * 4), dtype=dtype)
    if data.size != w * h * c:
        raise ValueError(f"{path}: truncated PFM ({data.size} of {w * h * c} values)")
    a = data.reshape(h, w, c)[::-1].astype(np.float32)
    return a[:, :, 0] if c == 1 else a


# --------------------------------------------------------------------------- error maps

# matplotlib's "magma", sampled at 17 evenly spaced points (linear interpolation between them
# is within 2.3/255 of the 256-entry original), so no matplotlib is needed here.
_MAGMA = np.array([
    [0.0015, 0.0005, 0.0139], [0.0396, 0.0311, 0.1335], [0.1131, 0.0655, 0.2768],
    [0.2117, 0.0620, 0.4186], [0.3167, 0.0717, 0.4854], [0.4147, 0.1104, 0.5047],
    [0.5128, 0.1482, 0.5076], [0.6136, 0.1818, 0.4985], [0.7164, 0.2150, 0.4753],
    [0.8169, 0.2559, 0.4365], [0.9043, 0.3196, 0.3881], [0.9609, 0.4183, 0.3596],
    [0.9867, 0.5356, 0.3822], [0.9961, 0.6537, 0.4462], [0.9969, 0.7696, 0.5349],
    [0.9924, 0.8843, 0.6401], [0.9871, 0.9914, 0.7495]], dtype=np.float32)


def colormap(values, vmin: float = 0.0, vmax: float = 1.0) -> np.ndarray:
    """Map a scalar field (H, W) (or (H, W, 1)) through magma -> uint8 (H, W, 3), display-
    ready (the colours are already sRGB). Values are normalised by [vmin, vmax] and clamped;
    NaN and +Inf count as the maximum (non-finite is an error), -Inf as the minimum."""
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 3 and v.shape[2] == 1:
        v = v[:, :, 0]
    if v.ndim != 2:
        raise ValueError(f"error map must have shape (H, W) or (H, W, 1), got {v.shape}")
    if not vmax > vmin:
        raise ValueError(f"vmax ({vmax}) must exceed vmin ({vmin})")
    v = np.nan_to_num(v, nan=vmax, posinf=vmax, neginf=vmin)
    t = np.clip((v - vmin) / (vmax - vmin), 0.0, 1.0) * (len(_MAGMA) - 1)
    i0 = np.minimum(np.floor(t).astype(np.int64), len(_MAGMA) - 2)
    f = (t - i0)[..., None]
    rgb = _MAGMA[i0] * (1.0 - f) + _MAGMA[i0 + 1] * f
    return np.round(np.clip(rgb, 0, 1) * 255.0).astype(np.uint8)


def write_error_map_png(path, error_map, vmax: float = 1.0, vmin: float = 0.0) -> str:
    """Write a scalar error map (e.g. FLIP's, in [0, 1]) as a magma-coloured PNG
    (black/purple = no error, yellow-white = vmax or more). Returns path."""
    from PIL import Image

    u8 = colormap(error_map, vmin, vmax)
    _ensure_parent(path)
    Image.fromarray(u8, "RGB").save(os.fspath(path))
    return os.fspath(path)


# --------------------------------------------------------------------------- strips

def _strip_tile(img, exposure: float) -> np.ndarray:
    a = np.asarray(img)
    if a.dtype == np.uint8:                       # already display-ready
        a = _as_image(a)
        if a.shape[2] == 1:
            a = np.repeat(a, 3, axis=2)
        return a[:, :, :3]
    if a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 1):
        return colormap(a)                         # scalar float field: an error map
    return to_display_uint8(a, exposure)[:, :, :3]


def side_by_side_png(path, images: Sequence, labels: Sequence[str], exposure: float = 1.0,
                     gap: int = 4, background=(32, 32, 32)) -> str:
    """Write a horizontal strip of images, each with its text label above it (Pillow's
    default font), separated by `gap` pixels. Each image may be:
      - float (H, W, 3|4): linear RGB, exposed and sRGB-encoded like write_png (alpha dropped);
      - float (H, W) or (H, W, 1): a scalar error map in [0, 1], magma-coloured;
      - uint8 (H, W, 3|4): display-ready, used as is.
    Images of different heights are top-aligned. Returns path."""
    from PIL import Image, ImageDraw, ImageFont

    images = list(images)
    labels = [str(s) for s in labels]
    if not images:
        raise ValueError("side_by_side_png needs at least one image")
    if len(labels) != len(images):
        raise ValueError(f"{len(images)} images but {len(labels)} labels")
    tiles = [_strip_tile(im, exposure) for im in images]

    try:
        font = ImageFont.load_default(size=max(10, min(24, min(t.shape[1] for t in tiles) // 12)))
    except TypeError:                              # older Pillow: bitmap font, no size
        font = ImageFont.load_default()
    probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    text_h = max(probe.textbbox((0, 0), s or " ", font=font)[3] for s in labels) + 2 * gap

    width = sum(t.shape[1] for t in tiles) + gap * (len(tiles) + 1)
    height = text_h + max(t.shape[0] for t in tiles) + gap
    canvas = Image.new("RGB", (width, height), tuple(background))
    draw = ImageDraw.Draw(canvas)
    x = gap
    for tile, label in zip(tiles, labels):
        canvas.paste(Image.fromarray(np.ascontiguousarray(tile), "RGB"), (x, text_h))
        # shorten the label until it fits above its tile
        shown = label
        while len(shown) > 1 and probe.textlength(shown, font=font) > tile.shape[1]:
            shown = shown.rstrip("…")[:-1] + "…"
        draw.text((x, gap), shown, fill=(235, 235, 235), font=font)
        x += tile.shape[1] + gap
    _ensure_parent(path)
    canvas.save(os.fspath(path))
    return os.fspath(path)
