"""Benchmark: edge-collapse simplification, quality and time, side by side with the peers.

Run as a plain script (never in CI):

    .venv/bin/python tests/bench/bench_simplify.py            # all cases
    .venv/bin/python tests/bench/bench_simplify.py --quick    # bunny and scan only
    .venv/bin/python tests/bench/bench_simplify.py --memory   # peak memory only
    .venv/bin/python tests/bench/bench_simplify.py --cases torus-2M --ratios 0.1 \
        --peers fast-simplification --methods quadric     # the speed goal only

Cases: the Stanford bunny (shared/data/stanford-bunny-mesh/bun_zipper.ply), the real pump scan
(shared/data/e57-pump) meshed by ``addon.core.scanmesh.mesh_scan_set`` (grid-meshed here
when that module is missing), and a 2 M-face bumpy torus; each to 10 % and 1 % of the faces.
For every result: the symmetric Hausdorff and RMS distance to the input as a fraction of the
bounding-box diagonal (``addon.core.distance``, the same sampling for every tool), faces
and seconds. Peers:
pymeshlab's quadric edge collapse, fast-simplification (FQMS), meshoptimizer's ``simplify`` and
Blender's Decimate modifier (bpy). On the scan, ours also runs with ``close_holes`` (``--close-holes``, 16 border edges):
the scan has 336 holes, which ours keeps by default while the peers close most of them as they
go. pymeshlab with its border and topology preserved is the one peer that keeps them too; it
stops far above a 1 % target, so ours is also run at the face count it reached. Ratios are
ours / peer in the same run; ours, fast-simplification and meshoptimizer are timed as the
median of ``--repeat`` runs (pymeshlab and Blender once). Numba compilation is warmed up first. ``--memory`` measures
the peak resident memory of ours and fast-simplification instead, one fresh process per tool
and size, above what the process held with the input loaded.

Notes: what the defaults of ``addon.core.simplify.SimplifyOptions`` (and the quadric's
``BOUNDARY_WEIGHT``) were chosen from. Figures are RMS (fraction of the diagonal) from this
benchmark unless said otherwise; "demo" is the 300 k-point theatre scored against the ground
truth (``addon.core.demo.score_mesh``).

* ``turn_angle = 30``, ``turn_penalty = 2`` (quadric heap): bunny at 1 % 1.904e-3 -> 1.794e-3,
  pump scan at 10 % 1.967e-4 -> 1.957e-4, torus unchanged; 45 degrees or a factor of 4 gained
  less, and on border vertices it cost the pump scan at 1 % 19 % (so border vertices are left
  out). Melax does without: its cost is already the bend, and the penalty made it worse
  everywhere (Melax/random RMS, pump at 1 % 0.535 -> 0.545, bunny at 1 % 0.325 -> 0.336).
* ``span_weight = 0`` (off): on the demo at 1 % with small holes closed, RMS 108 mm (off) -> 51
  (1) -> 39 (4) -> 36 (16) -> 33 (32) -> 31.8 (64) -> 35.8 (256) -> 43.8 mm (1024); at 10 % 11.2
  -> 9.7 mm (unsimplified 9.4). With the fans split and the span weighed in the passes too
  (``span_in_passes``), 25.2 mm (2.68x) there and 25.4 mm on the fused mesh (4.4 mm
  unsimplified: 5.8x). Off by default: on, it weighs the border planes too (an edge from a
  border vertex inward strays from them by design), so on a flat patch split into two colours
  more faces straddle the colours (test_colours_are_kept_sharp: 0.206 against the bound
  0.147); leaving out the edges with a border end passes that test but loses most of the gain
  (60.6 and 72.4 mm). A border quadric kept apart from the face quadric would tell them apart.
* ``auto_hole_factor = 3`` (``close_holes="auto"``): the demo at 1 % scored 648 mm with every
  hole kept, 54 mm with holes of up to 16 edges closed.
* ``melax_border_bend = 0.5``: at full weight Melax kept the jagged scan borders and spent the
  face budget there (Melax/random RMS, pump at 1 %: 0.535 -> 0.409; at 10 % 0.315 -> 0.325;
  bunny at 1 % 0.325 -> 0.330; weights 0.25, 0.39, 0.63 gave 0.488, 0.435, 0.429 at 1 %).
* Melax's square root of the curvature: Melax/random RMS, pump at 1 % 0.567 -> 0.545, at 10 %
  0.342 -> 0.324; bunny at 10 % 0.252 -> 0.220. ``melax_curvature_floor = 0.25``: pump at 1 %
  0.93 -> 0.60 of random's when it came in; 0.1 and 0.5 (with the square root) gave 0.634 and
  0.565.
* ``pass_steps_per_octave = 1``, ``pass_steps_later = 2``: strict cost order jumps around
  memory (a cache miss per face read), vertex order within a step follows the input's
  locality. On the 2 M torus to 10 % two steps in the later passes cut 0.4 s for +0.2 % RMS;
  one step there too raised the Hausdorff distance by 12 %.
* ``pass_shuffle_bits = 4``: on a mesh numbered row by row plain vertex order collapses in a
  regular pattern (the same edge direction all along a row, the rows in step). On the 2 M
  torus RMS at 10 % 3.720e-6 -> 3.619e-6 (Decimate 3.679e-6), at 1 % 3.352e-5 -> 3.339e-5,
  time +0.1 s; pump scan within +-1 % (with close_holes=16 at 1 % +4 %, still 0.72 of
  Decimate's). Shuffling the later passes too gave 3.61e-6 but 25 % more time (an irregular
  order packs fewer collapses into a pass); a random order over the whole mesh loses the
  memory locality.
* Memory (``--memory``, peak RSS above the loaded input, VmHWM reset after building the
  torus; 10 %): 2 M faces 530.8 MiB = 278 B/face before befeaad, 441 MiB = 231 B/face after
  (int32 triangles and face lists, no (n, 3) colour zeros, no per-block (n,) stamp and ring
  arrays); FQMS 672 MiB = 352 B/face (x0.66); 0.5 M 258 against 369 B/face, 4 M 238 against
  366. What is left, per input face (n = m / 2 vertices): Q 40, N0 24, R 24 (room for twice
  the references), T 12, P 12, the three ring buffers and two stamp arrays 20, version and
  origin 8, W 4, flags 3; the pass stage adds 56 (proposals and per-vertex best edges) plus
  8 per costing block (2 on this machine, up to 8). 100 B/face needs float32 normals, int32
  pass arrays and versions, proposals kept per block rather than per vertex, and the face
  quadrics recomputed rather than stored.
* Side by side after befeaad (``--cases torus-2M --ratios 0.1,0.01 --peers
  fast-simplification,pymeshlab --methods quadric --no-blender --repeat 3 --samples 100000``
  under the heavy lock, machine shared at load 8-9, 2 M torus to 10 %; the 1 % rows ran past
  the 420 s limit): ours 31.68 s, FQMS 7.76 s (x4.08), pymeshlab 110.2 s (x0.29); RMS 3.666e-6
  against 1.748e-5 and 4.051e-6 (unchanged: the results are identical). With one core busy
  (``python -c 'while 1: pass'`` beside it): ours 57.46 s, FQMS 11.54 s (x4.98). Our two
  threads lose most when the cores are shared; at load about 6 last session it was x3.1-3.5.
* Profile (``--profile``, 2 M torus to 10 %, before befeaad, load about 4): 12.2 s wall;
  the pass kernels' edge costing 8.1 s and applying 4.2 s summed over 2 threads (6.4 s of
  wall), the heap 1.1 s, merging proposals 0.9 s, closing holes 0.8 s, topology 0.4 s, face
  quadrics 0.3 s, numpy/Python between the kernels 1.1 s. Every pass costs every edge of the
  mesh again although most of them did not change: keeping each vertex's cost from the last
  pass unless it or a neighbour was kept in it (FQMS's dirty flags) looked like the next
  step (measured below: it saves little in passes).
* Dirty flags (FQMS's) measured before building them: on a 500 k-face torus to 10 % the
  vertices kept by a pass and their 1-ring were 86, 93, 85 and 85 % of the live vertices after
  each of the 4 passes (with the 2-ring, which a flip check reads: 88, 98, 94, 93 %). A pass
  collapses 25-39 % of the vertices, so nearly every vertex is next to a change: re-costing
  only dirty vertices would save at most about a tenth of the costing. Not built.
* Where the costing goes (CPU seconds of one thread, ``time.thread_time``, 490 k vertices,
  1.47 M edges): one ``_candidates_block`` over all vertices 0.85-1.0 s (1.8 us a vertex);
  a loop calling ``_edge_cost_shared`` per edge 0.82 s, ``_quadric_cost`` alone 0.44 s, while the
  same arithmetic written out in one loop (sum of two quadrics, 3x3 solve, one evaluation)
  takes 0.071 s and the rings with face counts 0.069 s. So about 80 % of the costing is the
  calls themselves: every call of a helper with ~18 array arguments copies their structs and
  counts their references. ``inline="always"`` on ``_quadric_cost`` alone: 0.395 -> 0.231 s
  for the 1.47 M edges; with ``_edge_cost_shared``, ``_roles``, ``_has``, ``_shared`` and
  ``_normal`` inlined too, the whole 700 x 700 torus to 10 % used 9.48 CPU s against 8.78
  without (noise at load 7-8) and its cold compile took 665 s against 566 (both at nice under
  load, rough): not landed. The next step is a costing loop with the per-edge work written
  out (or the few hot helpers taking scalars instead of arrays), measured on a quiet machine.
* b1cff81, b1f647b: ``_shared`` per edge replaced by the face counts of the ring
  (``_ring_shared``), the quadric optimum evaluated first (A positive definite: no endpoint
  can cost less), the duplicate-face check O(valence) (after the link condition only the two
  opposite corners can make a copy), the re-costing of proposals seen from below in threads
  (``_redo_block``), the pass's error goal from ``np.partition``. 700 x 700 torus: RMS
  identical to d018be6 (7.3461e-6 at 10 %, 6.7821e-5 at 1 %), CPU 9.13 -> 8.78 s and 9.58 ->
  8.78 s (load 7). 2 M torus: 3.666e-6 -> 3.664e-6 at 10 %, 3.343e-5 -> 3.356e-5 at 1 %
  (rounding of the optimum-first order; pymeshlab 4.051e-6 and 3.601e-5). Side by side, each
  with FQMS in the same process (A/B of d018be6 and b1f647b alternating, machine shared at
  load 6-8, no heavy lock: the queue was full), time ours / FQMS:
  2 M torus to 10 %: d018be6 32.33 / 14.24 s (x2.27), 25.98 / 12.64 (x2.06); b1f647b 35.80 /
  14.34 (x2.50), 33.53 / 15.16 (x2.21). To 1 %: d018be6 34.72 / 11.52 (x3.01), 33.74 / 12.59
  (x2.68); b1f647b 28.27 / 8.99 (x3.14), 37.61 / 15.70 (x2.40). Bunny (heap path, 69 k faces)
  to 10 %: 3.65 / 0.91 (x4.03) against 3.05 / 0.90 (x3.40); to 1 %: 3.53 / 0.61 (x5.76)
  against 3.15 / 0.75 (x4.21); bunny RMS identical (2.562e-4, 1.818e-3; FQMS 6.345e-4,
  3.935e-3). At this load the noise (FQMS alone 9-16 s) hides a gain of a few per cent: the
  goal (x1.0) is not met, and the calls of the per-edge helpers above are the next cost.
* Side by side this stop (the command of the issue, ``--methods quadric --no-blender
  --repeat 3 --samples 100000``, under the heavy lock, the machine shared at load 8-10; the
  new tree is f4dd71e, whose kernels 2040f26 only retypes): 2 M torus to 10 %, before
  (0a36b10, 17:04) ours 34.04 s, FQMS 11.52 s (x2.95), meshoptimizer 7.12 s, pymeshlab 166.7 s; after (18:15) ours 35.14 s,
  FQMS 13.10 s (x2.68), meshoptimizer 10.64 s. To 1 % before: ours 44.27, FQMS 11.39 (x3.89);
  after: not finished inside the lock's time. RMS unchanged and the best: 3.664e-6 against
  FQMS 1.748e-5, pymeshlab 4.051e-6, meshoptimizer 4.445e-5; at 1 % 3.356e-5 against 1.033e-4
  (pymeshlab 3.601e-5 last stop). With one core busy (``python -c 'while 1: pass'``) ours took
  43.70 s to 10 %; FQMS did not run inside the time. Bunny (the heap path, 69 k faces), before
  / after: to 10 % 2.88 / 0.67 s (x4.32) and 3.19 / 0.79 (x4.05), to 1 % 4.06 / 1.08 (x3.76)
  and 3.14 / 0.68 (x4.62); RMS identical (2.562e-4, 1.818e-3: FQMS 6.345e-4, 3.935e-3,
  pymeshlab 2.850e-4, 2.459e-3, meshoptimizer 4.009e-4, 3.078e-3). At this load the wall
  times hide the -19 % CPU of the costing change (item below); the goal (x1.0) is not met.
  ``--profile`` after it (2 M torus to 10 %, load 10, seconds summed over the threads): the
  applying stage (``_apply_block``) 29.0 s, the costing (``_candidates_block``) 16.1 s, the
  heap 4.1 s, face quadrics 1.7 s, the plan 1.5 s, topology 1.3 s, numpy/Python between the
  kernels 3.1 s: the applying stage (``_collapse_turn`` and ``_collapse``, each called with
  about 15 arrays per proposal) is now the largest cost. On the bunny 3 s for 62 k collapses
  (about 50 us each) points at fixed costs of the heap path, not profiled yet.
* One signature per simplifier helper (issue 18 item 5): loop counters and corner ids that
  reach a helper start typed (``np.int64(0)``, ``np.int64(-1)``): numba types a call in a loop
  as soon as it knows one type of its arguments, so a counter starting at a literal compiled the
  callee for the literal too; the tiny helpers are inlined. ``tests/bench/bench_coldstart.py
  --work warm-up-quadric`` (new empty cache, nice 10, load 9-10): 127 compiles (136 before),
  every ``addon.core.simplify`` kernel once (``heap._grown`` 2 -> 1, ``_sift_down`` 3 -> 1,
  ``_copy_live``, ``_ring_buffer``, ``_face_with``, ``_melax_cost`` 2 -> 1; ``_shared``,
  ``_has``, ``_normal``, ``_roles`` and ``add_plane`` no longer compiled apart), only
  ``quadric.quadric_error`` twice (a row of Q in the checks, a tuple in the costs); 114.7 s
  CPU against 107.8 s last stop at load 6 (not comparable at this load; the inlined helpers
  make ``_heap_steps`` (39 s self) and ``_melax_cost`` (30 s) the dearest compiles).
* Memory after this stop (``--memory-child ours 1000``, the 2 M torus to 10 %, old and new
  trees one after the other): 433.5 -> 374.4 MiB above the input, 227 -> 196 B/face (float32
  input face normals ``N0``: the flip check reads only their sign against the new normal; the
  pass proposals keep only cost and vertex, their other end, kept vertex and position read
  from the per-vertex arrays: 40 bytes a vertex less). Same results. Where the 374 MiB is
  (VmRSS around each kernel, 1 M vertices): set-up 214 (Q 76, T 23, P 23, N0 23, the filled
  half of R 23, tstart/tcount 15, topology 13, W 8, stamps and flags the rest); the first pass
  adds 160: best/other/bkeep/bpos 46, low_cost/low_from 31 (2 blocks), ccost/ca 15, the numpy
  temporaries ordering the proposals 23, the plan 23 and R's spare half as blocks append to
  it 23. 100 B/face (190 MiB here) is below the set-up alone: Q in float64 is 40 B/face by
  itself, so the goal needs the quadrics recomputed or stored in less, int32 pass arrays, and
  proposals per block instead of (blocks, n) rows.
* The per-edge calls written out (this stop): ``_edge_cost`` / ``_edge_cost_shared`` and
  ``_roles`` inlined into the costing loops (numba ``inline="always"``), the quadric cost
  taking only the four arrays it reads with the summed quadric in a tuple (``_quadric_edge``);
  ``_has``, ``_shared``, ``_normal`` and ``add_plane`` inlined too. Identical results (700 x
  700 torus to 10 %: same faces, same coordinate sum to 10 digits; 100 x 100 to 10 % and 1 %,
  heap and pass paths). A/B of the old and new trees alternated (``time.process_time``, nice
  5, load 8-9): 8.23 and 7.60 CPU s against 6.31 and 6.57 (-19 %).
* The applying loops (3413e2f, ba66e7c, issue 18 item 1). A pass no longer stores a keep and
  position per vertex for the quadric (``passes._placement`` costs the proposal again from its
  lower end where it is applied: both ends untouched since, the same bits), so ``_redo_block``
  runs for Melax only; ``_apply_block`` and ``_pass_apply`` call inlined copies of
  ``_collapse_turn`` and ``_collapse`` (``inline="always"`` on the same Python functions, the
  heap and the sweep still call them) with every array borrowed; ``_apply_block`` skips an end
  already gone or kept before ``_inside`` walks the faces; the pass arrays, the order and the
  plan's lists are int32 and the sort key is computed in place. Identical results (100 x 100
  torus to 10 % and 1 % on the heap, pass and Melax pass paths, the bunny on the pass path, 700
  x 700 to 10 %: the same triangles and coordinate sum). 700 x 700 to 10 %, ``process_time``,
  load 5-7: 6.44 and 6.02 CPU s before, 5.46 and 5.42 after 3413e2f, 4.94 after ba66e7c (-20 %).
  Memory (``--memory-child ours 1000``): 374.3 -> 330.8 -> 320.0 MiB above the input, 196 ->
  173 -> 168 B/face. Where the 320 MiB is now (VmRSS after each stage): set-up 190 (Q 76, the
  rest as listed above), the passes' per-vertex arrays 52 (best and ccost 16, low_cost and
  low_from 24 with 2 blocks, other, ca and touched 12), the ordering and the plan about 25, and
  R's spare half as the blocks append to it 23; the peak is at the last pass. 100 B/face (190 MiB
  here) is the set-up alone: it needs the quadrics in less than float64 (or recomputed),
  valence-sized ring buffers and int32 stamps and versions, one (n,) array of costs from below
  instead of one per block, and R with less spare room.
  Side by side (the issue's command without pymeshlab, whose figures do not change, under the
  lock, load 7-8, 21:03-21:12; before: f013b96, 20:11-20:25, load 6-7): 2 M torus to 10 %
  ours 26.52 -> 21.18 s, FQMS 10.18 and 8.65 s (x2.61 -> x2.45), meshoptimizer 9.81 and 10.95 s,
  pymeshlab 153.96 s (before); to 1 % ours 29.12 and 30.88 s, FQMS 12.27 and 11.71 (x2.37 and
  x2.64 across the two holds; in one hold, below, x2.68 -> x2.00), meshoptimizer 8.05 s
  (before; after, cut off by the hold's limit). RMS unchanged and the best of the four: 3.664e-6
  (FQMS 1.748e-5, pymeshlab 4.051e-6, meshoptimizer 4.445e-5) and 3.356e-5 (1.033e-4, 3.601e-5,
  1.126e-4). Bunny (the heap path, unchanged code, so the two runs show the noise): to 10 %
  2.45 / 0.77 s (x3.17) and 1.57 / 0.28 (x5.55), to 1 % 2.82 / 0.48 (x5.86) and 2.93 / 0.71
  (x4.11); RMS 2.562e-4 and 1.812e-3 against FQMS 6.345e-4 and 3.935e-3, pymeshlab 2.850e-4
  and 2.459e-3, meshoptimizer 4.009e-4 and 3.078e-3. With one core busy
  (``python -c 'while 1: pass'`` in the same hold, 21:14-21:20, load 5-6: the other sessions'
  jobs had ended, so the machine was quieter than above): 2 M torus to 10 % ours 13.16 s, FQMS
  9.26 (x1.42), meshoptimizer 10.69; to 1 % ours 8.76 s, FQMS 13.65 (x0.64), meshoptimizer 8.54.
  The x0.64 did not hold: ours and FQMS alone in one hold right after (21:23-21:27, load
  3.4-4.1), new tree then f013b96, to 1 %: 16.56 / 8.28 s (x2.00) and 12.78 / 4.76 s (x2.68).
  The spread between holds (ours 8.8-30.9 s to 1 %, FQMS 4.8-13.7 s) is the load of the other
  sessions, larger than any change here: only a ratio within one hold means something.
  ``--profile`` after (2 M torus to 10 %, load 7, seconds summed over the threads): 17.9 s
  wall; applying 13.1, costing 8.7, heap 1.7 + fill 0.6, plan 0.6, face quadrics 0.5, topology
  0.5, numpy/Python 1.9. In CPU (``time.thread_time`` per stage, 700 x 700 to 10 %, 5.76 s):
  applying 2.22, costing 1.39, heap 0.56 + fill 0.22, topology 0.18, face quadrics 0.17, plan
  0.16. The first pass applies 200 k of the 470 k proposals under its error goal: most of the
  rest have an end kept already.
* The heap is the slow path per collapse: on the bunny (69 k faces, all heap) 3 pops a collapse
  at first and 15 at the end (the heap keeps 60 k entries for 14 k faces: every collapse makes
  the entries of both ends stale), about 28 us of CPU a collapse against about 6 us in the
  passes, FQMS 0.25 CPU s for the whole bunny against our 1.1. Lowering ``pass_switch_faces``
  moves that work to the passes (CPU s and RMS; demo scored in mm against the ground truth):
  bunny to 10 % 100 k: about 1.1 s, 2.562e-4; 30 k: 0.89 s, 2.590e-4; 0: 0.41 s, 2.630e-4 (to
  1 %: 1.12, 0.92, 0.51 s; 1.812e-3, 1.819e-3, 1.875e-3); 700 x 700 torus to 1 %: 6.35, 5.31,
  5.19 s; 6.782e-5, 6.765e-5, 6.802e-5. 100 k against 20 k: demo 20 k points to 10 % 1.174x ->
  1.147x (0.45 -> 0.36 s), to 1 % 2.687x both; demo 100 k points to 10 % 1.229x -> 1.220x
  (1.48 -> 0.98 s), to 1 % 2.989x -> 2.727x (1.72 -> 1.11 s); pump scan to 10 % 2.133e-4 ->
  2.266e-4 (+6 %, 2.05 -> 1.62 s), to 1 % 1.314e-3 -> 1.299e-3 (2.78 -> 1.60 s). Not changed:
  the pump at 10 % loses 6 %. Tried and not landed: ``_stale`` without the ``vdead`` reads (a
  collapse raises the removed vertex's version too) and int32 pool rows E (16 bytes instead of
  32): identical results (100 x 100 torus on every path and method, bunny on both paths), but
  the bunny to 10 % and 1 % took 1.81-2.19 CPU s against 1.75-2.19 before (8 runs each, load 3-4):
  nothing measurable. Not tried: the heap's children rows straddle two cache lines (the root at
  row 0; an offset of three rows would put each node's four children in one), and purging the
  stale entries once they are the majority (that changes the order of equal keys, so the result).
* ``pass_until = 1.25`` kept: 1.05 (less for the heap) on the 700 x 700 torus to 10 % took
  6.67 CPU s against 8.70 (RMS 7.368e-6 against 7.346e-6), but on the 2 M torus 16.37 against
  16.00 CPU s (RMS 3.672e-6 against 3.664e-6; load 7: 42 s of wall for 16 s of CPU, FQMS
  13.6 s wall in the same process). To 1 % the switch is ``pass_switch_faces`` anyway.
* Side by side before this (d018be6, the command of the item above with ``--repeat 3``,
  under the lock, 14:03-14:14, load 5-7): to 10 % ours 35.05 s, FQMS 7.03 s (x4.98),
  pymeshlab 110.71 s; to 1 % 25.80, 12.17 (x2.12) and 147.62 s. RMS 3.666e-6, 1.748e-5,
  4.051e-6 and 3.343e-5, 1.033e-4, 3.601e-5 (ours the best of the three at both).
* ``BOUNDARY_WEIGHT = 3`` (``boundary_weight``): scan borders are jagged and every border
  vertex gathers the planes of two edges at an angle, so a heavy weight pins them. Pump at 1 %
  2.854e-3 (10) -> 2.430e-3 (3), at 10 % 1.957e-4 -> 1.976e-4; bunny at 1 % 1.794e-3 ->
  1.813e-3, at 10 % unchanged; 1 and 2 gave 2.418e-3 and 2.503e-3 at 1 % but 2.074e-4 and
  2.000e-4 at 10 %.
"""

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
# the shared real data: SCANREEL_SHARED_DATA as for the tests (a worktree is not next to it)
DATA = Path(os.environ.get("SCANREEL_SHARED_DATA", ROOT.parent / "shared" / "data"))

