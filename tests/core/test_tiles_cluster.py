"""The tiled site job on a Dask cluster: a scheduler and two worker processes on 127.0.0.1,
started and stopped here; the result must equal the single-machine tiled run, and a worker
killed mid-tile must have its tile redone on the other."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.dask_local import LocalDaskCluster, free_port

from addon.core import tiles

pytest.importorskip("distributed")
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
N_POINTS = 150_000
TILE = 6.0
RATIO = 0.2


@pytest.fixture
def dask_cluster(tmp_path):
    # a bare environment path: the workers must find the job without PYTHONPATH
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    cluster = LocalDaskCluster(2, tmp_path, env=env)
    yield cluster
    cluster.close()


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return tiles.split_demo(N_POINTS, tmp_path_factory.mktemp("store") / "tiles", TILE)


@pytest.fixture(scope="module")
def single(store, tmp_path_factory):
    return tiles.run_tiled(store, tmp_path_factory.mktemp("single"), TILE, RATIO)


def _same(a, b):
    np.testing.assert_array_equal(a.triangles, b.triangles)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.birth_vertex, b.birth_vertex)
    np.testing.assert_array_equal(a.attributes["colors"], b.attributes["colors"])


def test_cluster_equals_single_machine(store, single, dask_cluster, tmp_path):
    from addon.core.tiles_dask import run_tiled_on_cluster

    lines = []
    mesh = run_tiled_on_cluster(store, tmp_path / "job", dask_cluster.address, RATIO, progress=lines.append)
    _same(mesh, single)
    records = json.loads((tmp_path / "job" / "tasks.json").read_text())
    assert sorted(r["tile"] for r in records) == sorted(tiles.tile_name(k) for k in store.keys())
    assert {r["worker"] for r in records} == {"w0", "w1"}         # both workers took tiles
    assert len(lines) == len(store.keys()) and "ETA" in lines[-1]


def test_worker_killed_mid_tile_is_redone(store, single, dask_cluster, tmp_path):
    job = tmp_path / "job"
    out = tmp_path / "site.ply"
    cmd = [sys.executable, "-m", "addon.formats.tiled", str(store.folder), str(out), "--ratio", str(RATIO),
           "--work", str(job), "--scheduler", dask_cluster.address]
    client = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    started = job / "results" / "started"
    deadline = time.time() + 300
    victim = None
    while victim is None:
        marks = sorted(started.glob("*.w0.*")) if started.is_dir() else []
        for mark in marks:
            name = mark.name.split(".")[0]
            if not (job / "results" / f"{name}.npz").exists():     # w0 is inside this tile now
                victim = name
                break
        if client.poll() is not None or time.time() > deadline:
            client.kill()
            pytest.fail("no tile was caught running on w0:\n" + client.communicate()[0][-3000:])
        time.sleep(0.05)
    dask_cluster.kill_worker(0)
    try:
        text = client.communicate(timeout=600)[0]
    except subprocess.TimeoutExpired:
        client.kill()
        pytest.fail("the client did not finish after the worker was killed")
    assert client.returncode == 0, text[-3000:]
    records = {r["tile"]: r for r in json.loads((job / "tasks.json").read_text())}
    assert records[victim]["worker"] == "w1"                   # redone on the other worker
    assert list(started.glob(f"{victim}.w1.*"))
    from addon.formats.ply import read_ply

    mesh = read_ply(out)
    np.testing.assert_array_equal(mesh.triangles, single.triangles)
    np.testing.assert_allclose(mesh.positions, single.positions.astype(np.float32), rtol=0, atol=0)
