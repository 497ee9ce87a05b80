"""The generated shots round and through a scan: :func:`orbit`, :func:`turntable`,
:func:`walkthrough` (along the stations, or through the free space) and :func:`flyover`.
"""

from __future__ import annotations

import math

import numpy as np

from .. import camera_path as cpath
from .framing import _orbit_geometry, _tan_half_fov, _view_dirs, fit_distance, readable_side
from .freespace import plan_free_path
from .site import Site


#: percentile of an object's points a turntable keeps in frame (a few stray returns may not)
OBJECT_KEEP = 99.9


def _frames_for(seconds: float, fps: float) -> int:
    return max(2, int(round(seconds * fps)))


def _circle_path(name, centre, radius, height, angles, frames, lens, fps, target=None,
                 description=""):
    """Keys on a circle (angles in radians) looking at ``target``, at constant speed."""
    target = centre if target is None else target
    n = len(angles)
    key_frames = np.linspace(1, frames, n)
    keys = []
    for f, a in zip(key_frames, angles):
        loc = np.array([centre[0] + radius * math.cos(a), centre[1] + radius * math.sin(a), height])
        keys.append(cpath.Keyframe(frame=float(round(f, 3)), location=loc, look_at=np.asarray(target, float).copy()))
    keys[0].frame, keys[-1].frame = 1.0, float(frames)
    return cpath.CameraPath(keyframes=keys, name=name, description=description, fps=fps,
                            frame_start=1, frame_end=int(frames), constant_speed=True, lens=lens)


def _seen_side(site: Site):
    """(azimuth, elevation) in degrees from the centre towards the scanner, when one station
    saw the scan from outside (its far side is empty); else None."""
    if len(site.stations) != 1:
        return None
    origin = next(iter(site.stations.values()))
    lo, hi = np.asarray(site.lo), np.asarray(site.hi)
    inside = ((origin >= lo) & (origin <= hi)).all()
    d = origin - site.centre
    if inside or np.linalg.norm(d[:2]) < 1e-9:
        return None
    return math.degrees(math.atan2(d[1], d[0])), math.degrees(math.atan2(d[2], np.linalg.norm(d[:2])))


def orbit(site: Site, seconds: float = 10.0, fps: float = 24.0, elevation: float | None = None,
          lens: float = 35.0, aspect: float = 16 / 9, fill: float = 0.9, arc: float | None = None
          ) -> cpath.CameraPath:
    """Orbit round the scan's centre, ``elevation`` degrees up, the whole scan in frame.

    Defaults: a full turn 25 degrees up; for a single-station scan seen from outside (its far
    side is empty) a 60-degree arc centred on the scanner's side, at about the scanner's own
    elevation (5 to 35 degrees), where the scan looks whole; for a scan that does not fill the
    frame from every side (:func:`readable_side`) a 90-degree arc over the side that does.
    The radius is the farthest at which the scan covers :data:`COVER_GOAL` of the frame.
    """
    side = _seen_side(site)
    if elevation is None:
        elevation = 25.0 if side is None else min(max(side[1], 5.0), 35.0)
    middle = side[0] if side is not None else None
    if arc is None:
        if side is None:
            middle = readable_side(site, elevation, lens, aspect, fill)
        arc = 360.0 if middle is None else (60.0 if side is not None else 90.0)
    start = math.radians(-90.0 if middle is None else middle) - (math.radians(arc) / 2 if middle is not None else 0.0)
    n_keys = max(5, int(math.ceil(arc / 30.0)) + 1)
    angles = start + np.linspace(0.0, math.radians(arc), n_keys)
    radius, height = _orbit_geometry(site, elevation, lens, aspect, fill, angles)
    return _circle_path("Orbit", site.centre, radius, height, angles, _frames_for(seconds, fps), lens,
                        fps, description=f"generated orbit, {arc:g} degrees at {elevation:g} degrees up")


