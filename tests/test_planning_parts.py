"""Cutting one target mesh into compact parts (core/planning/parts.py). Plain numpy."""
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from core import planning  # noqa: E402
from core.planning import parts  # noqa: E402
from core.scene_arrays import MeshArrays  # noqa: E402
from planning_cases import box_mesh  # noqa: E402


def from_eye(eye):
    """parts.Distance of a perspective eye at `eye`."""
    return lambda centres: np.linalg.norm(centres - np.asarray(eye, float), axis=1)


def joined(*meshes, name="Joined"):
    pos = np.concatenate([m.positions for m in meshes])
    cols = np.concatenate([np.full_like(m.positions, i, np.float32) for i, m in enumerate(meshes)])
    return MeshArrays(name, "TARGET", pos, np.zeros_like(pos, np.float32), cols)


def test_connected_components_of_corner_ids():
    # triangles 0-1 share corner 2, triangle 2 is alone, 3-4 share corners 7 and 8
    ids = np.array([[0, 1, 2], [2, 3, 4], [5, 6, 9], [7, 8, 10], [8, 7, 11]])
    labels = parts.connected_components(ids)
    assert labels[0] == labels[1] != labels[2] and labels[3] == labels[4] != labels[0]
    assert len(set(labels)) == 3


@pytest.mark.parametrize("n, k, high", [(0, 3, 5), (1, 2, 5), (500, 3, 4), (2000, 2, 1 << 40)])
def test_row_ids_and_unique_rows_number_rows_as_numpy_unique_does(n, k, high):
    rows = np.random.default_rng(n).integers(-high, high, (n, k))
    want_rows, want_ids = np.unique(rows, axis=0, return_inverse=True)
    assert np.array_equal(parts.row_ids(rows), want_ids.ravel())
    assert np.array_equal(parts.unique_rows(rows), want_rows)


def test_welding_joins_corners_of_a_corner_split_cube():
    cube = box_mesh("c", [0, 0, 0], [1, 1, 1])
    ids = parts.welded_ids(cube.positions)
    assert len(np.unique(ids)) == 8
    assert parts.connected_components(ids.reshape(-1, 3)).max() == 0


def test_split_large_triangles_keeps_area_and_interpolates():
    tri = np.array([[[0.0, 0, 0], [4, 0, 0], [0, 4, 0]]])
    col = np.array([[[1.0, 0, 0], [0, 1, 0], [0, 0, 1]]])
    out_t, out_c = parts.split_large_triangles([tri, col], max_edge=1.5)
    area = 0.5 * np.linalg.norm(np.cross(out_t[:, 1] - out_t[:, 0], out_t[:, 2] - out_t[:, 0]), axis=1)
    assert area.sum() == pytest.approx(8.0)
    assert len(out_t) == 4 ** 2 and np.max(np.linalg.norm(out_t - np.roll(out_t, 1, 1), axis=2)) <= 1.5 * 2 ** 0.5
    # colours are barycentric in position: c = (1 - x/4 - y/4, x/4, y/4)
    x, y = out_t[..., 0] / 4, out_t[..., 1] / 4
    assert np.allclose(out_c, np.stack([1 - x - y, x, y], -1))


def test_compact_mesh_is_planned_whole():
    eye = from_eye([0.0, -8.0, 1.0])
    near = joined(box_mesh("a", [0, 0, 0], [0.3, 0.3, 0.3]), box_mesh("b", [0.5, 0, 0], [0.8, 0.3, 0.3]))
    assert parts.split_parts([near], eye, 8) == {}


