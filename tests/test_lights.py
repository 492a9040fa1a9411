"""Which meshes a sun's shadow map must hold (core/lights.py), and the shadow views' matrices
(gpu_passes/shadows.py) against their definitions."""
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core import lights  # noqa: E402

TO_SUN = np.array([-0.6, -0.3, 0.74]) / np.linalg.norm([-0.6, -0.3, 0.74])


def _quad(z=0.0, size=10.0, tilt=0.0):
    """A floor of two triangles at height z (tilted about x by `tilt` radians)."""
    h = size / 2
    p = np.array([(-h, -h, 0), (h, -h, 0), (h, h, 0), (-h, -h, 0), (h, h, 0), (-h, h, 0)], float)
    c, s = math.cos(tilt), math.sin(tilt)
    p = p @ np.array([[1, 0, 0], [0, c, s], [0, -s, c]])
    return p + (0, 0, z)


def _box(lo, hi):
    return np.array(lo, float), np.array(hi, float)


def _bounds(p):
    return p.min(axis=0), p.max(axis=0)


def test_plane_of_finds_planes_and_only_planes():
    point, n = lights.plane_of(_quad(z=2.0, tilt=0.3))
    assert abs(abs(n @ np.array([0, -math.sin(0.3), math.cos(0.3)])) - 1) < 1e-9
    assert abs((np.array([0, 0, 2.0]) - point) @ n) < 1e-9
    bent = _quad()
    bent[2, 2] = 0.01                     # one corner 1 mm off a 10 m plane: not a plane
    assert lights.plane_of(bent) is None
    assert lights.plane_of(bent[:2]) is None


def test_a_floor_under_everything_casts_nothing():
    """A floor with the whole scene on its sunlit side is left out; a box is kept."""
    floor = _quad()
    boxes = [_bounds(floor), _box((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0))]
    planes = [lights.plane_of(floor), None]
    assert lights.sun_casters(TO_SUN, boxes, planes) == [1]
    # the sun below the floor: the floor shades the box
    assert lights.sun_casters(-TO_SUN, boxes, planes) == [0, 1]


def test_a_plane_with_something_behind_it_casts():
    """A shelf above a box shades it: kept; a wall whose far side holds nothing is not."""
    shelf = _quad(z=2.0, size=2.0)
    wall = _quad(size=4.0, tilt=math.pi / 2) + (0, 3.0, 2.0)       # the plane y = 3
    boxes = [_bounds(shelf), _bounds(wall), _box((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0))]
    planes = [lights.plane_of(shelf), lights.plane_of(wall), None]
    assert lights.sun_casters(TO_SUN, boxes, planes) == [0, 2]
    # a box behind the wall (seen from the sun, which lies towards -y): the wall is kept
    boxes.append(_box((0.0, 3.5, 0.0), (1.0, 4.5, 1.0)))
    planes.append(None)
    assert lights.sun_casters(TO_SUN, boxes, planes) == [0, 1, 2, 3]


def test_a_point_light_over_a_floor_needs_no_floor_in_its_map():
    """From a point light, a plane casts only onto what lies on its far side: a floor under
    everything, with the light above it, is left out of the light's map; with the light
    below it, or a box below it, it is kept; a light in the floor's own plane keeps it."""
    floor = _quad()
    boxes = [_bounds(floor), _box((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0))]
    planes = [lights.plane_of(floor), None]
    above, below = np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, -3.0])
    assert lights.light_casters(above, boxes, planes, directional=False) == [1]
    assert lights.light_casters(below, boxes, planes, directional=False) == [0, 1]
    assert lights.light_casters(np.array([1.0, 2.0, 0.0]), boxes, planes, directional=False) == [0, 1]
    boxes.append(_box((2.0, 2.0, -2.0), (3.0, 3.0, -1.0)))
    planes.append(None)
    assert lights.light_casters(above, boxes, planes, directional=False) == [0, 1, 2]
    # a sun's test is the same with its direction: sun_casters is light_casters(directional)
    assert lights.light_casters(TO_SUN, boxes[:2], planes[:2], directional=True) == [1]


