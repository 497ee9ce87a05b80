"""The tracking shot along a long, thin scan (a scan line, a road, a pipeline): :func:`is_line`
tells one, :func:`tracking` films it.
"""

from __future__ import annotations

import math

import numpy as np

from .. import camera_path as cpath
from .clearance_check import _nearest, default_margin, near_clip
from .framing import _tan_half_fov, cover_distance
from .kinds import _frames_for
from .site import Site


LINE_ELONGATION = 6.0   # a scan whose dense part spreads this many times more along its principal
#                         axis than across it is a line (tracked): libptx's scan line 26.7, the
#                         other real samples 1.0-3.1 (Autzen 3.1, and aerial first anyway)
TRACK_STEP = 0.5        # m between tracking keys (at most TRACK_KEYS of them)
TRACK_KEYS = 40


def principal_axes(points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre (3,), axes (3, 3) unit rows by decreasing spread, spreads (3,) standard
    deviations along them) of ``points`` (n, 3)."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    centre = points.mean(0)
    rel = points - centre
    w, v = np.linalg.eigh(rel.T @ rel / max(len(points) - 1, 1))
    order = np.argsort(w)[::-1]
    return centre, v[:, order].T.copy(), np.sqrt(np.maximum(w[order], 0.0))


def is_line(site: Site, elongation: float = LINE_ELONGATION) -> bool:
    """Whether the dense part of the scan (:attr:`Site.core`) is long and thin -- a single scan
    line, a road, a pipeline, a corridor seen from outside: it spreads ``elongation`` times more
    along its principal axis than across it."""
    if len(site.core) < 8:
        return False
    spread = principal_axes(site.core)[2]
    return bool(spread[0] >= elongation * max(spread[1], 1e-12))


def _centreline(points, axis, centre, step: float, max_keys: int):
    """The middle of ``points`` (n, 3) along ``axis`` (3,): the median point of each stretch of
    about ``step`` metres between the 2nd and 98th percentile of the points' positions along
    the axis (empty stretches interpolated from their neighbours), lightly smoothed.

    Returns (centreline (k, 3), (k,) each stretch's middle position along the axis, (k,) how
    many points each stretch holds)."""
    t = (points - centre) @ axis
    a, b = np.percentile(t, [2.0, 98.0])
    length = float(b - a)
    n = int(min(max(round(length / step), 4), max_keys))
    edges = np.linspace(a, b, n + 1)
    mids = 0.5 * (edges[:-1] + edges[1:])
    which = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, n - 1)
    inside = (t >= a) & (t <= b)
    line = np.full((n, 3), np.nan)
    counts = np.zeros(n, np.int64)
    for k in range(n):
        sel = points[inside & (which == k)]
        counts[k] = len(sel)
        if len(sel):
            line[k] = np.median(sel, axis=0)
    have = np.isfinite(line[:, 0])
    for c in range(3):
        line[:, c] = np.interp(mids, mids[have], line[have, c])
    smooth = line.copy()
    smooth[1:-1] = (line[:-2] + 2 * line[1:-1] + line[2:]) / 4     # ends fixed
    return smooth, mids, counts


