"""The clearance check of a camera path: how close, per frame, the camera comes to the scan
(:func:`clearance`), and which frames come closer than the near clip plus a margin
(:func:`check_clearance`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import camera_path as cpath
from .site import Site


def near_clip(diagonal: float) -> float:
    """The film camera's near clip for a scene of this size (what the film sets)."""
    return max(0.01, diagonal * 1e-4)


def default_margin(diagonal: float) -> float:
    """Extra room beyond the near clip: 1 % of the scan's diagonal, at least 1 cm."""
    return max(0.01, 0.01 * diagonal)


def _nearest(locations, points, chunk: int = 4_000_000) -> np.ndarray:
    """Exact nearest distances by brute force, in chunks that bound the memory."""
    out = np.full(len(locations), np.inf)
    if len(points) == 0:
        return out
    per = max(1, chunk // len(points))
    for i in range(0, len(locations), per):
        q = locations[i:i + per]
        d2 = ((q[:, None, :] - points[None, :, :]) ** 2).sum(-1)
        out[i:i + per] = np.sqrt(d2.min(1))
    return out


def clearance(locations, points, exact_below: float | None = None, n_sample: int = 20_000,
              seed: int = 0) -> np.ndarray:
    """(k,) distance from each camera location (k, 3) to the nearest of ``points`` (n, 3).

    A random sample of ``n_sample`` points gives an upper bound per frame; frames whose bound is
    under ``3 * exact_below`` (all frames when it is None) are then measured against every
    point within their bound, so every distance below ``exact_below`` is exact.
    """
    locations = np.asarray(locations, np.float64).reshape(-1, 3)
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(points) <= n_sample:
        return _nearest(locations, points)
    sample = points[np.random.default_rng(seed).choice(len(points), n_sample, replace=False)]
    bound = _nearest(locations, sample)
    redo = np.arange(len(locations)) if exact_below is None else np.flatnonzero(bound < 3 * exact_below)
    for i in redo:
        near = points[(np.abs(points - locations[i]) <= bound[i]).all(1)]
        if len(near):
            bound[i] = min(bound[i], float(np.sqrt(((near - locations[i]) ** 2).sum(1)).min()))
    return bound


@dataclass
class ClearanceReport:
    """Frames whose camera comes closer to the scan than ``limit`` metres."""

    frames: np.ndarray          # (k,) every sampled frame
    distances: np.ndarray       # (k,) m
    limit: float

    @property
    def too_close(self) -> np.ndarray:
        return self.frames[self.distances < self.limit]

    @property
    def ok(self) -> bool:
        return len(self.too_close) == 0

    def message(self, name: str = "camera path") -> str:
        bad = self.too_close
        if not len(bad):
            return f"{name}: the camera keeps at least {self.limit:.3g} m from the scan"
        return (f"{name}: the camera comes closer than {self.limit:.3g} m (near clip + margin) to the "
                f"scan at {len(bad)} frame(s): {_ranges(bad)} (closest {self.distances.min():.3g} m)")


def _ranges(frames) -> str:
    frames = [int(f) for f in frames]
    out, start = [], frames[0]
    for a, b in zip(frames, frames[1:] + [None]):
        if b != a + 1:
            out.append(f"{start}" if start == a else f"{start}-{a}")
            start = b
    return ", ".join(out)


def check_clearance(path: cpath.CameraPath, site: Site, near: float | None = None,
                    margin: float | None = None) -> ClearanceReport:
    """Sample ``path`` (resolved against ``site`` when relative) and measure its clearance."""
    if not path.is_resolved:
        path = cpath.resolve_path(path, site.frame())
    samples = cpath.sample_path(path)
    diag = site.diagonal
    limit = (near_clip(diag) if near is None else near) + (default_margin(diag) if margin is None else margin)
    return ClearanceReport(np.asarray(samples.frames),
                           clearance(samples.locations, site.points, exact_below=limit), limit)