def test_sun_map_holds_the_casters_only(addon):
    """The sun's view fitted to its casters: the box's corners project inside the map, its
    texel is the box's extent over the tile (not the 10 m floor's), and a floor that is
    a caster (the sun below it) widens the map again."""
    from glossy_planes.gpu_passes import shadows, shaders
    floor = _quad()
    boxes = [_bounds(floor), _box((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0))]
    planes = [lights.plane_of(floor), None]
    m, texel = shadows.sun_matrix(TO_SUN, shadows.sun_corners(TO_SUN, boxes, planes))
    corners = lights.box_corners(*boxes[1])
    c = np.c_[corners, np.ones(8)] @ m.T
    assert np.all(np.abs(c[:, :3] / c[:, 3:]) <= 1.0 + 1e-9)
    assert texel < 2.0 / shaders.SHADOW_MAP_SIZE
    _, wide = shadows.sun_matrix(-TO_SUN, shadows.sun_corners(-TO_SUN, boxes, planes))
    assert wide > 5 * texel


@pytest.mark.parametrize("half_angle", [0.2, 0.6, 1.2])
def test_spot_view_holds_its_cone(addon, half_angle):
    """Points on the spot's cone, at any distance up to the scene's reach, project inside
    the view, within a texel of its border at the widest; its texel at unit distance is
    the cone's width over the tile."""
    from glossy_planes.gpu_passes import shadows, shaders
    pos, axis = np.array([1.0, -2.0, 3.0]), np.array([0.3, 0.5, -0.8]) / np.linalg.norm([0.3, 0.5, -0.8])
    lo, hi = np.array([-5.0, -5.0, 0.0]), np.array([5.0, 5.0, 2.0])
    m, texel = shadows.spot_matrix(pos, axis, half_angle, lo, hi)
    u = np.cross(axis, [0, 0, 1.0])
    u /= np.linalg.norm(u)
    w = np.cross(axis, u)
    widest = 0.0
    for phi in np.linspace(0, 2 * math.pi, 24, endpoint=False):
        d = math.cos(half_angle) * axis + math.sin(half_angle) * (math.cos(phi) * u + math.sin(phi) * w)
        for dist in (0.1, 1.0, 5.0):
            c = m @ np.r_[pos + dist * d, 1.0]
            ndc = c[:3] / c[3]
            assert np.all(np.abs(ndc) <= 1.0), (phi, dist, ndc)
            widest = max(widest, float(np.max(np.abs(ndc[:2]))))
    assert widest > 1.0 - 4.0 / shaders.SHADOW_MAP_SIZE
    assert texel == pytest.approx(2 * math.tan(half_angle) / shaders.SHADOW_MAP_SIZE, rel=0.01)


def test_area_samples_split_the_light_into_equal_strata():
    """An area light's GPU samples: AREA_SAMPLES_PER_SIDE² lights whose colours sum to its
    own, at the centres of equal strata of its rectangle (mean = its centre, inside it), or
    of its ellipse (inside it); a point light is itself."""
    k = lights.AREA_SAMPLES_PER_SIDE
    pos, u, v = np.array([1.0, 2.0, 3.0]), np.array([0.5, 0.0, 0.0]), np.array([0.0, 0.25, 0.0])
    rect = lights.area_light("Panel", (1.0, 0.5, 0.25), 100.0, pos, (0, 0, -1), u, v)
    assert rect.color == pytest.approx(np.array([1.0, 0.5, 0.25]) * 100.0 / math.pi ** 2)
    samples = lights.light_samples(rect)
    assert len(samples) == k * k == rect.slots
    assert sum(s.color for s in samples) == pytest.approx(rect.color)
    offsets = np.array([s.position for s in samples]) - pos
    assert offsets.mean(axis=0) == pytest.approx(np.zeros(3), abs=1e-12)
    assert np.all(np.abs(offsets[:, 0]) < 0.5) and np.all(np.abs(offsets[:, 1]) < 0.25)
    assert len({tuple(o) for o in offsets.round(9)}) == k * k
    disk = lights.area_light("Disk", (1, 1, 1), 10.0, pos, (0, 0, -1), u, v, disk=True)
    d = np.array([s.position for s in lights.light_samples(disk)]) - pos
    assert np.all((d[:, 0] / 0.5) ** 2 + (d[:, 1] / 0.25) ** 2 < 1.0)
    point = lights.point_light("Bulb", (1, 1, 1), 10.0, pos)
    assert lights.light_samples(point) == (point,) and point.slots == 1