from addon.core.distance import mesh_distance  # noqa: E402
from addon.core.simplify import SimplifyOptions, simplify  # noqa: E402
from tests import meshes  # noqa: E402
from tests.meshes import read_ascii_ply  # noqa: E402


def bunny():
    return read_ascii_ply(DATA / "stanford-bunny-mesh" / "bun_zipper.ply")


def pump_scan():
    """The pump E57 scan meshed over its scanner grid (neighbouring cells, no long edges)."""
    from addon.formats import read

    scans = read(DATA / "e57-pump" / "pumpAVisualReferenceImage.e57")
    scan = scans.scans[0]
    positions = scans.positions[scan.start:scan.stop]
    try:
        from addon.core import scanmesh  # the Delaunay issue's mesher, when it has landed
    except ImportError:
        scanmesh = None
    if scanmesh is not None:
        return scanmesh.mesh_scan_set(scans)[:2]
    rows, cols = scan.grid_shape
    lookup = np.full(rows * cols, -1, np.int64)
    lookup[scan.grid_index] = np.arange(len(positions))
    grid = lookup.reshape(rows, cols)
    a, b = grid[:-1, :-1].ravel(), grid[:-1, 1:].ravel()
    c, d = grid[1:, :-1].ravel(), grid[1:, 1:].ravel()
    tris = np.r_[np.c_[a, b, d], np.c_[a, d, c]]
    tris = tris[(tris >= 0).all(axis=1)]
    p = positions[tris]
    longest = np.max([np.linalg.norm(p[:, i] - p[:, (i + 1) % 3], axis=1) for i in range(3)],
                     axis=0)
    tris = tris[longest < 5 * np.median(longest)]  # depth jumps are not surface
    used, inverse = np.unique(tris.ravel(), return_inverse=True)
    return positions[used], inverse.reshape(-1, 3).astype(np.int32)


