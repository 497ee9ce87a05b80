"""The seam check: does a tiled mesh look, along its tile borders, like it does everywhere else?

A tiled job (:func:`addon.core.tiles.run_tiled`) cuts the scan on the lines of its
:class:`~addon.core.tiles.TileGrid` and stitches the tiles back; a seam would show along those
lines as a crack (open edges where the two sides did not meet), a fold (edges with more than two
faces where both sides meshed the same gap), a doubled face, or a strip of faces denser than the
rest (the locked cut never simplified). :func:`seam_check` counts each of these in a band around
the inner border lines and away from them, per square metre of surface, so the two can be
compared: "no visible seams" means the band's rates are those of the rest, and those of a band
along lines midway between the borders (:func:`control_grid`), where no tile was cut.

A surface that lies *in* a border plane (a wall on a grid line: buildings and the demo theatre
stand on round coordinates, and a streamed file's grid starts on multiples of the tile size) is
in the band over its whole area, though the cut does not cross it; its faces go to a region of
their own, ``along``, so that the band holds the surfaces the cut runs across.

Every figure is on the mesh as it is (vertex indices), except ``coincident_vertices`` (vertices at
the very same position as another: a seam whose sides were not merged would show there too, but the
simplifier's fan split makes some everywhere) and ``duplicate_faces``, which counts faces whose
three corner *positions* repeat another face's, so it sees doubled faces whether or not their
vertices were merged.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .store import TileGrid

#: The default band's half-width in median edge lengths: a seam's defects are on the triangles
#: that cross the cut line (centroids within about one edge of it); three edges leave room for the
#: few rings of faces around the cut that the seam pass or a conflict at the cut changes.
BAND_EDGES = 3.0
#: A face in the band whose unit normal has at least this component across its nearest border
#: line (the line's own axis) lies in the border plane rather than across it: 30 degrees or less
#: from the plane.
ALONG_COS = float(np.cos(np.radians(30.0)))
_BLOCK = 1 << 20
_FIGURES = ("faces", "open_edges", "nonmanifold_edges", "duplicate_faces", "coincident_vertices")
_REGIONS = ("band", "along", "away")


@dataclass
class RegionStats:
    """Counts in one region (the border band, or away from it); ``area`` in m² of surface."""

    area: float = 0.0
    faces: int = 0
    edges: int = 0
    open_edges: int = 0
    nonmanifold_edges: int = 0
    duplicate_faces: int = 0
    coincident_vertices: int = 0

    def per_m2(self, name: str) -> float:
        return getattr(self, name) / self.area if self.area > 0 else float("nan")


@dataclass
class SeamReport:
    """What :func:`seam_check` found: the counts of ``band`` (surfaces the border lines cross,
    within ``band_width`` of one), ``along`` (surfaces in the band that lie in a border plane) and
    ``away`` (the rest).

    band_width : half-width of the band in metres (x or y distance to an inner border line).
    border_length : metres of inner border line within the mesh's x/y extent.
    median_edge : the mesh's median edge length in metres.
    """

    band_width: float
    border_length: float
    median_edge: float
    band: RegionStats = field(default_factory=RegionStats)
    along: RegionStats = field(default_factory=RegionStats)
    away: RegionStats = field(default_factory=RegionStats)

    def ratio(self, name: str) -> float:
        """The band's rate per m² over the rest's (1 = the borders look like the rest).

        nan when neither region has any; inf when only the band has some."""
        a, b = self.band.per_m2(name), self.away.per_m2(name)
        if not (np.isfinite(a) and np.isfinite(b)) or (a == 0 and b == 0):
            return float("nan")
        return a / b if b > 0 else float("inf")

    def per_metre(self, name: str) -> float:
        """The band's count per metre of border."""
        return getattr(self.band, name) / self.border_length if self.border_length > 0 else float("nan")

    def lines(self) -> list[str]:
        """A small table: each figure in the band, along and away, per m² in the band and away,
        their ratio, and per metre of border in the band."""
        out = [f"band: {self.band_width:.3f} m either side of {self.border_length:.1f} m of inner tile border "
               f"(median edge {1000 * self.median_edge:.1f} mm); surface {self.band.area:.1f} m² across the "
               f"band, {self.along.area:.1f} m² along it (in a border plane), {self.away.area:.1f} m² away",
               f"{'':20s} {'band':>10s} {'along':>9s} {'away':>10s} {'band /m²':>10s} {'away /m²':>10s} "
               f"{'ratio':>7s} {'band /m':>9s}"]
        for name in _FIGURES:
            out.append(f"{name:20s} {getattr(self.band, name):10,d} {getattr(self.along, name):9,d} "
                       f"{getattr(self.away, name):10,d} {self.band.per_m2(name):10.4g} "
                       f"{self.away.per_m2(name):10.4g} {self.ratio(name):7.3g} {self.per_metre(name):9.4g}")
        return out


