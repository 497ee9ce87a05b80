"""Benchmark: PTS parsing against pandas' C reader, peak memory, and import into Blender.

Run as a plain script (never part of CI):

    .venv/bin/python tests/bench/bench_import.py            # 2 M and 12 M points
    .venv/bin/python tests/bench/bench_import.py --sizes 2  # quick

For each size it writes a PTS file ``x y z intensity r g b`` (Leica layout, %.6f coordinates) in a
temporary folder, then times in fresh subprocesses, side by side in the same run:

* the raw bytes (``f.read()`` in 16 MiB chunks), the ceiling;
* ``pandas.read_csv(engine='c')``, the peer to match;
* ``addon.formats.read`` (our chunked numba parser), with its peak RSS growth (VmHWM after the
  read minus VmRSS before it, the high-water mark reset through ``/proc/self/clear_refs``)
  against the size of the arrays it returns (pandas measured the same way);
* Blender (bpy module): the bare attribute-API floor (one ``foreach_set`` each for ``position``,
  ``Col`` and ``intensity`` on a fresh vertex-only mesh) against ``create_scan_objects`` on the same
  arrays (recentring, custom properties, empty, linking).

Each timing is the best of ``--repeat`` runs; ratios are printed (>1 means we are faster for the
parse, <1.3 is the goal for Blender).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

UNIQUE_ROWS = 1_000_000


def make_pts(path: Path, n_points: int) -> int:
    """Write an n-point PTS file; 1 M unique rows repeated (parsing cost does not depend on it)."""
    import numpy as np

    from addon.formats.text import format_rows

    rng = np.random.default_rng(0)
    k = min(n_points, UNIQUE_ROWS)
    xyz = rng.uniform(-50, 50, (k, 3))
    rows = np.column_stack([xyz, rng.integers(-2048, 2048, k), rng.integers(0, 256, (k, 3))])
    block = format_rows(rows, (6, 6, 6, 0, 0, 0, 0))
    with open(path, "wb") as f:
        f.write(f"{n_points}\n".encode())
        full, rest = divmod(n_points, k)
        for _ in range(full):
            f.write(block)
        if rest:
            f.write(b"".join(block.splitlines(True)[:rest]))
    return path.stat().st_size


CHILD = textwrap.dedent(r"""
    import json, sys, time
    sys.path.insert(0, {root!r})
    kind, path = sys.argv[1], sys.argv[2]

    def status_mb(key):
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) / 1024

    def rss_mb():
        # Reset the high-water mark to the current RSS, so the peak measured afterwards belongs
        # to the read alone (not to imports or the numba cache load before it).
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return status_mb("VmRSS")

    def peak_mb():
        return status_mb("VmHWM")
    out = {{}}
    if kind == "bytes":
        t = time.perf_counter()
        with open(path, "rb") as f:
            while f.read(1 << 24):
                pass
        out["seconds"] = time.perf_counter() - t
    elif kind == "pandas":
        import pandas as pd
        base = rss_mb()
        t = time.perf_counter()
        df = pd.read_csv(path, sep=" ", header=None, skiprows=1, engine="c")
        out["seconds"] = time.perf_counter() - t
        out["peak_growth_mb"] = peak_mb() - base
        out["result_mb"] = df.memory_usage(deep=True).sum() / 2**20
    elif kind == "ours":
        import numpy as np
        from addon.formats import read
        import os, tempfile
        # Load the numba kernels (from cache) first: their one-off runtime is not per-file memory.
        warm = os.path.join(tempfile.mkdtemp(), "w.pts")
        with open(warm, "w") as f:
            f.write("1\n1 2 3 4 5 6 7\n")
        read(warm)
        base = rss_mb()
        t = time.perf_counter()
        s = read(path)
        out["seconds"] = time.perf_counter() - t
        out["peak_growth_mb"] = peak_mb() - base
        out["result_mb"] = sum(a.nbytes for a in (s.positions, s.colors, s.intensity)) / 2**20
        out["n_points"] = s.n_points
    elif kind == "blender":
        import numpy as np
        import bpy
        import addon
        from addon.formats import read
        from addon.blender import mesh_bridge
        addon.register()
        s = read(path)
        n = s.n_points
        bpy.ops.wm.read_factory_settings(use_empty=True)
        # Floor: the bare attribute API, one foreach_set per attribute, same arrays.
        floor = []
        for _ in range({repeat}):
            t = time.perf_counter()
            mesh = bpy.data.meshes.new("floor")
            mesh.vertices.add(n)
            mesh.attributes["position"].data.foreach_set("vector", s.positions.astype(np.float32).ravel())
            rgba = np.ones((n, 4), np.float32)
            rgba[:, :3] = s.colors / 255.0
            col = mesh.color_attributes.new("Col", 'BYTE_COLOR', 'POINT')
            col.data.foreach_set("color_srgb", rgba.ravel())
            mesh.attributes.new("intensity", 'FLOAT', 'POINT').data.foreach_set("value", s.intensity)
            mesh.update()
            obj = bpy.data.objects.new("floor", mesh)
            bpy.context.scene.collection.objects.link(obj)
            floor.append(time.perf_counter() - t)
            bpy.data.objects.remove(obj)
            bpy.data.meshes.remove(mesh)
            del rgba
        ours = []
        from addon.blender.ops_import import create_scan_objects
        for _ in range({repeat}):
            t = time.perf_counter()
            root, objects = create_scan_objects(bpy.context, s, "bench")
            ours.append(time.perf_counter() - t)
            meshes = [o.data for o in objects]
            bpy.data.batch_remove(objects + [root] + meshes)
        # End to end through the operator: parse + build.
        t = time.perf_counter()
        bpy.ops.import_scene.scanreel_points(filepath=path)
        out["operator_seconds"] = time.perf_counter() - t
        out["floor_seconds"] = min(floor)
        out["ours_seconds"] = min(ours)
        addon.unregister()
    print("RESULT " + json.dumps(out))
