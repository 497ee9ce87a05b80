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
#: right-angled corner puts it at 0.5) and projects onto the edge's inner 90 %.
CREASE_MAX_REACH = 0.6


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