def border_distance(xy: np.ndarray, grid: TileGrid) -> np.ndarray:
    """(k,) float64: the x or y distance of each point ``xy`` (k, 2+) to the nearest *inner* border
    line of ``grid`` (the outer cells reach to infinity, so their outer edges are no borders); inf
    for a grid of one cell."""
    dx, dy = _axis_distances(xy, grid)
    return np.minimum(dx, dy)


def _axis_distances(xy, grid: TileGrid):
    """(k,) x distance to the nearest inner line x = const and (k,) y distance to the nearest y = const."""
    out = []
    for axis, origin, n in ((0, grid.x0, grid.nx), (1, grid.y0, grid.ny)):
        if n < 2:
            out.append(np.full(len(xy), np.inf))
            continue
        k = np.clip(np.rint((xy[:, axis] - origin) / grid.size), 1, n - 1)
        out.append(np.abs(xy[:, axis] - (origin + k * grid.size)))
    return out


def control_grid(grid: TileGrid) -> TileGrid:
    """The grid shifted by half a cell in x and y: its inner lines run midway between the tile
    borders, where no tile was cut. :func:`seam_check` against it gives the rates of a band of the
    same width on the same mesh that is no seam (a scene's own holes and detail are not uniform,
    so "away from the borders" alone can differ from a band for reasons of its own)."""
    return TileGrid(grid.x0 + grid.size / 2, grid.y0 + grid.size / 2, grid.size, grid.nx, grid.ny)


