"""Closed-form checks of core.metrics and core.image_io (no bpy, no mitsuba)."""
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from core import image_io, metrics  # noqa: E402


def _img(h=32, w=40, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.05, 0.9, (h, w, 3)).astype(np.float32)


# --------------------------------------------------------------------------- MSE family

def test_identical_images_have_zero_error():
    a = _img()
    assert metrics.rmse(a, a) == 0.0
    assert metrics.relmse(a, a) == 0.0
    assert metrics.psnr(a, a) == metrics.PSNR_CAP_DB == 100.0
    assert metrics.ssim(a, a) == pytest.approx(1.0, abs=1e-9)
    m, emap = metrics.flip(a, a)
    assert m == 0.0 and emap.shape == a.shape[:2] and np.all(emap == 0)


def test_constant_offset_rmse_and_psnr():
    ref = np.full((16, 16, 3), 0.5, np.float32)
    test = ref + np.float32(0.1)
    assert metrics.rmse(test, ref) == pytest.approx(0.1, rel=1e-6)
    assert metrics.psnr(test, ref) == pytest.approx(20.0, abs=1e-4)      # 10 log10(1/0.01)
    assert metrics.psnr(test, ref, peak=2.0) == pytest.approx(20.0 + 20 * math.log10(2), abs=1e-4)


def test_relmse_by_hand():
    ref = np.zeros((1, 2, 3), np.float32)
    ref[0, 0] = 1.0                      # (t - r)^2 / (r^2 + eps) with eps = 0.01
    ref[0, 1] = 0.0
    test = ref.copy()
    test[0, 0] = 1.5                     # 0.25 / 1.01
    test[0, 1] = 0.1                     # 0.01 / 0.01 = 1
    expected = (0.25 / 1.01 + 1.0) / 2   # same for every channel
    assert metrics.relmse(test, ref) == pytest.approx(expected, rel=1e-6)
    assert metrics.relmse(test, ref, eps=1.0) == pytest.approx((0.25 / 2 + 0.01 / 1) / 2, rel=1e-6)


def test_alpha_ignored_and_rgba_vs_rgb_allowed():
    a = _img()
    rgba = np.concatenate([a, np.zeros_like(a[:, :, :1])], axis=2)
    assert metrics.rmse(rgba, a) == 0.0


@pytest.mark.parametrize("fn", [metrics.rmse, metrics.relmse, metrics.psnr, metrics.ssim,
                                metrics.flip, metrics.all_metrics])
def test_shape_mismatch_raises(fn):
    with pytest.raises(ValueError, match="shape mismatch"):
        fn(_img(32, 40), _img(32, 41))
    with pytest.raises(ValueError, match="shape"):
        fn(np.zeros((8, 8)), np.zeros((8, 8)))


def test_bad_mask_shape_raises():
    with pytest.raises(ValueError, match="mask shape"):
        metrics.rmse(_img(), _img(), mask=np.ones((3, 3), bool))


def test_nonfinite_reference_raises():
    ref = _img()
    ref[3, 4, 1] = np.nan
    with pytest.raises(ValueError, match="reference"):
        metrics.rmse(_img(), ref)


def test_nonfinite_test_counts_as_maximal_error():
    ref = np.full((10, 10, 3), 0.5, np.float32)
    test = ref.copy()
    test[0, 0, :] = np.nan
    test[0, 1, :] = np.inf
    # 2 pixels x 3 channels of squared error max(1, 0.25) = 1 out of 300 elements
    assert metrics.rmse(test, ref) == pytest.approx(math.sqrt(6 / 300), rel=1e-9)
    assert metrics.relmse(test, ref) == pytest.approx(6 / 300 / 0.26, rel=1e-9)
    assert math.isfinite(metrics.psnr(test, ref))
    m, emap = metrics.flip(test, ref)
    assert emap[0, 0] == 1.0 and emap[0, 1] == 1.0 and np.all(np.isfinite(emap))
    assert m >= 2 / 100
    smap = metrics.ssim_map(test, ref)
    assert smap[0, 0] == -1.0 and np.all(np.isfinite(smap))
    d = metrics.all_metrics(test, ref)
    assert d["nonfinite_pixels"] == 2
    assert all(math.isfinite(d[k]) for k in metrics.METRIC_KEYS)


# --------------------------------------------------------------------------- SSIM, FLIP

def test_ssim_noisy_below_one():
    a = _img(48, 48)
    rng = np.random.default_rng(1)
    noisy = a + rng.normal(0, 0.1, a.shape).astype(np.float32)
    s = metrics.ssim(noisy, a)
    assert 0.0 < s < 0.99
    s_less = metrics.ssim(a + rng.normal(0, 0.02, a.shape).astype(np.float32), a)
    assert s < s_less < 1.0


def test_ssim_constant_images():
    # constant images: SSIM reduces to the luminance term (2 mu_t mu_r + C1) / (mu_t^2 + mu_r^2 + C1)
    ref = np.full((20, 20, 3), 0.5)
    test = np.full((20, 20, 3), 0.25)
    c1 = 0.01 ** 2
    expect = (2 * 0.5 * 0.25 + c1) / (0.25 + 0.0625 + c1)
    assert metrics.ssim(test, ref) == pytest.approx(expect, rel=1e-9)


