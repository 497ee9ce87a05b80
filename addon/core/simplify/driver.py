"""The driver: input checks, set-up (topology, fan split, quadrics), then passes and the heap
(or the random sweep) in bounded steps, and the result with its birth map."""

from __future__ import annotations

import math
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .. import mesh as meshutil
from ..holes import close_small_holes
from ..quadric import boundary_quadrics, face_quadrics, get_num_threads
from .heap import _fill_heap, _heap_steps, _new_heap
from .options import (DEFAULT_OPTIONS, INF as _INF, MELAX as _MELAX, METHODS,
                      QUADRIC as _QUADRIC, RANDOM as _RANDOM, SimplifyOptions, boundary_weight,
                      kernel_params)
from .passes import (_apply_block, _blocks_finish, _blocks_plan, _candidates_block,
                     _candidates_collect, _pass_apply, _redo_block, _shuffled_runs)
from .prepare import _close_inner_holes, _drop_small_parts, auto_hole_edges
from .sweep import _random_steps
from .topology import _build_refs, _face_normals, _split_fans, _topology


_pool_lock = threading.Lock()
_pool = None
_pool_size = 0


def _each_block(work, blocks):
    """``work(b)`` for every block ``b`` in ``range(blocks)``, on numba's thread count of
    threads (the pass kernels release the GIL); one after the other with one thread. Any
    exception a block raised is raised here, after all blocks ran."""
    threads = min(get_num_threads(), blocks)
    if threads <= 1:
        for b in range(blocks):
            work(b)
        return
    global _pool, _pool_size
    with _pool_lock:
        if _pool is None or _pool_size < threads:
            _pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="scanreel-simplify")
            _pool_size = threads
        pool = _pool
    for future in [pool.submit(work, b) for b in range(blocks)]:
        future.result()


class SimplifyCancelled(Exception):
    """Raised when the ``progress`` callback asks to stop; the input is left untouched."""