def test_far_apart_islands_become_parts_with_their_own_triangles():
    """Six columns 12 m wide as one mesh (an Array modifier): six parts, one per column,
    each holding exactly that column's triangles and colours."""
    eye = from_eye([0.0, -6.0, 1.5])
    cols = [box_mesh(f"c{i}", [-6 + 2.2 * i, 0, 0], [-5.6 + 2.2 * i, 0.4, 3]) for i in range(6)]
    out = parts.split_parts([joined(*cols, name="Colonnade")], eye, 8)["Colonnade"]
    assert [p.name for p in out] == [f"Colonnade/part {k}" for k in range(1, 7)]
    for p in out:
        i = int(p.colors[0, 0])
        assert np.all(p.colors == i)
        assert np.allclose(np.sort(p.positions, axis=0), np.sort(cols[i].positions, axis=0))


def test_a_large_island_is_bisected_while_stacks_are_spare():
    """A 20 m wall of two triangles, 3 m from the eye: cut in two halves per spare stack, the
    parts cover the wall exactly (area kept) and none is larger than the wall's half."""
    eye = from_eye([0.0, -3.0, 1.0])
    wall = MeshArrays("Wall", "TARGET", np.array([[-10, 0, 0], [10, 0, 0], [10, 0, 3],
                                                  [-10, 0, 0], [10, 0, 3], [-10, 0, 3]], float),
                      np.tile(np.float32([0, -1, 0]), (6, 1)), np.ones((6, 3), np.float32))
    out = parts.split_parts([wall], eye, 4)["Wall"]
    assert len(out) == 4
    area = sum(0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum()
               for t in (p.triangles() for p in out))
    assert area == pytest.approx(60.0)
    assert all(np.ptp(p.positions[:, 0]) <= 10.0 + 1e-9 for p in out)
    assert all(np.allclose(p.normals, [0, -1, 0]) for p in out)
    # no spare stack: the wall stays whole
    assert parts.split_parts([wall, box_mesh("x", [0, 1, 0], [1, 2, 1])], eye, 2) == {}


def test_plan_scene_plans_the_parts_and_draws_them_in_place():
    from planning_cases import floor_mesh, look_at
    from core.scene_arrays import SceneArrays, WorldArrays
    cam = look_at([0, -6, 2], [0, 0, 0.5], 128, 128)
    cols = [box_mesh(f"c{i}", [-6 + 2.2 * i, 1, 0], [-5.6 + 2.2 * i, 1.4, 3]) for i in range(6)]
    scene = SceneArrays(cam, WorldArrays(), [floor_mesh(16.0), joined(*cols, name="Colonnade")])
    plan = planning.plan_scene(scene, planning.Settings())
    assert len(plan.parts["Colonnade"]) == 6
    planned = {m for t in plan.targets for m in t.members}
    assert planned == {f"Colonnade/part {k}" for k in range(1, 7)}
    drawn = planning.drawn_scene(scene, plan)
    assert [m.name for m in drawn.meshes][1:] == sorted(planned, key=lambda n: int(n.split()[-1]))
    assert scene.meshes[1].name == "Colonnade"          # the scene's own arrays untouched


def test_neighbours_are_the_touching_parts_of_the_same_mesh():
    """A 20 m wall in four parts side by side: each part's neighbours are the parts beside it
    (drawn at its border) and no others; the six columns of a colonnade, 1.8 m apart, have
    none."""
    eye = from_eye([0.0, -3.0, 1.0])
    wall = MeshArrays("Wall", "TARGET", np.array([[-10, 0, 0], [10, 0, 0], [10, 0, 3],
                                                  [-10, 0, 0], [10, 0, 3], [-10, 0, 3]], float),
                      np.tile(np.float32([0, -1, 0]), (6, 1)), np.ones((6, 3), np.float32))
    cut = parts.split_parts([wall], eye, 4)
    near = parts.neighbours(cut)
    order = sorted(cut["Wall"], key=lambda p: p.positions[:, 0].mean())
    for k, p in enumerate(order):
        beside = {q.name for q in order[max(k - 1, 0):k + 2] if q is not p}
        assert beside == set(near[p.name]), (p.name, near[p.name])
    cols = [box_mesh(f"c{i}", [-6 + 2.2 * i, 0, 0], [-5.6 + 2.2 * i, 0.4, 3]) for i in range(6)]
    colonnade = parts.split_parts([joined(*cols, name="Colonnade")], from_eye([0.0, -6.0, 1.5]), 8)
    assert all(v == [] for v in parts.neighbours(colonnade).values())


