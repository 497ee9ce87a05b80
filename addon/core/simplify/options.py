"""The simplifier's tuning, as one frozen options object, and the layout of the kernel bundles.

:class:`SimplifyOptions` holds every knob the driver and the kernels read (none is a module
constant any more: a caller that wants other values, the warm-up forcing the pass path or a test,
passes its own object, so nothing is patched at run time and two calls cannot see each other's
settings). What each default was chosen from, with the figures, is in the notes of
``tests/bench/bench_simplify.py``.

The numba kernels take their arrays in a few tuples grouped by meaning instead of dozens of
positional arguments (every kernel unpacks them at entry, in this order):

=========== ===========================================================================
``geom``    ``(P, Q, W, C, T, N0)``: positions (n, 3) float64 in the unit box, quadrics
            (n, 10) float64, plane weights (n,) float64, colours (n, 3) float64 (zeros when
            unused: (1, 3)), triangles (m, 3) int32, the input face normals (m, 3) float32
``flags``   ``(tdead, vdead, version, moved, bnd, locked)``: (m,) bool, (n,) bool, (n,)
            int64, (n,) bool, (n,) bool, (n,) bool
``refs``    ``(R, tstart, tcount)``: vertex -> faces lists, ``R[tstart[v]:tstart[v] +
            tcount[v]]`` (int32, int64, int64); ``R`` may be reallocated, so kernels return it
``scratch`` ``(mark, mark2, buf, buf2, buf3, qbuf, pbuf)``: (n,) int64 stamps, (n + 1,)
            int64 ring buffers, (10,) and (3,) float64
``opts``    ``(method, keep_boundary, params)``: the method's code, bool, and the float64
            ``params`` row below (:func:`kernel_params`)
``heap``    ``(H, E, F)``: the heap, its edge pool and free rows (see ``heap.py``)
``props``   ``(ccost, ca, other, bkeep)``: a pass's proposals (see ``passes.py``)
``state``   (8,) int64 counters (see ``heap.py``, :data:`STATE_FIELDS`)
=========== ===========================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..quadric import BOUNDARY_WEIGHT

METHODS = ("quadric", "melax", "random")
QUADRIC, MELAX, RANDOM = 0, 1, 2

INF = np.inf
#: what ``checks.collapse_turn`` returns for a collapse that may not be made (below any cosine)
REJECTED = -2.0

#: rows of the ``params`` array the kernels read (see :func:`kernel_params`)
P_MIN_COS, P_MAX_ERR2, P_COLOR_W2, P_TURN_COS, P_TURN_PENALTY = 0, 1, 2, 3, 4
P_SPAN_HEAP, P_SPAN_PASS, P_MELAX_FLOOR, P_MELAX_BORDER_BEND = 5, 6, 7, 8
N_PARAMS = 9

#: the (8,) int64 ``state`` array: refs fill, heap size, live faces, stamp, collapses,
#: collapses at the last heap build, finished flag, free pool rows
STATE_FIELDS = ("refs_fill", "heap_size", "live_faces", "stamp", "collapses", "collapses_at_build",
                "done", "free_rows")


@dataclass(frozen=True)
class SimplifyOptions:
    """Tuning of the simplifier (the defaults are what the benchmarks chose).

    Costs and checks
        ``melax_curvature_floor``: the Melax cost is the edge length times (sine of half the
        bend + this): on flat parts short edges go first. ``melax_border_bend``: weight of a
        border's own bend against a bend of the surface. ``turn_angle`` (degrees) and
        ``turn_penalty``: in the quadric heap a collapse that turns a face normal by more than
        the angle costs that many times as much (0: off; not on border vertices, whose border
        planes hold them). ``span_weight``: weight of the span error (how far the edges a
        collapse leaves stray from the surface between their ends) added to a quadric
        collapse's cost in the heap (0: off), and in the passes too with ``span_in_passes``.
        ``max_flip_angle``: the largest turn of a face normal a collapse may cause (degrees).
        ``boundary_weight``: weight of a border plane against its edge's squared length, for
        targets of ``boundary_ratio`` of the faces and more; below, it falls with the square
        root of the ratio (:func:`boundary_weight`).
    Holes
        ``close_holes="auto"`` closes holes of fewer than ``auto_hole_factor / sqrt(ratio)``
        border edges, at most ``auto_hole_max_edges``.
    Parts
        With a face target, connected parts whose area is under ``small_part_factor`` times the
        result's mean face area (total area / target) are dropped first, unless
        ``close_holes=0`` (0: keep every part; the largest part and parts with a locked vertex
        always stay).
    Passes (quadric and Melax on big meshes, see ``passes.py``)
        They run while more than ``pass_switch_faces`` faces and more than ``pass_until``
        times the target are left; the exact heap does the rest. A pass accepts proposals up
        to ``pass_error_factor`` times the cost of the proposal at ``pass_share`` of the sorted
        list, and none runs for fewer collapses than ``pass_min_share`` of the proposals.
        Proposals are applied by cost rounded to ``pass_steps_per_octave`` (first pass) and
        ``pass_steps_later`` steps per doubling (0: exact order), in vertex order within a step;
        the first pass scrambles the vertex order inside runs of ``2**pass_shuffle_bits``
        indices (0: plain order). ``pass_blocks`` ranges of vertices apply their proposals at
        once (fixed, not the thread count, so results match on every machine).
    Threads
        ``cost_blocks``: blocks of vertices the edge costs are cut into (None: the thread
        count, at most 8); the result does not depend on it.
    """

    melax_curvature_floor: float = 0.25
    melax_border_bend: float = 0.5
    turn_angle: float = 30.0
    turn_penalty: float = 2.0
    span_weight: float = 0.0
    span_in_passes: bool = True
    max_flip_angle: float = 89.0
    boundary_weight: float = BOUNDARY_WEIGHT
    boundary_ratio: float = 0.1
    auto_hole_factor: float = 3.0
    auto_hole_max_edges: int = 64
    small_part_factor: float = 0.5
    pass_switch_faces: int = 100_000
    pass_until: float = 1.25
    pass_share: float = 1.0
    pass_error_factor: float = 1.5
    pass_min_share: float = 0.15
    pass_steps_per_octave: int = 1
    pass_steps_later: int = 2
    pass_shuffle_bits: int = 4
    pass_blocks: int = 8
    cost_blocks: int | None = None


DEFAULT_OPTIONS = SimplifyOptions()


def boundary_weight(options: SimplifyOptions, ratio: float) -> float:
    """The border planes' weight for a target of ``ratio`` (0..1) of the faces.

    ``options.boundary_weight`` down to ``options.boundary_ratio``, then times
    ``sqrt(ratio / boundary_ratio)``. The border planes hold scan borders, which are jagged; at
    a high reduction the faces they hold there are missed inside, where the large surfaces
    bend: the demo at 1 % of the faces scored 2.50x its unsimplified RMS at 300 k points with the
    full weight and 1.78x with 1, while at 10 % the full weight stays the best (the pump scan:
    1 best at 1 %, 3 at 10 %; figures: the notes of ``tests/bench/bench_quality.py``).
    """
    full = float(options.boundary_weight)
    edge = float(options.boundary_ratio)
    if not (ratio < edge) or edge <= 0.0:
        return full
    return full * math.sqrt(max(ratio, 0.0) / edge)


def kernel_params(options: SimplifyOptions, max_err2: float, color_w2: float) -> np.ndarray:
    """The (N_PARAMS,) float64 row of scalars the kernels read (``P_*`` rows)."""
    p = np.zeros(N_PARAMS)
    p[P_MIN_COS] = math.cos(math.radians(options.max_flip_angle))
    p[P_MAX_ERR2] = max_err2
    p[P_COLOR_W2] = color_w2
    p[P_TURN_COS] = math.cos(math.radians(options.turn_angle))
    p[P_TURN_PENALTY] = options.turn_penalty
    p[P_SPAN_HEAP] = options.span_weight
    p[P_SPAN_PASS] = options.span_weight if options.span_in_passes else 0.0
    p[P_MELAX_FLOOR] = options.melax_curvature_floor
    p[P_MELAX_BORDER_BEND] = options.melax_border_bend
    return p
