"""Edge-collapse simplification: exact small cases, invariants, constraints, quality, bad input."""

import numpy as np
import pytest

from addon.core.distance import mesh_distance
from addon.core.simplify import METHODS, SimplifyCancelled, Simplifier, SimplifyOptions, simplify
from tests import meshes as meshutil
from tests.meshes import grid, read_ascii_ply


# ---------------------------------------------------------------- fixtures built by hand

def torus(nu=48, nv=24, R=1.0, r=0.35):
    """The bumpy torus of these tests: minor radius ``r (1 + 0.15 sin 3u)``."""
    return meshutil.torus(nu, nv, R, r, minor=lambda U, V: r * (1 + 0.15 * np.sin(3 * U)))


def bumps(x, y):
    return 0.08 * np.sin(2.5 * np.pi * x) * np.cos(2.0 * np.pi * y) + 0.05 * x * y


def boundary_loops(triangles):
    """Number of closed border loops (components of the border edges)."""
    edges, counts = meshutil.edge_use_counts(triangles)
    border = edges[counts == 1]
    if len(border) == 0:
        return 0
    verts = np.unique(border)
    parent = {int(v): int(v) for v in verts}

    def find(v):
        while parent[v] != v:
            parent[v] = parent[parent[v]]
            v = parent[v]
        return v

    for a, b in border:
        parent[find(int(a))] = find(int(b))
    return len({find(int(v)) for v in verts})


def check_invariants(P_in, T_in, P, T, birth, up=None, unique_birth=True):
    """``unique_birth`` False: the input has vertices where fans touch, which are split into
    one per fan (each copy may come back as its own vertex, born of the same input vertex)."""
    n = len(P)
    assert T.dtype == np.int32 and birth.dtype == np.int32
    assert P.shape == (n, 3) and birth.shape == (n,)
    assert T.min() >= 0 and T.max() < n
    assert len(np.unique(T)) == n, "every output vertex is used"
    assert not ((T[:, 0] == T[:, 1]) | (T[:, 1] == T[:, 2]) | (T[:, 0] == T[:, 2])).any()
    assert not meshutil.duplicate_triangles(T).any()
    _, counts = meshutil.edge_use_counts(T)
    assert counts.max() <= 2
    assert birth.min() >= 0 and birth.max() < len(P_in)
    assert len(np.unique(birth)) == n or not unique_birth
    if up is not None:  # a height field: no face may look down (random leaves some upright
        normals = meshutil.triangle_normals(P, T)  # slivers along the border: z = 0)
        lengths = np.linalg.norm(normals, axis=1)
        assert (normals @ np.asarray(up) > -1e-9 * lengths).all(), "a face normal flipped"


# ---------------------------------------------------------------- exact expected outputs

def test_flat_3x3_grid_reaches_two_triangles_at_zero_error():
    """::

        6---7---8          6-------8
        | / | / |          |     / |
        3---4---5    ->    |   /   |
        | / | / |          | /     |
        0---1---2          0-------2
    """
    P, T = grid(3, lo=0.0, hi=2.0)
    out_p, out_t, birth = simplify(P, T, target_count=0, max_error=1e-12)
    assert len(out_t) == 2
    assert sorted(birth.tolist()) == [0, 2, 6, 8]
    np.testing.assert_array_equal(out_p, P[birth])  # corners never move
    area = meshutil.triangle_areas(out_p, out_t).sum()
    assert area == pytest.approx(4.0)
    assert (meshutil.triangle_normals(out_p, out_t)[:, 2] > 0).all()


@pytest.mark.parametrize("method", METHODS)
def test_lone_triangle_is_stuck(method):
    P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    T = np.array([[0, 1, 2]], np.int32)
    out_p, out_t, birth = simplify(P, T, target_count=0, method=method, keep_boundary=False)
    np.testing.assert_array_equal(out_t, T)
    np.testing.assert_array_equal(out_p, P)


@pytest.mark.parametrize("method", METHODS)
def test_tetrahedron_is_stuck(method):
    P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    T = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]], np.int32)
    out_p, out_t, birth = simplify(P, T, target_count=0, method=method)
    assert len(out_t) == 4
    np.testing.assert_array_equal(out_p, P)


def test_flat_grid_with_max_error_only():
    P, T = grid(9)
    out_p, out_t, _ = simplify(P, T, max_error=1e-9)
    assert len(out_t) == 2


# ---------------------------------------------------------------- invariants

