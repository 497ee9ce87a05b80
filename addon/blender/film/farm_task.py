"""The task a Dask worker runs for a cluster film: one chunk of frames, rendered by a Blender
process that the worker keeps between tasks.

Standard library only, and importable on its own: :mod:`.cluster` sends this file to every
worker (``Client.upload_file``) as the module :data:`MODULE_NAME`, so workers need Dask and
a way to start Blender, not ScanReel or bpy on their Python path.

A worker starts ``render/movie.py --serve`` once (:class:`RenderServer`) and hands it each task
as one JSON line on its stdin; the server loads the film's saved scene on its first task and
keeps it, so a task costs its frames, not a Blender start and a scene load. The server dies
with its worker (``PR_SET_PDEATHSIG``); frames are written and claimed by the server exactly as
by a one-shot ``movie.py`` (a frame is renamed into place whole, or not at all), so a worker
lost mid-frame leaves no partial frame, and Dask's retry elsewhere renders what is missing.
A task that fails or times out ends its server (the retry starts from a fresh one); a server
left idle exits by itself after :data:`IDLE_SECONDS`.

Run as a script, this file is also a cluster client that needs Dask but not bpy: ``python
farm_task.py PLAN.json`` submits the tasks of a plan that Blender's Film panel wrote
(:func:`run_plan`), so the Blender session that asked for the film never blocks on the cluster.
That client's side connects with ``addon/core/dask_cluster.py`` from the same checkout (also
standard library only); the workers' side never imports it.
"""

import collections
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time

#: Lines the server writes on its stdout (see ``cluster.serve``).
READY = "SCANREEL-SERVE-READY"
DONE = "SCANREEL-TASK-DONE "
FAILED = "SCANREEL-TASK-FAILED "

#: A server without a task for this long exits (its worker's next task starts another).
IDLE_SECONDS = 900

#: The module name the workers import this file under (``Client.upload_file``), and the client
#: too: ``dask_cluster.module_name`` reads it from the source, so keep it a plain string.
MODULE_NAME = "scanreel_farm_task"

# This process's servers. Dask's upload_file reloads this module on a worker that has it
# already (importlib.reload runs it again in the same namespace): so does a local cluster's
# worker thread, in the client whose movie.py started servers before Dask was up. A reload must
# not forget running servers, so the state is made only once.
if "_idle" not in globals():
    _idle = []                  # servers waiting for a task, newest last
    _idle_lock = threading.Lock()
    _spawn_requests = queue.Queue()
    _spawner = None
    _warm_threads = {}          # Dask worker address -> its threads (see warm)


def marker(line):
    """``(DONE or FAILED or None, the text after it)`` for one line of a server's output."""
    for kind in (DONE, FAILED):
        at = line.find(kind)
        if at >= 0:
            return kind, line[at + len(kind):]
    return None, line


def _tie_to_parent():
    """In the child, before exec: die with the worker (Linux ``PR_SET_PDEATHSIG``), so a lost
    worker never leaves a render running that nobody waits for."""
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)   # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _spawn_loop():
    while True:
        command, reply = _spawn_requests.get()
        try:
            reply.put(subprocess.Popen(
                command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                text=True, bufsize=1,
                preexec_fn=_tie_to_parent if sys.platform.startswith("linux") else None))
        except Exception as exc:             # noqa: BLE001 - handed to the caller
            reply.put(exc)


def _popen(command):
    """Start ``command`` from one long-lived thread: PR_SET_PDEATHSIG fires when the *thread*
    that started a child ends, and the thread a task runs in may be retired before the worker."""
    global _spawner
    with _idle_lock:
        if _spawner is None or not _spawner.is_alive():
            _spawner = threading.Thread(target=_spawn_loop, name="scanreel-spawner", daemon=True)
            _spawner.start()
    reply = queue.Queue()
    _spawn_requests.put((list(command), reply))
    result = reply.get()
    if isinstance(result, Exception):
        raise result
    return result


