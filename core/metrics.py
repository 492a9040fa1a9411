"""Error metrics between a test render and a reference (ground truth) render.

No bpy, no mitsuba: numpy and flip_evaluator only.

Inputs are float arrays (H, W, 3) or (H, W, 4) of linear RGB, row 0 = top. Only the RGB
channels are compared (alpha is ignored), so an RGBA test may be compared with an RGB
reference; H and W must match, anything else raises ValueError. A mask is a boolean
(H, W) array (or (H, W, 1); numeric masks are taken as mask > 0.5) selecting the pixels
that count.

Non-finite values
-----------------
The *reference* must be finite (ValueError otherwise: a broken ground truth must not go
unnoticed). NaN or +-Inf in the *test* image count as maximal error, never ignored:
  - rmse / relmse / psnr: every non-finite test channel value contributes a squared error
    of max(1, ref^2), i.e. it is off by the whole display range (or by 100 % of the
    reference where that is brighter). relmse divides that by (ref^2 + eps) as usual.
  - flip: pixels with any non-finite channel get FLIP error 1 (FLIP's maximum) in the map,
    and the mean includes them.
  - ssim: such pixels get SSIM -1 (the bottom of SSIM's range) in the map; their value is
    replaced by the "opposite" of the reference (1 - ref) for the neighbours' windows.
all_metrics also reports `nonfinite_pixels` so a NaN never hides inside an average.

An empty mask (or a mask that selects nothing) gives NaN for that metric.
"""
from __future__ import annotations

from typing import Dict, Optional, Tuple

import numpy as np

__all__ = [
    "PSNR_CAP_DB",
    "LUMA",
    "rmse",
    "mse",
    "relmse",
    "psnr",
    "ssim",
    "ssim_map",
    "flip",
    "flip_masked_mean",
    "all_metrics",
    "METRIC_KEYS",
]

#: psnr() of images with zero error (or a PSNR above this) is reported as this many dB,
#: so that the number stays finite and JSON/CSV/plot friendly.
PSNR_CAP_DB = 100.0

#: Rec. 709 / linear sRGB luminance weights.
LUMA = np.array([0.2126, 0.7152, 0.0722])

#: keys of all_metrics() besides the *_reflector variants.
METRIC_KEYS = ("rmse", "relmse", "psnr", "ssim", "flip")


# --------------------------------------------------------------------------- validation

def _check_pair(test, ref) -> Tuple[np.ndarray, np.ndarray]:
    """Return (test_rgb, ref_rgb) as float64 (H, W, 3) after validating shapes."""
    t = np.asarray(test)
    r = np.asarray(ref)
    for name, a in (("test", t), ("ref", r)):
        if a.ndim != 3 or a.shape[2] not in (3, 4):
            raise ValueError(f"{name} image must have shape (H, W, 3) or (H, W, 4), got {a.shape}")
        if a.shape[0] < 1 or a.shape[1] < 1:
            raise ValueError(f"{name} image is empty: {a.shape}")
        if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
            raise ValueError(f"{name} image must be numeric, got dtype {a.dtype}")
    if t.shape[:2] != r.shape[:2]:
        raise ValueError(f"shape mismatch: test is {t.shape[0]}x{t.shape[1]} (HxW), "
                         f"ref is {r.shape[0]}x{r.shape[1]}")
    t = t[:, :, :3].astype(np.float64)
    r = r[:, :, :3].astype(np.float64)
    if not np.all(np.isfinite(r)):
        n = int(np.count_nonzero(~np.all(np.isfinite(r), axis=2)))
        raise ValueError(f"reference image has {n} pixel(s) with NaN/Inf")
    return t, r


def _check_mask(mask, shape_hw) -> Optional[np.ndarray]:
    if mask is None:
        return None
    m = np.asarray(mask)
    if m.ndim == 3 and m.shape[2] == 1:
        m = m[:, :, 0]
    if m.shape != tuple(shape_hw):
        raise ValueError(f"mask shape {m.shape} does not match image size {tuple(shape_hw)} (HxW)")
    if m.dtype != bool:
        m = np.nan_to_num(m.astype(np.float64), nan=0.0) > 0.5
    return m


