"""The free space of an interior scan at eye height (:func:`free_space`), whether the scan
encloses it (:func:`is_enclosed`), and a walk planned through it (:func:`plan_free_path`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .clearance_check import _nearest, default_margin, near_clip
from .site import Site


EYE_HEIGHT = 1.6            # m above the floor, where a walkthrough without stations walks
FREE_CELLS = 64             # free-space grid cells along the longest horizontal side


@dataclass
class FreeSpace:
    """The walkable free space of an interior scan at eye height (a 2-D grid).

    origin : (2,) x, y of cell (0, 0)'s corner; cell : side (m)
    free : (nx, ny) bool, no scan point near eye height and a scanned floor below
    occupied : (nx, ny) bool, scan points near eye height (walls, furniture)
    clearance : (nx, ny) float64 m, distance from each cell centre to the nearest occupied
        cell at eye height (0 where not free)
    eye : float, the walking height (z)
    """

    origin: np.ndarray
    cell: float
    free: np.ndarray
    occupied: np.ndarray
    clearance: np.ndarray
    eye: float

    def centres(self, ij) -> np.ndarray:
        """(k, 3) world positions at eye height of cells ``ij`` (k, 2)."""
        ij = np.asarray(ij, np.float64).reshape(-1, 2)
        xy = self.origin + (ij + 0.5) * self.cell
        return np.column_stack([xy, np.full(len(xy), self.eye)])


def _grow(mask, r: int):
    """``mask`` (nx, ny) bool dilated (r > 0) or eroded (r < 0) by a square of |r| cells."""
    out = mask.copy()
    nx, ny = mask.shape
    for _ in range(abs(r)):
        pad = np.pad(out, 1, constant_values=r < 0)
        stack = [pad[1 + di:1 + di + nx, 1 + dj:1 + dj + ny] for di in (-1, 0, 1) for dj in (-1, 0, 1)]
        out = np.logical_or.reduce(stack) if r > 0 else np.logical_and.reduce(stack)
    return out


def free_space(site: Site, eye_height: float = EYE_HEIGHT, cells: int = FREE_CELLS) -> FreeSpace:
    """The free space of a scan at eye height, from an occupancy grid of its points.

    The floor is the 2nd percentile of the points' heights; the eye is ``eye_height`` over it
    (at most half the scan's height). A cell is occupied when a point lies within a band of one
    cell (at least 0.3 m) round the eye; it is free when it is not occupied and points lie below
    it (a scanned floor: outside the walls nothing was scanned). Clearance is the exact distance
    from each free cell to the nearest occupied one.
    """
    pts = site.points
    lo, hi = pts.min(0), pts.max(0)
    size = hi - lo
    cell = max(float(max(size[0], size[1])) / cells, 1e-6)
    floor = float(np.percentile(pts[:, 2], 2.0))
    eye = floor + min(eye_height, 0.5 * float(size[2]))
    band = max(cell, 0.3)
    nx, ny = (np.floor(size[:2] / cell).astype(int) + 1)
    ij = np.clip(np.floor((pts[:, :2] - lo[:2]) / cell).astype(np.int64), 0, [nx - 1, ny - 1])
    near_eye = np.abs(pts[:, 2] - eye) <= band
    below = pts[:, 2] < eye - band
    occupied = np.zeros((nx, ny), bool)
    occupied[ij[near_eye, 0], ij[near_eye, 1]] = True
    floor_seen = np.zeros((nx, ny), bool)
    floor_seen[ij[below, 0], ij[below, 1]] = True
    # a sparse scan leaves cells of its floor without a point: close those gaps (dilate, then
    # erode, by two cells) so they do not read as openings
    floor_seen = _grow(_grow(floor_seen, 2) | occupied, -2) | floor_seen
    free = floor_seen & ~occupied
    clearance = np.zeros((nx, ny))
    occ = np.argwhere(occupied)
    fr = np.argwhere(free)
    if len(occ) and len(fr):
        d = _nearest(fr.astype(np.float64), occ.astype(np.float64)) * cell
        clearance[fr[:, 0], fr[:, 1]] = d
    elif len(fr):
        clearance[fr[:, 0], fr[:, 1]] = float(max(size[0], size[1]))
    return FreeSpace(lo[:2].copy(), cell, free, occupied, clearance, eye)


def is_enclosed(site: Site, space: FreeSpace | None = None, rays: int = 16) -> bool:
    """Whether the scan surrounds its free space (an interior scanned without stations): from
    the most open free cell, at least three quarters of ``rays`` horizontal rays meet an
    occupied cell at eye height before they leave the scan's box, and points lie above it (a
    ceiling). An open scan -- a facade, a pump on a floor -- lets most rays out."""
    space = free_space(site) if space is None else space
    if not space.free.any():
        return False
    start = np.unravel_index(int(np.argmax(space.clearance)), space.free.shape)
    nx, ny = space.free.shape
    hits = 0
    for a in np.linspace(0.0, 2 * math.pi, rays, endpoint=False):
        step = np.array([math.cos(a), math.sin(a)]) * 0.5
        p = np.array(start, np.float64) + 0.5
        while True:
            p = p + step
            i, j = int(p[0]), int(p[1])
            if not (0 <= i < nx and 0 <= j < ny):
                break
            if space.occupied[i, j]:
                hits += 1       # a wall stops the ray (floorless gaps, a pit, are crossed)
                break
    centre = space.centres([start])[0]
    column = (np.abs(site.points[:, :2] - centre[:2]) <= max(2 * space.cell, 0.5)).all(1)
    ceiling = bool((site.points[column, 2] > space.eye + max(space.cell, 0.3)).any())
    return hits >= 0.75 * rays and ceiling


def _dijkstra(cost, start, mask):
    """Geodesic cost from ``start`` (i, j) over ``mask`` cells (8-connected; a step costs its
    length times the mean ``cost`` of its two cells). Returns (dist, previous flat index)."""
    import heapq

    nx, ny = mask.shape
    dist = np.full(nx * ny, np.inf)
    prev = np.full(nx * ny, -1, np.int64)
    flat_cost = cost.ravel()
    free = mask.ravel()
    s = start[0] * ny + start[1]
    dist[s] = 0.0
    heap = [(0.0, s)]
    steps = [(di, dj, math.hypot(di, dj)) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
    while heap:
        d, k = heapq.heappop(heap)
        if d > dist[k]:
            continue
        i, j = divmod(k, ny)
        for di, dj, length in steps:
            a, b = i + di, j + dj
            if 0 <= a < nx and 0 <= b < ny:
                q = a * ny + b
                if free[q]:
                    nd = d + length * 0.5 * (flat_cost[k] + flat_cost[q])
                    if nd < dist[q]:
                        dist[q], prev[q] = nd, k
                        heapq.heappush(heap, (nd, q))
    return dist.reshape(nx, ny), prev


def plan_free_path(site: Site, space: FreeSpace | None = None, min_clearance: float | None = None
                   ) -> np.ndarray:
    """(k, 3) a walk through the scan's free space at eye height, between two far-apart free
    cells, along the ridge of the free space (as far from the walls as the room allows).

    Cells with at least ``min_clearance`` (default: twice the clearance check's limit, at least
    0.4 m) are walkable; the largest connected walkable region is used. The two ends are the
    region's geodesic extremes (from its most open cell, the farthest cell, then the farthest
    from that); the route between them is the cheapest path where a step costs more the nearer
    it runs to a wall (1 / clearance), which keeps it on the ridge. Raises ValueError when the
    scan has no walkable free space.
    """
    space = free_space(site) if space is None else space
    if min_clearance is None:
        diag = site.diagonal
        min_clearance = max(2 * (near_clip(diag) + default_margin(diag)), 0.4)
    walk = space.free & (space.clearance >= min_clearance)
    if walk.sum() < 2:
        raise ValueError("the scan has no free space wide enough to walk through")
    cost = 1.0 / np.maximum(space.clearance, 1e-6)
    seed = np.unravel_index(int(np.argmax(np.where(walk, space.clearance, -1.0))), walk.shape)
    d0, _ = _dijkstra(np.ones_like(cost), seed, walk)
    region = np.isfinite(d0)                # the walkable cells connected to the most open one
    a = np.unravel_index(int(np.argmax(np.where(region, d0, -1.0))), walk.shape)
    da, _ = _dijkstra(np.ones_like(cost), a, region)
    b = np.unravel_index(int(np.argmax(np.where(region, da, -1.0))), walk.shape)
    _, prev = _dijkstra(cost, a, region)
    ny = walk.shape[1]
    k, route = b[0] * ny + b[1], []
    while k >= 0:
        route.append(divmod(int(k), ny))
        k = prev[k]
    route = np.array(route[::-1], np.float64)
    if len(route) < 2:
        raise ValueError("the scan's free space is a single spot; nowhere to walk")
    # smooth the staircase of cells (moving average, ends fixed), then keep the clearance:
    # a smoothed point that left the walkable cells goes back to its cell's centre
    pts = route.copy()
    w = 3
    for _ in range(2):
        sm = pts.copy()
        for i in range(1, len(pts) - 1):
            sm[i] = pts[max(0, i - w):i + w + 1].mean(0)
        pts = sm
    cells = np.clip(np.floor(pts).astype(int), 0, np.array(walk.shape) - 1)
    off = ~region[cells[:, 0], cells[:, 1]]
    pts[off] = route[off]
    return space.centres(pts)