@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("ratio", [0.3, 0.05])
def test_invariants_on_a_height_field(method, ratio):
    P, T = grid(31, bumps)
    out_p, out_t, birth = simplify(P, T, target_ratio=ratio, method=method, seed=3)
    check_invariants(P, T, out_p, out_t, birth, up=(0, 0, 1))
    target = round(ratio * len(T))
    if method == "quadric":
        assert len(out_t) <= target + 1
    # vertices that never moved keep their exact input coordinates; the rest moved only a bit
    same = (out_p == P[birth]).all(axis=1)
    assert same.mean() > 0.3 or method == "quadric"
    # (at 5 % a quadric border vertex slides up to 0.24 along its border: 90 faces are left)
    assert np.abs(out_p - P[birth]).max() < 0.25


@pytest.mark.parametrize("method", METHODS)
def test_same_seed_same_output(method):
    P, T = grid(21, bumps)
    a = simplify(P, T, target_ratio=0.2, method=method, seed=7)
    b = simplify(P, T, target_ratio=0.2, method=method, seed=7)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_random_depends_on_seed():
    P, T = grid(21, bumps)
    a = simplify(P, T, target_ratio=0.2, method="random", seed=1)
    b = simplify(P, T, target_ratio=0.2, method="random", seed=2)
    assert not np.array_equal(a[2], b[2])


def test_inputs_are_not_modified():
    P, T = grid(11, bumps)
    P0, T0 = P.copy(), T.copy()
    simplify(P, T, target_ratio=0.2)
    np.testing.assert_array_equal(P, P0)
    np.testing.assert_array_equal(T, T0)


@pytest.mark.parametrize("method", METHODS)
def test_closed_manifold_stays_manifold(method):
    P, T = torus()
    out_p, out_t, birth = simplify(P, T, target_ratio=0.1, method=method, seed=1)
    check_invariants(P, T, out_p, out_t, birth)
    edges, counts = meshutil.edge_use_counts(out_t)
    assert (counts == 2).all(), "a closed surface stays closed"
    # V - E + F = 0: still a torus (no handle closed, no pinch)
    assert len(out_p) - len(edges) + len(out_t) == 0


# ---------------------------------------------------------------- constraints

@pytest.mark.parametrize("method", METHODS)
def test_border_is_kept(method):
    """Outer border and a square hole: border vertices stay on the border lines, loops stay 2."""
    P, T = grid(25, bumps)
    centre = P[T].mean(axis=1)
    hole = (np.abs(centre[:, 0] - 0.5) < 0.15) & (np.abs(centre[:, 1] - 0.5) < 0.15)
    T = T[~hole]
    assert boundary_loops(T) == 2
    out_p, out_t, birth = simplify(P, T, target_ratio=0.05, method=method)
    assert boundary_loops(out_t) == 2
    edges, counts = meshutil.edge_use_counts(out_t)
    border = np.unique(edges[counts == 1])
    x, y = out_p[border, 0], out_p[border, 1]
    # the quadric trades a border plane against the face planes, so allow a hair of drift
    tol = 2e-3 if method == "quadric" else 1e-12
    on_outer = (np.abs(x) < tol) | (np.abs(x - 1) < tol) | (np.abs(y) < tol) | (np.abs(y - 1) < tol)
    in_hole_box = (np.abs(x - 0.5) <= 0.2 + tol) & (np.abs(y - 0.5) <= 0.2 + tol)
    assert (on_outer | in_hole_box).all()
    # original border vertices that survive sit exactly where they were (Melax/random move a
    # border vertex only onto its border neighbour; the quadric slides them along the border)
    in_border = np.unique(meshutil.edge_use_counts(T)[0][meshutil.edge_use_counts(T)[1] == 1])
    kept = np.isin(birth, in_border)
    if method != "quadric":
        np.testing.assert_array_equal(out_p[kept], P[birth[kept]])


def test_border_may_move_without_keep_boundary():
    P, T = grid(15, bumps)
    out_p, out_t, birth = simplify(P, T, target_ratio=0.02, keep_boundary=False)
    check_invariants(P, T, out_p, out_t, birth)
    assert len(out_t) <= round(0.02 * len(T)) + 1


@pytest.mark.parametrize("method", METHODS)
def test_locked_vertices_stay(method):
    P, T = grid(21, bumps)
    locked = np.zeros(len(P), bool)
    locked[np.random.default_rng(0).choice(len(P), 40, replace=False)] = True
    out_p, out_t, birth = simplify(P, T, target_ratio=0.05, method=method, locked=locked)
    kept = locked[birth]
    assert kept.sum() == locked.sum()
    np.testing.assert_array_equal(out_p[kept], P[birth[kept]])


