"""The fusion chain: denoise and mesh every station, choose owners where they overlap, average,
close dropouts, sharpen corners, drop unsupported triangles (see the package docstring)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..scanset import Scan, ScanSet
from .blends import blend_planes
from .creases import borrow_planes, crease_side_planes, split_crease_edges
from .jumps import drop_depth_jumps
from .options import (COVER_NORMAL_DEG, COVER_SIGMAS, COVER_SPACINGS, DROPOUT_HOLE_EDGES,
                      FITTED_ERROR_SHARE, LAYER_REACH, LAYER_SHARE, MIN_CORNER_PLANES, OWNER_SMOOTHING, UNFITTED_CONFIDENCE)
from .overlap import _cover_kernel, _cover_nearest, confidence
from .stations import _station_parts, check_pose, smooth_on_image, smooth_on_lists
from .support import unsupported_triangles


@dataclass
class FusionReport:
    """What the fusion did, per station and overall (counts of points or triangles)."""

    stations: list = field(default_factory=list)
    n_denoised: int = 0
    n_jump_triangles: int = 0
    n_redundant_points: int = 0
    n_redundant_triangles: int = 0
    n_averaged: int = 0
    n_holes_closed: int = 0
    n_crease_points: int = 0
    n_unsupported_triangles: int = 0
    n_reselected_planes: int = 0
    n_blend_planes: int = 0
    n_beaten_samples: int = 0
    n_outlier_points: int = 0
    n_zipper_triangles: int = 0
    n_lent_planes: int = 0
    n_gap_triangles: int = 0
    n_layer_triangles: int = 0
    notes: list = field(default_factory=list)
    #: (normals (n', 3), anchors (n', 3), lent (n',) bool) of the output vertices' planes as the
    #: creases were split at them (zero normals: none; crease points have none of their own;
    #: ``lent``: another station's plane, see ``fuse_scan_set``), or None without
    #: ``split_creases``; for diagnosing the worst triangles (``bench_fusion.py --worst``)
    planes: tuple | None = None


def fuse_scan_set(scan_set: ScanSet, *, denoise: bool = True, window: int = 2,
                  remove_overlap: bool = True, average: bool = True,
                  close_holes: int = DROPOUT_HOLE_EDGES, split_creases: bool = True,
                  reselect_planes: bool = True, drop_blends: bool = True, symmetric_cover: bool = True,
                  one_sided_borders: bool | None = None, drop_outliers: bool = True, zipper: bool = False,
                  drop_layers: bool | None = None, mesh_options: dict | None = None, progress=None):
    """Mesh a multi-station scan set into one surface (see the module docstring).

    Parameters
    ----------
    scan_set : ScanSet
        Not modified.
    denoise : bool
        Move each structured station's points along their beams onto their fitted planes
        (:func:`addon.core.denoise.denoise_grid`). The planes are fitted either way.
    window : int
        Half-width of the denoising window in pixels (2: 5 x 5).
    remove_overlap : bool
        Where stations overlap keep the better measurement's triangles only.
    average : bool
        Move kept points towards the other stations' planes by their share of the confidence.
    close_holes : int
        Close holes with at most this many border edges after meshing (0 keeps every hole).
    split_creases : bool
        Split the edges that cut a corner at the crease of their ends' fitted planes
        (:func:`split_crease_edges`), so corners stay sharp instead of chamfered.
    reselect_planes : bool
        Before that, give the points whose plane was fitted across a crease the plane of the
        side they are on (:func:`crease_side_planes`).
    drop_blends : bool
        Then drop the planes still tilted between the two sides of a crease
        (:func:`addon.core.fuse.blend_planes`), so those points borrow a side's plane.
    symmetric_cover : bool
        Where a station without an angular grid covered a point and the point's measurement was
        the better one, that station's covering sample is dropped too (the nearest-sample cover
        is looked up from one side; see :func:`addon.core.fuse.overlap._cover_nearest`).
    one_sided_borders : bool or None
        At the border between two stations' regions only the lower-numbered station keeps its
        triangles with one corner across it (with False both do, which leaves a strip of two
        layers about a triangle wide). None (the default): True where a station without an
        angular grid takes part (its nearest-sample cover is decided from one side), False
        between panoramas only: their range-image look-ups leave 0.29 % double layers on the
        300 k demo, under the goal (0.16 % one-sided), and one-sided borders moved the 20 k
        demo simplified to 1 % from 2.78x to 3.03x its unsimplified RMS (seed 2007; the bound
        of tests/core/test_simplify_quality.py is 3x; seeds 0-3 move either way). One-sided
        borders keep a dropped triangle, though, where no kept triangle lies over such a dropped
        one (within its longest edge along its normal, :func:`.zipper.uncovered_triangles`):
        ownership is decided from each station's side, so the regions' borders need not meet,
        and dropping those opened slits wider than the zipper's reach (the bunny, zipped, with
        its viewpoints inside it before 063a077: bun_zipper covered within 1 mm 98.96 -> 99.57
        %, two-sided 99.55 %). The bunny through bun.conf (``bench_fusion.py --zipper-table``
        on 0ac8c29, 200 k samples), both without the layer pass: double layers 3.56 -> 1.52 %,
        RMS to bun_zipper 0.1216 -> 0.1123 mm, covered 99.99 % both; the 300 k demo 0.29 ->
        0.16 %, RMS 3.543 -> 3.553 mm, complete 34.47 -> 34.34 % (the slits it leaves). The
        layers it leaves are the station triangles' own (see ``drop_layers``).
    zipper : bool
        Stitch the slits between different stations' pieces before closing holes
        (:func:`addon.core.fuse.zipper.zipper_borders`, Turk and Levoy 1994), so the fused mesh
        is one surface rather than a patchwork of station meshes. Meant with
        ``one_sided_borders`` (two-sided borders overlap, a strip there would be a second
        layer). Off by default. Against two-sided, unzipped (``bench_fusion.py --zipper-table``
        on 40da4b9): the bunny's parts through edges 991 -> 535, the largest 15 -> 99 % of the
        area, double layers 3.43 -> 1.32 %, RMS to bun_zipper 0.1212 -> 0.1121 mm, p95 0.2049
        -> 0.1852 mm, covered 99.99 % both, area kept when simplified to 1 % 95.3 -> 97.3 %.
        The 300 k demo: parts 1,808 -> 1,597, the largest 20 -> 71 %, double layers 0.30 ->
        0.21 %, complete 34.5 -> 34.9 %, RMS 3.674 -> 3.652 mm, p95 7.62 -> 7.61 mm, max 79.5
        mm both. 4 M (3.8 M points, shared machine): the zipper and the kept-triangle check
        took 126 of a 244 s fusion (load 5), 53 of 142 s (load 4) with their checks limited to
        the triangles near the strips, less again with the vertex frames on border faces only.
        But the mesh simplified to 1 % scores worse (300 k 6.76 -> 7.53 mm; the sparse 20 k
        demo 4.8 times its unsimplified RMS against 2.9, the test's bound is 3; two-sided
        gives 3.0-3.3 on demo seeds 1-3 too). That is not the strips' error: leaving out the
        strip triangles more than 30 mm off the theatre, or those whose corners' normals differ
        by more than 10 degrees, does not lower it; the 38 triangles (within a few mm of the
        vault) that join the vault's two station pieces along y = 15 m raise it by a third.
        The patchwork's rims there hold vertices that keep the vault's curve at 1 %; joined,
        the simplifier spends them elsewhere.
    drop_layers : bool or None
        Then drop the kept triangles that lie over another, better station's surface over at
        least half their area (:func:`addon.core.fuse.layers.covered_layers`: another station's
        triangle facing the same way within one longest edge along the normal, with the higher
        mean confidence at its corners). The overlap test decides point by point and only within
        three combined noise sigmas, so two stations registered a little apart (the bunny's
        scans: their layers 0.1-0.7 mm apart, fitted noise 0.1 mm) both keep their triangles
        there, and each station's border triangles reach past the other's. None (the
        default): as ``one_sided_borders``; between panoramas the range-image look-ups find the
        overlaps (4 M demo: the pass dropped 180 of 6.2 M triangles, double layers 0.42 % both,
        and took 46 of a 72 s fusion, load 1.6). With one-sided
        borders (``--zipper-table`` on 0ac8c29): the bunny's double layers 1.52 -> 0.65 %, RMS
        to bun_zipper 0.1123 -> 0.1066 mm, p95 0.184 -> 0.175 mm, covered 99.99 % both, RMS
        simplified to 1 % 0.219 -> 0.215 mm; the 300 k demo 0.16 -> 0.10 %, RMS 3.553 -> 3.558
        mm, p95 7.49 -> 7.51 mm, complete 34.34 % both, simplified to 1 % 6.68 -> 6.49 mm.
    drop_outliers : bool
        Leave out of the mesh the points that lie off their window's trusted plane by more than
        the denoising may move them (``StationFit.outliers``); the holes are closed with the
        dropouts.
    mesh_options : dict or None
        Keyword options of :func:`addon.core.scanmesh.mesh_station` (``max_edge_factor``,
        ``max_incidence_deg``, ``use_grid``, ``max_edge_length``, ``projection``).
    progress : callable(fraction: float, message: str), optional
        Called as stations are done (:mod:`addon.core.progress`).

    Returns
    -------
    positions : (n', 3) float64
        Output vertices: input points moved along their beams, then the crease points
        (``split_creases``), which take the attributes of the nearer end of their edge.
    triangles : (m, 3) int32
        Facing the scanners.
    birth_vertex : (n',) int32
        Index in ``scan_set.positions`` of each vertex.
    report : FusionReport

    Raises
    ------
    ValueError
        Bad positions, or no station gives a triangle (the message says why per station).
    """
    from ..holes import close_small_holes
    from ..scanmesh import check_scan_positions, mesh_station

    positions = check_scan_positions(scan_set)
    scans = scan_set.scans or [Scan("points", np.eye(4), np.zeros(3), 0, len(positions))]
    for scan in scans:
        check_pose(scan, scan_set.source or "scan")
    options = dict(mesh_options or {})
    report = FusionReport()
    moved = positions.copy()
    # Progress by phase, as shares of a 12 M fusion's time (bench_fusion.py --scale): the
    # denoising about a third, each station's meshing a tenth, the fusion passes the rest.
    say = progress if progress is not None else (lambda fraction, message: None)
    total = max(1, sum(s.n_points for s in scans))
    done = 0
    fits, grids, images, lists = [], [], [], []
    for scan in scans:
        say(0.35 * done / total, f"denoising station {scan.name}")
        done += scan.n_points
        fit = grid = image = neighbours = None
        if scan.n_points >= 3:
            try:
                # the planes are fitted even without denoising: ownership and the depth-jump
                # test need them
                fit, grid, image, neighbours = _station_parts(scan_set, positions, scan, window)
            except ValueError as exc:
                report.notes.append(f"station {scan.name!r}: not denoised ({exc})")
        if fit is not None and denoise:
            moved[scan.start:scan.stop] = fit.positions
            report.n_denoised += int(fit.fitted.sum())
        fits.append(fit)
        grids.append(grid)
        images.append(image)
        lists.append(neighbours)

    # mesh each station on its denoised points
    local_tris, problems = [], []
    done = 0
    for k, scan in enumerate(scans):
        say(0.35 + 0.1 * done / total, f"meshing station {scan.name}")
        points = moved[scan.start:scan.stop]
        try:
            tris = mesh_station(points, scan, **options)
        except ValueError as exc:
            problems.append(f"station {scan.name!r}: {exc}")
            tris = np.zeros((0, 3), np.int64)
        if len(tris) and fits[k] is not None and fits[k].fitted.any():
            keep = drop_depth_jumps(points, tris, fits[k], scan.origin)
            report.n_jump_triangles += int((~keep).sum())
            tris = tris[keep]
        if drop_outliers and len(tris) and fits[k] is not None and fits[k].outliers is not None \
                and fits[k].outliers.any():
            # a return off a trusted plane by more than the denoising may move it is a range
            # outlier (4 M demo: unfitted vertices 53-61 mm off the front wall, 4 noise sigmas,
            # made the mesh's worst triangles); its triangles go, the dropout-sized hole they
            # leave is closed below
            keep = ~fits[k].outliers[tris].any(axis=1)
            report.n_outlier_points += int(fits[k].outliers.sum())
            tris = tris[keep]
        if len(tris) == 0 and scan.n_points >= 3 and not any(p.startswith(f"station {scan.name!r}") for p in problems):
            problems.append(f"station {scan.name!r}: every triangle was filtered out")
        local_tris.append(tris)
        done += scan.n_points
    say(0.45, "fusing the stations' overlaps")

    # ownership: who has the better measurement where stations overlap
    owned = np.ones(len(positions), bool)
    # the lowest station index that had a better measurement of each point (n_stations: none)
    beater = np.full(len(positions), len(scans), np.int64)
    weights = []
    for k, scan in enumerate(scans):
        fit = fits[k]
        if fit is None:
            weights.append(None)
            continue
        w = np.where(fit.fitted, confidence(moved[scan.start:scan.stop], fit.normals, scan.origin), 0.0)
        # a point without a fitted plane (clutter, a lone return) is the worst measurement of
        # its spot: any station with a plane there takes it over
        beams = moved[scan.start:scan.stop] - np.asarray(scan.origin, np.float64)
        r2 = np.maximum(np.einsum("ij,ij->i", beams, beams), 1e-300)
        w_unfitted = UNFITTED_CONFIDENCE / r2
        if images[k] is not None:
            # the normals carry noise: where two stations see a spot about equally well the
            # raw confidences would hand it to either at random, point by point, and leave a
            # speckle of both stations' triangles (a second layer); a box mean over the range
            # image makes the owner regions whole
            w = np.where(fit.fitted, smooth_on_image(w, fit.fitted, images[k], OWNER_SMOOTHING), 0.0)
        elif lists[k] is not None:
            for _ in range(OWNER_SMOOTHING):       # about as far as the box mean reaches
                w = np.where(fit.fitted, smooth_on_lists(w, fit.fitted, *lists[k]), 0.0)
        weights.append(np.where(fit.fitted, w, w_unfitted))
    n_stations = len(scans)
    # the border and layer options by default where a station without an angular grid takes
    # part: its nearest-sample cover is looked up from one side (see one_sided_borders)
    nearest_cover = any(grids[k] is None for k in range(n_stations) if weights[k] is not None)
    one_sided_borders = nearest_cover if one_sided_borders is None else bool(one_sided_borders)
    drop_layers = nearest_cover if drop_layers is None else bool(drop_layers)
    # per point: the sample of another station whose fitted plane covers it (-1: none)
    cover_source = np.full(len(positions), -1, np.int64)
    cover_weight = np.zeros(len(positions))
    usable = [k for k in range(n_stations) if weights[k] is not None and len(local_tris[k])]
    if remove_overlap and len(usable) > 1:
        from ..spacing import nearest_neighbour_spacing
        from ..spatial_grid import build_point_index

        cos_normal = math.cos(math.radians(COVER_NORMAL_DEG))
        indices = {}      # point index of each station without an angular grid, built once
        for a in usable:
            sa = scans[a]
            pa = moved[sa.start:sa.stop]
            fa = fits[a]
            wa = weights[a]
            best_other = np.zeros(len(pa))
            best_dist = np.zeros(len(pa))
            for b in usable:
                if b == a:
                    continue
                gb, fb = grids[b], fits[b]
                wb = np.empty(len(pa))
                db = np.empty(len(pa))
                jb = np.empty(len(pa), np.int64)
                if gb is None:
                    if b not in indices:
                        pb = moved[scans[b].start:scans[b].stop]
                        spacing = nearest_neighbour_spacing(pb)
                        # B's own sample spacing around each of its points (its mesh edges):
                        # with one global spacing a stretch B samples sparsely (grazing) was
                        # not covered by B from A's side while B's points there were covered by
                        # A, so where B had the better confidence both kept their triangles
                        local = _local_spacing(len(pb), local_tris[b], pb, spacing)
                        reach = COVER_SPACINGS * local
                        radius = max(float(reach.max()), 1e-9)
                        indices[b] = (build_point_index(pb, radius), radius, reach)
                    wb, db, jb = _cover_nearest(pa, fa.normals.astype(np.float64), fa.noise.astype(np.float64),
                                            wa, indices[b][0], indices[b][1], indices[b][2],
                                            moved[scans[b].start:scans[b].stop],
                                            fb.normals.astype(np.float64), fb.offsets,
                                            fb.noise.astype(np.float64), weights[b], fb.fitted,
                                            COVER_SIGMAS, cos_normal)
                else:
                    _cover_kernel(pa, fa.normals.astype(np.float64), fa.noise.astype(np.float64), wa,
                                  gb.origin, gb.rotation, gb.az0, gb.step_az, gb.el0, gb.step_el,
                                  gb.wrap, images[b], moved[scans[b].start:scans[b].stop],
                                  fb.normals.astype(np.float64), fb.offsets, fb.noise.astype(np.float64),
                                  weights[b], fb.fitted, COVER_SIGMAS, cos_normal, wb, db, jb)
                # the best-covering station's sample lends its plane to a point without one
                # (see below)
                lend = wb > cover_weight[sa.start:sa.stop]
                cover_weight[sa.start:sa.stop][lend] = wb[lend]
                cover_source[sa.start:sa.stop][lend] = scans[b].start + jb[lend]
                # ties go to the earlier station, so exactly one owns a shared region
                better = (wb > wa) | ((wb == wa) & (wb > 0) & (b < a))
                owned[sa.start:sa.stop] &= ~better
                beater[sa.start:sa.stop][better] = np.minimum(beater[sa.start:sa.stop][better], b)
                if gb is None and symmetric_cover:
                    # a nearest-sample cover is looked up from A's side: from B's side A's
                    # nearest sample may lie beyond A's reach or off B's plane, and then both
                    # kept their triangles (the bunny's double layers). Where A's measurement
                    # is the better one, the sample of B that covered it is redundant too.
                    beaten = jb[(wb > 0) & ~better]
                    report.n_beaten_samples += int(np.count_nonzero(owned[scans[b].start + beaten]))
                    owned[scans[b].start + beaten] = False
                    beater[scans[b].start + beaten] = np.minimum(beater[scans[b].start + beaten], a)
                if average:
                    take = (wb > 0) & ~better & fa.fitted
                    # accumulate the weighted pull of every covering station
                    best_dist[take] += wb[take] * db[take]
                    best_other[take] += wb[take]
            if average:
                pull = (best_other > 0) & owned[sa.start:sa.stop]
                if pull.any():
                    # move along the own beam so the distance to the others' planes shrinks by
                    # their share of the total confidence (signed distance d along their normal)
                    beams = pa[pull] - np.asarray(sa.origin, np.float64)
                    ranges = np.linalg.norm(beams, axis=1)
                    u = beams / ranges[:, None]
                    n = fa.normals[pull].astype(np.float64)
                    cos = np.abs(np.einsum("ij,ij->i", u, n))
                    share = best_other[pull] / (best_other[pull] + wa[pull])
                    mean_d = best_dist[pull] / best_other[pull]
                    # the other plane's normal faces its own scanner; project the shift onto
                    # the beam through the own normal (both normals agree within 60 degrees)
                    # d > 0: in front of the other plane (towards the scanners), so the point
                    # moves away from its own scanner, t = share * d / |cos|
                    step = share * mean_d / np.maximum(cos, 0.2)
                    # never farther along the beam than the point's own noise allows: where the
                    # own plane is seen nearly edge-on (an ill-conditioned fit straight above the
                    # scanner, where the panorama's columns meet) 1 / cos multiplied the pull
                    # up to 5 times (4 M demo: ceiling points moved 6-9 cm, the mesh's worst 101 mm)
                    limit = COVER_SIGMAS * fa.noise[pull].astype(np.float64)
                    step = np.clip(step, -limit, limit)
                    pa_new = pa[pull] + step[:, None] * u
                    idx = np.flatnonzero(pull) + sa.start
                    moved[idx] = pa_new
                    report.n_averaged += int(pull.sum())
            report.n_redundant_points += int((~owned[sa.start:sa.stop]).sum())

    parts, gaps = [], []
    for k, scan in enumerate(scans):
        tris = local_tris[k] + scan.start
        if remove_overlap and len(tris):
            count = owned[tris].sum(axis=1)
            keep = count >= 2
            if one_sided_borders:
                # at the border between the regions of stations a < b both kept the triangles with
                # one corner across it, a strip of two layers about a triangle wide; only the
                # lower-numbered station's reach across now (the border's triangles of b end at
                # its own last points, a's reach one of its spacings past them)
                two = np.flatnonzero(count == 2)
                lone = tris[two][~owned[tris[two]]]
                keep[two] = beater[lone] > k
                gaps.append(tris[two[beater[lone] <= k]])
            report.n_redundant_triangles += int((~keep).sum())
            tris = tris[keep]
        parts.append(tris)
        report.stations.append({"name": scan.name, "points": scan.n_points, "triangles": len(tris),
                                "denoised": 0 if fits[k] is None else int(fits[k].fitted.sum()),
                                "angular_grid": grids[k] is not None})
    triangles = np.concatenate(parts) if parts else np.zeros((0, 3), np.int64)
    gaps = np.concatenate(gaps) if gaps else np.zeros((0, 3), np.int64)
    if len(gaps):
        # where the other station's triangles end short of the border, the dropped ones are
        # no second layer but the only surface there: they stay (bunny: bun_zipper covered
        # within 1 mm 98.96 -> 99.57 % with the zipper, see zipper.uncovered_triangles)
        from .zipper import GAP_REACH, uncovered_triangles

        longest = np.linalg.norm(moved[gaps] - moved[np.roll(gaps, -1, axis=1)], axis=2).max(axis=1)
        back = gaps[uncovered_triangles(moved, triangles, gaps, GAP_REACH * longest)]
        report.n_gap_triangles = len(back)
        report.n_redundant_triangles -= len(back)
        triangles = np.concatenate([triangles, back])
    if drop_layers and remove_overlap and len(usable) > 1 and len(triangles):
        triangles = _drop_layers(moved, triangles, scans, weights, report)
    # the stations' (m, 3) int64 copies are done with: held on, three copies of every triangle
    # were the largest arrays at the peak (about 110 bytes a point)
    local_tris = parts = tris = gaps = None
    if len(triangles) == 0:
        where = scan_set.source or "scan"
        raise ValueError(f"{where}: no triangles: " + "; ".join(problems or ["no station has points"]))
    report.notes.extend(problems)
    used_mask = np.zeros(len(positions), bool)
    used_mask[triangles.ravel()] = True
    used = np.flatnonzero(used_mask).astype(np.int32)
    new_index = (np.cumsum(used_mask, dtype=np.int64) - 1).astype(np.int32)
    out_positions = moved[used]
    out_triangles = new_index[triangles]
    triangles = new_index = None
    if zipper and len(scans) > 1:
        from .zipper import zipper_borders

        station_of = np.full(len(positions), -1, np.int64)
        for k, scan in enumerate(scans):
            station_of[scan.start:scan.stop] = k
        # the fitted planes, so a strip across a crease or a depth step can be told (see
        # zipper_borders' plane_normals); a vertex without one takes its faces' normal
        planes = np.zeros((len(positions), 3))
        error = np.zeros(len(positions))
        for k, scan in enumerate(scans):
            if fits[k] is not None:
                planes[scan.start:scan.stop] = fits[k].normals
                error[scan.start:scan.stop] = fits[k].noise * np.where(fits[k].fitted, FITTED_ERROR_SHARE, 1.0)
        out_triangles, report.n_zipper_triangles = zipper_borders(
            out_positions, out_triangles, station_of[used], plane_normals=planes[used],
            plane_error=error[used])
    if close_holes and close_holes >= 3:
        say(0.6, "closing dropout holes")
        out_triangles, n_closed = close_small_holes(out_positions, out_triangles, int(close_holes))
        report.n_holes_closed = int(n_closed)
    if split_creases:
        say(0.7, "placing creases")
        normals = np.zeros((len(positions), 3))
        noise = np.zeros(len(positions))
        fitted_all = np.zeros(len(positions), bool)
        places = np.zeros(len(positions), bool)      # of a station whose planes place corners
        plane_anchor = moved.copy()
        for k, scan in enumerate(scans):
            # range-image windows surround their point; k nearest points of a scan sampled
            # more densely along one axis than the other can be nearly collinear, a plane
            # good for moving the point along its beam but with a normal too loose to place
            # a corner (measured: crease points 42 mm off the room's corners). So only grid
            # stations' planes place corners.
            if fits[k] is not None and images[k] is not None:
                wrap = grids[k].wrap if grids[k] is not None else False
                if reselect_planes:
                    nk, src_k = crease_side_planes(fits[k].positions, fits[k], images[k], wrap=wrap)
                    plane_anchor[scan.start:scan.stop] = moved[scan.start + src_k]
                    report.n_reselected_planes += int((src_k != np.arange(len(src_k))).sum())
                else:
                    nk, src_k = fits[k].normals.astype(np.float64), np.arange(scan.n_points)
                if drop_blends:
                    side = blend_planes(positions[scan.start:scan.stop], fits[k], images[k], wrap=wrap)
                    # a plane re-selected from a side is that side's: only own planes can blend
                    blend = np.flatnonzero((side >= 0) & (src_k == np.arange(len(src_k))))
                    report.n_blend_planes += len(blend)
                    nk[blend] = 0.0
                normals[scan.start:scan.stop] = nk
                noise[scan.start:scan.stop] = fits[k].noise
                fitted_all[scan.start:scan.stop] = fits[k].fitted
                places[scan.start:scan.stop] = True
        normals_all = normals
        normals, anchors = borrow_planes(out_positions, out_triangles, normals[used], noise[used],
                                         anchors=plane_anchor[used])
        # a point still without a plane takes that of the other station's sample that covered
        # it: at the border of two stations' regions its own neighbours across the border are
        # not in the mesh (300 k demo: a ceiling point of station 1 among its wall points had
        # none to borrow, and its triangle chamfered the corner by 81 mm). A lent plane only
        # places creases: it neither vouches for a triangle (MIN_CORNER_PLANES) nor supports one
        # (the other station has its own surface there; counted, the triangles it kept made a
        # second layer, 0.29 -> 0.36 %)
        own_plane = np.abs(normals).sum(axis=1) > 0
        source = cover_source[used]
        lent = ~own_plane & (source >= 0)
        lent[lent] = (np.abs(normals_all[source[lent]]).sum(axis=1) > 0) & places[source[lent]]
        normals[lent] = normals_all[source[lent]]
        anchors[lent] = plane_anchor[source[lent]]
        report.n_lent_planes = int(lent.sum())
        del normals_all
        # the crease test's tolerance is each end's own position error: a denoised point is
        # known to a share of the noise (with the raw noise at 16 m, 4 sigmas = 56 mm, ends of
        # 23 cm chamfers were found on the other side's plane; 300 k demo: triangles more than
        # 40 mm off 254 -> 213, RMS 3.69 -> 3.65 mm)
        crease_error = noise[used] * np.where(fitted_all[used], FITTED_ERROR_SHARE, 1.0)
        out_positions, out_triangles, parent = split_crease_edges(
            out_positions, out_triangles, normals, crease_error, anchors=anchors)
        used = np.concatenate([used, used[parent]]).astype(np.int32)
        report.n_crease_points = int(len(parent))
        normals = np.concatenate([normals, np.zeros((len(parent), 3))])
        anchors = np.concatenate([anchors, out_positions[len(anchors):]])
        noise_out = np.concatenate([noise[used[:len(used) - len(parent)]], noise[used[len(used) - len(parent):]]])
        # denoised points and the crease points (on two fitted planes) are known to a share of
        # the noise, raw ones only to it
        fitted_out = np.concatenate([fitted_all[used[:len(used) - len(parent)]],
                                     np.ones(len(parent), bool)])
        error = noise_out * np.where(fitted_out, FITTED_ERROR_SHARE, 1.0)
        planed = np.concatenate([own_plane, np.ones(len(parent), bool)])
        say(0.92, "checking every triangle lies on the surface")
        off = unsupported_triangles(out_positions, out_triangles, np.where(planed[:, None], normals, 0.0),
                                    anchors, noise_out, error=error)
        if MIN_CORNER_PLANES > 0:
            # a triangle with fewer planed corners is vouched for by too few measurements
            # (see MIN_CORNER_PLANES); crease points lie on two planes
            judged = places[used][out_triangles].all(axis=1)
            off |= judged & (planed[out_triangles].sum(axis=1) < MIN_CORNER_PLANES)
        report.n_unsupported_triangles = int(off.sum())
        report.planes = (normals, anchors, np.concatenate([lent, np.zeros(len(parent), bool)]))
        out_triangles = out_triangles[~off]
    say(1.0, "stations fused")
    return out_positions, np.ascontiguousarray(out_triangles, dtype=np.int32), used, report



def _local_spacing(n, triangles, points, spacing, cap: float = 1.5):
    """(n,) float64: mean length of each point's mesh edges, ``spacing`` where it has none,
    at most ``cap`` x ``spacing`` (a long edge left over at a jump must not stretch the reach)."""
    out = np.full(n, float(spacing))
    if len(triangles) == 0:
        return out
    tri = np.asarray(triangles, np.int64)
    a = tri.ravel()
    b = np.roll(tri, -1, axis=1).ravel()
    length = np.linalg.norm(points[a] - points[b], axis=1)
    total = np.bincount(a, length, minlength=n) + np.bincount(b, length, minlength=n)
    count = np.bincount(a, minlength=n) + np.bincount(b, minlength=n)
    have = count > 0
    out[have] = np.minimum(total[have] / count[have], cap * spacing)
    return np.maximum(out, spacing)


def _drop_layers(moved, triangles, scans, weights, report):
    """The kept triangles less those lying wholly over a better station's triangles
    (:func:`.layers.covered_layers`, within LAYER_REACH of their longest edge)."""
    from .layers import covered_layers

    station_of = np.zeros(len(moved), np.int64)
    w = np.zeros(len(moved))
    for k, scan in enumerate(scans):
        station_of[scan.start:scan.stop] = k
        if weights[k] is not None:
            w[scan.start:scan.stop] = weights[k]
    corners = moved[triangles]
    longest = np.linalg.norm(corners - np.roll(corners, -1, axis=1), axis=2).max(axis=1)
    off = covered_layers(moved, triangles, station_of[triangles[:, 0]], w[triangles].mean(axis=1),
                         LAYER_REACH * longest, cos_normal=math.cos(math.radians(COVER_NORMAL_DEG)),
                         share=LAYER_SHARE)
    report.n_layer_triangles = int(off.sum())
    report.n_redundant_triangles += int(off.sum())
    return triangles[~off]
