"""Delaunay triangulation: reference comparison with Qhull and exact property checks.

The property checker works in exact rational arithmetic (``fractions.Fraction`` on the input
doubles), so a near-degenerate set passes only if the triangulation is truly Delaunay:
every triangle counter-clockwise with positive area, every interior edge locally Delaunay
(which, for a triangulation, is equivalent to empty circumcircles), all points used, areas
summing exactly to the convex hull's and 2n - h - 2 triangles.
"""

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from addon.core.delaunay import hull_size, triangulate

scipy_spatial = pytest.importorskip("scipy.spatial")


# --- exact helpers ---------------------------------------------------------------------------

def _frac_points(points):
    return [(Fraction(float(x)), Fraction(float(y))) for x, y in points]


def _orient(a, b, c):
    return (a[0] - c[0]) * (b[1] - c[1]) - (a[1] - c[1]) * (b[0] - c[0])


def _in_circle(a, b, c, d):
    adx, ady = a[0] - d[0], a[1] - d[1]
    bdx, bdy = b[0] - d[0], b[1] - d[1]
    cdx, cdy = c[0] - d[0], c[1] - d[1]
    return ((adx * adx + ady * ady) * (bdx * cdy - cdx * bdy)
            + (bdx * bdx + bdy * bdy) * (cdx * ady - adx * cdy)
            + (cdx * cdx + cdy * cdy) * (adx * bdy - bdx * ady))


