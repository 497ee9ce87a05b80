"""Robust predicates: the sign must equal the exact rational sign, also where floats fail."""

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from addon.core.predicates import in_circle, in_circle_exact, orient2d, orient2d_exact


def exact_orient(a, b, c):
    ax, ay, bx, by, cx, cy = map(Fraction, (*a, *b, *c))
    det = (ax - cx) * (by - cy) - (ay - cy) * (bx - cx)
    return (det > 0) - (det < 0)


def exact_in_circle(a, b, c, d):
    ax, ay, bx, by, cx, cy, dx, dy = map(Fraction, (*a, *b, *c, *d))
    adx, ady, bdx, bdy, cdx, cdy = ax - dx, ay - dy, bx - dx, by - dy, cx - dx, cy - dy
    det = ((adx * adx + ady * ady) * (bdx * cdy - cdx * bdy)
           + (bdx * bdx + bdy * bdy) * (cdx * ady - adx * cdy)
           + (cdx * cdx + cdy * cdy) * (adx * bdy - bdx * ady))
    return (det > 0) - (det < 0)


def sign(x):
    return int(x > 0) - int(x < 0)


# Like Shewchuk's, the predicates are exact unless products of tiny differences underflow
# (below ~1e-300), so coordinates are kept to 0 or magnitudes above 1e-30.
coords = st.floats(min_value=-1e9, max_value=1e9, allow_nan=False, allow_infinity=False).filter(
    lambda x: x == 0 or abs(x) > 1e-30)
point = st.tuples(coords, coords)


@settings(max_examples=300, deadline=None)
@given(point, point, point)
def test_orient2d_sign_is_exact_on_random_input(a, b, c):
    assert sign(orient2d(*a, *b, *c)) == exact_orient(a, b, c)
    assert sign(orient2d_exact(*a, *b, *c)) == exact_orient(a, b, c)


@settings(max_examples=300, deadline=None)
@given(point, point, point, point)
def test_in_circle_sign_is_exact_on_random_input(a, b, c, d):
    assert sign(in_circle(*a, *b, *c, *d)) == exact_in_circle(a, b, c, d)
    assert sign(in_circle_exact(*a, *b, *c, *d)) == exact_in_circle(a, b, c, d)


def test_orient2d_near_collinear_ulp_grid():
    # Shewchuk's classic failure case for naive orientation: points a few ulps off the line
    # y = x through (12, 12) and (24, 24).
    b, c = (12.0, 12.0), (24.0, 24.0)
    ulp = np.spacing(0.5)
    wrong_naive = 0
    for i in range(64):
        for j in range(64):
            a = (0.5 + i * ulp, 0.5 + j * ulp)
            naive = (a[0] - c[0]) * (b[1] - c[1]) - (a[1] - c[1]) * (b[0] - c[0])
            wrong_naive += sign(naive) != exact_orient(a, b, c)
            assert sign(orient2d(*a, *b, *c)) == exact_orient(a, b, c)
    assert wrong_naive > 0  # the test really exercises the exact fallback


def test_in_circle_cocircular_and_near_cocircular():
    # Exactly cocircular integer points (radius 5) give exactly zero.
    ring = [(5, 0), (0, 5), (-5, 0), (0, -5), (3, 4), (-4, 3), (-3, -4), (4, -3)]
    ring = [(float(x), float(y)) for x, y in ring]
    for d in ring[3:]:
        assert in_circle(*ring[0], *ring[1], *ring[2], *d) == 0.0
    # Nudge the fourth point by one ulp in each direction.
    a, b, c = ring[0], ring[1], ring[2]
    for d in [(3.0, 4.0), (1e7 + 3.0, 1e7 + 4.0)]:
        if d[0] > 1e6:
            a, b, c = [(x + 1e7, y + 1e7) for x, y in (ring[0], ring[1], ring[2])]
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                q = (d[0] + dx * np.spacing(d[0]), d[1] + dy * np.spacing(d[1]))
                assert sign(in_circle(*a, *b, *c, *q)) == exact_in_circle(a, b, c, q)


def test_large_coordinates_with_small_spacing():
    rng = np.random.default_rng(3)
    base = np.array([4.5e6, 5.3e6])
    for _ in range(500):
        pts = base + rng.integers(-4, 5, size=(4, 2)) * 1e-3 + rng.integers(-2, 3, (4, 2)) * np.spacing(5e6)
        a, b, c, d = (tuple(p) for p in pts)
        assert sign(orient2d(*a, *b, *c)) == exact_orient(a, b, c)
        assert sign(in_circle(*a, *b, *c, *d)) == exact_in_circle(a, b, c, d)


@pytest.mark.parametrize("scale", [1e-9, 1.0, 1e9])
def test_tiny_and_huge_scales(scale):
    rng = np.random.default_rng(4)
    for _ in range(200):
        pts = rng.integers(0, 4, size=(4, 2)).astype(float) * scale
        a, b, c, d = (tuple(p) for p in pts)
        assert sign(orient2d(*a, *b, *c)) == exact_orient(a, b, c)
        assert sign(in_circle(*a, *b, *c, *d)) == exact_in_circle(a, b, c, d)


def test_short_in_circle_path_is_exact_or_declines():
    # The allocation-free path for short differences must either give the exact sign or
    # decline (2.0); integer grids must be decided there, wide significands must decline.
    from addon.core.predicates import _in_circle_short

    rng = np.random.default_rng(5)
    decided = declined = 0
    for bits in (3, 12, 20, 26, 27, 40):
        for _ in range(150):
            pts = rng.integers(-(1 << bits), 1 << bits, size=(4, 2)).astype(float)
            a, b, c, d = (tuple(p) for p in pts)
            s = _in_circle_short(a[0] - d[0], a[1] - d[1], b[0] - d[0], b[1] - d[1],
                                 c[0] - d[0], c[1] - d[1])
            if s == 2.0:
                declined += 1
            else:
                decided += 1
                assert sign(s) == exact_in_circle(a, b, c, d)
            assert sign(in_circle(*a, *b, *c, *d)) == exact_in_circle(a, b, c, d)
            assert sign(orient2d_exact(*a, *b, *c)) == exact_orient(a, b, c)
    assert decided > 0 and declined > 0
    # every cell of an integer grid is decided (as exactly cocircular) without expansions
    assert _in_circle_short(1.0, 0.0, 1.0, 1.0, 0.0, 1.0) == 0.0


def test_orient2d_rounded_line_points():
    # Points of y = 0.5 x + 0.25 rounded to doubles: differences are inexact and nearly
    # all triples are within rounding of collinear (orient2d's stages B/C and the exact
    # fallback decide them).
    rng = np.random.default_rng(6)
    t = rng.random((400, 3)) * np.array([1.0, 1e3, 1e-3])[rng.integers(0, 3, (400, 1))]
    near = 0
    for a0, b0, c0 in t:
        a, b, c = ((x, 0.5 * x + 0.25) for x in (a0, b0, c0))
        a, b, c = tuple(a), tuple(b), tuple(c)
        naive = (a[0] - c[0]) * (b[1] - c[1]) - (a[1] - c[1]) * (b[0] - c[0])
        near += sign(naive) != exact_orient(a, b, c)
        assert sign(orient2d(*a, *b, *c)) == exact_orient(a, b, c)
    assert near > 0