def test_flip_black_vs_white_large():
    black = np.zeros((32, 32, 3), np.float32)
    white = np.ones((32, 32, 3), np.float32)
    m, emap = metrics.flip(black, white)
    assert m > 0.9 and emap.dtype == np.float32
    assert 0.0 <= emap.min() and emap.max() <= 1.0


def test_flip_linear_input_matches_srgb_encoded_input():
    """We pass clamped linear RGB with inputsRGB=False; that must equal FLIP on the
    sRGB-encoded images with inputsRGB=True (flip_evaluator's LDR default)."""
    import flip_evaluator
    ref = _img(32, 32, 3)
    test = np.clip(ref + np.random.default_rng(4).normal(0, 0.08, ref.shape), 0, 1).astype(np.float32)
    ours, _ = metrics.flip(test, ref)
    _, theirs, _ = flip_evaluator.evaluate(image_io.linear_to_srgb(ref), image_io.linear_to_srgb(test),
                                           "LDR", inputsRGB=True, applyMagma=False)
    assert ours == pytest.approx(theirs, abs=1e-4)


def test_flip_clamps_hdr_values():
    ref = np.full((16, 16, 3), 0.8, np.float32)
    m, _ = metrics.flip(ref * 5, ref * 1.25)     # both clamp to 1
    assert m == 0.0


# --------------------------------------------------------------------------- masks

def test_masked_metrics_only_see_mask_pixels():
    ref = np.full((8, 8, 3), 0.5, np.float32)
    test = ref.copy()
    test[:, 4:] += 0.2                    # error only in the right half
    left = np.zeros((8, 8), bool)
    left[:, :4] = True
    right = ~left
    assert metrics.rmse(test, ref, mask=left) == 0.0
    assert metrics.rmse(test, ref, mask=right) == pytest.approx(0.2, rel=1e-6)
    assert metrics.rmse(test, ref) == pytest.approx(math.sqrt(0.04 / 2), rel=1e-6)
    assert metrics.psnr(test, ref, mask=left) == 100.0
    assert metrics.relmse(test, ref, mask=right.astype(np.float32)) == pytest.approx(0.04 / 0.26, rel=1e-6)
    assert math.isnan(metrics.rmse(test, ref, mask=np.zeros((8, 8), bool)))


def test_flip_masked_mean():
    emap = np.zeros((4, 4), np.float32)
    emap[0, :] = 0.8
    mask = np.zeros((4, 4), bool)
    mask[0, :2] = True
    mask[1, :2] = True
    assert metrics.flip_masked_mean(emap, mask) == pytest.approx(0.4)
    assert metrics.flip_masked_mean(emap[:, :, None], mask[:, :, None]) == pytest.approx(0.4)
    with pytest.raises(ValueError):
        metrics.flip_masked_mean(emap, np.ones((3, 4), bool))


def test_all_metrics_keys_and_reflector_suffix():
    ref = _img(32, 32)
    test = ref.copy()
    test[16:] = np.clip(test[16:] + 0.3, 0, 1)
    mask = np.zeros((32, 32), bool)
    mask[:8] = True                      # far from the changed rows (SSIM window radius 5)
    d = metrics.all_metrics(test, ref)
    assert set(metrics.METRIC_KEYS) <= set(d) and not any(k.endswith("_reflector") for k in d)
    dm = metrics.all_metrics(test, ref, mask=mask)
    for k in metrics.METRIC_KEYS:
        assert dm[k] == pytest.approx(d[k])
        assert k + "_reflector" in dm
    assert dm["rmse_reflector"] == 0.0 and dm["psnr_reflector"] == 100.0
    assert dm["ssim_reflector"] == pytest.approx(1.0)
    assert dm["flip_reflector"] < 0.02 < dm["flip"]
    assert dm["reflector_pixels"] == 8 * 32
    assert dm["rmse"] == pytest.approx(metrics.rmse(test, ref))
    assert dm["relmse"] == pytest.approx(metrics.relmse(test, ref))
    assert dm["ssim"] == pytest.approx(metrics.ssim(test, ref))


# --------------------------------------------------------------------------- image_io

def test_srgb_roundtrip_and_known_values():
    x = np.linspace(0, 1, 101, dtype=np.float32)
    assert np.allclose(image_io.srgb_to_linear(image_io.linear_to_srgb(x)), x, atol=1e-6)
    assert image_io.linear_to_srgb(np.float32(0.18)) == pytest.approx(0.4614, abs=1e-3)
    assert image_io.linear_to_srgb(np.float32(1.0)) == pytest.approx(1.0, abs=1e-6)