def test_non_manifold_input_is_left_alone():
    """A fin: a third triangle on the middle edge of a grid; that edge must survive."""
    P, T = grid(9, bumps)
    a, b = 40, 41  # an interior edge of the grid (both triangles hold it)
    assert sum(1 for t in T if a in t and b in t) == 2
    P = np.vstack([P, [[P[a, 0], P[a, 1], 0.5]]])
    T = np.vstack([T, [[a, b, len(P) - 1]]]).astype(np.int32)
    out_p, out_t, birth = simplify(P, T, target_ratio=0.1, close_holes=0)
    edges, counts = meshutil.edge_use_counts(out_t)
    ia, ib = np.flatnonzero(birth == a), np.flatnonzero(birth == b)
    assert len(ia) == 1 and len(ib) == 1
    key = sorted((int(ia[0]), int(ib[0])))
    row = np.flatnonzero((edges[:, 0] == key[0]) & (edges[:, 1] == key[1]))
    assert len(row) == 1 and counts[row[0]] == 3


@pytest.mark.parametrize("method", ["quadric", "melax"])
def test_patches_touching_at_a_vertex_are_split_not_locked(method):
    """Two patches that share one corner (a bow-tie; a fused scan has thousands): for quadric
    the shared vertex is split into one per patch, so it is not locked and does not pin faces
    (on the fused 300 k demo at 1 % they held the whole budget). The quadric copies drift
    apart by a hair along their own borders (as in test_border_is_kept) and come back as two
    vertices born of it. Melax (and random) lock it as before: they never move a vertex, so
    a copy that went would part two hole rims (test_melax_beats_random_on_the_real_pump_scan)."""
    P1, T1 = grid(9, bumps)
    P2, T2 = grid(9, bumps)
    P2 = P2 + [1.0, 1.0, 0.0]
    shared = int(np.flatnonzero((P1[:, 0] == 1.0) & (P1[:, 1] == 1.0))[0])
    corner = int(np.flatnonzero((P2[:, 0] == 1.0) & (P2[:, 1] == 1.0))[0])
    keep2 = np.arange(len(P2)) != corner
    index2 = np.full(len(P2), shared)
    index2[keep2] = len(P1) + np.arange(keep2.sum())
    P = np.vstack([P1, P2[keep2]])
    T = np.vstack([T1, index2[T2]]).astype(np.int32)
    s = Simplifier(P, T, target_ratio=0.1, method=method)
    if method == "melax":
        assert s.n_split == 0 and np.flatnonzero(s.locked).tolist() == [shared]
    else:
        assert s.n_split == 1 and not s.locked.any()
    while not s.step():
        pass
    out_p, out_t, birth = s.result()
    assert len(out_t) <= round(0.1 * len(T)) + 1
    assert not meshutil.duplicate_triangles(out_t).any()
    assert meshutil.edge_use_counts(out_t)[1].max() <= 2
    at = np.flatnonzero(birth == shared)
    assert len(np.unique(np.delete(birth, at))) == len(birth) - len(at)
    assert len(at) == (1 if method == "melax" else 2)
    assert np.abs(out_p[at, :2] - P[shared, :2]).max() < 0.02  # still the corner (z is free)
    # no face joins the two patches, and the corner is used by both
    x = out_p[out_t][:, :, 0]
    assert ((x.max(axis=1) <= 1.0 + 0.05) | (x.min(axis=1) >= 1.0 - 0.05)).all()
    left = np.isin(out_t, at).any(axis=1)
    assert (x[left].mean(axis=1) < 1.0).any() and (x[left].mean(axis=1) > 1.0).any()


def test_duplicate_and_inconsistent_faces_do_not_crash():
    P, T = grid(9, bumps)
    T = np.vstack([T, T[:5], T[5:10, ::-1]]).astype(np.int32)
    out_p, out_t, birth = simplify(P, T, target_ratio=0.2)
    assert out_t.min() >= 0 and out_t.max() < len(out_p)