class Simplifier:
    """Resumable simplification: :meth:`step` does a bounded amount of work, so a caller (the
    Blender operator's timer) can report progress and cancel between steps.

    Parameters are those of :func:`simplify`. The inputs are copied, never modified.
    """

    def __init__(self, positions, triangles, *, target_ratio=None, target_count=None,
                 max_error=None, method="quadric", attributes=None, color_weight=1.0,
                 keep_boundary=True, close_holes="auto", locked=None, seed=0, what="mesh",
                 options=None):
        if options is None:
            options = DEFAULT_OPTIONS
        elif not isinstance(options, SimplifyOptions):
            raise ValueError(f"{what}: options must be a SimplifyOptions, "
                             f"got {type(options).__name__}")
        self.options = opt = options
        if method not in METHODS:
            raise ValueError(f"{what}: unknown simplification method {method!r}, "
                             f"expected one of {', '.join(METHODS)}")
        positions = meshutil.check_positions(positions, what)
        n = len(positions)
        if n == 0:
            raise ValueError(f"{what}: the mesh is empty (no vertices)")
        triangles = meshutil.check_triangles(triangles, n, what)
        if len(triangles) == 0:
            raise ValueError(f"{what}: the mesh has no faces to simplify")
        repeated = ((triangles[:, 0] == triangles[:, 1]) | (triangles[:, 1] == triangles[:, 2])
                    | (triangles[:, 2] == triangles[:, 0]))
        # faces that repeat a vertex carry no surface; they are dropped, not simplified
        self.n_dropped = int(repeated.sum())
        triangles = triangles[~repeated]
        self.n_closed = 0
        # int32 indices (vertex and face ids fit: check_triangles gives int32): T and the face
        # lists R are the biggest per-face arrays (R has room for twice the references)
        T = triangles.astype(np.int32)
        built = None  # the face lists and topology of T, when built before closing holes
        if isinstance(close_holes, str):
            if close_holes != "auto":
                raise ValueError(f"{what}: close_holes must be an int or 'auto', got {close_holes!r}")
            max_edges = auto_hole_edges(len(triangles), target_ratio, target_count, opt)
            close = _close_inner_holes
        else:
            max_edges = int(close_holes) if close_holes else 0
            close = close_small_holes
        if max_edges:
            # the topology first (it is needed anyway): a mesh without border edges has no
            # hole, and the border walk would find that out by sorting every half-edge (0.8 s
            # of a closed 2 M-face torus)
            built = _build_refs(T, n)
            built = built + _topology(T, n, built[0], built[1], built[2])
            if len(built[7]):  # border edges
                triangles, self.n_closed = close(positions, triangles, max_edges)
                if self.n_closed:
                    T, built = triangles.astype(np.int32), None
        m = len(triangles)
        if m == 0:
            raise ValueError(f"{what}: all {self.n_dropped} faces are degenerate "
                             "(each repeats a vertex)")
        if target_ratio is None and target_count is None and max_error is None:
            raise ValueError(f"{what}: give target_ratio, target_count or max_error")
        if target_ratio is not None and target_count is not None:
            raise ValueError(f"{what}: give target_ratio or target_count, not both")
        if target_ratio is not None:
            if not (0.0 <= float(target_ratio) <= 1.0):
                raise ValueError(f"{what}: target_ratio must lie in [0, 1], got {target_ratio}")
            target = int(round(float(target_ratio) * m))
        elif target_count is not None:
            target = int(target_count)
            if target < 0:
                raise ValueError(f"{what}: target_count must be >= 0, got {target}")
            if target > m:
                raise ValueError(f"{what}: target of {target} faces is above the mesh's "
                                 f"{m} faces; nothing to simplify")
        else:
            target = 0
        # the share of faces kept, read by the border weight; with a target of 0 (as far as
        # max_error or the checks allow) the borders keep their full weight
        ratio = target / m if target > 0 else 1.0
        if max_error is not None and not (float(max_error) >= 0.0):
            raise ValueError(f"{what}: max_error must be >= 0, got {max_error}")
        if locked is not None:
            locked = np.asarray(locked, dtype=bool)
            if locked.shape != (n,):
                raise ValueError(f"{what}: locked must be ({n},) bool, got shape {locked.shape}")
        # parts too small for the target are dropped first, or they keep a face each and the
        # large surfaces pay for it (see prepare._drop_small_parts); close_holes=0 keeps the
        # topology as it is, every part included
        self.n_parts_dropped = 0
        if target < m and (isinstance(close_holes, str) or bool(close_holes)):
            triangles, self.n_parts_dropped = _drop_small_parts(
                positions, T, target, opt.small_part_factor, locked)
            if self.n_parts_dropped:
                m = len(triangles)
                T, built = triangles, None

        n_input = n
        self.method = METHODS.index(method)
        self.target = target
        self.m0 = m
        self.original = positions  # the input's coordinates, read through origin in result()
        lo = positions.min(axis=0)
        scale = float((positions.max(axis=0) - lo).max())
        scale = scale if scale > 0.0 else 1.0
        self.lo, self.scale = lo, scale
        self.P = (positions - lo) / scale
        self.T = T
        if built is None:
            built = _build_refs(T, n)
            built = built + _topology(T, n, built[0], built[1], built[2])
        self.R, self.tstart, self.tcount, used, self.bnd, bad, fans, et, ea, eb = built
        del built
        # origin: the input vertex each vertex here stands for (copies of split fans past n)
        self.origin = np.arange(n, dtype=np.int32)
        # quadric only: Melax and random never move a vertex, so a copy that goes along its
        # border would part two hole rims that touched, which they keep apart from the budget
        if fans.any() and self.method == _QUADRIC:
            copies = _split_fans(self.T, n, self.R, self.tstart, self.tcount, fans)
            self.origin = np.concatenate([self.origin, copies.astype(np.int32)])
            n = len(self.origin)
            self.P = self.P[self.origin]
            if locked is not None:
                locked = locked[self.origin]
            self.R, self.tstart, self.tcount, used = _build_refs(self.T, n)
            self.bnd, bad, fans, et, ea, eb = _topology(self.T, n, self.R, self.tstart,
                                                        self.tcount)
        #: vertices added by splitting fans (see ``_split_fans``)
        self.n_split = n - n_input
        self.locked = bad.copy() if locked is None else (bad | locked)
        self.Q = np.zeros((n, 10))
        self.W = np.zeros(n)
        face_quadrics(self.P, self.T, self.Q, self.W)
        self.keep_boundary = bool(keep_boundary)
        if self.keep_boundary and len(et):
            boundary_quadrics(self.P, self.T, et, ea, eb, self.Q, self.W,
                              boundary_weight(opt, ratio))

        self.C = np.zeros((1, 3))
        self.color_w2 = 0.0
        colors = (attributes or {}).get("colors")
        if colors is not None and self.method == _QUADRIC and color_weight > 0:
            colors = np.asarray(colors)
            if colors.shape[0] != n_input or colors.ndim != 2 or colors.shape[1] < 3:
                raise ValueError(f"{what}: colors must be ({n_input}, 3), got shape {colors.shape}")
            c = colors[self.origin, :3].astype(np.float64)
            self.C = c / 255.0 if colors.dtype == np.uint8 else c
            self.color_w2 = float(color_weight) ** 2
        # without colours C stays (1, 3): only the quadric cost reads it, when color_w2 > 0

        self.tdead = np.zeros(m, bool)
        self.N0 = _face_normals(self.P, self.T)
        self.vdead = np.zeros(n, bool)
        self.version = np.zeros(n, np.int64)
        self.moved = np.zeros(n, bool)
        self.mark = np.full(n, -1, np.int64)
        self.mark2 = np.full(n, -1, np.int64)
        self.buf = np.empty(n + 1, np.int64)
        self.buf2 = np.empty(n + 1, np.int64)
        # the third ring buffer only serves Melax's heap and the random sweep
        self.buf3 = np.empty(n + 1 if self.method != _QUADRIC else 1, np.int64)
        self.qbuf = np.zeros(10)
        self.pbuf = np.zeros(3)
        err = _INF if max_error is None else float(max_error) / scale
        self.params = kernel_params(opt, err * err, self.color_w2)
        # see options.STATE_FIELDS
        self.state = np.array([used, 0, m, 0, 0, 0, 0, 0], np.int64)
        self.rng = np.random.default_rng(seed)
        self.H, self.E, self.F = _new_heap(16)
        # edge costs run in one block of vertices per thread (the result does not depend on it)
        self.blocks = (max(1, min(get_num_threads(), 8)) if opt.cost_blocks is None
                       else int(opt.cost_blocks))
        self.passes = False
        if self.method == _RANDOM:
            self._new_sweep()
        elif target < m:
            self.switch = max(opt.pass_switch_faces, opt.pass_until * target)
            self.passes = self.method in (_QUADRIC, _MELAX) and m > self.switch
            if self.passes:
                # vertex ids in int32 (T's type); the quadric's keep and position are costed
                # again where a proposal is applied (passes._placement), Melax keeps its keep
                self.best = np.empty(n)
                self.other = np.empty(n, np.int32)
                self.ccost = np.empty(n)
                self.ca = np.empty(n, np.int32)
                self.bkeep = np.empty(n if self.method == _MELAX else 0, np.int32)
                self.touched = np.zeros(n, np.int32)
                self.low_cost = np.empty((self.blocks, n))
                self.low_from = np.empty((self.blocks, n), np.int32)
                self.pass_id = 0
            else:
                self._start_heap()
        if target >= m:
            self.state[6] = 1

    # the kernel bundles (see :mod:`.options`); R, H, E and F are reallocated by the kernels,
    # so the tuples are built for each call
    def _opts(self):
        return (self.method, self.keep_boundary, self.params)

    def _geom(self):
        return (self.P, self.Q, self.W, self.C, self.T, self.N0)

    def _flags(self):
        return (self.tdead, self.vdead, self.version, self.moved, self.bnd, self.locked)

    def _refs(self):
        return (self.R, self.tstart, self.tcount)

    def _scratch(self):
        return (self.mark, self.mark2, self.buf, self.buf2, self.buf3, self.qbuf, self.pbuf)

    def _drop_pass_arrays(self):
        s = self
        s.best = s.other = s.ccost = s.ca = s.touched = s.low_cost = s.low_from = None
        s.bkeep = None

    def _start_heap(self):
        self.passes = False
        self.H, self.E, self.F = _new_heap(3 * self.n_faces // 2 + 16)
        self.H, self.E, self.F = _fill_heap((self.H, self.E, self.F), self.state, self._opts(),
                                            self._geom(), self._flags(), self._refs(),
                                            self.blocks)
        self.state[5] = self.state[4]

    def _one_pass(self):
        """One pass of proposals (see ``passes.py``); hands over to the heap once the mesh is
        small enough or a pass gets nowhere."""
        s, opt = self, self.options
        # collapses still wanted (an interior collapse removes two faces), leaving the last
        # part to the heap
        goal = int(math.ceil((s.n_faces - s.switch) / 2.0))
        if goal < opt.pass_min_share * s.n_faces / 2.0:
            # a pass costs as much as proposing for the whole mesh (about one vertex per two
            # faces): for only a few more collapses the heap is cheaper
            s._drop_pass_arrays()
            s._start_heap()
            return
        opts, geom, flags, refs = s._opts(), s._geom(), s._flags(), s._refs()
        work = (s.best, s.other, s.bkeep, s.low_cost, s.low_from)
        _each_block(lambda b: _candidates_block(b, opts, geom, flags, refs, work), s.blocks)
        props = (s.ccost, s.ca)
        count, redo = _candidates_collect(opts, geom, flags, refs, work, props)
        if redo:
            _each_block(lambda b: _redo_block(b, s.blocks, redo, opts, geom, flags, refs, work,
                                              props), s.blocks)
        made = 0
        if count and goal > 0:
            costs = s.ccost[:count]
            at = min(goal, max(1, int(count * opt.pass_share))) - 1
            steps = opt.pass_steps_per_octave if s.pass_id == 0 else opt.pass_steps_later
            if steps:
                # only the cost at ``at`` is needed before the order by steps: a partition,
                # not a sort of all proposals
                error_goal = opt.pass_error_factor * np.partition(costs, at)[at]
            else:
                order = np.argsort(costs, kind="stable").astype(np.int32)
                error_goal = opt.pass_error_factor * costs[order[at]]
            if steps:
                # proposal indices in int32 (the order and the plan's lists: 4 bytes each less)
                # and the sort key computed in place: these temporaries are the peak of a pass
                sel = np.flatnonzero(costs <= error_goal).astype(np.int32)
                key = costs[sel]
                np.maximum(key, 1e-300, out=key)
                np.log2(key, out=key)
                key *= steps
                np.floor(key, out=key)
                if len(sel):
                    key -= key.min()
                key = key.astype(np.int64)
                key *= len(s.P)
                vertex = s.ca[sel].astype(np.int64)
                if s.pass_id == 0 and opt.pass_shuffle_bits:
                    vertex = _shuffled_runs(vertex, opt.pass_shuffle_bits)
                key += vertex
                del vertex
                # the keys are distinct (a vertex proposes once): any sort gives this order
                order = sel[np.argsort(key)]
                del key, sel
            s.pass_id += 1
            props = (costs, s.ca[:count], s.other, s.bkeep)
            s.R, plan = _blocks_plan(order, props, error_goal, goal, geom, flags, s._refs(),
                                     s.state, opt.pass_blocks)
            refs, scratch, touched, pass_id = s._refs(), s._scratch(), s.touched, s.pass_id
            _each_block(lambda b: _apply_block(b, order, props, error_goal, opts, geom, flags,
                                               refs, scratch, touched, pass_id, plan),
                        opt.pass_blocks)
            made, order = _blocks_finish(order, s.state, plan)
            s.R, late = _pass_apply(order, props, error_goal, goal - made, s.target, s._opts(),
                                    s._geom(), s._flags(), s._refs(), s.state, s._scratch(),
                                    s.touched, s.pass_id)
            made += late
        if s.n_faces <= s.target:
            s.state[6] = 1
        elif made == 0 or s.n_faces <= s.switch:
            s._drop_pass_arrays()
            s._start_heap()

    def _new_sweep(self):
        self.order = self.rng.permutation(len(self.P)).astype(np.int64)
        self.picks = self.rng.random(len(self.P))
        self.pos = 0
        self.sweep_start = int(self.state[4])

    @property
    def done(self) -> bool:
        return bool(self.state[6])

    @property
    def n_faces(self) -> int:
        """Faces left now."""
        return int(self.state[2])

    @property
    def fraction(self) -> float:
        """Share of the work done, 0..1 (faces removed over faces to remove)."""
        if self.done:
            return 1.0
        todo = self.m0 - self.target
        return 0.0 if todo <= 0 else min(1.0, (self.m0 - self.n_faces) / todo)

    def step(self, budget: int = 200_000) -> bool:
        """Run up to ``budget`` candidate collapses; returns True once finished."""
        if self.done:
            return True
        s = self
        if s.passes:
            s._one_pass()
        elif s.method == _RANDOM:
            s.R, s.pos = _random_steps(s.order, s.picks, s.pos, budget, s.target, s._opts(),
                                       s._geom(), s._flags(), s._refs(), s.state, s._scratch())
            if not s.done and s.pos >= len(s.order):
                if s.state[4] == s.sweep_start:
                    s.state[6] = 1  # a whole sweep without a collapse: stuck
                else:
                    s._new_sweep()
        else:
            s.R, (s.H, s.E, s.F) = _heap_steps(budget, s.target, s._opts(), s._geom(),
                                               s._flags(), s._refs(), (s.H, s.E, s.F), s.state,
                                               s._scratch(), s.blocks)
        return self.done

    def result(self):
        """The current mesh: ``(positions (n', 3) float64, triangles (m', 3) int32,
        birth_vertex (n',) int32)``; unmoved vertices keep their exact input coordinates."""
        tris = self.T[~self.tdead]
        used = np.unique(tris.ravel())
        P = self.P[used]
        origin = self.origin[used]
        # copies of a split fan that still coincide (within rounding: a corner is placed at the
        # solution of its quadric) are one vertex again: ``key`` is the first such copy
        key = np.arange(len(used))
        if self.n_split:
            order = np.argsort(origin, kind="stable")
            first = np.r_[0, np.flatnonzero(np.diff(origin[order])) + 1]
            head = np.repeat(order[first], np.diff(np.r_[first, len(order)]))
            near = (np.abs(P[order] - P[head]).max(axis=1) <= 1e-12)
            key[order[near]] = head[near]
        reps, inverse = np.unique(key, return_inverse=True)
        used, P = used[reps], P[reps]
        out = self.original[self.origin[used]]  # a copy (fancy indexing)
        moved = self.moved[used]
        out[moved] = P[moved] * self.scale + self.lo
        remap = np.empty(len(self.origin), np.int64)
        remap[np.unique(tris.ravel())] = inverse.ravel()
        return out, remap[tris].astype(np.int32), self.origin[used].astype(np.int32)


def simplify(positions, triangles, *, target_ratio=None, target_count=None, max_error=None,
             method="quadric", attributes=None, color_weight=1.0, keep_boundary=True,
             close_holes="auto", locked=None, seed=0, progress=None, what="mesh",
             options=None):
    """Simplify a triangle mesh by edge collapse.

    Parameters
    ----------
    positions : (n, 3) float64
        Vertex coordinates. Not modified.
    triangles : (m, 3) int
        Vertex indices, counter-clockwise. Faces repeating a vertex are dropped first.
    target_ratio : float in [0, 1], optional
        Stop once at most ``round(target_ratio * m)`` faces are left.
    target_count : int, optional
        Stop once at most this many faces are left; above ``m`` is an error.
    max_error : float, optional
        Never make a collapse whose quadric error (area-weighted RMS distance of the new vertex
        to the planes of the input faces merged into it, in the units of ``positions``) exceeds
        this. Alone (no target) it simplifies as far as the error allows.
    method : {"quadric", "melax", "random"}
    attributes : dict, optional
        Per-vertex arrays the cost may weigh; ``"colors"`` (n, 3) uint8 (or float in 0..1)
        makes quadric collapses across colour changes expensive.
    color_weight : float
        Weight of a full colour difference, in units of the bounding box size.
    keep_boundary : bool
        Keep open borders in place (holes neither grow nor close).
    close_holes : int or "auto"
        First close every hole of at most this many border edges
        (:func:`addon.core.holes.close_small_holes`; scanner dropouts), 0 keeps every hole.
        ``"auto"`` (the default) closes the holes too small to survive the target, those whose
        rim has fewer than ``3 / sqrt(ratio)`` edges (:func:`auto_hole_edges`: 9 at 10 %, 30 at
        1 %), and none when there is only ``max_error``. The closing faces only join existing
        vertices, so ``birth_vertex`` is unaffected. Unless it is 0, a face target also drops
        the connected parts too small to get a face of the result (area under
        ``options.small_part_factor`` times the result's mean face area; never the largest part
        or one with a ``locked`` vertex): kept, each would hold a face or two of the budget and
        the large surfaces would pay for them. 0 keeps the topology: every hole and every part.
    locked : (n,) bool, optional
        Vertices that must neither move nor disappear.
    seed : int
        Seed of the random method (the others are deterministic anyway).
    progress : callable(fraction: float) -> bool, optional
        Called between chunks of work; returning True cancels with :class:`SimplifyCancelled`.
    what : str
        Name used in error messages.
    options : SimplifyOptions, optional
        Tuning (:class:`addon.core.simplify.SimplifyOptions`; the defaults when omitted).

    Returns
    -------
    positions : (n', 3) float64
    triangles : (m', 3) int32
        Counter-clockwise as the input; ``m' > target`` only when no further collapse is valid.
    birth_vertex : (n',) int32
        Input vertex each output vertex continues; vertices no face uses are dropped.

    Raises
    ------
    ValueError
        Empty mesh, bad shapes or indices, a target above the face count, bad parameters.
    SimplifyCancelled
        When ``progress`` returned True.
    """
    s = Simplifier(positions, triangles, target_ratio=target_ratio, target_count=target_count,
                   max_error=max_error, method=method, attributes=attributes,
                   color_weight=color_weight, keep_boundary=keep_boundary,
                   close_holes=close_holes, locked=locked, seed=seed, what=what,
                   options=options)
    budget = max(50_000, s.m0 // 20)
    while not s.step(budget):
        if progress is not None and progress(s.fraction):
            raise SimplifyCancelled(f"{what}: simplification cancelled")
    if progress is not None:
        progress(1.0)
    return s.result()
