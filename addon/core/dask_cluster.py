"""Connecting to a Dask cluster and sending it a task file: what the tiled site job
(:mod:`.tiles_dask`) and the cluster film (``addon/blender/film/cluster.py`` and its
stand-alone client ``farm_task.py``) share.

Standard library only at import time: Dask (``dask``, ``distributed``) is optional and imported
inside :func:`connect`, and bpy is never needed, so ``farm_task.py`` (run as a plain script by
the Film panel) can use this module as well as the core.

A task file is a standard-library module that the client sends to every worker
(``Client.upload_file``) under a top-level name of its own, so that a worker can run it without
ScanReel on its path; the client imports the same file under the same name
(:func:`import_file`), so that the functions it submits pickle by that name. The file declares
that name itself, as a string constant ``MODULE_NAME`` (:func:`module_name`), so everyone who
sends or imports it uses the one name.
"""

from __future__ import annotations

import ast
import importlib.util
import os
import shutil
import sys
import tempfile
from contextlib import nullcontext

#: Dask's periodic work in a process that renders, or waits beside a render, on the same cores.
#: With Dask's defaults an idle worker wakes about 120 times a second (its profiler samples every
#: thread each 10 ms, the event loop's tick every 20 ms, the memory monitor every 100 ms) and
#: takes about 7 % of a core; with these, 10 times a second and under 1 %. What they turn off is
#: what the film does not use: the dashboard's profile and system plots (it has no dashboard),
#: the warning about a blocked event loop; memory is still watched, each second (a film task holds
#: almost none: its frames are rendered by a Blender process of its own). The same settings
#: as environment variables, for ``dask worker`` on a render machine: :func:`quiet_environment`.
QUIET_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
}


class SchedulerError(ValueError):
    """The scheduler cannot be reached, or ``local:N`` is malformed."""


def quiet_environment() -> dict:
    """:data:`QUIET_CONFIG` as ``DASK_...`` environment variables (for ``dask worker``)."""
    return {"DASK_" + key.upper().replace(".", "__").replace("-", "_"): str(value)
            for key, value in QUIET_CONFIG.items()}


def local_workers(scheduler: str) -> int | None:
    """N of ``local:N``, or None for a scheduler address. Raises :class:`SchedulerError`
    unless N is a whole number >= 1."""
    if not scheduler.startswith("local:"):
        return None
    text = scheduler.split(":", 1)[1]
    if not text.isdigit() or int(text) < 1:
        raise SchedulerError(f"scheduler {scheduler!r}: expected local:N with N >= 1 workers")
    return int(text)


def connect(scheduler: str, processes: bool, quiet: bool = False, host: str | None = None):
    """``(Client, LocalCluster or None)`` for a Dask address or ``local:N``.

    ``local:N`` starts a local cluster of N workers with one thread each: worker processes
    (``processes=True``) or threads of this process, listening on ``host`` when given.
    ``quiet``: this process's Dask objects use :data:`QUIET_CONFIG` (set only while they are
    made; nothing else in the process changes). Raises ``ImportError`` without Dask and
    :class:`SchedulerError` for a malformed ``local:N`` or an unreachable scheduler.
    """
    n = local_workers(scheduler)
    import dask
    from distributed import Client, LocalCluster

    with dask.config.set(QUIET_CONFIG) if quiet else nullcontext():
        if n is not None:
            kwargs = {"host": host} if host else {}
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=processes,
                                   dashboard_address=None, **kwargs)
            return Client(cluster), cluster
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise SchedulerError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None


def module_name(path) -> str:
    """The top-level module name the task file ``path`` declares: its module-level
    ``MODULE_NAME = "..."`` (read from the source, without running it). Raises ValueError
    naming the file when there is none."""
    tree = ast.parse(open(path, encoding="utf-8").read(), os.fspath(path))
    for node in tree.body:
        if (isinstance(node, ast.Assign) and len(node.targets) == 1
                and isinstance(node.targets[0], ast.Name) and node.targets[0].id == "MODULE_NAME"
                and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)):
            return node.value.value
    raise ValueError(f"{os.fspath(path)}: a task file declares its module name as "
                     f"MODULE_NAME = \"...\" at module level; none found")


def import_file(path, name: str | None = None):
    """The module in file ``path`` imported as the top-level module ``name`` (default: the one
    the file declares, :func:`module_name`), once per process: the one in ``sys.modules`` when
    it is there already."""
    name = module_name(path) if name is None else name
    module = sys.modules.get(name)
    if module is None:
        spec = importlib.util.spec_from_file_location(name, os.fspath(path))
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        sys.modules[name] = module
    return module


def upload(client, path, name: str | None = None):
    """Send the file ``path`` to every worker of ``client`` as the module ``name`` (default: the
    one the file declares, :func:`module_name`; workers that join later get it too); returns
    that module imported here (:func:`import_file`)."""
    name = module_name(path) if name is None else name
    with tempfile.TemporaryDirectory() as tmp:
        copy = os.path.join(tmp, name + ".py")
        shutil.copyfile(path, copy)
        client.upload_file(copy)
    return import_file(path, name)