def _shell(walls, name="Shell"):
    """Boxes (lo, hi) joined into one mesh whose corners coincide where the boxes meet (as a
    room modelled in one piece arrives): one island."""
    return joined(*[box_mesh(f"w{i}", lo, hi) for i, (lo, hi) in enumerate(walls)], name=name)


ROOM_SHELL = (([-2.6, -1.8, 0], [-2.5, 1.8, 2.7]), ([2.5, -1.8, 0], [2.6, 1.8, 2.7]),
              ([-2.6, 1.8, 0], [2.6, 1.9, 2.7]), ([-2.6, -1.9, 0], [2.6, -1.8, 2.7]),
              ([-2.6, -1.9, 2.7], [2.6, 1.9, 2.8]))


def test_crease_labels_are_a_cubes_faces():
    cube = box_mesh("c", [0, 0, 0], [1, 2, 3])
    labels = parts.crease_labels(cube.triangles().astype(float))
    assert len(set(labels.tolist())) == 6
    for k in set(labels.tolist()):
        n = cube.triangles()[labels == k]
        assert len(n) == 2 and np.ptp(n.reshape(-1, 3), axis=0).min() == 0.0   # one flat face


def test_a_room_shell_in_one_piece_is_cut_into_its_walls():
    """Four walls and a ceiling whose corners meet (one island): each is one flat piece (its
    faces and edges together), not halves of the shell holding two walls at right angles;
    a single wall, flat already, stays whole."""
    shell = _shell(ROOM_SHELL)
    assert len(parts.islands(shell)) == 1
    pieces = parts.flat_pieces(parts.islands(shell)[0])
    assert len(pieces) == 5
    for p in pieces:
        extent = np.ptp(p.tris.reshape(-1, 3), axis=0)
        assert extent.min() <= 0.1 + 1e-9, extent            # one wall's thickness
    wall = parts.islands(_shell(ROOM_SHELL[:1]))[0]
    assert len(parts.flat_pieces(wall)) == 1
    # planned: the shell's pieces are its parts (with spare stacks, the largest is halved)
    cut = parts.split_parts([shell], from_eye([0.3, -1.0, 1.5]), 8)["Shell"]
    assert len(cut) >= 5
    assert all(np.ptp(p.positions, axis=0).min() <= 0.1 + 1e-9 for p in cut)


def test_a_faceted_mesh_is_not_cut_by_its_creases():
    """Past FLAT_MAX_PATCHES patches (a faceted model, not a room) the crease cut is left out."""
    rng = np.random.default_rng(3)
    tris = rng.normal(size=(parts.FLAT_MAX_PATCHES + 10, 3, 3))
    labels = parts.crease_labels(tris)
    assert labels.max() + 1 > parts.FLAT_MAX_PATCHES
    assert np.all(parts.flat_groups(tris, labels) == 0)


def test_a_sliver_on_a_corner_does_not_join_two_walls():
    """Two walls at right angles sharing an edge, and a zero-area triangle on that edge (an
    n-gon's collinear corners, triangulated): the walls stay two crease patches."""
    a = np.array([[[0, 0, 0], [4, 0, 0], [4, 0, 3]], [[0, 0, 0], [4, 0, 3], [0, 0, 3]]], float)
    b = np.array([[[0, 0, 0], [0, 0, 3], [0, 4, 3]], [[0, 0, 0], [0, 4, 3], [0, 4, 0]]], float)
    sliver = np.array([[[0, 0, 0], [0, 0, 1.5], [0, 0, 3]]], float)
    labels = parts.crease_labels(np.concatenate([a, b, sliver]))
    assert labels[0] == labels[1] != labels[2] == labels[3]
    assert labels[4] in (labels[0], labels[2])