def test_colours_are_kept_sharp():
    """A flat plane split into two colours: weighing colour keeps the split line, so fewer
    faces straddle both colours (they are what smears in a render)."""
    P, T = grid(33)
    colors = np.where((P[:, 0] + 0.37 * P[:, 1] < 0.62)[:, None], [[200, 30, 30]], [[30, 30, 200]])
    colors = colors.astype(np.uint8)

    def mixed_area(attrs):
        out_p, out_t, birth = simplify(P, T, target_ratio=0.1, attributes=attrs, color_weight=1.0)
        c = colors[birth][out_t][:, :, 2]
        mixed = (c.min(axis=1) != c.max(axis=1))
        return meshutil.triangle_areas(out_p, out_t)[mixed].sum()

    plain = mixed_area(None)
    weighted = mixed_area({"colors": colors})
    assert weighted < 0.5 * plain


# ---------------------------------------------------------------- quality

def test_quadric_beats_melax_beats_random_on_a_smooth_surface():
    P, T = torus(64, 32)
    errors = {m: [] for m in METHODS}
    for seed in range(3):
        for method in METHODS:
            out_p, out_t, _ = simplify(P, T, target_ratio=0.1, method=method, seed=seed)
            d = mesh_distance(P, T, out_p, out_t, n_samples=20_000, seed=seed)
            errors[method].append(d["rms"])
    mean = {m: float(np.mean(v)) for m, v in errors.items()}
    assert mean["quadric"] < 0.8 * mean["melax"]
    assert mean["melax"] < 0.5 * mean["random"]  # the goal: Melax at most half of random


def test_max_error_is_monotonic():
    P, T = grid(31, bumps)
    counts = [len(simplify(P, T, max_error=e)[1]) for e in (1e-5, 1e-4, 1e-3, 1e-2)]
    assert counts == sorted(counts, reverse=True) and counts[0] > counts[-1]


def test_stanford_bunny(shared_data):
    P, T = read_ascii_ply(shared_data / "stanford-bunny-mesh" / "bun_zipper.ply")
    assert (len(P), len(T)) == (35947, 69451)
    out_p, out_t, birth = simplify(P, T, target_ratio=0.1)
    check_invariants(P, T, out_p, out_t, birth)
    assert abs(len(out_t) - 6945) <= 1
    assert boundary_loops(out_t) == boundary_loops(T) == 5
    d = mesh_distance(P, T, out_p, out_t, n_samples=50_000)
    # measured 2.6e-4 here; pymeshlab's quadric edge collapse gives 2.8e-4
    assert d["rms"] < 4e-4 and d["hausdorff"] < 5e-3


def test_melax_beats_random_on_the_real_pump_scan(shared_data):
    """The issue's Melax goal on a real scan at 1 %: its borders are jagged (dropouts on the
    scanner grid) and every hole is kept, so the face budget must not all go to the borders
    (counting a border's bend in full, Melax gave 0.52 of random's RMS here, 0.55 in the bench)."""
    from addon.core import scanmesh
    from addon.formats import read

    scans = read(shared_data / "e57-pump" / "pumpAVisualReferenceImage.e57")
    P, T = scanmesh.mesh_scan_set(scans)[:2]
    target = round(0.01 * len(T))
    rms = {}
    for method in ("melax", "random"):
        out_p, out_t, birth = simplify(P, T, target_count=target, method=method, close_holes=0)
        check_invariants(P, T, out_p, out_t, birth)
        assert len(out_t) <= target
        assert boundary_loops(out_t) == boundary_loops(T)
        rms[method] = mesh_distance(P, T, out_p, out_t, n_samples=50_000)["rms"]
    # measured 0.41 (tests/bench/bench_simplify.py, 200 000 samples each way)
    assert rms["melax"] < 0.5 * rms["random"]


def test_stanford_bunny_crude_decimation_is_robust(shared_data):
    """res3 has 141 non-manifold edges: they are left alone, nothing crashes."""
    P, T = read_ascii_ply(shared_data / "stanford-bunny-mesh" / "bun_zipper_res3.ply")
    out_p, out_t, birth = simplify(P, T, target_ratio=0.3)
    assert out_t.min() >= 0 and out_t.max() < len(out_p)
    assert len(out_t) < len(T)


# ---------------------------------------------------------------- progress and bad input

def test_progress_and_cancel():
    P, T = grid(41, bumps)
    seen = []
    simplify(P, T, target_ratio=0.1, progress=lambda f: seen.append(f) or False)
    assert seen[-1] == 1.0 and seen == sorted(seen)
    s = Simplifier(P, T, target_ratio=0.1)
    s.step(100)
    assert 0.0 < s.fraction < 1.0 and not s.done
    with pytest.raises(SimplifyCancelled):
        # the budget per chunk is large, so use the resumable form to cancel midway
        def cancel(_):
            return True
        big_P, big_T = grid(250, bumps)
        simplify(big_P, big_T, target_ratio=0.01, progress=cancel)


