"""The task a Dask worker runs for a cluster film: one chunk of frames in a fresh process.

Standard library only, and importable on its own: :mod:`.cluster` sends this file to every
worker (``Client.upload_file``) as the module ``scanreel_farm_task``, so workers need Dask and
a way to start Blender, not ScanReel or bpy on their Python path.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time


def _tie_to_parent():
    """In the child, before exec: die with the worker (Linux ``PR_SET_PDEATHSIG``), so a lost
    worker never leaves a render running that nobody waits for."""
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)   # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def render_chunk(command, timeout=None):
    """Run one task's render command and return what it did.

    ``command``: the ``render/movie.py`` command line (a list of str) without ``--report``.
    Returns ``{"host", "pid", "seconds", "rendered": [frames], "skipped": [frames]}`` from the
    child's ``--report`` file. Raises ``RuntimeError`` with the end of the child's output when it
    fails, so Dask retries the task (on another worker when this one is gone).
    """
    fd, report_file = tempfile.mkstemp(prefix="scanreel-task-", suffix=".json")
    os.close(fd)
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(list(command) + ["--report", report_file], capture_output=True,
                              text=True, timeout=timeout,
                              preexec_fn=_tie_to_parent if sys.platform.startswith("linux") else None)
        if proc.returncode != 0:
            tail = (proc.stderr.strip() or proc.stdout.strip())[-1500:]
            raise RuntimeError(f"render task exited {proc.returncode} on {socket.gethostname()}: {tail}")
        with open(report_file, encoding="utf-8") as f:
            done = json.load(f)
    finally:
        try:
            os.unlink(report_file)
        except OSError:
            pass
    return {"host": socket.gethostname(), "pid": os.getpid(), "seconds": time.perf_counter() - t0,
            "rendered": done.get("rendered", []), "skipped": done.get("skipped", [])}
