"""Benchmark: the simplifier's cold start, kernel by kernel (never in CI).

Every run points numba at a fresh, empty cache folder (unless ``--cache DIR`` is given, to time
a second process on a filled cache) and times each numba compile that ``work`` triggers, from
numba's own compile events, so nested compiles (a helper compiled for its first caller) are
counted apart from the kernel that called them:

    .venv/bin/python tests/bench/bench_coldstart.py                    # warmup.warm_up()
    .venv/bin/python tests/bench/bench_coldstart.py --work quadric     # one simplify() call
    .venv/bin/python tests/bench/bench_coldstart.py --cache /tmp/c     # then again: warm
    .venv/bin/python tests/bench/bench_coldstart.py --work film [--background]
    .venv/bin/python -m addon.kernels build /tmp/seed --package ''   # a checkout seed
    .venv/bin/python tests/bench/bench_coldstart.py --work film --seed /tmp/seed
    .venv/bin/python tests/bench/bench_coldstart.py --work film --compare /tmp/seed

``--seed DIR`` fills the fresh cache from a seed first (``addon.core.kernel_cache.seed_cache``,
as the installed extension does at first use) and runs with the seed's CPU name; the seed must
be built for the checkout's module names (``--package ''``; the extension's own seed is built
for ``bl_ext.user_default.scanreel`` and only fits an installed extension). ``--compare DIR``
runs the work twice, each in a new process on a new cache, cold then seeded from DIR, and
prints both results and a summary.

``--work``: ``warm-up`` (:func:`addon.core.warmup.warm_up`, every method and path),
``warm-up-quadric`` (``warm_up(["quadric"])``: what the Simplify button warms for a mesh that
may take the pass path), ``quadric`` (the default ``simplify`` on a 1,058-face grid, the heap
path: about what the button warms for a smaller mesh), ``quadric-passes`` (a 2 M-face
torus's path: passes, then the heap; on a 220 k-face grid), ``film`` (the README main
command's chain without Blender: the cached 300 k-point demo scan read, meshed and simplified to
25 % by ``addon.core.reconstruct``; with ``--background`` the simplifier's compile starts in a
child process first, as ``render/movie.py`` does; prints the step times, the simplify step is
the one the issue's 15 s goal is about; everything compiles cold here, the reader and the mesher
too, as on a fresh clone). It prints one line per compiled
function (inclusive and self seconds, the number of signatures; wall-clock, so they grow with
the machine's load) and the wall and CPU time of the work (compiling is single-threaded, so the
CPU time is the figure to compare on a shared machine).

Notes (issue 18 item 5; 2-core machine shared with other jobs, load 6-10 unless said):

* Before the package (7623948), warm_up() cold: 96.8 s wall on a quiet machine; the three
  ``parallel=True`` kernels compiled for 14.0 (_pass_apply_blocks), 10.1 (_pass_candidates) and
  4.5 s (_all_edge_costs) of their own, the cost function 10.8 s, the heap loop 9.8 s.
* Side by side (one after the other, fresh caches): before CPU 101.8 s (213 s wall), with the
  pass kernels on a thread pool and the heap's costing sequential (31c1253) CPU 88.8 s
  (164 s wall). ``warm_up(["quadric"])`` alone: CPU 72.0 s (107 s wall).
* A second process on the filled cache: 0 compiles, 2.5 s wall plus 2 s of imports.
* The film chain (measured with the same steps in a script, before ``--work film`` existed):
  simplify step 124.8 s cold (mesh step 89.7 s, also compiling); with
  ``--background`` 47.0 s (mesh step 112.5 s: the child shares the two cores), total 229.6 ->
  172.1 s. The goal (15 s) is not met: the child needs about 90 s of CPU and got about half
  of it during reading and meshing.
* Kernel seed (addon/core/kernel_cache.py, the warm-up now addon/kernels.py; 17 Dec, shared
  machine, load 5-9, nice 10, so wall times are high and CPU seconds are the figure to compare):
  - ``warm-up-quadric`` (the Simplify button's first use on a big mesh), ``--compare`` on a
    checkout seed built for the generic CPU: cold 136 compiles, 237.8 s wall, 107.8 s CPU;
    seeded 0 compiles, 10.6 s wall, 0.9 s CPU (plus 8.0 s wall to copy the seed, once).
  - ``film --background --compare`` (the README main command's chain, the child compile as in
    movie.py; 15:28-15:31, under the lock, load 5 falling to 2.5): cold 41 compiles in the main
    process (115 s), read 11.4 s, mesh 117.7 s, simplify 28.8 s, wall 158.3 s; seeded 0 compiles,
    read 2.3 s, mesh 8.2 s, simplify 4.8 s, wall 16.1 s.
  - ``blender --seed`` (the add-on's first use in the bpy module, load 3): seeding 1.1 s, import
    the 300 k demo 1.5 s, Triangulate Scan (fused) 8.6 s, Simplify button ready 0.4 s, Simplify
    to 25 % 6.5 s; 0 compiles: the Blender path needs no kernel the seed lacks.
  - Building the whole chain's kernels (``python -m addon.kernels warm --jobs 2``, generic,
    empty cache): 643.8 s wall, 271 s CPU at load 8-9 (the set-up ``make kernels`` adds on a
    fresh clone; about 2.5 min on two quiet cores); the seed is 234 files, 9.5 MB. On a filled cache the warm-up
    takes 29-43 s, which is why ``make kernels`` keeps a stamp.
  - Reading the 300 k demo PTX on the warmed cache: 0 compiles, 2.5 s (before the 3 MiB XYZ file
    was added to the warm-up: 6 compiles, 17.5 s). The film chain's mesh and simplify steps on
    the warmed host cache: 0 compiles (16.4 and 14.8 s wall at load 7: the work itself).
  - Generic against host code, warm caches, same process layout, two rounds alternated
    (15:13-15:22, unlocked, load 6-7), CPU seconds host / generic: demo mesh step 5.26 / 8.57 and
    6.96 / 5.71; simplify to 25 % 5.19 / 5.94 and 5.11 / 4.50; 2 M torus to 10 % 18.5 / 12.2 and
    12.3 / 14.5. The rounds disagree by more than the difference: no cost of generic code is
    measurable at this noise (means: mesh +17 %, simplify +1 %, torus -14 %). The extension still
    recompiles for the host in the background after a first use on the seed
    (``RECOMPILE_FOR_HOST``), as a quiet-machine rerun may show SIMD kernels gaining.
  - Specialisations the simplifier compiles twice or three times (cold ``warm-up-quadric``
    above, self seconds wall, signatures): heap._grown 12.0 s (2: a literal 0 and int64 for the
    same argument), heap._sift_down 4.9 s (3), topology._shared 3.1 s (3), topology._normal
    3.1 s (2), quadric.add_plane 2.9 s (2: int32 and int64 face index), topology._has 2.2 s (3),
    topology._ring_buffer 1.9 s (2), collapse._copy_live 1.6 s (2). One signature each would
    save about 17 s of that compile wall time (about 8 s CPU); it needs the callers in
    addon/core/simplify/ to pass one integer type (not a literal constant), not done here.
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
    ap.add_argument("--work", default="warm-up",
                    choices=["warm-up", "warm-up-quadric", "quadric", "quadric-passes", "film",
                             "blender"])
    ap.add_argument("--background", action="store_true",
                    help="film: compile the simplifier in a child process meanwhile")
    ap.add_argument("--cache", help="numba cache folder (default: a new empty one)")
    ap.add_argument("--seed", help="seed the cache from this kernel seed folder first")
    ap.add_argument("--compare", metavar="SEED",
                    help="run the work cold and seeded from SEED, each in a new process")
    args = ap.parse_args(argv)
    if args.compare:
        return compare(args)
    cache = args.cache or tempfile.mkdtemp(prefix="scanreel-numba-")
    os.environ["NUMBA_CACHE_DIR"] = cache  # read when numba is first imported, below
    seeded = ""
    if args.seed:
        import json
        cpu = json.loads((Path(args.seed) / "manifest.json").read_text())["cpu_name"]
        os.environ["NUMBA_CPU_NAME"] = cpu     # before numba's import: the seed's entries' key
        from addon.core import kernel_cache
        t = time.perf_counter()
        report = kernel_cache.seed_cache(args.seed, cache, package="")
        if not report["used"]:
            raise SystemExit(f"bench_coldstart: the seed does not fit: {report['why']}")
        seeded = (f"  seeded {report['kernels']} kernels ({cpu} CPU) in "
                  f"{time.perf_counter() - t:.1f} s")
    t_import = time.perf_counter()
    from numba.core import event

    from addon.core import warmup
    from addon.core.simplify import simplify
    t_import = time.perf_counter() - t_import
    positions, triangles, colors = warmup._warm_up_grid()
    if args.work == "quadric-passes":
        positions, triangles, colors = warmup._warm_up_grid(333)

    steps = {}

    def work():
        if args.work == "film":
            if args.background:
                warmup.compile_in_background(["quadric"])
            from addon.core.reconstruct import reconstruct
            from addon.formats import demo_scan, read

            t = time.perf_counter()
            scan_set = read(demo_scan.default_scan_path())
            print(f"read the demo scan ({time.perf_counter() - t:.1f} s)", flush=True)
            steps["read"] = time.perf_counter() - t
            rec = reconstruct(scan_set, 0.25, name="demo", progress=lambda m: print(m, flush=True))
            steps.update(mesh=rec.mesh_seconds, simplify=rec.simplify_seconds)
            print(f"mesh step {rec.mesh_seconds:.1f} s, simplify step {rec.simplify_seconds:.1f} s")
        elif args.work == "blender":
            blender_first_use(steps)
        elif args.work == "warm-up":
            warmup.warm_up()
        elif args.work == "warm-up-quadric":
            warmup.warm_up(["quadric"])  # what the Simplify button warms for a big mesh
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
    print(f"cache {cache}  work {args.work}  import {t_import:.1f} s{seeded}")
    print(f"{'function':42s} {'incl s':>7s} {'self s':>7s} {'sigs':>4s}")
    for nm in sorted(own, key=own.get, reverse=True):
        print(f"{nm:42s} {incl[nm]:7.2f} {own[nm]:7.2f} {sigs[nm]:4d}")
    print(f"compiles {sum(sigs.values())}, self total {sum(own.values()):.1f} s; "
          f"wall {wall:.1f} s, CPU {cpu:.1f} s")
    import json
    print("RESULT " + json.dumps({"compiles": sum(sigs.values()), "compile_s": sum(own.values()),
                                  "wall": wall, "cpu": cpu, "import s": t_import, **steps}))


def blender_first_use(steps):
    """``--work blender``: the first use of the add-on in Blender (the bpy module, the checkout
    registered as the add-on): import the cached 300 k-point demo PTX, Triangulate Scan (the
    stations fused), the Simplify button's warm-up (``warmup.warm_up(["quadric"])``, what the
    button waits for before it starts on a mesh this size: the "ready" time), then Simplify to
    25 %. Each step's wall time goes in ``steps``."""
    import bpy

    import addon
    from addon.core import warmup
    from addon.formats import demo_scan

    addon.register()
    path = demo_scan.default_scan_path()
    bpy.data.batch_remove(list(bpy.data.objects) + list(bpy.data.meshes))
    for step, run in (
            ("import", lambda: bpy.ops.import_scene.scanreel_points(filepath=path)),
            ("triangulate", lambda: bpy.ops.object.scanreel_triangulate(fuse_stations=True)),
            ("button ready", lambda: warmup.warm_up(["quadric"])),
            ("simplify", lambda: bpy.ops.object.scanreel_simplify('EXEC_DEFAULT',
                                                                  target_ratio=0.25))):
        t = time.perf_counter()
        result = run()
        steps[step] = time.perf_counter() - t
        print(f"{step}: {steps[step]:.1f} s {result or ''}", flush=True)
    addon.unregister()


