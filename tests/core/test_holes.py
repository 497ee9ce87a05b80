"""Border loops and small-hole closing (addon.core.holes): hand-built grids with holes of known
sizes, meshes that must not change, bow ties, bad input, and the real pump scan."""

import numpy as np
import pytest

from addon.core import holes
from tests import meshes

K = 16  # grid vertices per side


def grid(k=K, wave=False):
    """Flat (or gently waved) k x k vertex grid (:func:`tests.meshes.grid` on [0, k - 1]^2)::

        c --- d      cell (i, j): a = (i, j), b = (i, j + 1), c = (i + 1, j), d = (i + 1, j + 1)
        | \\   |      faces (a, b, d) and (a, d, c); rows of ``faces[i, j]`` in that order
        |   \\ |
        a --- b

    Returns positions (k*k, 3), triangles (2 (k-1)^2, 3) int32 and a (k-1, k-1, 2) array of the
    face index of each cell's two triangles.
    """
    height = (lambda x, y: 0.3 * np.sin(x) * np.cos(0.7 * y)) if wave else None
    positions, triangles = meshes.grid(k, height, lo=0.0, hi=k - 1.0)
    n_cells = (k - 1) ** 2
    faces = np.stack([np.arange(n_cells), n_cells + np.arange(n_cells)], -1)
    return positions, triangles, faces.reshape(k - 1, k - 1, 2)


def holey_grid(wave=False):
    """The grid with six separate holes, by border edges (cells as (row, column))::

         3: one triangle of cell (2, 2)           8: the 2 x 2 cells (6..7, 7..8)
         4: both triangles of cell (2, 6)        10: the L (non-convex) of cells (11, 2) and
         6: every face around vertex (7, 3)          (12, 2..4)
                                                 12: the 3 x 3 cells (10..12, 9..11)

    Returns positions, triangles and {hole size: indices of the faces removed}.
    """
    positions, triangles, faces = grid(wave=wave)
    removed = {3: [faces[2, 2, 0]], 4: list(faces[2, 6]),
               6: list(np.flatnonzero((triangles == 7 * K + 3).any(axis=1))),
               8: list(faces[6:8, 7:9].ravel()),
               12: list(faces[10:13, 9:12].ravel()),
               10: list(faces[11, 2]) + list(faces[12, 2:5].ravel())}
    drop = np.zeros(len(triangles), bool)
    drop[np.concatenate([np.asarray(f) for f in removed.values()])] = True
    return positions, triangles[~drop], removed


def directed_edges(triangles):
    t = np.asarray(triangles, np.int64)
    return np.c_[t.ravel(), t[:, [1, 2, 0]].ravel()]


def check_manifold_oriented(triangles):
    """Every edge used at most twice; every directed edge at most once, so an edge used twice
    runs both ways (consistent orientation). Returns the number of border edges."""
    tails, heads = directed_edges(triangles).T
    n = int(max(tails.max(), heads.max())) + 1
    # int64 keys: np.unique(axis=0) is ~20x slower on the pump scan
    _, counts = np.unique(np.minimum(tails, heads) * n + np.maximum(tails, heads),
                          return_counts=True)
    assert counts.max() <= 2, "an edge is used by more than two faces"
    _, directed = np.unique(tails * n + heads, return_counts=True)
    assert directed.max() == 1, "a directed edge appears twice: orientation flipped"
    return int((counts == 1).sum())


def signed_areas_xy(positions, triangles):
    a, b, c = (positions[triangles[:, i], :2] for i in range(3))
    return 0.5 * ((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])


def test_boundary_loops_of_a_grid_with_holes():
    positions, triangles, removed = holey_grid()
    loops = holes.boundary_loops(triangles, len(positions))
    assert sorted(len(loop) for loop in loops) == [3, 4, 6, 8, 10, 12, 4 * (K - 1)]
    have = {tuple(e) for e in directed_edges(triangles).tolist()}
    for loop in loops:
        assert loop.dtype == np.int64 and len(np.unique(loop)) == len(loop)
        nxt = np.roll(loop, -1)
        # hole order: the mesh runs every border edge the other way
        assert all((int(b), int(a)) in have and (int(a), int(b)) not in have
                   for a, b in zip(loop, nxt))


