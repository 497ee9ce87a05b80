"""Which generated shot suits the data: :func:`classify`, :func:`auto_shot`, :func:`make_shot`.
"""

from __future__ import annotations

import numpy as np

from .. import camera_path as cpath
from .freespace import is_enclosed
from .kinds import flyover, orbit, turntable, walkthrough
from .site import Site
from .tracking import is_line, tracking

SHOTS = ("orbit", "turntable", "walkthrough", "flyover", "tracking")


def classify(site: Site) -> str:
    """What kind of scan this is: ``aerial``, ``interior``, ``object``, ``line`` or ``site``.

    aerial: the hint says so (LAS/LAZ), or the box is much wider than high and over 100 m;
    interior: a scanner station stands inside the box (scanned from within), or, without
    stations, the scan surrounds free space at eye height (:func:`is_enclosed`);
    object: at most 3 m across; line: the dense part is long and thin (:func:`is_line`: a scan
    line, a road, a pipeline), tracked; site: anything else (orbited).
    """
    size = site.size
    horizontal = float(max(size[0], size[1]))
    if site.hint == "aerial" or (horizontal > 100.0 and size[2] < 0.3 * horizontal):
        return "aerial"
    lo, hi = np.asarray(site.lo), np.asarray(site.hi)
    inside = [o for o in site.stations.values() if ((o >= lo) & (o <= hi)).all()]
    if inside:
        return "interior"
    if float(size.max()) <= 3.0:
        return "object"
    if not site.stations and is_enclosed(site):
        return "interior"
    if is_line(site):
        return "line"
    return "site"


def auto_shot(site: Site, fps: float = 24.0) -> cpath.CameraPath:
    """The generated shot that suits the data (see :func:`classify`)."""
    kind = classify(site)
    if kind == "aerial":
        return flyover(site, fps=fps)
    if kind == "interior":
        return walkthrough(site, fps=fps)
    if kind == "object":
        return turntable(site, fps=fps)
    if kind == "line":
        return tracking(site, fps=fps)
    return orbit(site, fps=fps)


def make_shot(kind: str, site: Site, fps: float = 24.0) -> cpath.CameraPath:
    """``auto`` or one of :data:`SHOTS`."""
    if kind == "auto":
        return auto_shot(site, fps)
    if kind not in SHOTS:
        raise ValueError(f"unknown shot {kind!r}; use auto or one of {', '.join(SHOTS)}")
    return {"orbit": orbit, "turntable": turntable, "walkthrough": walkthrough,
            "flyover": flyover, "tracking": tracking}[kind](site, fps=fps)