def compare(args):
    """``--compare SEED``: the work cold, then seeded from SEED, each in a new process and cache."""
    import json
    import subprocess
    rows = []
    for label, extra in (("cold", []), ("seeded", ["--seed", args.compare])):
        cmd = [sys.executable, __file__, "--work", args.work] + extra
        if args.background:
            cmd.append("--background")
        print(f"== {label}: {' '.join(cmd[1:])}", flush=True)
        env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CPU_NAME", "NUMBA_CACHE_DIR")}
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        print(proc.stdout + proc.stderr, flush=True)
        if proc.returncode != 0:
            raise SystemExit(f"bench_coldstart: the {label} run failed")
        line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
        rows.append((label, json.loads(line.split(" ", 1)[1])))
    keys = [k for k in ("read", "mesh", "import", "triangulate", "button ready", "simplify")
            if k in rows[0][1]]
    print(f"{'run':8s} {'compiles':>8s} {'compile s':>9s} " + " ".join(f"{k + ' s':>10s}" for k in keys)
          + f" {'wall s':>7s} {'CPU s':>7s} {'import s':>8s}")
    for label, r in rows:
        print(f"{label:8s} {r['compiles']:8d} {r['compile_s']:9.1f} "
              + " ".join(f"{r[k]:10.1f}" for k in keys)
              + f" {r['wall']:7.1f} {r['cpu']:7.1f} {r['import s']:8.1f}")


if __name__ == "__main__":
    main()
