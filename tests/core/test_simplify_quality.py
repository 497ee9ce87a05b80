"""Quality at every reduction (issue 18 item 3): the demo scan simplified, scored against the
theatre's ground truth, and the part-dropping and border-weight rules behind it.

The bound of the issue is RMS after simplification to 1 % at most 3x the unsimplified mesh's. Here
it is checked on the tiny 20 k-cell demo (a few seconds); the 300 k and 4 M runs are in
``tests/bench/bench_quality.py`` (minutes and gigabytes, not for CI).
"""

from __future__ import annotations

import numpy as np
import pytest

from addon.core import demo
from addon.core.scanmesh import mesh_scan_set
from addon.core.simplify import SimplifyOptions, simplify
from addon.core.simplify.options import boundary_weight
from addon.core.simplify.prepare import _drop_small_parts, _face_parts


@pytest.fixture(scope="module")
def demo_20k():
    site = demo.ground_truth()
    sim = demo.simulate_demo(20_000, site=site)
    positions, triangles, _ = mesh_scan_set(sim.scan_set)
    return site, positions, triangles


@pytest.mark.parametrize("ratio, bound", [(0.1, 1.5), (0.01, 3.0)])
def test_demo_20k_simplified_stays_within_the_bound(demo_20k, ratio, bound):
    """Measured 1.17x at 10 % and 2.69x at 1 % (was 1.13x and 29.6x: at 1 % the hundreds of
    specks each kept a face and the walls were left with faces spanning the proscenium
    opening, 1-3 m off any surface)."""
    site, P, T = demo_20k
    full = demo.score_mesh(P, T, site=site).rms_mm
    out_p, out_t, _ = simplify(P, T, target_ratio=ratio)
    # the target counts the faces that close small holes too
    assert len(out_t) <= 1.01 * ratio * len(T)
    rms = demo.score_mesh(out_p, out_t, site=site).rms_mm
    assert rms <= bound * full, (rms, full)


def test_demo_20k_at_1_percent_keeps_every_part_with_close_holes_0(demo_20k):
    """close_holes=0 keeps the topology: no part is dropped (and the budget then fails)."""
    _, P, T = demo_20k
    kept = simplify(P, T, target_ratio=0.01, close_holes=0)[1]
    dropped = simplify(P, T, target_ratio=0.01)[1]
    assert _parts(kept) > 3 * _parts(dropped)


def _parts(triangles):
    return len(np.unique(_face_parts(np.ascontiguousarray(triangles, np.int32),
                                     int(triangles.max()) + 1)))


def _reference_parts(triangles):
    """Face parts through shared edges by a plain breadth-first search."""
    edges = {}
    for t, tri in enumerate(triangles.tolist()):
        for c in range(3):
            edges.setdefault(frozenset((tri[c], tri[(c + 1) % 3])), []).append(t)
    neighbours = [[] for _ in range(len(triangles))]
    for faces in edges.values():
        for a in faces:
            neighbours[a].extend(f for f in faces if f != a)
    label = np.full(len(triangles), -1)
    for start in range(len(triangles)):
        if label[start] >= 0:
            continue
        label[start] = start
        todo = [start]
        while todo:
            for f in neighbours[todo.pop()]:
                if label[f] < 0:
                    label[f] = start
                    todo.append(f)
    return label


def test_face_parts_join_through_edges_only():
    # two triangles sharing vertex 2 only, then a quad (two triangles on an edge)
    T = np.array([[0, 1, 2], [2, 3, 4], [5, 6, 7], [5, 7, 8]], np.int32)
    assert _face_parts(T, 9).tolist() == [0, 1, 2, 2]
    rng = np.random.default_rng(3)
    for _ in range(5):
        T = rng.integers(0, 60, (80, 3)).astype(np.int32)
        T = T[(T[:, 0] != T[:, 1]) & (T[:, 1] != T[:, 2]) & (T[:, 0] != T[:, 2])]
        assert np.array_equal(_face_parts(T, 60), _reference_parts(T))


def _square(n, x0, size):
    """An n x n grid of quads (2 (n-1)^2 triangles) of side ``size`` at x = x0, z = 0."""
    u = np.linspace(0.0, size, n)
    X, Y = np.meshgrid(u + x0, u, indexing="ij")
    P = np.stack([X.ravel(), Y.ravel(), np.zeros(n * n)], 1)
    i = np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]
    i = i.ravel()
    T = np.concatenate([np.stack([i, i + n, i + 1], 1), np.stack([i + 1, i + n, i + n + 1], 1)])
    return P, T.astype(np.int32)


def test_drop_small_parts():
    big_p, big_t = _square(11, 0.0, 10.0)          # 200 faces, 100 m^2
    small_p, small_t = _square(3, 20.0, 0.5)       # 8 faces, 0.25 m^2
    P = np.concatenate([big_p, small_p])
    T = np.concatenate([big_t, small_t + len(big_p)])
    # a target of 20 faces: a mean face of 5 m^2, the speck is far under half of one
    out, count = _drop_small_parts(P, T, 20, 0.5)
    assert count == 1 and np.array_equal(out, big_t)
    # a target of 300: a face of 0.33 m^2, half of it 0.17 -- the speck is not under it
    assert _drop_small_parts(P, T, 300, 0.5)[1] == 0
    assert _drop_small_parts(P, T, 20, 0.0)[1] == 0
    locked = np.zeros(len(P), bool)
    locked[len(big_p) + 4] = True                  # a tile border runs through the speck
    assert _drop_small_parts(P, T, 20, 0.5, locked)[1] == 0
    # the largest part stays even when every part is small for the target
    out, count = _drop_small_parts(P, T, 1, 10.0)
    assert count == 1 and len(out) == len(big_t)


def test_simplify_drops_the_speck_and_reports_it():
    from addon.core.simplify import Simplifier

    big_p, big_t = _square(21, 0.0, 10.0)
    small_p, small_t = _square(3, 20.0, 0.5)
    P = np.concatenate([big_p, small_p])
    T = np.concatenate([big_t, small_t + len(big_p)])
    s = Simplifier(P, T, target_ratio=0.05)
    assert s.n_parts_dropped == 1
    out_p, out_t, birth = simplify(P, T, target_ratio=0.05)
    assert birth.max() < len(big_p) and len(out_t) <= round(0.05 * len(T))
    # kept with close_holes=0 or small_part_factor=0
    assert simplify(P, T, target_ratio=0.05, close_holes=0)[2].max() >= len(big_p)
    assert simplify(P, T, target_ratio=0.05,
                    options=SimplifyOptions(small_part_factor=0.0))[2].max() >= len(big_p)


def test_boundary_weight_falls_below_the_ratio():
    opt = SimplifyOptions()
    assert boundary_weight(opt, 1.0) == boundary_weight(opt, 0.1) == opt.boundary_weight
    assert boundary_weight(opt, 0.01) == pytest.approx(opt.boundary_weight * np.sqrt(0.1))
    assert boundary_weight(opt, 0.0) == 0.0
    assert boundary_weight(SimplifyOptions(boundary_ratio=0.0), 0.01) == opt.boundary_weight
