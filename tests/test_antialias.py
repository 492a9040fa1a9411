"""The antialiasing lattice (core/antialias.py) against its definition. Plain numpy, no Blender."""
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core import antialias  # noqa: E402

CASES = [(0, 7, 5), (1, 8, 6), (2, 9, 7), (3, 16, 9), (4, 5, 11), (3, 64, 48)]


@pytest.mark.parametrize("g,w,h", CASES)
def test_projection_puts_each_sample_on_its_texel_centre(g, w, h):
    """A point at sample i of pixel (X, Y), projected with clip_matrix(), lands on the centre
    of the texel the downsample reads for it, inside the target, and no two samples share
    a texel."""
    lat = antialias.Lattice(g, w, h)
    texels = lat.sample_texels()
    tw, th = lat.target_size
    y, x = np.mgrid[0:h, 0:w]
    s = np.stack([x, y], -1)[:, :, None, :] + lat.offsets()[None, None]
    ndc = s / np.array([w, h]) * 2 - 1
    wclip = 1.7                                            # any w: the map is linear in clip space
    clip = np.concatenate([ndc * wclip, np.full(ndc.shape[:-1] + (2,), wclip)], -1)
    clip[..., 2] = 0.3 * wclip
    t = clip @ lat.clip_matrix().T
    assert np.allclose(t[..., 2:], clip[..., 2:])           # depth and w untouched
    window = (t[..., :2] / t[..., 3:] + 1) / 2 * np.array([tw, th])
    assert np.abs(window - (texels + 0.5)).max() < 1e-6
    assert texels.min() >= 0 and (texels[..., 0] < tw).all() and (texels[..., 1] < th).all()
    flat = texels.reshape(-1, 2)
    assert len(np.unique(flat, axis=0)) == len(flat)


@pytest.mark.parametrize("g", [1, 2, 3, 4])
def test_samples_are_n_rooks(g):
    """N samples in N different columns and N different rows: a vertical or horizontal edge
    gets N + 1 coverage levels, where a k × k grid gets k + 1."""
    lat = antialias.Lattice(g, 4, 4)
    off = lat.offsets()
    n = lat.samples
    assert n == 1 + g * g and off.shape == (n, 2)
    assert ((off >= 0) & (off < 1)).all()
    for axis in (0, 1):
        assert len(np.unique(np.round(off[:, axis] * n - 0.5).astype(int))) == n
    assert antialias.levels_on_vertical_edge(lat) == n + 1


def test_samples_spread_in_2d():
    """Not only N-rooks (a diagonal would be too): the nearest two samples of the lattice,
    across pixel borders, are as far apart as a square grid of the same density allows."""
    for g in (2, 3, 4):
        lat = antialias.Lattice(g, 4, 4)
        off = lat.offsets()
        pts = np.concatenate([off + np.array([dx, dy]) for dx in (-1, 0, 1) for dy in (-1, 0, 1)])
        d = np.linalg.norm(off[:, None] - pts[None], axis=2)
        d[d < 1e-12] = np.inf
        assert d.min() == pytest.approx(1.0 / np.sqrt(lat.samples))


@pytest.mark.parametrize("k,samples", [(1, 1), (2, 5), (3, 10), (4, 17)])
def test_supersample_gives_at_least_the_grid_samples(k, samples):
    lat = antialias.Lattice.for_supersample(k, 512, 512)
    assert lat.samples == samples >= k * k
    # and costs about a grid of its size: the target covers the rotated frame
    assert lat.target_fragments_per_pixel() < 2.0 * lat.samples