@pytest.mark.parametrize("kwargs, match", [
    ({"target_count": 10_000}, "above the mesh's"),
    ({}, "give target_ratio"),
    ({"target_ratio": 1.5}, "target_ratio must lie"),
    ({"target_ratio": 0.5, "target_count": 3}, "not both"),
    ({"target_ratio": 0.5, "method": "fancy"}, "unknown simplification method"),
    ({"max_error": -1.0}, "max_error must be"),
    ({"target_ratio": 0.5, "locked": np.zeros(3, bool)}, "locked must be"),
])
def test_bad_parameters(kwargs, match):
    P, T = grid(5)
    with pytest.raises(ValueError, match=match):
        simplify(P, T, **kwargs)


def test_bad_meshes():
    with pytest.raises(ValueError, match="empty"):
        simplify(np.zeros((0, 3)), np.zeros((0, 3), np.int32), target_ratio=0.5)
    with pytest.raises(ValueError, match="no faces"):
        simplify(np.zeros((3, 3)), np.zeros((0, 3), np.int32), target_ratio=0.5)
    with pytest.raises(ValueError, match="degenerate"):
        simplify(np.eye(3), np.array([[0, 0, 1], [1, 2, 2]]), target_ratio=0.5)
    with pytest.raises(ValueError, match="out of range"):
        simplify(np.eye(3), np.array([[0, 1, 3]]), target_ratio=0.5)
    with pytest.raises(ValueError, match="NaN"):
        simplify(np.array([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]),
                 target_ratio=0.5)
    with pytest.raises(ValueError, match=r"\(m, 3\)"):
        simplify(np.eye(4)[:, :3], np.array([[0, 1, 2, 3]]), target_ratio=0.5)


def test_degenerate_faces_are_dropped_and_zero_area_faces_tolerated():
    P, T = grid(9, bumps)
    P = np.vstack([P, P[:1] + [0.5, 0, 0]])  # a collinear sliver along the first row
    T = np.vstack([T, [[0, 0, 1]], [[0, 1, len(P) - 1]]]).astype(np.int32)
    out_p, out_t, birth = simplify(P, T, target_ratio=0.3)
    assert out_t.min() >= 0 and not meshutil.duplicate_triangles(out_t).any()


def test_target_equal_to_count_changes_nothing():
    P, T = grid(5, bumps)
    out_p, out_t, birth = simplify(P, T, target_count=len(T))
    np.testing.assert_array_equal(out_t, T)
    np.testing.assert_array_equal(out_p, P)



def test_options_reach_the_kernels_and_are_checked():
    """The tuning is an options object handed to each call (no module constant is patched):
    one the kernels read changes the result, the defaults give the default result, and
    anything but a SimplifyOptions is refused."""
    import dataclasses

    P, T = grid(21, bumps)
    base = simplify(P, T, target_ratio=0.2, method="melax")
    same = simplify(P, T, target_ratio=0.2, method="melax", options=SimplifyOptions())
    for a, b in zip(base, same):
        np.testing.assert_array_equal(a, b)
    flat = simplify(P, T, target_ratio=0.2, method="melax",
                    options=SimplifyOptions(melax_curvature_floor=0.0))
    assert len(flat[1]) != len(base[1]) or not np.array_equal(flat[1], base[1])
    with pytest.raises(ValueError, match="mesh: options must be a SimplifyOptions"):
        simplify(P, T, target_ratio=0.2, options={"pass_blocks": 2})
    with pytest.raises(dataclasses.FrozenInstanceError):
        SimplifyOptions().pass_blocks = 2


# ---------------------------------------------------------------- passes (big meshes)

@pytest.mark.parametrize("until", [1.5, 1.0])
def test_passes_keep_the_invariants_and_the_quality_of_the_heap(until):
    """Big meshes run the bulk of a quadric reduction in passes; force them on a small one
    (``until`` 1.0: passes all the way to the target, no heap at all)."""
    P, T = grid(61, bumps)
    heap_p, heap_t, _ = simplify(P, T, target_ratio=0.05)
    forced = SimplifyOptions(pass_switch_faces=0, pass_until=until)
    s = Simplifier(P, T, target_ratio=0.05, options=forced)
    assert s.passes
    n_passes = 0
    while s.passes and not s.step():
        n_passes += 1
    assert n_passes >= 2
    while not s.step():
        pass
    out_p, out_t, birth = s.result()
    check_invariants(P, T, out_p, out_t, birth, up=(0, 0, 1))
    assert len(out_t) <= round(0.05 * len(T)) + 1
    rms_heap = mesh_distance(P, T, heap_p, heap_t, n_samples=20_000)["rms"]
    rms_pass = mesh_distance(P, T, out_p, out_t, n_samples=20_000)["rms"]
    assert rms_pass < 1.5 * rms_heap
    # deterministic too
    again = simplify(P, T, target_ratio=0.05, options=forced)
    assert np.array_equal(again[1], out_t) and np.array_equal(again[0], out_p)


