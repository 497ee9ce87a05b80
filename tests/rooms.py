"""The L-shaped room of the free-space walk tests, in one home for the core planner's test
(tests/core/test_shots.py, as points) and the Blender render of it (tests/render/test_film_auto.py,
as a mesh): a 12 x 4 m hall (x 0..12, y 0..4), a 4 x 8 m wing off its far end (x 8..12,
y 4..12), 3 m high, with a 1 m pillar in the hall at x 5..6, y 1.5..2.5. No stations.
"""

import numpy as np


def l_room_points(n=40000, seed=7):
    """Points on the floor, ceiling and walls of an L-shaped room 3 m high: a 12 x 4 m hall
    (x 0..12, y 0..4) with a 4 x 8 m wing off its far end (x 8..12, y 4..12), and a 1 m pillar
    in the hall at x 5..6, y 1.5..2.5."""
    rng = np.random.default_rng(seed)
    def rect(x0, x1, y0, y1, z, m):
        return np.column_stack([rng.uniform(x0, x1, m), rng.uniform(y0, y1, m), np.full(m, z)])
    def wall(a, b, m, h=3.0):
        t = rng.random(m)[:, None]
        xy = np.asarray(a) + t * (np.asarray(b) - np.asarray(a))
        return np.column_stack([xy, rng.uniform(0, h, m)])
    parts = [rect(0, 12, 0, 4, 0.0, n // 5), rect(8, 12, 4, 12, 0.0, n // 8),
             rect(0, 12, 0, 4, 3.0, n // 5), rect(8, 12, 4, 12, 3.0, n // 8)]
    corners = [(0, 0), (12, 0), (12, 12), (8, 12), (8, 4), (0, 4), (0, 0)]
    for a, b in zip(corners, corners[1:]):
        parts.append(wall(a, b, n // 20))
    for a, b in [((5, 1.5), (6, 1.5)), ((6, 1.5), (6, 2.5)), ((6, 2.5), (5, 2.5)), ((5, 2.5), (5, 1.5))]:
        parts.append(wall(a, b, n // 80))
    return np.concatenate(parts)


def l_room_mesh(spacing=0.15):
    """An L-shaped room 3 m high as a grey triangle mesh, with no stations: a 12 x 4 m hall
    (x 0..12, y 0..4), a 4 x 8 m wing off its far end (x 8..12, y 4..12) and a 1 m pillar in the
    hall at x 5..6, y 1.5..2.5 (the room of :func:`l_room_points`).

    Returns positions (v, 3) float64, triangles (m, 3) int64, colours (v, 3) uint8.
    """
    sheets = [((0, 0, 0), (12, 0, 0), (0, 4, 0)), ((8, 4, 0), (4, 0, 0), (0, 8, 0)),       # floor
              ((0, 0, 3), (12, 0, 0), (0, 4, 0)), ((8, 4, 3), (4, 0, 0), (0, 8, 0))]       # ceiling
    outline = [(0, 0), (12, 0), (12, 12), (8, 12), (8, 4), (0, 4), (0, 0)]
    pillar = [(5, 1.5), (6, 1.5), (6, 2.5), (5, 2.5), (5, 1.5)]
    for ring in (outline, pillar):
        for a, b in zip(ring, ring[1:]):
            sheets.append(((a[0], a[1], 0), (b[0] - a[0], b[1] - a[1], 0), (0, 0, 3)))
    pos, tris, cols = [], [], []
    base = 0
    for k, (o, eu, ev) in enumerate(sheets):
        eu, ev = np.asarray(eu, float), np.asarray(ev, float)
        nu = max(2, int(np.ceil(np.linalg.norm(eu) / spacing)) + 1)
        nv = max(2, int(np.ceil(np.linalg.norm(ev) / spacing)) + 1)
        uu, vv = np.meshgrid(np.linspace(0, 1, nu), np.linspace(0, 1, nv), indexing="ij")
        pos.append(np.asarray(o, float) + uu.reshape(-1, 1) * eu + vv.reshape(-1, 1) * ev)
        a = (np.arange(nu - 1)[:, None] * nv + np.arange(nv - 1)).ravel()
        quads = np.column_stack([a, a + nv, a + nv + 1, a + 1]) + base
        tris.append(np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]))
        cols.append(np.full((nu * nv, 3), 90 + 20 * (k % 6), np.uint8))
        base += nu * nv
    return np.concatenate(pos), np.concatenate(tris), np.concatenate(cols)


def inside_l_room(xy, margin):
    """(k,) bool: which of ``xy`` (k, 2) lie in the room's floor plan, at least ``margin`` (m)
    from its walls and the pillar."""
    x, y = xy[:, 0], xy[:, 1]
    hall = (x > margin) & (x < 12 - margin) & (y > margin) & (y < 4 - margin)
    wing = (x > 8 + margin) & (x < 12 - margin) & (y > margin) & (y < 12 - margin)
    pillar = (x > 5 - margin) & (x < 6 + margin) & (y > 1.5 - margin) & (y < 2.5 + margin)
    return (hall | wing) & ~pillar
