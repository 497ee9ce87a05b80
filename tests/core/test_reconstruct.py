"""The scan -> mesh -> simplified mesh chain shared by the film and the operators."""

import numpy as np
import pytest

from addon.core.reconstruct import reconstruct
from addon.core.scanmesh import mesh_scan_set
from addon.core.scanset import ScanSet


def _terrain(n=40):
    x, y = np.meshgrid(np.linspace(0, 4, n), np.linspace(0, 3, n))
    rng = np.random.default_rng(1)
    x = x + rng.uniform(-0.01, 0.01, x.shape)
    z = 0.2 * np.sin(x) * np.cos(y)
    points = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    colors = (rng.uniform(0, 255, (len(points), 3))).astype(np.uint8)
    intensity = np.linspace(0, 1, len(points), dtype=np.float32)
    return ScanSet(points, colors, intensity, None)


def test_reconstruct_raw_mesh_matches_mesh_scan_set_and_carries_attributes():
    scan_set = _terrain()
    rec = reconstruct(scan_set, 1.0)
    positions, triangles, birth = mesh_scan_set(scan_set)[:3]
    np.testing.assert_array_equal(rec.triangles, triangles)
    np.testing.assert_array_equal(rec.birth_vertex, birth)
    np.testing.assert_array_equal(rec.attributes["colors"], scan_set.colors[birth])
    np.testing.assert_array_equal(rec.attributes["intensity"], scan_set.intensity[birth])
    assert rec.n_meshed == len(triangles)


def test_reconstruct_simplifies_and_birth_maps_back_to_the_scan():
    scan_set = _terrain()
    lines = []
    rec = reconstruct(scan_set, 0.25, name="terrain", progress=lines.append)
    assert len(rec.triangles) <= 0.3 * rec.n_meshed
    # each vertex stays near the scan point it was born from and carries that point's attributes
    assert np.abs(rec.positions - scan_set.positions[rec.birth_vertex]).max() < 0.5
    np.testing.assert_array_equal(rec.attributes["colors"], scan_set.colors[rec.birth_vertex])
    assert lines[0].startswith("meshed terrain:") and lines[1].startswith("simplified terrain:")


def test_reconstruct_rejects_a_bad_ratio():
    with pytest.raises(ValueError, match="target ratio"):
        reconstruct(_terrain(10), 0.0)


def test_reconstruct_waits_for_a_background_compile_before_simplifying(monkeypatch):
    """render/movie.py starts the simplifier's compile in a child process before it reads and
    meshes; reconstruct() waits for that child before the first simplification (so it loads
    the kernels from the cache instead of compiling them again), and only when it simplifies."""
    import subprocess
    import sys

    from addon.core import warmup

    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.5)"])
    monkeypatch.setattr(warmup.BACKGROUND, "process", child)
    reconstruct(_terrain(), 1.0)                 # no simplification: nothing waited for
    assert warmup.BACKGROUND.process is child
    reconstruct(_terrain(), 0.25)
    assert child.returncode == 0 and warmup.BACKGROUND.process is None