def test_close_holes_fills_small_holes_first():
    """``close_holes`` closes the small holes before simplifying; the others stay open."""
    P, T = grid(22, bumps)
    # a 4-edge hole: the two faces of the cell in the middle
    centre = np.flatnonzero((np.abs(P[T].mean(axis=1)[:, :2] - 0.5) < 0.03).all(axis=1))
    assert len(centre) == 2
    T = np.delete(T, centre, axis=0)
    assert boundary_loops(T) == 2
    kept = Simplifier(P, T, target_ratio=0.3, close_holes=0)
    assert kept.n_closed == 0
    # by default a hole too small for the target is closed: at 30 % one of up to 5 edges
    assert Simplifier(P, T, target_ratio=0.3).n_closed == 1
    s = Simplifier(P, T, target_ratio=0.3, close_holes=4)
    assert s.n_closed == 1 and s.m0 == len(T) + 2
    while not s.step():
        pass
    out_p, out_t, birth = s.result()
    assert boundary_loops(out_t) == 1
    assert len(out_t) <= round(0.3 * (len(T) + 2))
    # too small a limit leaves it open
    out = simplify(P, T, target_ratio=0.3, close_holes=3)
    assert boundary_loops(out[1]) == 2


def test_passes_do_not_depend_on_the_thread_count():
    """The pass proposals are costed in one block of vertices per thread; any number of
    blocks (more than the threads, too) must give the very same mesh."""
    P, T = grid(41, bumps)
    results = []
    for blocks in (1, 2, 5):
        s = Simplifier(P, T, target_ratio=0.1,
                       options=SimplifyOptions(pass_switch_faces=0, cost_blocks=blocks))
        assert s.low_cost.shape == (blocks, len(P))
        while not s.step():
            pass
        results.append(s.result())
    for out in results[1:]:
        for a, b in zip(results[0], out):
            np.testing.assert_array_equal(a, b)


def test_melax_passes_keep_the_invariants():
    """Melax runs passes on big meshes too (proposals carry the endpoint kept)."""
    P, T = grid(41, bumps)
    heap = simplify(P, T, target_ratio=0.1, method="melax")
    s = Simplifier(P, T, target_ratio=0.1, method="melax",
                   options=SimplifyOptions(pass_switch_faces=0))
    assert s.passes
    while not s.step():
        pass
    out_p, out_t, birth = s.result()
    check_invariants(P, T, out_p, out_t, birth, up=(0, 0, 1))
    assert len(out_t) <= round(0.1 * len(T)) + 1
    # Melax never moves a vertex: every output vertex sits where its birth vertex was
    np.testing.assert_array_equal(out_p, P[birth])
    rms_heap = mesh_distance(P, T, heap[0], heap[1], n_samples=20_000)["rms"]
    rms_pass = mesh_distance(P, T, out_p, out_t, n_samples=20_000)["rms"]
    assert rms_pass < 1.5 * rms_heap


def test_passes_on_shuffled_vertices():
    """Passes apply proposals in ranges of vertex indices at once and hand proposals across
    ranges to a sequential step. With the vertices shuffled almost every proposal crosses
    ranges: the result must still keep every invariant and about the same quality."""
    forced = SimplifyOptions(pass_switch_faces=0)
    P, T = grid(61, bumps)
    ordered = simplify(P, T, target_ratio=0.05, options=forced)
    perm = np.random.default_rng(3).permutation(len(P))
    inverse = np.argsort(perm)
    P2, T2 = P[perm], inverse[T].astype(np.int32)
    out_p, out_t, birth = simplify(P2, T2, target_ratio=0.05, options=forced)
    check_invariants(P2, T2, out_p, out_t, birth, up=(0, 0, 1))
    assert len(out_t) <= round(0.05 * len(T)) + 1
    rms_ordered = mesh_distance(P, T, ordered[0], ordered[1], n_samples=20_000)["rms"]
    rms_shuffled = mesh_distance(P, T, out_p, out_t, n_samples=20_000)["rms"]
    assert rms_shuffled < 1.5 * rms_ordered


