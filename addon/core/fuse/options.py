"""Tuning constants of the fusion (each with the measurement that set it)."""

from __future__ import annotations

#: Dropout holes up to this many border edges are closed by default (a lost return leaves a
#: hole of 4-8 edges in a grid mesh; a few neighbouring lost returns up to about 24).
DROPOUT_HOLE_EDGES = 24
#: Another station covers a point when its plane passes within this many combined sigmas.
COVER_SIGMAS = 3.0
#: ... and its normal is within this angle of the point's (degrees).
COVER_NORMAL_DEG = 60.0
#: Depth-jump test: an edge is a jump when each end is off the other's plane by more than this
#: many noise sigmas plus JUMP_EDGE_SLACK of the edge length, and the edge is within
#: JUMP_BEAM_DEG of the beam (a corner's edges cross the beam; a jump's run along it).
JUMP_SIGMAS = 4.0
JUMP_EDGE_SLACK = 0.2
JUMP_BEAM_DEG = 45.0
#: Where an edge end has no fitted plane, a climb in range of more than this many beam
#: footprints (range x angular step; a plane seen at 72 degrees climbs 3) counts as a jump.
JUMP_UNFITTED_FOOTPRINTS = 3.0
#: Unstructured stations are denoised through this many nearest points (the point included):
#: 16 left 10 % of the normals on the test room more than 11 degrees off, 32 within 3.
UNSTRUCTURED_NEIGHBOURS = 32
#: A station without an angular grid covers a point when its nearest sample is this many of its
#: median point spacings away at most.
COVER_SPACINGS = 1.5
#: Half-width (pixels) of the box mean that smooths the confidences before the owners are chosen.
OWNER_SMOOTHING = 3
#: Confidence of a point without a fitted plane, as cos(incidence): below any real plane's.
UNFITTED_CONFIDENCE = 1e-3

#: Rounds of :func:`borrow_planes`: a point up to this many edges from a fitted plane takes it
#: (the band of unfitted points along a crease is about a window wide, 2 half + 1 beams).
BORROW_PASSES = 4
#: Support test: slack for the fitted planes' tilt error, as a share of the longest edge (1 degree).
SUPPORT_TILT_SLACK = 0.0175
#: A denoised point's range error as a share of the scanner's noise: the 5 x 5 Gaussian window
#: averages about 16 beams' worth (1/4); twice that leaves room for the plane's bias.
FITTED_ERROR_SHARE = 0.5
#: Crease edges: an edge whose end planes differ by more than this angle (degrees), each end
#: off the other's plane by more than JUMP_SIGMAS noise sigmas, is split at the planes' crease.
CREASE_MIN_DEG = 30.0
#: ... when the crease point lies within this share of the edge length of its midpoint (a
#: right-angled corner puts it at 0.5), projects onto the edge ...
CREASE_MAX_REACH = 0.6
#: ... and lies at least this share of the edge length from either end (no degenerate pieces).
CREASE_MIN_PIECE = 0.05


#: Plane re-selection near creases (:func:`crease_side_planes`): candidate planes lie this many
#: pixels away along the rows and columns (just outside a 5 x 5 window, so on one side only) ...
RESELECT_REACH = (3, 4, 5)
#: ... a point takes one when it lies within this many noise sigmas of it ...
RESELECT_SIGMAS = 2.0
#: ... and its own plane is tilted from the candidate's by more than this (degrees).
RESELECT_MIN_DEG = 15.0
#: ... and the candidate's plane is that of a whole side: the fitted point two pixels further out
#: is within this angle of it (degrees).
RESELECT_AGREE_DEG = 5.0

#: Blend planes (:func:`addon.core.fuse.blend_planes`): the sides are looked for in this
#: half-width of the range image (7 x 7: beyond the 5 x 5 fitting window, so whole-side planes
#: are in it) ...
BLEND_HALF = 3
#: ... they differ by at least this much (degrees; as CREASE_MIN_DEG) ...
BLEND_MIN_SIDES_DEG = 30.0
#: ... each is a side: this many other planes of the window agree with it within
#: BLEND_AGREE_DEG (on the 2 cm noisy test room, unconfirmed sides made 60 % of the blends
#: lie over 0.4 m from any edge) ...
BLEND_MIN_AGREE = 2
BLEND_AGREE_DEG = 5.0
#: ... the point's plane is this far from either at least (degrees) ...
BLEND_MIN_TILT_DEG = 8.0
#: ... and between them within this slack (degrees) ...
BLEND_BETWEEN_SLACK_DEG = 5.0
#: ... and the measured point lies on one of them within this many noise sigmas.
BLEND_SIGMAS = 3.0

#: Triangles of stations whose planes place corners need a plane (fitted or borrowed) at this
#: many corners. Measured on the 300 k demo: 1.5 % of the triangles have fewer than 3, but 19 of
#: the 32 more than 50 mm off (concave corners where one side is seen grazing and has no plane).
MIN_CORNER_PLANES = 2

#: Second layers (:func:`addon.core.fuse.layers.covered_layers`): a kept triangle with another,
#: better station's surface within this share of its longest edge along its normal (a mesh
#: cannot tell two layers apart closer than its own edges) ...
LAYER_REACH = 1.0
#: ... over at least this share of it (of its four quarters' centroids) is dropped. The fused
#: bunny (one-sided borders, on 12fd162): double layers 1.40 % without, 0.69 % at 3 of 4, 0.60 %
#: at 2 of 4 (covered 99.994 % each; 4 of 7 probes on corners, edge midpoints and centre: 0.65
#: %); the 300 k demo 0.17, 0.16, 0.12 %.
LAYER_SHARE = 0.5
