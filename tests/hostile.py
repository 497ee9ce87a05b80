"""Read hostile files in a sandbox: a worker subprocess with bounded memory and a time limit.

Tests import :class:`Sandbox` (``from tests.hostile import Sandbox``). The worker process
imports the readers and warms them up on real files once; then its address space may grow by
only ``limit_mb`` (``RLIMIT_AS``), and a read that takes more than ``timeout`` seconds gets the
worker killed (and a fresh one started). (Not a fork per file: forking a process that runs
library threads can deadlock the child.) So a memory bomb is reported (``MemoryError``, or the peak resident
memory) instead of taking the machine, and a hang is reported instead of stalling the run.

Each read answers a dict::

    {"outcome": "ok" | "error" | "timeout" | "crash", "type": exception class name,
     "message": str, "is_value_error": bool, "seconds": float, "peak_mb": float}

``peak_mb`` is the peak resident memory during the read above what the worker held before it.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_WORKER = r'''
import json, os, resource, signal, sys, time, traceback
# answers go to the original stdout only; anything a library prints goes to stderr
answers = os.fdopen(os.dup(1), "w")
os.dup2(2, 1)
sys.stdout = sys.stderr
sys.path.insert(0, ROOT)
import numpy as np
from addon import formats
from addon.core import camera_path

def read(kind, path):
    if kind == "camera_path":
        return camera_path.sample_path(camera_path.read_path(path)).frames.shape
    return formats.read(path).n_points

for kind, path in json.loads(sys.argv[1]):          # warm-up: compile and import everything
    read(kind, path)

def rss_mb():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

def vm_bytes():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0

limit_mb = float(sys.argv[2])
# Every later read may grow the address space by limit_mb at most: a bomb fails with MemoryError.
room = vm_bytes() + int(limit_mb * 2 ** 20)
resource.setrlimit(resource.RLIMIT_AS, (room, room))
print("ready", file=answers, flush=True)
for line in sys.stdin:
    kind, path = json.loads(line)
    try:                           # reset the high-water mark to what is held now (Linux 4.0+)
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass
    base = rss_mb()
    t0 = time.perf_counter()
    out = {"outcome": "ok", "type": "", "message": "", "is_value_error": False}
    try:
        out["message"] = str(read(kind, path))
    except BaseException as exc:
        out = {"outcome": "error", "type": type(exc).__name__, "message": str(exc)[:500],
               "is_value_error": isinstance(exc, ValueError)}
        if not isinstance(exc, ValueError):
            out["traceback"] = traceback.format_exc()[-1500:]
    out["seconds"] = time.perf_counter() - t0
    out["peak_mb"] = max(rss_mb() - base, 0.0)
    print(json.dumps(out), file=answers, flush=True)
'''


class Sandbox:
    """A worker process that reads files in forked, memory-limited children.

    Parameters
    ----------
    warm_up : list of (kind, path)
        Valid files read once before any hostile one (``kind`` is ``"scan"`` or
        ``"camera_path"``), so compiled kernels and imported libraries are not counted.
    limit_mb : float
        Address space each read may add (``RLIMIT_AS``).
    timeout : float
        Seconds one read may take before it is killed.
    """

    def __init__(self, warm_up, limit_mb=400.0, timeout=30.0):
        self.args = [sys.executable, "-c", _WORKER.replace("ROOT", repr(str(ROOT)), 1),
                     json.dumps([[k, str(p)] for k, p in warm_up]), str(limit_mb)]
        self.timeout = timeout
        self._start()

    def _start(self):
        self.proc = subprocess.Popen(self.args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     text=True, cwd=ROOT)
        line = self.proc.stdout.readline()
        if line.strip() != "ready":
            self.close()
            raise RuntimeError(f"sandbox worker did not start: {line!r}")

    def read(self, path, kind="scan") -> dict:
        import select

        self.proc.stdin.write(json.dumps([kind, str(path)]) + "\n")
        self.proc.stdin.flush()
        ready, _, _ = select.select([self.proc.stdout], [], [], self.timeout)
        line = self.proc.stdout.readline() if ready else ""
        if line:
            return json.loads(line)
        # hung (or died): report it, and start a fresh worker for the next file
        outcome = "timeout" if ready == [] else "crash"
        self.proc.kill()
        self.proc.wait()
        self._start()
        return {"outcome": outcome, "type": "", "message": "", "is_value_error": False,
                "seconds": self.timeout, "peak_mb": 0.0}

    def close(self):
        if self.proc.poll() is None:
            self.proc.stdin.close()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
