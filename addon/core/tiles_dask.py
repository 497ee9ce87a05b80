"""The tiled site job (:mod:`addon.core.tiles`) on a Dask cluster: one task per tile.

The client splits the scan into a tile folder on a disk every worker sees at the same path (or
is handed a folder split earlier), submits :func:`addon.core.tiles.process_tile` for every tile
and stitches the result files once they are all there, exactly as :func:`~addon.core.tiles.run_tiled`
does on one machine, so the output is the same. A task writes its result atomically under a
name fixed by its tile, so a task lost with its worker (Dask reschedules it) or retried after an
error (``TASK_RETRIES``) simply writes the same file again; nothing half-written is ever read.

Dask (``dask``, ``distributed``) is optional: it is imported inside :func:`run_tiled_on_cluster`
only. ``scheduler`` is ``tcp://host:port`` or ``local:N`` (a local cluster of N processes).
Workers need this Python's packages (numpy, numba) and the ScanReel checkout at the same path
as the client (the task, :mod:`.tiles_task`, is sent to them and puts it on their ``sys.path``), as for the film cluster
(:mod:`addon.blender.film.cluster`).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from . import dask_cluster

TASK_RETRIES = 3
REPO_ROOT = str(Path(__file__).resolve().parents[2])
TASK_FILE = Path(__file__).with_name("tiles_task.py")


def _connect(scheduler: str):
    """``(Client, LocalCluster or None)``; ``local:N`` is N worker processes on 127.0.0.1 (the
    tiles' meshing is numpy and numba work that needs a process each). Raises ``ValueError``."""
    try:
        return dask_cluster.connect(scheduler, processes=True, host="127.0.0.1")
    except ImportError:
        raise ValueError("--scheduler needs Dask: pip install dask distributed (or `make cluster-deps`)") from None


def run_tiled_on_cluster(store, output_folder, scheduler: str, target_ratio: float = 1.0,
                         mesh_options: dict | None = None, method: str = "quadric", progress=None):
    """Run every tile of ``store`` (a :class:`~addon.core.tiles.TileStore`) as a Dask task and stitch.

    output_folder : the tiles' results go to ``output_folder/results`` (kept: a rerun with the
        same folder redoes every tile) and the task log to ``output_folder/tasks.json``.
    progress : callable(str) or None, one line per finished tile with a cluster ETA.

    Returns the :class:`~addon.core.tiles.TiledMesh` of :func:`~addon.core.tiles.stitch` with
    ``tiles`` the task records (tile, worker, host, pid, seconds).
    """
    from . import tiles

    say = progress or (lambda message: None)
    out = Path(output_folder) / "results"
    out.mkdir(parents=True, exist_ok=True)
    client, cluster = _connect(scheduler)
    t0 = time.perf_counter()
    try:
        run_tile = dask_cluster.upload(client, TASK_FILE).run_tile
        keys = store.keys()
        futures = {}
        for key in keys:
            fut = client.submit(run_tile, REPO_ROOT, str(store.folder), key, target_ratio,
                                mesh_options, str(out), method, key=f"scanreel-{tiles.tile_name(key)}-"
                                f"{os.getpid()}-{time.time_ns()}", retries=TASK_RETRIES, pure=False)
            futures[fut] = key
        from distributed import as_completed

        records = []
        for k, fut in enumerate(as_completed(futures), 1):
            if fut.status == "error":
                exc = fut.exception()
                for other in futures:
                    other.cancel()
                raise ValueError(f"{tiles.tile_name(futures[fut])}: task failed after {TASK_RETRIES} "
                                 f"retries: {' '.join(str(exc).split())[:600]}")
            record = fut.result()
            records.append(record)
            elapsed = time.perf_counter() - t0
            eta = elapsed / k * (len(keys) - k)
            say(f"{record['tile']} done by {record['worker'] or record['host']} ({k}/{len(keys)}): "
                f"{record['meshed']:,} -> {record['faces']:,} faces, cluster ETA "
                f"{int(eta // 60)}m{int(eta % 60):02d}s")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    records.sort(key=lambda r: (r["key"][1], r["key"][0]))
    (Path(output_folder) / "tasks.json").write_text(json.dumps(records, indent=1))
    mesh = tiles.stitch([tiles.result_path(store.folder, key, out) for key in keys], target_ratio, method)
    mesh.tiles = records
    mesh.seconds["tiles"] = time.perf_counter() - t0
    return mesh