def torus(nu=1000, nv=1000, R=1.0, r=0.3):
    """The benchmark's bumpy torus: minor radius ``r (1 + 0.1 sin 5u cos 3v)``."""
    return meshes.torus(nu, nv, R, r, minor=lambda U, V: r * (1 + 0.1 * np.sin(5 * U) * np.cos(3 * V)))


# ------------------------------------------------------------------ tools

def ours(method, close_holes=0):
    def run(P, T, ratio):
        # the target is a share of the input's faces, also when holes add closing faces
        out = simplify(P, T, target_count=int(round(ratio * len(T))), method=method,
                       close_holes=close_holes)
        return out[0], out[1]
    return run


def fqms(P, T, ratio):
    import fast_simplification
    return fast_simplification.simplify(P.astype(np.float32), T, target_reduction=1 - ratio)


def meshopt(P, T, ratio):
    """meshoptimizer's ``simplify`` (its default: borders may move; ``target_error`` 1.0 of the
    mesh extent, so the face count, not the error, stops it as for the other tools)."""
    import meshoptimizer
    idx = np.ascontiguousarray(T, np.uint32).ravel()
    dest = np.empty_like(idx)
    count = meshoptimizer.simplify(dest, idx, np.ascontiguousarray(P, np.float32),
                                   target_index_count=3 * int(round(ratio * len(T))),
                                   target_error=1.0)
    used, inverse = np.unique(dest[:count], return_inverse=True)
    return P[used], inverse.reshape(-1, 3).astype(np.int32)


