"""Point spacing: exact on structured grids, the nearest-neighbour median otherwise."""

import numpy as np
import pytest

from addon.core.scanset import Scan
from addon.core.spacing import estimate_spacing, nearest_neighbour_spacing
from tests.meshes import grid


def plane_grid(n=300, step=0.02):
    """(n * n, 3) points ``step`` apart on a flat square (the vertices of :func:`tests.meshes.grid`)."""
    return grid(n, lo=0.0, hi=(n - 1) * step)[0]


def test_unstructured_points_use_the_nearest_neighbour_median():
    pts = plane_grid()
    assert estimate_spacing(pts) == pytest.approx(0.02, rel=0.25)
    assert estimate_spacing(pts) == nearest_neighbour_spacing(pts)
    assert estimate_spacing(pts[:1]) == 0.0
    assert estimate_spacing(np.zeros((5, 3))) == 0.0


def test_structured_station_is_measured_on_its_grid():
    n = 50
    pts = plane_grid(n, 0.01)
    pts[:, 1] *= 3.0                                   # rows 3 cm apart, columns 1 cm
    scan = Scan("s", np.eye(4), np.zeros(3), 0, len(pts), (n, n), np.arange(len(pts)))
    assert estimate_spacing(pts, [scan]) == pytest.approx(0.01)
