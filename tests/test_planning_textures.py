"""§4.2: texture resolutions, slab contents, the budget (core/planning/textures.py). Plain numpy, no Blender."""
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core import planning  # noqa: E402
from core.scene_arrays import MeshArrays  # noqa: E402
from planning_cases import box_mesh, look_at  # noqa: E402


def test_texture_resolution_closed_form():
    cam = look_at([0, -4, 2], [0, 1, 0])
    bv = planning.BoundingVolume(np.zeros(3), np.ones(3), np.full(3, 0.5), 1.0)
    o = np.array([0.5, 0.5, -1.0])                   # Ō one unit below c along R̄ = +z
    l_eo = np.linalg.norm(cam.eye - o)
    psi = 1e-3
    res, clamped = planning.texture_resolutions(cam, o, bv, np.array([0, 0, 1.0]),
                                                np.array([0.0, 0.5]), psi, 1 << 20)
    w = 2 * (l_eo + 1.0) * math.tan(psi / 2)
    assert res == [planning.next_pow2(2.0 / w)] and not clamped
    res, clamped = planning.texture_resolutions(cam, o, bv, np.array([0, 0, 1.0]),
                                                np.array([0.0, 0.5]), psi, 256)
    assert res == [256] and clamped


def test_next_pow2():
    assert [planning.next_pow2(x) for x in (0.3, 1, 2, 3, 1024, 1025)] == [1, 1, 2, 4, 1024, 2048]


def test_empty_slab_detected_from_extent():
    a = box_mesh("a", [0, 0, 0], [1, 1, 0.15])
    b = box_mesh("b", [0, 0, 0.85], [1, 1, 1])
    both = MeshArrays("ab", "TARGET", np.concatenate([a.positions, b.positions]),
                      np.concatenate([a.normals, b.normals]), np.concatenate([a.colors, b.colors]))
    bv = planning.bounding_volume(both)
    occ = planning.occupied_slabs(both, bv, np.array([0, 0, 1.0]), np.linspace(-0.5, 0.5, 6))
    assert occ.tolist() == [True, False, False, False, True]


def _stack(name, slabs, res):
    t = planning.TargetPlan(name, skipped=False, resolutions=[res] * slabs,
                            offsets=np.linspace(0.0, 1.0, slabs + 1))
    t.content_rects = np.array([[0.1 * (i % 2), 0.2, 0.5 + 0.1 * (i % 2), 0.6] for i in range(slabs)])
    return t


def test_pack_slabs_puts_smaller_slabs_several_to_a_layer():
    """Layers of the largest side (512): one 512² slab a layer, sixteen 128² ones in rows,
    each resolution in layers of its own, a slab without texture nowhere."""
    res = [128] * 17 + [512, 0, 256]
    p = planning.pack_slabs(res)
    assert p.layer_size == 512 and p.layers == 1 + 1 + 2      # 512, 256, 128 ×16, 128 ×1
    assert p.tiles[17] == planning.Tile(0, 0, 0)
    assert p.tiles[19] == planning.Tile(1, 0, 0)
    assert p.tiles[0] == planning.Tile(2, 0, 0) and p.tiles[1] == planning.Tile(2, 128, 0)
    assert p.tiles[4] == planning.Tile(2, 0, 128) and p.tiles[15] == planning.Tile(2, 384, 384)
    assert p.tiles[16] == planning.Tile(3, 0, 0) and p.tiles[18] is None
    # no two slabs share texels
    texels = set()
    for r, tile in zip(res, p.tiles):
        if tile is None:
            continue
        square = {(tile.layer, tile.x + i, tile.y + j) for i in range(0, r, 8) for j in range(0, r, 8)}
        assert not square & texels and tile.x + r <= 512 and tile.y + r <= 512
        texels |= square
    # with mip levels, one slab a layer (the atlas builds each layer's levels from its corner)
    flat = planning.pack_slabs(res, tiled=False)
    assert flat.layers == 19 and all(t.x == t.y == 0 for t in flat.tiles if t is not None)


def test_texture_memory_is_the_packed_array():
    """One 512² slab and sixteen 128² slabs: two RGBA16F layers of 512² (4 MB); with mip levels,
    17 layers and their atlas (24 bytes a texel: 102 MB)."""
    t = _stack("t", 17, 128)
    t.resolutions = [512] + [128] * 16
    assert planning.sample_texture_megabytes([t], use_mipmaps=False) == 4.0
    assert planning.sample_texture_megabytes([t], use_mipmaps=True) == 17 * 512 * 512 * 24 / 2 ** 20
    assert planning.fit_texture_budget([t], budget_mb=8.0, use_mipmaps=False) == []
    assert t.resolutions == [512] + [128] * 16


def test_texture_budget_halves_the_finest_textures_of_a_shallow_stack():
    t = _stack("t", 2, 2048)
    t.resolutions = [2048, 1024]
    given_up = planning.fit_texture_budget([t], budget_mb=16.0, use_mipmaps=True)
    assert planning.sample_texture_megabytes([t], use_mipmaps=True) <= 16.0 and t.slab_count == 2
    assert t.texture_clamped and given_up == [f"t: textures 2048 → {max(t.resolutions)} px"]


