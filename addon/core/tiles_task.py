"""The task a Dask worker runs for one tile (standard library only).

:mod:`addon.core.tiles_dask` sends this file to every worker (``Client.upload_file``) and
imports it there as the top-level module ``scanreel_tiles_task``, so the task pickles by
reference to a module the workers have, whatever is on their path; the task then puts the
ScanReel checkout (at the same path on every machine, a shared disk) on ``sys.path`` and runs
:func:`addon.core.tiles.process_tile`.
"""

import os
import sys
import time

#: the name the workers import this file under (:func:`addon.core.dask_cluster.module_name`)
MODULE_NAME = "scanreel_tiles_task"


def run_tile(repo_root, store_folder, key, target_ratio, mesh_options, out_folder, method):
    """Process one tile; returns its record (tile, counts, seconds, host, worker, pid, path)."""
    if repo_root not in sys.path:
        sys.path.insert(0, repo_root)
    from addon.core.tiles import process_tile, tile_name

    try:
        from distributed import get_worker

        worker = str(get_worker().name)
    except (ImportError, ValueError):
        worker = ""
    started = os.path.join(out_folder, "started")
    os.makedirs(started, exist_ok=True)
    # one marker per start: which worker began which tile (a lost task leaves one without result)
    with open(os.path.join(started, f"{tile_name(key)}.{worker or os.getpid()}.{time.time():.3f}"), "w"):
        pass
    r = process_tile(store_folder, key, target_ratio, mesh_options, out_folder, method)
    return {"tile": tile_name(key), "key": list(r.key), "points": r.n_points, "meshed": r.n_meshed,
            "faces": r.n_faces, "seconds": round(r.seconds, 3), "host": r.host, "worker": worker,
            "pid": os.getpid(), "path": r.path}
