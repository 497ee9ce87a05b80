"""Mesh simplification by edge collapse: quadric (Garland–Heckbert), Melax and random.

Works on ``positions`` (n, 3) float64 and ``triangles`` (m, 3) int32 (counter-clockwise) and
returns a smaller mesh plus ``birth_vertex``, the input vertex each output vertex continues, so
colours and intensities follow with ``colors[birth_vertex]`` (no attribute is blended).

One driver runs all three methods. Candidate edges sit in a 4-ary min-heap keyed by the
method's cost; an entry stores the *versions* of its two endpoints and is stale (skipped when
popped) once either endpoint has changed, so nothing is ever removed from the middle of the
heap (the "lazy deletion" of meshoptimizer and Blender's Decimate). Every popped collapse is
checked again against the current mesh before it is applied:

* topology: the link condition (the endpoints share exactly the vertices opposite the edge),
  no two faces left on the same three vertices, an interior edge between two boundary
  vertices is never collapsed (that would pinch the surface into a bow-tie);
* geometry: no face around the moved vertex turns by more than ``max_flip_angle`` or
  becomes degenerate (no normal flips, no fold-overs);
* constraints: locked vertices never move, vertices on non-manifold edges are locked (the
  non-manifold part is left alone, and no collapse takes a face from such an edge), a vertex
  where several fans touch is split into one vertex per fan first (quadric, ``_split_fans``;
  Melax and random lock it), and with ``keep_boundary`` a border vertex moves
  only along the border (quadric: border planes keep it near the border line; Melax and
  random: it lands on its border neighbour), so holes neither grow nor close;
* ``max_error``: no collapse whose quadric error exceeds it.

In the quadric heap, a collapse costs ``span_weight`` times its span error more (how far the
edges it leaves stray from the surface between their ends, see ``checks._span_error``), and one
that turns a face by more than ``turn_angle`` costs ``turn_penalty`` times as much (both applied
lazily when it is popped: it goes back with the raised cost unless it is still the cheapest).
By default holes too small to survive the target are closed first (``close_holes="auto"``).

Costs, one function per method with the same signature (``costs.py``): ``quadric``
(Garland-Heckbert at the optimal point, plus a colour term when colours are given), ``melax``
(edge length times the bend, Melax 1998) and ``random`` (the seed paper's: vertices in random
order, each collapsed into a random neighbour, ``sweep.py``).

The heap loop is a numba kernel over flat arrays (one sequential priority queue cannot be
vectorised; a pass-based numpy driver was an order of magnitude off the speed goal of 2 M faces
in about the time of fast-simplification). On big meshes the quadric and Melax methods first run
numba passes (every vertex proposes its cheapest edge, proposals applied cheapest first, see
``passes.py``) and keeps the heap for the last part, where order matters most. The
passes use every core: the proposals are costed in one block of vertices per thread, and
applied in ranges of vertices whose collapses cannot touch each other
(``passes._apply_block``), each block a sequential kernel that releases the GIL, run on a
pool of threads (``parallel=True`` kernels ran as fast but took several times as long to
compile on a fresh install); the heap is sequential.
Positions are rescaled to a unit box inside, as meshoptimizer does, so thresholds do not
depend on units.

References: M. Garland, P. Heckbert, "Surface simplification using quadric error metrics",
SIGGRAPH 1997; S. Melax, "A simple, fast and effective polygon reduction algorithm", Game
Developer 1998; T. Dey et al., "Topology preserving edge contraction", 1999 (link condition);
A. Kapoulkine, meshoptimizer ``simplifier.cpp``.

The package, by concern (the kernels take their arrays in bundles, see :mod:`.options`):

================ ==========================================================================
``options.py``   :class:`SimplifyOptions` (every tuning knob, a frozen dataclass), bundles
``topology.py``  vertex -> face lists, boundary / non-manifold vertices, fan split, rings
``costs.py``     the quadric and Melax edge costs (one signature) and :func:`_edge_cost`
``checks.py``    legality of a collapse: roles, link condition, flips, error bound, span
``collapse.py``  applying a collapse, compacting the face lists
``heap.py``      the exact stage: a 4-ary heap with lazy deletion
``passes.py``    the pass stage for big meshes (proposals, block-parallel application)
``sweep.py``     the random method's loop
``prepare.py``   which small holes to close first, and closing them
``driver.py``    :class:`Simplifier` (resumable) and :func:`simplify`
================ ==========================================================================

The figures behind the defaults are in the notes of ``tests/bench/bench_simplify.py``.
"""

from .driver import Simplifier, SimplifyCancelled, simplify
from .options import DEFAULT_OPTIONS, METHODS, SimplifyOptions
from .passes import _shuffled_runs  # noqa: F401  (tested directly)
from .prepare import auto_hole_edges

__all__ = ["DEFAULT_OPTIONS", "METHODS", "Simplifier", "SimplifyCancelled", "SimplifyOptions",
           "auto_hole_edges", "simplify"]