def seam_check(positions, triangles, grid: TileGrid, band_width: float | None = None) -> SeamReport:
    """Count open and non-manifold edges, doubled faces and coincident vertices near the tile
    borders of ``grid`` and away from them.

    Parameters
    ----------
    positions : (n, 3) float
    triangles : (m, 3) int
    grid : the tile grid the mesh was made on (a tile store's ``grid``)
    band_width : half-width of the border band in metres; default ``BAND_EDGES`` median edges

    A face is in the band when its centroid is, and ``along`` instead when it also lies in its
    nearest border plane (:data:`ALONG_COS`); an edge counts in the region of (one of) its faces,
    a vertex in that of one of its faces; face areas give each region's surface. Memory: about
    150 bytes a face and 80 a vertex (the edge codes and their sort, the corner positions' sort);
    16 M faces took 3.7 GB of peak RSS with the mesh read from its PLY.
    """
    positions = np.ascontiguousarray(positions, np.float64)
    triangles = np.asarray(triangles, np.int64)
    if positions.ndim != 2 or positions.shape[1] != 3 or triangles.ndim != 2 or triangles.shape[1] != 3:
        raise ValueError(f"seam check: positions must be (n, 3) and triangles (m, 3), got "
                         f"{positions.shape} and {triangles.shape}")
    if len(triangles) == 0:
        raise ValueError("seam check: the mesh has no faces")
    n = len(positions)
    if triangles.min() < 0 or triangles.max() >= n:
        raise ValueError(f"seam check: a triangle's corner is not one of the {n:,} vertices")
    # every edge once per face that has it, as one int64 code of its two sorted corners
    code = np.empty(3 * len(triangles), np.int64)
    for k in range(3):
        a, b = triangles[:, k], triangles[:, (k + 1) % 3]
        code[k::3] = np.minimum(a, b) * n + np.maximum(a, b)
    order = np.argsort(code, kind="stable")
    code = code[order]
    starts = np.flatnonzero(np.r_[True, code[1:] != code[:-1]])
    counts = np.diff(np.r_[starts, len(code)])
    edges = code[starts]
    edge_face = order[starts] // 3                   # a face of each edge (the lowest numbered)
    del code, starts, order
    v0, v1 = np.divmod(edges, n)
    del edges
    # edge lengths, faces' areas and centroids a block at a time: (k, 3, 3) corner arrays of a
    # whole 16 M-face mesh would take more than the rest of the check together
    lengths = np.concatenate([np.linalg.norm(positions[v0[a:a + _BLOCK]] - positions[v1[a:a + _BLOCK]], axis=1)
                              for a in range(0, len(v0), _BLOCK)])
    median_edge = float(np.median(lengths))
    del lengths, v0, v1
    width = float(band_width) if band_width is not None else BAND_EDGES * median_edge
    if not (width > 0 and np.isfinite(width)):
        raise ValueError(f"seam check: the band width must be a positive number of metres, got {width}")
    area = np.empty(len(triangles))
    # 0 band, 1 along, 2 away (the order of _REGIONS)
    face_region = np.empty(len(triangles), np.int8)
    for a in range(0, len(triangles), _BLOCK):
        corners = positions[triangles[a:a + _BLOCK]]                       # (k, 3, 3)
        cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        double_area = np.linalg.norm(cross, axis=1)
        area[a:a + _BLOCK] = 0.5 * double_area
        dx, dy = _axis_distances(corners.mean(axis=1)[:, :2], grid)
        across = np.abs(np.where(dx <= dy, cross[:, 0], cross[:, 1]))   # the normal across the nearest line
        along = (double_area > 0) & (across >= ALONG_COS * double_area)
        face_region[a:a + _BLOCK] = np.where(np.minimum(dx, dy) <= width, np.where(along, 1, 0), 2)
    del corners, cross
    # vertices at one position are one "place": a face is doubled when its corner places repeat
    # (a lexsort of the coordinates: numpy's unique on rows of bytes sorts several times slower)
    by_position = np.lexsort((positions[:, 2], positions[:, 1], positions[:, 0]))
    sorted_positions = positions[by_position]
    new_place = np.r_[True, (sorted_positions[1:] != sorted_positions[:-1]).any(axis=1)]
    del sorted_positions
    place = np.empty(n, np.int64)
    place[by_position] = np.cumsum(new_place) - 1
    # each group of coincident vertices counts all but its first
    coincident = np.empty(n, bool)
    coincident[by_position] = ~new_place
    del by_position, new_place
    # a vertex's region is one of its faces' (a vertex of no face: band or away by its position)
    vertex_region = np.where(border_distance(positions[:, :2], grid) <= width, 0, 2).astype(np.int8)
    vertex_region[triangles.ravel()] = np.repeat(face_region, 3)
    corner_places = np.sort(place[triangles], axis=1)
    del place
    # two places of at most n in one int64 code (n² < 2^63 for n < 3e9), the third a second key
    order = np.lexsort((corner_places[:, 2], corner_places[:, 0] * n + corner_places[:, 1]))
    sorted_places = corner_places[order]
    doubled = np.zeros(len(triangles), bool)
    doubled[order[1:]] = (sorted_places[1:] == sorted_places[:-1]).all(axis=1)
    del sorted_places, corner_places, order

    lo, hi = positions[:, :2].min(axis=0), positions[:, :2].max(axis=0)
    border_length = 0.0
    for axis, origin, cells in ((0, grid.x0, grid.nx), (1, grid.y0, grid.ny)):
        lines = origin + grid.size * np.arange(1, cells)
        inside = (lines > lo[axis]) & (lines < hi[axis])
        border_length += float(inside.sum()) * float(hi[1 - axis] - lo[1 - axis])

    report = SeamReport(width, border_length, median_edge)
    edge_region = face_region[edge_face]
    for k, name in enumerate(_REGIONS):
        region = getattr(report, name)
        e_sel, f_sel, v_sel = edge_region == k, face_region == k, vertex_region == k
        region.area = float(area[f_sel].sum())
        region.faces = int(f_sel.sum())
        region.edges = int(e_sel.sum())
        region.open_edges = int((counts[e_sel] == 1).sum())
        region.nonmanifold_edges = int((counts[e_sel] > 2).sum())
        region.duplicate_faces = int(doubled[f_sel].sum())
        region.coincident_vertices = int(coincident[v_sel].sum())
    return report
