"""E57 output of the simulated scans (pye57): poses, grids and attributes survive the reader."""

import numpy as np
import pytest

pytest.importorskip("pye57")

from addon.core import demo  # noqa: E402
from addon.formats import demo_scan  # noqa: E402
from addon.formats.e57_write import write_e57  # noqa: E402


def test_simulated_scan_round_trips_through_e57(tmp_path):
    from addon.formats import read

    sim = demo.simulate_demo(20_000)
    path = tmp_path / "theatre.e57"
    write_e57(path, sim.scan_set)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["theatre.e57"]   # no partial file
    back = read(str(path))
    assert back.n_points == sim.scan_set.n_points
    for a, b in zip(sim.scan_set.scans, back.scans):
        assert b.name == a.name
        np.testing.assert_allclose(b.pose, a.pose, atol=1e-9)
        assert b.grid_shape == a.grid_shape
        order_a, order_b = np.argsort(a.grid_index), np.argsort(b.grid_index)
        np.testing.assert_array_equal(b.grid_index[order_b], a.grid_index[order_a])
        # float32 local coordinates: micrometres at room ranges.
        np.testing.assert_allclose(back.positions[b.slice][order_b],
                                   sim.scan_set.positions[a.slice][order_a], atol=1e-5)
        np.testing.assert_array_equal(back.colors[b.slice][order_b], sim.scan_set.colors[a.slice][order_a])
        np.testing.assert_allclose(back.intensity[b.slice][order_b],
                                   sim.scan_set.intensity[a.slice][order_a], atol=1e-6)


def test_demo_can_cache_e57(tmp_path):
    path = demo_scan.default_scan_path(tmp_path, n_points=4_000, fmt="e57")
    assert path.endswith(".e57")
    assert demo_scan.default_scan_path(tmp_path, n_points=4_000, fmt="e57") == path


def test_non_rigid_pose_is_refused_and_leaves_no_file(tmp_path):
    sim = demo.simulate_demo(2_000)
    sim.scan_set.scans[1].pose = sim.scan_set.scans[1].pose @ np.diag([2.0, 1, 1, 1])
    path = tmp_path / "bad.e57"
    with pytest.raises(ValueError, match="rigid"):
        write_e57(path, sim.scan_set)
    assert list(tmp_path.iterdir()) == []