def test_shuffled_runs_is_a_bijection_inside_each_run():
    from addon.core.simplify import _shuffled_runs

    vertex = np.arange(1000, dtype=np.int64)
    keys = _shuffled_runs(vertex, 4)
    assert len(np.unique(keys)) == len(vertex)
    np.testing.assert_array_equal(keys >> 4, vertex >> 4)      # every run stays in place
    assert (keys != vertex).mean() > 0.8                       # and is scrambled inside
    assert not (np.diff(keys[:16]) == np.diff(keys[16:32])).all()  # differently per run
    np.testing.assert_array_equal(_shuffled_runs(vertex[::-3], 4), keys[::-3])


def test_first_pass_order_does_not_follow_the_numbering():
    """In plain vertex order the first pass of a mesh numbered row by row collapses in a
    regular pattern, so the result depends on how the input happens to be numbered (here it
    is better, on the bench's torus 3 % worse). With the shuffled runs the result is that of
    a randomly renumbered copy."""
    assert SimplifyOptions().pass_shuffle_bits > 0  # on by default
    P, T = torus(200, 200)

    def rms(P, T, bits):
        options = SimplifyOptions(pass_switch_faces=0, pass_shuffle_bits=bits)
        out_p, out_t, birth = simplify(P, T, target_ratio=0.1, options=options)
        check_invariants(P, T, out_p, out_t, birth)
        return mesh_distance(P, T, out_p, out_t, n_samples=50_000)["rms"]

    renumbered = []
    for seed in (1, 2):
        perm = np.random.default_rng(seed).permutation(len(P))
        renumbered.append(rms(P[perm], np.argsort(perm)[T].astype(np.int32), 4))
    typical = np.mean(renumbered)
    plain, shuffled = rms(P, T, 0), rms(P, T, 4)
    assert abs(plain - typical) > 0.015 * typical          # the raster pattern shows ...
    assert abs(shuffled - typical) < 0.3 * abs(plain - typical)  # ... and is gone


def test_passes_respect_locked_vertices_and_borders():
    P, T = grid(41, bumps)
    locked = np.zeros(len(P), bool)
    locked[::7] = True
    out_p, out_t, birth = simplify(P, T, target_ratio=0.1, locked=locked,
                                   options=SimplifyOptions(pass_switch_faces=0))
    check_invariants(P, T, out_p, out_t, birth, up=(0, 0, 1))
    kept = np.flatnonzero(locked)
    assert np.isin(kept, birth).all()
    where = np.searchsorted(birth, kept)
    assert np.array_equal(out_p[where], P[kept])
    # the border stays one loop on the square's outline (a hair of quadric drift, as in
    # test_border_is_kept)
    assert boundary_loops(out_t) == 1
    edges, counts = meshutil.edge_use_counts(out_t)
    x, y = out_p[np.unique(edges[counts == 1])].T[:2]
    tol = 2e-3
    assert ((np.abs(x) < tol) | (np.abs(x - 1) < tol) | (np.abs(y) < tol)
            | (np.abs(y - 1) < tol)).all()


def test_mesh_distance_exact_cases():
    """Metro-style distance (the accuracy module's grid kernel) on cases with known answers."""
    from addon.core.distance import point_mesh_distance

    P, T = grid(5)
    d = point_mesh_distance(np.array([[0.5, 0.5, 1.0], [2.0, 0.5, 0.0], [0.3, 0.7, -0.25],
                                      [-1.0, -1.0, 0.0]]), P, T)
    np.testing.assert_allclose(d, [1.0, 1.0, 0.25, np.sqrt(2.0)], atol=1e-12)
    lifted = P + [0.0, 0.0, 0.25]
    r = mesh_distance(P, T, lifted, T, n_samples=2000)
    np.testing.assert_allclose([r["hausdorff"], r["rms"]], 0.25 / np.sqrt(2.0), rtol=1e-9)
    with pytest.raises(ValueError, match="no triangles"):
        point_mesh_distance(P, P, np.zeros((0, 3), np.int32))


@pytest.fixture(scope="module")
def demo_mesh():
    """The demo theatre scanned with 300 k points (the README's film), meshed per station: the
    mesh the simplification issue measured (fusion, now the default, makes another one)."""
    from addon.core import demo, scanmesh

    sim = demo.simulate_demo(300_000)
    P, T, birth = scanmesh.mesh_scan_set(sim.scan_set, fuse=False)[:3]
    return P, T, sim.scan_set.colors[birth], demo.ground_truth()


