"""Benchmark: PTS/XYZ/PTX parsing against polars' multi-threaded CSV reader and pandas' C reader.

Run as a plain script (never part of CI; the 12 M files are 0.5-0.6 GB each, so take the shared
lock on a shared machine)::

    flock /tmp/heavy.lock .venv/bin/python tests/bench/bench_parse.py            # 2 M and 12 M lines
    .venv/bin/python tests/bench/bench_parse.py --sizes 2 --formats pts        # quick

For each size and format it writes a file of ``x y z intensity r g b`` lines (%.6f coordinates;
Leica integer intensity in PTS and XYZ, 0..1 in PTX; PTS with its count line, PTX as one station
with its 10-line header) in a temporary folder, then times, side by side in the same run and
each in a fresh subprocess:

* the raw bytes (``f.read()`` in 16 MiB chunks), the ceiling;
* ``polars.read_csv`` (multi-threaded, one thread per core) and ``pandas.read_csv(engine='c')``;
* ``addon.formats.read`` with the numba kernels loaded from their cache (the usual case), and
  once more in a process with an empty numba cache, so the first-use compile is included;

with each one's peak RSS growth during the read (VmHWM after it minus VmRSS before it, the
high-water mark reset through ``/proc/self/clear_refs``) against the size of what it returns.
Each timing is the best of ``--repeat`` runs. The ratio printed is polars' time over ours
(>= 1.0 is the goal of issue 18).

Notes (2026-12-17, ``flock /tmp/heavy.lock .venv/bin/python tests/bench/bench_parse.py --sizes 2,12
--repeat 2 --no-cold``, shared 2-core machine, load 7.4 at the start and 9.3 at the end: other
engineers' test suites ran beside it, so only the side-by-side ratios mean anything). Polars'
time / ours, above 1 means ours is faster; peak RSS growth in MiB:

=====  ==================  ==================  ===============================
file   2 M lines           12 M lines          12 M peak: ours / polars / pandas
=====  ==================  ==================  ===============================
PTS    1.13 (was 1.00)     1.74 (was 0.87)     400 / 720 / 1,283
XYZ    1.21 (was 0.96)     1.37 (was 0.93)     448 / 712 / 1,283
PTX    1.20                1.84 (was 1.01)     492 / 735 / 1,283
=====  ==================  ==================  ===============================

What changed: the pieces (whole lines, each ending in a newline) go through a kernel without
end-of-range tests (every loop stops at the closing newline), separators are one table load,
the newline count is a branch instead of a bool sum (5x), and the sink's copy into the final
arrays runs on its own thread beside the next block's parse. CPU of the kernel alone for 2 M PTS
lines: 0.95 -> 0.60 s.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

UNIQUE_ROWS = 1_000_000
HEADER_ROWS = {"pts": 1, "xyz": 0, "ptx": 10}


def make_file(path: Path, fmt: str, n_points: int) -> int:
    """Write an n-line file of format ``fmt``; 1 M unique rows repeated (parsing cost does not
    depend on it). Returns its size in bytes."""
    import numpy as np

    from addon.formats.text import format_rows

    rng = np.random.default_rng(0)
    k = min(n_points, UNIQUE_ROWS)
    xyz = rng.uniform(-50, 50, (k, 3))
    if fmt == "ptx":
        intensity, decimals = rng.uniform(0, 1, k), (6, 6, 6, 6, 0, 0, 0)
    else:
        intensity, decimals = rng.integers(-2048, 2048, k), (6, 6, 6, 0, 0, 0, 0)
    rows = np.column_stack([xyz, intensity, rng.integers(0, 256, (k, 3))])
    block = format_rows(rows, decimals)
    with open(path, "wb") as f:
        if fmt == "pts":
            f.write(f"{n_points}\n".encode())
        elif fmt == "ptx":
            header = [f"{n_points // 1000}", "1000", "0 0 0", "1 0 0", "0 1 0", "0 0 1",
                      "1 0 0 0", "0 1 0 0", "0 0 1 0", "0 0 0 1"]
            f.write(("\n".join(header) + "\n").encode())
            n_points = (n_points // 1000) * 1000
        full, rest = divmod(n_points, k)
        for _ in range(full):
            f.write(block)
        if rest:
            f.write(b"".join(block.splitlines(True)[:rest]))
    return path.stat().st_size


CHILD = textwrap.dedent(r"""
    import json, os, sys, time
    sys.path.insert(0, {root!r})
    kind, path, skip = sys.argv[1], sys.argv[2], int(sys.argv[3])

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

    out = {{}}
    if kind == "bytes":
        t = time.perf_counter()
        with open(path, "rb") as f:
            while f.read(1 << 24):
                pass
        out["seconds"] = time.perf_counter() - t
    elif kind == "polars":
        import polars as pl
        base = rss_mb()
        t = time.perf_counter()
        df = pl.read_csv(path, separator=" ", has_header=False, skip_rows=skip)
        out["seconds"] = time.perf_counter() - t
        out["peak_growth_mb"] = status_mb("VmHWM") - base
        out["result_mb"] = df.estimated_size() / 2**20
        out["rows"] = df.height
        out["threads"] = pl.thread_pool_size()
    elif kind == "pandas":
        import pandas as pd
        base = rss_mb()
        t = time.perf_counter()
        df = pd.read_csv(path, sep=" ", header=None, skiprows=skip, engine="c")
        out["seconds"] = time.perf_counter() - t
        out["peak_growth_mb"] = status_mb("VmHWM") - base
        out["result_mb"] = df.memory_usage(deep=True).sum() / 2**20
        out["rows"] = len(df)
    elif kind in ("ours", "ours_cold"):
        import tempfile
        from addon.formats import read
        from addon.formats import text
        if kind == "ours":
            # Load the numba kernels (from cache) first: their one-off runtime is not per-file
            # memory. The cold run (empty NUMBA_CACHE_DIR) times the compile with the read.
            warm = os.path.join(tempfile.mkdtemp(), "w" + os.path.splitext(path)[1])
            with open(path, "rb") as f, open(warm, "wb") as w:
                w.write(f.read(1 << 22).rsplit(b"\n", 1)[0] + b"\n")
            try:
                read(warm)
            except ValueError:
                pass                    # a PTS/PTX cut short: the kernels are loaded all the same
        base = rss_mb()
        t = time.perf_counter()
        s = read(path)
        out["seconds"] = time.perf_counter() - t
        out["peak_growth_mb"] = status_mb("VmHWM") - base
        out["result_mb"] = sum(a.nbytes for a in (s.positions, s.colors, s.intensity)
                               if a is not None) / 2**20
        out["rows"] = s.n_points
        out["threads"] = text._parse_threads()
    print("RESULT " + json.dumps(out))