@pytest.mark.parametrize("wave", [False, True])
def test_close_only_holes_up_to_max_edges(wave):
    positions, triangles, removed = holey_grid(wave)
    before = triangles.copy()
    out, n_closed = holes.close_small_holes(positions, triangles, 8)
    np.testing.assert_array_equal(triangles, before)           # input untouched
    assert out.dtype == np.int32 and out.shape[1] == 3
    np.testing.assert_array_equal(out[:len(triangles)], triangles)  # old faces first, in order
    assert n_closed == 4                                        # 3, 4, 6 and 8 edges
    added = out[len(triangles):]
    assert len(added) == (3 - 2) + (4 - 2) + (6 - 2) + (8 - 2)  # no new vertices
    assert added.max() < len(positions)
    assert check_manifold_oriented(out) == 10 + 12 + 4 * (K - 1)
    left = sorted(len(loop) for loop in holes.boundary_loops(out, len(positions)))
    assert left == [10, 12, 4 * (K - 1)]
    # the fill covers each hole exactly once, facing up like the grid (no overlap, no fold)
    area = signed_areas_xy(positions, added)
    assert (area > 0).all()
    assert area.sum() == pytest.approx(0.5 + 1 + 3 + 4)


def test_non_convex_hole_and_max_edges_limits():
    positions, triangles, _ = holey_grid()
    out, n_closed = holes.close_small_holes(positions, triangles, 12)
    assert n_closed == 6
    assert check_manifold_oriented(out) == 4 * (K - 1)
    area = signed_areas_xy(positions, out[len(triangles):])
    assert (area > 0).all()
    assert area.sum() == pytest.approx(0.5 + 1 + 3 + 4 + 4 + 9)  # the L has 4 cells

    out3, n3 = holes.close_small_holes(positions, triangles, 3)
    assert n3 == 1 and len(out3) == len(triangles) + 1
    for small in (2, 0, -5):
        same, n0 = holes.close_small_holes(positions, triangles, small)
        assert n0 == 0
        np.testing.assert_array_equal(same, triangles)


def test_lone_triangle_and_lone_strip_are_left_alone():
    """Their outline is a loop too, but filling it would make a flat double-sided pillow."""
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.2]], float)
    triangles = np.array([[0, 1, 2]])
    assert [list(loop) for loop in holes.boundary_loops(triangles, 4)] == [[2, 1, 0]]
    for tris in (triangles, np.array([[0, 1, 2], [1, 3, 2]])):
        out, n_closed = holes.close_small_holes(positions, tris, 8)
        assert n_closed == 0
        np.testing.assert_array_equal(out, tris)
    # the same triangle as a hole in a larger mesh is closed
    positions, triangles, faces = grid()
    out, n_closed = holes.close_small_holes(positions, np.delete(triangles, faces[3, 3, 1], 0), 8)
    assert n_closed == 1
    assert sorted(out[-1]) == sorted(triangles[faces[3, 3, 1]])


def test_lone_triangle_hanging_inside_a_fan_is_left_alone():
    # a lone triangle at an inner vertex of a grid: the grid's faces at that vertex reach off its
    # outline, yet filling it would only repeat the triangle reversed (a zippered bunny had two)
    positions, triangles, _ = grid()
    v = 5 * K + 5
    positions = np.concatenate([positions, [[5.0, 5.5, 1.0], [5.5, 5.0, 1.0]]])
    triangles = np.concatenate([triangles, [[v, len(positions) - 2, len(positions) - 1]]]).astype(np.int32)
    out, n_closed = holes.close_small_holes(positions, triangles, 24)
    assert n_closed == 0
    assert np.array_equal(out, triangles)


def test_closed_mesh_unchanged():
    positions, triangles = meshes.torus(24, 12, 1.0, 0.3)
    assert holes.boundary_loops(triangles, len(positions)) == []
    out, n_closed = holes.close_small_holes(positions, triangles, 64)
    assert n_closed == 0 and out is not triangles
    np.testing.assert_array_equal(out, triangles)


def test_new_edge_already_in_the_mesh_is_not_cut():
    """A tetrahedron a b c d missing faces (a, b, c) and (a, c, d) leaves the hole a-b-c-d, and
    edge b-d is still there (faces b d e and b c d; face a d b is split at e so the rest is no
    lone strip). The tips a and c are the sharp ones, so the best-shaped ear (at a) would use
    b-d a third time: the hole must be cut along a-c instead::

                 b
          a   e  |   c        seen from above: b-d is the ridge of the remaining faces
                 d
    """
    positions = np.array([[-3, 0, 0], [0, 1, 0.5], [3, 0, 0], [0, -1, 0.5], [-1, 0, 0.6]],
                         float)                                   # a b c d e
    closed = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [3, 1, 4], [1, 0, 4], [1, 3, 2]])
    assert check_manifold_oriented(closed) == 0
    out, n_closed = holes.close_small_holes(positions, closed[2:], 8)
    assert n_closed == 1
    assert check_manifold_oriented(out) == 0
    assert {tuple(sorted(f)) for f in out[4:].tolist()} == {(0, 1, 2), (0, 2, 3)}