def test_texture_budget_merges_the_planes_of_a_deep_stack():
    """32 slabs of 512² and 2 of 256² (34 layers, 204 MB) in 30 MB. Halving alone needs two
    halvings (12.75 MB: every texel four times as wide); one halving with the deep stack's
    planes halved (27 MB) costs as much (a merge counts MERGE_COST = 2) and keeps more, so it
    is taken; the shallow stack keeps its textures."""
    deep, shallow = _stack("deep", 32, 512), _stack("shallow", 2, 256)
    given_up = planning.fit_texture_budget([deep, shallow], budget_mb=30.0, use_mipmaps=True)
    assert deep.slab_count == 16 and deep.resolutions == [256] * 16
    assert shallow.resolutions == [256, 256] and shallow.given_up == []
    assert given_up == ["deep: textures 512 → 256 px, planes 32 → 16"]
    assert 25.0 < planning.sample_texture_megabytes([deep, shallow], use_mipmaps=True) <= 30.0


def test_texture_budget_prefers_halving_where_it_costs_less():
    """The same stacks in 110 MB: one halving (51 MB) costs less than one merge (108 MB)."""
    deep, shallow = _stack("deep", 32, 512), _stack("shallow", 2, 256)
    assert planning.fit_texture_budget([deep, shallow], budget_mb=110.0, use_mipmaps=True) == ["deep: textures 512 → 256 px"]
    assert deep.slab_count == 32


def test_merge_slab_pairs_keeps_contents_and_the_finer_texture():
    t = _stack("t", 5, 64)
    t.resolutions = [64, 0, 0, 0, 128]
    planning.textures.merge_slab_pairs(t)
    assert np.allclose(t.offsets, [0.0, 0.4, 0.8, 1.0])
    assert t.resolutions == [64, 0, 128] and t.empty_slabs == 1
    assert np.allclose(t.content_rects[0], [0.0, 0.2, 0.6, 0.6])     # the union of slabs 0 and 1


def test_a_wall_slab_is_read_at_its_face():
    """A wall 0.1 m thick, 4 m long and 3 m high, its planes along its face: the slab holding
    its inner face is read at that face (the 0.1 m edge strips, 1.4 m² spread evenly through
    the wall's depth, pull it by their share), the slab holding only the strips at its middle."""
    wall = box_mesh("wall", [-0.05, -2.0, -1.5], [0.05, 2.0, 1.5])
    bv = planning.bounding_volume(wall)
    offsets = np.array([-0.05, -0.007, 0.036, 0.05])
    c = planning.slab_contents(wall, bv, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]),
                               np.array([0, 0, 1.0]), offsets, at_faces=True)
    strips = 1.4 * 0.043 / 0.1                  # the strips' area inside slab 0
    assert np.isclose(c.depths[0], (12.0 * -0.05 + strips * -0.0285) / (12.0 + strips))
    assert np.isclose(c.depths[1], 0.5 * (-0.007 + 0.036))
    assert np.isclose(c.areas[1], 1.4 * 0.043 / 0.1)
    assert c.depths[2] > 0.049 and np.isclose(c.areas.sum(), 25.4)   # the box's whole area
    # not along a flat target's face (a box's): every slab read at its middle
    c = planning.slab_contents(wall, bv, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]),
                               np.array([0, 0, 1.0]), offsets)
    assert np.allclose(c.depths, 0.5 * (offsets[:-1] + offsets[1:]))


def test_merged_slabs_are_read_at_their_contents_mean_depth():
    t = _stack("t", 2, 64)
    t.content_depths, t.content_areas = np.array([0.1, 0.9]), np.array([3.0, 1.0])
    planning.textures.merge_slab_pairs(t)
    assert np.allclose(t.content_depths, [0.3]) and np.allclose(t.content_areas, [4.0])


def test_a_budget_that_cannot_be_met_stops():
    t = _stack("t", 4, 8)
    planning.fit_texture_budget([t], budget_mb=1e-9, use_mipmaps=True)
    assert t.slab_count == planning.textures.MIN_BUDGET_PLANES and max(t.resolutions) == 8


def test_read_reach_covers_a_slab_read_away_from_its_content():
    """How far outside B a lookup can read: the rest of the thickest slab past its read depth
    (its middle, or a flat face's depth), plus two texels; drawn from an eye, farther by the
    eye's slant to the square's corners; a mip-mapped lookup the whole square."""
    t = planning.TargetPlan("t", skipped=False, resolutions=[64, 128, 0],
                            offsets=np.array([-1.0, -0.2, 0.6, 1.0]))
    t.center, t.radius = np.zeros(3), 1.0
    t.direction, t.axis_u, t.axis_v = np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    # slabs 0.8 thick read at their middles; the third is empty (no texture)
    assert planning.read_reach(t, False) == pytest.approx(0.4 + 4.0 / 64)
    t.content_depths = np.array([-0.9, 0.5, 0.8])          # a face near each slab's near plane
    assert planning.read_reach(t, False) == pytest.approx(max(0.7 + 4.0 / 64, 0.6 + 4.0 / 128))
    t.eye = np.array([0.0, 0.0, -5.0])                      # corners at (±1, ±1) seen from 5 away
    cos = (5.0 - 0.9) / math.sqrt(2.0 + (5.0 - 0.9) ** 2)
    assert planning.read_reach(t, False) == pytest.approx(0.7 / cos + 4.0 / 64)
    assert planning.read_reach(t, True) == 2.0