def _exact_hull(fpts):
    """Convex hull boundary points (collinear boundary points kept) and twice its area."""
    pts = sorted(set(fpts))

    def chain(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and _orient(out[-2], out[-1], p) < 0:
                out.pop()
            out.append(p)
        return out

    lower = chain(pts)
    upper = chain(reversed(pts))
    ring = lower[:-1] + upper[:-1]
    area2 = sum(_orient((Fraction(0), Fraction(0)), ring[i], ring[(i + 1) % len(ring)])
                for i in range(len(ring)))
    return set(ring), area2


def check_delaunay(points, triangles, halfedges, index_map=None, full_circle_check=False):
    """Assert every Delaunay property exactly; returns the number of unique points."""
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    m = len(triangles)
    assert triangles.dtype == np.int32 and triangles.shape == (m, 3)
    assert halfedges.dtype == np.int32 and halfedges.shape == (3 * m,)
    if index_map is None:
        index_map = np.arange(n)
    unique = np.unique(index_map)
    # the representative of each point has the same coordinates, and every one is used
    assert (points[index_map] == points).all()
    assert set(np.unique(triangles)) == set(unique.tolist())
    assert len({tuple(p) for p in points[unique]}) == len(unique)

    # half-edge twins: involution, reversed direction
    tails = triangles.ravel()
    heads = triangles[:, [1, 2, 0]].ravel()
    inner = np.flatnonzero(halfedges >= 0)
    assert (halfedges[halfedges[inner]] == inner).all()
    assert (tails[halfedges[inner]] == heads[inner]).all()
    assert (heads[halfedges[inner]] == tails[inner]).all()
    # no repeated directed edge
    assert len(set(zip(tails.tolist(), heads.tolist()))) == 3 * m

    fpts = _frac_points(points)
    area2 = Fraction(0)
    for a, b, c in triangles.tolist():
        o = _orient(fpts[a], fpts[b], fpts[c])
        assert o > 0, f"triangle {(a, b, c)} is not counter-clockwise / is degenerate"
        area2 += o
    for e in inner.tolist():
        if e > halfedges[e]:
            continue
        t = e // 3
        a, b, c = triangles[t].tolist()
        d = int(triangles.flat[3 * (halfedges[e] // 3) + (halfedges[e] + 2) % 3])
        assert _in_circle(fpts[a], fpts[b], fpts[c], fpts[d]) <= 0, f"edge {e} is not locally Delaunay"
    if full_circle_check:
        for a, b, c in triangles.tolist():
            for d in unique.tolist():
                assert _in_circle(fpts[a], fpts[b], fpts[c], fpts[d]) <= 0

    ring, hull_area2 = _exact_hull([fpts[i] for i in unique.tolist()])
    assert area2 == hull_area2, "triangle areas do not sum to the hull area"
    h = len(ring)
    assert hull_size(halfedges) == h
    assert m == 2 * len(unique) - h - 2
    return len(unique)


def canonical(triangles):
    rows = [tuple(np.roll(t, -int(np.argmin(t)))) for t in np.asarray(triangles).tolist()]
    return sorted(rows)


# --- reference: general position ------------------------------------------------------------

@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(3, 200), st.just(2)),
              elements=st.floats(-1e3, 1e3, allow_nan=False, width=64)))
def test_matches_scipy_on_general_position(points):
    # Hypothesis finds degenerate sets quickly; the comparison only holds where the
    # triangulation is unique, so perturb onto general position first.
    rng = np.random.default_rng(len(points))
    points = points + rng.uniform(-1, 1, points.shape)
    triangles, halfedges = triangulate(points)
    check_delaunay(points, triangles, halfedges)
    reference = scipy_spatial.Delaunay(points)
    ref = reference.simplices.copy()
    # scipy orientation varies; make it counter-clockwise
    a, b, c = (points[ref[:, k]] for k in range(3))
    cw = ((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]) < 0
    ref[cw] = ref[cw][:, [0, 2, 1]]
    assert canonical(triangles) == canonical(ref)


def test_halfedges_match_scipy_neighbors():
    points = np.random.default_rng(7).random((2000, 2))
    triangles, halfedges = triangulate(points)
    ref = scipy_spatial.Delaunay(points)
    # map each of our triangles to scipy's row by its vertex set
    row_of = {frozenset(t): i for i, t in enumerate(ref.simplices.tolist())}
    ours_to_ref = np.array([row_of[frozenset(t)] for t in triangles.tolist()])
    ref_to_ours = np.empty_like(ours_to_ref)
    ref_to_ours[ours_to_ref] = np.arange(len(ours_to_ref))
    for t, tri in enumerate(triangles.tolist()):
        r = ours_to_ref[t]
        for k in range(3):
            opposite = tri[(k + 2) % 3]  # edge k runs tri[k] -> tri[k+1]
            j = ref.simplices[r].tolist().index(opposite)
            neighbour = ref.neighbors[r, j]
            twin = halfedges[3 * t + k]
            assert (twin // 3 if twin >= 0 else -1) == (ref_to_ours[neighbour] if neighbour >= 0 else -1)


def test_uniform_random_large_is_delaunay_fast_checks():
    points = np.random.default_rng(11).random((50_000, 2))
    triangles, halfedges = triangulate(points)
    ref = scipy_spatial.Delaunay(points)
    assert len(triangles) == len(ref.simplices)
    assert canonical(triangles[:0]) == []
    ours = {frozenset(t) for t in triangles.tolist()}
    assert ours == {frozenset(t) for t in ref.simplices.tolist()}


# --- degenerate sets: exact properties --------------------------------------------------------

def _grid(k, step=1.0, origin=(0.0, 0.0)):
    x, y = np.meshgrid(np.arange(k) * step + origin[0], np.arange(k) * step + origin[1])
    return np.column_stack([x.ravel(), y.ravel()])


DEGENERATE = {
    "grid_12x12": _grid(12),
    "grid_offset_1e7": _grid(9, 0.01, (1e7, -1e7)),
    "grid_tiny_1e-9": _grid(8, 1e-9),
    "grid_huge_1e9": _grid(8, 1e9),
    "cocircular_radius_5": np.array([(5, 0), (0, 5), (-5, 0), (0, -5), (3, 4), (-4, 3), (-3, -4),
                                     (4, -3), (4, 3), (-3, 4), (-4, -3), (3, -4), (0, 0)], float),
    "collinear_subset": np.vstack([np.column_stack([np.arange(20.0), np.zeros(20)]),
                                   [(5.0, 3.0), (12.0, -2.0)]]),
    "hull_collinear": np.vstack([_grid(6)[(_grid(6) == 0).any(axis=1) | (_grid(6) == 5).any(axis=1)],
                                 [(2.5, 2.5)]]),
    "two_lines_crossing": np.vstack([np.column_stack([np.arange(15.0), np.arange(15.0)]),
                                     np.column_stack([np.arange(15.0), 14 - np.arange(15.0)])]),
}


@pytest.mark.parametrize("name", sorted(DEGENERATE))
def test_degenerate_sets_exact(name):
    points = DEGENERATE[name]
    triangles, halfedges, index_map = triangulate(points, return_index_map=True)
    check_delaunay(points, triangles, halfedges, index_map, full_circle_check=len(points) < 80)


def _near_degenerate(rng, kind, n):
    if kind == "ulp_line":
        # points a few ulps off the line y = x (where naive predicates flip signs)
        t = rng.uniform(0.5, 1.0, n)
        pts = np.column_stack([t, t])
        pts += rng.integers(-3, 4, pts.shape) * np.spacing(pts)
        return np.vstack([pts, [(0.2, 0.9), (0.9, 0.2)]])
    if kind == "ulp_circle":
        theta = rng.uniform(0, 2 * np.pi, n)
        pts = np.column_stack([np.cos(theta), np.sin(theta)])
        return pts + rng.integers(-2, 3, pts.shape) * np.spacing(1.0)
    if kind == "survey_grid":
        pts = _grid(10, 0.005, (4.5e6, 5.3e6))
        return pts + rng.integers(-1, 2, pts.shape) * np.spacing(5e6)
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["ulp_line", "ulp_circle", "survey_grid"])
@pytest.mark.parametrize("seed", range(4))
def test_near_degenerate_sets_exact(kind, seed):
    points = _near_degenerate(np.random.default_rng(seed), kind, 60)
    triangles, halfedges, index_map = triangulate(points, return_index_map=True)
    check_delaunay(points, triangles, halfedges, index_map)


def test_larger_grid_with_jitter_free_coordinates():
    points = _grid(40)
    triangles, halfedges = triangulate(points)
    check_delaunay(points, triangles, halfedges)


def test_scale_invariance():
    base = np.random.default_rng(5).random((300, 2))
    reference = canonical(triangulate(base)[0])
    for scale in (1e-9, 1e-3, 1e3, 1e9):
        assert canonical(triangulate(base * scale)[0]) == reference


# --- duplicates and index map -------------------------------------------------------------------

def test_duplicates_are_merged_with_index_map():
    rng = np.random.default_rng(2)
    base = rng.random((100, 2))
    copies = rng.integers(0, 100, 60)
    points = np.vstack([base, base[copies]])
    order = rng.permutation(len(points))
    points = points[order]
    triangles, halfedges, index_map = triangulate(points, return_index_map=True)
    assert index_map.dtype == np.int32 and index_map.shape == (160,)
    assert len(np.unique(index_map)) == 100
    assert (index_map[index_map] == index_map).all()       # representatives map to themselves
    check_delaunay(points, triangles, halfedges, index_map)
    # the triangulation is the one of the unique points
    unique_pts = points[np.unique(index_map)]
    assert len(triangles) == len(triangulate(unique_pts)[0])


def test_all_duplicates_of_grid_and_first_point():
    points = np.vstack([[(0.0, 0.0)] * 5, _grid(4), _grid(4)])
    triangles, halfedges, index_map = triangulate(points, return_index_map=True)
    check_delaunay(points, triangles, halfedges, index_map)
    assert len(np.unique(index_map)) == 16


# --- bad input ------------------------------------------------------------------------------------

@pytest.mark.parametrize("points, match", [
    (np.zeros((0, 2)), "at least 3"),
    (np.zeros((2, 2)), "at least 3"),
    (np.ones((5, 2)), "all points are equal"),
    (np.column_stack([np.arange(10.0), 2 * np.arange(10.0)]), "collinear"),
    (np.array([[0, 0], [1, 0], [0, np.nan]], float), "NaN"),
    (np.array([[0, 0], [1, 0], [0, np.inf], [1, 1]], float), "point 2"),
    (np.zeros((4, 3)), r"\(n, 2\)"),
])
def test_bad_input_raises_value_error(points, match):
    with pytest.raises(ValueError, match=match):
        triangulate(points)


def test_input_is_not_modified_and_progress_reported():
    points = np.random.default_rng(9).random((5000, 2))
    before = points.copy()
    seen = []
    triangulate(points, progress=lambda f, message: seen.append(f))
    assert (points == before).all()
    assert seen and seen[-1] == 1.0 and all(0 < f <= 1 for f in seen)


def test_deterministic():
    points = np.random.default_rng(10).random((3000, 2))
    a = triangulate(points)
    b = triangulate(points.copy())
    assert (a[0] == b[0]).all() and (a[1] == b[1]).all()


# --- extreme magnitudes: rescaled before the predicates -------------------------------------------

_EXTREME_SCRIPT = r"""
import json, sys
import numpy as np
from addon.core.delaunay import triangulate
base = np.random.default_rng(11).random((300, 2))
out = {}
for scale, shift in [(1.0, 0.0), (1e200, 0.0), (1e-200, 0.0), (1e300, -1e300), (1e-300, 3e-300),
                     (2e-310, 0.0), (1e307, 0.0)]:
    tri = triangulate(base * scale + shift)[0]
    out[repr(scale)] = sorted(sorted(t) for t in tri.tolist())
sys.stdout.write(json.dumps(out))
"""


def test_huge_and_tiny_magnitudes_give_the_unit_square_triangulation_in_bounded_time():
    # These hung for ever (the walk cycled on overflowed / underflowed predicate signs). A
    # subprocess with a timeout turns a hang into a failure instead of a stuck test run.
    import json
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-c", _EXTREME_SCRIPT], capture_output=True, text=True,
                          timeout=240, cwd=str(__import__("pathlib").Path(__file__).parents[2]))
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    reference = out.pop("1.0")
    for scale, tri in out.items():
        assert tri == reference, f"scale {scale}: not the unit-square triangulation"


def test_extreme_hull_is_not_reported_collinear():
    # the old predicates underflowed to 0 here and raised "all collinear"
    for s in (1e-160, 1e-300, 5e-324):
        points = np.array([[0.0, 0.0], [s, 0.0], [0.0, s], [s, s]])
        triangles, halfedges = triangulate(points)
        assert len(triangles) == 2 and hull_size(halfedges) == 4
    big = np.array([[0.0, 0.0], [1.7e308, 0.0], [0.0, 1.7e308], [-1.7e308, -1e308]])
    assert len(triangulate(big)[0]) == 3


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(3, 40), st.just(2)),
              elements=st.floats(allow_nan=False, allow_infinity=False, width=64)))
def test_any_finite_input_is_delaunay_after_rescaling(points):
    from addon.core.delaunay import _to_unit_box, _unit_exponent
    try:
        triangles, halfedges, index_map = triangulate(points, return_index_map=True)
    except ValueError as exc:
        assert "collinear" in str(exc) or "equal" in str(exc)
        return
    scaled = points.ravel().copy()
    _to_unit_box(scaled, _unit_exponent(points))
    check_delaunay(scaled.reshape(-1, 2), triangles, halfedges, index_map)
