"""The direct view's antialiasing pattern: a rotated lattice of N = 1 + g² samples per pixel.

A k × k grid gives a vertical or horizontal edge only k + 1 coverage levels: a silhouette
seen against the background comes out as a staircase of k + 1 steps, which FLIP measures and
users see. The lattice below puts its N samples of a pixel in N different columns and N
different rows (an N-rooks pattern: N + 1 levels for such edges) and spreads them evenly in
2D. It is the rank-1 lattice of generator (1, g) / N, whose reduced basis

    u1 = (1, g) / N,   u2 = (-g, 1) / N

is a square lattice rotated by atan(g): one render of the scene through a rotated and scaled
camera samples it exactly, so the cost is one draw per mesh, as for the grid. The render
target covers the rotated frame, (W + gH) × (gW + H) texels (g = 2: 5 samples for about
the cost of a 3 × 3 grid, g = 3: 10 for that of 4 × 4, g = 4: 17 for that of 5 × 5). The
renderer's antialiasing setting k takes the smallest lattice with at least k² samples.

Coordinates: window pixels with the origin at the bottom left (OpenGL's), pixel (X, Y)
spanning [X, X + 1) × [Y, Y + 1). Sample i of pixel (X, Y) lies at

    s = (X, Y) + ((i + 1/2) / N, ((i g mod N) + 1/2) / N),

which is the lattice point c + M m with c = (1/2N, 1/2N), M = [u1 u2], m integer; m is the
sample's texel in the render target, offset by `origin` so that the frame's samples start at
texel 0. Pure numpy: the renderer turns `clip_matrix()` into a projection and gives the
downsample shader `g`, `samples` and `origin`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

import numpy as np


@dataclass(frozen=True)
class Lattice:
    g: int            # generator; 0 = one sample per pixel at its centre
    width: int        # the output image, pixels
    height: int

    @classmethod
    def for_supersample(cls, k: int, width: int, height: int) -> "Lattice":
        """The smallest lattice with at least the k × k grid's k² samples (k = 2: 5, k = 3: 10,
        k = 4: 17). Fewer samples with more levels (g = k - 1) is no better where a silhouette
        is at a generic angle, and at small sizes those are most of the error (docs/tuning.md)."""
        k = max(int(k), 1)
        g = 0
        while 1 + g * g < k * k:
            g += 1
        return cls(g, int(width), int(height))

    @property
    def samples(self) -> int:
        return 1 + self.g * self.g

    @property
    def a(self) -> np.ndarray:
        """M⁻¹, integer: window position (relative to c) → lattice coordinates."""
        return np.array([[1, self.g], [-self.g, 1]], np.int64)

    def offsets(self) -> np.ndarray:
        """(N, 2) the samples' positions inside a pixel, in [0, 1)²."""
        n = self.samples
        i = np.arange(n)
        return np.stack([(i + 0.5) / n, ((i * self.g) % n + 0.5) / n], axis=1)

    def _extent(self) -> Tuple[np.ndarray, np.ndarray]:
        c = np.full(2, 0.5 / self.samples)
        corners = np.array([[0, 0], [self.width, 0], [0, self.height], [self.width, self.height]], float)
        m = (corners - c) @ self.a.T.astype(float)
        return np.ceil(m.min(axis=0) - 1e-9).astype(np.int64), np.floor(m.max(axis=0) + 1e-9).astype(np.int64)

    @property
    def origin(self) -> Tuple[int, int]:
        """The lattice coordinates of render-target texel (0, 0)."""
        lo, _ = self._extent()
        return int(lo[0]), int(lo[1])

    @property
    def target_size(self) -> Tuple[int, int]:
        lo, hi = self._extent()
        return int(hi[0] - lo[0] + 1), int(hi[1] - lo[1] + 1)

    def sample_texels(self) -> np.ndarray:
        """(H, W, N, 2) the render-target texel (x, y) of each sample of each pixel: what the
        downsample shader computes (for tests)."""
        n, g = self.samples, self.g
        i = np.arange(n)
        q = (i * g) // n
        e = np.stack([i - g * q, -q], axis=1)                 # M⁻¹ d_i, exactly integer
        y, x = np.mgrid[0:self.height, 0:self.width]
        base = np.stack([x + g * y, -g * x + y], axis=-1)     # M⁻¹ (X, Y)
        return base[:, :, None, :] + e[None, None] - np.array(self.origin)

    def clip_matrix(self) -> np.ndarray:
        """4 × 4 matrix taking the camera's clip coordinates to the render target's: x and y
        through window → lattice → target NDC, z and w unchanged (an affine map of NDC is
        linear in clip space, and keeps w, so depth and perspective-correct varyings are the
        camera's)."""
        w, h = self.width, self.height
        tw, th = self.target_size
        c = np.full(2, 0.5 / self.samples)
        to_window = np.array([[w / 2, 0, w / 2], [0, h / 2, h / 2], [0, 0, 1.0]])
        a = self.a.astype(float)
        shift = -a @ c - np.array(self.origin, float) + 0.5
        to_target = np.block([[a, shift[:, None]], [np.zeros((1, 2)), np.ones((1, 1))]])
        to_ndc = np.array([[2 / tw, 0, -1], [0, 2 / th, -1], [0, 0, 1.0]])
        s3 = to_ndc @ to_target @ to_window                   # on (x, y, w)
        m = np.eye(4)
        for r, rr in ((0, 0), (1, 1)):
            m[rr, 0], m[rr, 1], m[rr, 3] = s3[r, 0], s3[r, 1], s3[r, 2]
        return m

    def target_fragments_per_pixel(self) -> float:
        tw, th = self.target_size
        return tw * th / max(self.width * self.height, 1)


def levels_on_vertical_edge(lattice: Lattice) -> int:
    """Distinct coverage values a vertical edge can give a pixel: one more than the number of
    distinct sample columns."""
    return len(np.unique(np.round(lattice.offsets()[:, 0], 9))) + 1