def turntable(site: Site, seconds: float = 8.0, fps: float = 24.0, elevation: float = 12.0,
              lens: float = 50.0, aspect: float = 16 / 9, fill: float = 0.95) -> cpath.CameraPath:
    """One full turn round an object at a low angle, the object filling the frame; an object
    that does not read from every side (one range image of it, :func:`readable_side`) swings
    through the 90 degrees over the side that was scanned instead."""
    middle = readable_side(site, elevation, lens, aspect, fill)
    if middle is None:
        angles = math.radians(-90.0) + np.linspace(0.0, 2 * math.pi, 13)
        what = "one full turn"
    else:
        angles = math.radians(middle - 45.0) + np.linspace(0.0, math.pi / 2, 5)
        what = "a quarter turn over the scanned side"
    # An object is shown whole: aimed at the middle of all its points (not the dense part's,
    # which leaves out thin parts such as the bunny's ears), at the distance that keeps
    # OBJECT_KEEP % of them in frame from every angle of the turn. The site orbit's cover goal
    # would come closer and crop it.
    target = np.mean(np.percentile(site.points, [100.0 - OBJECT_KEEP, OBJECT_KEEP], axis=0), axis=0)
    el = math.radians(elevation)
    steps = np.linspace(angles[0], angles[-1], 4 * len(angles))   # the views between the keys too
    dist = float(fit_distance(site.points, target, _view_dirs(steps, elevation), lens, aspect, fill,
                              keep=OBJECT_KEEP).max())
    radius, height = dist * math.cos(el), target[2] + dist * math.sin(el)
    return _circle_path("Turntable", target, radius, height, angles, _frames_for(seconds, fps),
                        lens, fps, description=f"generated turntable, {what}")


def _station_tour(stations: dict, lo, hi) -> list:
    """Station names in walking order: greedy nearest neighbour from the one nearest an end of
    the box's long axis."""
    names = list(stations)
    pos = np.array([stations[n] for n in names])
    axis = int(np.argmax(np.asarray(hi) - np.asarray(lo)))
    order = [int(np.argmin(pos[:, axis]))]
    left = set(range(len(names))) - set(order)
    while left:
        last = pos[order[-1]]
        nxt = min(left, key=lambda j: float(np.linalg.norm(pos[j] - last)))
        order.append(nxt)
        left.remove(nxt)
    return [names[i] for i in order]


def walkthrough(site: Site, seconds: float | None = None, fps: float = 24.0, lens: float = 24.0,
                speed: float = 1.2) -> cpath.CameraPath:
    """Walk from scanner station to scanner station (the scanner stood in free space), looking
    ahead and a little down; one station: a slow look round from it; no stations: a walk
    through the scan's free space at eye height (:func:`plan_free_path`).

    ``speed``: metres per second along the stations when ``seconds`` is not given (the shot
    then lasts 6 to 20 s).
    """
    if not site.stations:
        return _free_walk(site, seconds, fps, lens, speed)
    diag = site.diagonal
    if len(site.stations) == 1:
        origin = next(iter(site.stations.values()))
        frames = _frames_for(seconds or 12.0, fps)
        r = max(0.15 * diag, 0.5)
        angles = np.linspace(0.0, 2 * math.pi, 9)
        keys = []
        for f, a in zip(np.linspace(1, frames, len(angles)), angles):
            target = origin + np.array([r * math.cos(a), r * math.sin(a), -0.1 * r])
            keys.append(cpath.Keyframe(frame=float(round(f, 3)), location=origin.copy(), look_at=target))
        keys[-1].frame = float(frames)
        return cpath.CameraPath(keyframes=keys, name="Look round", fps=fps, frame_start=1,
                                frame_end=frames, lens=lens,
                                description="generated look round from the scanner station")
    names = _station_tour(site.stations, site.lo, site.hi)
    pos = np.array([site.stations[n] for n in names], np.float64)
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    keep = np.concatenate([[True], steps > 1e-6])
    pos = pos[keep]
    if len(pos) < 2:
        site1 = Site(site.points, site.lo, site.hi, {names[0]: pos[0]}, site.markers, site.hint)
        return walkthrough(site1, seconds, fps, lens, speed)
    length = float(np.linalg.norm(np.diff(pos, axis=0), axis=1).sum())
    duration = seconds or min(max(length / speed, 6.0), 20.0)
    frames = _frames_for(duration, fps)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
    key_frames = 1 + (frames - 1) * cum / cum[-1]
    ahead = max(0.1 * diag, 1.0)
    keys = []
    for i, p in enumerate(pos):
        d = pos[min(i + 1, len(pos) - 1)] - pos[max(i - 1, 0)]
        d[2] = 0.0
        if np.linalg.norm(d) < 1e-9:
            d = site.centre - p
            d[2] = 0.0
        d /= max(np.linalg.norm(d), 1e-12)
        target = p + ahead * d + np.array([0.0, 0.0, -0.15 * ahead])
        keys.append(cpath.Keyframe(frame=float(round(key_frames[i], 3)), location=p.copy(), look_at=target))
    keys[0].frame, keys[-1].frame = 1.0, float(frames)
    return cpath.CameraPath(keyframes=keys, name="Walkthrough", fps=fps, frame_start=1,
                            frame_end=frames, constant_speed=True, lens=lens,
                            description=f"generated walk along {len(pos)} scanner stations")