def meshlab(P, T, ratio, preserveboundary=False, preservetopology=False):
    import pymeshlab
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(P, T))
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=int(round(ratio * len(T))),
                                                preserveboundary=preserveboundary,
                                                preservetopology=preservetopology)
    m = ms.current_mesh()
    return m.vertex_matrix(), m.face_matrix()


def meshlab_keep_holes(P, T, ratio):
    """pymeshlab with its border and topology kept, the only peer setting that keeps holes as
    ours does by default (it stops where no collapse keeps them, far above a 1 % target)."""
    # (both options are always passed: pymeshlab keeps a filter's last options for the
    # next call in the same process)
    return meshlab(P, T, ratio, preserveboundary=True, preservetopology=True)


def blender_decimate(P, T, ratio):
    import bpy
    from addon.blender.mesh_bridge import mesh_positions, mesh_triangles, new_mesh

    mesh = new_mesh("bench", P, T)
    obj = bpy.data.objects.new("bench", mesh)
    bpy.context.scene.collection.objects.link(obj)
    mod = obj.modifiers.new("Decimate", 'DECIMATE')
    mod.ratio = ratio
    try:
        depsgraph = bpy.context.evaluated_depsgraph_get()
        evaluated = obj.evaluated_get(depsgraph)
        out = evaluated.to_mesh()
        result = mesh_positions(out), mesh_triangles(out)[0]
        evaluated.to_mesh_clear()
    finally:
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)
    return result


