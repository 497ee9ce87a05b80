"""One surface from many stations: denoise, mesh, keep the best measurement per region, fill dropouts.

Every station is first denoised along its beams (:mod:`addon.core.denoise`: a robust local
plane per point, which also gives a normal, a plane and the station's noise at every range) and
meshed in its own range image (:mod:`addon.core.scanmesh`). Triangles that bridge a depth jump
are dropped: an edge whose end points each lie off the other's fitted plane by more than the
noise allows, and which runs along the beam, joins a surface to one behind it.

Unstructured stations (no range image) are denoised the same way through their k nearest
points (:func:`addon.core.denoise.neighbour_lists`, :func:`addon.core.denoise.denoise_points`)
when their scanner position is known.

Where stations overlap, each point is projected into every other structured station's range
image (its angular grid is fitted from the points: :func:`fit_angular_grid`), as Turk and Levoy
(1994) and Curless and Levoy (1996) look range images up; a station without an angular grid
(an unstructured one, or a range image that is not a panorama such as the Stanford bunny's
Cyberware scans) is looked up through its nearest sample instead (:func:`_cover_nearest`; that
look-up runs from one side only, so where the covered point is the better measurement the
covering sample is dropped as well). Another station *covers* the point
when the pixel it falls on holds a fitted plane with the same orientation that passes within
three combined noise sigmas of it. Each covered point is then owned by the station with the
better measurement there, the larger ``cos(incidence) / range^2`` (Turk and Levoy's confidence
``cos`` times the sample density, which falls with range squared). Kept points also move along
their own beam towards the other station's plane, by the other's share of the two confidences
(a weighted average of the redundant measurements, as VRIP averages distances). A triangle
stays with its station when at least two of its corners are owned there, so the stations meet
at the border of their regions with neither a second layer nor a gap wider than a triangle;
only the lower-numbered station's reach across the border, and a kept triangle that lies over
another, better station's surface over half its area or more is dropped as well
(:func:`covered_layers`: the overlap test decides point by point within three noise sigmas, so
stations registered a little apart both kept their triangles there);
the small holes left there and the scanner's dropouts are closed by ear clipping
(:func:`addon.core.holes.close_small_holes`), while big holes (where nothing was seen) stay open.

Data form: positions (n, 3) float64 in the common frame, triangles (m, 3) int32 facing the
scanner, ``birth_vertex`` (n,) int32 into the scan set's points (colours and intensity follow
through it: the output vertices are the input points moved along their beams, and the crease
points where an edge cut a corner (:func:`split_crease_edges`), born of the nearer end).

References
----------
G. Turk, M. Levoy, "Zippered polygon meshes from range images" (SIGGRAPH 1994). B. Curless,
M. Levoy, "A volumetric method for building complex models from range images" (SIGGRAPH 1996).


The package, by concern: :mod:`.stations` (angular grids, the denoising hand-off, pose checks),
:mod:`.overlap` (confidence and cover), :mod:`.jumps` (depth jumps), :mod:`.creases` (plane
re-selection, borrowing, crease splitting), :mod:`.support` (unsupported triangles),
:mod:`.layers` (the double-layer measurement and the layer pass), :mod:`.zipper` (stitching the slits between
stations' pieces, ``fuse_scan_set(one_sided_borders=True, zipper=True)``), :mod:`.driver` (:func:`fuse_scan_set`) and
:mod:`.options` (the tuning constants).
"""

from __future__ import annotations

from .blends import _blend_kernel, blend_planes
from .creases import _crease_candidates, borrow_planes, crease_side_planes, split_crease_edges
from .driver import FusionReport, fuse_scan_set
from .jumps import _jump_kernel, drop_depth_jumps
from .layers import _covered_kernel, _layer_kernel, covered_layers, double_layer_fraction
from .options import (BORROW_PASSES, COVER_NORMAL_DEG, COVER_SIGMAS, COVER_SPACINGS, CREASE_MAX_REACH,
                      CREASE_MIN_DEG, CREASE_MIN_PIECE, DROPOUT_HOLE_EDGES, FITTED_ERROR_SHARE, JUMP_BEAM_DEG, JUMP_EDGE_SLACK,
                      LAYER_REACH, LAYER_SHARE,
                      JUMP_SIGMAS, JUMP_UNFITTED_FOOTPRINTS, OWNER_SMOOTHING, RESELECT_AGREE_DEG,
                      RESELECT_MIN_DEG, RESELECT_REACH, RESELECT_SIGMAS, SUPPORT_TILT_SLACK,
                      UNFITTED_CONFIDENCE, UNSTRUCTURED_NEIGHBOURS)
from .overlap import _cover_kernel, _cover_nearest, confidence
from .stations import (AngularGrid, _origin_known, _station_parts, check_pose, fit_angular_grid,
                       smooth_on_image, smooth_on_lists)
from .support import _unsupported_kernel, unsupported_triangles
from .zipper import zipper_borders

__all__ = ["AngularGrid", "FusionReport", "blend_planes", "borrow_planes", "check_pose", "confidence", "covered_layers", "crease_side_planes",
           "double_layer_fraction", "drop_depth_jumps", "fit_angular_grid", "fuse_scan_set", "smooth_on_image",
           "smooth_on_lists", "split_crease_edges", "unsupported_triangles", "zipper_borders"]