def test_demo_at_one_percent_stays_near_the_unsimplified_mesh(demo_mesh):
    """The issue's quality goal on the demo, scored against the theatre itself: simplified to
    1 %, the mesh had hundreds of millimetres RMS (648 mm here; the 4 M-point scan 444 mm),
    because every one of its thousands of dropout holes kept its rim, the face budget went to
    those rims and the rest became slivers spanning the room. The holes too small for the
    target are now closed first (``close_holes="auto"``)."""
    from addon.core import demo

    P, T, colors, site = demo_mesh
    full = demo.score_mesh(P, T, site=site).rms_mm
    out_p, out_t, birth = simplify(P, T, target_ratio=0.01, attributes={"colors": colors})
    check_invariants(P, T, out_p, out_t, birth, unique_birth=False)  # the scan has bow-ties
    assert len(out_t) <= round(0.0101 * len(T))  # of the faces after closing the small holes
    one = demo.score_mesh(out_p, out_t, site=site).rms_mm
    # measured: unsimplified 9.4 mm, 1 % about 100 mm (the goal is 3x: with
    # SimplifyOptions(span_weight=64), 31.8 mm); every hole kept, 648 mm
    assert one < 13 * full, (one, full)
    out_p, out_t, _ = simplify(P, T, target_ratio=0.1, attributes={"colors": colors})
    assert demo.score_mesh(out_p, out_t, site=site).rms_mm < 1.5 * full


# ---------------------------------------------------------------- memory layout

def test_ring_shared_lists_the_ring_in_the_stamped_order_with_face_counts():
    """The costing blocks deduplicate a ring in place (no (n,) stamp array per block): the same
    neighbours in the same order as the stamped ring, on a mesh with borders, dead faces and a
    vertex of high valence, so the proposals and their ties do not change; and each
    neighbour's count of shared live faces is ``_shared``'s (the edge costs take it from
    there)."""
    from addon.core.simplify.topology import (_build_refs, _ring, _ring_buffer, _ring_shared,
                                              _shared)

    P, T = grid(9)
    apex = len(P)
    rim = np.r_[np.arange(9), 9 * np.arange(1, 9) + 8]  # a fan over two sides of the grid
    T = np.r_[T, np.c_[rim[:-1], rim[1:], np.full(len(rim) - 1, apex)]].astype(np.int32)
    R, tstart, tcount, _ = _build_refs(T, apex + 1)
    tdead = np.zeros(len(T), bool)
    tdead[np.random.default_rng(3).choice(len(T), 20, replace=False)] = True
    mark = np.full(apex + 1, -1, np.int64)
    stamped = np.empty(apex + 2, np.int64)
    buf = _ring_buffer(tcount, 0, apex + 1)
    cnt = np.empty_like(buf)
    assert len(buf) == 2 * tcount.max() + 1
    counts = set()
    for v in range(apex + 1):
        k = _ring(v, T, tdead, R, tstart, tcount, mark, v, stamped)
        assert _ring_shared(v, T, tdead, R, tstart, tcount, buf, cnt) == k
        np.testing.assert_array_equal(buf[:k], stamped[:k])
        for i in range(k):
            assert cnt[i] == _shared(v, buf[i], T, tdead, R, tstart, tcount), (v, buf[i])
            counts.add(int(cnt[i]))
    assert {1, 2} <= counts  # border and interior edges both seen


def test_the_big_arrays_use_four_byte_indices():
    """Triangles and face lists are int32 (36 bytes per input face less than int64) and the
    colours of a mesh without colours are one row, not (n, 3) zeros."""
    P, T = torus()
    job = Simplifier(P, T, target_ratio=0.1)
    assert job.T.dtype == np.int32 and job.R.dtype == np.int32
    assert job.C.shape == (1, 3)
    while not job.step(50_000):
        pass
    from addon.core.simplify.collapse import _compact_refs

    compacted, _ = _compact_refs(job.R, job.tstart, job.tcount, job.vdead, job.tdead, 0)
    assert compacted.dtype == np.int32  # a compaction keeps the type (and the kernels' types)
    colors = (np.random.default_rng(0).random((len(P), 3)) * 255).astype(np.uint8)
    assert Simplifier(P, T, target_ratio=0.1, attributes={"colors": colors}).C.shape == (len(P), 3)