def timed(fn, P, T, ratio, repeat=1):
    """Result of ``fn`` and the median of ``repeat`` wall-clock times (this machine is shared,
    single runs vary by 10-20 %)."""
    seconds = []
    for _ in range(repeat):
        t = time.perf_counter()
        p, t2 = fn(P, T, ratio)
        seconds.append(time.perf_counter() - t)
    return p, t2, float(np.median(seconds))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="skip the 2 M-face case")
    parser.add_argument("--samples", type=int, default=200_000)
    parser.add_argument("--repeat", type=int, default=3,
                        help="timed runs per tool on the 2 M-face case (median reported)")
    parser.add_argument("--no-blender", action="store_true")
    parser.add_argument("--methods", default="quadric,melax,random")
    parser.add_argument("--cases", default="bunny,pump-scan,torus-2M",
                        help="comma-separated subset of the cases")
    parser.add_argument("--ratios", default="0.1,0.01")
    parser.add_argument("--close-holes", type=int, default=16,
                        help="also run ours with close_holes=N on the scan (0: don't)")
    parser.add_argument("--peers",
                        default="fast-simplification,pymeshlab,meshoptimizer,blender-decimate",
                        help="comma-separated subset of the peers")
    parser.add_argument("--memory", action="store_true",
                        help="only measure peak memory (ours and fast-simplification, tori of "
                             "0.5, 2 and 4 M faces to 10 %%, one process each)")
    parser.add_argument("--memory-child", nargs=2, metavar=("TOOL", "K"), help=argparse.SUPPRESS)
    parser.add_argument("--profile", action="store_true",
                        help="only time the stages of ours (quadric) on the 2 M-face torus at "
                             "each of --ratios, each numba kernel apart")
    args = parser.parse_args()
    if args.profile:
        return profile([float(r) for r in args.ratios.split(",")], args.repeat)
    if args.memory_child:
        return memory_child(args.memory_child[0], int(args.memory_child[1]))
    if args.memory:
        return memory()

    tools = [(f"ours-{m}", ours(m)) for m in args.methods.split(",")]
    peers = args.peers.split(",")
    tools += [(name, fn) for name, fn in (("fast-simplification", fqms), ("pymeshlab", meshlab),
                                          ("meshoptimizer", meshopt))
              if name in peers]
    if not args.no_blender and "blender-decimate" in peers:
        import bpy  # noqa: F401  (imported once, before timing)
        bpy.ops.wm.read_factory_settings(use_empty=True)
        tools.append(("blender-decimate", blender_decimate))

    # warm up numba (compilation is cached on disk, but the first load still costs a little)
    wp, wt = torus(40, 20)
    for m in args.methods.split(","):
        simplify(wp, wt, target_ratio=0.5, method=m)
    # and the pass path big meshes take (forced on the small mesh)
    simplify(wp, wt, target_ratio=0.1, options=SimplifyOptions(pass_switch_faces=0))
    mesh_distance(wp, wt, wp, wt, n_samples=1000)

    cases = [("bunny", bunny), ("pump-scan", pump_scan)]
    if not args.quick:
        cases.append(("torus-2M", torus))
    cases = [c for c in cases if c[0] in args.cases.split(",")]
    print(f"{'case':<12}{'ratio':>6} {'tool':<22}{'faces':>9}{'seconds':>9}{'RMS/diag':>11}"
          f"{'Hausdorff/diag':>15}")
    for name, make in cases:
        P, T = make()
        print(f"# {name}: {len(P):,} vertices, {len(T):,} faces")
        case_tools = list(tools)
        if name == "pump-scan" and args.close_holes:
            # scans are full of dropout holes, which ours keeps by default; the peers close
            # holes as they go (pump at 1 %: 336 border loops kept by ours, 73 left by Decimate)
            methods = args.methods.split(",")
            case_tools[len(methods):len(methods)] = [
                (f"ours-{m}-holes{args.close_holes}", ours(m, args.close_holes)) for m in methods]
        if name == "pump-scan" and "pymeshlab" in peers:
            case_tools.append(("pymeshlab-keep-holes", meshlab_keep_holes))
        for ratio in (float(r) for r in args.ratios.split(",")):
            rows = {}
            for tool, fn in case_tools:
                if tool == "ours-melax" and len(T) > 1_000_000:
                    continue  # the issue times quadric on this case
                if tool == "ours-random" and len(T) > 1_000_000:
                    continue
                slow_peer = tool in ("pymeshlab", "blender-decimate")
                repeat = 1 if slow_peer else args.repeat
                p, t2, seconds = timed(fn, P, T, ratio, repeat)
                d = mesh_distance(P, T, p, t2, n_samples=args.samples)
                rows[tool] = (seconds, d["rms"], d["hausdorff"])
                print(f"{name:<12}{ratio:>6} {tool:<22}{len(t2):>9,}{seconds:>9.2f}"
                      f"{d['rms']:>11.3e}{d['hausdorff']:>15.3e}", flush=True)
                if (tool == "pymeshlab-keep-holes" and "ours-quadric" in rows
                        and len(t2) > round(ratio * len(T))):
                    # it stops above the target: compare ours, holes kept too, at its count
                    p, t2, seconds = timed(ours("quadric"), P, T, len(t2) / len(T))
                    d = mesh_distance(P, T, p, t2, n_samples=args.samples)
                    rows["ours-quadric-same-faces"] = (seconds, d["rms"], d["hausdorff"])
                    print(f"{name:<12}{ratio:>6} {'ours-quadric-same-faces':<22}{len(t2):>9,}"
                          f"{seconds:>9.2f}{d['rms']:>11.3e}{d['hausdorff']:>15.3e}", flush=True)
            for suffix in ("", f"-holes{args.close_holes}"):
                report(rows, suffix)
            if "ours-quadric-same-faces" in rows:
                q, k = rows["ours-quadric-same-faces"], rows["pymeshlab-keep-holes"]
                print(f"{'':<12}{'':>6} holes kept, same faces: quadric/pymeshlab-keep-holes "
                      f"RMS x{q[1] / k[1]:.3f}, Hausdorff x{q[2] / k[2]:.3f}")