def tracking(site: Site, seconds: float | None = None, fps: float = 24.0, lens: float = 85.0,
             aspect: float = 16 / 9, pitch: float = 70.0, speed: float = 1.0) -> cpath.CameraPath:
    """A tracking shot along a long, thin scan (:func:`is_line`): the camera travels beside
    and above its principal axis, ``pitch`` degrees down, framing a short stretch at a time.

    The shot follows the middle of the dense part of the scan (:func:`_centreline` of
    :attr:`Site.core`): a stray cluster tens of metres off the line is no part of the subject
    and would drag the framing into the void between them; along the line it keeps to the
    longest stretch whose points join up (a scan line's sparse far end is left out). The view
    looks across the line from its side nearest straight down (a line on a floor is seen from
    above, the line across the frame's width), tilted ``90 - pitch`` degrees towards the
    scanner side. One distance for the whole shot: the nearest of those from which each
    stretch covers :data:`COVER_GOAL` of the frame (:func:`cover_distance`), never closer to
    the scan than twice the clearance check's limit (as :func:`cover_distance` keeps); a long
    ``lens`` keeps a thin line large in frame from there (libptx: a 12 cm band of discs seen
    from 1.1 m fills 38-48 % of an 85 mm frame, rendered at 64x36).
    ``speed``: metres per second along the line when ``seconds`` is not given (6 to 20 s).
    """
    core = site.core
    centre, axes, _ = principal_axes(core)
    axis = axes[0] * (1.0 if axes[0][int(np.argmax(np.abs(axes[0])))] > 0 else -1.0)
    diag = site.diagonal
    line, at, counts = _centreline(core, axis, centre, TRACK_STEP, TRACK_KEYS)
    # the dense stretch: where the points lie at most two thirds of the square of surface each
    # stands for apart (the film draws them as discs that size, :func:`point_footprints`), what
    # the scan shows joins up; a scan line thinning out to dots with gaps between them far from
    # its scanner (libptx: points 10-20 cm apart, 12 cm discs) is left out when the dense run
    # is at least a third of the line
    step = float(at[1] - at[0]) if len(at) > 1 else 1.0
    dense = counts * float(np.median(site.footprints)) >= 1.5 * step
    runs = np.flatnonzero(np.diff(np.concatenate([[0], dense.astype(np.int8), [0]])))
    if len(runs):
        starts, stops = runs[::2], runs[1::2]
        k = int(np.argmax(stops - starts))
        if stops[k] - starts[k] >= max(2, len(at) / 3):
            line, at = line[starts[k]:stops[k]], at[starts[k]:stops[k]]
    length = float(at[-1] - at[0])
    if length <= 0:
        raise ValueError("the scan has no length to track along")
    # the view: across the line, as near straight down as the line allows
    down = np.array([0.0, 0.0, -1.0])
    across = down - (down @ axis) * axis
    if np.linalg.norm(across) < 0.1:            # an upright line: look at it horizontally
        across = axes[1] - (axes[1] @ axis) * axis
        across[2] = 0.0
        if np.linalg.norm(across) < 1e-9:
            across = np.cross(axis, [1.0, 0.0, 0.0])
    across /= np.linalg.norm(across)
    side = np.cross(axis, across)
    side /= np.linalg.norm(side)
    if site.stations:                           # lean towards where the scanner stood
        towards = np.mean([o for o in site.stations.values()], axis=0) - centre
        if towards @ side > 0:
            side = -side                        # the camera sits at -view from its target
    tilt = math.radians(90.0 - pitch)
    view = math.cos(tilt) * across + math.sin(tilt) * side
    # the stretch the frame spans at the start of the search: a tenth of the line (cover_distance
    # then comes closer until the scan fills enough of the frame)
    th = _tan_half_fov(lens, aspect)[0]
    far = max(0.1 * length, 1e-3) / (2 * th)
    dists = np.array([cover_distance(site, p, view[None], far, lens, aspect)[0] for p in line])
    # one distance (no breathing zoom), the closest the stretches need, backed off until no
    # key's camera comes closer to the scan than that search allowed (a kerb, a step in the
    # line rises towards the camera)
    limit = 2 * (near_clip(diag) + default_margin(diag))
    dist = float(dists.min())
    for _ in range(60):
        if _nearest(line - dist * view, site.points).min() >= limit:
            break
        dist *= 1.05
    # the ends: the frame stops where the line does, not half a frame past its last point
    half = 0.6 * dist * th
    ends = (at[0] + half, at[-1] - half) if at[-1] - at[0] > 4 * half else (at[0], at[-1])
    along = np.linspace(ends[0], ends[1], len(at))
    line = np.stack([np.interp(along, at, line[:, c]) for c in range(3)], 1)
    travel = float(along[-1] - along[0])
    frames = _frames_for(seconds or min(max(travel / speed, 6.0), 20.0), fps)
    key_frames = np.linspace(1.0, frames, len(line))
    keys = [cpath.Keyframe(frame=float(round(f, 3)), location=p - dist * view, look_at=p.copy())
            for f, p in zip(key_frames, line)]
    keys[0].frame, keys[-1].frame = 1.0, float(frames)
    return cpath.CameraPath(keyframes=keys, name="Tracking", fps=fps, frame_start=1,
                            frame_end=frames, constant_speed=True, lens=lens,
                            description=f"generated tracking shot along {travel:.0f} m of the scan, "
                                        f"{dist:.2g} m from it")