def _free_walk(site: Site, seconds: float | None, fps: float, lens: float, speed: float,
               route: np.ndarray | None = None) -> cpath.CameraPath:
    """A walkthrough along :func:`plan_free_path`, looking ahead along the route."""
    route = plan_free_path(site) if route is None else route
    seg = np.linalg.norm(np.diff(route, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(cum[-1])
    if length <= 0:
        raise ValueError("the scan's free space is a single spot; nowhere to walk")
    # keys about every 1.5 m of route (at least 4), evenly spaced along it
    n_keys = int(min(max(4, round(length / 1.5) + 1), 40))
    at = np.linspace(0.0, length, n_keys)
    keys_loc = np.stack([np.interp(at, cum, route[:, i]) for i in range(3)], 1)
    duration = seconds or min(max(length / speed, 6.0), 20.0)
    frames = _frames_for(duration, fps)
    ahead = max(1.5, 0.05 * site.diagonal)
    keys = []
    for i, p in enumerate(keys_loc):
        # look where the walk will be a little later (along the route, not across a corner)
        u = min(at[i] + ahead, length)
        target = np.array([np.interp(u, cum, route[:, c]) for c in range(3)])
        if np.linalg.norm(target[:2] - p[:2]) < 1e-6:      # the end: keep the last heading
            target = p + (p - keys_loc[i - 1])
        target[2] = p[2] - 0.15 * ahead
        keys.append(cpath.Keyframe(frame=float(round(1 + (frames - 1) * at[i] / length, 3)),
                                   location=p.copy(), look_at=target))
    keys[0].frame, keys[-1].frame = 1.0, float(frames)
    return cpath.CameraPath(keyframes=keys, name="Walkthrough", fps=fps, frame_start=1,
                            frame_end=frames, constant_speed=True, lens=lens,
                            description=f"generated walk of {length:.0f} m through the free space")


def flyover(site: Site, seconds: float = 12.0, fps: float = 24.0, lens: float = 30.0,
            pitch: float = 40.0) -> cpath.CameraPath:
    """A forward flight along the long side of aerial or terrain data, ``pitch`` degrees down,
    high enough above the highest point, with the ground filling the frame."""
    lo, hi = np.asarray(site.lo, np.float64), np.asarray(site.hi, np.float64)
    size = hi - lo
    long_axis = 0 if size[0] >= size[1] else 1
    short_axis = 1 - long_axis
    ground = float(np.median(site.points[:, 2]))
    height = max(0.3 * size[short_axis], 1.5 * (hi[2] - ground), 0.05 * site.diagonal)
    look = height / math.tan(math.radians(pitch))           # ground distance to the target
    # the frame's top edge hits the ground this far ahead: keep it on the terrain
    top = math.radians(pitch) - math.atan(_tan_half_fov(lens, 16 / 9)[1])
    reach = height / math.tan(max(top, math.radians(5.0)))
    a = lo[long_axis] + 0.1 * size[long_axis]
    b = max(hi[long_axis] - 0.1 * size[long_axis] - reach, a + 0.2 * size[long_axis])
    n = 5
    t = np.linspace(0.0, 1.0, n)
    frames = _frames_for(seconds, fps)
    keys = []
    for i, u in enumerate(t):
        loc = np.empty(3)
        loc[long_axis] = a + u * (b - a)
        # a gentle S across the short side, as a pilot would fly it
        loc[short_axis] = lo[short_axis] + size[short_axis] * (0.5 + 0.12 * math.sin(2 * math.pi * u))
        loc[2] = ground + height
        target = loc.copy()
        target[long_axis] += look
        target[2] = ground
        keys.append(cpath.Keyframe(frame=float(round(1 + u * (frames - 1), 3)), location=loc, look_at=target))
    keys[-1].frame = float(frames)
    return cpath.CameraPath(keyframes=keys, name="Flyover", fps=fps, frame_start=1, frame_end=frames,
                            constant_speed=True, lens=lens,
                            description=f"generated flyover {height:.0f} m above the ground")