def test_lights_fit_the_shaders_slots():
    """An area light takes AREA_SAMPLES_PER_SIDE² of the MAX_LIGHTS slots; lights that do not
    fit are left out in order, and a later smaller one that still fits is taken."""
    k2 = lights.AREA_SAMPLES_PER_SIDE ** 2
    assert 2 * k2 > lights.MAX_LIGHTS - 1 > k2          # the case below needs room for this
    def area(name):
        return lights.area_light(name, (1, 1, 1), 1.0, (0, 0, 1), (0, 0, -1), (1, 0, 0), (0, 1, 0))
    bulb1, bulb2 = (lights.point_light(n, (1, 1, 1), 1.0, (0, 0, 0)) for n in ("Bulb1", "Bulb2"))
    fit = lights.fitting([area("A0"), bulb1, area("A1"), area("A2"), bulb2])
    assert [l.name for l in fit] == ["A0", "Bulb1", "Bulb2"]
    assert len(lights.gpu_lights([area("A0"), bulb1, area("A1"), bulb2])) == k2 + 2


def _sky(height=48, width=96, azimuth_term=0.0):
    """Radiance 1 (+ azimuth_term · cos of the azimuth) above the horizon, 0 below, row 0 =
    bottom (core/envmap.py)."""
    from core.envmap import envmap_direction
    u, v = np.meshgrid((np.arange(width) + 0.5) / width, (np.arange(height) + 0.5) / height)
    d = envmap_direction(u, v)
    sky = (1.0 + azimuth_term * d[..., 0] / np.maximum(np.hypot(d[..., 0], d[..., 1]), 1e-12))
    return np.repeat(np.where(d[..., 2] > 0, sky, 0.0)[..., None], 3, axis=2)


def test_ambient_of_a_hemisphere_sky_is_its_closed_form():
    """A Lambertian surface under a sky of radiance 1 above the horizon: A(n) = (1 + n_z) / 2
    (the share of its cosine lobe above the horizon), up 1, sideways 1/2, down 0."""
    normals = np.array([[0, 0, 1.0], [1, 0, 0], [0, -1, 0], [0, 0, -1], [0.6, 0, 0.8], [0, 0.6, -0.8]])
    got = lights.ambient_of_directions(_sky(), normals)[:, 0]
    assert got == pytest.approx((1.0 + normals[:, 2]) / 2.0, abs=0.01)


