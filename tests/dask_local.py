"""A real local Dask cluster for the cluster tests: ``dask scheduler`` and N ``dask worker``
processes on 127.0.0.1 (no nanny, so a killed worker stays dead), each in a process group of its
own so a test can kill one with everything it started. Shared by the tiled-job tests
(``tests/core/test_tiles_cluster.py``) and the film tests (``tests/render/test_cluster.py``)."""

import os
import signal
import socket
import subprocess
import sys
import time


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalDaskCluster:
    """Start the scheduler and ``n_workers`` one-thread workers; their output goes to
    ``tmp_path/dask.log``. Workers start in ``/`` (they must not need the checkout on their path),
    with the environment given (default: this process's)."""

    def __init__(self, n_workers, tmp_path, env=None):
        self.address = f"tcp://127.0.0.1:{free_port()}"
        self.log = tmp_path / "dask.log"
        self._log = open(self.log, "w")
        port = self.address.rsplit(":", 1)[1]
        self._env = env
        self.scheduler = self._start([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host",
                                      "127.0.0.1", "--port", port, "--no-dashboard"])
        self.workers = [self._start([sys.executable, "-m", "distributed.cli.dask_worker", self.address,
                                     "--nthreads", "1", "--no-nanny", "--no-dashboard", "--name", f"w{i}",
                                     "--local-directory", str(tmp_path / f"w{i}")])
                        for i in range(n_workers)]
        self._wait_for_workers(n_workers)

    def _start(self, cmd):
        return subprocess.Popen(cmd, cwd="/", env=self._env, stdout=self._log, stderr=subprocess.STDOUT,
                                start_new_session=True)

    def _wait_for_workers(self, n, timeout=120):
        from distributed import Client

        deadline = time.time() + timeout
        while True:
            try:
                with Client(self.address, timeout="5s") as c:
                    c.wait_for_workers(n, timeout=max(1, deadline - time.time()))
                    return
            except (OSError, TimeoutError):
                if time.time() > deadline:
                    self.close()
                    raise RuntimeError("Dask cluster did not start:\n" + self.log.read_text()[-3000:])
                time.sleep(1)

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