def test_png_roundtrip_nan_safe(tmp_path):
    a = _img(12, 10)
    a[0, 0] = np.nan
    a[0, 1] = np.inf
    a[0, 2] = 7.0
    p = image_io.write_png(tmp_path / "a.png", a)
    b = image_io.read_png_linear(p)
    assert b.shape == (12, 10, 3) and b.dtype == np.float32
    assert np.all(b[0, 0] == 0) and np.all(b[0, 1] == 1) and np.all(b[0, 2] == 1)
    # 8-bit sRGB quantisation: at most half a code value in display space
    enc_err = np.abs(image_io.linear_to_srgb(b[1:]) - image_io.linear_to_srgb(a[1:]))
    assert enc_err.max() <= 0.5 / 255 + 1e-6
    # row 0 = top: a bright top row stays on top
    top = np.zeros((4, 3, 3), np.float32)
    top[0] = 1
    from PIL import Image
    image_io.write_png(tmp_path / "top.png", top, exposure=1.0)
    px = np.asarray(Image.open(tmp_path / "top.png"))
    assert px[0].min() == 255 and px[3].max() == 0


def test_png_exposure_and_rgba(tmp_path):
    a = np.full((2, 2, 4), 0.25, np.float32)
    a[..., 3] = 0.5
    b = image_io.read_png_linear(image_io.write_png(tmp_path / "e.png", a, exposure=2.0))
    assert b.shape == (2, 2, 4)
    assert b[0, 0, 0] == pytest.approx(0.5, abs=0.005) and b[0, 0, 3] == pytest.approx(0.5, abs=0.003)


def test_pfm_roundtrip_and_orientation(tmp_path):
    a = np.arange(5 * 4 * 3, dtype=np.float32).reshape(5, 4, 3) * 0.5 - 3
    p = image_io.write_pfm(tmp_path / "a.pfm", a)
    assert np.array_equal(image_io.read_pfm(p), a)
    raw = open(p, "rb").read()
    header = b"PF\n4 5\n-1.0\n"
    assert raw.startswith(header)
    first_stored = np.frombuffer(raw[len(header):len(header) + 12], "<f4")
    assert np.array_equal(first_stored, a[-1, 0])          # bottom row first on disk
    g = a[:, :, 0]
    assert np.array_equal(image_io.read_pfm(image_io.write_pfm(tmp_path / "g.pfm", g)), g)
    # big-endian file (positive scale) is read too
    with open(tmp_path / "be.pfm", "wb") as f:
        f.write(b"PF\n4 5\n1.0\n" + np.ascontiguousarray(a[::-1]).astype(">f4").tobytes())
    assert np.array_equal(image_io.read_pfm(tmp_path / "be.pfm"), a)


def test_error_map_png(tmp_path):
    from PIL import Image
    e = np.tile(np.linspace(0, 1, 64, dtype=np.float32), (16, 1))
    e[0, 0] = np.nan
    p = image_io.write_error_map_png(tmp_path / "err.png", e)
    px = np.asarray(Image.open(p))
    assert px.shape == (16, 64, 3)
    lum = px.astype(float) @ [0.2126, 0.7152, 0.0722]
    assert np.all(np.diff(lum[1]) >= -1)                  # magma brightens monotonically
    assert lum[1, 0] < 10 and lum[1, -1] > 200
    assert np.array_equal(px[0, 0], px[1, -1])           # NaN shown as maximal error


def test_side_by_side_png(tmp_path):
    from PIL import Image
    a = _img(30, 40)
    emap = np.random.default_rng(0).random((30, 40)).astype(np.float32)
    p = image_io.side_by_side_png(tmp_path / "s.png", [a, a * 0.5, emap],
                                  ["reference", "a very long label that will not fit", "FLIP"])
    im = Image.open(p)
    assert im.size[0] == 3 * 40 + 4 * 4 and im.size[1] > 30
    with pytest.raises(ValueError):
        image_io.side_by_side_png(tmp_path / "x.png", [a], ["a", "b"])


def test_masked_metrics_follow_their_definitions():
    """Each `_reflector` metric over a mask that holds part of the error equals the metric's
    own function with that mask (relMSE as mean (t - r)² / (r² + eps) over the mask)."""
    rng = np.random.default_rng(5)
    ref = rng.uniform(0.05, 0.9, (24, 24, 3)).astype(np.float32)
    test = ref.copy()
    test[10:] += rng.normal(0, 0.1, test[10:].shape).astype(np.float32)
    mask = np.zeros((24, 24), bool)
    mask[6:18, 4:20] = True
    dm = metrics.all_metrics(test, ref, mask=mask)
    t, r = test.astype(np.float64)[mask], ref.astype(np.float64)[mask]
    assert dm["relmse_reflector"] == pytest.approx(np.mean((t - r) ** 2 / (r * r + 1e-2)), rel=1e-6)
    assert dm["relmse_reflector"] == pytest.approx(metrics.relmse(test, ref, mask=mask), rel=1e-9)
    assert dm["rmse_reflector"] == pytest.approx(np.sqrt(np.mean((t - r) ** 2)), rel=1e-6)
    assert dm["psnr_reflector"] == pytest.approx(metrics.psnr(test, ref, mask=mask), rel=1e-9)
    assert dm["relmse_reflector"] != pytest.approx(dm["relmse"], rel=1e-3)   # the mask matters
