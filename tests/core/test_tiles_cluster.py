"""The tiled site job on a Dask cluster: a scheduler and two worker processes on 127.0.0.1,
started and stopped here; the result must equal the single-machine tiled run, and a worker
killed mid-tile must have its tile redone on the other."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from addon.core import tiles

pytest.importorskip("distributed")
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
N_POINTS = 150_000
TILE = 6.0
RATIO = 0.2


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalDaskCluster:
    """``dask scheduler`` and N ``dask worker`` processes (no nanny: a killed worker stays dead),
    each in its own process group, started outside the checkout with a bare environment path."""

    def __init__(self, n_workers, tmp_path):
        self.address = f"tcp://127.0.0.1:{_free_port()}"
        self.log = tmp_path / "dask.log"
        self._log = open(self.log, "w")
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        port = self.address.rsplit(":", 1)[1]
        self.scheduler = self._start([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host",
                                      "127.0.0.1", "--port", port, "--no-dashboard"], env)
        self.workers = [self._start([sys.executable, "-m", "distributed.cli.dask_worker", self.address,
                                     "--nthreads", "1", "--no-nanny", "--no-dashboard", "--name", f"w{i}",
                                     "--local-directory", str(tmp_path / f"w{i}")], env)
                        for i in range(n_workers)]
        from distributed import Client

        deadline = time.time() + 120
        while True:
            try:
                with Client(self.address, timeout="5s") as c:
                    c.wait_for_workers(n_workers, timeout=max(1, deadline - time.time()))
                    return
            except (OSError, TimeoutError):
                if time.time() > deadline:
                    raise RuntimeError("Dask cluster did not start:\n" + self.log.read_text()[-3000:])
                time.sleep(1)

    def _start(self, cmd, env):
        return subprocess.Popen(cmd, cwd="/", env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                start_new_session=True)

    def kill_worker(self, i):
        os.killpg(self.workers[i].pid, signal.SIGKILL)
        self.workers[i].wait(30)

    def close(self):
        for p in self.workers + [self.scheduler]:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                    p.wait(20)
                except (ProcessLookupError, subprocess.TimeoutExpired):
                    os.killpg(p.pid, signal.SIGKILL)
        self._log.close()


@pytest.fixture
def dask_cluster(tmp_path):
    cluster = LocalDaskCluster(2, tmp_path)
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
