"""Progress callbacks: the one signature every long-running core and formats function uses.

A function that takes ``progress`` calls it as::

    progress(fraction: float, message: str) -> None

* ``fraction`` rises from 0 to 1 (not necessarily strictly) and the last call has 1.0 once the
  work is done; it is a float in [0, 1], never a count;
* ``message`` is a short human-readable note on the current step (``"station front: 120/900
  columns"``), or ``""``. Show it or ignore it;
* the return value is ignored. ``progress=None`` (the default everywhere) reports nothing.

Producers: :func:`addon.core.delaunay.triangulate`, :func:`addon.core.scanmesh.mesh_scan_set`,
:func:`addon.core.scanner.simulate_scans`, :func:`addon.core.demo.simulate_demo`, every reader
behind :func:`addon.formats.read`, :func:`addon.formats.demo_scan.default_scan_path`. (The
simplifier's ``progress(fraction) -> bool`` also stops the run when it returns True; it is
called with the fraction only.)

Consumers adapt with :func:`scaled` (map the fraction into a sub-range of a larger bar) and
write callbacks as ``def report(fraction, message=""):`` so that either call form works.
"""

from __future__ import annotations

from typing import Callable, Optional

#: ``progress(fraction, message)``; see the module docstring.
Progress = Callable[[float, str], object]


def scaled(progress: Optional[Progress], start: float, stop: float) -> Optional[Progress]:
    """A callback that reports ``fraction`` of its own work as ``start + fraction * (stop -
    start)`` of ``progress`` (None stays None), e.g. reading is the first 80 % of an import."""
    if progress is None:
        return None
    span = stop - start

    def report(fraction: float, message: str = "") -> None:
        progress(start + float(fraction) * span, message)

    return report
