"""Accuracy of a reconstruction: distances from a mesh (or points) to a ground-truth mesh.

Works on flat arrays: query points (q, 3) and a reference triangle mesh (positions (n, 3),
triangles (m, 3)); the distances come from :func:`addon.core.distance.point_distances` (uniform
grid of triangle boxes, exact point-to-triangle distance, numba-parallel over queries).

:func:`mesh_accuracy` samples the reconstructed mesh at its vertices and at area-weighted random
points on its triangles (so a triangle that bridges a hole counts, not just its corners) and
reports the mean, RMS, 95th percentile and maximum in millimetres. Coordinates must be in the
same frame: add a Blender object's ``scanreel_offset`` back first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .distance import point_distances, sample_triangles
from .spatial_grid import TriangleGrid, build_grid


@dataclass(frozen=True)
class AccuracyReport:
    """Distance statistics in millimetres over ``n_samples`` sample points."""

    mean_mm: float
    rms_mm: float
    p95_mm: float
    max_mm: float
    n_samples: int

    def __str__(self) -> str:
        return (f"mean {self.mean_mm:.2f} mm, RMS {self.rms_mm:.2f} mm, "
                f"95% {self.p95_mm:.2f} mm, max {self.max_mm:.2f} mm ({self.n_samples} samples)")


def summarize(distances, scale_to_mm: float = 1000.0) -> AccuracyReport:
    """Mean, RMS, 95th percentile and maximum of ``distances`` (q,), converted to mm."""
    d = np.asarray(distances, dtype=np.float64) * scale_to_mm
    if len(d) == 0:
        raise ValueError("no sample points to measure")
    return AccuracyReport(float(d.mean()), float(np.sqrt(np.mean(d * d))),
                          float(np.percentile(d, 95)), float(d.max()), int(len(d)))


def mesh_accuracy(positions, triangles, truth_positions, truth_triangles, *,
                  n_surface_samples: int | None = None, seed: int = 0,
                  units_to_mm: float = 1000.0, grid: TriangleGrid | None = None) -> AccuracyReport:
    """Distance from a reconstructed mesh to the ground-truth mesh, in millimetres.

    Parameters
    ----------
    positions : (n, 3) float, triangles : (m, 3) int
        Reconstructed mesh. ``triangles`` may have zero rows (a point cloud: vertices only).
    truth_positions : (n', 3) float, truth_triangles : (m', 3) int
        Ground truth, same frame and units.
    n_surface_samples : int, optional
        Random points on the reconstruction's triangles added to its vertices (default: as many
        as vertices, at most 2 M).
    seed : int
        For the surface samples.
    units_to_mm : float
        1000 for metres.
    grid : TriangleGrid, optional
        The ground truth already binned with :func:`~addon.core.spatial_grid.build_grid`.

    Returns
    -------
    AccuracyReport
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(triangles) and (triangles.min() < 0 or triangles.max() >= len(positions)):
        raise ValueError(f"reconstructed triangles index outside 0..{len(positions) - 1}")
    if n_surface_samples is None:
        n_surface_samples = min(len(positions), 2_000_000) if len(triangles) else 0
    samples = sample_triangles(positions, triangles, n_surface_samples, np.random.default_rng(seed))
    corners = positions[np.unique(triangles)] if len(triangles) else positions
    queries = np.concatenate([corners, samples])
    if grid is None:
        grid = build_grid(truth_positions, truth_triangles)
    return summarize(point_distances(queries, grid=grid), units_to_mm)