def report(rows, suffix):
    """Ratios to the peers and the issue's goals for one variant of ours (``suffix``)."""
    q = rows.get("ours-quadric" + suffix)
    if q:
        for tool in ("fast-simplification", "pymeshlab", "meshoptimizer", "blender-decimate"):
            if tool in rows:
                s, rms, h = rows[tool]
                print(f"{'':<12}{'':>6} quadric{suffix}/{tool}: time x{q[0] / s:.2f}, "
                      f"RMS x{q[1] / rms:.3f}, Hausdorff x{q[2] / h:.3f}")
        if "fast-simplification" in rows:
            s = rows["fast-simplification"][0]
            print(f"{'':<12}{'':>6} goal time{suffix} <= fast-simplification's ({s:.2f} s): "
                  f"{'MET' if q[0] <= s else 'NOT MET'}")
        peers = [rows[t][1] for t in ("pymeshlab", "blender-decimate") if t in rows]
        if peers:
            print(f"{'':<12}{'':>6} goal RMS{suffix} <= best of pymeshlab/Blender "
                  f"({min(peers):.3e}): {'MET' if q[1] <= min(peers) else 'NOT MET'}")
    melax, rand = rows.get("ours-melax" + suffix), rows.get("ours-random" + suffix)
    if melax and rand:
        ratio_mr = melax[1] / rand[1]
        print(f"{'':<12}{'':>6} melax{suffix}/random{suffix} RMS x{ratio_mr:.3f} "
              f"(goal <= 0.5: {'MET' if ratio_mr <= 0.5 else 'NOT MET'})")