def test_bow_tie_border_vertex_is_skipped():
    positions, triangles, faces = grid()
    # two triangles that touch only at vertex (5, 5) = corner d of cell (4, 4), a of cell (5, 5)
    lost = [faces[4, 4, 0], faces[5, 5, 1], faces[10, 10, 0]]
    triangles = np.delete(triangles, lost, axis=0)
    loops = holes.boundary_loops(triangles, len(positions))
    assert sorted(len(loop) for loop in loops) == [3, 4 * (K - 1)]  # the pair through (5, 5) is out
    assert 5 * K + 5 not in np.concatenate(loops)
    out, n_closed = holes.close_small_holes(positions, triangles, 8)
    assert n_closed == 1 and len(out) == len(triangles) + 1
    assert check_manifold_oriented(out) == 4 * (K - 1) + 6


def test_repeated_vertex_faces_are_ignored():
    positions, triangles, removed = holey_grid()
    with_bad = np.vstack([triangles, [[0, 0, 1]]])
    out, n_closed = holes.close_small_holes(positions, with_bad, 8)
    assert n_closed == 4
    np.testing.assert_array_equal(out[:len(with_bad)], with_bad)


def test_empty_and_bad_input():
    positions = np.zeros((3, 3))
    out, n_closed = holes.close_small_holes(positions, np.zeros((0, 3), np.int32), 8)
    assert out.shape == (0, 3) and n_closed == 0
    assert holes.boundary_loops(np.zeros((0, 3), np.int32), 0) == []
    with pytest.raises(ValueError, match="out of range"):
        holes.close_small_holes(positions, [[0, 1, 3]], 8)
    with pytest.raises(ValueError, match="out of range"):
        holes.close_small_holes(positions, [[0, 1, -1]], 8)
    with pytest.raises(ValueError, match=r"\(m, 3\)"):
        holes.close_small_holes(positions, [[0, 1]], 8)
    with pytest.raises(ValueError, match="integers"):
        holes.close_small_holes(positions, [[0.0, 1.0, 2.0]], 8)
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        holes.close_small_holes(np.zeros((3, 2)), [[0, 1, 2]], 8)
    with pytest.raises(ValueError, match="NaN"):
        holes.close_small_holes(np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]]), [[0, 1, 2]], 8)
    with pytest.raises(ValueError, match="out of range"):
        holes.boundary_loops([[0, 1, 5]], 3)


def test_pump_scan(shared_data):
    from addon.core import scanmesh
    from addon.formats import read

    scans = read(shared_data / "e57-pump" / "pumpAVisualReferenceImage.e57")
    positions, triangles = scanmesh.mesh_scan_set(scans)[:2]
    n = len(positions)
    border_before = check_manifold_oriented(triangles)
    loops = holes.boundary_loops(triangles, n)
    sizes = np.array([len(loop) for loop in loops])
    out, n_closed = holes.close_small_holes(positions, triangles, 8)
    small = (sizes >= 3) & (sizes <= 8)
    assert n_closed > 150
    left = holes.boundary_loops(out, n)
    # the small loops left open are nearly all outlines of lone fragments (strips of one or a
    # few faces): no holes, they would become pillows
    fragments = [bool(np.isin(triangles[np.isin(triangles, loop).any(axis=1)], loop).all())
                 for loop in left if len(loop) <= 8]
    assert len(fragments) == small.sum() - n_closed
    assert len(fragments) - sum(fragments) <= 0.05 * small.sum()
    np.testing.assert_array_equal(out[:len(triangles)], triangles)
    assert len(left) == len(loops) - n_closed
    assert sorted(map(len, left))[-1] == sizes.max()
    # the mesh stays manifold and oriented; its border shrinks by the closed loops' edges
    closed_edges = sum(sizes) - sum(map(len, left))
    assert check_manifold_oriented(out) == border_before - closed_edges
    added = out[len(triangles):]
    assert len(added) == closed_edges - 2 * n_closed
    assert (meshes.triangle_areas(positions, added) > 0).all()


_HUGE_LIMIT_SCRIPT = r"""
import sys
sys.path.insert(0, "tests/core")
import numpy as np
from test_holes import holey_grid
from addon.core import holes
positions, triangles, _ = holey_grid()
ref, n_ref = holes.close_small_holes(positions, triangles, 4 * 15)
for limit in (10**6, 10**8, 10**18):
    out, n = holes.close_small_holes(positions, triangles, limit)
    assert n == n_ref and np.array_equal(out, ref), limit
print("ok")
"""


def test_huge_limit_is_capped_at_the_longest_border():
    # The clipping loop ran once per length up to the limit: 10**8 took minutes on this grid
    # (and hung the Simplify operator). A subprocess bounds the wait instead of a stuck run.
    import pathlib
    import subprocess
    import sys
    root = pathlib.Path(__file__).parents[2]
    proc = subprocess.run([sys.executable, "-c", _HUGE_LIMIT_SCRIPT], cwd=root, timeout=120,
                          capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-2000:]