def _sq_err(t: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Per-element squared error, non-finite test values counted as max(1, r^2)."""
    bad = ~np.isfinite(t)
    with np.errstate(invalid="ignore", over="ignore"):
        e = (t - r) ** 2
    if bad.any():
        e = np.where(bad, np.maximum(1.0, r * r), e)
    return e


def _masked_mean(values: np.ndarray, mask: Optional[np.ndarray]) -> float:
    """Mean over all elements, or over the (H, W) mask's pixels (all channels)."""
    if mask is not None:
        values = values[mask]
    if values.size == 0:
        return float("nan")
    return float(np.mean(values))


# --------------------------------------------------------------------------- MSE family

def mse(test, ref, mask=None) -> float:
    """Mean squared error over pixels and RGB channels (non-finite test = maximal, see module)."""
    t, r = _check_pair(test, ref)
    return _masked_mean(_sq_err(t, r), _check_mask(mask, t.shape[:2]))


def rmse(test, ref, mask=None) -> float:
    """Root mean squared error over pixels and RGB channels, in linear radiance units."""
    return float(np.sqrt(mse(test, ref, mask)))


def relmse(test, ref, mask=None, eps: float = 1e-2) -> float:
    """Relative MSE: mean over pixels and RGB channels of (t - r)^2 / (r^2 + eps)."""
    if not eps > 0:
        raise ValueError(f"eps must be positive, got {eps}")
    t, r = _check_pair(test, ref)
    return _masked_mean(_sq_err(t, r) / (r * r + eps), _check_mask(mask, t.shape[:2]))


def _psnr_from_mse(m: float, peak: float) -> float:
    if np.isnan(m):
        return float("nan")
    if m <= 0:
        return PSNR_CAP_DB
    return float(min(PSNR_CAP_DB, 10.0 * np.log10(peak * peak / m)))


def psnr(test, ref, peak: float = 1.0, mask=None) -> float:
    """PSNR in dB = 10 log10(peak^2 / MSE). Identical images (MSE 0) give PSNR_CAP_DB
    (100 dB) instead of +inf, and any PSNR above that cap is reported as the cap."""
    if not peak > 0:
        raise ValueError(f"peak must be positive, got {peak}")
    return _psnr_from_mse(mse(test, ref, mask), peak)


# --------------------------------------------------------------------------- SSIM

def _gauss_kernel(sigma: float = 1.5, radius: int = 5) -> np.ndarray:
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


def _blur(a: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Separable 'same'-size convolution of a 2-D array, symmetric (mirror) borders."""
    rad = len(k) // 2
    p = np.pad(a, rad, mode="symmetric")
    h, w = a.shape
    rows = np.zeros((h + 2 * rad, w))
    for i, kv in enumerate(k):
        rows += kv * p[:, i:i + w]
    out = np.zeros((h, w))
    for i, kv in enumerate(k):
        out += kv * rows[i:i + h, :]
    return out


def _luma01(x: np.ndarray, encode_srgb: bool) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    if encode_srgb:
        x = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return x @ LUMA


def ssim_map(test, ref, data_range: float = 1.0, encode_srgb: bool = False) -> np.ndarray:
    """Per-pixel SSIM (Wang, Bovik, Sheikh, Simoncelli 2004) of the luminance, (H, W) float64.

    Luminance Y = 0.2126 R + 0.7152 G + 0.0722 B of the RGB values clamped to [0, 1]
    (linear, or sRGB-encoded first when encode_srgb=True). 11x11 Gaussian window with
    sigma 1.5, K1 = 0.01, K2 = 0.03, L = data_range; mirrored borders so the map has the
    image's size. Pixels with non-finite test values are set to -1 (see module doc)."""
    t, r = _check_pair(test, ref)
    bad = ~np.all(np.isfinite(t), axis=2)
    yr = _luma01(r, encode_srgb)
    yt = _luma01(np.where(np.isfinite(t), t, 0.0), encode_srgb)
    if bad.any():
        yt = np.where(bad, 1.0 - yr, yt)
    k = _gauss_kernel()
    c1 = (0.01 * data_range) ** 2
    c2 = (0.03 * data_range) ** 2
    mu_t, mu_r = _blur(yt, k), _blur(yr, k)
    s_tt = _blur(yt * yt, k) - mu_t * mu_t
    s_rr = _blur(yr * yr, k) - mu_r * mu_r
    s_tr = _blur(yt * yr, k) - mu_t * mu_r
    num = (2 * mu_t * mu_r + c1) * (2 * s_tr + c2)
    den = (mu_t * mu_t + mu_r * mu_r + c1) * (s_tt + s_rr + c2)
    m = num / den
    if bad.any():
        m[bad] = -1.0
    return m


def ssim(test, ref, mask=None, data_range: float = 1.0, encode_srgb: bool = False) -> float:
    """Mean SSIM (see ssim_map) over all pixels, or over the mask's pixels. 1 = identical."""
    m = ssim_map(test, ref, data_range, encode_srgb)
    return _masked_mean(m, _check_mask(mask, m.shape))


# --------------------------------------------------------------------------- FLIP

def flip(test, ref, ppd: Optional[float] = None) -> Tuple[float, np.ndarray]:
    """LDR-FLIP (NVIDIA, Andersson et al. 2020) via the flip_evaluator package.

    Returns (mean FLIP error, error map (H, W) float32 in [0, 1]); 0 = identical.

    Colour space: flip_evaluator.evaluate(reference, test, "LDR", inputsRGB=True, ...) takes
    HxWxC arrays with values in [0, 1] and by default assumes they are *sRGB-encoded*; with
    inputsRGB=False it takes *linear* RGB in [0, 1] (it linearises sRGB input itself before
    its YCxCz transform). Our images are linear, so we clamp RGB to [0, 1] and pass them
    with inputsRGB=False; that matches sRGB-encoding them and passing inputsRGB=True to
    ~1e-5 without an extra round trip. Viewing condition: FLIP's default 67 pixels per degree
    unless `ppd` is given. Non-finite test pixels get error 1 (see module doc).
    """
    import flip_evaluator

    t, r = _check_pair(test, ref)
    bad = ~np.all(np.isfinite(t), axis=2)
    r01 = np.clip(r, 0.0, 1.0)
    t01 = np.clip(np.where(np.isfinite(t), t, 0.0), 0.0, 1.0)
    if bad.any():
        t01 = np.where(bad[:, :, None], 1.0 - r01, t01)
    params = {}
    if ppd is not None:
        if not ppd > 0:          # flip_evaluator would sys.exit() on this
            raise ValueError(f"ppd must be positive, got {ppd}")
        params["ppd"] = float(ppd)
    emap, _mean, _used = flip_evaluator.evaluate(
        np.ascontiguousarray(r01, dtype=np.float32), np.ascontiguousarray(t01, dtype=np.float32),
        "LDR", inputsRGB=False, applyMagma=False, computeMeanError=False, parameters=params)
    emap = np.asarray(emap, dtype=np.float32).reshape(t.shape[0], t.shape[1])
    emap = np.array(emap)                      # own, writable copy
    if bad.any():
        emap[bad] = 1.0
    return float(np.mean(emap, dtype=np.float64)), emap


def flip_masked_mean(error_map, mask) -> float:
    """Mean of a FLIP error map (H, W) or (H, W, 1) over the mask's pixels (NaN if empty)."""
    e = np.asarray(error_map, dtype=np.float64)
    if e.ndim == 3 and e.shape[2] == 1:
        e = e[:, :, 0]
    if e.ndim != 2:
        raise ValueError(f"error map must have shape (H, W) or (H, W, 1), got {e.shape}")
    m = _check_mask(mask, e.shape)
    return _masked_mean(np.where(np.isfinite(e), e, 1.0), m)


# --------------------------------------------------------------------------- all at once

def all_metrics(test, ref, mask=None, eps: float = 1e-2, peak: float = 1.0,
                return_maps: bool = False) -> Dict:
    """All metrics at once: {rmse, relmse, psnr, ssim, flip, nonfinite_pixels} and, when a
    mask is given, the same five with suffix `_reflector` over the mask's pixels only (plus
    `reflector_pixels`, the mask's pixel count). FLIP and SSIM are computed once for the
    whole image and their maps averaged over the mask. With return_maps=True the dict also
    holds "flip_map" and "ssim_map" arrays (not JSON material: pop them before reporting)."""
    t, r = _check_pair(test, ref)
    m = _check_mask(mask, t.shape[:2])
    se = _sq_err(t, r)
    rel = se / (r * r + eps)
    smap = ssim_map(t, r)
    fmean, fmap = flip(t, r)
    out = {
        "rmse": float(np.sqrt(np.mean(se))),
        "relmse": float(np.mean(rel)),
        "psnr": _psnr_from_mse(float(np.mean(se)), peak),
        "ssim": float(np.mean(smap)),
        "flip": fmean,
        "nonfinite_pixels": int(np.count_nonzero(~np.all(np.isfinite(t), axis=2))),
    }
    if m is not None:
        mse_m = _masked_mean(se, m)
        out.update({
            "rmse_reflector": float(np.sqrt(mse_m)),
            "relmse_reflector": _masked_mean(rel, m),
            "psnr_reflector": _psnr_from_mse(mse_m, peak),
            "ssim_reflector": _masked_mean(smap, m),
            "flip_reflector": flip_masked_mean(fmap, m),
            "reflector_pixels": int(np.count_nonzero(m)),
        })
    if return_maps:
        out["flip_map"] = fmap
        out["ssim_map"] = smap
    return out