def profile(ratios, repeat):
    """Where ours spends its time on the 2 M-face torus: every stage the driver calls (each
    numba kernel apart, the pass kernels' blocks summed over their threads, so their sum may
    exceed the wall time) and the wall time of the whole call, the best of ``repeat`` runs."""
    from collections import defaultdict

    from addon.core.simplify import driver

    names = ("_build_refs", "_topology", "_split_fans", "face_quadrics", "boundary_quadrics",
             "_face_normals", "_close_inner_holes", "_candidates_block", "_candidates_collect",
             "_blocks_plan", "_apply_block", "_blocks_finish", "_pass_apply", "_shuffled_runs",
             "_fill_heap", "_heap_steps", "_each_block")
    spent = defaultdict(float)
    calls = defaultdict(int)

    def wrap(name, fn):
        def timed_call(*args, **kwargs):
            calls[name] += 1
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - t
        return timed_call

    originals = {name: getattr(driver, name) for name in names}
    original_result = driver.Simplifier.result
    wp, wt = torus(40, 20)
    simplify(wp, wt, target_ratio=0.1, options=SimplifyOptions(pass_switch_faces=0))
    P, T = torus()
    print(f"# torus: {len(P):,} vertices, {len(T):,} faces")
    try:
        for name, fn in originals.items():
            setattr(driver, name, wrap(name, fn))
        driver.Simplifier.result = wrap("result", original_result)
        for ratio in ratios:
            best = None
            for _ in range(repeat):
                spent.clear()
                calls.clear()
                t = time.perf_counter()
                simplify(P, T, target_ratio=ratio)
                wall = time.perf_counter() - t
                if best is None or wall < best[0]:
                    best = (wall, dict(spent), dict(calls))
            wall, stages, counts = best
            print(f"ratio {ratio}: {wall:.2f} s wall (best of {repeat}); "
                  f"{counts.get('_candidates_collect', 0)} passes, "
                  f"{counts.get('_heap_steps', 0)} heap steps")
            for name, seconds in sorted(stages.items(), key=lambda kv: -kv[1]):
                print(f"  {name:<22}{seconds:>8.3f} s {100 * seconds / wall:>6.1f} %"
                      f"{counts[name]:>6} calls")
            inside = sum(v for k, v in stages.items()
                         if k not in ("_candidates_block", "_apply_block"))
            print(f"  {'(rest: numpy/Python)':<22}{wall - inside:>8.3f} s")
    finally:
        for name, fn in originals.items():
            setattr(driver, name, fn)
        driver.Simplifier.result = original_result


