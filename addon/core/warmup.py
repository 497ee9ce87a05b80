"""First-use compile of the simplifier's numba kernels, in the foreground or in a thread.

:mod:`addon.core.simplify` runs ``@njit(cache=True)`` kernels. In a fresh install nothing is
cached, so the first simplification compiles them (about half a minute for the heap path, and
about twenty seconds more the first time a mesh of over ``pass_switch_faces`` faces (see
:class:`simplify.SimplifyOptions`) takes the pass path); later runs load them from numba's
cache in under a second.
:func:`warm_up` triggers all of those compiles at once by simplifying a small generated grid
(``positions`` (n, 3) float64, ``triangles`` (m, 3) int32) with the real :class:`Simplifier`,
so every kernel is compiled for exactly the argument types a real run passes; it can be limited
to the methods (and the path) a caller needs. :class:`WarmUp` runs it in a daemon thread, so
that the Blender operator can keep its UI alive meanwhile. :func:`compile_in_background` runs it
in a child process (``python -m addon.core.warmup``) that fills numba's on-disk cache while the
caller does something else (a script reading and meshing a scan); :func:`wait_for_background`,
called just before the first simplification, waits for it, so that call loads the kernels from
the cache instead of compiling them a second time.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np

from . import simplify
from .background import BackgroundJob

#: vertices along each side of the warm-up grid: 2 * 23 * 23 = 1058 faces, enough for a pass to
#: run once the pass switch is lowered (see ``_new_simplifier``), small enough to cost
#: milliseconds once the kernels are cached
GRID_SIDE = 24

#: the options that make the warm-up grid take the pass path (the heap finishes it)
PASS_PATH = simplify.SimplifyOptions(pass_switch_faces=0)

_warm = False
# two overlapping warm-ups would only compile the same kernels twice: one at a time
_warm_up_lock = threading.Lock()
_shared_lock = threading.Lock()
_shared = None
#: the methods (``"quadric"``...) :func:`warm_up` finished in this process, with the pass path
_warmed = set()
#: the methods it finished on the heap path only (``passes=False``)
_warmed_heap = set()
#: the child process started by :func:`compile_in_background` (its ``process``), until waited
#: for; stopped when this process exits
BACKGROUND = BackgroundJob()


def _warm_up_grid(k=GRID_SIDE):
    """A bumpy k x k grid with per-vertex colours: ``positions`` (k*k, 3) float64,
    ``triangles`` (2 (k-1)^2, 3) int32 counter-clockwise from +Z, ``colors`` (k*k, 3) uint8.

    The bumps give the quadric and Melax costs real curvature to work on (a flat grid collapses
    at zero cost and could skip branches); the open border makes the boundary kernels run; one
    more triangle touching only the grid's first corner makes that corner a bow-tie, so the
    fan split runs (the two extra vertices make it ``k*k + 2`` positions).
    """
    x, y = np.meshgrid(np.linspace(0.0, 1.0, k), np.linspace(0.0, 1.0, k), indexing="xy")
    z = 0.08 * np.sin(2.5 * np.pi * x) * np.cos(2.0 * np.pi * y)
    positions = np.c_[x.ravel(), y.ravel(), z.ravel()]
    idx = np.arange(k * k).reshape(k, k)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    triangles = np.r_[np.c_[a, b, d], np.c_[a, d, c]].astype(np.int32)
    # a triangle on corner 0 alone, outside the grid: two fans meet there. It is a part of its
    # own, large enough (0.04 m², over 4 faces of the 10 % result) that the simplifier keeps it
    # rather than dropping it as a speck (prepare._drop_small_parts), so the split still runs
    positions = np.r_[positions, [[-0.3, -0.06, 0.0], [-0.06, -0.3, 0.0]]]
    triangles = np.r_[triangles, [[0, k * k + 1, k * k]]].astype(np.int32)
    colors = np.where((positions[:, 0] < 0.5)[:, None], [[220, 40, 40]], [[40, 40, 220]])
    return positions, triangles, colors.astype(np.uint8)


def _new_simplifier(positions, triangles, colors, method, force_passes):
    """A :class:`simplify.Simplifier` to 10 % of the faces; with ``force_passes`` one that
    starts with the pass stage although the grid is far below the pass switch
    (:data:`PASS_PATH`: the switch at 0, passed as the simplifier's options, so nothing global
    changes and a simplification running meanwhile in another thread is unaffected).
    """
    kwargs = dict(target_ratio=0.1, method=method, attributes={"colors": colors},
                  what="warm-up grid")
    if not force_passes:
        return simplify.Simplifier(positions, triangles, **kwargs)
    job = simplify.Simplifier(positions, triangles, options=PASS_PATH, **kwargs)
    if not job.passes:
        # the driver decides differently now: the warm-up would silently miss the pass kernels
        raise RuntimeError(f"warm-up: the {method} simplifier did not take the pass path with "
                           "pass_switch_faces=0; update addon/core/warmup.py")
    return job


def _check_methods(methods):
    methods = tuple(simplify.METHODS if methods is None else methods)
    bad = [m for m in methods if m not in simplify.METHODS]
    if bad:
        raise ValueError(f"warm-up: unknown simplification method {bad[0]!r}, expected one of "
                         f"{', '.join(simplify.METHODS)}")
    return methods


def warm_up(methods=None, passes=True):
    """Compile (or load from numba's cache) the kernels the simplifier uses for ``methods``.

    Runs the real simplifier on a small grid for each method (default: quadric, Melax and
    random) on the heap path, and with ``passes`` for quadric and Melax on the pass path too
    (which big meshes take; it ends on the heap). All of it costs about a minute when nothing
    is cached (quadric alone about two thirds of that, see ``tests/bench/bench_coldstart.py``)
    and about a second when it is. Safe to call from any thread and more than once;
    :func:`is_warm` is True once a call has finished.

    Raises
    ------
    ValueError
        An unknown method.
    RuntimeError
        When the pass path could not be forced (``simplify.Simplifier`` changed how it decides).
    Exception
        Whatever numba raises when a kernel fails to compile.
    """
    global _warm
    methods = _check_methods(methods)
    positions, triangles, colors = _warm_up_grid()
    with _warm_up_lock:
        for method in methods:
            for force_passes in (False, True):
                if force_passes and (method == "random" or not passes):
                    continue  # random never runs passes
                job = _new_simplifier(positions, triangles, colors, method, force_passes)
                while not job.step(20_000):
                    pass
                job.result()
            if passes or method == "random":
                _warmed.add(method)
            else:
                _warmed_heap.add(method)
    if passes and set(methods) == set(simplify.METHODS):
        _warm = True


def is_warm(methods=None, passes=True) -> bool:
    """True once :func:`warm_up` has finished in this process for every method (or for every
    one of ``methods``), pass path included (or, with ``passes=False``, at least the heap
    path): their kernels are compiled."""
    if methods is None:
        return _warm
    done = _warmed if passes else _warmed | _warmed_heap
    return _warm or set(_check_methods(methods)) <= done


def compile_in_background(methods=("quadric",), passes=True):
    """Start a child process that compiles the kernels for ``methods`` into numba's on-disk
    cache (:func:`warm_up` there); returns the ``subprocess.Popen``.

    For scripts that read and mesh a scan before they simplify it: the compile (a minute on a
    fresh install) runs meanwhile on another core, and :func:`wait_for_background` before the
    first simplification makes that call load the kernels from the cache. The child inherits
    the environment (``NUMBA_CACHE_DIR`` too) and this process's module path; its output is
    discarded. With a warm cache it only loads the kernels and exits after a second or two.
    A child already running is returned as it is.
    """
    methods = _check_methods(methods)
    job = BACKGROUND.running()
    if job is not None:
        return job
    # the package this module lives in may be nested (an installed extension): the child runs
    # it under the same name from the folder that holds its top package
    parts = __name__.split(".")
    root = Path(__file__).resolve().parents[len(parts) - 1]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(root)] + [p for p in sys.path if p])
    cmd = [sys.executable, "-m", __name__, "--methods", ",".join(methods)]
    if not passes:
        cmd.append("--no-passes")
    return BACKGROUND.start(cmd, env, cwd=root)


def wait_for_background(timeout=None):
    """Wait for the child of :func:`compile_in_background`, at most ``timeout`` seconds.

    Returns None when none was started, True when it filled the cache, False when it failed
    or is still running after ``timeout`` (the caller then simply compiles what it needs
    itself; a child still running is left to finish).
    """
    return BACKGROUND.wait(timeout)


class WarmUp:
    """``work`` (by default :func:`warm_up`) in a daemon thread, polled with :attr:`done`.

    A daemon thread, so a warm-up still running when Blender quits does not hold it open. The
    exception the work raised is kept in :attr:`error` for the caller to report or re-raise
    (:meth:`raise_error`); the thread itself never touches bpy.

    Parameters
    ----------
    work : callable() -> None, optional
        What to run; ``warm_up(methods, passes)`` when omitted (looked up when the thread
        starts).
    methods, passes
        What the default work warms (see :func:`warm_up`; None: every method).
    """

    def __init__(self, work=None, methods=None, passes=True):
        self._work = work
        self.methods = None if methods is None else _check_methods(methods)
        self.passes = bool(passes)
        self.error = None
        self._thread = threading.Thread(target=self._run, name="scanreel-warm-up", daemon=True)

    def covers(self, methods=None, passes=True) -> bool:
        """True when this warm-up compiles at least what ``warm_up(methods, passes)`` would."""
        if self._work is not None:
            return True  # a caller's own work: taken to be what it asked for
        mine = set(simplify.METHODS if self.methods is None else self.methods)
        wanted = set(simplify.METHODS if methods is None else _check_methods(methods))
        return wanted <= mine and (self.passes or not passes)

    def _run(self):
        try:
            if self._work is not None:
                self._work()
            else:
                warm_up(self.methods, self.passes)
        except BaseException as exc:  # noqa: BLE001 - kept for the main thread to report
            self.error = exc

    def start(self) -> WarmUp:
        """Start the thread (once); returns self."""
        self._thread.start()
        return self

    @property
    def started(self) -> bool:
        return self._thread.ident is not None

    @property
    def done(self) -> bool:
        """True once the work has finished, successfully or not."""
        return self.started and not self._thread.is_alive()

    @property
    def failed(self) -> bool:
        """True once the work has finished with an exception (see :attr:`error`)."""
        return self.done and self.error is not None

    def wait(self, timeout=None) -> bool:
        """Block until done or ``timeout`` seconds passed; returns :attr:`done`."""
        self._thread.join(timeout)
        return self.done

    def raise_error(self):
        """Re-raise the work's exception, if it raised one."""
        if self.error is not None:
            raise self.error


def main(argv=None) -> int:
    """``python -m addon.core.warmup [--methods quadric,melax] [--no-passes]``: fill numba's
    on-disk cache for those methods (all by default) and exit 0."""
    ap = argparse.ArgumentParser(prog="python -m addon.core.warmup", description=main.__doc__)
    ap.add_argument("--methods", default=",".join(simplify.METHODS),
                    help="comma-separated simplification methods (default: all)")
    ap.add_argument("--no-passes", action="store_true",
                    help="only the heap path (meshes under the pass switch)")
    args = ap.parse_args(argv)
    warm_up([m for m in args.methods.split(",") if m], passes=not args.no_passes)
    return 0


def start_warm_up(methods=None, passes=True) -> WarmUp:
    """The warm-up thread of this process for ``methods`` (None: all) and ``passes`` (see
    :func:`warm_up`): the one already running or finished when it covers them, or a new one.

    The Blender operator warms only the method it runs, and the pass path only for a mesh
    big enough to take it: quadric alone is most of the compile (``bench_coldstart.py``), so
    all three methods cost a first use about a third more. A cancelled operator leaves its
    warm-up running; the next one picks it up here instead of compiling the same kernels
    twice. A finished one is returned as it is only when it succeeded, so a failed warm-up is
    tried again on the next call. A request the current one does not cover starts a new one
    (two at once compile one after the other: :func:`warm_up` holds a lock).
    """
    global _shared
    with _shared_lock:
        if _shared is None or _shared.failed or not _shared.covers(methods, passes):
            _shared = WarmUp(methods=methods, passes=passes).start()
        return _shared


if __name__ == "__main__":
    sys.exit(main())
