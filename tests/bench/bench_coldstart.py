"""Benchmark: the simplifier's cold start, kernel by kernel (never in CI).

Every run points numba at a fresh, empty cache folder (unless ``--cache DIR`` is given, to time
a second process on a filled cache) and times each numba compile that ``work`` triggers, from
numba's own compile events, so nested compiles (a helper compiled for its first caller) are
counted apart from the kernel that called them:

    .venv/bin/python tests/bench/bench_coldstart.py                    # warmup.warm_up()
    .venv/bin/python tests/bench/bench_coldstart.py --work quadric     # one simplify() call
    .venv/bin/python tests/bench/bench_coldstart.py --cache /tmp/c     # then again: warm

``--work``: ``warm-up`` (:func:`addon.core.warmup.warm_up`, every method and path), ``quadric``
(the default ``simplify`` on a 1,058-face grid, the heap path), ``quadric-passes`` (a 2 M-face
torus's path: passes, then the heap; on a 220 k-face grid). It prints one line per compiled
function (inclusive and self seconds, the number of signatures; wall-clock, so they grow with
the machine's load) and the wall and CPU time of the work (compiling is single-threaded, so the
CPU time is the figure to compare on a shared machine).
"""

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--work", default="warm-up", choices=["warm-up", "quadric", "quadric-passes"])
    ap.add_argument("--cache", help="numba cache folder (default: a new empty one)")
    args = ap.parse_args(argv)
    cache = args.cache or tempfile.mkdtemp(prefix="scanreel-numba-")
    os.environ["NUMBA_CACHE_DIR"] = cache  # read when numba is first imported, below
    t_import = time.perf_counter()
    from numba.core import event

    from addon.core import warmup
    from addon.core.simplify import simplify
    t_import = time.perf_counter() - t_import
    positions, triangles, colors = warmup._warm_up_grid()
    if args.work == "quadric-passes":
        positions, triangles, colors = warmup._warm_up_grid(333)

    def work():
        if args.work == "warm-up":
            warmup.warm_up()
        else:
            simplify(positions, triangles, target_ratio=0.1, attributes={"colors": colors})

    with event.install_recorder("numba:compile") as rec:
        t0, c0 = time.perf_counter(), time.process_time()
        work()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    # inclusive and self time per dispatcher from the nested START/END events
    stack, incl, own, sigs = [], {}, {}, {}
    for ts, ev in rec.buffer:
        name = ev.data["dispatcher"].py_func.__module__.rsplit(".", 1)[-1] + "." + \
            ev.data["dispatcher"].py_func.__name__
        if ev.is_start:
            stack.append([name, ts, 0.0])
        else:
            nm, start, child = stack.pop()
            dt = ts - start
            incl[nm] = incl.get(nm, 0.0) + dt
            own[nm] = own.get(nm, 0.0) + dt - child
            sigs[nm] = sigs.get(nm, 0) + 1
            if stack:
                stack[-1][2] += dt
    print(f"cache {cache}  work {args.work}  import {t_import:.1f} s")
    print(f"{'function':42s} {'incl s':>7s} {'self s':>7s} {'sigs':>4s}")
    for nm in sorted(own, key=own.get, reverse=True):
        print(f"{nm:42s} {incl[nm]:7.2f} {own[nm]:7.2f} {sigs[nm]:4d}")
    print(f"compiles {sum(sigs.values())}, self total {sum(own.values()):.1f} s; "
          f"wall {wall:.1f} s, CPU {cpu:.1f} s")


if __name__ == "__main__":
    main()
