"""Generated camera shots that fit any scan, and the clearance check of a path.

A package by concern: :mod:`.site` (the :class:`Site` a shot frames), :mod:`.density` (its
dense part, footprints, normals), :mod:`.framing` (coverage and distances), :mod:`.freespace`
(the free-space planner), :mod:`.kinds` (orbit, turntable, walkthrough, flyover),
:mod:`.tracking`, :mod:`.choice` (which shot suits the data) and :mod:`.clearance_check`.
Every name is importable from ``addon.core.shots`` as before the split.

Pure numpy. A :class:`Site` summarises a scan for framing: its bounding box, a sample of its
points, its scanner stations and markers, and a hint of what it is (``aerial`` for airborne
LiDAR). The shot generators return ordinary :class:`~addon.core.camera_path.CameraPath`
objects in site coordinates, so they sample, render and save to JSON like the bundled paths:

* :func:`orbit` -- around the centre of the scan's dense part (:func:`dense_core`) at a raised
  angle, at the farthest distance from which the scan covers :data:`COVER_GOAL` of the frame
  (:func:`frame_coverage`, :func:`cover_distance`), never farther than the one that keeps it
  whole in frame (a one-station scan is orbited only over the side its scanner saw, a scan that
  does not read from every side over its best side, :func:`readable_side`);
* :func:`turntable` -- a full turn at a low angle around an object (the bunny), framed alike;
* :func:`walkthrough` -- from scanner station to scanner station at their height, looking
  where it goes (one station: a look round from it; none: a walk planned through the scan's
  free space at eye height, :func:`plan_free_path`);
* :func:`flyover` -- aerial and terrain data: a forward flight along the long side, looking
  down at the ground ahead;
* :func:`tracking` -- a long, thin scan (a scan line, a road, a pipeline): the camera travels
  along its dense part, framing a short stretch at a time.

:func:`auto_shot` picks one from the data (:func:`classify`). :func:`clearance` measures, per
frame, how close the camera comes to the scan; :func:`check_clearance` names the frames that
come closer than the near clip plus a margin.
"""

from .site import (  # noqa: F401  (re-exported)
    AERIAL_SUFFIXES, Site, make_site, STATION_SUFFIXES, real_station, site_from_scan_set)
from .density import (  # noqa: F401  (re-exported)
    _voxel_counts, VOXELS_PER_AXIS, voxel_side, _voxel_side, _voxel_components, dense_core,
    point_footprints, point_normals)
from .framing import (  # noqa: F401  (re-exported)
    SENSOR_WIDTH, _tan_half_fov, _basis, fit_distance, frame_coverage, COVER_GOAL, FIT_STEPS,
    _cover_sample, cover_distance, _view_dirs, _far_distance, readable_side, _orbit_geometry)
from .clearance_check import (  # noqa: F401  (re-exported)
    near_clip, default_margin, _nearest, clearance, ClearanceReport, _ranges, check_clearance)
from .freespace import (  # noqa: F401  (re-exported)
    EYE_HEIGHT, FREE_CELLS, FreeSpace, _grow, free_space, is_enclosed, _dijkstra, plan_free_path)
from .kinds import (  # noqa: F401  (re-exported)
    _frames_for, _circle_path, _seen_side, orbit, turntable, _station_tour, walkthrough,
    _free_walk, flyover)
from .tracking import (  # noqa: F401  (re-exported)
    LINE_ELONGATION, TRACK_STEP, TRACK_KEYS, principal_axes, is_line, _centreline, tracking)
from .choice import (  # noqa: F401  (re-exported)
    SHOTS, classify, auto_shot, make_shot)