""")


def run_child(kind, path, repeat, python=sys.executable):
    code = CHILD.format(root=str(ROOT), repeat=repeat)
    proc = subprocess.run([python, "-c", code, kind, str(path)], capture_output=True, text=True,
                          cwd=ROOT)
    if proc.returncode != 0:
        raise RuntimeError(f"{kind} failed:\n{proc.stderr[-3000:]}")
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT "))
    return json.loads(line[7:])


def best(kind, path, repeat):
    runs = [run_child(kind, path, 1) for _ in range(repeat)]
    return min(runs, key=lambda r: r["seconds"])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", default="2,12", help="millions of points, comma separated")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-blender", action="store_true")
    args = parser.parse_args(argv)
    # Warm the numba cache once so no timing includes compilation.
    with tempfile.TemporaryDirectory(prefix="scanreel-bench-") as tmp:
        warm = Path(tmp) / "warm.pts"
        warm.write_text("1\n1 2 3 4 5 6 7\n")
        run_child("ours", warm, 1)
        for size in [float(s) for s in args.sizes.split(",")]:
            n = int(size * 1e6)
            path = Path(tmp) / f"bench_{n}.pts"
            t = time.perf_counter()
            size_bytes = make_pts(path, n)
            mb = size_bytes / 1e6
            print(f"\n== {n:,} points, {mb:.0f} MB PTS (written in {time.perf_counter() - t:.1f} s)")
            raw = best("bytes", path, args.repeat)
            pandas = best("pandas", path, args.repeat)
            ours = best("ours", path, args.repeat)
            print(f"raw bytes             {raw['seconds']:7.2f} s  {mb / raw['seconds']:7.0f} MB/s")
            print(f"pandas read_csv (C)   {pandas['seconds']:7.2f} s  {mb / pandas['seconds']:7.0f} MB/s  "
                  f"peak +{pandas['peak_growth_mb']:.0f} MB for {pandas['result_mb']:.0f} MB of columns")
            print(f"scanreel read()       {ours['seconds']:7.2f} s  {mb / ours['seconds']:7.0f} MB/s  "
                  f"peak +{ours['peak_growth_mb']:.0f} MB for {ours['result_mb']:.0f} MB of arrays "
                  f"({ours['peak_growth_mb'] / ours['result_mb']:.2f}x)")
            print(f"speed ratio scanreel / pandas = {pandas['seconds'] / ours['seconds']:.2f}x "
                  f"(goal >= 1.0); memory ratio = {ours['peak_growth_mb'] / ours['result_mb']:.2f}x "
                  f"(goal < 2.0)")
            if not args.no_blender:
                b = run_child("blender", path, args.repeat)
                print(f"Blender floor (attribute API)   {b['floor_seconds']:7.2f} s")
                print(f"create_scan_objects             {b['ours_seconds']:7.2f} s  "
                      f"ratio {b['ours_seconds'] / b['floor_seconds']:.2f}x (goal < 1.3)")
                print(f"operator end to end (parse+build) {b['operator_seconds']:5.2f} s")
            path.unlink()


if __name__ == "__main__":
    main()