class RenderServer:
    """One ``movie.py --serve`` process, its output read line by line on a thread of its own."""

    def __init__(self, prefix):
        self.prefix = tuple(prefix)
        self.proc = _popen(list(prefix) + ["--serve"])
        self.preloaded = None
        self.lines = queue.Queue()
        self.tail = collections.deque(maxlen=30)
        threading.Thread(target=self._pump, name="scanreel-server-output", daemon=True).start()

    def _pump(self):
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))
        self.lines.put(None)

    def alive(self):
        return self.proc.poll() is None

    def _failure(self, what):
        tail = "\n".join(self.tail)[-1500:]
        return RuntimeError(f"render server {what} on {socket.gethostname()}: {tail}")

    def _send(self, doc):
        try:
            self.proc.stdin.write(json.dumps(doc) + "\n")
            self.proc.stdin.flush()
        except OSError:
            self.stop()
            raise self._failure("could not take the task (it has exited)") from None

    def preload(self, task):
        """Have the server load and dress the scene of ``task`` (a task without frames) now,
        while it has nothing to render, so that its first task renders at once. No reply: a
        preload that fails ends the server with a failure line, which the next :meth:`run`
        reports. Returns False when this server has preloaded ``task`` already."""
        if self.preloaded == task:
            return False
        self._send({"preload": task})
        self.preloaded = task
        return True

    def run(self, task, timeout=None):
        """Send one task, wait for its result ``{"rendered": [...], "skipped": [...]}``."""
        self._send(task)
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            try:
                wait = None if deadline is None else max(deadline - time.monotonic(), 0.0)
                line = self.lines.get(timeout=wait)
            except queue.Empty:
                self.stop()
                raise self._failure(f"timed out after {timeout:g} s") from None
            if line is None:
                code = self.proc.wait()
                raise self._failure(f"exited {code}")
            # Blender's own (C) output shares the pipe and may end in a half line: the markers
            # are looked for anywhere in a line, and the server starts them on a fresh one.
            kind, text = marker(line)
            if kind == DONE:
                return json.loads(text)
            if kind == FAILED:
                self.stop()
                raise RuntimeError(f"render task failed on {socket.gethostname()}: {text}")
            self.tail.append(line)

    def stop(self):
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()
                self.proc.wait(10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()


def _take(prefix):
    """An idle live server for ``prefix``, or a new one."""
    prefix = tuple(prefix)
    with _idle_lock:
        for server in reversed(_idle):
            if server.prefix == prefix:
                _idle.remove(server)
                if server.alive():
                    return server
        _idle[:] = [s for s in _idle if s.alive()]
    return RenderServer(prefix)


def _give_back(server):
    if server.alive():
        with _idle_lock:
            _idle.append(server)


def _live_idle(prefix):
    with _idle_lock:
        return [s for s in _idle if s.prefix == prefix and s.alive()]


def start_servers(prefix, n):
    """Start servers for ``prefix`` in this process until ``n`` are idle; returns how many were
    started. ``render/movie.py --scheduler local:N`` calls this first thing, before it imports
    bpy or Dask, so the N Blenders start while the client loads the film; its local workers
    (threads of the same process) then take them."""
    prefix = tuple(prefix)
    started = 0
    for _ in range(max(0, n - len(_live_idle(prefix)))):
        _give_back(RenderServer(prefix))
        started += 1
    return started


async def warm(prefix, preload_task=None, dask_worker=None):
    """Start a server for each thread of this worker unless enough are idle (the client calls
    this while it loads the film, so Blender starts meanwhile), and have the idle ones load the
    scene of ``preload_task`` when given (:func:`preload`). The workers of a local cluster are
    threads of one process and share the idle servers, so each counts its own threads.
    A coroutine, so that ``Client.run`` can start it without waiting; starting the process
    takes milliseconds."""
    threads = getattr(getattr(dask_worker, "state", None), "nthreads", None) or 1
    with _idle_lock:
        _warm_threads[getattr(dask_worker, "address", None)] = threads
        wanted = sum(_warm_threads.values())
    started = start_servers(prefix, wanted) > 0
    if preload_task is not None:
        preload(prefix, preload_task)
    return started


def preload(prefix, task):
    """Have every idle server for ``prefix`` in this process load the scene of ``task`` (see
    :meth:`RenderServer.preload`): the client calls this as soon as it has saved the scene.
    Returns how many servers were asked."""
    n = 0
    for server in _live_idle(tuple(prefix)):
        try:
            n += server.preload(task)
        except RuntimeError:                 # it has exited: the next task starts another
            pass
    return n


def stop_servers():
    """End this worker's idle servers (the client calls this when the film is rendered)."""
    with _idle_lock:
        servers, _idle[:] = list(_idle), []
        _warm_threads.clear()
    for server in servers:
        server.stop()
    return len(servers)


def render_task(prefix, task, timeout=None):
    """Render one task on this worker's server and return what it did.

    ``prefix``: the command that starts ``render/movie.py`` up to its own arguments; ``task``:
    ``{"input": scene.blend, "path": shot.json, "frames": [first, last], "options_file": ...}``.
    Returns ``{"host", "pid" (the worker's), "server_pid" (its Blender's), "seconds",
    "rendered": [frames], "skipped": [frames], "scene_ready"}``; ``scene_ready``: the server had
    the task's scene loaded and dressed before the task came (a preload, or an earlier task of
    the shot). Raises
    ``RuntimeError`` with the end of the server's output when the task fails, so Dask retries it
    (on another worker when this one is gone).
    """
    t0 = time.perf_counter()
    server = _take(prefix)
    done = server.run(task, timeout)
    _give_back(server)
    return {"host": socket.gethostname(), "pid": os.getpid(), "server_pid": server.proc.pid,
            "seconds": time.perf_counter() - t0,
            "rendered": done.get("rendered", []), "skipped": done.get("skipped", []),
            "scene_ready": done.get("scene_ready")}


# --------------------------------------------------------------------------- the client's side

def _dask_cluster():
    """``addon/core/dask_cluster.py`` of this checkout, for the client's side only (a worker
    runs this file without ScanReel on its path, and never needs it)."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    if root not in sys.path:
        sys.path.insert(0, root)
    from addon.core import dask_cluster
    return dask_cluster


def run_plan(plan, out=None):
    """Render a plan's tasks on its cluster, one stdout line per finished task.

    ``plan``: ``{"scheduler", "prefix": [...], "tasks": [{"key", "task"}], "retries",
    "timeout", "preload": the scene part of a task}`` (written by ``cluster.ClusterFilmJob``). Prints ``SCANREEL-TASK-DONE {result}``
    per task (:func:`render_task`'s dict with its ``key``), or one ``SCANREEL-TASK-FAILED
    <message>`` and returns 1 when the cluster cannot be reached or a task fails after its
    retries. Returns 0 when every task is done.
    """
    out = out or sys.stdout
    say = lambda text: print(text, file=out, flush=True)      # noqa: E731
    dask_cluster = _dask_cluster()
    try:
        # Quiet: a local cluster's workers are threads of this process, beside the renders.
        client, cluster = dask_cluster.connect(plan["scheduler"], processes=False, quiet=True)
    except ImportError:
        say(FAILED + "a cluster film needs Dask in this Python: pip install dask distributed")
        return 1
    except dask_cluster.SchedulerError as exc:
        say(FAILED + str(exc))
        return 1
    prefix = list(plan["prefix"])
    try:
        module = dask_cluster.upload(client, __file__, MODULE_NAME)
        # Every worker starts its servers and has them load the saved scene before the first
        # task is submitted (waited for: starting a process takes milliseconds), so each
        # server's first task renders at once, as movie.py --scheduler's do (its preload). A
        # worker that cannot start one is left to its tasks, which fail and retry with the reason.
        client.run(module.warm, prefix, plan.get("preload"), on_error="ignore")
        say(f"cluster {plan['scheduler']}: {len(client.scheduler_info().get('workers', {}))} worker(s), "
            f"{len(plan['tasks'])} task(s)")
        futures = {client.submit(module.render_task, prefix, t["task"], plan.get("timeout"),
                                 key=t["key"], pure=False, retries=int(plan.get("retries", 3))): t["key"]
                   for t in plan["tasks"]}
        from distributed import as_completed
        for fut in as_completed(list(futures)):
            if fut.status == "error":
                for other in futures:
                    other.cancel()
                say(FAILED + " ".join(f"task {futures[fut]} failed after its retries: "
                                      f"{fut.exception()}".split())[:1500])
                return 1
            say(DONE + json.dumps(dict(fut.result(), key=futures[fut])))
        return 0
    finally:
        if cluster is None:
            try:
                client.run(stop_servers)
            except Exception:                  # noqa: BLE001 - best effort while closing
                pass
        client.close()
        if cluster is not None:
            cluster.close()


if __name__ == "__main__":
    with open(sys.argv[1], encoding="utf-8") as f:
        sys.exit(run_plan(json.load(f)))
