"""One compiling child process at a time, in the background, stopped when its caller exits.

Both background compiles of the add-on use it: the simplifier's
(:func:`.warmup.compile_in_background`, ``python -m addon.core.warmup``) and the whole chain's
for this machine's CPU (:func:`.kernel_cache.start_background_compile`). Standard library only.

A caller that ends before it needs the kernels (a mesh or ``.blend`` input, an error, Ctrl-C)
must not leave a compiler running for minutes behind it: the child is stopped at exit. numba
writes each cache file to a temporary name and renames it, so a child stopped mid-compile
leaves no broken entry, and the next one carries on from what it cached.
"""

from __future__ import annotations

import atexit
import subprocess


class BackgroundJob:
    """A child process started by :meth:`start`, kept in :attr:`process` until waited for or
    stopped. Its output is discarded."""

    def __init__(self):
        self.process = None
        self._stop_at_exit = False

    def running(self):
        """The child when it is still running, else None."""
        job = self.process
        return job if job is not None and job.poll() is None else None

    def start(self, argv, env, cwd=None) -> subprocess.Popen:
        """Start ``argv`` (a list) with environment ``env`` in ``cwd`` unless a child still runs;
        returns the running one."""
        job = self.running()
        if job is not None:
            return job
        self.process = subprocess.Popen(argv, cwd=None if cwd is None else str(cwd), env=env,
                                        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL)
        if not self._stop_at_exit:
            atexit.register(self.stop)
            self._stop_at_exit = True
        return self.process

    def wait(self, timeout=None):
        """Wait for the child at most ``timeout`` seconds. None: none was started (or it was
        waited for already); True: it exited 0; False: it failed, or still runs after
        ``timeout`` (it is then left to finish, and kept)."""
        job = self.process
        if job is None:
            return None
        try:
            rc = job.wait(timeout)
        except subprocess.TimeoutExpired:
            return False
        self.process = None
        return rc == 0

    def stop(self, timeout=5.0) -> None:
        """Stop the child if it still runs (terminate, then kill after ``timeout`` seconds)."""
        job, self.process = self.process, None
        if job is None or job.poll() is not None:
            return
        job.terminate()
        try:
            job.wait(timeout)
        except subprocess.TimeoutExpired:
            job.kill()
            job.wait()