""")


def run_child(kind, path, skip, env=None):
    code = CHILD.format(root=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", code, kind, str(path), str(skip)],
                          capture_output=True, text=True, cwd=ROOT, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"{kind} failed:\n{proc.stderr[-3000:]}")
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT "))
    return json.loads(line[7:])


def best(kind, path, skip, repeat, env=None):
    runs = [run_child(kind, path, skip, env) for _ in range(repeat)]
    return min(runs, key=lambda r: r["seconds"])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", default="2,12", help="millions of lines, comma separated")
    parser.add_argument("--formats", default="pts,xyz,ptx")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-cold", action="store_true", help="skip the run that includes the compile")
    args = parser.parse_args(argv)
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory(prefix="scanreel-bench-") as tmp:
        for size in [float(s) for s in args.sizes.split(",")]:
            n = int(size * 1e6)
            for fmt in args.formats.split(","):
                path = Path(tmp) / f"bench_{n}.{fmt}"
                t = time.perf_counter()
                mb = make_file(path, fmt, n) / 1e6
                skip = HEADER_ROWS[fmt]
                print(f"\n== {fmt.upper()}, {n:,} lines, {mb:.0f} MB (written in "
                      f"{time.perf_counter() - t:.1f} s)")
                rows = [("raw bytes", best("bytes", path, skip, args.repeat))]
                # Alternate the readers so slow drifts of the machine's load hit all of them.
                results = {k: [] for k in ("polars", "pandas", "ours")}
                for _ in range(args.repeat):
                    for kind in results:
                        results[kind].append(run_child(kind, path, skip))
                for kind, label in (("polars", "polars read_csv"), ("pandas", "pandas read_csv (C)"),
                                    ("ours", "scanreel read()")):
                    rows.append((label, min(results[kind], key=lambda r: r["seconds"])))
                if not args.no_cold:
                    with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache:
                        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
                        rows.append(("scanreel, compile incl.", run_child("ours_cold", path, skip, env)))
                counts = {r.get("rows") for _, r in rows[1:]}
                if len(counts) != 1:
                    raise SystemExit(f"readers disagree on the row count: {rows}")
                for label, r in rows:
                    line = f"{label:26s} {r['seconds']:7.2f} s  {mb / r['seconds']:6.0f} MB/s"
                    if "peak_growth_mb" in r:
                        line += (f"  peak +{r['peak_growth_mb']:5.0f} MiB for {r['result_mb']:4.0f} MiB "
                                 f"of results")
                    if "threads" in r:
                        line += f"  ({r['threads']} threads)"
                    print(line)
                polars, ours = rows[1][1], rows[3][1]
                print(f"speed ratio polars time / ours = {polars['seconds'] / ours['seconds']:.2f}x "
                      f"(goal >= 1.0); pandas / ours = {rows[2][1]['seconds'] / ours['seconds']:.2f}x")
                path.unlink()
    print(f"\nload average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