def _rss_mib():
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status (Linux only)")


def _status_mib(key):
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024
    raise RuntimeError(f"no {key} in /proc/self/status (Linux only)")


def memory_child(tool, k, ratio=0.1):
    """In a fresh process: simplify a k x k torus to ``ratio`` and print the faces, the peak
    resident memory above what the process held before (the input mesh and the loaded
    libraries) and the whole peak, in MiB.

    The high-water mark (VmHWM: numpy's and numba's allocations too, which tracemalloc may not
    see) is reset once the input is built, so the torus's own temporaries do not count."""
    import resource

    fn = {"ours": ours("quadric"), "fast-simplification": fqms}[tool]
    wp, wt = torus(40, 20)
    fn(wp, wt, 0.5)  # load numba's compiled kernels (or the C++ module) first
    P, T = torus(k, k)
    try:
        with open("/proc/self/clear_refs", "w") as clear:
            clear.write("5")  # resets VmHWM to the current RSS
        reset = True
    except OSError:
        reset = False
    before = _rss_mib()
    fn(P, T, ratio)
    if reset:
        peak = _status_mib("VmHWM")
    else:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    print(f"{len(T)} {peak - before:.1f} {peak:.1f}")


def memory():
    """Peak memory of ours and fast-simplification, side by side, at three mesh sizes."""
    import subprocess

    print(f"{'faces':>10} {'tool':<22}{'peak MiB':>9}{'bytes/face':>11}"
          f"{'whole peak MiB':>15}{'bytes/face':>11}")
    for k in (500, 1000, 1414):
        peaks = {}
        for tool in ("ours", "fast-simplification"):
            out = subprocess.run([sys.executable, __file__, "--memory-child", tool, str(k)],
                                 check=True, capture_output=True, text=True).stdout.split()
            faces, peaks[tool], whole = int(out[-3]), float(out[-2]), float(out[-1])
            print(f"{faces:>10,} {tool:<22}{peaks[tool]:>9.0f}"
                  f"{peaks[tool] * 2**20 / faces:>11.0f}{whole:>15.0f}"
                  f"{whole * 2**20 / faces:>11.0f}", flush=True)
        ratio = peaks["ours"] / peaks["fast-simplification"]
        print(f"{'':>10} ours/fast-simplification peak memory x{ratio:.2f}")


if __name__ == "__main__":
    main()