def test_ambient_table_has_its_poles_as_rows():
    """The table the shaders interpolate: its first and last rows are the poles (one value
    whatever the column, as a normal at a pole has no azimuth), the rows between hold A(n)
    at their directions."""
    from core.envmap import envmap_direction
    env = _sky(azimuth_term=0.5)
    table = lights.envmap_ambient_map(env)
    rows, cols = lights.AMBIENT_MAP_SHAPE
    assert table.shape == (rows, cols, 3)
    up, down = lights.ambient_of_directions(env, np.array([[0, 0, 1.0], [0, 0, -1.0]]))
    assert np.allclose(table[-1], up, atol=1e-9) and np.allclose(table[0], down, atol=1e-9)
    i, j = rows // 3, cols // 5
    n = envmap_direction((j + 0.5) / cols, i / (rows - 1))
    assert table[i, j] == pytest.approx(lights.ambient_of_directions(env, n[None])[0])
    # the sky is brighter towards +X (u = 0.5): so is the table's horizon row
    mid = table[rows // 2, :, 0]
    assert mid[cols // 2] > mid[0] + 0.1


def test_soft_lights_sample_their_size():
    """A sun with an angle: AREA_SAMPLES_PER_SIDE² directions within its angular radius
    (tangents up to its size), their mean its direction, their colours its own. A point
    light with a radius: points of a disk of that radius facing the scene's centre; a
    spot's disk faces along its axis, each sample carrying its offset from the centre (its
    cone is the spot's). Each sample blurs its shadow by its stratum, a share of the size."""
    from dataclasses import replace
    k2 = lights.AREA_SAMPLES_PER_SIDE ** 2
    sun = replace(lights.sun_light("Sun", (1, 1, 1), 3.0, (0.3, -0.2, 1.0)), size=math.tan(0.15))
    samples = lights.light_samples(sun)
    assert len(samples) == k2 == sun.slots and sum(s.color for s in samples) == pytest.approx(sun.color)
    dirs = np.array([s.direction for s in samples])
    cos = dirs @ sun.direction
    assert np.all(cos >= math.cos(0.15) - 1e-12) and np.all(cos < 1.0 - 1e-6)
    assert np.mean(dirs, axis=0) / np.linalg.norm(np.mean(dirs, axis=0)) == pytest.approx(sun.direction)
    assert all(s.size == 0.0 and s.stratum == pytest.approx(sun.size / lights.AREA_SAMPLES_PER_SIDE)
               for s in samples)
    bulb = replace(lights.point_light("Bulb", (1, 1, 1), 50.0, (0, 0, 3)), size=0.4)
    focus = np.array([2.0, 0.0, 0.0])
    off = np.array([s.position for s in lights.light_samples(bulb, focus)]) - bulb.position
    axis = (focus - bulb.position) / np.linalg.norm(focus - bulb.position)
    assert np.allclose(off @ axis, 0.0) and np.all(np.linalg.norm(off, axis=1) <= 0.4)
    assert off.mean(axis=0) == pytest.approx(np.zeros(3), abs=1e-12)
    spot = replace(lights.point_light("Spot", (1, 1, 1), 50.0, (0, 0, 3), (0, 0.6, -0.8), 0.8), size=0.4)
    for s in lights.light_samples(spot, focus):
        t, b = lights._frame(spot.direction)
        # (the samples take the frame of the float32 axis the shaders rebuild it from)
        assert s.position - s.offset[0] * t - s.offset[1] * b == pytest.approx(spot.position, abs=1e-6)
        assert abs((s.position - spot.position) @ spot.direction) < 1e-6


def test_soft_lights_give_way_to_lights_and_tiny_sizes_are_hard():
    """Every light gets a slot before a soft one gets its samples: three soft point lights
    are all taken, the first soft and the others hard; a size under SOFT_MIN_TAN seen from
    the scene's centre (a sun's default 0.526° Angle) is dropped."""
    from dataclasses import replace
    bulbs = [replace(lights.point_light(f"B{i}", (1, 1, 1), 10.0, (i, 0, 3)), size=0.3) for i in range(3)]
    fit = lights.fitting(bulbs)
    assert [l.name for l in fit] == ["B0", "B1", "B2"]
    assert [l.soft for l in fit] == [True, False, False]
    assert sum(l.slots for l in fit) <= lights.MAX_LIGHTS
    sun = replace(lights.sun_light("Sun", (1, 1, 1), 3.0, (0, 0, 1)), size=math.tan(math.radians(0.526) / 2))
    near = replace(bulbs[0], size=0.3)
    kept = lights.visible_sizes([sun, near, replace(near, name="Far", position=np.array([0, 0, 100.0]))],
                                np.zeros(3))
    assert [l.size for l in kept] == [0.0, 0.3, 0.0]


def test_ambient_of_tiny_maps_spreads_each_texel_over_its_band():
    """A map of one texel, or of 2 × 4, is a constant world: A(n) is its radiance for every
    normal (each texel spread over its band of latitude, not put at its centre)."""
    for shape in ((1, 1, 3), (2, 4, 3)):
        got = lights.ambient_of_directions(np.full(shape, 0.7), np.array([[0, 0, 1.0], [1, 0, 0], [0, 0, -1.0]]))
        assert got == pytest.approx(np.full((3, 3), 0.7), abs=0.002)


def test_a_soft_spots_samples_see_the_centres_whole_cone(addon):
    """A soft spot's samples light what the spot's cone from its centre reaches: each
    sample's shadow view must hold every point of that cone down to the nearest caster,
    although the sample stands off the axis (else those points would read as unshadowed)."""
    from dataclasses import replace
    from glossy_planes.gpu_passes import shadows
    spot = replace(lights.point_light("Spot", (1, 1, 1), 100.0, (0, 0, 3), (0, 0, -1), 1.2), size=0.5)
    lo, hi = np.array([-6.0, -6.0, 0.0]), np.array([6.0, 6.0, 1.5])
    half = math.acos(spot.spot_cos)
    for s in lights.light_samples(spot, np.zeros(3)):
        mats, _ = shadows._light_views(s, s.position, [(lo, hi)], [None], lo, hi)
        for phi in np.linspace(0, 2 * math.pi, 12, endpoint=False):
            for depth in (1.5, 3.0):           # the box's top, the floor
                d = np.array([math.sin(half) * math.cos(phi), math.sin(half) * math.sin(phi), -math.cos(half)])
                p = spot.position + d * depth / math.cos(half) * 0.999
                inside = False
                for m in mats:
                    c = m @ np.append(p, 1.0)
                    inside |= bool(c[3] > 0 and np.all(np.abs(c[:2] / c[3]) <= 1.0))
                assert inside, (s.name, phi, depth)


def test_shadow_tiles_are_packed_without_overlap(addon):
    """block_rows packs the shadowed lights' tiles row by row in ceil(√tiles) columns, each
    light's consecutive from its first (LIGHTS POSITION.w), an unshadowed light none; the
    atlas holds exactly those tiles, and the tile size sets every texel size."""
    from glossy_planes.core.scene_arrays import CameraArrays, SceneArrays, WorldArrays
    from glossy_planes.gpu_passes import layout, shaders, shadows
    sun = lights.sun_light("Sun", (1, 1, 1), 3.0, TO_SUN)
    bulb = lights.point_light("Bulb", (1, 1, 1), 100.0, (0.0, 0.0, 3.0))
    spot = lights.point_light("Spot", (1, 1, 1), 100.0, (1.0, 0.0, 3.0), spot_size=0.8)
    dark = replace_light(lights.point_light("NoShadow", (1, 1, 1), 100.0, (0.0, 1.0, 3.0)), shadow=False)
    scene = SceneArrays(CameraArrays(np.zeros(3), np.eye(3), 0.8, 64, 64), WorldArrays(), [],
                        lights.Lighting((sun, bulb, dark, spot)))
    boxes = [_box((-1, -1, 0), (1, 1, 1))]
    for tile in (shaders.SHADOW_MAP_SIZE, 256):
        data, faces, columns = shadows.block_rows(scene, np.zeros(3), boxes, tile=tile)
        assert [len(f.mats) for f in faces] == [1, 6, 0, 1] and columns == 3     # 8 tiles
        assert [f.first for f in faces if f.mats] == [0, 1, 7]
        rows = data[shaders.LIGHTS_BLOCK_HEAD_FLOATS:].reshape(-1, layout.LIGHTS.width, 4)
        assert [rows[i, layout.LIGHTS.index("POSITION"), 3] for i in (0, 1, 3)] == [0, 1, 7]
        assert data[4] == tile and data[6] == columns
        texels = rows[:4, layout.LIGHTS.index("COLOR"), 3]
        if tile != shaders.SHADOW_MAP_SIZE:
            # (a spot's view is one texel wider than its cone on each side)
            assert np.allclose(texels * tile, first_texels * shaders.SHADOW_MAP_SIZE, rtol=0.01)
        first_texels = texels


def replace_light(light, **kw):
    from dataclasses import replace
    return replace(light, **kw)
